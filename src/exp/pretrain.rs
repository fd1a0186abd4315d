//! `morphadapt pretrain`: PPO over many robots, with a run directory that
//! survives a crash.
//!
//! RUN/config.toml (the effective config), RUN/robots.json, RUN/metrics.jsonl
//! (one row per iteration), RUN/checkpoints/{init, iter_NNNNNN, final}.safetensors.
//! A checkpoint holds the model, Adam's moments, PPO's carried state
//! (normalisers, robot sampler, iteration), the environments' full state
//! and the observation PPO acts on next (see `rl::state_io`), and, as
//! metadata, the config, the robot list and the task, so `eval` and
//! `--resume` need nothing else. Every file is written atomically.
//!
//! `--resume` from a checkpoint goes on bit for bit as the run would have
//! without the stop (same metrics rows apart from timing, same tensors).
//! A checkpoint written before the environment state was saved still
//! resumes, with a warning: its environments start fresh episodes from a
//! seed derived from (seed, iteration), so the run differs from an
//! uninterrupted one from there on.

use super::checkpoint::Checkpoint;
use super::config::Config;
use super::metrics::{MetricsLog, MetricsRow};
use crate::device::{Backend, DeviceArg};
use crate::model::{ActorCritic, Task};
use crate::rl::device_policy::DevicePolicy;
use crate::rl::env_api::{ObsBatch, VecEnvApi};
use crate::rl::ppo::{IterStats, Ppo, PpoState};
use crate::rl::state_io;
use crate::util::atomic::write_atomic;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub const META_CONFIG: &str = "morphadapt.config";
pub const META_ROBOTS: &str = "morphadapt.robots";
pub const META_TASK: &str = "morphadapt.task";
pub const META_ITERATION: &str = "morphadapt.iteration";

/// Builds the vectorised environment a run trains or evaluates on.
pub trait EnvFactory {
    type Env: VecEnvApi;
    fn make(&self, robots: &[PathBuf], task: &str, num_envs: usize, seed: u64)
        -> Result<Self::Env>;
}

/// Where a run keeps its files.
#[derive(Clone, Debug)]
pub struct RunLayout {
    pub root: PathBuf,
}

impl RunLayout {
    pub fn new(root: &Path) -> Self {
        RunLayout {
            root: root.to_path_buf(),
        }
    }
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }
    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    pub fn robots(&self) -> PathBuf {
        self.root.join("robots.json")
    }
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }
    pub fn init(&self) -> PathBuf {
        self.checkpoints().join("init.safetensors")
    }
    pub fn iter(&self, i: usize) -> PathBuf {
        self.checkpoints().join(format!("iter_{i:06}.safetensors"))
    }
    pub fn final_(&self) -> PathBuf {
        self.checkpoints().join("final.safetensors")
    }

    /// The checkpoint with the most iterations done, and that count
    /// (final, then iter_*, then init).
    pub fn latest_checkpoint(&self) -> Result<Option<(PathBuf, usize)>> {
        let mut best: Option<(PathBuf, usize)> = None;
        let mut consider = |p: PathBuf, i: usize| {
            if best.as_ref().is_none_or(|(_, b)| i > *b) {
                best = Some((p, i));
            }
        };
        if self.init().exists() {
            consider(self.init(), 0);
        }
        if let Ok(rd) = std::fs::read_dir(self.checkpoints()) {
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().to_string();
                if let Some(n) = name
                    .strip_prefix("iter_")
                    .and_then(|s| s.strip_suffix(".safetensors"))
                {
                    if let Ok(i) = n.parse() {
                        consider(e.path(), i);
                    }
                }
            }
        }
        if self.final_().exists() {
            let ck = Checkpoint::load(&self.final_())?;
            consider(self.final_(), checkpoint_iteration(&ck)?);
        }
        Ok(best)
    }
}

