//! Training configuration (TOML). Every section denies unknown keys, so a
//! typo is an error naming the key and the file instead of a silent default.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use crate::model::config::ModelConfig;
pub use crate::rl::ppo_config::PpoConfig;
pub use crate::sim::physics_config::PhysicsConfig;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Free text shown in reports.
    #[serde(default)]
    pub name: String,
    #[serde(default = "default_seed")]
    pub seed: u64,
    pub env: EnvConfig,
    /// The model sizes (the model's own section type; the decoder and
    /// heightfield encoder follow from the task). A finetune config may
    /// leave it out: the base's sizes are used.
    #[serde(default)]
    pub model: ModelConfig,
    pub ppo: PpoConfig,
    #[serde(default)]
    pub run: RunConfig,
    /// The simulator's settings (`default` profile unless given). A run
    /// writes it out in full (`PhysicsConfig::explicit`) into its config.
    #[serde(default)]
    pub physics: PhysicsConfig,
}

fn default_seed() -> u64 {
    1
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// "flat", "variable" or "obstacle".
    pub task: String,
    /// How many robots of `--robots DIR` to train on (sorted by name; 0 = all).
    #[serde(default)]
    pub num_robots: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Save iter_NNNNNN.safetensors every this many iterations.
    #[serde(default = "d_checkpoint_every")]
    pub checkpoint_every: usize,
    /// Run this many iterations instead of total_env_steps / (num_envs · timesteps)
    /// (the lr schedule spans them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    /// Keep only the last K iteration checkpoints (with, for a run from a
    /// base, their adapter directories) besides init and final; None: all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_checkpoints: Option<usize>,
    /// Never prune the iteration checkpoints whose iteration is a multiple
    /// of this: the snapshots a scaling curve is evaluated on
    /// (`scripts/scaling_eval.sh`); None: prune as keep_checkpoints says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_every: Option<usize>,
}

fn d_checkpoint_every() -> usize {
    10
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            checkpoint_every: d_checkpoint_every(),
            iterations: None,
            keep_checkpoints: None,
            keep_every: None,
        }
    }
}

pub const TASKS: [&str; 3] = ["flat", "variable", "obstacle"];

/// Largest width of any model dimension a config may ask for (the paper's
/// widest is 1024); with [`MAX_MODEL_LAYERS`] it keeps the parameter count
/// from overflowing.
pub const MAX_MODEL_DIM: usize = 1 << 16;
pub const MAX_MODEL_LAYERS: usize = 256;
/// 2^31 parameters: 8 GiB of f32 weights, before Adam's moments.
pub const MAX_MODEL_PARAMS: usize = 1 << 31;

