//! `morphadapt bench memory`: whether a long run's memory stays flat. It
//! pretrains the quick config (configs/quick/flat.toml) on the demo's
//! robots for `--iterations` iterations and reads the process's peak
//! resident memory (VmHWM) after iteration `--early` and after the last:
//! growth between the two would be a leak of the run loop (rollouts,
//! updates, metrics rows, checkpoints every 10 iterations, pruned to the
//! last 2).

use super::config::Config;
use super::pretrain::{FreshStart, RunLayout};
use super::run_loop::{self, EnvFactory, Plan, RunStart};
use crate::device::{Backend, DeviceArg};
use crate::model::ActorCritic;
use crate::rl::physics_env::PhysicsFactory;
use crate::rl::ppo::{IterStats, PpoState};
use crate::util::memory::{resident, Resident};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::cell::RefCell;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct BenchMemoryArgs {
    /// Iterations to run.
    #[arg(long, default_value_t = 300)]
    pub iterations: usize,
    /// The iteration whose peak the last one is compared with.
    #[arg(long, default_value_t = 10)]
    pub early: usize,
    /// Environments (default: the quick config's 8).
    #[arg(long)]
    pub envs: Option<usize>,
    /// Steps per environment and iteration (default: the quick config's 256).
    #[arg(long)]
    pub timesteps: Option<usize>,
    /// Where the robots and the run go (default: a temporary directory,
    /// removed afterwards). Must not exist yet.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize, Debug)]
pub struct MemoryReport {
    pub iterations: usize,
    pub num_envs: usize,
    pub timesteps: usize,
    pub early_iteration: usize,
    pub early: Resident,
    pub end: Resident,
    /// (end.peak − early.peak) / early.peak, in percent.
    pub peak_growth_pct: f64,
    pub wall_s: f64,
}

/// `FreshStart` that reads resident memory after two iterations.
struct Probe {
    early: usize,
    last: usize,
    marks: RefCell<Vec<(usize, Resident)>>,
}

impl RunStart for Probe {
    fn init<B: Backend>(
        &self,
        b: &B,
        cfg: &Config,
        hfield_dim: usize,
        obs_dim: usize,
        robots: usize,
    ) -> Result<(ActorCritic<B>, PpoState)> {
        FreshStart.init(b, cfg, hfield_dim, obs_dim, robots)
    }

    fn iteration_done(&self, s: &IterStats) {
        if s.iteration == self.early || s.iteration == self.last {
            if let Ok(r) = resident() {
                self.marks.borrow_mut().push((s.iteration, r));
            }
        }
    }
}

pub fn measure<F: EnvFactory>(a: &BenchMemoryArgs, factory: &F) -> Result<MemoryReport> {
    if a.early == 0 || a.early >= a.iterations {
        bail!(
            "--early {} must be at least 1 and less than --iterations {}",
            a.early,
            a.iterations
        );
    }
    let mut cfg = Config::parse(
        super::quick::QUICK_FLAT,
        "configs/quick/flat.toml (embedded)",
    )?;
    if let Some(n) = a.envs {
        cfg.ppo.num_envs = n;
    }
    if let Some(t) = a.timesteps {
        cfg.ppo.timesteps = t;
    }
    let rollout = cfg.ppo.num_envs.saturating_mul(cfg.ppo.timesteps);
    cfg.ppo.minibatch = cfg.ppo.minibatch.min(rollout.max(1));
    cfg.ppo.total_env_steps = cfg.ppo.total_env_steps.max(rollout);
    cfg.run.iterations = Some(a.iterations);
    cfg.run.keep_checkpoints = Some(2);
    cfg.validate()
        .context("configs/quick/flat.toml with --envs/--timesteps")?;
    let (dir, temporary) = match &a.out {
        Some(d) => {
            if d.exists() {
                bail!("--out {} already exists", d.display());
            }
            (d.clone(), false)
        }
        None => (
            std::env::temp_dir().join(format!("morphadapt-bench-memory-{}", std::process::id())),
            true,
        ),
    };
    let result = (|| {
        let (robots, _) = super::quick::viable_robots(cfg.env.num_robots, &dir)?;
        let probe = Probe {
            early: a.early,
            last: a.iterations,
            marks: RefCell::new(Vec::new()),
        };
        let layout = RunLayout::new(&dir.join("run"));
        let plan = Plan {
            cfg: cfg.clone(),
            robots,
            resume_from: None,
        };
        let t0 = std::time::Instant::now();
        run_loop::run_on_device(a.device, plan, &layout, factory, &probe, true)?;
        let wall_s = t0.elapsed().as_secs_f64();
        let marks = probe.marks.into_inner();
        let at = |i: usize| {
            marks
                .iter()
                .find(|(j, _)| *j == i)
                .map(|(_, r)| *r)
                .with_context(|| format!("no memory reading after iteration {i}"))
        };
        let (early, end) = (at(a.early)?, at(a.iterations)?);
        Ok(MemoryReport {
            iterations: a.iterations,
            num_envs: cfg.ppo.num_envs,
            timesteps: cfg.ppo.timesteps,
            early_iteration: a.early,
            early,
            end,
            peak_growth_pct: 100.0 * (end.peak_kib as f64 - early.peak_kib as f64)
                / early.peak_kib as f64,
            wall_s,
        })
    })();
    if temporary {
        std::fs::remove_dir_all(&dir).ok();
    }
    result
}

pub fn run(a: &BenchMemoryArgs) -> Result<()> {
    let r = measure(a, &PhysicsFactory)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let mib = |k: u64| k as f64 / 1024.0;
    println!(
        "quick config, {} iterations of {} envs × {} steps in {:.0} s",
        r.iterations, r.num_envs, r.timesteps, r.wall_s
    );
    println!(
        "peak RSS after iteration {}: {:.1} MiB (now {:.1} MiB)",
        r.early_iteration,
        mib(r.early.peak_kib),
        mib(r.early.now_kib)
    );
    println!(
        "peak RSS after iteration {}: {:.1} MiB (now {:.1} MiB)",
        r.iterations,
        mib(r.end.peak_kib),
        mib(r.end.now_kib)
    );
    println!("growth of the peak: {:+.2} %", r.peak_growth_pct);
    Ok(())
}