pub fn checkpoint_iteration(ck: &Checkpoint) -> Result<usize> {
    let s = ck
        .meta(META_ITERATION)
        .with_context(|| format!("{}: no metadata {META_ITERATION}", ck.origin()))?;
    s.parse()
        .with_context(|| format!("{}: metadata {META_ITERATION} = {s:?}", ck.origin()))
}

/// Robot files: a directory's `*.xml` (or its `xml/` subdirectory's, the
/// shared UNIMAL layout), sorted by name, or the files themselves.
pub fn list_robots(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let dir = if p.join("xml").is_dir() {
                p.join("xml")
            } else {
                p.clone()
            };
            let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
                .with_context(|| format!("reading robot directory {}", dir.display()))?
                .flatten()
                .map(|e| e.path())
                .filter(|f| f.extension().is_some_and(|x| x == "xml"))
                .collect();
            v.sort();
            if v.is_empty() {
                bail!("robot directory {} holds no .xml files", dir.display());
            }
            out.extend(v);
        } else if p.is_file() {
            out.push(p.clone());
        } else {
            bail!("robot path {} does not exist", p.display());
        }
    }
    Ok(out
        .into_iter()
        .map(|p| std::fs::canonicalize(&p).unwrap_or(p))
        .collect())
}

pub fn robot_name(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| p.display().to_string())
}

pub fn parse_task(s: &str) -> Result<Task> {
    match s {
        "flat" => Ok(Task::Flat),
        "variable" => Ok(Task::Variable),
        "obstacle" => Ok(Task::Obstacle),
        _ => bail!("unknown task {s:?} (flat | variable | obstacle)"),
    }
}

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
    pub resume: bool,
    /// Draw the progress bar (hidden anyway when stderr is not a terminal).
    pub progress: bool,
}

#[derive(Debug)]
pub struct PretrainSummary {
    pub run: PathBuf,
    pub config: Config,
    pub robots: Vec<PathBuf>,
    pub iterations: usize,
    pub final_checkpoint: PathBuf,
    pub init_checkpoint: PathBuf,
    pub train_wall_s: f64,
    pub last: Option<IterStats>,
}

/// What a run is: its effective config and robots, and where it starts.
struct Plan {
    cfg: Config,
    robots: Vec<PathBuf>,
    resume_from: Option<(PathBuf, usize)>,
}

