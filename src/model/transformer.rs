//! One of the actor-critic's two transformers (Metamorph's TransformerModel):
//! limb embedding → N encoder layers → [heightfield encoding joined to every
//! token] → decoder, giving `out` numbers per limb token.

use super::config::ModelConfig;
use super::decoder::{LinearStack, StackSaved};
use super::embedding::LimbEmbedding;
use super::encoder_layer::{EncoderLayer, LayerSaved};
use super::hfield_encoder::HfieldEncoder;
use super::init::InitRng;
use super::params::{Grads, ParamId, ParamStore};
use crate::device::{Backend, TensorLike};

pub struct TransformerNet {
    /// `mu_net.` or `v_net.`.
    pub prefix: String,
    pub embed: LimbEmbedding,
    pub layers: Vec<EncoderLayer>,
    pub hfield: Option<HfieldEncoder>,
    pub decoder: LinearStack,
    /// Decoder outputs per token.
    pub out: usize,
    d: usize,
}

/// Inputs of one net's forward, already shaped for it.
pub struct NetInput<'a, T> {
    /// `[B, S, limb_obs]`.
    pub obs: &'a T,
    /// `[B, S]`, 1 = padding limb.
    pub mask: &'a T,
    /// `[B, H]` on terrain tasks.
    pub hfield: Option<&'a T>,
}

/// What one net's forward keeps for its backward.
pub struct NetSaved<T> {
    layers: Vec<LayerSaved<T>>,
    hfield: Option<StackSaved<T>>,
    dec_in: T,
    dec: StackSaved<T>,
}

impl TransformerNet {
    pub fn build<B: Backend>(
        b: &B,
        store: &mut ParamStore<B::Tensor>,
        prefix: &str,
        cfg: &ModelConfig,
        out: usize,
        rng: &mut InitRng,
    ) -> Self {
        let d = cfg.d_model;
        let embed = LimbEmbedding::build(
            b,
            store,
            prefix,
            d,
            cfg.limb_obs,
            cfg.max_limbs,
            cfg.embed_init,
            rng,
        );
        let layers = (0..cfg.layers)
            .map(|i| {
                EncoderLayer::build(
                    b,
                    store,
                    &format!("{prefix}transformer_encoder.layers.{i}."),
                    d,
                    cfg.heads,
                    cfg.ff,
                    rng,
                )
            })
            .collect();
        let hfield = cfg
            .has_hfield()
            .then(|| HfieldEncoder::build(b, store, prefix, cfg.hfield_dim, &cfg.hfield_dims, rng));
        let mut dims = vec![d + cfg.hfield_feat()];
        dims.extend_from_slice(&cfg.decoder_dims);
        dims.push(out);
        let decoder = LinearStack::build(
            b,
            store,
            &format!("{prefix}decoder."),
            &dims,
            false,
            Some(cfg.decoder_init),
            rng,
        );
        TransformerNet {
            prefix: prefix.to_string(),
            embed,
            layers,
            hfield,
            decoder,
            out,
            d,
        }
    }

    /// Every parameter id of this net.
    pub fn ids(&self) -> Vec<ParamId> {
        let mut v = self.embed.ids().to_vec();
        for l in &self.layers {
            v.extend(l.ids());
        }
        if let Some(h) = &self.hfield {
            v.extend(h.ids());
        }
        v.extend(self.decoder.ids());
        v
    }

    pub fn any_trainable<T: TensorLike>(&self, store: &ParamStore<T>) -> bool {
        self.ids().iter().any(|&i| store.trainable(i))
    }

    /// → `[B·S, out]` per-token outputs.
    pub fn forward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        inp: &NetInput<'_, B::Tensor>,
        keep: bool,
    ) -> (B::Tensor, Option<NetSaved<B::Tensor>>) {
        let sh = inp.obs.shape();
        let (bsz, seq) = (sh[0], sh[1]);
        let tok = self.embed.forward(b, store, inp.obs, inp.mask);
        let mut x = b.reshape(&tok, &[bsz * seq, self.d]);
        drop(tok);
        let mut saved_layers = Vec::new();
        for l in &self.layers {
            let (y, s) = l.forward(b, store, x, inp.mask, bsz, seq, keep);
            if let Some(s) = s {
                saved_layers.push(s);
            }
            x = y;
        }
        let mut hf_saved = None;
        let dec_in = match (&self.hfield, inp.hfield) {
            (Some(enc), Some(h)) => {
                let (feat, s) = enc.forward(b, store, h, keep);
                let x3 = b.reshape(&x, &[bsz, seq, self.d]);
                let cat = b.concat_broadcast(&x3, &feat);
                hf_saved = s;
                b.reshape(&cat, &[bsz * seq, self.d + enc.out_dim])
            }
            (Some(_), None) => panic!("{}: this model needs a heightfield input", self.prefix),
            (None, _) => x,
        };
        let (y, dec) = self.decoder.forward(b, store, &dec_in, keep);
        let saved = dec.map(|dec| NetSaved {
            layers: saved_layers,
            hfield: hf_saved,
            dec_in,
            dec,
        });
        (y, saved)
    }

    /// Backward from `dy [B·S, out]`; stops below the earliest trainable
    /// parameter (the embedding's backward runs only when it trains).
    #[allow(clippy::too_many_arguments)]
    pub fn backward<B: Backend>(
        &self,
        b: &B,
        store: &ParamStore<B::Tensor>,
        inp: &NetInput<'_, B::Tensor>,
        saved: &NetSaved<B::Tensor>,
        dy: &B::Tensor,
        grads: &mut Grads<B::Tensor>,
    ) {
        let sh = inp.obs.shape();
        let (bsz, seq) = (sh[0], sh[1]);
        // trunk_below[i]: is anything at or before layer i−1 (embedding = −1) trainable?
        let n = self.layers.len();
        let mut trunk_below = vec![self.embed.any_trainable(store); n + 1];
        for i in 1..=n {
            trunk_below[i] = trunk_below[i - 1] || self.layers[i - 1].any_trainable(store);
        }
        let hf_tr = self.hfield.as_ref().is_some_and(|h| h.any_trainable(store));
        let need_dec_dx = trunk_below[n] || hf_tr;
        let ddec =
            self.decoder
                .backward(b, store, &saved.dec_in, &saved.dec, dy, need_dec_dx, grads);
        let Some(ddec) = ddec else { return };
        let mut dx = match &self.hfield {
            Some(enc) => {
                let d3 = b.reshape(&ddec, &[bsz, seq, self.d + enc.out_dim]);
                let (dtok, dfeat) = b.concat_broadcast_backward(&d3, self.d);
                if hf_tr {
                    let s = saved.hfield.as_ref().expect("heightfield saved");
                    let h = inp.hfield.expect("heightfield input");
                    enc.backward(b, store, h, s, &dfeat, grads);
                }
                if !trunk_below[n] {
                    return;
                }
                b.reshape(&dtok, &[bsz * seq, self.d])
            }
            None => ddec,
        };
        for i in (0..n).rev() {
            let l = &self.layers[i];
            if !trunk_below[i + 1] {
                return;
            }
            match l.backward(
                b,
                store,
                &saved.layers[i],
                &dx,
                bsz,
                seq,
                trunk_below[i],
                grads,
            ) {
                Some(g) => dx = g,
                None => return,
            }
        }
        let dtok = b.reshape(&dx, &[bsz, seq, self.d]);
        self.embed
            .backward(b, store, inp.obs, inp.mask, &dtok, grads);
    }
}
