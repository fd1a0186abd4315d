//! What pretrain, finetune and eval share beside the run loop
//! (`run_loop`): the robot list and the task of a run, a run's start from
//! a base (`BaseStart`, `RUN/peft.json`, the base's sizes adopted), and the
//! evaluation episodes (`episode_returns`). The three import it and not
//! each other.

use super::config::{Config, PhysicsConfig};
use super::run_loop::{RunLayout, RunStart, META_CONFIG};
use crate::device::Backend;
use crate::model::checkpoint::Checkpoint;
use crate::model::{ActorCritic, Task};
use crate::peft::adapter_file::{sha256_file, AdapterConfig, AdapterDir};
use crate::peft::{self, Counts, Method, MethodSpec};
use crate::rl::env_api::{PolicyApi, VecEnvApi};
use crate::rl::ppo::PpoState;
use crate::rl::state_io;
use crate::util::atomic::write_atomic;
use crate::util::paths::{record_string, relative_to_new};
use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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

pub const META_BASE: &str = "morphadapt.base";
pub const META_BASE_SHA: &str = "morphadapt.base_sha256";

/// `RUN/peft.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PeftRecord {
    pub method: String,
    pub options: serde_json::Value,
    pub trainable_params: usize,
    pub base_params: usize,
    pub trainable_ratio: f64,
    pub base: String,
    pub base_sha256: String,
    /// The whole resolved method (what `--resume` re-applies).
    pub spec: MethodSpec,
    pub eval_episodes: usize,
    pub eval_deterministic: bool,
}

pub fn peft_json(layout: &RunLayout) -> PathBuf {
    layout.root.join("peft.json")
}
pub fn adapter_dir(layout: &RunLayout, tag: &str) -> PathBuf {
    layout.root.join("adapter").join(tag)
}

/// A run's start from a base: the base (or, for scratch, a fresh model of
/// its sizes) with the method applied, and the base's observation
/// statistics.
pub struct BaseStart {
    pub base: PathBuf,
    pub base_sha: String,
    pub spec: MethodSpec,
    pub seed: u64,
    /// Pretrained prefix tokens (`--prefix-init DIR`), by model name.
    pub prefix_tokens: Option<Checkpoint>,
    pub eval_episodes: usize,
    pub eval_deterministic: bool,
    /// Print peft's trainable-parameter line when the run starts.
    pub print_counts: bool,
}

impl BaseStart {
    pub fn new(base: &Path, mut spec: MethodSpec, seed: u64) -> Result<Self> {
        let base = std::fs::canonicalize(base)
            .with_context(|| format!("--base {}: no such file", base.display()))?;
        let base_sha = sha256_file(&base)?;
        let prefix_tokens = match (&spec.method, &spec.prefix_init) {
            (Method::Prefix, peft::spec::PrefixInit::Dir(d)) => {
                let a =
                    AdapterDir::load(Path::new(d)).with_context(|| format!("--prefix-init {d}"))?;
                a.check_base(&base)
                    .with_context(|| format!("--prefix-init {d}: pretrained on another base"))?;
                // absolute, so that the records can name it relative to the run
                let abs = std::fs::canonicalize(d).with_context(|| format!("--prefix-init {d}"))?;
                spec.prefix_init = peft::spec::PrefixInit::Dir(abs.to_string_lossy().into_owned());
                Some(a.tensors)
            }
            _ => None,
        };
        Ok(BaseStart {
            base,
            base_sha,
            spec,
            seed,
            prefix_tokens,
            eval_episodes: 32,
            eval_deterministic: false,
            print_counts: false,
        })
    }

