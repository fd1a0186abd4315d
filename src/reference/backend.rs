//! `CpuBackend`: the `cpu` device, the f32 instantiation of the reference
//! kernels behind the `Backend` trait. Shapes are checked here; a mismatch is
//! a programming error and panics with the method and tensor named.
use super::{adam, attention, elementwise, embed, layernorm, linear, lora, mlp, ppo_head, prefix};
use crate::device::backend::{
    AdamConfig, AdamSlot, Backend, EmbedGrads, LayerNormGrads, LayerNormSaved, LinearGrads,
    LoraGrads, PpoBatch, PpoHead, PpoLossConfig, TensorLike,
};

/// A dense row-major f32 tensor on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct CpuTensor {
    pub data: Vec<f32>,
    pub shape: Vec<usize>,
}

impl CpuTensor {
    pub fn new(data: Vec<f32>, shape: &[usize]) -> Self {
        assert_eq!(
            data.len(),
            shape.iter().product::<usize>(),
            "CpuTensor: {} values for shape {shape:?}",
            data.len()
        );
        CpuTensor {
            data,
            shape: shape.to_vec(),
        }
    }
}

impl TensorLike for CpuTensor {
    fn shape(&self) -> &[usize] {
        &self.shape
    }
}

/// The CPU reference backend (rayon threads; matrix products via `gemm`).
#[derive(Clone, Copy, Debug, Default)]
pub struct CpuBackend;

impl CpuBackend {
    pub fn new() -> Self {
        keep_freed_memory();
        CpuBackend
    }
}

/// Every op returns a fresh `Vec`, many of them megabytes. glibc serves
/// those with mmap and returns them to the kernel on free, so a training
/// step page-faulted and zeroed its activations anew every minibatch (12.4
/// of the quick config's 40.6 CPU-seconds were system time). Keeping large
/// blocks on the heap and never trimming it lets freed blocks be reused: 30
/// quick config iterations took 22–24 s instead of 25.2 s, bit-identical
/// (README, "Quick config").
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: mallopt only changes allocator parameters; it is
            // called once, before this backend allocates.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20);
                libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            }
        });
    }
}

/// `[n, c]` view of a tensor: all leading dims folded into rows.
fn rows_cols(t: &CpuTensor, what: &str) -> (usize, usize) {
    let c = *t
        .shape
        .last()
        .unwrap_or_else(|| panic!("{what}: scalar tensor, want at least 1-D"));
    (t.shape[..t.shape.len() - 1].iter().product(), c)
}

fn dims3(t: &CpuTensor, what: &str) -> (usize, usize, usize) {
    assert_eq!(
        t.shape.len(),
        3,
        "{what}: want [B, S, d], got {:?}",
        t.shape
    );
    (t.shape[0], t.shape[1], t.shape[2])
}

fn with_last(shape: &[usize], last: usize) -> Vec<usize> {
    let mut s = shape.to_vec();
    *s.last_mut().expect("shape") = last;
    s
}

fn t(data: Vec<f32>, shape: &[usize]) -> CpuTensor {
    CpuTensor::new(data, shape)
}

/// `g [c]` against the last dimension of `x`.
fn check_channels(x: &CpuTensor, g: &CpuTensor) {
    assert!(
        g.shape.len() == 1 && x.shape.last() == Some(&g.shape[0]),
        "mul_channels: {:?} by gains {:?}",
        x.shape,
        g.shape
    );
}

impl Backend for CpuBackend {
    type Tensor = CpuTensor;

    fn name(&self) -> String {
        format!("cpu ({})", super::gemm::cpu_path())
    }

    fn upload(&self, data: &[f32], shape: &[usize]) -> CpuTensor {
        t(data.to_vec(), shape)
    }
    fn zeros(&self, shape: &[usize]) -> CpuTensor {
        t(vec![0.0; shape.iter().product()], shape)
    }
    fn download(&self, x: &CpuTensor) -> Vec<f32> {
        x.data.clone()
    }
    fn sync(&self) {}

