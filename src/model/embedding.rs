//! Limb embedding: `(Linear(limb_obs → d)(obs) · √d + pe) · (1 − mask)`.
//! Metamorph feeds padded limbs through too; their tokens are never attended
//! to (key padding mask), so zeroing them changes no real output.

use super::init::{self, InitRng};
use super::params::{Grads, ParamId, ParamStore};
use crate::device::{Backend, TensorLike};

pub struct LimbEmbedding {
    pub weight: ParamId,
    pub bias: ParamId,
    /// `[max_limbs, d]` here, `[max_limbs, 1, d]` in checkpoints.
    pub pos: ParamId,
    pub d: usize,
}

impl LimbEmbedding {
    /// Registers `{prefix}limb_embed.weight|bias` and `{prefix}pos_embedding.pe`.
    /// Init as Metamorph: weight U(±embed_init), bias nn.Linear's default,
    /// pe ~ N(0, 1); without `learnt_pos`, pe is zero and fixed.
    pub fn build<B: Backend>(
        b: &B,
        store: &mut ParamStore<B::Tensor>,
        prefix: &str,
        d: usize,
        limb_obs: usize,
        max_limbs: usize,
        learnt_pos: bool,
        embed_init: f32,
        rng: &mut InitRng,
    ) -> Self {
        let (_, bias) = init::linear_default(rng, d, limb_obs);
        let w = init::uniform(rng, d * limb_obs, embed_init);
        // Drawn either way, so every other tensor's init is the same at a seed.
        let mut pe = init::normal(rng, max_limbs * d);
        if !learnt_pos {
            pe.fill(0.0);
        }
        let weight = store.add(
            &format!("{prefix}limb_embed.weight"),
            b.upload(&w, &[d, limb_obs]),
            true,
        );
        let bias = store.add(
            &format!("{prefix}limb_embed.bias"),
            b.upload(&bias, &[d]),
            true,
        );
        let pos_name = format!("{prefix}pos_embedding.pe");
        let pe = b.upload(&pe, &[max_limbs, d]);
        let pos = if learnt_pos {
            store.add(&pos_name, pe, true)
        } else {
            store.add_fixed(&pos_name, pe)
        };
        store.param_mut(pos).file_shape = Some(vec![max_limbs, 1, d]);
        LimbEmbedding {
            weight,
            bias,
            pos,
            d,
        }
    }

    pub fn ids(&self) -> [ParamId; 3] {
        [self.weight, self.bias, self.pos]
    }

    pub fn any_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        self.ids().iter().any(|&i| store.trainable(i))
    }

    pub fn scale(&self) -> f32 {
        (self.d as f32).sqrt()
    }

    /// `obs [B, L, f]`, `mask [B, L]` → `[B, L, d]`.
    pub fn forward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        obs: &B::Tensor,
        mask: &B::Tensor,
    ) -> B::Tensor {
        b.embed(
            obs,
            store.get(self.weight),
            store.get(self.bias),
            store.get(self.pos),
            mask,
            self.scale(),
        )
    }

    /// Parameter gradients only (the input is an observation).
    pub fn backward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        obs: &B::Tensor,
        mask: &B::Tensor,
        dy: &B::Tensor,
        grads: &mut Grads<B::Tensor>,
    ) {
        if !self.any_trainable(store) {
            return;
        }
        let g = b.embed_backward(obs, mask, dy, self.scale());
        let p_rows = store.get(self.pos).shape()[0];
        let dpos = if g.dpos.shape()[0] == p_rows {
            g.dpos
        } else {
            // Fewer tokens than table rows: the unused rows get zero gradient.
            let mut host = b.download(&g.dpos);
            host.resize(p_rows * self.d, 0.0);
            b.upload(&host, &[p_rows, self.d])
        };
        for (id, t) in [(self.weight, g.dw), (self.bias, g.db), (self.pos, dpos)] {
            if store.trainable(id) {
                grads.set(id, t);
            }
        }
    }
}
