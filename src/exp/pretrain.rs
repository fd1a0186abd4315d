//! `morphadapt pretrain`: PPO over many robots from a fresh model, or, with
//! `--base` and a method, from a base: the method's tensors over it frozen
//! (the paper's pretrained prefixes) or, with e2e, all of it. On the run
//! loop of `run_loop`.

use super::config::Config;
pub use super::run_loop::{
    checkpoint_iteration, EnvFactory, Plan, RunLayout, RunStart, RunSummary, META_CONFIG,
    META_ITERATION, META_ROBOTS, META_TASK,
};
use super::run_loop::{refuse_existing, resume_plan};
use super::shared::{adopt_base, check_model_section, peft_json, BaseStart};
pub use super::shared::{list_robots, parse_task, robot_name};
use crate::device::{Backend, DeviceArg};
use crate::model::ActorCritic;
use crate::peft::Method;
use crate::rl::ppo::PpoState;
use anyhow::{bail, Context, Result};
use std::path::PathBuf;

pub struct PretrainOptions {
    /// Required for a new run; a resumed run uses RUN/config.toml.
    pub config: Option<PathBuf>,
    /// Required for a new run.
    pub robots: Option<PathBuf>,
    pub out: PathBuf,
    pub device: DeviceArg,
    pub iterations: Option<usize>,
    pub seed: Option<u64>,
    pub checkpoint_every: Option<usize>,
    /// Keep only the last K iteration checkpoints (besides init and final).
    pub keep_checkpoints: Option<usize>,
    pub resume: bool,
    /// Draw the progress bar (hidden anyway when stderr is not a terminal).
    pub progress: bool,
    /// Changes to the config's `[physics]` (new runs only).
    pub physics: crate::sim::physics_config::PhysicsArgs,
    /// Train a method's tensors over a frozen base instead of a fresh model
    /// (the paper's pretrained prefix tokens).
    pub base: Option<(PathBuf, crate::peft::Method, crate::peft::MethodOptions)>,
}

pub type PretrainSummary = RunSummary;

/// A new pretraining run's model: Metamorph's init from the config's seed.
pub struct FreshStart;

impl RunStart for FreshStart {
    fn init<B: Backend>(
        &self,
        b: &B,
        cfg: &Config,
        hfield_dim: usize,
        obs_dim: usize,
        robots: usize,
    ) -> Result<(ActorCritic<B>, PpoState)> {
        let mut mc = cfg.model.clone();
        mc.set_task(parse_task(&cfg.env.task)?, hfield_dim)?;
        mc.std = cfg.ppo.action_std as f32;
        let m = ActorCritic::<B>::new(b, mc, cfg.seed)?;
        Ok((m, PpoState::new(&cfg.ppo, obs_dim, robots)))
    }
}

fn plan(o: &PretrainOptions, layout: &RunLayout) -> Result<Plan> {
    if o.resume && !o.physics.is_empty() {
        bail!("--physics/--physics-set with --resume: a resumed run keeps the physics it was trained with");
    }
    if o.resume {
        return resume_plan(layout, |cfg| {
            if let Some(n) = o.iterations {
                cfg.run.iterations = Some(n);
            }
            if let Some(k) = o.checkpoint_every {
                cfg.run.checkpoint_every = k;
            }
            if o.keep_checkpoints.is_some() {
                cfg.run.keep_checkpoints = o.keep_checkpoints;
            }
        });
    }
    let cfg_path = o.config.as_ref().context("--config is required")?;
    let robots_dir = o.robots.as_ref().context("--robots is required")?;
    let mut cfg = Config::load(cfg_path)?;
    if let Some(s) = o.seed {
        cfg.seed = s;
    }
    if let Some(n) = o.iterations {
        cfg.run.iterations = Some(n);
    }
    if let Some(k) = o.checkpoint_every {
        cfg.run.checkpoint_every = k;
    }
    if o.keep_checkpoints.is_some() {
        cfg.run.keep_checkpoints = o.keep_checkpoints;
    }
    cfg.physics = o.physics.apply(&cfg.physics)?;
    cfg.validate()
        .with_context(|| format!("{} with the command-line overrides", cfg_path.display()))?;
    let mut robots = list_robots(std::slice::from_ref(robots_dir))?;
    if cfg.env.num_robots > 0 {
        if robots.len() < cfg.env.num_robots {
            bail!(
                "{}: env.num_robots = {} but {} holds {} robots",
                cfg_path.display(),
                cfg.env.num_robots,
                robots_dir.display(),
                robots.len()
            );
        }
        robots.truncate(cfg.env.num_robots);
    }
    refuse_existing(layout)?;
    Ok(Plan {
        cfg,
        robots,
        resume_from: None,
    })
}

pub fn pretrain<F: EnvFactory>(o: &PretrainOptions, factory: &F) -> Result<PretrainSummary> {
    let layout = RunLayout::new(&o.out);
    let from_base = o.base.is_some() || (o.resume && peft_json(&layout).exists());
    if !from_base {
        let p = plan(o, &layout)?;
        return super::run_loop::run_on_device(
            o.device,
            p,
            &layout,
            factory,
            &FreshStart,
            o.progress,
        );
    }
    let mut p = plan(o, &layout)?;
    let start = match &o.base {
        Some((base, method, options)) if !o.resume => {
            let ck = crate::model::checkpoint::Checkpoint::load(base)?;
            let mc = crate::model::actor_critic::infer_config(&ck)?;
            if let Some(cfg_path) = &o.config {
                let text = std::fs::read_to_string(cfg_path)
                    .with_context(|| format!("reading {}", cfg_path.display()))?;
                check_model_section(&text, &cfg_path.display().to_string(), &mc)?;
            }
            adopt_base(&mut p.cfg, &mc);
            p.cfg.validate()?;
            let spec = options.resolve(*method, mc.layers)?;
            // e2e continues the base; scratch and zero-shot have nothing of it to train
            match spec.method {
                Method::Scratch => bail!(
                    "pretrain --base --method scratch: a fresh model is pretrain without --base"
                ),
                Method::ZeroShot => bail!(
                    "pretrain --base --method zero-shot trains nothing: evaluate the base with \
                     `eval --checkpoint`"
                ),
                _ => {}
            }
            BaseStart::new(base, spec, p.cfg.seed)?
        }
        _ => BaseStart::from_run(&layout, p.cfg.seed)?,
    };
    super::run_loop::run_on_device(o.device, p, &layout, factory, &start, o.progress)
}