    fn add(&self, a: &CpuTensor, b: &CpuTensor) -> CpuTensor {
        assert_eq!(a.shape, b.shape, "add: shapes differ");
        t(elementwise::add(&a.data, &b.data), &a.shape)
    }
    fn scale(&self, a: &CpuTensor, s: f32) -> CpuTensor {
        t(elementwise::scale(&a.data, s), &a.shape)
    }
    fn relu(&self, a: &CpuTensor) -> CpuTensor {
        t(elementwise::relu(&a.data), &a.shape)
    }
    fn relu_backward(&self, dy: &CpuTensor, y: &CpuTensor) -> CpuTensor {
        assert_eq!(dy.numel(), y.numel(), "relu_backward: dy and y differ");
        t(super::linear::relu_backward(&y.data, &dy.data), &dy.shape)
    }
    fn mask_rows(&self, x: &CpuTensor, mask: &CpuTensor) -> CpuTensor {
        let rows = mask.numel();
        assert!(
            rows > 0 && x.numel() % rows == 0,
            "mask_rows: {:?} by a mask of {rows}",
            x.shape
        );
        t(elementwise::mask_rows(&x.data, &mask.data), &x.shape)
    }
    fn mul_channels(&self, x: &CpuTensor, g: &CpuTensor) -> CpuTensor {
        check_channels(x, g);
        t(elementwise::mul_channels(&x.data, &g.data), &x.shape)
    }
    fn mul_channels_backward(
        &self,
        x: &CpuTensor,
        g: &CpuTensor,
        dy: &CpuTensor,
    ) -> (CpuTensor, CpuTensor) {
        check_channels(x, g);
        assert_eq!(x.shape, dy.shape, "mul_channels backward: x and dy differ");
        let dx = t(elementwise::mul_channels(&dy.data, &g.data), &dy.shape);
        let dg = elementwise::mul_channels_dg(&x.data, &dy.data, g.numel());
        (dx, t(dg, &g.shape))
    }
    fn reshape(&self, a: &CpuTensor, shape: &[usize]) -> CpuTensor {
        assert_eq!(
            a.numel(),
            shape.iter().product::<usize>(),
            "reshape: {:?} -> {shape:?}",
            a.shape
        );
        t(a.data.clone(), shape)
    }
    fn reshape_owned(&self, a: CpuTensor, shape: &[usize]) -> CpuTensor {
        assert_eq!(
            a.numel(),
            shape.iter().product::<usize>(),
            "reshape: {:?} -> {shape:?}",
            a.shape
        );
        t(a.data, shape)
    }
    fn concat_broadcast(&self, tok: &CpuTensor, feat: &CpuTensor) -> CpuTensor {
        let (b, s, d) = dims3(tok, "concat_broadcast tok");
        assert_eq!(feat.shape.len(), 2, "concat_broadcast: feat must be [B, h]");
        assert_eq!(feat.shape[0], b, "concat_broadcast: feat batch");
        let h = feat.shape[1];
        t(
            elementwise::concat_broadcast(&tok.data, &feat.data, b, s, d, h),
            &[b, s, d + h],
        )
    }
    fn concat_broadcast_backward(&self, dy: &CpuTensor, d: usize) -> (CpuTensor, CpuTensor) {
        let (b, s, w) = dims3(dy, "concat_broadcast_backward dy");
        assert!(d <= w, "concat_broadcast_backward: d {d} > width {w}");
        let (dt, df) = elementwise::concat_broadcast_backward(&dy.data, b, s, d, w - d);
        (t(dt, &[b, s, d]), t(df, &[b, w - d]))
    }
    fn masked_token_mean(&self, x: &CpuTensor, mask: &CpuTensor) -> CpuTensor {
        let (b, s, c) = dims3(x, "masked_token_mean x");
        assert_eq!(
            mask.numel(),
            b * s,
            "masked_token_mean: mask must be [B, S]"
        );
        t(
            elementwise::masked_token_mean(&x.data, &mask.data, b, s, c),
            &[b, c],
        )
    }
    fn masked_token_mean_backward(&self, dy: &CpuTensor, mask: &CpuTensor) -> CpuTensor {
        assert_eq!(
            dy.shape.len(),
            2,
            "masked_token_mean_backward: dy must be [B, c]"
        );
        assert_eq!(
            mask.shape.len(),
            2,
            "masked_token_mean_backward: mask must be [B, S]"
        );
        let (b, c) = (dy.shape[0], dy.shape[1]);
        let s = mask.shape[1];
        assert_eq!(mask.shape[0], b, "masked_token_mean_backward: mask batch");
        t(
            elementwise::masked_token_mean_backward(&dy.data, &mask.data, b, s, c),
            &[b, s, c],
        )
    }

