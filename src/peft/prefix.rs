//! `prefix`: m tokens at the input of layer K (and, with per-layer sets,
//! of every later layer). Init zero, N(0, std 0.01), or the tokens of an
//! adapter directory (the paper's second stage: prefixes pretrained over
//! the training robots with the base frozen). `--prefix-gate` adds each
//! layer's zero gains on the prefix's attention, so the model starts at
//! the base whatever the tokens' init.

use super::net::Net;
use super::spec::{MethodSpec, PrefixInit};
use crate::device::Backend;
use crate::model::checkpoint::Checkpoint;
use crate::model::init::{self, InitRng};
use crate::model::prefix::{prefix_gate_name, prefix_name, PrefixTokens};
use crate::model::ActorCritic;
use anyhow::{bail, Result};

/// The layers that get a set.
pub fn set_layers(spec: &MethodSpec, n_layers: usize) -> Vec<usize> {
    if spec.prefix_per_layer {
        (spec.prefix_layer..n_layers).collect()
    } else {
        vec![spec.prefix_layer]
    }
}

/// Adds the prefix sets; `init_tokens` holds the pretrained tokens (by
/// model name, `mu_net.prefix.4`) when the init is a directory.
pub fn attach<B: Backend>(
    b: &B,
    model: &mut ActorCritic<B>,
    net: Net,
    spec: &MethodSpec,
    init_tokens: Option<&Checkpoint>,
    rng: &mut InitRng,
) -> Result<()> {
    let d = model.config().d_model;
    let m = spec.prefix_tokens;
    let mut sets = Vec::new();
    for k in set_layers(spec, model.config().layers) {
        let name = prefix_name(net.prefix(), k);
        let data = match (&spec.prefix_init, init_tokens) {
            (PrefixInit::Zero, _) => vec![0.0; m * d],
            (PrefixInit::Normal, _) => init::normal(rng, m * d)
                .into_iter()
                .map(|v| v * 0.01)
                .collect(),
            (PrefixInit::Dir(dir), Some(ck)) => match ck.get(&name) {
                Some(t) if t.shape == [m, d] => t.data.clone(),
                Some(t) => bail!(
                    "--prefix-init {dir}: tensor {name} has shape {:?}, expected [{m}, {d}] \
                     (--prefix-tokens {m})",
                    t.shape
                ),
                None => bail!(
                    "--prefix-init {dir}: no tensor {name} (its prefix sets do not match \
                     --prefix-layer {} {})",
                    spec.prefix_layer,
                    if spec.prefix_per_layer {
                        "--prefix-per-layer"
                    } else {
                        "without --prefix-per-layer"
                    }
                ),
            },
            (PrefixInit::Dir(dir), None) => bail!("--prefix-init {dir}: tokens not loaded"),
        };
        sets.push((k, model.add_param(b, &name, &data, &[m, d])));
    }
    if spec.prefix_gate {
        // Every layer that sees the prefix positions gets its own gains.
        for k in spec.prefix_layer..model.config().layers {
            let id = model.add_param(b, &prefix_gate_name(net.prefix(), k), &vec![0.0; d], &[d]);
            net.get_mut(model).layers[k].gate = Some(id);
        }
    }
    net.get_mut(model).prefix = Some(PrefixTokens {
        m,
        layer: spec.prefix_layer,
        sets,
    });
    Ok(())
}
