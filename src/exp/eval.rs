//! `morphadapt eval`: a checkpoint's policy (with an adapter directory
//! when given) at its mean action, or with sampled actions as Metamorph
//! evaluates; observations normalised with the statistics frozen in the
//! checkpoint; per robot, the mean and std of the return over N episodes.

use super::run_loop::{EnvFactory, RunLayout, META_ROBOTS, META_TASK};
pub use super::shared::{checkpoint_physics, episode_returns, ActionNoise};
use super::shared::{list_robots, robot_name};
use crate::device::{Backend, DeviceArg};
use crate::model::checkpoint::Checkpoint;
use crate::model::ActorCritic;
use crate::rl::device_policy::DevicePolicy;
use crate::rl::state_io;
use crate::sim::physics_config::{PhysicsArgs, PhysicsConfig};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RobotEval {
    pub robot: String,
    pub mean_return: f64,
    pub std_return: f64,
    pub episodes: usize,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EvalReport {
    pub robots: Vec<RobotEval>,
    /// Mean over robots of their mean return.
    pub mean_return: f64,
}

pub struct EvalOptions {
    /// A checkpoint file or a run directory (its final, else latest, checkpoint).
    pub checkpoint: PathBuf,
    /// Empty: the run's own robots.
    pub robots: Vec<PathBuf>,
    /// None: the run's own task.
    pub task: Option<String>,
    pub episodes: usize,
    pub device: DeviceArg,
    pub seed: u64,
    /// An adapter directory applied onto the checkpoint (its base).
    pub adapter: Option<PathBuf>,
    /// Sample actions from N(mu, std²) instead of taking the mean.
    pub sampled: bool,
    /// Changes to the checkpoint's own physics (none: evaluate in it).
    pub physics: PhysicsArgs,
}

pub fn resolve_checkpoint(p: &Path) -> Result<PathBuf> {
    if p.is_dir() {
        let layout = RunLayout::new(p);
        if layout.final_().exists() {
            return Ok(layout.final_());
        }
        return match layout.latest_checkpoint()? {
            Some((c, _)) => Ok(c),
            None => bail!("{} holds no checkpoint", p.display()),
        };
    }
    if !p.exists() {
        bail!("checkpoint {} does not exist", p.display());
    }
    Ok(p.to_path_buf())
}

pub fn eval<F: EnvFactory>(o: &EvalOptions, factory: &F) -> Result<EvalReport> {
    if o.episodes == 0 {
        bail!("--episodes must be > 0");
    }
    let path = resolve_checkpoint(&o.checkpoint)?;
    match crate::device::select::resolve(o.device)? {
        crate::device::Resolved::Cpu => {
            let b = crate::reference::CpuBackend::new();
            eval_on(&b, &path, o, factory)
        }
        crate::device::Resolved::Wgpu(a) => {
            let b = crate::kernels::GpuBackend::new(a)?;
            eval_on(&b, &path, o, factory)
        }
    }
}

fn eval_on<B: Backend, F: EnvFactory>(
    b: &B,
    path: &Path,
    o: &EvalOptions,
    factory: &F,
) -> Result<EvalReport> {
    let EvalSetup {
        model,
        robots,
        task,
        obs_norm,
        physics,
    } = load_eval_setup(b, path, o.adapter.as_deref(), &o.robots, o.task.as_deref())?;
    let physics = o.physics.apply(&physics)?.params();
    let std = model.std() as f64;
    let mut policy = DevicePolicy::new(b, model);
    let mut rows = Vec::new();
    let bar = crate::util::progress::bar(robots.len() as u64, "robots");
    for (k, r) in robots.iter().enumerate() {
        bar.set_message(robot_name(r));
        let env = factory.make(
            std::slice::from_ref(r),
            &task,
            o.episodes,
            o.seed.wrapping_add(k as u64),
            &physics,
        )?;
        let noise = o
            .sampled
            .then(|| ActionNoise::new(std, o.seed.wrapping_add(k as u64)));
        let rets = episode_returns(env, &mut policy, &obs_norm, noise)?;
        let n = rets.len() as f64;
        let mean = rets.iter().sum::<f64>() / n;
        let std = (rets.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        rows.push(RobotEval {
            robot: robot_name(r),
            mean_return: mean,
            std_return: std,
            episodes: rets.len(),
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mean_return = rows.iter().map(|r| r.mean_return).sum::<f64>() / rows.len().max(1) as f64;
    Ok(EvalReport {
        robots: rows,
        mean_return,
    })
}

/// What evaluating a pretrain checkpoint needs: its policy on the device,
/// the robots and task (the run's own unless given) and the observation
/// normaliser frozen in it.
pub struct EvalSetup<B: Backend> {
    pub model: ActorCritic<B>,
    pub robots: Vec<PathBuf>,
    pub task: String,
    pub obs_norm: crate::rl::normalizer::ObsNormalizer,
    /// The physics the checkpoint was trained with.
    pub physics: PhysicsConfig,
}

pub fn load_eval_setup<B: Backend>(
    b: &B,
    path: &Path,
    adapter: Option<&Path>,
    robots: &[PathBuf],
    task: Option<&str>,
) -> Result<EvalSetup<B>> {
    let (model, ck) = crate::peft::load_with_adapter(b, path, adapter)?;
    let task = match task {
        Some(t) => t.to_string(),
        None => ck
            .meta(META_TASK)
            .map(str::to_string)
            .with_context(|| format!("{}: no task in the metadata; give --task", ck.origin()))?,
    };
    // A `policy init` checkpoint has no statistics: identity (with the
    // default clip), as finetune then runs it.
    let obs_norm = state_io::obs_norm_or_fresh(&ck, model.config().proprio_dim(), 10.0)?;
    let physics = checkpoint_physics(&ck)?;
    // last: a checkpoint that cannot be evaluated says why first
    let robots = if robots.is_empty() {
        run_robots(&ck)?
    } else {
        list_robots(robots)?
    };
    Ok(EvalSetup {
        model,
        robots,
        task,
        obs_norm,
        physics,
    })
}

/// The robot files a checkpoint was trained on: its metadata's record,
/// relative to its run directory (`robot_record`) and checked against the
/// recorded sha256s, or an old record's paths as they are.
pub fn run_robots(ck: &Checkpoint) -> Result<Vec<PathBuf>> {
    let s = ck.meta(META_ROBOTS).with_context(|| {
        format!(
            "{}: no robot list in the metadata; give --robots",
            ck.origin()
        )
    })?;
    let origin = format!("{} metadata {META_ROBOTS}", ck.origin());
    let stored = super::robot_record::parse(s, &origin)?;
    let run = ck
        .source
        .as_deref()
        .and_then(super::robot_record::checkpoint_run_dir);
    super::robot_record::resolve(&stored, run.as_deref(), &origin)
}

impl EvalReport {
    pub fn table(&self) -> String {
        let w = self
            .robots
            .iter()
            .map(|r| r.robot.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let mut s = format!(
            "{:w$}  {:>12}  {:>10}  {:>8}\n",
            "robot", "mean return", "std", "episodes"
        );
        for r in &self.robots {
            s.push_str(&format!(
                "{:w$}  {:>12.1}  {:>10.1}  {:>8}\n",
                r.robot, r.mean_return, r.std_return, r.episodes
            ));
        }
        s.push_str(&format!("{:w$}  {:>12.1}\n", "mean", self.mean_return));
        s
    }
}