    fn linear(&self, x: &CpuTensor, w: &CpuTensor, b: Option<&CpuTensor>, relu: bool) -> CpuTensor {
        let (n, din) = rows_cols(x, "linear x");
        assert_eq!(w.shape.len(), 2, "linear: w must be [out, in]");
        assert_eq!(
            w.shape[1], din,
            "linear: w {:?} vs x {:?}",
            w.shape, x.shape
        );
        let dout = w.shape[0];
        if let Some(b) = b {
            assert_eq!(b.numel(), dout, "linear: bias must be [out]");
        }
        let y = linear::linear_new(&x.data, &w.data, b.map(|b| &b.data[..]), relu, n, din, dout);
        t(y, &with_last(&x.shape, dout))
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
        let (n, din) = rows_cols(x, "linear_backward x");
        let dout = w.shape[0];
        assert_eq!(w.numel(), dout * din, "linear_backward: w shape");
        assert_eq!(dy.numel(), n * dout, "linear_backward: dy shape");
        let g = linear::linear_backward(
            &x.data,
            &w.data,
            y.map(|y| &y.data[..]),
            &dy.data,
            relu,
            has_bias,
            want_dx,
            want_dw,
            n,
            din,
            dout,
        );
        LinearGrads {
            dx: g.dx.map(|v| t(v, &x.shape)),
            dw: g.dw.map(|v| t(v, &[dout, din])),
            db: g.db.map(|v| t(v, &[dout])),
        }
    }

    fn layernorm(
        &self,
        x: &CpuTensor,
        gamma: &CpuTensor,
        beta: &CpuTensor,
    ) -> (CpuTensor, LayerNormSaved<CpuTensor>) {
        let (n, c) = rows_cols(x, "layernorm x");
        let (y, mean, rstd) = layernorm::layernorm_forward(&x.data, &gamma.data, &beta.data, n, c);
        (
            t(y, &x.shape),
            LayerNormSaved {
                mean: t(mean, &[n]),
                rstd: t(rstd, &[n]),
            },
        )
    }

    fn layernorm_backward(
        &self,
        x: &CpuTensor,
        gamma: &CpuTensor,
        saved: &LayerNormSaved<CpuTensor>,
        dy: &CpuTensor,
        want_param_grads: bool,
    ) -> LayerNormGrads<CpuTensor> {
        let (n, c) = rows_cols(x, "layernorm_backward x");
        assert_eq!(gamma.numel(), c, "layernorm_backward: gamma length");
        let (dx, p) = layernorm::layernorm_backward(
            &x.data,
            &gamma.data,
            &saved.mean.data,
            &saved.rstd.data,
            &dy.data,
            n,
            c,
            want_param_grads,
        );
        let (dgamma, dbeta) = match p {
            Some((g, b)) => (Some(t(g, &[c])), Some(t(b, &[c]))),
            None => (None, None),
        };
        LayerNormGrads {
            dx: t(dx, &x.shape),
            dgamma,
            dbeta,
        }
    }

    fn attention(
        &self,
        qkv: &CpuTensor,
        key_mask: &CpuTensor,
        heads: usize,
    ) -> (CpuTensor, CpuTensor) {
        let (b, s, d3) = dims3(qkv, "attention qkv");
        assert_eq!(d3 % 3, 0, "attention: qkv last dim {d3} is not 3d");
        let d = d3 / 3;
        assert_eq!(
            key_mask.numel(),
            b * s,
            "attention: key_mask must be [B, S]"
        );
        let (ctx, probs) = attention::attention_forward(&qkv.data, &key_mask.data, b, s, d, heads);
        (t(ctx, &[b, s, d]), t(probs, &[b, heads, s, s]))
    }

