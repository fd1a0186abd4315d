//! One pre-LN encoder layer as Metamorph's TransformerEncoderLayerResidual:
//! `x += MHA(LN1(x))` with the key padding mask, then
//! `x += linear2(ReLU(linear1(LN2(x))))`. No dropout.
//!
//! The token stream is kept as `[B·S, d]` rows; attention sees `[B, S, ·]`.

use super::init::{self, InitRng};
use super::params::{Grads, ParamId, ParamStore};
use crate::device::backend::LayerNormSaved;
use crate::device::{Backend, TensorLike};

/// The layer's operations in forward order; backward stops below the
/// earliest one with a trainable parameter.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
enum Op {
    Norm1 = 0,
    InProj = 1,
    OutProj = 2,
    Norm2 = 3,
    Linear1 = 4,
    Linear2 = 5,
}
const OPS: [Op; 6] = [
    Op::Norm1,
    Op::InProj,
    Op::OutProj,
    Op::Norm2,
    Op::Linear1,
    Op::Linear2,
];

pub struct EncoderLayer {
    pub norm1: (ParamId, ParamId),
    pub in_proj: (ParamId, ParamId),
    pub out_proj: (ParamId, ParamId),
    pub norm2: (ParamId, ParamId),
    pub linear1: (ParamId, ParamId),
    pub linear2: (ParamId, ParamId),
    pub d: usize,
    pub heads: usize,
}

/// What the forward keeps for the backward.
pub struct LayerSaved<T> {
    x: T,
    ln1: T,
    ln1_s: LayerNormSaved<T>,
    qkv: T,
    probs: T,
    ctx: T,
    x1: T,
    ln2: T,
    ln2_s: LayerNormSaved<T>,
    h: T,
}

impl EncoderLayer {
    /// Registers `{prefix}self_attn.in_proj_weight|in_proj_bias`,
    /// `{prefix}self_attn.out_proj.weight|bias`, `{prefix}linear1|linear2.weight|bias`,
    /// `{prefix}norm1|norm2.weight|bias` with PyTorch's default inits
    /// (MHA: xavier in_proj, zero biases; out_proj weight as nn.Linear).
    pub fn build<B: Backend>(
        b: &B,
        store: &mut ParamStore<B::Tensor>,
        prefix: &str,
        d: usize,
        heads: usize,
        ff: usize,
        rng: &mut InitRng,
    ) -> Self {
        let add =
            |store: &mut ParamStore<B::Tensor>, name: &str, data: Vec<f32>, shape: &[usize]| {
                store.add(&format!("{prefix}{name}"), b.upload(&data, shape), true)
            };
        let in_w = init::xavier_uniform(rng, 3 * d, d);
        let in_proj = (
            add(store, "self_attn.in_proj_weight", in_w, &[3 * d, d]),
            add(store, "self_attn.in_proj_bias", vec![0.0; 3 * d], &[3 * d]),
        );
        let (out_w, _) = init::linear_default(rng, d, d);
        let out_proj = (
            add(store, "self_attn.out_proj.weight", out_w, &[d, d]),
            add(store, "self_attn.out_proj.bias", vec![0.0; d], &[d]),
        );
        let (w1, b1) = init::linear_default(rng, ff, d);
        let linear1 = (
            add(store, "linear1.weight", w1, &[ff, d]),
            add(store, "linear1.bias", b1, &[ff]),
        );
        let (w2, b2) = init::linear_default(rng, d, ff);
        let linear2 = (
            add(store, "linear2.weight", w2, &[d, ff]),
            add(store, "linear2.bias", b2, &[d]),
        );
        let norm1 = (
            add(store, "norm1.weight", vec![1.0; d], &[d]),
            add(store, "norm1.bias", vec![0.0; d], &[d]),
        );
        let norm2 = (
            add(store, "norm2.weight", vec![1.0; d], &[d]),
            add(store, "norm2.bias", vec![0.0; d], &[d]),
        );
        EncoderLayer {
            norm1,
            in_proj,
            out_proj,
            norm2,
            linear1,
            linear2,
            d,
            heads,
        }
    }

