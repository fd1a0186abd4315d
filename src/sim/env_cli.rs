//! `morphadapt env rollout` and `morphadapt bench env`.
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::physics::{PhysicsParams, RobotTemplate};
use super::task::{Env, TaskKind};
use super::vec_env::{list_robot_files, VecEnv};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ActionKind {
    Zero,
    Random,
}

#[derive(clap::Subcommand, Debug)]
pub enum EnvCmd {
    /// One environment with fixed (zero) or uniformly random actions.
    Rollout {
        #[arg(long)]
        robot: PathBuf,
        #[arg(long, value_enum, default_value = "flat")]
        task: TaskKind,
        #[arg(long, default_value_t = 1000)]
        steps: u32,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_enum, default_value = "zero")]
        actions: ActionKind,
        /// Keep stepping after a termination (no reset), for drop tests.
        #[arg(long)]
        no_terminate: bool,
        /// rapier steps per control step (solver study).
        #[arg(long)]
        substeps: Option<usize>,
        /// rapier solver iterations per step (solver study).
        #[arg(long)]
        iters: Option<usize>,
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args, Debug)]
pub struct BenchEnvArgs {
    /// A directory of robot files (its `xml/` subdirectory if present).
    #[arg(long)]
    pub robots: PathBuf,
    /// Use the first K robots in file-name order.
    #[arg(long)]
    pub limit: Option<usize>,
    #[arg(long, value_enum, default_value = "flat")]
    pub task: TaskKind,
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Environments per robot.
    #[arg(long, default_value_t = 1)]
    pub envs_per_robot: usize,
    /// Control steps per environment.
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    #[arg(long)]
    pub substeps: Option<usize>,
    #[arg(long)]
    pub iters: Option<usize>,
    #[arg(long)]
    pub json: bool,
}

fn params(substeps: Option<usize>, iters: Option<usize>) -> PhysicsParams {
    let d = PhysicsParams::default();
    PhysicsParams {
        substeps: substeps.unwrap_or(d.substeps).max(1),
        solver_iterations: iters.unwrap_or(d.solver_iterations).max(1),
    }
}

pub fn run_env(cmd: EnvCmd) -> Result<()> {
    match cmd {
        EnvCmd::Rollout {
            robot,
            task,
            steps,
            seed,
            actions,
            no_terminate,
            substeps,
            iters,
            json,
        } => {
            let t = RobotTemplate::load(&robot)?;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut env = Env::new(&t, task, params(substeps, iters), &mut rng);
            let mut act_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
            let mut action = vec![0.0f32; t.actuators.len()];
            let mut ret = 0.0f64;
            let mut terminated_at = None;
            let mut done_steps = 0;
            for s in 0..steps {
                if actions == ActionKind::Random {
                    for a in action.iter_mut() {
                        *a = act_rng.gen_range(-1.0..=1.0);
                    }
                }
                let r = env.step(&t, &action);
                done_steps = s + 1;
                ret += r.reward as f64;
                if r.terminated && terminated_at.is_none() {
                    terminated_at = Some(s);
                    if !no_terminate {
                        break;
                    }
                }
                if r.unstable {
                    break;
                }
            }
            let p = env.torso_pos(&t);
            let out = serde_json::json!({
                "steps": done_steps,
                "return": ret,
                "terminated_at": terminated_at,
                "torso_final": [p.x, p.y, p.z],
            });
            if json {
                println!("{out}");
            } else {
                println!(
                    "{}: {} steps, return {:.3}, terminated at {:?}, torso ({:.3}, {:.3}, {:.3})",
                    robot.display(),
                    done_steps,
                    ret,
                    terminated_at,
                    p.x,
                    p.y,
                    p.z
                );
            }
            Ok(())
        }
    }
}

pub fn run_bench_env(a: &BenchEnvArgs) -> Result<()> {
    if a.threads == 0 {
        bail!("--threads must be at least 1");
    }
    let mut files = list_robot_files(&a.robots)?;
    if let Some(k) = a.limit {
        files.truncate(k);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build()
        .context("building the rayon pool")?;
    let num_envs = (files.len() * a.envs_per_robot).max(a.threads);
    let p = params(a.substeps, a.iters);
    let (steps_per_s, total, cpu_s, unstable) =
        pool.install(|| -> Result<(f64, usize, Option<f64>, u64)> {
            let mut venv = VecEnv::with_params(&files, a.task, num_envs, 0, p)?;
            // Envs i take robot i mod M so every robot is stepped.
            venv.assign_robots_round_robin();
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut actions = vec![0.0f32; num_envs * super::layout::ACT_SLOTS];
            // Warm-up (page-in, first contacts).
            venv.step(&actions);
            let c0 = process_cpu_seconds();
            let t0 = Instant::now();
            for _ in 0..a.steps {
                for x in actions.iter_mut() {
                    *x = rng.gen_range(-1.0..=1.0);
                }
                venv.step(&actions);
            }
            let dt = t0.elapsed().as_secs_f64();
            let cpu = match (c0, process_cpu_seconds()) {
                (Some(a), Some(b)) if b > a => Some(b - a),
                _ => None,
            };
            Ok((
                (a.steps * num_envs) as f64 / dt,
                a.steps * num_envs,
                cpu,
                venv.unstable_episodes(),
            ))
        })?;
    let per_core = steps_per_s / a.threads as f64;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "env_steps_per_s": steps_per_s,
                "per_core": per_core,
                "threads": a.threads,
                "robots": files.len(),
                "num_envs": num_envs,
                "env_steps": total,
                "task": format!("{:?}", a.task).to_lowercase(),
                // env steps per CPU-second: robust to other load on the machine
                "per_cpu_s": cpu_s.map(|c| total as f64 / c),
                "unstable_episodes": unstable,
                "params": {"substeps": p.substeps, "solver_iterations": p.solver_iterations},
            })
        );
    } else {
        println!(
            "{} robots, {num_envs} envs, {} threads: {:.0} env steps/s ({:.0} per core)",
            files.len(),
            a.threads,
            steps_per_s,
            per_core
        );
    }
    Ok(())
}

/// User + system CPU time of this process (all threads), from /proc.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime, stime are 14, 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}
