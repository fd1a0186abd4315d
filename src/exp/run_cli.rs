//! `morphadapt pretrain|finetune|eval`: argument types and dispatch only.
use super::eval::{eval, EvalOptions};
use super::pretrain::{pretrain, PretrainOptions};
use crate::device::DeviceArg;
use crate::rl::physics_env::PhysicsFactory;
use crate::sim::physics_config::PhysicsArgs;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct PretrainArgs {
    /// The TOML config (not needed with --resume: the run's own is used).
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// A directory of robot .xml files (or one with an xml/ subdirectory).
    #[arg(long, required_unless_present = "resume")]
    pub robots: Option<PathBuf>,
    /// The run directory.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
    pub device: DeviceArg,
    /// Iterations to run (default: ppo.total_env_steps / (num_envs · timesteps)).
    #[arg(long)]
    pub iterations: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Save a checkpoint every K iterations (default: the config's run.checkpoint_every).
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Keep only the last K iteration checkpoints besides init and final
    /// (default: the config's run.keep_checkpoints, else all).
    #[arg(long, value_name = "K")]
    pub keep_checkpoints: Option<usize>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Start from this base: train only a method's tensors over it, frozen
    /// (the paper's second stage: prefix tokens pretrained over the
    /// training robots; `finetune --prefix-init RUN/adapter/final` then
    /// starts from them), or, with `--method e2e`, all of it (a base
    /// continued over other robots).
    #[arg(long, requires = "method")]
    pub base: Option<PathBuf>,
    #[arg(long, value_enum, requires = "base")]
    pub method: Option<crate::peft::Method>,
    #[command(flatten)]
    pub options: crate::peft::MethodOptions,
    /// Changes to the config's [physics] (a new run only: a resumed run
    /// keeps its own).
    #[command(flatten)]
    pub physics: PhysicsArgs,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// A checkpoint file or a run directory (its final checkpoint).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Robot directories or files (default: the run's own robots).
    #[arg(long, num_args = 1..)]
    pub robots: Vec<PathBuf>,
    /// flat | variable | obstacle (default: the run's own task).
    #[arg(long)]
    pub task: Option<String>,
    /// Episodes per robot.
    #[arg(long, default_value_t = 4)]
    pub episodes: usize,
    #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
    pub device: DeviceArg,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// An adapter directory (peft layout) applied onto --checkpoint, its base.
    #[arg(long)]
    pub adapter: Option<PathBuf>,
    /// Sample actions from the policy's Gaussian (as Metamorph evaluates)
    /// instead of taking its mean.
    #[arg(long)]
    pub sampled: bool,
    /// Instead of evaluating: record one episode per robot (actions, torso
    /// path, rewards) as JSON into this file (replay it in MuJoCo with
    /// scripts/replay_mujoco.py); with --json, the episodes' returns as JSON.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// The physics to evaluate in (default: the checkpoint's own).
    #[command(flatten)]
    pub physics: PhysicsArgs,
}

#[derive(clap::Args, Debug)]
pub struct FinetuneArgs {
    /// The pretrained base: a checkpoint of `pretrain` or `policy init`
    /// (read, never written).
    #[arg(long, required_unless_present = "resume")]
    pub base: Option<PathBuf>,
    /// The robot to adapt to (one MJCF file).
    #[arg(long, required_unless_present = "resume")]
    pub robot: Option<PathBuf>,
    /// flat | variable | obstacle (default: the base's task).
    #[arg(long)]
    pub task: Option<String>,
    /// PPO config ([ppo] and [run]; default configs/finetune/TASK.toml, built in).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, value_enum, required_unless_present = "resume")]
    pub method: Option<crate::peft::Method>,
    #[command(flatten)]
    pub options: crate::peft::MethodOptions,
    /// The run directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Total env steps (default: the config's ppo.total_env_steps).
    #[arg(long)]
    pub steps: Option<usize>,
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
    pub device: DeviceArg,
    /// Save a checkpoint (and adapter) every K iterations.
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Keep only the last K iteration checkpoints and adapters besides init
    /// and final (default: the config's run.keep_checkpoints, else all).
    #[arg(long, value_name = "K")]
    pub keep_checkpoints: Option<usize>,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Episodes of the final evaluation.
    #[arg(long, default_value_t = 32)]
    pub eval_episodes: usize,
    /// Evaluate at the mean action instead of sampled actions.
    #[arg(long)]
    pub eval_deterministic: bool,
}

pub fn run_finetune(a: &FinetuneArgs) -> Result<()> {
    super::finetune::finetune(
        &super::finetune::FinetuneOptions {
            base: a.base.clone(),
            robot: a.robot.clone(),
            task: a.task.clone(),
            config: a.config.clone(),
            method: a.method,
            options: a.options.clone(),
            out: a.out.clone(),
            steps: a.steps,
            seed: a.seed,
            device: a.device,
            checkpoint_every: a.checkpoint_every,
            keep_checkpoints: a.keep_checkpoints,
            resume: a.resume,
            eval_episodes: a.eval_episodes,
            eval_deterministic: a.eval_deterministic,
            progress: true,
            verbose: true,
        },
        &PhysicsFactory,
    )
    .map(|_| ())
}

pub fn run_pretrain(a: &PretrainArgs) -> Result<()> {
    let s = pretrain(
        &PretrainOptions {
            config: a.config.clone(),
            robots: a.robots.clone(),
            out: a.out.clone(),
            device: a.device,
            iterations: a.iterations,
            seed: a.seed,
            checkpoint_every: a.checkpoint_every,
            keep_checkpoints: a.keep_checkpoints,
            resume: a.resume,
            progress: true,
            physics: a.physics.clone(),
            base: match (&a.base, a.method) {
                (Some(b), Some(m)) => Some((b.clone(), m, a.options.clone())),
                _ => None,
            },
        },
        &PhysicsFactory,
    )?;
    println!(
        "trained {} iterations in {:.0} s; final checkpoint {}",
        s.iterations,
        s.train_wall_s,
        s.final_checkpoint.display()
    );
    Ok(())
}

pub fn run_eval(a: &EvalArgs) -> Result<()> {
    if let Some(out) = &a.trace {
        let eps = super::trace::trace(&super::trace::TraceOptions {
            checkpoint: a.checkpoint.clone(),
            robots: a.robots.clone(),
            task: a.task.clone(),
            device: a.device,
            seed: a.seed,
            out: out.clone(),
            physics: a.physics.clone(),
        })?;
        if a.json {
            let episodes: Vec<_> = eps
                .iter()
                .map(|e| {
                    serde_json::json!({"robot": e.robot, "return": e.ret, "steps": e.len,
                                       "terminated": e.terminated})
                })
                .collect();
            let j = serde_json::json!({"trace": out, "episodes": episodes});
            println!("{}", serde_json::to_string_pretty(&j)?);
            return Ok(());
        }
        for e in &eps {
            println!(
                "{}: return {:.1} over {} steps{}",
                e.robot,
                e.ret,
                e.len,
                if e.terminated { " (terminated)" } else { "" }
            );
        }
        println!("trace written to {}", out.display());
        return Ok(());
    }
    let rep = eval(
        &EvalOptions {
            checkpoint: a.checkpoint.clone(),
            robots: a.robots.clone(),
            task: a.task.clone(),
            episodes: a.episodes,
            device: a.device,
            seed: a.seed,
            adapter: a.adapter.clone(),
            sampled: a.sampled,
            physics: a.physics.clone(),
        },
        &PhysicsFactory,
    )?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rep)?);
    } else {
        print!("{}", rep.table());
    }
    Ok(())
}
