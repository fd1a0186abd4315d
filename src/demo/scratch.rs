//! `morphadapt demo --from-scratch`: the main job end to end with nothing
//! but the binary — generate a few training robots with the built-in UNIMAL
//! generator (`exp::quick`), train the quick config (embedded), and print
//! the evaluation of the untrained and the trained policy.

use crate::device::DeviceArg;
use crate::exp::config::Config;
use crate::exp::eval::{eval, EvalOptions, EvalReport};
use crate::exp::pretrain::{pretrain, PretrainOptions};
use crate::exp::quick::{
    viable_robots, viable_robots_from, DEMO_ROBOT_SEED, MIN_LIMBS, QUICK_FLAT, STAND_STEPS,
};
use crate::rl::physics_env::PhysicsFactory;
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Evaluation episodes per robot.
pub const DEMO_EPISODES: usize = 4;

pub struct DemoOptions {
    pub out: Option<PathBuf>,
    pub device: DeviceArg,
    pub iterations: Option<usize>,
    /// Take the robots from this directory instead of the generator.
    pub robots: Option<PathBuf>,
}

pub struct DemoResult {
    pub untrained: EvalReport,
    pub trained: EvalReport,
    pub train_wall_s: f64,
    pub dir: PathBuf,
}

pub fn demo(o: &DemoOptions) -> Result<DemoResult> {
    let cfg = Config::parse(QUICK_FLAT, "configs/quick/flat.toml (embedded)")?;
    let dir = match &o.out {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!(
            "morphadapt-demo-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs())
        )),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let robots = dir.join("robots");
    let n = cfg.env.num_robots.max(1);
    let rule = format!(
        "the first {n} with ≥ {MIN_LIMBS} limbs that stand {STAND_STEPS} steps with zero \
         torques and with random actions"
    );
    match &o.robots {
        None => {
            let (_, tried) = viable_robots(n, &dir)?;
            println!(
                "demo: generated {tried} UNIMAL robots (seed {DEMO_ROBOT_SEED}), kept {rule}: {}",
                robots.display()
            );
        }
        Some(from) => {
            let (_, tried) = viable_robots_from(n, from, &dir)?;
            println!(
                "demo: tried {tried} robots of {}, kept {rule}: {}",
                from.display(),
                robots.display()
            );
        }
    }
    let cfg_path = dir.join("quick-flat.toml");
    crate::util::atomic::write_atomic(&cfg_path, QUICK_FLAT.as_bytes())?;
    let run = dir.join("run");
    println!(
        "demo: training configs/quick/flat.toml ({} iterations of {} envs × {} steps) into {}",
        o.iterations.unwrap_or(cfg.iterations()),
        cfg.ppo.num_envs,
        cfg.ppo.timesteps,
        run.display()
    );
    let s = pretrain(
        &PretrainOptions {
            config: Some(cfg_path),
            robots: Some(robots),
            out: run.clone(),
            device: o.device,
            iterations: o.iterations,
            seed: None,
            checkpoint_every: None,
            keep_checkpoints: None,
            resume: false,
            progress: true,
            physics: Default::default(),
            base: None,
        },
        &PhysicsFactory,
    )?;
    let ev = |ck: PathBuf| {
        eval(
            &EvalOptions {
                checkpoint: ck,
                robots: vec![],
                task: None,
                episodes: DEMO_EPISODES,
                device: o.device,
                seed: 1,
                adapter: None,
                sampled: false,
                physics: Default::default(),
            },
            &PhysicsFactory,
        )
    };
    let untrained = ev(s.init_checkpoint.clone())?;
    let trained = ev(s.final_checkpoint.clone())?;
    println!(
        "\nuntrained policy (init checkpoint), {DEMO_EPISODES} episodes per robot, mean action:"
    );
    print!("{}", untrained.table());
    println!(
        "\ntrained policy ({} iterations, {:.0} s of training):",
        s.iterations, s.train_wall_s
    );
    print!("{}", trained.table());
    println!(
        "\nmean return {:.1} → {:.1} (Δ {:+.1}); run in {}",
        untrained.mean_return,
        trained.mean_return,
        trained.mean_return - untrained.mean_return,
        run.display()
    );
    Ok(DemoResult {
        untrained,
        trained,
        train_wall_s: s.train_wall_s,
        dir,
    })
}
