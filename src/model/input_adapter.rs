//! The input adapter: a two-layer MLP acting on each limb token's
//! normalised observation before `limb_embed`:
//! direct `h(o) = W_out·relu(W_in·o + b_in) + b_out`, residual `o + h(o)`.

use super::params::{Grads, ParamId, ParamStore};
use crate::device::{Backend, TensorLike};

pub struct InputAdapter {
    /// `W_in [hidden, f]`, `b_in [hidden]`.
    pub inp: (ParamId, ParamId),
    /// `W_out [f, hidden]`, `b_out [f]`.
    pub out: (ParamId, ParamId),
    pub residual: bool,
}

/// What the forward keeps: the hidden activation (after the ReLU).
pub struct AdapterSaved<T> {
    h: T,
}

/// Names under the net's prefix: `input_adapter.in.weight`, … (peft-style
/// module names).
pub const ADAPTER_NAMES: [&str; 4] = [
    "input_adapter.in.weight",
    "input_adapter.in.bias",
    "input_adapter.out.weight",
    "input_adapter.out.bias",
];

impl InputAdapter {
    pub fn ids(&self) -> [ParamId; 4] {
        [self.inp.0, self.inp.1, self.out.0, self.out.1]
    }

    pub fn any_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        self.ids().iter().any(|&i| store.trainable(i))
    }

    /// `obs [n, f]` → `[n, f]`.
    pub fn forward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        obs: &B::Tensor,
        keep: bool,
    ) -> (B::Tensor, Option<AdapterSaved<B::Tensor>>) {
        let p = |id| store.get(id);
        let h = b.linear(obs, p(self.inp.0), Some(p(self.inp.1)), true);
        let o = b.linear(&h, p(self.out.0), Some(p(self.out.1)), false);
        let y = if self.residual { b.add(obs, &o) } else { o };
        (y, keep.then_some(AdapterSaved { h }))
    }

    /// Parameter gradients from `dy [n, f]` (the input is an observation).
    pub fn backward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        obs: &B::Tensor,
        s: &AdapterSaved<B::Tensor>,
        dy: &B::Tensor,
        grads: &mut Grads<B::Tensor>,
    ) {
        let p = |id| store.get(id);
        let tr = |(w, bb): (ParamId, ParamId)| store.trainable(w) || store.trainable(bb);
        let in_tr = tr(self.inp);
        let go = b.linear_backward(
            &s.h,
            p(self.out.0),
            None,
            dy,
            false,
            true,
            in_tr,
            tr(self.out),
        );
        grads.set_pair_if_trainable(store, self.out, go.dw, go.db);
        if let Some(dh) = go.dx {
            let gi =
                b.linear_backward(obs, p(self.inp.0), Some(&s.h), &dh, true, true, false, true);
            grads.set_pair_if_trainable(store, self.inp, gi.dw, gi.db);
        }
    }
}
