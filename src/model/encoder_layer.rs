//! One pre-LN encoder layer as Metamorph's TransformerEncoderLayerResidual:
//! `x += MHA(LN1(x))` with the key padding mask, then
//! `x += linear2(ReLU(linear1(LN2(x))))`. No dropout.
//!
//! The token stream is kept as `[B·S, d]` rows; attention sees `[B, S, ·]`.
//! Any of the four linears may carry a LoRA pair (`lora`), which then runs
//! the `lora` kernel in place of the plain product; its frozen weight gets
//! dX only, never dW.
//!
//! A layer that sees gated prefix tokens (`gate`) attends twice, as
//! LLaMA-Adapter's zero-init attention does: once over the limb keys alone,
//! once over the prefix keys alone, each with its own softmax, and adds the
//! second times the channel gains `gate [d]`. At gate 0 the limbs' outputs
//! are the base's, bit for bit.

use super::init::{self, InitRng};
use super::lora::{LoraSlot, LoraTarget};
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
    /// LoRA pairs, indexed by `LoraTarget as usize`.
    pub lora: [Option<LoraSlot>; 4],
    /// The gains `[d]` on the attention over gated prefix tokens.
    pub gate: Option<ParamId>,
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
    /// `x·A [n, r]` of each LoRA linear.
    xa: [Option<T>; 4],
    /// With a gate: the prefix-only attention's probabilities and context
    /// `[B·S, d]`.
    gated: Option<(T, T)>,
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
            lora: [None; 4],
            gate: None,
        }
    }

    fn lora_target(op: Op) -> Option<LoraTarget> {
        match op {
            Op::InProj => Some(LoraTarget::InProj),
            Op::OutProj => Some(LoraTarget::OutProj),
            Op::Linear1 => Some(LoraTarget::Linear1),
            Op::Linear2 => Some(LoraTarget::Linear2),
            Op::Norm1 | Op::Norm2 => None,
        }
    }

    fn lora_of(&self, op: Op) -> Option<LoraSlot> {
        Self::lora_target(op).and_then(|t| self.lora[t as usize])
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

    /// Every parameter id, in forward order (LoRA pairs after their linear,
    /// the gate after the in-projection).
    pub fn ids(&self) -> Vec<ParamId> {
        OPS.iter()
            .flat_map(|&o| {
                let (a, b) = self.pair(o);
                let mut v = vec![a, b];
                if let Some(l) = self.lora_of(o) {
                    v.extend([l.a, l.b]);
                }
                if o == Op::InProj {
                    v.extend(self.gate);
                }
                v
            })
            .collect()
    }

    fn gate_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        self.gate.is_some_and(|g| store.trainable(g))
    }

    fn op_trainable<T: TensorLike>(&self, store: &ParamStore<T>, op: Op) -> bool {
        let (a, b) = self.pair(op);
        let lora = self
            .lora_of(op)
            .is_some_and(|l| store.trainable(l.a) || store.trainable(l.b));
        store.trainable(a) || store.trainable(b) || lora
    }

    /// `relu?(x·wᵀ + b [+ s·(x·A)·B])` for one of the four linears; the
    /// second value is `x·A` when the linear carries LoRA.
    fn linear_fwd<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        op: Op,
        x: &B::Tensor,
        relu: bool,
    ) -> (B::Tensor, Option<B::Tensor>) {
        let (w, bias) = self.pair(op);
        match self.lora_of(op) {
            Some(l) => {
                let (y, xa) = b.lora(
                    x,
                    store.get(w),
                    Some(store.get(bias)),
                    store.get(l.a),
                    store.get(l.b),
                    l.scale,
                );
                let y = if relu { b.relu(&y) } else { y };
                (y, Some(xa))
            }
            None => (b.linear(x, store.get(w), Some(store.get(bias)), relu), None),
        }
    }

    /// Backward of `linear_fwd`: parameter gradients into `grads` for the
    /// trainable tensors, dx when `want_dx`. `y` is the forward output,
    /// needed when `relu`.
    #[allow(clippy::too_many_arguments)]
    fn linear_bwd<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        op: Op,
        x: &B::Tensor,
        y: Option<&B::Tensor>,
        xa: Option<&B::Tensor>,
        dy: &B::Tensor,
        want_dx: bool,
        grads: &mut Grads<B::Tensor>,
    ) -> Option<B::Tensor> {
        let (wi, bi) = self.pair(op);
        let base_tr = store.trainable(wi) || store.trainable(bi);
        let relu = y.is_some();
        let Some(l) = self.lora_of(op) else {
            let g = b.linear_backward(x, store.get(wi), y, dy, relu, true, want_dx, base_tr);
            grads.set_pair_if_trainable(store, (wi, bi), g.dw, g.db);
            return g.dx;
        };
        let masked = y.map(|y| b.relu_backward(dy, y));
        let dz = masked.as_ref().unwrap_or(dy);
        let xa = xa.expect("LoRA forward keeps x·A");
        let g = b.lora_backward(
            x,
            store.get(wi),
            store.get(l.a),
            store.get(l.b),
            xa,
            dz,
            l.scale,
            want_dx,
        );
        grads.set_pair_if_trainable(store, (l.a, l.b), Some(g.da), Some(g.dbm));
        if base_tr {
            // The frozen-weight case is the usual one; a trainable base
            // under LoRA still gets its own gradient.
            let gb = b.linear_backward(x, store.get(wi), None, dz, false, true, false, true);
            grads.set_pair_if_trainable(store, (wi, bi), gb.dw, gb.db);
        }
        g.dx
    }

    pub fn any_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        OPS.iter().any(|&o| self.op_trainable(store, o)) || self.gate_trainable(store)
    }

    /// `x [B·S, d]`, `mask [B, S]` → `[B·S, d]` and, when `keep`, what the
    /// backward needs. A gated layer takes `mask` with the prefix keys
    /// masked and `prefix_mask` with the limb keys masked.
    #[allow(clippy::too_many_arguments)]
    pub fn forward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        x: B::Tensor,
        mask: &B::Tensor,
        prefix_mask: Option<&B::Tensor>,
        bsz: usize,
        seq: usize,
        keep: bool,
    ) -> (B::Tensor, Option<LayerSaved<B::Tensor>>) {
        let d = self.d;
        let p = |id: ParamId| store.get(id);
        let (ln1, ln1_s) = b.layernorm(&x, p(self.norm1.0), p(self.norm1.1));
        let (qkv2, xa_in) = self.linear_fwd(b, store, Op::InProj, &ln1, false);
        let qkv = b.reshape_owned(qkv2, &[bsz, seq, 3 * d]);
        let (ctx3, probs) = b.attention(&qkv, mask, self.heads);
        let mut ctx = b.reshape_owned(ctx3, &[bsz * seq, d]);
        let mut gated = None;
        if let Some(g) = self.gate {
            let pmask = prefix_mask.expect("a gated layer gets the prefix-only mask");
            let (pctx3, pprobs) = b.attention(&qkv, pmask, self.heads);
            let pctx = b.reshape_owned(pctx3, &[bsz * seq, d]);
            ctx = b.add(&ctx, &b.mul_channels(&pctx, p(g)));
            if keep {
                gated = Some((pprobs, pctx));
            }
        }
        let (attn, xa_out) = self.linear_fwd(b, store, Op::OutProj, &ctx, false);
        let x1 = b.add(&x, &attn);
        drop(attn);
        let (ln2, ln2_s) = b.layernorm(&x1, p(self.norm2.0), p(self.norm2.1));
        let (f, h, xa_l1, xa_l2) = if self.ffn_has_lora() {
            let (h, xa1) = self.linear_fwd(b, store, Op::Linear1, &ln2, true);
            let (f, xa2) = self.linear_fwd(b, store, Op::Linear2, &h, false);
            (f, h, xa1, xa2)
        } else {
            let (f, h) = b.mlp(
                &ln2,
                p(self.linear1.0),
                p(self.linear1.1),
                p(self.linear2.0),
                p(self.linear2.1),
            );
            (f, h, None, None)
        };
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
            xa: [xa_in, xa_out, xa_l1, xa_l2],
            gated,
        });
        (y, saved)
    }

    fn ffn_has_lora(&self) -> bool {
        self.lora_of(Op::Linear1).is_some() || self.lora_of(Op::Linear2).is_some()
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
        // The gate sits between the in- and the out-projection.
        let gate_tr = self.gate_trainable(store);
        let mut below = [need_dx; 6];
        for k in 1..6 {
            below[k] = below[k - 1] || tr(OPS[k - 1]) || (OPS[k] == Op::OutProj && gate_tr);
        }
        let need_dqkv = below[Op::InProj as usize] || tr(Op::InProj);
        let run = |op: Op| tr(op) || below[op as usize];
        let set =
            |grads: &mut Grads<B::Tensor>,
             pair: (ParamId, ParamId),
             w: Option<B::Tensor>,
             bb: Option<B::Tensor>| grads.set_pair_if_trainable(store, pair, w, bb);

        // ---- feed-forward branch ----
        let mut dx1_branch: Option<B::Tensor> = None;
        if run(Op::Linear2) {
            let l1_tr = tr(Op::Linear1);
            let l2_tr = tr(Op::Linear2);
            let dln2 = if l1_tr && l2_tr && !self.ffn_has_lora() {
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
                let dh = self.linear_bwd(
                    b,
                    store,
                    Op::Linear2,
                    &s.h,
                    None,
                    s.xa[LoraTarget::Linear2 as usize].as_ref(),
                    dy,
                    below[Op::Linear2 as usize],
                    grads,
                );
                dh.and_then(|dh| {
                    self.linear_bwd(
                        b,
                        store,
                        Op::Linear1,
                        &s.ln2,
                        Some(&s.h),
                        s.xa[LoraTarget::Linear1 as usize].as_ref(),
                        &dh,
                        below[Op::Linear1 as usize],
                        grads,
                    )
                })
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
            let dctx = self.linear_bwd(
                b,
                store,
                Op::OutProj,
                &s.ctx,
                None,
                s.xa[LoraTarget::OutProj as usize].as_ref(),
                dx1,
                below[Op::OutProj as usize],
                grads,
            );
            // ctx = ctx(limb keys) + gate ⊙ ctx(prefix keys)
            let dpctx = match (dctx.as_ref(), self.gate, s.gated.as_ref()) {
                (Some(dctx), Some(g), Some((_, pctx))) => {
                    let (dpctx, dg) = b.mul_channels_backward(pctx, p(g), dctx);
                    grads.set_if_trainable(store, g, Some(dg));
                    Some(dpctx)
                }
                _ => None,
            };
            if let Some(dctx) = dctx.filter(|_| need_dqkv) {
                let dctx3 = b.reshape_owned(dctx, &[bsz, seq, d]);
                let mut dqkv3 = b.attention_backward(&s.qkv, &s.probs, &dctx3, self.heads);
                drop(dctx3);
                if let (Some(dp), Some((pprobs, _))) = (dpctx, s.gated.as_ref()) {
                    let dp3 = b.reshape_owned(dp, &[bsz, seq, d]);
                    let more = b.attention_backward(&s.qkv, pprobs, &dp3, self.heads);
                    dqkv3 = b.add(&dqkv3, &more);
                }
                let dqkv = b.reshape_owned(dqkv3, &[bsz * seq, 3 * d]);
                let dln1 = self.linear_bwd(
                    b,
                    store,
                    Op::InProj,
                    &s.ln1,
                    None,
                    s.xa[LoraTarget::InProj as usize].as_ref(),
                    &dqkv,
                    below[Op::InProj as usize],
                    grads,
                );
                if let Some(dln1) = dln1 {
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
