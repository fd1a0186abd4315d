//! Helpers shared by the tests/model_*.rs files: tiny configs, random padded
//! inputs, and a backend wrapper that counts calls (to see where backward stops).
#![allow(dead_code)]

use morphadapt::device::backend::*;
use morphadapt::model::{ActorCritic, ModelConfig, Task};
use morphadapt::reference::{CpuBackend, CpuTensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cell::RefCell;
use std::collections::BTreeMap;

/// A small model: d 8, 2 layers, 2 heads, FF 16, 4 limbs of 5 features.
pub fn tiny_cfg(task: Task) -> ModelConfig {
    let mut c = ModelConfig {
        d_model: 8,
        layers: 2,
        heads: 2,
        ff: 16,
        max_limbs: 4,
        limb_obs: 5,
        ..ModelConfig::default()
    };
    c.set_task(task, 6).unwrap();
    if task != Task::Flat {
        c.decoder_dims = c.decoder_dims.iter().map(|_| 6).collect();
        c.hfield_dims = vec![7, 5];
    }
    c
}

/// Host inputs of a batch: proprio, obs_mask, act_mask, hfield, act.
#[derive(Clone)]
pub struct HostBatch {
    pub bsz: usize,
    pub proprio: Vec<f32>,
    pub obs_mask: Vec<f32>,
    pub act_mask: Vec<f32>,
    pub hfield: Vec<f32>,
    pub act: Vec<f32>,
}

/// Batch of 3 with real limb counts 4, 2, 1 (random features everywhere,
/// padded limbs included: the model must ignore them).
pub fn batch(cfg: &ModelConfig, seed: u64) -> HostBatch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let l = cfg.max_limbs;
    let counts = [l, 2.min(l), 1];
    let bsz = counts.len();
    let mut obs_mask = vec![1.0; bsz * l];
    let mut act_mask = vec![1.0; bsz * cfg.num_actions()];
    for (i, &n) in counts.iter().enumerate() {
        for j in 0..n {
            obs_mask[i * l + j] = 0.0;
            act_mask[(i * l + j) * 2] = 0.0;
            if j % 2 == 0 {
                act_mask[(i * l + j) * 2 + 1] = 0.0;
            }
        }
    }
    let mut r = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect() };
    HostBatch {
        bsz,
        proprio: r(bsz * cfg.proprio_dim()),
        obs_mask,
        act_mask,
        hfield: r(bsz * cfg.hfield_dim.max(1)),
        act: r(bsz * cfg.num_actions()),
    }
}

/// Re-draws every decoder's last layer U(±0.5) so outputs are O(1) and
/// gradients reach every parameter with a useful size.
pub fn widen_decoders<B: Backend>(b: &B, m: &mut ActorCritic<B>, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let ids: Vec<_> = [&m.mu_net, &m.v_net]
        .iter()
        .flat_map(|n| {
            let (w, bb) = *n.decoder.layers.last().unwrap();
            [w, bb]
        })
        .collect();
    for id in ids {
        let p = m.params_mut().param_mut(id);
        let n = p.value.numel();
        let shape = p.value.shape().to_vec();
        let v: Vec<f32> = (0..n).map(|_| rng.gen_range(-0.5..0.5)).collect();
        p.value = b.upload(&v, &shape);
    }
}

/// Counts calls per backend method, delegating to `CpuBackend`.
#[derive(Default)]
pub struct Counting {
    pub inner: CpuBackend,
    pub calls: RefCell<BTreeMap<&'static str, usize>>,
}

impl Counting {
    fn hit(&self, k: &'static str) {
        *self.calls.borrow_mut().entry(k).or_default() += 1;
    }
    pub fn count(&self, k: &str) -> usize {
        self.calls.borrow().get(k).copied().unwrap_or(0)
    }
    pub fn reset(&self) {
        self.calls.borrow_mut().clear();
    }
}

