//! `morphadapt eval`: a checkpoint's policy (with an adapter directory
//! when given) at its mean action, or with sampled actions as Metamorph
//! evaluates; observations normalised with the statistics frozen in the
//! checkpoint; per robot, the mean and std of the return over N episodes.

use super::checkpoint::Checkpoint;
use super::pretrain::{
    list_robots, robot_name, EnvFactory, RunLayout, META_CONFIG, META_ROBOTS, META_TASK,
};
use crate::device::{Backend, DeviceArg};
use crate::model::ActorCritic;
use crate::rl::device_policy::DevicePolicy;
use crate::rl::env_api::{PolicyApi, VecEnvApi};
use crate::rl::state_io;
use crate::sim::physics_config::{PhysicsArgs, PhysicsConfig};
use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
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

/// Gaussian action noise for sampled evaluation, from its own seeded stream.
pub struct ActionNoise {
    std: f64,
    rng: rand_chacha::ChaCha8Rng,
}

impl ActionNoise {
    pub fn new(std: f64, seed: u64) -> Self {
        ActionNoise {
            std,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x6e6f_6973_65),
        }
    }
    fn perturb(&mut self, mu: &mut [f32]) {
        for m in mu {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            *m = (*m as f64 + self.std * z) as f32;
        }
    }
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

/// The physics a checkpoint was trained with: its config's `[physics]`
/// (`fast` for a config written before the section existed); the
/// `default` profile for a checkpoint without a config (`policy init`).
pub fn checkpoint_physics(ck: &Checkpoint) -> Result<PhysicsConfig> {
    match ck.meta(META_CONFIG) {
        Some(text) => PhysicsConfig::of_stored(text, &format!("{} metadata", ck.origin())),
        None => Ok(PhysicsConfig::default()),
    }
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

/// Runs every env to the end of its first episode with the mean action
/// (or sampled ones, with `noise`); returns those episodes' returns (env
/// order).
pub fn episode_returns<E: VecEnvApi, P: PolicyApi>(
    mut env: E,
    policy: &mut P,
    obs_norm: &crate::rl::normalizer::ObsNormalizer,
    mut noise: Option<ActionNoise>,
) -> Result<Vec<f64>> {
    let n = env.num_envs();
    env.set_robot_weights(&vec![1.0 / env.num_robots() as f64; env.num_robots()])?;
    let mut ret: Vec<Option<f64>> = vec![None; n];
    // the time limit ends every episode; this only guards a broken env
    for _ in 0..100_000 {
        if ret.iter().all(Option::is_some) {
            break;
        }
        if let Some(signal) = crate::util::signals::pending() {
            // only a run loop installs the handler: a finetune's evaluation
            return Err(crate::util::signals::Stopped {
                signal,
                checkpoint: None,
            }
            .into());
        }
        let mut obs = env.observe();
        obs_norm.normalize(&mut obs.obs);
        let (mut mu, _) = policy.act(&obs)?;
        if let Some(n) = noise.as_mut() {
            n.perturb(&mut mu);
        }
        let out = env.step(&mu)?;
        for ep in out.episodes {
            if ret[ep.env].is_none() {
                ret[ep.env] = Some(ep.ret);
            }
        }
    }
    ret.into_iter()
        .map(|r| r.context("an evaluation episode never ended"))
        .collect()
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
