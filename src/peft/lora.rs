//! `lora`: LoRA pairs on the attention (`self_attn.in_proj`,
//! `self_attn.out_proj`) and/or MLP (`linear1`, `linear2`) linears of the
//! given layers. The paper's init: `lora_A` zero and `lora_B` ~ N(0, std²),
//! so step 0 computes the base exactly (peft's default is the reverse).

use super::net::Net;
use super::spec::{LoraGroup, MethodSpec};
use crate::device::{Backend, TensorLike};
use crate::model::init::{self, InitRng};
use crate::model::lora::{lora_scale, LoraSlot, LoraTarget};
use crate::model::ActorCritic;

/// The linears a target group wraps.
pub fn group_targets(g: LoraGroup) -> [LoraTarget; 2] {
    match g {
        LoraGroup::Attn => [LoraTarget::InProj, LoraTarget::OutProj],
        LoraGroup::Mlp => [LoraTarget::Linear1, LoraTarget::Linear2],
    }
}

/// The targets of a spec, in `LORA_TARGETS` order.
pub fn targets(spec: &MethodSpec) -> Vec<LoraTarget> {
    let mut v: Vec<LoraTarget> = spec
        .lora_targets
        .iter()
        .flat_map(|&g| group_targets(g))
        .collect();
    v.sort();
    v
}

/// `{net}transformer_encoder.layers.{i}.{module}.lora_A.weight` (and `_B`).
pub fn factor_names(net: Net, layer: usize, t: LoraTarget) -> (String, String) {
    let base = format!(
        "{}transformer_encoder.layers.{layer}.{}",
        net.prefix(),
        t.module()
    );
    (
        format!("{base}.lora_A.weight"),
        format!("{base}.lora_B.weight"),
    )
}

/// Adds the LoRA pairs of `spec` to `net`, drawing lora_B from `rng`.
pub fn attach<B: Backend>(
    b: &B,
    model: &mut ActorCritic<B>,
    net: Net,
    spec: &MethodSpec,
    rng: &mut InitRng,
) {
    let r = spec.rank;
    let scale = lora_scale(spec.alpha as f32, r, spec.rslora);
    for &i in &spec.layers {
        for t in targets(spec) {
            let wname = format!(
                "{}transformer_encoder.layers.{i}.{}",
                net.prefix(),
                t.weight_name()
            );
            let w = model
                .params()
                .by_name(&wname)
                .unwrap_or_else(|| panic!("{wname}: the model has this layer"));
            let (out, inp) = (w.value.shape()[0], w.value.shape()[1]);
            let (na, nb) = factor_names(net, i, t);
            let bm: Vec<f32> = init::normal(rng, r * out)
                .into_iter()
                .map(|v| v * spec.lora_init_std as f32)
                .collect();
            let a = model.add_param(b, &na, &vec![0.0; inp * r], &[inp, r]);
            let bid = model.add_param(b, &nb, &bm, &[r, out]);
            for id in [a, bid] {
                model.params_mut().param_mut(id).file_transposed = true;
            }
            net.get_mut(model).layers[i].lora[t as usize] = Some(LoraSlot { a, b: bid, scale });
        }
    }
}
