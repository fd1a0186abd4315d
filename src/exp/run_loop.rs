//! The run loop `pretrain` and `finetune` share: one run directory layout,
//! checkpoints that hold everything a resume needs, atomic writes, and the
//! PPO iteration loop with its metrics rows and progress bar. What differs
//! between the two is how a new run gets its model and PPO state, and what
//! it writes beside each checkpoint: a `RunStart`.
//!
//! RUN/config.toml (the effective config), RUN/robots.json (each robot by a
//! path relative to RUN and its sha256: `robot_record`), RUN/metrics.jsonl
//! (one row per iteration), RUN/checkpoints/{init, iter_NNNNNN, final}.safetensors.
//! A checkpoint holds the model, Adam's moments, PPO's carried state
//! (normalisers, robot sampler, iteration), the environments' full state
//! and the observation PPO acts on next (see `rl::state_io`), and, as
//! metadata, the config, the robot list and the task (and the start's own
//! entries), so `eval` and `--resume` need nothing else.
//!
//! `--resume` from a checkpoint goes on bit for bit as the run would have
//! without the stop (same metrics rows apart from timing, same tensors).
//! A checkpoint written before the environment state was saved still
//! resumes, with a warning: its environments start fresh episodes from a
//! seed derived from (seed, iteration), so the run differs from an
//! uninterrupted one from there on.
//!
//! One process per run: RUN/.lock (`util::run_lock`) is taken when a new
//! run's directory is created and, on `--resume`, once the checkpoint has
//! loaded, before anything is written. SIGTERM and SIGINT (`util::signals`)
//! are requests to stop: the iteration in progress finishes, its checkpoint
//! is written and the run returns [`Stopped`] (exit 143 / 130). A checkpoint
//! whose tensors hold a NaN or an infinity is never written.
//! `run.keep_checkpoints = K` keeps the last K iteration checkpoints (and
//! what `RunStart` writes beside them) besides init and final;
//! `run.keep_every = E` also keeps every iteration checkpoint whose
//! iteration is a multiple of E (a scaling curve's snapshots).