impl Config {
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let cfg: Config = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        cfg.validate()
            .with_context(|| format!("{origin}: invalid config"))?;
        Ok(cfg)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a config always serialises")
    }

    pub fn validate(&self) -> Result<()> {
        let p = &self.ppo;
        if !TASKS.contains(&self.env.task.as_str()) {
            bail!("env.task = {:?}: want one of {TASKS:?}", self.env.task);
        }
        for (key, v) in [
            ("num_envs", p.num_envs),
            ("timesteps", p.timesteps),
            ("total_env_steps", p.total_env_steps),
            ("epochs", p.epochs),
            ("minibatch", p.minibatch),
        ] {
            if v == 0 {
                bail!("ppo.{key} = 0: must be > 0");
            }
        }
        let rollout = p
            .num_envs
            .checked_mul(p.timesteps)
            .with_context(|| "ppo.num_envs · ppo.timesteps overflows")?;
        // (key, value, lowest allowed, whether the lowest is allowed, highest)
        for (key, v, lo, lo_ok, hi) in [
            ("lr", p.lr, 0.0, false, f64::INFINITY),
            ("adam_eps", p.adam_eps, 0.0, false, f64::INFINITY),
            ("warmup_factor", p.warmup_factor, 0.0, false, 1.0),
            ("clip_eps", p.clip_eps, 0.0, false, f64::INFINITY),
            (
                "value_clip_eps",
                p.value_clip_eps,
                0.0,
                false,
                f64::INFINITY,
            ),
            ("gamma", p.gamma, 0.0, true, 1.0),
            ("gae_lambda", p.gae_lambda, 0.0, true, 1.0),
            ("value_coef", p.value_coef, 0.0, true, f64::INFINITY),
            ("max_grad_norm", p.max_grad_norm, 0.0, false, f64::INFINITY),
            ("action_std", p.action_std, 0.0, false, f64::INFINITY),
            ("obs_clip", p.obs_clip, 0.0, false, f64::INFINITY),
            ("reward_clip", p.reward_clip, 0.0, false, f64::INFINITY),
            ("alive_bonus", p.alive_bonus, 0.0, true, f64::INFINITY),
        ] {
            let above = if lo_ok { v >= lo } else { v > lo };
            if !(v.is_finite() && above && v <= hi) {
                let low = if lo_ok { "≥" } else { ">" };
                let high = if hi.is_finite() {
                    format!(" and ≤ {hi}")
                } else {
                    String::new()
                };
                bail!("ppo.{key} = {v}: must be finite, {low} {lo}{high}");
            }
        }
        if !p.target_kl.is_finite() {
            bail!("ppo.target_kl = {}: must be finite", p.target_kl);
        }
        if p.minibatch > rollout {
            bail!(
                "ppo.minibatch = {} is larger than a rollout (num_envs·timesteps = {rollout})",
                p.minibatch,
            );
        }
        if p.total_env_steps < rollout {
            bail!(
                "ppo.total_env_steps = {} is less than one iteration (num_envs·timesteps = {rollout})",
                p.total_env_steps
            );
        }
        if p.entropy_coef != 0.0 {
            bail!(
                "ppo.entropy_coef = {}: only 0 is supported (Metamorph's; the std is fixed)",
                p.entropy_coef
            );
        }
        if self.model.heads == 0 || self.model.d_model % self.model.heads != 0 {
            bail!("model.d_model must be a multiple of model.heads");
        }
        if self.run.checkpoint_every == 0 {
            bail!("run.checkpoint_every must be > 0");
        }
        if self.run.keep_checkpoints == Some(0) {
            bail!(
                "run.keep_checkpoints = 0: must be > 0 (the last iteration checkpoint is what \
                 --resume continues from)"
            );
        }
        if let Some(k) = self.run.keep_every {
            if k == 0 || k % self.run.checkpoint_every != 0 {
                bail!(
                    "run.keep_every = {k}: must be a positive multiple of run.checkpoint_every ({}), \
                     or no snapshot would ever be written",
                    self.run.checkpoint_every
                );
            }
        }
        if self.run.iterations == Some(0) {
            bail!("run.iterations must be > 0");
        }
        self.model.validate()?;
        self.check_model_size()?;
        self.physics.validate()?;
        Ok(())
    }

    /// Sizes far past any trained model are a typo, refused here rather than
    /// met as an allocation failure (an abort) when the model is built.
    fn check_model_size(&self) -> Result<()> {
        let m = &self.model;
        let mut dims = vec![
            ("d_model", m.d_model),
            ("ff", m.ff),
            ("max_limbs", m.max_limbs),
            ("limb_obs", m.limb_obs),
            ("act_per_limb", m.act_per_limb),
            ("hfield_dim", m.hfield_dim),
        ];
        dims.extend(m.decoder_dims.iter().map(|&d| ("decoder_dims", d)));
        dims.extend(m.hfield_dims.iter().map(|&d| ("hfield_dims", d)));
        for (k, v) in dims {
            if v > MAX_MODEL_DIM {
                bail!("model.{k} = {v}: more than {MAX_MODEL_DIM}");
            }
        }
        if m.layers > MAX_MODEL_LAYERS
            || m.decoder_dims.len() > MAX_MODEL_LAYERS
            || m.hfield_dims.len() > MAX_MODEL_LAYERS
        {
            bail!("model: more than {MAX_MODEL_LAYERS} layers");
        }
        let n = m.param_count();
        if n > MAX_MODEL_PARAMS {
            bail!("model: {n} parameters, more than {MAX_MODEL_PARAMS}");
        }
        Ok(())
    }

    /// Iterations of the whole run.
    pub fn iterations(&self) -> usize {
        self.run
            .iterations
            .unwrap_or(self.ppo.total_env_steps / (self.ppo.num_envs * self.ppo.timesteps))
    }
}

#[cfg(test)]
pub(crate) mod tests_support {
    /// A tiny valid config for unit tests.
    pub const TINY: &str = r#"
        seed = 3
        [env]
        task = "flat"
        [model]
        d_model = 32
        layers = 1
        heads = 2
        ff = 64
        [ppo]
        num_envs = 2
        timesteps = 8
        total_env_steps = 32
        epochs = 2
        minibatch = 8
        lr = 3e-4
    "#;
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::tests_support::TINY as GOOD;

    #[test]
    fn tiny_ppo_section_is_rl_tiny() {
        let cfg = Config::parse(GOOD, "tiny").unwrap();
        assert_eq!(cfg.ppo, crate::rl::ppo_config::tests_support::tiny());
    }