    /// The start a run recorded in its `peft.json` (`--resume`); the base
    /// must still be the file it started from. Its paths are relative to
    /// the run directory; a record with an absolute `base` is from before,
    /// and its prefix directory is as it was given (relative to the working
    /// directory).
    pub fn from_run(layout: &RunLayout, seed: u64) -> Result<Self> {
        let path = peft_json(layout);
        let mut rec: PeftRecord =
            serde_json::from_slice(&std::fs::read(&path).with_context(|| {
                format!(
                    "--resume: {} is not a run from a base (no peft.json)",
                    layout.root.display()
                )
            })?)
            .with_context(|| format!("{}: malformed", path.display()))?;
        let old = Path::new(&rec.base).is_absolute();
        let base = layout.root.join(&rec.base);
        if !old {
            if let peft::spec::PrefixInit::Dir(d) = &rec.spec.prefix_init {
                let d = layout.root.join(d).to_string_lossy().into_owned();
                rec.spec.prefix_init = peft::spec::PrefixInit::Dir(d);
            }
        }
        let mut start = BaseStart::new(&base, rec.spec, seed).with_context(|| {
            format!(
                "{}: base {} (relative to the run directory)",
                path.display(),
                rec.base
            )
        })?;
        if start.base_sha != rec.base_sha256 {
            bail!(
                "--resume: the base {} changed since {} recorded it (base {}): sha256 {} then, {} now",
                start.base.display(),
                path.display(),
                rec.base,
                rec.base_sha256,
                start.base_sha
            );
        }
        start.eval_episodes = rec.eval_episodes;
        start.eval_deterministic = rec.eval_deterministic;
        Ok(start)
    }

    /// The base with the method applied, and the base's checkpoint.
    pub fn model<B: Backend>(&self, b: &B) -> Result<(ActorCritic<B>, Checkpoint)> {
        let (base, ck) = peft::load_model(b, &self.base)?;
        let mut m = if self.spec.method == Method::Scratch {
            ActorCritic::new(b, base.config().clone(), self.seed)?
        } else {
            base
        };
        peft::apply(
            b,
            &mut m,
            &self.spec,
            self.seed,
            self.prefix_tokens.as_ref(),
        )?;
        Ok((m, ck))
    }

    /// `RUN/peft.json` of the run in `run` (which exists): the base and a
    /// prefix directory relative to it.
    pub fn record<B: Backend>(&self, model: &ActorCritic<B>, run: &Path) -> Result<PeftRecord> {
        let c = Counts::of(model);
        let spec = self.recorded_spec(run)?;
        Ok(PeftRecord {
            method: spec.method.name().to_string(),
            options: spec.options_json(),
            trainable_params: c.trainable,
            base_params: c.base,
            trainable_ratio: c.ratio(),
            base: record_string(&relative_to_new(&self.base, run)?),
            base_sha256: self.base_sha.clone(),
            spec,
            eval_episodes: self.eval_episodes,
            eval_deterministic: self.eval_deterministic,
        })
    }

    /// The method with its prefix directory, if any, relative to `run`.
    fn recorded_spec(&self, run: &Path) -> Result<MethodSpec> {
        let mut spec = self.spec.clone();
        // only a prefix reads its directory (`new` made it absolute)
        if let (Method::Prefix, peft::spec::PrefixInit::Dir(d)) = (&spec.method, &spec.prefix_init)
        {
            let rel = record_string(&relative_to_new(Path::new(d), run)?);
            spec.prefix_init = peft::spec::PrefixInit::Dir(rel);
        }
        Ok(spec)
    }

    /// An adapter directory's config; it names the base relative to that
    /// directory (`dir`, which need not exist yet).
    fn adapter_config(&self, has_hfield: bool, dir: &Path) -> Result<AdapterConfig> {
        let base = relative_to_new(&self.base, dir)?;
        Ok(AdapterConfig::new(
            &self.spec,
            Path::new(&record_string(&base)),
            &self.base_sha,
            has_hfield,
        ))
    }
}