use super::config::{Config, PhysicsConfig};
use super::metrics::{MetricsLog, MetricsRow};
use super::robot_record;
use crate::device::Backend;
use crate::model::checkpoint::Checkpoint;
use crate::model::ActorCritic;
use crate::rl::device_policy::DevicePolicy;
pub use crate::rl::env_api::EnvFactory;
use crate::rl::env_api::{ObsBatch, VecEnvApi};
use crate::rl::ppo::{IterStats, Ppo, PpoState};
use crate::rl::state_io;
use crate::util::atomic::write_atomic;
use crate::util::run_lock::{RunLock, LOCK_FILE};
use crate::util::signals::{self, Stopped};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub const META_CONFIG: &str = "morphadapt.config";
pub const META_ROBOTS: &str = "morphadapt.robots";
pub const META_TASK: &str = "morphadapt.task";
pub const META_ITERATION: &str = "morphadapt.iteration";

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

    /// The iteration checkpoints `iter_*.safetensors` present, by iteration.
    pub fn iteration_checkpoints(&self) -> Vec<(usize, PathBuf)> {
        let mut out = Vec::new();
        if let Ok(rd) = std::fs::read_dir(self.checkpoints()) {
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().to_string();
                if let Some(n) = name
                    .strip_prefix("iter_")
                    .and_then(|s| s.strip_suffix(".safetensors"))
                {
                    if let Ok(i) = n.parse() {
                        out.push((i, e.path()));
                    }
                }
            }
        }
        out.sort();
        out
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
        for (i, p) in self.iteration_checkpoints() {
            consider(p, i);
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

/// The env seed of a (re)start at `iteration`. A resume from a checkpoint
/// with environment state overwrites the envs with it; one without gets
/// fresh but reproducible environments.
pub fn env_seed(seed: u64, iteration: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (iteration as u64)
}

/// What a run is: its effective config and robots, and where it starts.
pub struct Plan {
    pub cfg: Config,
    pub robots: Vec<PathBuf>,
    /// The checkpoint to resume from and its iteration (None: a new run).
    pub resume_from: Option<(PathBuf, usize)>,
}

/// How a new run gets its model and PPO state, and what it adds to every
/// checkpoint (pretrain: a fresh model; finetune: a base with a method).
pub trait RunStart {
    /// The model and PPO state of iteration 0. `hfield_dim` and `obs_dim`
    /// are the environment's observation widths.
    fn init<B: Backend>(
        &self,
        b: &B,
        cfg: &Config,
        hfield_dim: usize,
        obs_dim: usize,
        robots: usize,
    ) -> Result<(ActorCritic<B>, PpoState)>;

    /// Metadata written into every checkpoint of the run in `layout`
    /// (paths in it relative to the run directory).
    fn metadata(&self, _layout: &RunLayout) -> Result<Vec<(String, String)>> {
        Ok(Vec::new())
    }

    /// Called before each checkpoint is written (`tag`: `init`,
    /// `iter_NNNNNN`, `final`), with the model that checkpoint holds:
    /// whatever must exist beside it is written first, so a checkpoint
    /// never lacks it.
    fn before_checkpoint<B: Backend>(
        &self,
        _b: &B,
        _model: &ActorCritic<B>,
        _layout: &RunLayout,
        _tag: &str,
    ) -> Result<()> {
        Ok(())
    }

    /// Removes what `before_checkpoint` wrote for `tag`: its checkpoint is
    /// being pruned (`run.keep_checkpoints`). Called before the checkpoint
    /// file itself is removed, so an interrupted prune is finished by the
    /// next one.
    fn remove_beside(&self, _layout: &RunLayout, _tag: &str) -> Result<()> {
        Ok(())
    }

    /// Called after each iteration, once its metrics row and checkpoint (if
    /// any) are written.
    fn iteration_done(&self, _stats: &IterStats) {}
}

/// What a finished run reports.
#[derive(Debug)]
pub struct RunSummary {
    pub run: PathBuf,
    pub config: Config,
    pub robots: Vec<PathBuf>,
    pub iterations: usize,
    pub final_checkpoint: PathBuf,
    pub init_checkpoint: PathBuf,
    pub train_wall_s: f64,
    pub last: Option<IterStats>,
    /// RUN/.lock, held until the summary is dropped (finetune's evaluation
    /// runs under it).
    pub lock: RunLock,
}

/// The plan of `--resume`: the run's own config (with `adjust`'s
/// command-line overrides) and robots, from its latest checkpoint.
pub fn resume_plan(layout: &RunLayout, adjust: impl FnOnce(&mut Config)) -> Result<Plan> {
    let mut cfg = Config::load(&layout.config())
        .with_context(|| format!("--resume: {} is not a run directory", layout.root.display()))?;
    // a config written before [physics] existed ran the fast profile
    let cfg_text = std::fs::read_to_string(layout.config())
        .with_context(|| format!("reading {}", layout.config().display()))?;
    cfg.physics = PhysicsConfig::of_stored(&cfg_text, &layout.config().display().to_string())?;
    let planned = cfg.iterations();
    adjust(&mut cfg);
    if cfg.iterations() != planned {
        // the cosine learning rate spans the whole run
        eprintln!(
            "warning: the run's length changes from {planned} to {} iterations: the \
             learning-rate schedule changes with it, so the run will differ from one \
             started with {} iterations",
            cfg.iterations(),
            cfg.iterations()
        );
    }
    cfg.validate()
        .with_context(|| format!("{}", layout.config().display()))?;
    let from = layout.latest_checkpoint()?;
    let Some((ck_path, _)) = &from else {
        bail!(
            "--resume: {} has no checkpoint",
            layout.checkpoints().display()
        );
    };
    check_physics(&cfg.physics, &layout.config(), ck_path)?;
    // after the checkpoint: a run that cannot resume says why first
    let robots = super::robot_record::load_run_robots(&layout.root)?;
    Ok(Plan {
        cfg,
        robots,
        resume_from: from,
    })
}

/// Refuses to resume when the run's config states other physics than the
/// checkpoint was trained with (an edited config.toml).
fn check_physics(physics: &PhysicsConfig, config: &Path, checkpoint: &Path) -> Result<()> {
    let ck = Checkpoint::load(checkpoint)?;
    let Some(text) = ck.meta(META_CONFIG) else {
        return Ok(());
    };
    let trained = PhysicsConfig::of_stored(text, &format!("{} metadata", ck.origin()))?;
    if trained.params() != physics.params() {
        bail!(
            "--resume: {} states physics ({}) but {} was trained with ({}); a run keeps its physics",
            config.display(),
            physics.describe(),
            checkpoint.display(),
            trained.describe()
        );
    }
    Ok(())
}

/// `run` on the backend `device` resolves to.
pub fn run_on_device<F: EnvFactory, S: RunStart>(
    device: crate::device::DeviceArg,
    p: Plan,
    layout: &RunLayout,
    factory: &F,
    start: &S,
    progress: bool,
) -> Result<RunSummary> {
    match crate::device::select::resolve(device)? {
        crate::device::Resolved::Cpu => {
            let b = crate::reference::CpuBackend::new();
            run(&b, p, layout, factory, start, progress).map(|(s, _)| s)
        }
        crate::device::Resolved::Wgpu(a) => {
            let b = crate::kernels::GpuBackend::new(a)?;
            run(&b, p, layout, factory, start, progress).map(|(s, _)| s)
        }
    }
}

/// Refuses to start a new run where one (or anything else) already is. A
/// lone `.lock` is not a run: a process killed before it wrote anything
/// left it (the new run takes it over), or a run is starting there (the
/// lock refuses the new one, naming its PID).
pub fn refuse_existing(layout: &RunLayout) -> Result<()> {
    let root = &layout.root;
    let occupied = root.is_file()
        || std::fs::read_dir(root)
            .map(|d| d.flatten().any(|e| e.file_name() != LOCK_FILE))
            .unwrap_or(false);
    if occupied {
        bail!(
            "{} already holds a run or other files (use --resume to continue a run, or another --out)",
            root.display()
        );
    }
    Ok(())
}

/// Creates a new run's directory and takes its lock, then checks again
/// that the directory holds no run (one may have started there since
/// `refuse_existing`).
pub fn claim_new(layout: &RunLayout) -> Result<RunLock> {
    std::fs::create_dir_all(&layout.root)
        .with_context(|| format!("creating {}", layout.root.display()))?;
    let lock = RunLock::acquire(&layout.root)?;
    refuse_existing(layout)?;
    Ok(lock)
}

/// What the environments carry into a checkpoint: their state (None when
/// the env cannot save it) and PPO's pending observation.
struct EnvSide<'a> {
    env: Option<Vec<u8>>,
    pending_obs: Option<&'a ObsBatch>,
}

