//! Applying a method to a model: which tensors train, and the tensors the
//! method adds. Everything else is frozen: no gradient, no Adam state, its
//! bits unchanged by training.

use super::net::{Net, NETS};
use super::spec::{Critic, EmbedPart, Method, MethodSpec};
use super::{decoder, embedding, full, input_adapter, layers, lora, prefix};
use crate::device::Backend;
use crate::model::checkpoint::Checkpoint;
use crate::model::init;
use crate::model::ActorCritic;
use anyhow::{bail, Result};

/// The checkpoint metadata key holding a run's `MethodSpec` (JSON).
pub const META_PEFT: &str = "morphadapt.peft";

/// Does the critic train whole (`--critic full`) instead of getting the method?
pub fn critic_full(spec: &MethodSpec) -> bool {
    spec.method.keys().contains(&"critic") && spec.critic == Critic::Full
}

/// The nets the method itself is applied to (peft's `target_networks`).
pub fn target_nets(spec: &MethodSpec) -> Vec<Net> {
    if critic_full(spec) {
        vec![Net::Mu]
    } else {
        NETS.to_vec()
    }
}

/// The existing state_dict modules a direct method trains in `net`.
pub fn direct_modules(spec: &MethodSpec, net: Net, has_hfield: bool) -> Vec<String> {
    match spec.method {
        Method::Layers => layers::modules(net, spec),
        Method::Embedding => embedding::modules(net, spec),
        Method::Decoder => decoder::modules(net, has_hfield),
        _ => vec![],
    }
}

/// Modules saved whole in an adapter file (peft's `modules_to_save`): a
/// direct method's modules, and the critic when it trains whole.
pub fn modules_to_save(spec: &MethodSpec, has_hfield: bool) -> Vec<String> {
    let mut v: Vec<String> = target_nets(spec)
        .into_iter()
        .flat_map(|n| direct_modules(spec, n, has_hfield))
        .collect();
    if critic_full(spec) {
        v.push(Net::V.name().to_string());
    }
    v
}

/// Does parameter `name` belong to module `module` (`mu_net.decoder`
/// holds `mu_net.decoder.0.weight`)?
pub fn in_module(name: &str, module: &str) -> bool {
    name.strip_prefix(module)
        .is_some_and(|r| r.is_empty() || r.starts_with('.'))
}

/// Freezes everything, then applies `spec` to each net: the method's own
/// tensors are drawn from a stream of `seed`; `prefix_tokens` holds the
/// pretrained prefix tokens when `--prefix-init` is a directory.
pub fn apply<B: Backend>(
    b: &B,
    model: &mut ActorCritic<B>,
    spec: &MethodSpec,
    seed: u64,
    prefix_tokens: Option<&Checkpoint>,
) -> Result<()> {
    if spec.method == Method::Embedding
        && spec.embedding == EmbedPart::Pos
        && !model.config().pos_embedding
    {
        bail!(
            "--method embedding --embedding pos would train nothing: the base has no \
             positional table (model pos_embedding = false; its pos_embedding.pe is zero and \
             fixed)"
        );
    }
    model.params_mut().set_trainable_where(|_| true, false);
    // A stream of its own, so the method's init never shifts a scratch model's.
    let mut rng = init::rng(seed ^ 0x7065_6674_5f69_6e69);
    let has_hf = model.config().has_hfield();
    for net in NETS {
        if net == Net::V && critic_full(spec) {
            full::train_whole(model, net);
            continue;
        }
        match spec.method {
            Method::E2e | Method::Scratch => full::train_whole(model, net),
            Method::ZeroShot => {}
            Method::Layers | Method::Embedding | Method::Decoder => {
                let mods = direct_modules(spec, net, has_hf);
                model
                    .params_mut()
                    .set_trainable_where(|n| mods.iter().any(|m| in_module(n, m)), true);
            }
            Method::Lora => lora::attach(b, model, net, spec, &mut rng),
            Method::Adapter => input_adapter::attach(b, model, net, spec, &mut rng),
            Method::Prefix => prefix::attach(b, model, net, spec, prefix_tokens, &mut rng)?,
        }
    }
    Ok(())
}