impl RunStart for BaseStart {
    fn init<B: Backend>(
        &self,
        b: &B,
        cfg: &Config,
        hfield_dim: usize,
        obs_dim: usize,
        robots: usize,
    ) -> Result<(ActorCritic<B>, PpoState)> {
        let (m, ck) = self.model(b)?;
        let mc = m.config();
        if mc.hfield_dim != hfield_dim {
            bail!(
                "{}: the base reads heightfields of length {}, the {} task gives {hfield_dim}",
                self.base.display(),
                mc.hfield_dim,
                cfg.env.task
            );
        }
        let mut state = PpoState::new(&cfg.ppo, obs_dim, robots);
        let base_norm = state_io::obs_norm_or_fresh(&ck, obs_dim, cfg.ppo.obs_clip)?;
        if base_norm.rms.dim() != obs_dim {
            bail!(
                "{}: its observation statistics have {} features, the task gives {obs_dim}",
                self.base.display(),
                base_norm.rms.dim()
            );
        }
        state.obs_norm = base_norm;
        Ok((m, state))
    }

    fn metadata(&self, layout: &RunLayout) -> Result<Vec<(String, String)>> {
        let spec = self.recorded_spec(&layout.root)?;
        let base = record_string(&relative_to_new(&self.base, &layout.root)?);
        Ok(vec![
            (
                peft::META_PEFT.to_string(),
                serde_json::to_string(&spec).expect("spec serialises"),
            ),
            (META_BASE.to_string(), base),
            (META_BASE_SHA.to_string(), self.base_sha.clone()),
        ])
    }

    fn before_checkpoint<B: Backend>(
        &self,
        b: &B,
        model: &ActorCritic<B>,
        layout: &RunLayout,
        tag: &str,
    ) -> Result<()> {
        if tag == "init" {
            if self.print_counts {
                eprintln!("{}", Counts::of(model).line());
            }
            let rec = serde_json::to_string_pretty(&self.record(model, &layout.root)?)?;
            write_atomic(&peft_json(layout), rec.as_bytes())?;
        }
        if self.spec.method.has_adapter() {
            let dir = adapter_dir(layout, tag);
            let cfg = self.adapter_config(model.config().has_hfield(), &dir)?;
            peft::adapter_file::save(b, model, &cfg, &dir)?;
        }
        Ok(())
    }

    fn remove_beside(&self, layout: &RunLayout, tag: &str) -> Result<()> {
        let dir = adapter_dir(layout, tag);
        match std::fs::remove_dir_all(&dir) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("removing {}", dir.display()))
            }
            _ => Ok(()),
        }
    }
}

/// What a run from a base takes from it: the model sizes, the fixed action
/// std (part of the policy), and the base's fixed observation statistics.
pub fn adopt_base(cfg: &mut Config, base: &crate::model::ModelConfig) {
    cfg.model = base.clone();
    cfg.ppo.action_std = base.std as f64;
    cfg.ppo.update_obs_norm = false;
}

/// Checks a finetune config's `[model]`, if it has one, against the base.
pub fn check_model_section(
    text: &str,
    origin: &str,
    base: &crate::model::ModelConfig,
) -> Result<()> {
    let v: toml::Value = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    let Some(m) = v.get("model").and_then(|m| m.as_table()) else {
        return Ok(());
    };
    let want = toml::Value::try_from(base).expect("model config serialises");
    for (k, given) in m {
        let Some(have) = want.get(k) else { continue };
        // Decoder and heightfield widths follow the task: sizes only.
        if matches!(k.as_str(), "decoder_dims" | "hfield_dim" | "hfield_dims") {
            continue;
        }
        let same = match (given.as_float(), have.as_float()) {
            (Some(a), Some(b)) => (a - b).abs() < 1e-6,
            _ => given == have,
        };
        if !same {
            bail!("{origin}: model.{k} = {given} disagrees with the base's {have}");
        }
    }
    Ok(())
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

/// The physics a checkpoint was trained with: its config's `[physics]`
/// (`fast` for a config written before the section existed); the
/// `default` profile for a checkpoint without a config (`policy init`).
pub fn checkpoint_physics(ck: &Checkpoint) -> Result<PhysicsConfig> {
    match ck.meta(META_CONFIG) {
        Some(text) => PhysicsConfig::of_stored(text, &format!("{} metadata", ck.origin())),
        None => Ok(PhysicsConfig::default()),
    }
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
