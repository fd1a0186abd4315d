//! Metamorph's MLPObsEncoder: the heightfield `[B, H]` through Linear+ReLU
//! layers (EXT_HIDDEN_DIMS, [64, 64] in the paper), joined to every limb token
//! before the decoder.

use super::decoder::{LinearStack, StackSaved};
use super::init::InitRng;
use super::params::{Grads, ParamId, ParamStore};
use crate::device::{Backend, TensorLike};

pub struct HfieldEncoder {
    pub mlp: LinearStack,
    pub out_dim: usize,
}

impl HfieldEncoder {
    /// Registers `{prefix}hfield_encoder.encoder.{0,2,…}.weight|bias`.
    pub fn build<B: Backend>(
        b: &B,
        store: &mut ParamStore<B::Tensor>,
        prefix: &str,
        hfield_dim: usize,
        hidden: &[usize],
        rng: &mut InitRng,
    ) -> Self {
        let mut dims = vec![hfield_dim];
        dims.extend_from_slice(hidden);
        let mlp = LinearStack::build(
            b,
            store,
            &format!("{prefix}hfield_encoder.encoder."),
            &dims,
            true,
            None,
            rng,
        );
        HfieldEncoder {
            mlp,
            out_dim: *dims.last().unwrap(),
        }
    }

    pub fn ids(&self) -> Vec<ParamId> {
        self.mlp.ids()
    }

    pub fn any_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        self.mlp.any_trainable(store)
    }

    /// `hfield [B, H]` → `[B, out_dim]`.
    pub fn forward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        hfield: &B::Tensor,
        keep: bool,
    ) -> (B::Tensor, Option<StackSaved<B::Tensor>>) {
        self.mlp.forward(b, store, hfield, keep)
    }

    /// Parameter gradients only (the input is an observation).
    pub fn backward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        hfield: &B::Tensor,
        saved: &StackSaved<B::Tensor>,
        dy: &B::Tensor,
        grads: &mut Grads<B::Tensor>,
    ) {
        self.mlp.backward(b, store, hfield, saved, dy, false, grads);
    }
}
