//! The narrow boundary the model runs on (after burn): one trait, two devices.
//!
//! `reference::CpuBackend` (pure Rust, the oracle) and `kernels::GpuBackend`
//! (WGSL under wgpu, hardware or software adapter) both implement it, and the
//! model, PPO and the kernel tests are written once against it.
//!
//! Conventions, shared by every implementation:
//! - tensors are dense, row-major f32; shapes are given outermost first;
//! - linear weights use PyTorch's layout `w [out, in]`, so `y = x·wᵀ + b`;
//! - token tensors are batch-first `[B, S, d]` (PyTorch's attention is
//!   sequence-first; checkpoints are converted at load, not here);
//! - masks are f32 with 1.0 = padding, 0.0 = real (Metamorph's convention);
//! - a backward never accumulates into its inputs: it returns fresh gradients,
//!   and the caller adds them where one parameter is used twice;
//! - every reduction runs in a fixed order, so the same inputs give the same
//!   bits on the same device and thread count.
//!
//! Methods take `&self`: a GPU backend records commands into an encoder behind
//! interior mutability and submits in batches; only `download` and
//! `read_scalar` wait for the device.

/// A tensor handle owned by a backend.
pub trait TensorLike: Sized {
    fn shape(&self) -> &[usize];
    fn numel(&self) -> usize {
        self.shape().iter().product()
    }
}

/// Gradients of `y = relu?(x·wᵀ + b)`.
pub struct LinearGrads<T> {
    /// `[n, in]`, present when asked for.
    pub dx: Option<T>,
    /// `[out, in]` and `[out]`, present when asked for.
    pub dw: Option<T>,
    pub db: Option<T>,
}

/// What a layer norm forward keeps for its backward.
pub struct LayerNormSaved<T> {
    /// Per-row mean and 1/sqrt(var + eps), each `[n]`.
    pub mean: T,
    pub rstd: T,
}

pub struct LayerNormGrads<T> {
    pub dx: T,
    pub dgamma: Option<T>,
    pub dbeta: Option<T>,
}

/// Gradients of the LoRA linear `y = x·wᵀ + b + s·(x·A)·B`; `w` and `b` are
/// frozen, so there is no dW or db.
pub struct LoraGrads<T> {
    pub dx: Option<T>,
    /// `[in, r]` and `[r, out]`.
    pub da: T,
    pub dbm: T,
}

pub struct EmbedGrads<T> {
    /// `[d, f]`, `[d]`, `[L, d]` (only the first L rows of the position table).
    pub dw: T,
    pub db: T,
    pub dpos: T,
}

/// Inputs of the fused PPO loss head (each `[B, 1]` unless said).
pub struct PpoBatch<'a, T> {
    /// The action taken, `[B, A]`.
    pub act: &'a T,
    /// `[B, A]`, 1.0 = no joint in that slot (the slot is left out of logp).
    pub act_mask: &'a T,
    pub logp_old: &'a T,
    pub val_old: &'a T,
    pub ret: &'a T,
    pub adv: &'a T,
}

/// Scalars and head gradients of Metamorph's PPO loss.
pub struct PpoHead<T> {
    /// `[B, A]`: d loss / d mu.
    pub dmu: T,
    /// `[B, 1]`: d loss / d val.
    pub dval: T,
    /// `[B, 1]`: logp of `act` under N(mu, std²), summed over valid slots.
    pub logp: T,
    /// A `[4]` tensor: loss, pi_loss, val_loss, approx_kl
    /// (approx_kl = mean(logp_old − logp), as Metamorph logs it).
    pub scalars: T,
}

/// The hyper-parameters of the PPO loss head.
#[derive(Clone, Copy, Debug)]
pub struct PpoLossConfig {
    /// Fixed policy std (Metamorph: 0.9, not trained).
    pub std: f32,
    pub clip_eps: f32,
    pub value_clip_eps: f32,
    pub value_coef: f32,
}

