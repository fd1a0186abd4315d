//! `GpuBackend`: every `Backend` method as WGSL launches on one wgpu device.

use super::{
    adam, attention, elementwise, embed, layernorm, linear, lora, ppo_head, prefix, reduce,
};
use crate::device::backend::{
    AdamConfig, AdamSlot, Backend, EmbedGrads, LayerNormGrads, LayerNormSaved, LinearGrads,
    LoraGrads, PpoBatch, PpoHead, PpoLossConfig,
};
use crate::device::runtime::Runtime;
use crate::device::tensor::GpuTensor;

pub struct GpuBackend {
    pub rt: Runtime,
    /// Bound where a kernel's optional input is absent (never written).
    dummy: GpuTensor,
}

impl GpuBackend {
    pub fn new(adapter: wgpu::Adapter) -> anyhow::Result<Self> {
        let rt = Runtime::new(adapter)?;
        let dummy = rt.zeros(&[64]);
        Ok(GpuBackend { rt, dummy })
    }
}

impl Backend for GpuBackend {
    type Tensor = GpuTensor;

    fn name(&self) -> String {
        self.rt.adapter_info.name.clone()
    }

    fn upload(&self, data: &[f32], shape: &[usize]) -> GpuTensor {
        self.rt.upload(data, shape)
    }
    fn zeros(&self, shape: &[usize]) -> GpuTensor {
        self.rt.zeros(shape)
    }
    fn download(&self, t: &GpuTensor) -> Vec<f32> {
        self.rt.download(t)
    }
    fn sync(&self) {
        self.rt.sync()
    }

    fn add(&self, a: &GpuTensor, b: &GpuTensor) -> GpuTensor {
        elementwise::add(&self.rt, a, b)
    }
    fn scale(&self, a: &GpuTensor, s: f32) -> GpuTensor {
        elementwise::scale(&self.rt, a, s)
    }
    fn relu(&self, a: &GpuTensor) -> GpuTensor {
        elementwise::relu(&self.rt, a)
    }
    fn relu_backward(&self, dy: &GpuTensor, y: &GpuTensor) -> GpuTensor {
        elementwise::relu_backward(&self.rt, dy, y)
    }
    fn mask_rows(&self, x: &GpuTensor, mask: &GpuTensor) -> GpuTensor {
        elementwise::mask_rows(&self.rt, x, mask)
    }
    fn mul_channels(&self, x: &GpuTensor, g: &GpuTensor) -> GpuTensor {
        elementwise::mul_channels(&self.rt, x, g)
    }
    fn mul_channels_backward(
        &self,
        x: &GpuTensor,
        g: &GpuTensor,
        dy: &GpuTensor,
    ) -> (GpuTensor, GpuTensor) {
        elementwise::mul_channels_backward(&self.rt, x, g, dy)
    }
    fn reshape(&self, a: &GpuTensor, shape: &[usize]) -> GpuTensor {
        assert_eq!(
            a.numel(),
            shape.iter().product::<usize>(),
            "reshape: {:?} -> {shape:?}",
            a.shape
        );
        // A copy, so that an in-place optimiser step on one never changes the other.
        self.rt.copy(a, shape)
    }
    fn concat_broadcast(&self, tok: &GpuTensor, feat: &GpuTensor) -> GpuTensor {
        elementwise::concat_broadcast(&self.rt, tok, feat)
    }
    fn concat_broadcast_backward(&self, dy: &GpuTensor, d: usize) -> (GpuTensor, GpuTensor) {
        elementwise::concat_broadcast_backward(&self.rt, dy, d)
    }
    fn masked_token_mean(&self, x: &GpuTensor, mask: &GpuTensor) -> GpuTensor {
        elementwise::masked_token_mean(&self.rt, x, mask)
    }
    fn masked_token_mean_backward(&self, dy: &GpuTensor, mask: &GpuTensor) -> GpuTensor {
        elementwise::masked_token_mean_backward(&self.rt, dy, mask)
    }

    fn linear(&self, x: &GpuTensor, w: &GpuTensor, b: Option<&GpuTensor>, relu: bool) -> GpuTensor {
        linear::forward(&self.rt, &self.dummy, x, w, b, relu)
    }
    fn linear_backward(
        &self,
        x: &GpuTensor,
        w: &GpuTensor,
        y: Option<&GpuTensor>,
        dy: &GpuTensor,
        relu: bool,
        has_bias: bool,
        want_dx: bool,
        want_dw: bool,
    ) -> LinearGrads<GpuTensor> {
        linear::backward(
            &self.rt,
            &self.dummy,
            x,
            w,
            y,
            dy,
            relu,
            has_bias,
            want_dx,
            want_dw,
        )
    }

    fn layernorm(
        &self,
        x: &GpuTensor,
        gamma: &GpuTensor,
        beta: &GpuTensor,
    ) -> (GpuTensor, LayerNormSaved<GpuTensor>) {
        layernorm::forward(&self.rt, x, gamma, beta)
    }
    fn layernorm_backward(
        &self,
        x: &GpuTensor,
        gamma: &GpuTensor,
        saved: &LayerNormSaved<GpuTensor>,
        dy: &GpuTensor,
        want_param_grads: bool,
    ) -> LayerNormGrads<GpuTensor> {
        layernorm::backward(&self.rt, x, gamma, saved, dy, want_param_grads)
    }

