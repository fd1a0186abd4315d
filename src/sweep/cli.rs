//! `morphadapt sweep plan|task|run|status|slurm`.

use anyhow::Result;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::cost::measure_env_rate;
use super::plan::write_plan;
use super::pool::run_pool;
use super::slurm::{write_sbatch, SlurmOptions};
use super::spec::Spec;
use super::status::{format_status, status};
use super::task::run_task;

#[derive(clap::Subcommand, Debug)]
pub enum SweepCmd {
    /// Write DIR/plan.jsonl (one finetune run per line) and DIR/spec.toml
    /// from a sweep spec; print the run count and a cost estimate.
    Plan {
        spec: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Skip the couple of seconds of physics that time the estimate.
        #[arg(long)]
        no_estimate: bool,
    },
    /// Run one run of a plan (what each pool job and Slurm array task runs).
    Task {
        dir: PathBuf,
        #[arg(long)]
        index: usize,
        /// RAYON_NUM_THREADS / MATMUL_NUM_THREADS of finetune.
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Run every unfinished run here, N at a time.
    Run {
        dir: PathBuf,
        #[arg(long, default_value_t = 1)]
        jobs: usize,
    },
    /// Count the runs that are done, running, failed and pending.
    Status {
        dir: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Write DIR/slurm/sweep.sbatch, a job array of the plan's runs.
    Slurm {
        dir: PathBuf,
        #[arg(long)]
        partition: Option<String>,
        /// Time limit per array task, HH:MM:SS.
        #[arg(long)]
        time: Option<String>,
        #[arg(long, default_value_t = 1)]
        cpus_per_task: usize,
        #[arg(long)]
        gpus: Option<usize>,
        /// At most K array tasks at once.
        #[arg(long)]
        max_parallel: Option<usize>,
        /// Submit with `sbatch --parsable`; the job id goes to DIR/slurm/job_id.
        #[arg(long)]
        submit: bool,
    },
}

fn hours(s: f64) -> String {
    if s < 3600.0 {
        format!("{:.1} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

fn run_plan(spec: &Path, out: &Path, no_estimate: bool) -> Result<()> {
    let spec = Spec::load(spec)?;
    let plan = write_plan(&spec, out)?;
    let n = plan.runs.len();
    println!(
        "{n} runs ({} tasks × {} methods × {} robots × {} seeds) in {}",
        spec.tasks.len(),
        spec.methods.len(),
        spec.robots.len(),
        spec.seeds,
        plan.dir.plan().display()
    );
    let total_steps: u64 = plan.runs.iter().map(|r| r.steps).sum();
    if no_estimate {
        println!("{total_steps} env steps in all");
        return Ok(());
    }
    let robot = &spec.robots[0];
    let rate = measure_env_rate(robot, &spec.tasks[0], Duration::from_millis(1500))?;
    let core_s = total_steps as f64 / rate.steps_per_s;
    let cpus = std::thread::available_parallelism().map_or(1, |c| c.get());
    println!(
        "cost: {total_steps} env steps; physics alone, at the {:.0} env steps/s one thread gave here \
         ({} steps of {} on {} in {:.1} s), takes {} of CPU time, {} on this machine's {cpus} threads; \
         the policy's forward passes and PPO updates come on top",
        rate.steps_per_s,
        rate.steps,
        robot.display(),
        spec.tasks[0],
        rate.seconds,
        hours(core_s),
        hours(core_s / cpus as f64),
    );
    Ok(())
}

pub fn run_sweep(cmd: SweepCmd) -> Result<()> {
    match cmd {
        SweepCmd::Plan {
            spec,
            out,
            no_estimate,
        } => run_plan(&spec, &out, no_estimate),
        SweepCmd::Task {
            dir,
            index,
            threads,
        } => {
            let code = run_task(&dir, index, threads)?;
            if code != 0 {
                // finetune's own code, so Slurm and the pool see 143 after SIGTERM
                std::process::exit(code);
            }
            Ok(())
        }
        SweepCmd::Run { dir, jobs } => {
            let out = run_pool(&dir, jobs)?;
            if out.code != 0 {
                std::process::exit(out.code);
            }
            Ok(())
        }
        SweepCmd::Status { dir, json } => {
            let s = status(&dir)?;
            if json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                print!("{}", format_status(&s));
            }
            Ok(())
        }
        SweepCmd::Slurm {
            dir,
            partition,
            time,
            cpus_per_task,
            gpus,
            max_parallel,
            submit,
        } => {
            let (path, job) = write_sbatch(
                &dir,
                &SlurmOptions {
                    partition,
                    time,
                    cpus_per_task,
                    gpus,
                    max_parallel,
                    submit,
                },
            )?;
            println!("wrote {}", path.display());
            match job {
                Some(id) => println!(
                    "submitted job {id} (recorded in {})",
                    dir.join("slurm/job_id").display()
                ),
                None => println!("submit it with: sbatch {}", path.display()),
            }
            Ok(())
        }
    }
}