impl Backend for Counting {
    type Tensor = CpuTensor;
    fn name(&self) -> String {
        "counting-cpu".into()
    }
    fn upload(&self, d: &[f32], s: &[usize]) -> CpuTensor {
        self.inner.upload(d, s)
    }
    fn zeros(&self, s: &[usize]) -> CpuTensor {
        self.inner.zeros(s)
    }
    fn download(&self, t: &CpuTensor) -> Vec<f32> {
        self.inner.download(t)
    }
    fn sync(&self) {}
    fn add(&self, a: &CpuTensor, b: &CpuTensor) -> CpuTensor {
        self.inner.add(a, b)
    }
    fn scale(&self, a: &CpuTensor, s: f32) -> CpuTensor {
        self.inner.scale(a, s)
    }
    fn mask_rows(&self, x: &CpuTensor, m: &CpuTensor) -> CpuTensor {
        self.inner.mask_rows(x, m)
    }
    fn mul_channels(&self, x: &CpuTensor, g: &CpuTensor) -> CpuTensor {
        self.inner.mul_channels(x, g)
    }
    fn mul_channels_backward(
        &self,
        x: &CpuTensor,
        g: &CpuTensor,
        dy: &CpuTensor,
    ) -> (CpuTensor, CpuTensor) {
        self.hit("mul_channels_backward");
        self.inner.mul_channels_backward(x, g, dy)
    }
    fn relu(&self, a: &CpuTensor) -> CpuTensor {
        self.inner.relu(a)
    }
    fn relu_backward(&self, dy: &CpuTensor, y: &CpuTensor) -> CpuTensor {
        self.hit("relu_backward");
        self.inner.relu_backward(dy, y)
    }
    fn reshape(&self, a: &CpuTensor, s: &[usize]) -> CpuTensor {
        self.inner.reshape(a, s)
    }
    fn concat_broadcast(&self, t: &CpuTensor, f: &CpuTensor) -> CpuTensor {
        self.inner.concat_broadcast(t, f)
    }
    fn concat_broadcast_backward(&self, dy: &CpuTensor, d: usize) -> (CpuTensor, CpuTensor) {
        self.hit("concat_broadcast_backward");
        self.inner.concat_broadcast_backward(dy, d)
    }
    fn masked_token_mean(&self, x: &CpuTensor, m: &CpuTensor) -> CpuTensor {
        self.inner.masked_token_mean(x, m)
    }
    fn masked_token_mean_backward(&self, dy: &CpuTensor, m: &CpuTensor) -> CpuTensor {
        self.hit("masked_token_mean_backward");
        self.inner.masked_token_mean_backward(dy, m)
    }
    fn linear(&self, x: &CpuTensor, w: &CpuTensor, b: Option<&CpuTensor>, r: bool) -> CpuTensor {
        self.inner.linear(x, w, b, r)
    }
    fn linear_backward(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        y: Option<&CpuTensor>,
        dy: &CpuTensor,
        relu: bool,
        has_bias: bool,
        want_dx: bool,
        want_dw: bool,
    ) -> LinearGrads<CpuTensor> {
        self.hit("linear_backward");
        if want_dx {
            self.hit("linear_backward.dx");
        }
        if want_dw {
            self.hit("linear_backward.dw");
        }
        self.inner
            .linear_backward(x, w, y, dy, relu, has_bias, want_dx, want_dw)
    }
    fn layernorm(
        &self,
        x: &CpuTensor,
        g: &CpuTensor,
        b: &CpuTensor,
    ) -> (CpuTensor, LayerNormSaved<CpuTensor>) {
        self.inner.layernorm(x, g, b)
    }
    fn layernorm_backward(
        &self,
        x: &CpuTensor,
        g: &CpuTensor,
        s: &LayerNormSaved<CpuTensor>,
        dy: &CpuTensor,
        w: bool,
    ) -> LayerNormGrads<CpuTensor> {
        self.hit("layernorm_backward");
        self.inner.layernorm_backward(x, g, s, dy, w)
    }
    fn attention(&self, qkv: &CpuTensor, m: &CpuTensor, h: usize) -> (CpuTensor, CpuTensor) {
        self.inner.attention(qkv, m, h)
    }
    fn attention_backward(
        &self,
        qkv: &CpuTensor,
        p: &CpuTensor,
        d: &CpuTensor,
        h: usize,
    ) -> CpuTensor {
        self.hit("attention_backward");
        self.inner.attention_backward(qkv, p, d, h)
    }
    fn lora(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        b: Option<&CpuTensor>,
        a: &CpuTensor,
        bm: &CpuTensor,
        s: f32,
    ) -> (CpuTensor, CpuTensor) {
        self.inner.lora(x, w, b, a, bm, s)
    }
    fn lora_backward(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        a: &CpuTensor,
        bm: &CpuTensor,
        xa: &CpuTensor,
        dy: &CpuTensor,
        s: f32,
        want_dx: bool,
    ) -> LoraGrads<CpuTensor> {
        self.hit("lora_backward");
        self.inner.lora_backward(x, w, a, bm, xa, dy, s, want_dx)
    }
    fn prefix_concat(&self, p: &CpuTensor, x: &CpuTensor) -> CpuTensor {
        self.inner.prefix_concat(p, x)
    }
    fn prefix_concat_backward(&self, dy: &CpuTensor, m: usize) -> (CpuTensor, CpuTensor) {
        self.inner.prefix_concat_backward(dy, m)
    }
    fn embed(
        &self,
        o: &CpuTensor,
        w: &CpuTensor,
        b: &CpuTensor,
        p: &CpuTensor,
        m: &CpuTensor,
        s: f32,
    ) -> CpuTensor {
        self.inner.embed(o, w, b, p, m, s)
    }
    fn embed_backward(
        &self,
        o: &CpuTensor,
        m: &CpuTensor,
        dy: &CpuTensor,
        s: f32,
    ) -> EmbedGrads<CpuTensor> {
        self.hit("embed_backward");
        self.inner.embed_backward(o, m, dy, s)
    }
    fn mlp(
        &self,
        x: &CpuTensor,
        w1: &CpuTensor,
        b1: &CpuTensor,
        w2: &CpuTensor,
        b2: &CpuTensor,
    ) -> (CpuTensor, CpuTensor) {
        self.inner.mlp(x, w1, b1, w2, b2)
    }
    fn mlp_backward(
        &self,
        x: &CpuTensor,
        w1: &CpuTensor,
        w2: &CpuTensor,
        h: &CpuTensor,
        dy: &CpuTensor,
        want_dx: bool,
    ) -> (
        Option<CpuTensor>,
        CpuTensor,
        CpuTensor,
        CpuTensor,
        CpuTensor,
    ) {
        self.hit("mlp_backward");
        self.inner.mlp_backward(x, w1, w2, h, dy, want_dx)
    }
    fn ppo_head(
        &self,
        mu: &CpuTensor,
        val: &CpuTensor,
        b: &PpoBatch<'_, CpuTensor>,
        c: &PpoLossConfig,
    ) -> PpoHead<CpuTensor> {
        self.inner.ppo_head(mu, val, b, c)
    }
    fn gaussian_logp(&self, mu: &CpuTensor, a: &CpuTensor, m: &CpuTensor, s: f32) -> CpuTensor {
        self.inner.gaussian_logp(mu, a, m, s)
    }
    fn grad_norm(&self, g: &[&CpuTensor]) -> CpuTensor {
        self.inner.grad_norm(g)
    }
    fn adam_step(
        &self,
        slots: &mut [AdamSlot<'_, CpuTensor>],
        step: u32,
        c: &AdamConfig,
    ) -> CpuTensor {
        self.inner.adam_step(slots, step, c)
    }
}

/// A `HostBatch` on a backend.
pub struct Dev<T> {
    pub p: T,
    pub om: T,
    pub am: T,
    pub h: Option<T>,
    pub act: T,
}

pub fn upload<B: Backend>(b: &B, cfg: &ModelConfig, hb: &HostBatch) -> Dev<B::Tensor> {
    let n = hb.bsz;
    Dev {
        p: b.upload(&hb.proprio, &[n, cfg.proprio_dim()]),
        om: b.upload(&hb.obs_mask, &[n, cfg.max_limbs]),
        am: b.upload(&hb.act_mask, &[n, cfg.num_actions()]),
        h: cfg
            .has_hfield()
            .then(|| b.upload(&hb.hfield, &[n, cfg.hfield_dim])),
        act: b.upload(&hb.act, &[n, cfg.num_actions()]),
    }
}

impl<T> Dev<T> {
    pub fn obs(&self) -> morphadapt::model::ObsBatch<'_, T> {
        morphadapt::model::ObsBatch {
            proprio: &self.p,
            obs_mask: &self.om,
            act_mask: &self.am,
            hfield: self.h.as_ref(),
        }
    }
}