    fn attention(
        &self,
        qkv: &GpuTensor,
        key_mask: &GpuTensor,
        heads: usize,
    ) -> (GpuTensor, GpuTensor) {
        attention::forward(&self.rt, qkv, key_mask, heads)
    }
    fn attention_backward(
        &self,
        qkv: &GpuTensor,
        probs: &GpuTensor,
        dctx: &GpuTensor,
        heads: usize,
    ) -> GpuTensor {
        attention::backward(&self.rt, &self.dummy, qkv, probs, dctx, heads)
    }

    fn lora(
        &self,
        x: &GpuTensor,
        w: &GpuTensor,
        b: Option<&GpuTensor>,
        a: &GpuTensor,
        bm: &GpuTensor,
        s: f32,
    ) -> (GpuTensor, GpuTensor) {
        lora::forward(&self.rt, &self.dummy, x, w, b, a, bm, s)
    }
    fn lora_backward(
        &self,
        x: &GpuTensor,
        w: &GpuTensor,
        a: &GpuTensor,
        bm: &GpuTensor,
        xa: &GpuTensor,
        dy: &GpuTensor,
        s: f32,
        want_dx: bool,
    ) -> LoraGrads<GpuTensor> {
        lora::backward(&self.rt, &self.dummy, x, w, a, bm, xa, dy, s, want_dx)
    }

    fn prefix_concat(&self, p: &GpuTensor, x: &GpuTensor) -> GpuTensor {
        prefix::concat(&self.rt, p, x)
    }
    fn prefix_concat_backward(&self, dy: &GpuTensor, m: usize) -> (GpuTensor, GpuTensor) {
        prefix::backward(&self.rt, dy, m)
    }

    fn embed(
        &self,
        obs: &GpuTensor,
        w: &GpuTensor,
        b: &GpuTensor,
        pos: &GpuTensor,
        mask: &GpuTensor,
        scale: f32,
    ) -> GpuTensor {
        embed::forward(&self.rt, &self.dummy, obs, w, b, pos, mask, scale)
    }
    fn embed_backward(
        &self,
        obs: &GpuTensor,
        mask: &GpuTensor,
        dy: &GpuTensor,
        scale: f32,
    ) -> EmbedGrads<GpuTensor> {
        embed::backward(&self.rt, &self.dummy, obs, mask, dy, scale)
    }

    fn mlp(
        &self,
        x: &GpuTensor,
        w1: &GpuTensor,
        b1: &GpuTensor,
        w2: &GpuTensor,
        b2: &GpuTensor,
    ) -> (GpuTensor, GpuTensor) {
        let h = linear::forward(&self.rt, &self.dummy, x, w1, Some(b1), true);
        let n = h.numel() / w1.shape[0].max(1);
        let h = GpuTensor {
            buf: h.buf,
            shape: vec![n, w1.shape[0]],
        };
        let y2 = linear::forward(&self.rt, &self.dummy, &h, w2, Some(b2), false);
        let mut shape = x.shape.clone();
        *shape.last_mut().expect("mlp: x shape") = w2.shape[0];
        (GpuTensor { buf: y2.buf, shape }, h)
    }
    fn mlp_backward(
        &self,
        x: &GpuTensor,
        w1: &GpuTensor,
        w2: &GpuTensor,
        h: &GpuTensor,
        dy: &GpuTensor,
        want_dx: bool,
    ) -> (
        Option<GpuTensor>,
        GpuTensor,
        GpuTensor,
        GpuTensor,
        GpuTensor,
    ) {
        let g2 = linear::backward(
            &self.rt,
            &self.dummy,
            h,
            w2,
            None,
            dy,
            false,
            true,
            true,
            true,
        );
        let dh = g2.dx.expect("mlp_backward: dh");
        let g1 = linear::backward(
            &self.rt,
            &self.dummy,
            x,
            w1,
            Some(h),
            &dh,
            true,
            true,
            want_dx,
            true,
        );
        (
            g1.dx,
            g1.dw.expect("dw1"),
            g1.db.expect("db1"),
            g2.dw.expect("dw2"),
            g2.db.expect("db2"),
        )
    }

    fn ppo_head(
        &self,
        mu: &GpuTensor,
        val: &GpuTensor,
        batch: &PpoBatch<'_, GpuTensor>,
        cfg: &PpoLossConfig,
    ) -> PpoHead<GpuTensor> {
        ppo_head::head(&self.rt, mu, val, batch, cfg)
    }
    fn gaussian_logp(
        &self,
        mu: &GpuTensor,
        act: &GpuTensor,
        act_mask: &GpuTensor,
        std: f32,
    ) -> GpuTensor {
        ppo_head::gaussian_logp(&self.rt, mu, act, act_mask, std)
    }

    fn grad_norm(&self, grads: &[&GpuTensor]) -> GpuTensor {
        reduce::global_norm(&self.rt, grads)
    }
    fn adam_step(
        &self,
        slots: &mut [AdamSlot<'_, GpuTensor>],
        step: u32,
        cfg: &AdamConfig,
    ) -> GpuTensor {
        adam::step(&self.rt, slots, step, cfg)
    }
}