    fn pair(&self, op: Op) -> (ParamId, ParamId) {
        match op {
            Op::Norm1 => self.norm1,
            Op::InProj => self.in_proj,
            Op::OutProj => self.out_proj,
            Op::Norm2 => self.norm2,
            Op::Linear1 => self.linear1,
            Op::Linear2 => self.linear2,
        }
    }

    /// Every parameter id, in forward order.
    pub fn ids(&self) -> Vec<ParamId> {
        OPS.iter()
            .flat_map(|&o| {
                let (a, b) = self.pair(o);
                [a, b]
            })
            .collect()
    }

    fn op_trainable<T: TensorLike>(&self, store: &ParamStore<T>, op: Op) -> bool {
        let (a, b) = self.pair(op);
        store.trainable(a) || store.trainable(b)
    }

    pub fn any_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        OPS.iter().any(|&o| self.op_trainable(store, o))
    }

    /// `x [B·S, d]`, `mask [B, S]` → `[B·S, d]` and, when `keep`, what the
    /// backward needs.
    pub fn forward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        x: B::Tensor,
        mask: &B::Tensor,
        bsz: usize,
        seq: usize,
        keep: bool,
    ) -> (B::Tensor, Option<LayerSaved<B::Tensor>>) {
        let d = self.d;
        let p = |id: ParamId| store.get(id);
        let (ln1, ln1_s) = b.layernorm(&x, p(self.norm1.0), p(self.norm1.1));
        let qkv2 = b.linear(&ln1, p(self.in_proj.0), Some(p(self.in_proj.1)), false);
        let qkv = b.reshape(&qkv2, &[bsz, seq, 3 * d]);
        drop(qkv2);
        let (ctx3, probs) = b.attention(&qkv, mask, self.heads);
        let ctx = b.reshape(&ctx3, &[bsz * seq, d]);
        drop(ctx3);
        let attn = b.linear(&ctx, p(self.out_proj.0), Some(p(self.out_proj.1)), false);
        let x1 = b.add(&x, &attn);
        drop(attn);
        let (ln2, ln2_s) = b.layernorm(&x1, p(self.norm2.0), p(self.norm2.1));
        let (f, h) = b.mlp(
            &ln2,
            p(self.linear1.0),
            p(self.linear1.1),
            p(self.linear2.0),
            p(self.linear2.1),
        );
        let y = b.add(&x1, &f);
        let saved = keep.then_some(LayerSaved {
            x,
            ln1,
            ln1_s,
            qkv,
            probs,
            ctx,
            x1,
            ln2,
            ln2_s,
            h,
        });
        (y, saved)
    }

    /// Backward from `dy [B·S, d]`. Parameter gradients go to `grads` for
    /// trainable tensors; returns dx only when `need_dx` (something below
    /// this layer is trainable). Work below the earliest trainable op of the
    /// layer is skipped unless `need_dx`.
    pub fn backward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        s: &LayerSaved<B::Tensor>,
        dy: &B::Tensor,
        bsz: usize,
        seq: usize,
        need_dx: bool,
        grads: &mut Grads<B::Tensor>,
    ) -> Option<B::Tensor> {
        let d = self.d;
        let p = |id: ParamId| store.get(id);
        let tr = |op: Op| self.op_trainable(store, op);
        // below[k]: does anything before op k need a gradient?
        let mut below = [need_dx; 6];
        for k in 1..6 {
            below[k] = below[k - 1] || tr(OPS[k - 1]);
        }
        let run = |op: Op| tr(op) || below[op as usize];
        let set = |grads: &mut Grads<B::Tensor>,
                   (wi, bi): (ParamId, ParamId),
                   w: Option<B::Tensor>,
                   bb: Option<B::Tensor>| {
            if let (true, Some(w)) = (store.trainable(wi), w) {
                grads.set(wi, w);
            }
            if let (true, Some(bb)) = (store.trainable(bi), bb) {
                grads.set(bi, bb);
            }
        };

        // ---- feed-forward branch ----
        let mut dx1_branch: Option<B::Tensor> = None;
        if run(Op::Linear2) {
            let l1_tr = tr(Op::Linear1);
            let l2_tr = tr(Op::Linear2);
            let dln2 = if l1_tr && l2_tr {
                // Both FFN linears train: the fused backward.
                let (dx, dw1, db1, dw2, db2) = b.mlp_backward(
                    &s.ln2,
                    p(self.linear1.0),
                    p(self.linear2.0),
                    &s.h,
                    dy,
                    below[Op::Linear1 as usize],
                );
                set(grads, self.linear2, Some(dw2), Some(db2));
                set(grads, self.linear1, Some(dw1), Some(db1));
                dx
            } else {
                let g2 = b.linear_backward(
                    &s.h,
                    p(self.linear2.0),
                    None,
                    dy,
                    false,
                    true,
                    below[Op::Linear2 as usize],
                    l2_tr,
                );
                set(grads, self.linear2, g2.dw, g2.db);
                match g2.dx {
                    Some(dh) => {
                        let g1 = b.linear_backward(
                            &s.ln2,
                            p(self.linear1.0),
                            Some(&s.h),
                            &dh,
                            true,
                            true,
                            below[Op::Linear1 as usize],
                            l1_tr,
                        );
                        set(grads, self.linear1, g1.dw, g1.db);
                        g1.dx
                    }
                    None => None,
                }
            };
            if let Some(dln2) = dln2 {
                let g =
                    b.layernorm_backward(&s.x1, p(self.norm2.0), &s.ln2_s, &dln2, tr(Op::Norm2));
                set(grads, self.norm2, g.dgamma, g.dbeta);
                if below[Op::Norm2 as usize] {
                    dx1_branch = Some(g.dx);
                }
            }
        }
        if !below[Op::Norm2 as usize] {
            return None;
        }
        // x1 = x + attn: the residual carries dy straight through.
        let dx1_sum = dx1_branch.map(|g| b.add(dy, &g));
        let dx1 = dx1_sum.as_ref().unwrap_or(dy);

        // ---- attention branch ----
        let mut dx_branch: Option<B::Tensor> = None;
        {
            let go = b.linear_backward(
                &s.ctx,
                p(self.out_proj.0),
                None,
                dx1,
                false,
                true,
                below[Op::OutProj as usize],
                tr(Op::OutProj),
            );
            set(grads, self.out_proj, go.dw, go.db);
            if let Some(dctx) = go.dx {
                let dctx3 = b.reshape(&dctx, &[bsz, seq, d]);
                drop(dctx);
                let dqkv3 = b.attention_backward(&s.qkv, &s.probs, &dctx3, self.heads);
                drop(dctx3);
                let dqkv = b.reshape(&dqkv3, &[bsz * seq, 3 * d]);
                drop(dqkv3);
                let gi = b.linear_backward(
                    &s.ln1,
                    p(self.in_proj.0),
                    None,
                    &dqkv,
                    false,
                    true,
                    below[Op::InProj as usize],
                    tr(Op::InProj),
                );
                set(grads, self.in_proj, gi.dw, gi.db);
                if let Some(dln1) = gi.dx {
                    let g =
                        b.layernorm_backward(&s.x, p(self.norm1.0), &s.ln1_s, &dln1, tr(Op::Norm1));
                    set(grads, self.norm1, g.dgamma, g.dbeta);
                    dx_branch = Some(g.dx);
                }
            }
        }
        if !need_dx {
            return None;
        }
        Some(match dx_branch {
            Some(g) => b.add(dx1, &g),
            None => b.scale(dx1, 1.0),
        })
    }
}