    fn attention_backward(
        &self,
        qkv: &CpuTensor,
        probs: &CpuTensor,
        dctx: &CpuTensor,
        heads: usize,
    ) -> CpuTensor {
        let (b, s, d3) = dims3(qkv, "attention_backward qkv");
        let d = d3 / 3;
        let g = attention::attention_backward(&qkv.data, &probs.data, &dctx.data, b, s, d, heads);
        t(g, &qkv.shape)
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
        let (n, din) = rows_cols(x, "lora x");
        assert_eq!(w.shape, vec![w.shape[0], din], "lora: w must be [out, in]");
        let dout = w.shape[0];
        assert_eq!(a.shape.len(), 2, "lora: A must be [in, r]");
        let r = a.shape[1];
        let (y, xa) = lora::lora_forward(
            &x.data,
            &w.data,
            b.map(|b| &b.data[..]),
            &a.data,
            &bm.data,
            s,
            n,
            din,
            dout,
            r,
        );
        (t(y, &with_last(&x.shape, dout)), t(xa, &[n, r]))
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
        let (n, din) = rows_cols(x, "lora_backward x");
        let dout = w.shape[0];
        let r = a.shape[1];
        let g = lora::lora_backward(
            &x.data, &w.data, &a.data, &bm.data, &xa.data, &dy.data, s, want_dx, n, din, dout, r,
        );
        LoraGrads {
            dx: g.dx.map(|v| t(v, &x.shape)),
            da: t(g.da, &[din, r]),
            dbm: t(g.dbm, &[r, dout]),
        }
    }

    fn prefix_concat(&self, p: &CpuTensor, x: &CpuTensor) -> CpuTensor {
        let (b, l, d) = dims3(x, "prefix_concat x");
        assert_eq!(p.shape.len(), 2, "prefix_concat: p must be [m, d]");
        assert_eq!(p.shape[1], d, "prefix_concat: p width");
        let m = p.shape[0];
        t(
            prefix::prefix_concat(&p.data, &x.data, m, b, l, d),
            &[b, m + l, d],
        )
    }

    fn prefix_concat_backward(&self, dy: &CpuTensor, m: usize) -> (CpuTensor, CpuTensor) {
        let (b, ml, d) = dims3(dy, "prefix_concat_backward dy");
        assert!(m <= ml, "prefix_concat_backward: m {m} > tokens {ml}");
        let (dp, dx) = prefix::prefix_concat_backward(&dy.data, m, b, ml - m, d);
        (t(dp, &[m, d]), t(dx, &[b, ml - m, d]))
    }

    fn embed(
        &self,
        obs: &CpuTensor,
        w: &CpuTensor,
        b: &CpuTensor,
        pos: &CpuTensor,
        mask: &CpuTensor,
        scale: f32,
    ) -> CpuTensor {
        let (bs, l, f) = dims3(obs, "embed obs");
        assert_eq!(w.shape.len(), 2, "embed: w must be [d, f]");
        let d = w.shape[0];
        assert_eq!(pos.shape.len(), 2, "embed: pos must be [P, d]");
        assert!(
            pos.shape[0] >= l && pos.shape[1] == d,
            "embed: pos {:?} for L {l}, d {d}",
            pos.shape
        );
        let y = embed::embed_forward(
            &obs.data, &w.data, &b.data, &pos.data, &mask.data, scale, bs, l, f, d,
        );
        t(y, &[bs, l, d])
    }

    fn embed_backward(
        &self,
        obs: &CpuTensor,
        mask: &CpuTensor,
        dy: &CpuTensor,
        scale: f32,
    ) -> EmbedGrads<CpuTensor> {
        let (bs, l, f) = dims3(obs, "embed_backward obs");
        let (_, _, d) = dims3(dy, "embed_backward dy");
        let (dw, db, dpos) =
            embed::embed_backward(&obs.data, &mask.data, &dy.data, scale, bs, l, f, d);
        EmbedGrads {
            dw: t(dw, &[d, f]),
            db: t(db, &[d]),
            dpos: t(dpos, &[l, d]),
        }
    }