fn plan(o: &PretrainOptions, layout: &RunLayout) -> Result<Plan> {
    if o.resume {
        let cfg = Config::load(&layout.config()).with_context(|| {
            format!("--resume: {} is not a run directory", layout.root.display())
        })?;
        let robots: Vec<PathBuf> = serde_json::from_slice(
            &std::fs::read(layout.robots())
                .with_context(|| format!("reading {}", layout.robots().display()))?,
        )
        .with_context(|| format!("{}: not a list of robot paths", layout.robots().display()))?;
        let mut cfg = cfg;
        let planned = cfg.iterations();
        if let Some(n) = o.iterations {
            cfg.run.iterations = Some(n);
        }
        if cfg.iterations() != planned {
            // the cosine learning rate spans the whole run
            eprintln!(
                "warning: --iterations {} changes the run's length from {planned}: the \
                 learning-rate schedule changes with it, so the run will differ from one \
                 started with {} iterations",
                cfg.iterations(),
                cfg.iterations()
            );
        }
        if let Some(k) = o.checkpoint_every {
            cfg.run.checkpoint_every = k;
        }
        cfg.validate()
            .with_context(|| format!("{}", layout.config().display()))?;
        let from = layout.latest_checkpoint()?;
        if from.is_none() {
            bail!(
                "--resume: {} has no checkpoint",
                layout.checkpoints().display()
            );
        }
        return Ok(Plan {
            cfg,
            robots,
            resume_from: from,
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
    if layout.metrics().exists() || layout.init().exists() {
        bail!(
            "{} already holds a run (use --resume to continue it, or another --out)",
            layout.root.display()
        );
    }
    Ok(Plan {
        cfg,
        robots,
        resume_from: None,
    })
}

/// The env seed of a (re)start at `iteration`. A resume from a checkpoint
/// with environment state overwrites the envs with it; one without gets
/// fresh but reproducible environments.
fn env_seed(seed: u64, iteration: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (iteration as u64)
}

pub fn pretrain<F: EnvFactory>(o: &PretrainOptions, factory: &F) -> Result<PretrainSummary> {
    let layout = RunLayout::new(&o.out);
    let p = plan(o, &layout)?;
    match crate::device::select::resolve(o.device)? {
        crate::device::Resolved::Cpu => {
            let b = crate::reference::CpuBackend::new();
            train(&b, p, &layout, factory, o.progress)
        }
        crate::device::Resolved::Wgpu(a) => {
            let b = crate::kernels::GpuBackend::new(a)?;
            train(&b, p, &layout, factory, o.progress)
        }
    }
}

/// What the environments carry into a checkpoint: their state (None when
/// the env cannot save it) and PPO's pending observation.
struct EnvSide<'a> {
    env: Option<Vec<u8>>,
    pending_obs: Option<&'a ObsBatch>,
}

#[allow(clippy::too_many_arguments)]
fn save_checkpoint<B: Backend>(
    b: &B,
    model: &ActorCritic<B>,
    state: &PpoState,
    env: EnvSide<'_>,
    cfg: &Config,
    robots: &[PathBuf],
    path: &Path,
) -> Result<()> {
    let mut ck = model.to_checkpoint(b);
    model.adam_to_checkpoint(b, &mut ck);
    state_io::save_state(state, &mut ck);
    if let Some(bytes) = env.env {
        state_io::save_env_state(&mut ck, bytes, env.pending_obs);
    }
    ck.set_metadata(META_CONFIG, cfg.to_toml());
    ck.set_metadata(META_ROBOTS, serde_json::to_string(robots)?);
    ck.set_metadata(META_TASK, cfg.env.task.clone());
    ck.set_metadata(META_ITERATION, state.iteration.to_string());
    ck.save(path)
}

/// A checkpoint of the run in progress: the model, PPO's state and the
/// environments' state with PPO's pending observation.
fn save_training_checkpoint<B: Backend, E: VecEnvApi>(
    b: &B,
    ppo: &Ppo<E, DevicePolicy<'_, B>>,
    cfg: &Config,
    robots: &[PathBuf],
    path: &Path,
) -> Result<()> {
    let side = EnvSide {
        env: ppo.env.save_state()?,
        pending_obs: ppo.pending_obs(),
    };
    save_checkpoint(b, &ppo.policy.model, &ppo.state, side, cfg, robots, path)
}

fn train<B: Backend, F: EnvFactory>(
    b: &B,
    p: Plan,
    layout: &RunLayout,
    factory: &F,
    progress: bool,
) -> Result<PretrainSummary> {
    let Plan {
        cfg,
        robots,
        resume_from,
    } = p;
    let iterations = cfg.iterations();
    let start_iter = resume_from.as_ref().map_or(0, |(_, i)| *i);
    let mut env = factory.make(
        &robots,
        &cfg.env.task,
        cfg.ppo.num_envs,
        env_seed(cfg.seed, start_iter),
    )?;
    let probe = env.observe();
    let hfield_dim = probe.hfield.len() / probe.n.max(1);
    let obs_dim = probe.obs.len() / probe.n.max(1);

    let (model, state, pending_obs) = match &resume_from {
        Some((path, _)) => {
            let (mut m, ck) = ActorCritic::<B>::load(b, path)?;
            m.adam_from_checkpoint(b, &ck)?;
            let state = state_io::load_state(&ck)?;
            let pending = match state_io::load_env_state(&ck)? {
                Some(r) => {
                    env.load_state(&r.env).with_context(|| {
                        format!("{}: restoring the environments", path.display())
                    })?;
                    r.pending_obs
                }
                None => {
                    let msg = format!(
                        "{} holds no environment state (written by an older morphadapt, or \
                         by an env that cannot save it): the environments start fresh \
                         episodes, so the resumed run will differ from an uninterrupted one",
                        path.display()
                    );
                    log::warn!("{msg}");
                    eprintln!("warning: {msg}");
                    None
                }
            };
            (m, state, pending)
        }
        None => {
            let mut mc = cfg.model.clone();
            mc.set_task(parse_task(&cfg.env.task)?, hfield_dim)?;
            mc.std = cfg.ppo.action_std as f32;
            let m = ActorCritic::<B>::new(b, mc, cfg.seed)?;
            let s = PpoState::new(&cfg.ppo, obs_dim, robots.len());
            std::fs::create_dir_all(&layout.root)
                .with_context(|| format!("creating {}", layout.root.display()))?;
            write_atomic(&layout.config(), cfg.to_toml().as_bytes())?;
            write_atomic(
                &layout.robots(),
                serde_json::to_string_pretty(&robots)?.as_bytes(),
            )?;
            let side = EnvSide {
                env: env.save_state()?,
                pending_obs: None,
            };
            save_checkpoint(b, &m, &s, side, &cfg, &robots, &layout.init())?;
            (m, s, None)
        }
    };
    if resume_from.is_some() {
        // the resumed run starts from the checkpoint: keep the config it was written with
        write_atomic(&layout.config(), cfg.to_toml().as_bytes())?;
    }

    let mut metrics = MetricsLog::open(&layout.metrics())?;
    metrics.truncate_after(state.iteration)?;
    let wall0 = metrics.rows().last().map_or(0.0, |r| r.wall_s);

    let mut ppo = Ppo::new(
        cfg.ppo.clone(),
        cfg.seed,
        iterations,
        env,
        DevicePolicy::new(b, model),
        state,
    )?;
    ppo.set_pending_obs(pending_obs);
    let bar = if progress {
        indicatif::ProgressBar::new(iterations as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} iter {pos}/{len} {msg} [{elapsed_precise}]",
        )
        .expect("valid template"),
    );
    bar.set_position(ppo.state.iteration as u64);
    let t0 = Instant::now();
    let mut last = None;
    let mut last_return: Option<f64> = None;
    while ppo.state.iteration < iterations {
        let ti = Instant::now();
        let s = ppo.iteration()?;
        let dt = ti.elapsed().as_secs_f64();
        let fps = (cfg.ppo.num_envs * cfg.ppo.timesteps) as f64 / dt;
        last_return = s.mean_return.or(last_return);
        metrics.append(MetricsRow {
            iteration: s.iteration,
            env_steps: s.env_steps,
            mean_return: s.mean_return,
            mean_ep_len: s.mean_ep_len,
            pi_loss: s.pi_loss,
            val_loss: s.val_loss,
            approx_kl: s.approx_kl,
            grad_norm: s.grad_norm,
            lr: s.lr,
            fps,
            wall_s: wall0 + t0.elapsed().as_secs_f64(),
        })?;
        if s.iteration % cfg.run.checkpoint_every == 0 && s.iteration < iterations {
            save_training_checkpoint(b, &ppo, &cfg, &robots, &layout.iter(s.iteration))?;
        }
        bar.set_position(s.iteration as u64);
        bar.set_message(format!(
            "steps {} | {:.0} steps/s | mean return {}",
            s.env_steps,
            fps,
            last_return.map_or("-".into(), |r| format!("{r:.1}"))
        ));
        last = Some(s);
    }
    bar.finish();
    save_training_checkpoint(b, &ppo, &cfg, &robots, &layout.final_())?;
    Ok(PretrainSummary {
        run: layout.root.clone(),
        config: cfg,
        robots,
        iterations,
        final_checkpoint: layout.final_(),
        init_checkpoint: layout.init(),
        train_wall_s: t0.elapsed().as_secs_f64(),
        last,
    })
}