impl Default for PpoLossConfig {
    fn default() -> Self {
        PpoLossConfig {
            std: 0.9,
            clip_eps: 0.2,
            value_clip_eps: 0.2,
            value_coef: 0.5,
        }
    }
}

/// Adam with bias correction and global gradient-norm clipping.
#[derive(Clone, Copy, Debug)]
pub struct AdamConfig {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// Clip the global L2 norm of all gradients to this (<= 0: no clipping).
    pub max_grad_norm: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 3e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
            max_grad_norm: 0.5,
        }
    }
}

/// One trainable tensor with its Adam moments, as the optimiser sees it.
pub struct AdamSlot<'a, T> {
    pub param: &'a mut T,
    pub grad: &'a T,
    pub m: &'a mut T,
    pub v: &'a mut T,
}

pub trait Backend {
    type Tensor: TensorLike;

    /// Short name for reports: "cpu", or the adapter's name.
    fn name(&self) -> String;

    // ---- memory ----
    fn upload(&self, data: &[f32], shape: &[usize]) -> Self::Tensor;
    fn zeros(&self, shape: &[usize]) -> Self::Tensor;
    /// Waits for all queued work, then copies the tensor to the host.
    fn download(&self, t: &Self::Tensor) -> Vec<f32>;
    /// Waits for queued work to finish (benchmarks time around this).
    fn sync(&self);

    // ---- elementwise and layout ----
    /// `a + b`, same shapes.
    fn add(&self, a: &Self::Tensor, b: &Self::Tensor) -> Self::Tensor;
    /// `a · s`.
    fn scale(&self, a: &Self::Tensor, s: f32) -> Self::Tensor;
    /// `max(a, 0)` elementwise (the ReLU after a LoRA linear, whose fused
    /// product has no activation of its own).
    fn relu(&self, a: &Self::Tensor) -> Self::Tensor;
    /// `dy · 1[y > 0]`, `y` the ReLU's output.
    fn relu_backward(&self, dy: &Self::Tensor, y: &Self::Tensor) -> Self::Tensor;
    /// `x [..., c] · (1 − mask)` row by row, `mask` holding one value per
    /// row of c (1 = padding): zeroes the padded tokens' rows.
    fn mask_rows(&self, x: &Self::Tensor, mask: &Self::Tensor) -> Self::Tensor;
    /// `x [..., c] ⊙ g [c]`: every row of c times the same channel gains
    /// (the gate on gated prefix tokens' attention).
    fn mul_channels(&self, x: &Self::Tensor, g: &Self::Tensor) -> Self::Tensor;
    /// Backward of `mul_channels`: `(dx = dy ⊙ g, dg [c] = Σ_rows dy ⊙ x)`,
    /// dg summed over the rows in order.
    fn mul_channels_backward(
        &self,
        x: &Self::Tensor,
        g: &Self::Tensor,
        dy: &Self::Tensor,
    ) -> (Self::Tensor, Self::Tensor);
    /// Same data, new shape (same numel). May copy.
    fn reshape(&self, a: &Self::Tensor, shape: &[usize]) -> Self::Tensor;
    /// `reshape` of a tensor the caller gives up: a backend that owns its
    /// data moves it instead of copying.
    fn reshape_owned(&self, a: Self::Tensor, shape: &[usize]) -> Self::Tensor {
        self.reshape(&a, shape)
    }
    /// Concatenate `tok [B, S, d]` with `feat [B, h]` broadcast to every token:
    /// `[B, S, d + h]` (the heightfield encoding joins every limb token).
    fn concat_broadcast(&self, tok: &Self::Tensor, feat: &Self::Tensor) -> Self::Tensor;
    /// Backward of `concat_broadcast`: `(dtok [B, S, d], dfeat [B, h])`, where
    /// dfeat sums over the S tokens.
    fn concat_broadcast_backward(
        &self,
        dy: &Self::Tensor,
        d: usize,
    ) -> (Self::Tensor, Self::Tensor);
    /// Mean over the real tokens: `x [B, S, c]`, `mask [B, S]` → `[B, c]`.
    fn masked_token_mean(&self, x: &Self::Tensor, mask: &Self::Tensor) -> Self::Tensor;
    /// Backward of `masked_token_mean`: `dy [B, c]` → `dx [B, S, c]` (zero on padding).
    fn masked_token_mean_backward(&self, dy: &Self::Tensor, mask: &Self::Tensor) -> Self::Tensor;