/// Everything a checkpoint names besides the model and PPO's state.
struct RunMeta<'a, S> {
    cfg: &'a Config,
    /// The robots' record (`robot_record::metadata_value`).
    robots: &'a str,
    start: &'a S,
    layout: &'a RunLayout,
}

fn save_checkpoint<B: Backend, S: RunStart>(
    b: &B,
    model: &ActorCritic<B>,
    state: &PpoState,
    env: EnvSide<'_>,
    meta: &RunMeta<'_, S>,
    path: &Path,
) -> Result<()> {
    let tag = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let (cfg, robots) = (meta.cfg, meta.robots);
    let mut ck = model.to_checkpoint(b);
    model.adam_to_checkpoint(b, &mut ck);
    state_io::save_state(state, &mut ck);
    // checked before anything of this checkpoint (its adapter) is written
    if let Some((name, i, v)) = ck.first_non_finite() {
        bail!(
            "refusing to write {}: tensor {name} holds {v} at index {i} after iteration {} \
             (the update made the weights non-finite: lower ppo.lr, or check the base); \
             the last checkpoint written is kept",
            path.display(),
            state.iteration
        );
    }
    meta.start.before_checkpoint(b, model, meta.layout, &tag)?;
    if let Some(bytes) = env.env {
        state_io::save_env_state(&mut ck, bytes, env.pending_obs);
    }
    ck.set_metadata(META_CONFIG, cfg.to_toml());
    ck.set_metadata(META_ROBOTS, robots);
    ck.set_metadata(META_TASK, cfg.env.task.clone());
    ck.set_metadata(META_ITERATION, state.iteration.to_string());
    for (k, v) in meta.start.metadata(meta.layout)? {
        ck.set_metadata(&k, v);
    }
    ck.save(path)
}

/// A checkpoint of the run in progress: the model, PPO's state and the
/// environments' state with PPO's pending observation.
fn save_training_checkpoint<B: Backend, E: VecEnvApi, S: RunStart>(
    b: &B,
    ppo: &Ppo<E, DevicePolicy<'_, B>>,
    meta: &RunMeta<'_, S>,
    path: &Path,
) -> Result<()> {
    let side = EnvSide {
        env: ppo.env.save_state()?,
        pending_obs: ppo.pending_obs(),
    };
    save_checkpoint(b, &ppo.policy.model, &ppo.state, side, meta, path)
}

/// Removes all but the last `keep` iteration checkpoints (and what the
/// start wrote beside them); a file that cannot be removed is a warning.
fn prune_checkpoints<S: RunStart>(
    layout: &RunLayout,
    start: &S,
    keep: Option<usize>,
    keep_every: Option<usize>,
) {
    let Some(keep) = keep else { return };
    let all = layout.iteration_checkpoints();
    let old = all.len().saturating_sub(keep);
    let snapshot = |i: usize| keep_every.is_some_and(|e| i % e == 0);
    for (_, p) in all[..old].iter().filter(|(i, _)| !snapshot(*i)) {
        let tag = p
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let removed = start.remove_beside(layout, &tag).and_then(|()| {
            std::fs::remove_file(p).with_context(|| format!("removing {}", p.display()))
        });
        if let Err(e) = removed {
            eprintln!("warning: pruning old checkpoints (run.keep_checkpoints = {keep}): {e:#}");
        }
    }
}

