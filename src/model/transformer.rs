//! One of the actor-critic's two transformers (Metamorph's TransformerModel):
//! [input adapter →] limb embedding → N encoder layers (prefix tokens joining
//! at layer K) → [heightfield encoding joined to every token] → decoder,
//! giving `out` numbers per limb token.

use super::config::ModelConfig;
use super::decoder::{LinearStack, StackSaved};
use super::embedding::LimbEmbedding;
use super::encoder_layer::{EncoderLayer, LayerSaved};
use super::hfield_encoder::HfieldEncoder;
use super::init::InitRng;
use super::input_adapter::{AdapterSaved, InputAdapter};
use super::params::{Grads, ParamId, ParamStore};
use super::prefix::PrefixTokens;
use crate::device::{Backend, TensorLike};

pub struct TransformerNet {
    /// `mu_net.` or `v_net.`.
    pub name: String,
    pub embed: LimbEmbedding,
    pub layers: Vec<EncoderLayer>,
    pub hfield: Option<HfieldEncoder>,
    pub decoder: LinearStack,
    /// Decoder outputs per token.
    pub out: usize,
    /// Parameter-efficient additions (absent in a base model).
    pub input_adapter: Option<InputAdapter>,
    pub prefix: Option<PrefixTokens>,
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
    /// The adapted observation `[B·S, f]` and the adapter's activations.
    adapter: Option<(T, AdapterSaved<T>)>,
    /// Per layer; None below the earliest trainable tensor (its backward
    /// never runs, so its activations are not kept).
    layers: Vec<Option<LayerSaved<T>>>,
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
            cfg.pos_embedding,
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
            name: prefix.to_string(),
            embed,
            layers,
            hfield,
            decoder,
            out,
            input_adapter: None,
            prefix: None,
            d,
        }
    }

    /// Every parameter id of this net.
    pub fn ids(&self) -> Vec<ParamId> {
        let mut v = Vec::new();
        if let Some(a) = &self.input_adapter {
            v.extend(a.ids());
        }
        v.extend(self.embed.ids());
        if let Some(p) = &self.prefix {
            v.extend(p.ids());
        }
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
        let (bsz, seq, f) = (sh[0], sh[1], sh[2]);
        let mut adapter_saved = None;
        let adapted = self.input_adapter.as_ref().map(|a| {
            let o2 = b.reshape(inp.obs, &[bsz * seq, f]);
            let (y, s) = a.forward(b, store, &o2, keep);
            let y3 = b.reshape(&y, &[bsz, seq, f]);
            if let Some(s) = s {
                adapter_saved = Some((y, s));
            }
            y3
        });
        let obs = adapted.as_ref().unwrap_or(inp.obs);
        let tok = self.embed.forward(b, store, obs, inp.mask);
        drop(adapted);
        let mut x = b.reshape_owned(tok, &[bsz * seq, self.d]);
        // With prefix tokens, layers from K on see m + S tokens, the first m
        // never masked; gated ones are masked here and attended to in a
        // second, prefix-only attention.
        let mut cur_seq = seq;
        let gated = self
            .prefix
            .as_ref()
            .is_some_and(|p| self.layers[p.layer].gate.is_some());
        let ext_mask = self.prefix.as_ref().map(|p| {
            let pad = if gated {
                b.upload(&vec![1.0; p.m], &[p.m, 1])
            } else {
                b.zeros(&[p.m, 1])
            };
            let m3 = b.reshape(inp.mask, &[bsz, seq, 1]);
            let e = b.prefix_concat(&pad, &m3);
            b.reshape(&e, &[bsz, p.m + seq])
        });
        let prefix_only = self.prefix.as_ref().filter(|_| gated).map(|p| {
            let limbs = b.upload(&vec![1.0; bsz * seq], &[bsz, seq, 1]);
            let e = b.prefix_concat(&b.zeros(&[p.m, 1]), &limbs);
            b.reshape(&e, &[bsz, p.m + seq])
        });
        let mut saved_layers = Vec::new();
        let (below, _) = self.grad_plan(store);
        for (i, l) in self.layers.iter().enumerate() {
            if let Some((p, pid)) = self.prefix.as_ref().and_then(|p| p.at(i).map(|id| (p, id))) {
                x = prefix_in(b, store.get(pid), &x, bsz, cur_seq, self.d, i > p.layer);
                cur_seq = seq + p.m;
            }
            let (mask, pmask) = if cur_seq == seq {
                (inp.mask, None)
            } else {
                (
                    ext_mask.as_ref().expect("prefix mask"),
                    prefix_only.as_ref(),
                )
            };
            let (y, s) = l.forward(b, store, x, mask, pmask, bsz, cur_seq, keep && below[i + 1]);
            saved_layers.push(s);
            x = y;
        }
        if cur_seq != seq {
            // The decoders read the limb positions only.
            let x3 = b.reshape_owned(x, &[bsz, cur_seq, self.d]);
            let (_, limbs) = b.prefix_concat_backward(&x3, cur_seq - seq);
            x = b.reshape_owned(limbs, &[bsz * seq, self.d]);
        }
        let mut hf_saved = None;
        let dec_in = match (&self.hfield, inp.hfield) {
            (Some(enc), Some(h)) => {
                let (feat, s) = enc.forward(b, store, h, keep);
                let x3 = b.reshape(&x, &[bsz, seq, self.d]);
                let cat = b.concat_broadcast(&x3, &feat);
                hf_saved = s;
                b.reshape_owned(cat, &[bsz * seq, self.d + enc.out_dim])
            }
            (Some(_), None) => panic!("{}: this model needs a heightfield input", self.name),
            (None, _) => x,
        };
        let (y, dec) = self.decoder.forward(b, store, &dec_in, keep);
        let saved = dec.map(|dec| NetSaved {
            adapter: adapter_saved,
            layers: saved_layers,
            hfield: hf_saved,
            dec_in,
            dec,
        });
        (y, saved)
    }

    /// Where the backward goes: `below[i]` — does anything feeding the
    /// stream into layer i train (its own prefix set excluded)? — for i in
    /// 0..=L, and `want_in[i]` — is the gradient at layer i's input wanted
    /// (`below[i]`, or its prefix set trains)? Layer i's backward runs,
    /// and its activations are kept, exactly when `below[i + 1]`.
    fn grad_plan<T: TensorLike>(&self, store: &ParamStore<T>) -> (Vec<bool>, Vec<bool>) {
        let n = self.layers.len();
        let prefix_tr = |i: usize| {
            self.prefix
                .as_ref()
                .and_then(|p| p.at(i))
                .is_some_and(|id| store.trainable(id))
        };
        let adapter_tr = self
            .input_adapter
            .as_ref()
            .is_some_and(|a| a.any_trainable(store));
        let mut below = vec![self.embed.any_trainable(store) || adapter_tr; n + 1];
        let mut want_in = vec![false; n + 1];
        for i in 0..=n {
            if i > 0 {
                below[i] = want_in[i - 1] || self.layers[i - 1].any_trainable(store);
            }
            want_in[i] = below[i] || prefix_tr(i);
        }
        (below, want_in)
    }

    /// Backward from `dy [B·S, out]`; stops below the earliest trainable
    /// parameter (the embedding's backward runs only when it or the input
    /// adapter trains).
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
        let (bsz, seq, f) = (sh[0], sh[1], sh[2]);
        let n = self.layers.len();
        let (below, want_in) = self.grad_plan(store);
        let hf_tr = self.hfield.as_ref().is_some_and(|h| h.any_trainable(store));
        let need_dec_dx = below[n] || hf_tr;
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
                if !below[n] {
                    return;
                }
                b.reshape_owned(dtok, &[bsz * seq, self.d])
            }
            None => ddec,
        };
        let m = self.prefix.as_ref().map_or(0, |p| p.m);
        let k0 = self.prefix.as_ref().map_or(n, |p| p.layer);
        if m > 0 {
            // The decoders read the limb positions: the prefix outputs get zero.
            let d3 = b.reshape_owned(dx, &[bsz, seq, self.d]);
            let z = b.zeros(&[m, self.d]);
            let full = b.prefix_concat(&z, &d3);
            dx = b.reshape_owned(full, &[bsz * (seq + m), self.d]);
        }
        for i in (0..n).rev() {
            if !below[i + 1] {
                return;
            }
            let cur = if i >= k0 { seq + m } else { seq };
            let ls = saved.layers[i].as_ref().expect("kept: its backward runs");
            match self.layers[i].backward(b, store, ls, &dx, bsz, cur, want_in[i], grads) {
                Some(g) => dx = g,
                None => return,
            }
            if let Some(pid) = self.prefix.as_ref().and_then(|p| p.at(i)) {
                let d3 = b.reshape(&dx, &[bsz, seq + m, self.d]);
                let (dp, drest) = b.prefix_concat_backward(&d3, m);
                grads.set_if_trainable(store, pid, Some(dp));
                dx = if i > k0 {
                    // Layer i's set replaced the prefix positions of layer
                    // i−1's output, which therefore get no gradient.
                    let z = b.zeros(&[m, self.d]);
                    let full = b.prefix_concat(&z, &drest);
                    b.reshape_owned(full, &[bsz * (seq + m), self.d])
                } else {
                    b.reshape_owned(drest, &[bsz * seq, self.d])
                };
            }
        }
        if !below[0] {
            return;
        }
        let dtok = b.reshape_owned(dx, &[bsz, seq, self.d]);
        let obs = match &saved.adapter {
            Some((y, _)) => b.reshape(y, &[bsz, seq, f]),
            None => b.reshape(inp.obs, &[bsz, seq, f]),
        };
        self.embed.backward(b, store, &obs, inp.mask, &dtok, grads);
        let adapter_tr = self
            .input_adapter
            .as_ref()
            .is_some_and(|a| a.any_trainable(store));
        if let (Some(a), Some((y, s)), true) = (&self.input_adapter, &saved.adapter, adapter_tr) {
            // d(adapted obs) = (dy·(1 − mask))·√d·W_embed: padded limbs'
            // embeddings are zeroed, so their observations get no gradient.
            let dy2 = b.reshape(&dtok, &[bsz * seq, self.d]);
            let masked = b.mask_rows(&dy2, inp.mask);
            let dys = b.scale(&masked, self.embed.scale());
            let g = b.linear_backward(
                y,
                store.get(self.embed.weight),
                None,
                &dys,
                false,
                true,
                true,
                false,
            );
            let dobs = g.dx.expect("dx asked for");
            let o2 = b.reshape(inp.obs, &[bsz * seq, f]);
            a.backward(b, store, &o2, s, &dobs, grads);
        }
    }
}

/// The stream entering a layer with a prefix set `p [m, d]`: at the
/// injection layer `[P; X]` (`x` holds `seq` limb tokens per sample); at a
/// later layer (`replace`), `x` already holds m + L tokens and its first m
/// are replaced by P.
fn prefix_in<B: Backend>(
    b: &B,
    p: &B::Tensor,
    x: &B::Tensor,
    bsz: usize,
    seq: usize,
    d: usize,
    replace: bool,
) -> B::Tensor {
    let m = p.shape()[0];
    let x3 = b.reshape(x, &[bsz, seq, d]);
    let limbs = if replace {
        b.prefix_concat_backward(&x3, m).1
    } else {
        x3
    };
    let l = limbs.shape()[1];
    let y = b.prefix_concat(p, &limbs);
    b.reshape_owned(y, &[bsz * (m + l), d])
}
