//! Metamorph's ActorCritic: two separate transformers, `mu_net` (2 outputs
//! per limb token → the action mean `mu [B, 24]`) and `v_net` (1 output per
//! token, averaged over the real limbs → `val [B, 1]`), and a fixed Gaussian
//! std (log_std `[1, 24]`, stored, never trained).
//!
//! # API (for PPO, pretrain, eval and the PEFT methods)
//!
//! ```text
//! let b = CpuBackend::new();
//! let cfg: ModelConfig = toml_section.try_into()?;            // serde, unknown keys rejected
//! let mut ac = ActorCritic::<CpuBackend>::new(&b, cfg, seed)?; // Metamorph init, seeded
//! // or: let (mut ac, ck) = ActorCritic::load(&b, path)?;      // ck keeps the extra entries
//! let obs = ObsBatch { proprio: &p, obs_mask: &om, act_mask: &am, hfield: None };
//! let (mu, val) = ac.act(&b, &obs);                            // rollout: no cache kept
//! let logp = ac.logp(&b, &mu, &act, &am);                      // [B, 1]
//! let out = ac.ppo_grads(&b, &PpoMinibatch { obs, act: &a, logp_old: &lo,
//!                        val_old: &vo, ret: &r, adv: &adv }, &PpoLossConfig::default());
//! let s = ac.read_scalars(&b, &out);                           // loss, pi_loss, val_loss, approx_kl
//! let norm = ac.adam_step(&b, &out.grads, &AdamConfig { lr, ..Default::default() })?;
//! let mut ck = ac.to_checkpoint(&b);                           // Metamorph names + nhead
//! ck.insert_tensor("obs_rms.mean", t); ck.set_metadata("iteration", "12");
//! ac.adam_to_checkpoint(&b, &mut ck);                          // optional: optimiser state
//! ck.save(path)?;                                              // atomic
//! ```
//!
//! Parameters live in `params()` under Metamorph's state_dict names, each
//! with a trainable flag (`params_mut().set_trainable_where(..)`). Backward
//! computes gradients only for trainable tensors and stops below the
//! earliest trainable one in each net; Adam keeps moments only for
//! trainable tensors. All tensors are batch-first.
//!
//! Device dispatch for commands: implement `exp::policy_cli::BackendJob` and
//! call `exp::policy_cli::on_device(device_arg, job)` (cpu → CpuBackend,
//! software/gpu → GpuBackend).
//!
//! Differences from Metamorph's module, by design: padded limb tokens are
//! zeroed at the embedding (Metamorph passes them through; they are never
//! attended to, so real limbs' outputs are identical, while mu on padded
//! limbs differs and is masked out of logp); no dropout anywhere (Metamorph's
//! PositionalEncoding keeps a hard-coded p = 0.1 in training mode).

use super::checkpoint::{Checkpoint, HostTensor};
use super::config::ModelConfig;
use super::init;
use super::params::{Grads, ParamId, ParamStore};
use super::transformer::{NetInput, NetSaved, TransformerNet};
use crate::device::backend::{AdamConfig, AdamSlot, PpoBatch, PpoLossConfig};
use crate::device::{Backend, TensorLike};
use anyhow::{bail, Context, Result};
use std::marker::PhantomData;
use std::path::Path;

/// Metadata key of the head count (Metamorph's NHEAD; default 2 when absent).
pub const META_NHEAD: &str = "nhead";
/// Metadata key of the model config as JSON (informational: loading infers
/// sizes from the tensor shapes).
pub const META_MODEL_CONFIG: &str = "morphadapt.model_config";
const ADAM_STEP_KEY: &str = "adam.step";

/// One batch of observations, fed to the network as given (no normalisation).
pub struct ObsBatch<'a, T> {
    /// `[B, max_limbs · limb_obs]` (Metamorph's `proprioceptive`).
    pub proprio: &'a T,
    /// `[B, max_limbs]`, 1 = padding limb (`obs_padding_mask`).
    pub obs_mask: &'a T,
    /// `[B, max_limbs · act_per_limb]`, 1 = no joint (`act_padding_mask`).
    pub act_mask: &'a T,
    /// `[B, H]` on the terrain tasks.
    pub hfield: Option<&'a T>,
}

/// What the training forward keeps for the backward.
pub struct ForwardCache<T> {
    obs3: T,
    mu: Option<NetSaved<T>>,
    v: Option<NetSaved<T>>,
}

