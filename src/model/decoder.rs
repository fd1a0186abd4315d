//! A stack of nn.Linear with ReLU between (Metamorph's `make_mlp_default`),
//! named as nn.Sequential names it (ReLUs counted: 0, 2, 4, …). The decoder is
//! one with no final ReLU and its last layer initialised U(±decoder_init),
//! bias 0; the heightfield encoder (`hfield_encoder.rs`) is one with a final ReLU.

use super::init::{self, InitRng};
use super::params::{Grads, ParamId, ParamStore};
use crate::device::{Backend, TensorLike};

pub struct LinearStack {
    /// `(weight, bias)` per layer, in forward order.
    pub layers: Vec<(ParamId, ParamId)>,
    /// ReLU after the last layer too.
    pub final_relu: bool,
}

/// Each layer's output (after its ReLU, if any).
pub struct StackSaved<T> {
    outs: Vec<T>,
}

impl LinearStack {
    /// `dims = [in, h1, …, out]`; `last_init = Some(r)` sets the last layer to
    /// weight U(±r), bias 0 (Metamorph's decoder init).
    pub fn build<B: Backend>(
        b: &B,
        store: &mut ParamStore<B::Tensor>,
        prefix: &str,
        dims: &[usize],
        final_relu: bool,
        last_init: Option<f32>,
        rng: &mut InitRng,
    ) -> Self {
        let n = dims.len() - 1;
        let mut layers = Vec::with_capacity(n);
        for j in 0..n {
            let (inp, out) = (dims[j], dims[j + 1]);
            let (mut w, mut bias) = init::linear_default(rng, out, inp);
            if let (true, Some(r)) = (j + 1 == n, last_init) {
                bias = vec![0.0; out];
                w = init::uniform(rng, out * inp, r);
            }
            let wi = store.add(
                &format!("{prefix}{}.weight", 2 * j),
                b.upload(&w, &[out, inp]),
                true,
            );
            let bi = store.add(
                &format!("{prefix}{}.bias", 2 * j),
                b.upload(&bias, &[out]),
                true,
            );
            layers.push((wi, bi));
        }
        LinearStack { layers, final_relu }
    }

    pub fn ids(&self) -> Vec<ParamId> {
        self.layers.iter().flat_map(|&(w, b)| [w, b]).collect()
    }

    fn relu(&self, j: usize) -> bool {
        j + 1 < self.layers.len() || self.final_relu
    }

    fn layer_trainable<T: TensorLike>(&self, store: &ParamStore<T>, j: usize) -> bool {
        let (w, b) = self.layers[j];
        store.trainable(w) || store.trainable(b)
    }

    pub fn any_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        (0..self.layers.len()).any(|j| self.layer_trainable(store, j))
    }

    /// `x [n, in]` → `[n, out]`.
    pub fn forward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        x: &B::Tensor,
        keep: bool,
    ) -> (B::Tensor, Option<StackSaved<B::Tensor>>) {
        let mut outs: Vec<B::Tensor> = Vec::new();
        let mut cur: Option<B::Tensor> = None;
        for (j, &(w, bias)) in self.layers.iter().enumerate() {
            let inp = cur.as_ref().unwrap_or(x);
            let y = b.linear(inp, store.get(w), Some(store.get(bias)), self.relu(j));
            if let Some(prev) = cur.take() {
                if keep {
                    outs.push(prev);
                }
            }
            cur = Some(y);
        }
        let y = cur.expect("a linear stack has at least one layer");
        if keep && self.final_relu {
            // The last ReLU's backward needs its output.
            outs.push(b.scale(&y, 1.0));
        }
        (y, keep.then_some(StackSaved { outs }))
    }

    /// Backward from `dy [n, out]`; `x` is the forward input. Returns dx when
    /// `need_dx`; skips the layers below the earliest trainable one.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        x: &B::Tensor,
        saved: &StackSaved<B::Tensor>,
        dy: &B::Tensor,
        need_dx: bool,
        grads: &mut Grads<B::Tensor>,
    ) -> Option<B::Tensor> {
        let n = self.layers.len();
        let mut below = vec![need_dx; n];
        for j in 1..n {
            below[j] = below[j - 1] || self.layer_trainable(store, j - 1);
        }
        let mut grad: Option<B::Tensor> = None;
        for j in (0..n).rev() {
            let tr = self.layer_trainable(store, j);
            if !tr && !below[j] {
                break;
            }
            let (w, bias) = self.layers[j];
            let inp = if j == 0 { x } else { &saved.outs[j - 1] };
            let out = if self.relu(j) {
                Some(&saved.outs[j])
            } else {
                None
            };
            let g = b.linear_backward(
                inp,
                store.get(w),
                out,
                grad.as_ref().unwrap_or(dy),
                self.relu(j),
                true,
                below[j],
                tr,
            );
            if store.trainable(w) {
                grads.set(w, g.dw.expect("asked for dw"));
            }
            if store.trainable(bias) {
                grads.set(bias, g.db.expect("asked for db"));
            }
            grad = g.dx;
            if grad.is_none() {
                break;
            }
        }
        if need_dx {
            grad
        } else {
            None
        }
    }
}