/// Runs (or resumes) the plan to its last iteration and writes the final
/// checkpoint; returns the trained model with the summary.
pub fn run<B: Backend, F: EnvFactory, S: RunStart>(
    b: &B,
    p: Plan,
    layout: &RunLayout,
    factory: &F,
    start: &S,
    progress: bool,
) -> Result<(RunSummary, ActorCritic<B>)> {
    let Plan {
        mut cfg,
        robots,
        resume_from,
    } = p;
    // the run states its physics in full, whatever the profiles become
    cfg.physics = cfg.physics.explicit();
    let iterations = cfg.iterations();
    let start_iter = resume_from.as_ref().map_or(0, |(_, i)| *i);
    // from here a stop signal waits for a checkpoint
    signals::install()?;
    let mut env = factory.make(
        &robots,
        &cfg.env.task,
        cfg.ppo.num_envs,
        env_seed(cfg.seed, start_iter),
        &cfg.physics.params(),
    )?;
    let probe = env.observe();
    let hfield_dim = probe.hfield.len() / probe.n.max(1);
    let obs_dim = probe.obs.len() / probe.n.max(1);

    let (model, state, pending_obs, lock, record) = match &resume_from {
        Some((path, _)) => {
            let (mut m, ck) = crate::peft::load_model(b, path)?;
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
            // taken once the checkpoint has loaded: a bad one leaves the
            // directory as it was
            let lock = RunLock::acquire(&layout.root)?;
            // an old run's robots.json stays as it is; its new checkpoints
            // name the robots in the new form
            let record = robot_record::entries(&robots, &layout.root)?;
            (m, state, pending, lock, record)
        }
        None => {
            let (m, s) = start.init(b, &cfg, hfield_dim, obs_dim, robots.len())?;
            let lock = claim_new(layout)?;
            write_atomic(&layout.config(), cfg.to_toml().as_bytes())?;
            let record = robot_record::entries(&robots, &layout.root)?;
            robot_record::write_run_robots(&layout.root, &record)?;
            let side = EnvSide {
                env: env.save_state()?,
                pending_obs: None,
            };
            let robots_meta = robot_record::metadata_value(&record);
            let meta = RunMeta {
                cfg: &cfg,
                robots: &robots_meta,
                start,
                layout,
            };
            save_checkpoint(b, &m, &s, side, &meta, &layout.init())?;
            (m, s, None, lock, record)
        }
    };
    let robots_meta = robot_record::metadata_value(&record);
    if resume_from.is_some() {
        // the resumed run starts from the checkpoint: keep the config it was written with
        write_atomic(&layout.config(), cfg.to_toml().as_bytes())?;
    }

    let meta = RunMeta {
        cfg: &cfg,
        robots: &robots_meta,
        start,
        layout,
    };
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
    let keep = cfg.run.keep_checkpoints;
    if let Some(signal) = signals::pending() {
        // came while the run was set up: what it starts from is on disk
        let checkpoint = match &resume_from {
            Some((p, _)) => p.clone(),
            None => layout.init(),
        };
        bar.abandon();
        return Err(Stopped {
            signal,
            checkpoint: Some(checkpoint),
        }
        .into());
    }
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
            nonfinite_updates: s.nonfinite_updates,
            fps,
            wall_s: wall0 + t0.elapsed().as_secs_f64(),
        })?;
        // a stop (SIGTERM, SIGINT) after the last iteration lets the run finish
        let stop = signals::pending().filter(|_| s.iteration < iterations);
        let due = s.iteration % cfg.run.checkpoint_every == 0 || stop.is_some();
        if due && s.iteration < iterations {
            save_training_checkpoint(b, &ppo, &meta, &layout.iter(s.iteration))?;
            prune_checkpoints(layout, start, keep, cfg.run.keep_every);
        }
        start.iteration_done(&s);
        if let Some(signal) = stop {
            bar.abandon();
            return Err(Stopped {
                signal,
                checkpoint: Some(layout.iter(s.iteration)),
            }
            .into());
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
    save_training_checkpoint(b, &ppo, &meta, &layout.final_())?;
    let summary = RunSummary {
        run: layout.root.clone(),
        config: cfg.clone(),
        robots: robots.clone(),
        iterations,
        final_checkpoint: layout.final_(),
        init_checkpoint: layout.init(),
        train_wall_s: t0.elapsed().as_secs_f64(),
        last,
        lock,
    };
    Ok((summary, ppo.policy.model))
}
