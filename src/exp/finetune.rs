//! `morphadapt finetune`: a pretrained base adapted to one robot by online
//! PPO, training only what the method names, on the run loop `pretrain`
//! uses (same layout, checkpoints, `--resume`), plus:
//!
//! - `RUN/peft.json`: the method, its options and the trainable counts,
//!   and the base (with its sha256) relative to the run directory;
//! - `RUN/adapter/{init,iter_NNNNNN,final}/`: peft-layout adapters, written
//!   before each checkpoint (every method but e2e and scratch, whose
//!   checkpoints are the full model);
//! - `RUN/eval.json`, written last: the final policy's return on the robot.
//!
//! The base file is read, never written. Its sizes, task, action std and
//! observation statistics carry over; the statistics stay fixed, so step 0
//! acts exactly as the base (with methods that start at it) and an adapter
//! needs no normaliser of its own.

use super::config::Config;
use super::robot_record;
use super::run_loop::{claim_new, refuse_existing, resume_plan};
use super::run_loop::{EnvFactory, Plan, RunLayout, META_TASK};
pub use super::shared::{
    adapter_dir, adopt_base, check_model_section, peft_json, BaseStart, PeftRecord, META_BASE,
    META_BASE_SHA,
};
use super::shared::{checkpoint_physics, episode_returns, list_robots, parse_task, ActionNoise};
use crate::device::{Backend, DeviceArg};
use crate::model::actor_critic::infer_config;
use crate::model::checkpoint::Checkpoint;
use crate::peft::{Counts, Method, MethodOptions};
use crate::rl::device_policy::DevicePolicy;
use crate::rl::state_io;
use crate::util::atomic::write_atomic;
use crate::util::signals::Stopped;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// `configs/finetune/{task}.toml`, embedded.
pub fn default_config(task: &str) -> &'static str {
    match task {
        "variable" => include_str!("../../configs/finetune/variable.toml"),
        "obstacle" => include_str!("../../configs/finetune/obstacle.toml"),
        _ => include_str!("../../configs/finetune/flat.toml"),
    }
}

pub struct FinetuneOptions {
    pub base: Option<PathBuf>,
    pub robot: Option<PathBuf>,
    pub task: Option<String>,
    pub config: Option<PathBuf>,
    pub method: Option<Method>,
    pub options: MethodOptions,
    pub out: PathBuf,
    /// Total env steps (overrides the config's).
    pub steps: Option<usize>,
    pub seed: Option<u64>,
    pub device: DeviceArg,
    pub checkpoint_every: Option<usize>,
    /// Keep only the last K iteration checkpoints and adapters (besides
    /// init and final).
    pub keep_checkpoints: Option<usize>,
    pub resume: bool,
    pub eval_episodes: usize,
    /// Final evaluation at the mean action (default: sampled actions, as
    /// Metamorph evaluates).
    pub eval_deterministic: bool,
    pub progress: bool,
    /// Print the peft line and the result.
    pub verbose: bool,
}

/// `RUN/eval.json`: the finished run's evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    pub return_mean: f64,
    pub return_std: f64,
    pub episodes: usize,
    pub deterministic: bool,
    pub env_steps: usize,
    /// The device that trained and evaluated the run (`Backend::name`:
    /// the adapter, or the CPU with its GEMM): results of one seed agree
    /// bit for bit only on the same kind.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
}

pub fn eval_json(layout: &RunLayout) -> PathBuf {
    layout.root.join("eval.json")
}
/// Whether a TOML text (already parsed once) has the table `name`.
fn has_section(text: &str, name: &str) -> bool {
    toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key(name))
}

struct Setup {
    plan: Plan,
    start: BaseStart,
}