pub struct Forward<T> {
    /// `[B, A]`.
    pub mu: T,
    /// `[B, 1]`.
    pub val: T,
    pub cache: ForwardCache<T>,
}

/// A PPO minibatch: observations plus what the rollout stored.
pub struct PpoMinibatch<'a, T> {
    pub obs: ObsBatch<'a, T>,
    /// `[B, A]`.
    pub act: &'a T,
    /// Each `[B, 1]`; `adv` already normalised.
    pub logp_old: &'a T,
    pub val_old: &'a T,
    pub ret: &'a T,
    pub adv: &'a T,
}

/// Result of `ppo_grads`.
pub struct PpoGrads<T> {
    /// Gradient of the loss for every trainable parameter.
    pub grads: Grads<T>,
    /// `[4]`: loss, pi_loss, val_loss, approx_kl.
    pub scalars: T,
    /// `[B, 1]`: logp of `act` under the current policy.
    pub logp: T,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PpoScalars {
    pub loss: f32,
    pub pi_loss: f32,
    pub val_loss: f32,
    pub approx_kl: f32,
}

pub struct ActorCritic<B: Backend> {
    cfg: ModelConfig,
    store: ParamStore<B::Tensor>,
    pub mu_net: TransformerNet,
    pub v_net: TransformerNet,
    pub log_std: ParamId,
    /// Adam moments `(m, v)` per parameter, created at its first step.
    moments: Vec<Option<(B::Tensor, B::Tensor)>>,
    adam_steps: u32,
    _backend: PhantomData<fn() -> B>,
}

impl<B: Backend> ActorCritic<B> {
    /// A freshly initialised model (Metamorph's init, drawn from `seed`).
    pub fn new(b: &B, cfg: ModelConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let mut rng = init::rng(seed);
        let mut store = ParamStore::new();
        let mu_net =
            TransformerNet::build(b, &mut store, "mu_net.", &cfg, cfg.act_per_limb, &mut rng);
        let v_net = TransformerNet::build(b, &mut store, "v_net.", &cfg, 1, &mut rng);
        let a = cfg.num_actions();
        let log_std = store.add_fixed("log_std", b.upload(&vec![cfg.std.ln(); a], &[1, a]));
        let n = store.len();
        Ok(ActorCritic {
            cfg,
            store,
            mu_net,
            v_net,
            log_std,
            moments: (0..n).map(|_| None).collect(),
            adam_steps: 0,
            _backend: PhantomData,
        })
    }

    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Registers a parameter added after construction (the PEFT methods'
    /// tensors); its Adam moments are created at its first step.
    pub fn add_param(&mut self, b: &B, name: &str, data: &[f32], shape: &[usize]) -> ParamId {
        let id = self.store.add(name, b.upload(data, shape), true);
        self.moments.push(None);
        id
    }

    /// Replaces the values of the given parameters with the checkpoint's
    /// tensors of the same names (file layout), checking each shape.
    pub fn load_params(&mut self, b: &B, ck: &Checkpoint, ids: &[ParamId]) -> Result<()> {
        for &id in ids {
            let p = self.store.param_mut(id);
            let t = ck.require_shape(&p.name, &p.file_shape())?;
            let data = p.from_file(t.data.clone());
            p.value = b.upload(&data, p.value.shape());
        }
        Ok(())
    }
    pub fn params(&self) -> &ParamStore<B::Tensor> {
        &self.store
    }
    /// For flipping trainable flags or replacing values (keep the shapes).
    pub fn params_mut(&mut self) -> &mut ParamStore<B::Tensor> {
        &mut self.store
    }
    /// The fixed policy std.
    pub fn std(&self) -> f32 {
        self.cfg.std
    }
    /// Bytes of Adam's moments (two f32 per trainable scalar once stepped).
    pub fn optimizer_state_bytes(&self) -> usize {
        self.moments
            .iter()
            .flatten()
            .map(|(m, v)| 4 * (m.numel() + v.numel()))
            .sum()
    }

    /// Adam steps taken so far.
    pub fn adam_steps(&self) -> u32 {
        self.adam_steps
    }

    fn check_obs(&self, obs: &ObsBatch<'_, B::Tensor>) -> usize {
        let bsz = obs.proprio.shape()[0];
        let c = &self.cfg;
        assert_eq!(obs.proprio.shape(), [bsz, c.proprio_dim()], "proprio shape");
        assert_eq!(obs.obs_mask.shape(), [bsz, c.max_limbs], "obs_mask shape");
        assert_eq!(
            obs.act_mask.shape(),
            [bsz, c.num_actions()],
            "act_mask shape"
        );
        match (c.has_hfield(), obs.hfield) {
            (true, Some(h)) => assert_eq!(h.shape(), [bsz, c.hfield_dim], "hfield shape"),
            (true, None) => panic!("this model needs a heightfield input [B, {}]", c.hfield_dim),
            (false, _) => {}
        }
        bsz
    }

    fn run(&self, b: &B, obs: &ObsBatch<'_, B::Tensor>, train: bool) -> Forward<B::Tensor> {
        let bsz = self.check_obs(obs);
        let c = &self.cfg;
        let obs3 = b.reshape(obs.proprio, &[bsz, c.max_limbs, c.limb_obs]);
        let inp = NetInput {
            obs: &obs3,
            mask: obs.obs_mask,
            hfield: if c.has_hfield() { obs.hfield } else { None },
        };
        let keep_mu = train && self.mu_net.any_trainable(&self.store);
        let keep_v = train && self.v_net.any_trainable(&self.store);
        let (v_tok, v_saved) = self.v_net.forward(b, &self.store, &inp, keep_v);
        let v3 = b.reshape(&v_tok, &[bsz, c.max_limbs, 1]);
        drop(v_tok);
        let val = b.masked_token_mean(&v3, obs.obs_mask);
        drop(v3);
        let (mu_tok, mu_saved) = self.mu_net.forward(b, &self.store, &inp, keep_mu);
        let mu = b.reshape(&mu_tok, &[bsz, c.num_actions()]);
        Forward {
            mu,
            val,
            cache: ForwardCache {
                obs3,
                mu: mu_saved,
                v: v_saved,
            },
        }
    }

    /// Training forward: `mu [B, A]`, `val [B, 1]` and the cache `backward`
    /// needs (activations are kept only for nets with trainable parameters).
    pub fn forward(&self, b: &B, obs: &ObsBatch<'_, B::Tensor>) -> Forward<B::Tensor> {
        self.run(b, obs, true)
    }

    /// Rollout / evaluation forward: `(mu [B, A], val [B, 1])`, nothing kept.
    pub fn act(&self, b: &B, obs: &ObsBatch<'_, B::Tensor>) -> (B::Tensor, B::Tensor) {
        let f = self.run(b, obs, false);
        (f.mu, f.val)
    }

    /// `logp [B, 1]` of `act` under N(mu, std²), summed over the valid slots.
    pub fn logp(&self, b: &B, mu: &B::Tensor, act: &B::Tensor, act_mask: &B::Tensor) -> B::Tensor {
        b.gaussian_logp(mu, act, act_mask, self.cfg.std)
    }

    /// Gradients of every trainable parameter given `dmu [B, A]`, `dval [B, 1]`.
    pub fn backward(
        &self,
        b: &B,
        obs: &ObsBatch<'_, B::Tensor>,
        cache: &ForwardCache<B::Tensor>,
        dmu: &B::Tensor,
        dval: &B::Tensor,
    ) -> Grads<B::Tensor> {
        let bsz = obs.proprio.shape()[0];
        let c = &self.cfg;
        let n = bsz * c.max_limbs;
        let mut grads = Grads::new(self.store.len());
        let inp = NetInput {
            obs: &cache.obs3,
            mask: obs.obs_mask,
            hfield: if c.has_hfield() { obs.hfield } else { None },
        };
        if let Some(s) = &cache.mu {
            let d = b.reshape(dmu, &[n, c.act_per_limb]);
            self.mu_net
                .backward(b, &self.store, &inp, s, &d, &mut grads);
        }
        if let Some(s) = &cache.v {
            let d3 = b.masked_token_mean_backward(dval, obs.obs_mask);
            let d = b.reshape(&d3, &[n, 1]);
            drop(d3);
            self.v_net.backward(b, &self.store, &inp, s, &d, &mut grads);
        }
        grads
    }

    /// Forward, Metamorph's PPO loss (clip, value clip, value coefficient
    /// from `loss`; the std is the model's) and backward.
    pub fn ppo_grads(
        &self,
        b: &B,
        mb: &PpoMinibatch<'_, B::Tensor>,
        loss: &PpoLossConfig,
    ) -> PpoGrads<B::Tensor> {
        let f = self.forward(b, &mb.obs);
        let cfg = PpoLossConfig {
            std: self.cfg.std,
            ..*loss
        };
        let head = b.ppo_head(
            &f.mu,
            &f.val,
            &PpoBatch {
                act: mb.act,
                act_mask: mb.obs.act_mask,
                logp_old: mb.logp_old,
                val_old: mb.val_old,
                ret: mb.ret,
                adv: mb.adv,
            },
            &cfg,
        );
        drop(f.mu);
        drop(f.val);
        let grads = self.backward(b, &mb.obs, &f.cache, &head.dmu, &head.dval);
        PpoGrads {
            grads,
            scalars: head.scalars,
            logp: head.logp,
        }
    }

    /// Reads the four loss scalars back (waits for the device).
    pub fn read_scalars(&self, b: &B, g: &PpoGrads<B::Tensor>) -> PpoScalars {
        let s = b.read_scalar(&g.scalars);
        PpoScalars {
            loss: s[0],
            pi_loss: s[1],
            val_loss: s[2],
            approx_kl: s[3],
        }
    }

    /// The global L2 norm of `grads` over the trainable parameters (what
    /// `adam_step` clips by): NaN or infinite when any gradient is.
    pub fn grad_norm(&self, b: &B, grads: &Grads<B::Tensor>) -> Result<f64> {
        let mut gs = Vec::new();
        for (i, p) in self.store.iter().enumerate() {
            if p.trainable {
                gs.push(
                    grads.get(i).with_context(|| {
                        format!("grad_norm: no gradient for trainable {}", p.name)
                    })?,
                );
            }
        }
        if gs.is_empty() {
            bail!("grad_norm: the model has no trainable parameters");
        }
        Ok(b.read_scalar(&b.grad_norm(&gs))[0] as f64)
    }

    /// One Adam step (bias-corrected, global-norm clipping by
    /// `cfg.max_grad_norm`) over the trainable parameters. Returns the
    /// pre-clip gradient norm as a `[1]` tensor. Every trainable parameter
    /// must have a gradient in `grads`.
    pub fn adam_step(
        &mut self,
        b: &B,
        grads: &Grads<B::Tensor>,
        cfg: &AdamConfig,
    ) -> Result<B::Tensor> {
        self.moments.resize_with(self.store.len(), || None);
        for (i, p) in self.store.iter().enumerate() {
            if p.trainable && self.moments[i].is_none() {
                let s = p.value.shape().to_vec();
                self.moments[i] = Some((b.zeros(&s), b.zeros(&s)));
            }
        }
        let mut slots = Vec::new();
        for ((i, p), mom) in self
            .store
            .iter_mut()
            .enumerate()
            .zip(self.moments.iter_mut())
        {
            if !p.trainable {
                continue;
            }
            let grad = grads
                .get(i)
                .with_context(|| format!("adam_step: no gradient for trainable {}", p.name))?;
            let (m, v) = mom.as_mut().expect("moments created above");
            slots.push(AdamSlot {
                param: &mut p.value,
                grad,
                m,
                v,
            });
        }
        if slots.is_empty() {
            bail!("adam_step: the model has no trainable parameters");
        }
        self.adam_steps += 1;
        Ok(b.adam_step(&mut slots, self.adam_steps, cfg))
    }

    // ---- checkpoints ----

    /// Every parameter under its Metamorph name (file shapes), plus the
    /// `nhead` and model-config metadata.
    pub fn to_checkpoint(&self, b: &B) -> Checkpoint {
        let mut ck = Checkpoint::new();
        for p in self.store.iter() {
            let data = p.to_file(b.download(&p.value));
            ck.insert_tensor(&p.name, HostTensor::new(p.file_shape(), data));
        }
        ck.set_metadata(META_NHEAD, self.cfg.heads.to_string());
        ck.set_metadata(
            META_MODEL_CONFIG,
            serde_json::to_string(&self.cfg).expect("config serialises"),
        );
        ck
    }

    /// Saves the model alone (atomic).
    pub fn save(&self, b: &B, path: &Path) -> Result<()> {
        self.to_checkpoint(b).save(path)
    }

    /// Reads a checkpoint file; returns the model and the whole checkpoint
    /// (for the caller's extra entries).
    pub fn load(b: &B, path: &Path) -> Result<(Self, Checkpoint)> {
        let ck = Checkpoint::load(path)?;
        let m = Self::from_checkpoint(b, &ck)?;
        Ok((m, ck))
    }

    /// Builds the model a checkpoint describes: sizes inferred from the
    /// tensor shapes (layer counts and decoder depths from the keys), the
    /// head count from metadata `nhead` (default 2). A missing tensor, a
    /// wrong shape or an unexpected `mu_net.`/`v_net.` tensor is an error
    /// naming the file and the key.
    pub fn from_checkpoint(b: &B, ck: &Checkpoint) -> Result<Self> {
        Self::from_checkpoint_base(b, ck, false)
    }

    /// `from_checkpoint`, optionally passing over the tensors a PEFT method
    /// adds (`crate::peft::load_model` attaches and loads those); without
    /// `skip_peft` such tensors are an error, so a finetuned checkpoint is
    /// never silently read as its base.
    pub fn from_checkpoint_base(b: &B, ck: &Checkpoint, skip_peft: bool) -> Result<Self> {
        let cfg = infer_config(ck)?;
        let mut m = Self::new(b, cfg, 0)
            .with_context(|| format!("{}: inconsistent model sizes", ck.origin()))?;
        let ids: Vec<ParamId> = (0..m.store.len()).collect();
        m.load_params(b, ck, &ids)?;
        for name in ck.tensors.keys() {
            let ours = name.starts_with("mu_net.") || name.starts_with("v_net.");
            if ours && is_peft_tensor(name) {
                if skip_peft {
                    continue;
                }
                bail!(
                    "{}: tensor {name} belongs to a parameter-efficient method (a finetune \
                     checkpoint): it loads through the finetune run's metadata",
                    ck.origin()
                );
            }
            if ours && m.store.id(name).is_none() {
                bail!(
                    "{}: unexpected tensor {name} (not part of the model these shapes describe)",
                    ck.origin()
                );
            }
        }
        Ok(m)
    }

    /// Adds the Adam state (moments under `adam.m.NAME` / `adam.v.NAME`,
    /// the step count as metadata `adam.step`) to a checkpoint.
    pub fn adam_to_checkpoint(&self, b: &B, ck: &mut Checkpoint) {
        for (i, p) in self.store.iter().enumerate() {
            if let Some((m, v)) = &self.moments[i] {
                let s = m.shape().to_vec();
                ck.insert_tensor(
                    &format!("adam.m.{}", p.name),
                    HostTensor::new(s.clone(), b.download(m)),
                );
                ck.insert_tensor(
                    &format!("adam.v.{}", p.name),
                    HostTensor::new(s, b.download(v)),
                );
            }
        }
        ck.set_metadata(ADAM_STEP_KEY, self.adam_steps.to_string());
    }

    /// Restores what `adam_to_checkpoint` saved (no-op when it holds none).
    pub fn adam_from_checkpoint(&mut self, b: &B, ck: &Checkpoint) -> Result<()> {
        let Some(step) = ck.meta(ADAM_STEP_KEY) else {
            return Ok(());
        };
        self.adam_steps = step
            .parse()
            .with_context(|| format!("{}: metadata {ADAM_STEP_KEY} = {step:?}", ck.origin()))?;
        self.moments.resize_with(self.store.len(), || None);
        for (i, p) in self.store.iter().enumerate() {
            let (km, kv) = (format!("adam.m.{}", p.name), format!("adam.v.{}", p.name));
            if ck.get(&km).is_none() {
                self.moments[i] = None;
                continue;
            }
            let s = p.value.shape().to_vec();
            let m = ck.require_shape(&km, &s)?;
            let v = ck.require_shape(&kv, &s)?;
            self.moments[i] = Some((b.upload(&m.data, &s), b.upload(&v.data, &s)));
        }
        Ok(())
    }
}

/// Whether a tensor name is one a PEFT method adds to a net (LoRA factors,
/// prefix sets, input adapter).
pub fn is_peft_tensor(name: &str) -> bool {
    name.contains(".lora_A.")
        || name.contains(".lora_B.")
        || name.contains(".prefix.")
        || name.contains(".input_adapter.")
}

fn dims2(ck: &Checkpoint, name: &str) -> Result<(usize, usize)> {
    let t = ck.require(name)?;
    match t.shape[..] {
        [o, i] => Ok((o, i)),
        _ => bail!(
            "{}: tensor {name} has shape {:?}, expected a matrix",
            ck.origin(),
            t.shape
        ),
    }
}

/// `[(out, in)]` of the nn.Sequential Linears under `prefix` (keys
/// `{prefix}0.weight`, `{prefix}2.weight`, …).
fn sequential_dims(ck: &Checkpoint, prefix: &str) -> Result<Vec<(usize, usize)>> {
    let mut v = Vec::new();
    let mut j = 0;
    while ck.get(&format!("{prefix}{j}.weight")).is_some() {
        v.push(dims2(ck, &format!("{prefix}{j}.weight"))?);
        j += 2;
    }
    Ok(v)
}

/// Model sizes from the tensors of `mu_net` (v_net is then checked key by key).
pub fn infer_config(ck: &Checkpoint) -> Result<ModelConfig> {
    let o = ck.origin();
    let (d, limb_obs) = dims2(ck, "mu_net.limb_embed.weight")?;
    let pe = ck.require("mu_net.pos_embedding.pe")?;
    let max_limbs = match pe.shape[..] {
        [p, 1, dd] if dd == d => p,
        _ => bail!(
            "{o}: tensor mu_net.pos_embedding.pe has shape {:?}, expected [max_limbs, 1, {d}]",
            pe.shape
        ),
    };
    // A table of zeros is a model without one (`ModelConfig::pos_embedding`);
    // a learnt table is never all zero. v_net's must agree.
    let learnt = |t: &HostTensor| t.data.iter().any(|&v| v != 0.0);
    let pos_embedding = learnt(pe);
    if learnt(ck.require("v_net.pos_embedding.pe")?) != pos_embedding {
        let zero = |l: bool| if l { "not all zero" } else { "all zero" };
        bail!(
            "{o}: tensor v_net.pos_embedding.pe is {} while mu_net.pos_embedding.pe is {}: \
             both nets learn a positional table or neither has one",
            zero(!pos_embedding),
            zero(pos_embedding)
        );
    }
    let mut layers = 0;
    while ck
        .get(&format!(
            "mu_net.transformer_encoder.layers.{layers}.linear1.weight"
        ))
        .is_some()
    {
        layers += 1;
    }
    if layers == 0 {
        bail!("{o}: missing tensor mu_net.transformer_encoder.layers.0.linear1.weight");
    }
    let (ff, _) = dims2(ck, "mu_net.transformer_encoder.layers.0.linear1.weight")?;
    let heads = match ck.meta(META_NHEAD) {
        Some(s) => s
            .trim()
            .parse::<usize>()
            .with_context(|| format!("{o}: metadata {META_NHEAD} = {s:?} is not a count"))?,
        None => 2,
    };
    let hf = sequential_dims(ck, "mu_net.hfield_encoder.encoder.")?;
    let (hfield_dim, hfield_dims) = match hf.first() {
        Some(&(_, i)) => (i, hf.iter().map(|&(o, _)| o).collect()),
        None => (0, vec![]),
    };
    let dec = sequential_dims(ck, "mu_net.decoder.")?;
    let Some(&(act_per_limb, _)) = dec.last() else {
        bail!("{o}: missing tensor mu_net.decoder.0.weight");
    };
    let decoder_dims: Vec<usize> = dec[..dec.len() - 1].iter().map(|&(o, _)| o).collect();
    let a = max_limbs * act_per_limb;
    let ls = ck.require_shape("log_std", &[1, a])?;
    let std = ls.data[0].exp();
    if ls.data.iter().any(|&v| (v - ls.data[0]).abs() > 1e-6) {
        bail!("{o}: tensor log_std is not constant; only a fixed, shared std is supported");
    }
    let defaults = ModelConfig::default();
    let cfg = ModelConfig {
        d_model: d,
        layers,
        heads,
        ff,
        max_limbs,
        pos_embedding,
        limb_obs,
        act_per_limb,
        decoder_dims,
        hfield_dim,
        hfield_dims,
        std,
        ..defaults
    };
    cfg.validate()
        .with_context(|| format!("{o}: sizes inferred from its tensors"))?;
    Ok(cfg)
}
