//! PPO as Metamorph runs it, one iteration at a time, top to bottom:
//! collect `timesteps` steps of every env with actions ~ N(mu, std²), add the
//! bootstrap γ·V(final obs) on time-limit truncations, GAE, normalise the
//! advantages over the whole rollout, then `epochs` passes of shuffled
//! minibatches (forward, backward and Adam on the policy's device), stopping
//! the update early when a minibatch's approx KL exceeds the target. The
//! first `critic_warmup_iters` updates step the critic alone.
//!
//! A minibatch whose loss or gradient norm is not finite (a NaN or an
//! infinity anywhere in the gradients shows in their norm) takes no Adam
//! step: weights and Adam's moments stay as they were, and the iteration
//! counts it (`nonfinite_updates`). [`MAX_NONFINITE_IN_A_ROW`] of them in a
//! row stop the run with an error.

use super::env_api::{Episode, LossScalars, ObsBatch, PolicyApi, StepConfig, VecEnvApi};
use super::normalizer::{ObsNormalizer, RewardNormalizer};
use super::ppo_config::PpoConfig;
use super::robot_sampler::RobotSampler;
use super::rollout::{RolloutBuffer, StepRecord, Widths};
use super::schedule::LrSchedule;
use crate::device::backend::{AdamConfig, PpoLossConfig};
use anyhow::{bail, ensure, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// What one iteration reports (becomes a metrics row).
#[derive(Clone, Debug, PartialEq)]
pub struct IterStats {
    /// Counted from 1.
    pub iteration: usize,
    pub env_steps: usize,
    pub episodes: usize,
    pub mean_return: Option<f64>,
    pub mean_ep_len: Option<f64>,
    pub pi_loss: f64,
    pub val_loss: f64,
    pub approx_kl: f64,
    pub grad_norm: f64,
    pub lr: f64,
    /// Adam steps taken (fewer than epochs × minibatches after an early stop).
    pub updates: usize,
    /// Minibatches whose loss or gradients were not finite (no step taken).
    pub nonfinite_updates: usize,
}

/// What one iteration's update adds up.
#[derive(Default)]
struct Update {
    sum: LossScalars,
    evaluated: usize,
    updates: usize,
    grad_norm_sum: f64,
    nonfinite: usize,
}

/// Non-finite updates in a row (across iterations) that stop the run.
pub const MAX_NONFINITE_IN_A_ROW: usize = 3;

/// The state PPO carries from one iteration to the next (all of it saved
/// in a checkpoint, so a resumed run goes on with the same statistics).
pub struct PpoState {
    pub obs_norm: ObsNormalizer,
    pub rew_norm: RewardNormalizer,
    pub sampler: RobotSampler,
    /// Iterations done.
    pub iteration: usize,
}

impl PpoState {
    pub fn new(cfg: &PpoConfig, obs_dim: usize, num_robots: usize) -> Self {
        PpoState {
            obs_norm: ObsNormalizer::new(obs_dim, cfg.obs_clip),
            rew_norm: RewardNormalizer::new(cfg.num_envs, cfg.gamma, cfg.reward_clip),
            sampler: RobotSampler::new(num_robots, cfg.uniform_sampling_iters),
            iteration: 0,
        }
    }
}

/// An independent random stream per (seed, iteration, purpose): a resumed
/// run draws exactly what the uninterrupted one would have.
pub fn stream(seed: u64, iteration: usize, purpose: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(((iteration as u64) << 8) | purpose);
    r
}

const ACTION_NOISE: u64 = 1;
const MINIBATCH_ORDER: u64 = 2;

/// `log N(act; mu, std²)` summed over the valid slots, per row.
pub fn gaussian_logp(
    mu: &[f32],
    act: &[f32],
    act_mask: &[f32],
    std: f64,
    width: usize,
) -> Vec<f32> {
    let c = std.ln() + 0.5 * (2.0 * std::f64::consts::PI).ln();
    mu.chunks(width)
        .zip(act.chunks(width))
        .zip(act_mask.chunks(width))
        .map(|((m, a), k)| {
            let mut s = 0f64;
            for i in 0..width {
                if k[i] < 0.5 {
                    let z = (a[i] as f64 - m[i] as f64) / std;
                    s += -0.5 * z * z - c;
                }
            }
            s as f32
        })
        .collect()
}

pub struct Ppo<E: VecEnvApi, P: PolicyApi> {
    pub cfg: PpoConfig,
    pub seed: u64,
    pub max_iters: usize,
    pub env: E,
    pub policy: P,
    pub state: PpoState,
    buffer: RolloutBuffer,
    /// The normalised current observation (normalised once, when it arrived).
    current: Option<ObsBatch>,
    /// Non-finite updates since the last finite one.
    nonfinite_in_a_row: usize,
}

impl<E: VecEnvApi, P: PolicyApi> Ppo<E, P> {
    pub fn new(
        cfg: PpoConfig,
        seed: u64,
        max_iters: usize,
        env: E,
        policy: P,
        state: PpoState,
    ) -> Result<Self> {
        ensure!(
            env.num_envs() == cfg.num_envs,
            "env count differs from ppo.num_envs"
        );
        let probe = env.observe();
        let w = Widths {
            obs: probe.obs.len() / probe.n,
            obs_mask: probe.obs_mask.len() / probe.n,
            act: probe.act_mask.len() / probe.n,
            hfield: probe.hfield.len() / probe.n,
        };
        ensure!(
            w.obs == state.obs_norm.rms.dim(),
            "observation width differs from the normaliser's"
        );
        let buffer = RolloutBuffer::new(cfg.timesteps, cfg.num_envs, w);
        Ok(Ppo {
            cfg,
            seed,
            max_iters,
            env,
            policy,
            state,
            buffer,
            current: None,
            nonfinite_in_a_row: 0,
        })
    }

    /// The normalised observation the next step acts on, once it has been
    /// seen (it is merged into the statistics then): a checkpoint saves it,
    /// so a resumed run does not merge it a second time.
    pub fn pending_obs(&self) -> Option<&ObsBatch> {
        self.current.as_ref()
    }

    /// Sets what `pending_obs` returns (restoring a checkpoint).
    pub fn set_pending_obs(&mut self, o: Option<ObsBatch>) {
        self.current = o;
    }

    pub fn schedule(&self) -> LrSchedule {
        LrSchedule {
            base_lr: self.cfg.lr,
            max_iters: self.max_iters,
            warmup_iters: self.cfg.warmup_iters,
            warmup_factor: self.cfg.warmup_factor,
            restart: self.cfg.critic_warmup_iters,
        }
    }

    fn step_config(&self, lr: f64) -> StepConfig {
        let c = &self.cfg;
        StepConfig {
            loss: PpoLossConfig {
                std: c.action_std as f32,
                clip_eps: c.clip_eps as f32,
                value_clip_eps: c.value_clip_eps as f32,
                value_coef: c.value_coef as f32,
            },
            adam: AdamConfig {
                lr: lr as f32,
                eps: c.adam_eps as f32,
                max_grad_norm: c.max_grad_norm as f32,
                ..AdamConfig::default()
            },
        }
    }

    /// The current observation, normalised (merging it into the running
    /// statistics the first time it is seen).
    fn current_obs(&mut self) -> ObsBatch {
        if let Some(o) = &self.current {
            return o.clone();
        }
        let mut o = self.env.observe();
        if self.cfg.normalize_obs {
            if self.cfg.update_obs_norm {
                self.state.obs_norm.update_and_normalize(&mut o.obs);
            } else {
                self.state.obs_norm.normalize(&mut o.obs);
            }
        }
        self.current = Some(o.clone());
        o
    }

    /// `epochs` passes of shuffled minibatches over the rollout (stopping at
    /// the KL target), one Adam step each.
    fn update(
        &mut self,
        epochs: usize,
        step_cfg: &StepConfig,
        order: &mut ChaCha8Rng,
    ) -> Result<Update> {
        let mut u = Update::default();
        'epochs: for _ in 0..epochs {
            for idx in self.buffer.minibatch_indices(self.cfg.minibatch, order) {
                let mb = self.buffer.gather(&idx);
                let s = self.policy.compute_gradients(&mb, step_cfg)?;
                let norm = if s.loss.is_finite() {
                    self.policy.gradient_norm()?
                } else {
                    f64::NAN
                };
                if !norm.is_finite() {
                    u.nonfinite += 1;
                    self.nonfinite_in_a_row += 1;
                    let what = if s.loss.is_finite() {
                        format!("gradient norm {norm}")
                    } else {
                        format!("loss {}", s.loss)
                    };
                    log::warn!(
                        "iteration {}: non-finite {what}: update skipped",
                        self.state.iteration + 1
                    );
                    if self.nonfinite_in_a_row >= MAX_NONFINITE_IN_A_ROW {
                        bail!(
                            "iteration {}: {} PPO updates in a row had a non-finite loss or \
                             gradient (the last: {what}); the run stops with the weights of \
                             the last finite update (lower ppo.lr, or check the base's \
                             weights and the rewards)",
                            self.state.iteration + 1,
                            self.nonfinite_in_a_row
                        );
                    }
                    continue;
                }
                self.nonfinite_in_a_row = 0;
                u.sum.pi_loss += s.pi_loss;
                u.sum.val_loss += s.val_loss;
                u.sum.approx_kl += s.approx_kl;
                u.evaluated += 1;
                if self.cfg.target_kl > 0.0 && s.approx_kl > self.cfg.target_kl {
                    break 'epochs; // Metamorph: stop before this step
                }
                u.grad_norm_sum += self.policy.apply_gradients(step_cfg)?;
                u.updates += 1;
            }
        }
        Ok(u)
    }

    /// One full iteration: rollout, GAE, update.
    pub fn iteration(&mut self) -> Result<IterStats> {
        let it = self.state.iteration;
        let lr = self.schedule().lr(it);
        let step_cfg = self.step_config(lr);
        let (n, std) = (self.cfg.num_envs, self.cfg.action_std);
        let gamma = self.cfg.gamma;
        let act_w = self.buffer.w.act;
        self.env
            .set_robot_weights(&self.state.sampler.weights(it))?;

        // ---- rollout ----
        let t_start = std::time::Instant::now();
        let mut noise = stream(self.seed, it, ACTION_NOISE);
        let mut episodes: Vec<Episode> = Vec::new();
        self.buffer.clear();
        for _ in 0..self.cfg.timesteps {
            let obs = self.current_obs();
            let (mu, val) = self.policy.act(&obs)?;
            let mut act = vec![0f32; mu.len()];
            for (i, a) in act.iter_mut().enumerate() {
                let z: f64 = StandardNormal.sample(&mut noise);
                // padded slots stay 0: no joint reads them, and logp skips them
                if obs.act_mask[i] < 0.5 {
                    *a = (mu[i] as f64 + std * z) as f32;
                }
            }
            let logp = gaussian_logp(&mu, &act, &obs.act_mask, std, act_w);
            let out = self.env.step(&act)?;
            self.current = None;
            let done: Vec<bool> = (0..n)
                .map(|e| out.terminated[e] || out.truncated[e])
                .collect();
            let mut rew = out.reward.clone();
            if self.cfg.alive_bonus > 0.0 {
                let bonus = self.cfg.alive_bonus as f32;
                for (r, &fell) in rew.iter_mut().zip(&out.terminated) {
                    if !fell {
                        *r += bonus;
                    }
                }
            }
            if self.cfg.normalize_reward {
                self.state.rew_norm.step(&mut rew, &done);
            }
            if !out.final_envs.is_empty() {
                // time limit, not failure: the episode would have gone on
                let mut fin = out.final_obs.clone();
                if self.cfg.normalize_obs {
                    self.state.obs_norm.normalize(&mut fin.obs);
                }
                let (_, v_final) = self.policy.act(&fin)?;
                for (k, &e) in out.final_envs.iter().enumerate() {
                    rew[e] += (gamma * v_final[k] as f64) as f32;
                }
            }
            self.buffer.push(&StepRecord {
                obs: &obs.obs,
                obs_mask: &obs.obs_mask,
                act_mask: &obs.act_mask,
                hfield: &obs.hfield,
                act: &act,
                logp: &logp,
                val: &val,
                rew: &rew,
                done: &done,
            });
            for ep in &out.episodes {
                self.state.sampler.record_episode(ep.robot, ep.len);
            }
            episodes.extend(out.episodes);
        }
        let rollout_s = t_start.elapsed().as_secs_f64();
        let next = self.current_obs();
        let (_, next_val) = self.policy.act(&next)?;
        self.buffer.finish(&next_val, gamma, self.cfg.gae_lambda);

        // ---- update ----
        let mut order = stream(self.seed, it, MINIBATCH_ORDER);
        // critic warm-up: the actor's tensors sit out this update
        let critic_only = it < self.cfg.critic_warmup_iters;
        let epochs = if critic_only && self.policy.freeze_actor(true)? == 0 {
            0 // nothing but the actor trains: the warm-up iteration only collects
        } else {
            self.cfg.epochs
        };
        let update = self.update(epochs, &step_cfg, &mut order);
        if critic_only {
            self.policy.freeze_actor(false)?;
        }
        let Update {
            sum,
            evaluated,
            updates,
            grad_norm_sum,
            nonfinite,
        } = update?;

        log::info!(
            "iteration {}: rollout {:.2} s, update {:.2} s ({} Adam steps)",
            it + 1,
            rollout_s,
            t_start.elapsed().as_secs_f64() - rollout_s,
            updates
        );
        self.state.iteration += 1;
        let k = evaluated.max(1) as f64;
        let n_ep = episodes.len();
        let mean = |f: &dyn Fn(&Episode) -> f64| {
            (n_ep > 0).then(|| episodes.iter().map(f).sum::<f64>() / n_ep as f64)
        };
        Ok(IterStats {
            iteration: it + 1,
            env_steps: (it + 1) * n * self.cfg.timesteps,
            episodes: n_ep,
            mean_return: mean(&|e| e.ret),
            mean_ep_len: mean(&|e| e.len as f64),
            pi_loss: sum.pi_loss / k,
            val_loss: sum.val_loss / k,
            approx_kl: sum.approx_kl / k,
            grad_norm: if updates > 0 {
                grad_norm_sum / updates as f64
            } else {
                0.0
            },
            lr,
            updates,
            nonfinite_updates: nonfinite,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::rl::env_api::{StepOut, VecEnvApi};
    use crate::rl::ppo_config::tests_support::tiny;
    use crate::rl::rollout::Samples;

    /// Env 0 is cut by the time limit at every step, env 1 fails at every
    /// step; the reward is always 1.
    struct EndsEveryStep;
    fn obs(n: usize) -> ObsBatch {
        ObsBatch {
            n,
            obs: vec![0.5; n * 624],
            obs_mask: vec![0.0; n * 12],
            act_mask: vec![0.0; n * 24],
            hfield: vec![],
        }
    }
    impl VecEnvApi for EndsEveryStep {
        fn num_envs(&self) -> usize {
            2
        }
        fn num_robots(&self) -> usize {
            1
        }
        fn observe(&self) -> ObsBatch {
            obs(2)
        }
        fn step(&mut self, _act: &[f32]) -> Result<StepOut> {
            Ok(StepOut {
                reward: vec![1.0, 1.0],
                terminated: vec![false, true],
                truncated: vec![true, false],
                final_envs: vec![0],
                final_obs: obs(1),
                episodes: vec![],
            })
        }
        fn set_robot_weights(&mut self, _w: &[f64]) -> Result<()> {
            Ok(())
        }
    }
    /// V = 2 everywhere; the update does nothing.
    struct ConstValue;
    impl PolicyApi for ConstValue {
        fn act(&mut self, o: &ObsBatch) -> Result<(Vec<f32>, Vec<f32>)> {
            Ok((vec![0.0; o.n * 24], vec![2.0; o.n]))
        }
        fn compute_gradients(&mut self, _mb: &Samples, _c: &StepConfig) -> Result<LossScalars> {
            Ok(LossScalars::default())
        }
        fn gradient_norm(&mut self) -> Result<f64> {
            Ok(0.0)
        }
        fn apply_gradients(&mut self, _c: &StepConfig) -> Result<f64> {
            Ok(0.0)
        }
    }

    #[test]
    fn truncation_bootstraps_and_termination_does_not() {
        let mut cfg = tiny();
        cfg.normalize_reward = false;
        let state = PpoState::new(&cfg, 624, 1);
        let mut ppo = Ppo::new(cfg.clone(), 1, 2, EndsEveryStep, ConstValue, state).unwrap();
        let s = ppo.iteration().unwrap();
        assert_eq!(s.updates, cfg.epochs * (16 / cfg.minibatch));
        let g = cfg.gamma as f32;
        for t in 0..cfg.timesteps {
            assert!((ppo.buffer.rew[t * 2] - (1.0 + g * 2.0)).abs() < 1e-6);
            assert_eq!(ppo.buffer.rew[t * 2 + 1], 1.0);
            assert!(ppo.buffer.done[t * 2] && ppo.buffer.done[t * 2 + 1]);
            // every step is its own episode: ret = rew
            assert!((ppo.buffer.ret[t * 2] - (1.0 + g * 2.0)).abs() < 1e-6);
            assert_eq!(ppo.buffer.ret[t * 2 + 1], 1.0);
        }
    }

    #[test]
    fn the_alive_bonus_goes_to_steps_that_do_not_fall() {
        let mut cfg = tiny();
        cfg.normalize_reward = false;
        cfg.alive_bonus = 0.25;
        let state = PpoState::new(&cfg, 624, 1);
        let mut ppo = Ppo::new(cfg.clone(), 1, 2, EndsEveryStep, ConstValue, state).unwrap();
        ppo.iteration().unwrap();
        let g = cfg.gamma as f32;
        for t in 0..cfg.timesteps {
            // env 0 is only cut by the time limit: bonus, then the bootstrap
            assert!((ppo.buffer.rew[t * 2] - (1.25 + g * 2.0)).abs() < 1e-6);
            // env 1 falls at every step: no bonus
            assert_eq!(ppo.buffer.rew[t * 2 + 1], 1.0);
        }
    }

    /// A policy whose every minibatch reports a large KL.
    struct Drifting(usize);
    impl PolicyApi for Drifting {
        fn act(&mut self, o: &ObsBatch) -> Result<(Vec<f32>, Vec<f32>)> {
            ConstValue.act(o)
        }
        fn compute_gradients(&mut self, _mb: &Samples, _c: &StepConfig) -> Result<LossScalars> {
            self.0 += 1;
            Ok(LossScalars {
                approx_kl: if self.0 >= 2 { 0.5 } else { 0.0 },
                ..Default::default()
            })
        }
        fn gradient_norm(&mut self) -> Result<f64> {
            Ok(1.0)
        }
        fn apply_gradients(&mut self, _c: &StepConfig) -> Result<f64> {
            Ok(1.0)
        }
    }

    #[test]
    fn kl_above_target_stops_the_update_before_its_step() {
        let cfg = tiny(); // target_kl 0.2
        let state = PpoState::new(&cfg, 624, 1);
        let mut ppo = Ppo::new(cfg, 1, 2, EndsEveryStep, Drifting(0), state).unwrap();
        let s = ppo.iteration().unwrap();
        assert_eq!(
            s.updates, 1,
            "the second minibatch's KL 0.5 > 0.2 must stop the update"
        );
        assert_eq!(ppo.policy.0, 2);
        assert!((s.approx_kl - 0.25).abs() < 1e-12);
    }

    /// Env 0 is cut by the time limit and env 1 fails at every step (as in
    /// `EndsEveryStep`); env 0's reward is 1e25 at the steps in `huge_at`
    /// (counted over the env's life), so the value loss (V − R)² of those
    /// samples, and only of those, overflows f32.
    struct HugeReward {
        huge_at: std::ops::Range<usize>,
        t: usize,
    }
    impl VecEnvApi for HugeReward {
        fn num_envs(&self) -> usize {
            2
        }
        fn num_robots(&self) -> usize {
            1
        }
        fn observe(&self) -> ObsBatch {
            obs(2)
        }
        fn step(&mut self, act: &[f32]) -> Result<StepOut> {
            let r0 = if self.huge_at.contains(&self.t) {
                1e25
            } else {
                1.0
            };
            self.t += 1;
            let mut out = EndsEveryStep.step(act)?;
            out.reward[0] = r0;
            Ok(out)
        }
        fn set_robot_weights(&mut self, _w: &[f64]) -> Result<()> {
            Ok(())
        }
    }

    type Real<'b> = crate::rl::device_policy::DevicePolicy<'b, crate::reference::CpuBackend>;

    fn real_ppo(
        b: &crate::reference::CpuBackend,
        epochs: usize,
        huge_at: std::ops::Range<usize>,
    ) -> Ppo<HugeReward, Real<'_>> {
        use crate::model::{ActorCritic, ModelConfig, Task};
        let mut cfg = tiny();
        cfg.normalize_reward = false;
        cfg.target_kl = 0.0; // every minibatch is stepped or skipped
        cfg.epochs = epochs;
        let mut mc = ModelConfig {
            d_model: 8,
            layers: 1,
            heads: 2,
            ff: 16,
            ..ModelConfig::default()
        };
        mc.set_task(Task::Flat, 0).unwrap();
        let policy = Real::new(b, ActorCritic::new(b, mc, 3).unwrap());
        let state = PpoState::new(&cfg, 624, 1);
        let env = HugeReward { huge_at, t: 0 };
        Ppo::new(cfg, 1, 10, env, policy, state).unwrap()
    }

    /// The model's tensors and Adam's moments.
    fn weights_and_moments(p: &Real<'_>) -> Vec<(String, Vec<u32>)> {
        let mut ck = p.model.to_checkpoint(p.b);
        p.model.adam_to_checkpoint(p.b, &mut ck);
        ck.tensors
            .iter()
            .map(|(k, t)| (k.clone(), t.data.iter().map(|x| x.to_bits()).collect()))
            .collect()
    }

    #[test]
    fn a_non_finite_loss_skips_its_step_and_three_in_a_row_stop() {
        let b = crate::reference::CpuBackend::new();
        // one epoch of 2 minibatches of 8; env 0's rewards are huge in iteration 2 on
        let mut ppo = real_ppo(&b, 1, 8..usize::MAX);
        let s = ppo.iteration().unwrap();
        assert_eq!((s.updates, s.nonfinite_updates), (2, 0));
        assert_eq!(ppo.policy.model.adam_steps(), 2);
        let before = weights_and_moments(&ppo.policy);
        // 8 of 16 samples overflow: both minibatches hold some
        let s = ppo.iteration().unwrap();
        assert_eq!((s.updates, s.nonfinite_updates), (0, 2));
        assert_eq!(ppo.policy.model.adam_steps(), 2, "no Adam step counted");
        assert!(
            weights_and_moments(&ppo.policy) == before,
            "a skipped update changed weights or moments"
        );
        assert!(s.pi_loss.is_finite() && s.val_loss.is_finite());
        // the third in a row stops the run
        let e = ppo.iteration().unwrap_err().to_string();
        assert!(
            e.contains("iteration 3: 3 PPO updates in a row had a non-finite loss"),
            "{e}"
        );
        assert!(weights_and_moments(&ppo.policy) == before);
    }

    #[test]
    fn finite_minibatches_still_step_around_a_non_finite_one() {
        let b = crate::reference::CpuBackend::new();
        // one huge sample: one minibatch of each of the 2 epochs holds it
        let mut ppo = real_ppo(&b, 2, 3..4);
        let s = ppo.iteration().unwrap();
        assert_eq!((s.updates, s.nonfinite_updates), (2, 2));
        assert_eq!(ppo.policy.model.adam_steps(), 2);
        let ck = ppo.policy.model.to_checkpoint(&b);
        assert_eq!(ck.first_non_finite(), None, "weights stay finite");
        // the count is per iteration: the next one has no huge reward
        let s = ppo.iteration().unwrap();
        assert_eq!((s.updates, s.nonfinite_updates), (4, 0));
    }

    #[test]
    fn logp_skips_padded_slots() {
        let mu = [0.0f32, 1.0, 5.0];
        let act = [0.9f32, 1.0, -3.0];
        let mask = [0.0f32, 0.0, 1.0];
        let lp = gaussian_logp(&mu, &act, &mask, 0.9, 3)[0] as f64;
        let c = 0.9f64.ln() + 0.5 * (2.0 * std::f64::consts::PI).ln();
        let want = -0.5 * 1.0 - c + (-c);
        assert!((lp - want).abs() < 1e-5, "{lp} vs {want}");
    }

    #[test]
    fn streams_are_independent_and_reproducible() {
        use rand::RngCore;
        let a = stream(1, 3, ACTION_NOISE).next_u64();
        assert_eq!(a, stream(1, 3, ACTION_NOISE).next_u64());
        assert_ne!(a, stream(1, 4, ACTION_NOISE).next_u64());
        assert_ne!(a, stream(1, 3, MINIBATCH_ORDER).next_u64());
        assert_ne!(a, stream(2, 3, ACTION_NOISE).next_u64());
    }
}