fn setup(o: &FinetuneOptions, layout: &RunLayout) -> Result<Setup> {
    if o.resume {
        let plan = resume_plan(layout, |cfg| {
            if let Some(n) = o.steps {
                cfg.ppo.total_env_steps = n;
            }
            if let Some(k) = o.checkpoint_every {
                cfg.run.checkpoint_every = k;
            }
            if o.keep_checkpoints.is_some() {
                cfg.run.keep_checkpoints = o.keep_checkpoints;
            }
        })?;
        let start = BaseStart::from_run(layout, plan.cfg.seed)?;
        return Ok(Setup { plan, start });
    }
    let base = o.base.as_ref().context("--base is required")?;
    let robot = o.robot.as_ref().context("--robot is required")?;
    let method = o.method.context("--method is required")?;
    if o.eval_episodes == 0 {
        bail!("--eval-episodes must be > 0");
    }
    refuse_existing(layout)?;
    let ck = Checkpoint::load(base)?;
    let mc = infer_config(&ck)?;
    // --task, else the config file's, else the base's, else flat.
    let file_text = match &o.config {
        Some(p) => Some((
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.display().to_string(),
        )),
        None => None,
    };
    let file_task = match &file_text {
        Some((text, origin)) => Some(Config::parse(text, origin)?.env.task),
        None => None,
    };
    let task = o
        .task
        .clone()
        .or(file_task)
        .or_else(|| ck.meta(META_TASK).map(str::to_string))
        .unwrap_or_else(|| "flat".to_string());
    parse_task(&task)?;
    let (text, origin) = file_text.unwrap_or_else(|| {
        (
            default_config(&task).to_string(),
            format!("configs/finetune/{task}.toml (built in)"),
        )
    });
    check_model_section(&text, &origin, &mc)?;
    let mut cfg = Config::parse(&text, &origin)?;
    // a config without [physics] adapts in the physics the base learnt in
    if !has_section(&text, "physics") {
        cfg.physics = checkpoint_physics(&ck)?;
    }
    cfg.env.task = task;
    cfg.env.num_robots = 1;
    adopt_base(&mut cfg, &mc);
    if let Some(s) = o.seed {
        cfg.seed = s;
    }
    if let Some(n) = o.steps {
        cfg.ppo.total_env_steps = n;
        cfg.run.iterations = None;
    }
    if let Some(k) = o.checkpoint_every {
        cfg.run.checkpoint_every = k;
    }
    if o.keep_checkpoints.is_some() {
        cfg.run.keep_checkpoints = o.keep_checkpoints;
    }
    cfg.physics = cfg.physics.explicit();
    cfg.validate()
        .with_context(|| format!("{origin} with the command-line overrides"))?;
    let robots = list_robots(std::slice::from_ref(robot))?;
    if robots.len() != 1 {
        bail!(
            "--robot {}: one robot file, not a directory of {}",
            robot.display(),
            robots.len()
        );
    }
    let spec = o.options.resolve(method, mc.layers)?;
    let mut start = BaseStart::new(base, spec, cfg.seed)?;
    start.eval_episodes = o.eval_episodes;
    start.eval_deterministic = o.eval_deterministic;
    Ok(Setup {
        plan: Plan {
            cfg,
            robots,
            resume_from: None,
        },
        start,
    })
}

/// What `finetune` reports.
#[derive(Debug)]
pub struct FinetuneSummary {
    pub run: PathBuf,
    pub peft: PeftRecord,
    pub eval: EvalRecord,
    pub train_wall_s: f64,
}

pub fn finetune<F: EnvFactory>(o: &FinetuneOptions, factory: &F) -> Result<FinetuneSummary> {
    let layout = RunLayout::new(&o.out);
    if o.resume && eval_json(&layout).exists() {
        let peft: PeftRecord = serde_json::from_slice(&std::fs::read(peft_json(&layout))?)?;
        let eval: EvalRecord = serde_json::from_slice(&std::fs::read(eval_json(&layout))?)
            .with_context(|| format!("{}: malformed", eval_json(&layout).display()))?;
        if o.verbose {
            println!("{} is complete; nothing to do", layout.root.display());
        }
        return Ok(FinetuneSummary {
            run: layout.root.clone(),
            peft,
            eval,
            train_wall_s: 0.0,
        });
    }
    let s = setup(o, &layout)?;
    match crate::device::select::resolve(o.device)? {
        crate::device::Resolved::Cpu => {
            run_on(&crate::reference::CpuBackend::new(), s, &layout, factory, o)
        }
        crate::device::Resolved::Wgpu(a) => {
            run_on(&crate::kernels::GpuBackend::new(a)?, s, &layout, factory, o)
        }
    }
}