    fn mlp(
        &self,
        x: &CpuTensor,
        w1: &CpuTensor,
        b1: &CpuTensor,
        w2: &CpuTensor,
        b2: &CpuTensor,
    ) -> (CpuTensor, CpuTensor) {
        let (n, din) = rows_cols(x, "mlp x");
        let hidden = w1.shape[0];
        let dout = w2.shape[0];
        assert_eq!(w1.numel(), hidden * din, "mlp: w1 must be [hidden, in]");
        assert_eq!(w2.numel(), dout * hidden, "mlp: w2 must be [out, hidden]");
        let (y, h) = mlp::mlp_forward(
            &x.data, &w1.data, &b1.data, &w2.data, &b2.data, n, din, hidden, dout,
        );
        (t(y, &with_last(&x.shape, dout)), t(h, &[n, hidden]))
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
        let (n, din) = rows_cols(x, "mlp_backward x");
        let hidden = w1.shape[0];
        let dout = w2.shape[0];
        let g = mlp::mlp_backward(
            &x.data, &w1.data, &w2.data, &h.data, &dy.data, want_dx, n, din, hidden, dout,
        );
        (
            g.dx.map(|v| t(v, &x.shape)),
            t(g.dw1, &[hidden, din]),
            t(g.db1, &[hidden]),
            t(g.dw2, &[dout, hidden]),
            t(g.db2, &[dout]),
        )
    }

    fn ppo_head(
        &self,
        mu: &CpuTensor,
        val: &CpuTensor,
        batch: &PpoBatch<'_, CpuTensor>,
        cfg: &PpoLossConfig,
    ) -> PpoHead<CpuTensor> {
        let (b, a) = rows_cols(mu, "ppo_head mu");
        assert_eq!(batch.act.numel(), b * a, "ppo_head: act must be [B, A]");
        let fb = ppo_head::PpoBatchF {
            act: &batch.act.data,
            act_mask: &batch.act_mask.data,
            logp_old: &batch.logp_old.data,
            val_old: &batch.val_old.data,
            ret: &batch.ret.data,
            adv: &batch.adv.data,
        };
        let h = ppo_head::ppo_head(
            &mu.data,
            &val.data,
            &fb,
            cfg.std,
            cfg.clip_eps,
            cfg.value_clip_eps,
            cfg.value_coef,
            b,
            a,
        );
        PpoHead {
            dmu: t(h.dmu, &mu.shape),
            dval: t(h.dval, &[b, 1]),
            logp: t(h.logp, &[b, 1]),
            scalars: t(h.scalars.to_vec(), &[4]),
        }
    }

    fn gaussian_logp(
        &self,
        mu: &CpuTensor,
        act: &CpuTensor,
        act_mask: &CpuTensor,
        std: f32,
    ) -> CpuTensor {
        let (b, a) = rows_cols(mu, "gaussian_logp mu");
        t(
            ppo_head::gaussian_logp(&mu.data, &act.data, &act_mask.data, std, b, a),
            &[b, 1],
        )
    }

    fn grad_norm(&self, grads: &[&CpuTensor]) -> CpuTensor {
        let slices: Vec<&[f32]> = grads.iter().map(|g| &g.data[..]).collect();
        t(vec![adam::grad_norm(&slices) as f32], &[1])
    }

    fn adam_step(
        &self,
        slots: &mut [AdamSlot<'_, CpuTensor>],
        step: u32,
        cfg: &AdamConfig,
    ) -> CpuTensor {
        let slices: Vec<&[f32]> = slots.iter().map(|s| &s.grad.data[..]).collect();
        let norm = adam::grad_norm(&slices);
        let coef = adam::clip_coef(norm, cfg.max_grad_norm as f64) as f32;
        let h = adam::AdamF {
            lr: cfg.lr,
            beta1: cfg.beta1,
            beta2: cfg.beta2,
            eps: cfg.eps,
        };
        for s in slots.iter_mut() {
            assert_eq!(
                s.param.shape, s.grad.shape,
                "adam_step: param and grad shapes differ"
            );
            adam::adam_update(
                &mut s.param.data,
                &s.grad.data,
                &mut s.m.data,
                &mut s.v.data,
                coef,
                step,
                &h,
            );
        }
        t(vec![norm as f32], &[1])
    }
}