    #[test]
    fn parses_with_metamorph_defaults() {
        let c = Config::parse(GOOD, "good.toml").unwrap();
        assert_eq!(c.iterations(), 2);
        assert_eq!(c.ppo.gamma, 0.99);
        assert_eq!(c.ppo.target_kl, 0.2);
        let back = Config::parse(&c.to_toml(), "round").unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn unknown_key_names_key_and_file() {
        let bad = GOOD.replace("epochs = 2", "epochs = 2\nepohcs = 3");
        let e = format!("{:#}", Config::parse(&bad, "configs/x.toml").unwrap_err());
        assert!(e.contains("epohcs") && e.contains("configs/x.toml"), "{e}");
    }

    #[test]
    fn physics_section_parses_and_round_trips() {
        use crate::sim::physics_params::{JointLimits, PhysicsParams};
        let c = Config::parse(GOOD, "good.toml").unwrap();
        assert_eq!(c.physics.params(), PhysicsParams::default());
        let text = format!(
            "{GOOD}\n[physics]\nprofile = \"fast\"\nsubsteps = 2\njoint_limits = \"soft\"\n"
        );
        let c = Config::parse(&text, "p.toml").unwrap();
        let p = c.physics.params();
        assert_eq!(p.substeps, 2);
        assert_eq!(p.joint_limits, JointLimits::Soft);
        assert_eq!(p.solver_iterations, PhysicsParams::fast().solver_iterations);
        let mut e = c.clone();
        e.physics = e.physics.explicit();
        let back = Config::parse(&e.to_toml(), "round").unwrap();
        assert_eq!(back, e);
        assert_eq!(back.physics.params(), p);
    }

    #[test]
    fn physics_errors_name_key_and_file() {
        let e = Config::parse(&format!("{GOOD}\n[physics]\nsubstep = 2\n"), "cfg/p.toml");
        let e = format!("{:#}", e.unwrap_err());
        assert!(e.contains("substep") && e.contains("cfg/p.toml"), "{e}");
        let e = Config::parse(
            &format!("{GOOD}\n[physics]\nsolver_iterations = 0\n"),
            "cfg/p.toml",
        );
        let e = format!("{:#}", e.unwrap_err());
        assert!(
            e.contains("physics.solver_iterations") && e.contains("cfg/p.toml"),
            "{e}"
        );
        let e = Config::parse(
            &format!("{GOOD}\n[physics]\nprofile = \"slow\"\n"),
            "cfg/p.toml",
        );
        let e = format!("{:#}", e.unwrap_err());
        assert!(e.contains("slow") && e.contains("cfg/p.toml"), "{e}");
    }

    #[test]
    fn bad_values_are_errors() {
        let e = Config::parse(&GOOD.replace("\"flat\"", "\"moon\""), "f.toml").unwrap_err();
        assert!(format!("{e:#}").contains("env.task"));
        let e = Config::parse(&GOOD.replace("minibatch = 8", "minibatch = 99"), "f.toml");
        assert!(format!("{:#}", e.unwrap_err()).contains("ppo.minibatch"));
    }

    #[test]
    fn the_alive_bonus_is_off_unless_set_and_unwritten_when_off() {
        let c = Config::parse(GOOD, "good.toml").unwrap();
        assert_eq!(c.ppo.alive_bonus, 0.0);
        assert!(!c.to_toml().contains("alive_bonus"));
        let on = GOOD.replace("minibatch = 8", "minibatch = 8\nalive_bonus = 0.5");
        let c = Config::parse(&on, "on.toml").unwrap();
        assert_eq!(c.ppo.alive_bonus, 0.5);
        assert_eq!(Config::parse(&c.to_toml(), "round").unwrap(), c);
        let bad = GOOD.replace("minibatch = 8", "minibatch = 8\nalive_bonus = -1");
        let e = format!("{:#}", Config::parse(&bad, "bad.toml").unwrap_err());
        assert!(
            e.contains("ppo.alive_bonus = -1") && e.contains("bad.toml"),
            "{e}"
        );
    }

    #[test]
    fn the_critic_warmup_is_off_unless_set_and_unwritten_when_off() {
        // unwritten when off: configs of runs made before the key read the same
        let c = Config::parse(GOOD, "good.toml").unwrap();
        assert_eq!(c.ppo.critic_warmup_iters, 0);
        assert!(!c.to_toml().contains("critic_warmup_iters"));
        let on = GOOD.replace("minibatch = 8", "minibatch = 8\ncritic_warmup_iters = 3");
        let c = Config::parse(&on, "on.toml").unwrap();
        assert_eq!(c.ppo.critic_warmup_iters, 3);
        assert_eq!(Config::parse(&c.to_toml(), "round").unwrap(), c);
        let bad = GOOD.replace("minibatch = 8", "minibatch = 8\ncritic_warmup_iters = -1");
        let e = format!("{:#}", Config::parse(&bad, "bad.toml").unwrap_err());
        assert!(
            e.contains("critic_warmup_iters") && e.contains("bad.toml"),
            "{e}"
        );
    }
}
