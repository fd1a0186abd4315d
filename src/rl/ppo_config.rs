//! The `[ppo]` section of a training config (`exp::config::Config`, which
//! re-exports it): PPO's hyper-parameters with Metamorph's defaults. Unknown
//! keys are refused; `Config::validate` checks the values.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoConfig {
    pub num_envs: usize,
    /// Env steps per environment per iteration.
    pub timesteps: usize,
    /// Total env steps of the run; iterations = total / (num_envs · timesteps).
    pub total_env_steps: usize,
    pub epochs: usize,
    pub minibatch: usize,
    pub lr: f64,
    #[serde(default = "d_adam_eps")]
    pub adam_eps: f64,
    #[serde(default = "d_warmup_iters")]
    pub warmup_iters: usize,
    #[serde(default = "d_warmup_factor")]
    pub warmup_factor: f64,
    #[serde(default = "d_clip")]
    pub clip_eps: f64,
    #[serde(default = "d_clip")]
    pub value_clip_eps: f64,
    #[serde(default = "d_gamma")]
    pub gamma: f64,
    #[serde(default = "d_lambda")]
    pub gae_lambda: f64,
    #[serde(default = "d_value_coef")]
    pub value_coef: f64,
    /// Metamorph: 0 (the loss head has no entropy term; anything else is rejected).
    #[serde(default)]
    pub entropy_coef: f64,
    #[serde(default = "d_max_grad_norm")]
    pub max_grad_norm: f64,
    /// Stop the update when a minibatch's approx KL exceeds this (≤ 0: never).
    /// Metamorph: KL_TARGET_COEF 20 × 0.01.
    #[serde(default = "d_target_kl")]
    pub target_kl: f64,
    /// The fixed policy std.
    #[serde(default = "d_action_std")]
    pub action_std: f64,
    #[serde(default = "d_norm_clip")]
    pub obs_clip: f64,
    #[serde(default = "d_norm_clip")]
    pub reward_clip: f64,
    #[serde(default = "d_true")]
    pub normalize_obs: bool,
    /// Merge each new observation into the statistics (pretraining).
    /// Finetuning keeps the base's statistics fixed, so step 0 acts exactly
    /// as the base and an adapter needs no normaliser of its own.
    #[serde(default = "d_true")]
    pub update_obs_norm: bool,
    #[serde(default = "d_true")]
    pub normalize_reward: bool,
    /// Added to the reward PPO learns from on every step that does not
    /// terminate the episode (a fall, an edge, unstable physics; a time
    /// limit still gets it). Default 0: Metamorph's reward. Episode returns
    /// in the metrics and in `eval` stay the task's reward.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub alive_bonus: f64,
    /// Iterations of uniform robot sampling before the ∝ 1/episode-length one.
    #[serde(default = "d_uniform_iters")]
    pub uniform_sampling_iters: usize,
    /// First iterations whose update trains the critic alone (the actor's
    /// trainable tensors take no step); the lr warm-up starts again when the
    /// actor joins. For finetuning, where a base's critic has never seen the
    /// robot; on the demo robot it did not stop the methods' early drop
    /// (docs/results/demo/README.md). Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub critic_warmup_iters: usize,
}

/// Whether an optional key holds its default (0), which is then not written.
fn is_zero<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}
fn d_adam_eps() -> f64 {
    1e-5
}
fn d_warmup_iters() -> usize {
    5
}
fn d_warmup_factor() -> f64 {
    0.1
}
fn d_clip() -> f64 {
    0.2
}
fn d_gamma() -> f64 {
    0.99
}
fn d_lambda() -> f64 {
    0.95
}
fn d_value_coef() -> f64 {
    0.5
}
fn d_max_grad_norm() -> f64 {
    0.5
}
fn d_target_kl() -> f64 {
    0.2
}
fn d_action_std() -> f64 {
    0.9
}
fn d_norm_clip() -> f64 {
    10.0
}
fn d_true() -> bool {
    true
}
fn d_uniform_iters() -> usize {
    30
}

#[cfg(test)]
pub(crate) mod tests_support {
    use super::PpoConfig;

    /// The `[ppo]` section of `exp::config::tests_support::TINY`.
    pub const TINY: &str = r#"
        num_envs = 2
        timesteps = 8
        total_env_steps = 32
        epochs = 2
        minibatch = 8
        lr = 3e-4
    "#;

    /// `TINY` with the defaults, as `Config::parse` reads it.
    pub fn tiny() -> PpoConfig {
        toml::from_str(TINY).expect("TINY parses")
    }
}
