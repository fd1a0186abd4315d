//! `PolicyApi` for the real model: an `ActorCritic` on a backend. Every
//! call uploads its batch once; forward, backward and Adam run on the device;
//! only mu/val (acting) and the four loss scalars and the grad norm come back.

use super::env_api::{LossScalars, ObsBatch, PolicyApi, StepConfig};
use super::rollout::Samples;
use crate::device::Backend;
use crate::model::actor_critic::{self as ac, ActorCritic, PpoGrads};
use anyhow::{Context, Result};

pub struct DevicePolicy<'b, B: Backend> {
    pub b: &'b B,
    pub model: ActorCritic<B>,
    pending: Option<PpoGrads<B::Tensor>>,
    /// The actor's trainable tensors while `freeze_actor(true)` holds them.
    frozen: Vec<usize>,
}

impl<'b, B: Backend> DevicePolicy<'b, B> {
    pub fn new(b: &'b B, model: ActorCritic<B>) -> Self {
        DevicePolicy {
            b,
            model,
            pending: None,
            frozen: Vec::new(),
        }
    }
}

/// The uploaded observation parts of a batch.
struct DeviceObs<T> {
    proprio: T,
    obs_mask: T,
    act_mask: T,
    hfield: Option<T>,
}

fn upload_obs<B: Backend>(
    b: &B,
    n: usize,
    obs: &[f32],
    obs_mask: &[f32],
    act_mask: &[f32],
    hfield: &[f32],
) -> DeviceObs<B::Tensor> {
    DeviceObs {
        proprio: b.upload(obs, &[n, obs.len() / n]),
        obs_mask: b.upload(obs_mask, &[n, obs_mask.len() / n]),
        act_mask: b.upload(act_mask, &[n, act_mask.len() / n]),
        hfield: (!hfield.is_empty()).then(|| b.upload(hfield, &[n, hfield.len() / n])),
    }
}

impl<T> DeviceObs<T> {
    fn view(&self) -> ac::ObsBatch<'_, T> {
        ac::ObsBatch {
            proprio: &self.proprio,
            obs_mask: &self.obs_mask,
            act_mask: &self.act_mask,
            hfield: self.hfield.as_ref(),
        }
    }
}

impl<B: Backend> PolicyApi for DevicePolicy<'_, B> {
    fn act(&mut self, o: &ObsBatch) -> Result<(Vec<f32>, Vec<f32>)> {
        let d = upload_obs(self.b, o.n, &o.obs, &o.obs_mask, &o.act_mask, &o.hfield);
        let (mu, val) = self.model.act(self.b, &d.view());
        Ok((self.b.download(&mu), self.b.download(&val)))
    }

    fn compute_gradients(&mut self, mb: &Samples, cfg: &StepConfig) -> Result<LossScalars> {
        let (b, n) = (self.b, mb.len);
        let d = upload_obs(b, n, &mb.obs, &mb.obs_mask, &mb.act_mask, &mb.hfield);
        let act = b.upload(&mb.act, &[n, mb.act.len() / n]);
        let col = |v: &[f32]| b.upload(v, &[n, 1]);
        let (logp_old, val_old, ret, adv) =
            (col(&mb.logp), col(&mb.val), col(&mb.ret), col(&mb.adv));
        let g = self.model.ppo_grads(
            b,
            &ac::PpoMinibatch {
                obs: d.view(),
                act: &act,
                logp_old: &logp_old,
                val_old: &val_old,
                ret: &ret,
                adv: &adv,
            },
            &cfg.loss,
        );
        let s = self.model.read_scalars(b, &g);
        self.pending = Some(g);
        Ok(LossScalars {
            loss: s.loss as f64,
            pi_loss: s.pi_loss as f64,
            val_loss: s.val_loss as f64,
            approx_kl: s.approx_kl as f64,
        })
    }

    fn gradient_norm(&mut self) -> Result<f64> {
        let g = self
            .pending
            .as_ref()
            .context("gradient_norm without compute_gradients")?;
        self.model.grad_norm(self.b, &g.grads)
    }

    fn apply_gradients(&mut self, cfg: &StepConfig) -> Result<f64> {
        let g = self
            .pending
            .take()
            .context("apply_gradients without compute_gradients")?;
        let norm = self.model.adam_step(self.b, &g.grads, &cfg.adam)?;
        Ok(self.b.read_scalar(&norm)[0] as f64)
    }

    fn freeze_actor(&mut self, frozen: bool) -> Result<usize> {
        let store = self.model.params_mut();
        if frozen && self.frozen.is_empty() {
            self.frozen = (0..store.len())
                .filter(|&i| store.trainable(i) && store.name(i).starts_with("mu_net."))
                .collect();
            for &i in &self.frozen {
                store.param_mut(i).trainable = false;
            }
        } else if !frozen {
            for i in std::mem::take(&mut self.frozen) {
                store.param_mut(i).trainable = true;
            }
        }
        Ok((0..store.len()).filter(|&i| store.trainable(i)).count())
    }
}