    // ---- linear (reported as `matmul`) ----
    /// `y [n, out] = relu?(x [n, in] · w [out, in]ᵀ + b [out])`.
    fn linear(
        &self,
        x: &Self::Tensor,
        w: &Self::Tensor,
        b: Option<&Self::Tensor>,
        relu: bool,
    ) -> Self::Tensor;
    /// `y` is the forward output (needed only when `relu`); `want_dw` also
    /// gives db when the forward had a bias (`has_bias`).
    #[allow(clippy::too_many_arguments)]
    fn linear_backward(
        &self,
        x: &Self::Tensor,
        w: &Self::Tensor,
        y: Option<&Self::Tensor>,
        dy: &Self::Tensor,
        relu: bool,
        has_bias: bool,
        want_dx: bool,
        want_dw: bool,
    ) -> LinearGrads<Self::Tensor>;

    // ---- layer norm over the last dimension (eps 1e-5, affine) ----
    fn layernorm(
        &self,
        x: &Self::Tensor,
        gamma: &Self::Tensor,
        beta: &Self::Tensor,
    ) -> (Self::Tensor, LayerNormSaved<Self::Tensor>);
    fn layernorm_backward(
        &self,
        x: &Self::Tensor,
        gamma: &Self::Tensor,
        saved: &LayerNormSaved<Self::Tensor>,
        dy: &Self::Tensor,
        want_param_grads: bool,
    ) -> LayerNormGrads<Self::Tensor>;

    // ---- multi-head attention core (PyTorch nn.MultiheadAttention semantics) ----
    /// `qkv [B, S, 3d]` is the in-projection's output (q, then k, then v, each
    /// split into `heads` contiguous blocks of d/heads); `key_mask [B, S]`
    /// (1 = padding key, never attended to). Scores are scaled by
    /// 1/sqrt(d/heads). Returns `ctx [B, S, d]` (heads concatenated) and the
    /// softmax probabilities `[B, heads, S, S]` for the backward.
    fn attention(
        &self,
        qkv: &Self::Tensor,
        key_mask: &Self::Tensor,
        heads: usize,
    ) -> (Self::Tensor, Self::Tensor);
    /// `dctx [B, S, d]` → `dqkv [B, S, 3d]`.
    fn attention_backward(
        &self,
        qkv: &Self::Tensor,
        probs: &Self::Tensor,
        dctx: &Self::Tensor,
        heads: usize,
    ) -> Self::Tensor;

    // ---- LoRA linear, W frozen ----
    /// `y = x·wᵀ + b + s·(x·A)·B`, `a [in, r]`, `bm [r, out]`. Returns `y` and
    /// `xa = x·A [n, r]` for the backward.
    fn lora(
        &self,
        x: &Self::Tensor,
        w: &Self::Tensor,
        b: Option<&Self::Tensor>,
        a: &Self::Tensor,
        bm: &Self::Tensor,
        s: f32,
    ) -> (Self::Tensor, Self::Tensor);
    #[allow(clippy::too_many_arguments)]
    fn lora_backward(
        &self,
        x: &Self::Tensor,
        w: &Self::Tensor,
        a: &Self::Tensor,
        bm: &Self::Tensor,
        xa: &Self::Tensor,
        dy: &Self::Tensor,
        s: f32,
        want_dx: bool,
    ) -> LoraGrads<Self::Tensor>;