fn run_on<B: Backend, F: EnvFactory>(
    b: &B,
    s: Setup,
    layout: &RunLayout,
    factory: &F,
    o: &FinetuneOptions,
) -> Result<FinetuneSummary> {
    let Setup { plan, mut start } = s;
    start.print_counts = o.verbose;
    let robot = plan.robots[0].clone();
    let task = plan.cfg.env.task.clone();
    let seed = plan.cfg.seed;
    let physics = plan.cfg.physics.params();
    let t0 = std::time::Instant::now();
    // the lock is held until eval.json is written
    let (model, obs_norm, env_steps, record, _lock, final_checkpoint) =
        if start.spec.method == Method::ZeroShot {
            let (m, ck) = start.model(b)?;
            if o.verbose {
                eprintln!("{}", Counts::of(&m).line());
            }
            let lock = claim_new(layout)?;
            let record = start.record(&m, &layout.root)?;
            write_atomic(&layout.config(), plan.cfg.to_toml().as_bytes())?;
            let robots = robot_record::entries(&plan.robots, &layout.root)?;
            robot_record::write_run_robots(&layout.root, &robots)?;
            write_atomic(
                &peft_json(layout),
                serde_json::to_string_pretty(&record)?.as_bytes(),
            )?;
            let obs_norm =
                state_io::obs_norm_or_fresh(&ck, m.config().proprio_dim(), plan.cfg.ppo.obs_clip)?;
            (m, obs_norm, 0, record, lock, None)
        } else {
            let (summary, m) = super::run_loop::run(b, plan, layout, factory, &start, o.progress)?;
            let ck = Checkpoint::load(&summary.final_checkpoint)?;
            let obs_norm = state_io::load_state(&ck)?.obs_norm;
            let steps = summary.last.as_ref().map_or(0, |l| l.env_steps);
            let record = start.record(&m, &layout.root)?;
            let fin = summary.final_checkpoint.clone();
            (m, obs_norm, steps, record, summary.lock, Some(fin))
        };
    let train_wall_s = t0.elapsed().as_secs_f64();
    let env = factory.make(
        std::slice::from_ref(&robot),
        &task,
        start.eval_episodes,
        seed ^ 0x6576_616c,
        &physics,
    )?;
    let std = model.std() as f64;
    let mut policy = DevicePolicy::new(b, model);
    let noise = (!start.eval_deterministic).then(|| ActionNoise::new(std, seed));
    let rets = episode_returns(env, &mut policy, &obs_norm, noise).map_err(|e| {
        // a stop during the evaluation: --resume evaluates the final checkpoint
        match e.downcast::<Stopped>() {
            Ok(stop) => anyhow::Error::new(Stopped {
                checkpoint: final_checkpoint.clone(),
                ..stop
            }),
            Err(e) => e,
        }
    })?;
    let n = rets.len() as f64;
    let mean = rets.iter().sum::<f64>() / n;
    let sd = (rets.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    let steps = if env_steps == 0 {
        metrics_env_steps(layout).unwrap_or(0)
    } else {
        env_steps
    };
    let eval = EvalRecord {
        return_mean: mean,
        return_std: sd,
        episodes: rets.len(),
        deterministic: start.eval_deterministic,
        env_steps: steps,
        device: Some(b.name()),
    };
    write_atomic(
        &eval_json(layout),
        serde_json::to_string_pretty(&eval)?.as_bytes(),
    )?;
    if o.verbose {
        println!(
            "{}: return {:.1} ± {:.1} over {} episodes ({}), {} env steps; {}",
            record.method,
            eval.return_mean,
            eval.return_std,
            eval.episodes,
            if eval.deterministic {
                "mean actions"
            } else {
                "sampled actions"
            },
            eval.env_steps,
            layout.root.display()
        );
    }
    Ok(FinetuneSummary {
        run: layout.root.clone(),
        peft: record,
        eval,
        train_wall_s,
    })
}

/// The env steps of the last metrics row (a run resumed after its training).
fn metrics_env_steps(layout: &RunLayout) -> Option<usize> {
    super::metrics::read_rows(&layout.metrics())
        .ok()?
        .last()
        .map(|r| r.env_steps)
}
