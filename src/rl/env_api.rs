//! What PPO needs from a vectorised environment and from a policy on a
//! device: two narrow traits, implemented for the real `VecEnv` and
//! `ActorCritic` in `physics_env.rs` and `device_policy.rs`, and by toy
//! stand-ins in tests; and `EnvFactory`, which builds the environment a run
//! trains or evaluates on (`physics_env.rs`, `toy_env.rs`).

use crate::sim::physics_params::PhysicsParams;
use anyhow::Result;
use std::path::PathBuf;

/// A batch of observations, host side, each field `[n, width]` row-major.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObsBatch {
    pub n: usize,
    /// Proprioceptive features `[n, 12·52]` (padded slots 0).
    pub obs: Vec<f32>,
    /// `[n, 12]`, 1.0 = no limb.
    pub obs_mask: Vec<f32>,
    /// `[n, 24]`, 1.0 = no joint.
    pub act_mask: Vec<f32>,
    /// `[n, H]`, empty on flat terrain.
    pub hfield: Vec<f32>,
}

impl ObsBatch {
    /// The rows at `rows`, in that order.
    pub fn select(&self, rows: &[usize]) -> ObsBatch {
        let pick = |v: &[f32]| -> Vec<f32> {
            if self.n == 0 || v.is_empty() {
                return Vec::new();
            }
            let w = v.len() / self.n;
            rows.iter()
                .flat_map(|&r| v[r * w..(r + 1) * w].iter().copied())
                .collect()
        };
        ObsBatch {
            n: rows.len(),
            obs: pick(&self.obs),
            obs_mask: pick(&self.obs_mask),
            act_mask: pick(&self.act_mask),
            hfield: pick(&self.hfield),
        }
    }
}

/// An episode that ended during a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub env: usize,
    pub robot: usize,
    /// Sum of the raw (unnormalised) rewards.
    pub ret: f64,
    pub len: usize,
}

/// What one step of all environments returns (finished envs already reset).
#[derive(Clone, Debug, Default)]
pub struct StepOut {
    pub reward: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// The last observation of each truncated env (for the bootstrap), with
    /// the env indices it belongs to, in `final_envs` order.
    pub final_envs: Vec<usize>,
    pub final_obs: ObsBatch,
    pub episodes: Vec<Episode>,
}

pub trait VecEnvApi {
    fn num_envs(&self) -> usize;
    fn num_robots(&self) -> usize;
    /// The current observation of every env.
    fn observe(&self) -> ObsBatch;
    /// `act [N, 24]`; the env clips it to the joint range itself.
    fn step(&mut self, act: &[f32]) -> Result<StepOut>;
    /// Reset-time robot probabilities (normalised).
    fn set_robot_weights(&mut self, w: &[f64]) -> Result<()>;
    /// Every env's full state (episodes in progress, RNG streams, physics,
    /// terrain) as bytes, so that `load_state` on an env built with the same
    /// robots, task and env count goes on bit for bit. None: this env
    /// cannot save its state (a resume then starts fresh episodes).
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        Ok(None)
    }
    /// Restores what `save_state` wrote.
    fn load_state(&mut self, _bytes: &[u8]) -> Result<()> {
        anyhow::bail!("this environment cannot restore a saved state")
    }
}

/// Builds the vectorised environment a run trains or evaluates on.
pub trait EnvFactory {
    type Env: VecEnvApi;
    fn make(
        &self,
        robots: &[PathBuf],
        task: &str,
        num_envs: usize,
        seed: u64,
        physics: &PhysicsParams,
    ) -> Result<Self::Env>;
}

/// PPO loss scalars of one minibatch.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossScalars {
    pub loss: f64,
    pub pi_loss: f64,
    pub val_loss: f64,
    pub approx_kl: f64,
}

/// Hyper-parameters of one gradient step.
#[derive(Clone, Copy, Debug)]
pub struct StepConfig {
    pub loss: crate::device::backend::PpoLossConfig,
    pub adam: crate::device::backend::AdamConfig,
}

/// The policy on its device.
pub trait PolicyApi {
    /// `(mu [n, 24], val [n])`: one upload of the batch, one download of each.
    fn act(&mut self, obs: &ObsBatch) -> Result<(Vec<f32>, Vec<f32>)>;
    /// Forward + backward of the PPO loss on a minibatch; the gradients stay
    /// on the device until `apply_gradients`.
    fn compute_gradients(
        &mut self,
        mb: &super::rollout::Samples,
        cfg: &StepConfig,
    ) -> Result<LossScalars>;
    /// The global L2 norm of the last gradients, before clipping: NaN or
    /// infinite when any gradient is (PPO then skips the step).
    fn gradient_norm(&mut self) -> Result<f64>;
    /// One Adam step with the last gradients; returns the pre-clip grad norm.
    fn apply_gradients(&mut self, cfg: &StepConfig) -> Result<f64>;
    /// Freezes (true) or restores (false) the actor's trainable tensors, so
    /// that gradients and Adam steps reach the critic alone; returns how many
    /// tensors are trainable then (PPO's critic warm-up).
    fn freeze_actor(&mut self, _frozen: bool) -> Result<usize> {
        anyhow::bail!("this policy cannot train its critic alone (ppo.critic_warmup_iters)")
    }
}