    // ---- prefix tokens ----
    /// `p [m, d]` (shared by the batch) before `x [B, L, d]`: `[B, m + L, d]`.
    fn prefix_concat(&self, p: &Self::Tensor, x: &Self::Tensor) -> Self::Tensor;
    /// `dy [B, m + L, d]` → `(dp [m, d]` summed over the batch, `dx [B, L, d])`.
    fn prefix_concat_backward(&self, dy: &Self::Tensor, m: usize) -> (Self::Tensor, Self::Tensor);

    // ---- limb embedding ----
    /// `y [B, L, d] = ((obs [B, L, f] · w [d, f]ᵀ + b) · scale + pos[0:L]) · (1 − mask)`,
    /// `pos [P, d]` with P >= L, `mask [B, L]`. Padded limbs come out zero.
    fn embed(
        &self,
        obs: &Self::Tensor,
        w: &Self::Tensor,
        b: &Self::Tensor,
        pos: &Self::Tensor,
        mask: &Self::Tensor,
        scale: f32,
    ) -> Self::Tensor;
    fn embed_backward(
        &self,
        obs: &Self::Tensor,
        mask: &Self::Tensor,
        dy: &Self::Tensor,
        scale: f32,
    ) -> EmbedGrads<Self::Tensor>;

    // ---- feed-forward: linear → ReLU → linear ----
    /// Returns `y [n, out]` and the hidden activation `h [n, hidden]` (after ReLU).
    fn mlp(
        &self,
        x: &Self::Tensor,
        w1: &Self::Tensor,
        b1: &Self::Tensor,
        w2: &Self::Tensor,
        b2: &Self::Tensor,
    ) -> (Self::Tensor, Self::Tensor);
    /// Gradients in the order dx, dw1, db1, dw2, db2 (dx only when `want_dx`).
    #[allow(clippy::too_many_arguments)]
    fn mlp_backward(
        &self,
        x: &Self::Tensor,
        w1: &Self::Tensor,
        w2: &Self::Tensor,
        h: &Self::Tensor,
        dy: &Self::Tensor,
        want_dx: bool,
    ) -> (
        Option<Self::Tensor>,
        Self::Tensor,
        Self::Tensor,
        Self::Tensor,
        Self::Tensor,
    );

    // ---- PPO loss head (fused: forward and its gradient) ----
    /// `mu [B, A]`, `val [B, 1]`; see `PpoHead`.
    fn ppo_head(
        &self,
        mu: &Self::Tensor,
        val: &Self::Tensor,
        batch: &PpoBatch<'_, Self::Tensor>,
        cfg: &PpoLossConfig,
    ) -> PpoHead<Self::Tensor>;
    /// Gaussian log-density of `act` under N(mu, std²) summed over the valid
    /// slots: `[B, 1]` (used by rollouts and `policy forward`).
    fn gaussian_logp(
        &self,
        mu: &Self::Tensor,
        act: &Self::Tensor,
        act_mask: &Self::Tensor,
        std: f32,
    ) -> Self::Tensor;

    // ---- optimiser ----
    /// Global L2 norm of all gradients (two-pass, fixed order).
    fn grad_norm(&self, grads: &[&Self::Tensor]) -> Self::Tensor;
    /// One Adam step over every slot, `step` counted from 1, gradients scaled
    /// by min(1, max_norm / (norm + 1e-6)) first (PyTorch's clip_grad_norm_).
    /// Returns the pre-clip global norm as a `[1]` tensor (read it only to log).
    fn adam_step(
        &self,
        slots: &mut [AdamSlot<'_, Self::Tensor>],
        step: u32,
        cfg: &AdamConfig,
    ) -> Self::Tensor;

    /// Reads a small tensor (a logged scalar) back to the host.
    fn read_scalar(&self, t: &Self::Tensor) -> Vec<f32> {
        self.download(t)
    }
}
