//! `morphadapt adapter merge`: folds LoRA (`W + s·B·A`) and direct adapters
//! into a full checkpoint of the base's format. Prefix tokens and input
//! adapters change the computation itself and cannot be folded.

use super::adapter_file::{AdapterDir, PeftType};
use crate::model::checkpoint::{Checkpoint, HostTensor};
use crate::model::lora::{lora_scale, LoraTarget};
use anyhow::{bail, Context, Result};
use std::path::Path;

/// The merged checkpoint: the base's file with the adapter folded in (the
/// base's optimiser and environment state left out: they belong to its run).
pub fn merge(base: &Path, adapter: &Path) -> Result<Checkpoint> {
    let a = AdapterDir::load(adapter)?;
    a.check_base(base)?;
    if matches!(
        a.config.peft_type,
        PeftType::PrefixTuning | PeftType::InputAdapter
    ) {
        bail!(
            "{}: a {} adapter cannot be merged into the base's weights (it adds tokens or \
             layers, not weight deltas); evaluate it with --adapter instead",
            adapter.display(),
            serde_json::to_value(a.config.peft_type).expect("serialises")
        );
    }
    let mut ck = Checkpoint::load(base)?;
    // Check the adapter fits the base exactly (shapes, tensor set, ranks).
    {
        let b = crate::reference::CpuBackend::new();
        let (mut m, _) = super::load::load_model(&b, base)?;
        a.apply_to(&b, &mut m, base)?;
    }
    ck.tensors.retain(|k, _| !k.starts_with("adam."));
    ck.blobs.clear();
    ck.metadata
        .retain(|k, _| !k.starts_with("adam.") && k != "morphadapt.env_state_codec");
    let src = adapter.display().to_string();
    ck.set_metadata("morphadapt.merged_adapter", src);
    let alpha = a.config.lora_alpha.unwrap_or(1.0);
    let rslora = a.config.use_rslora.unwrap_or(false);
    for (name, t) in &a.tensors.tensors {
        if let Some(stem) = name.strip_suffix(".lora_A.weight") {
            let bt = a
                .tensors
                .get(&format!("{stem}.lora_B.weight"))
                .context("checked by apply_to")?;
            let (r, din) = (t.shape[0], t.shape[1]);
            let dout = bt.shape[0];
            // `…layers.4.linear1`, or `…layers.4.self_attn.in_proj`.
            let (layer_prefix, module) = match stem.find(".self_attn.") {
                Some(i) => (&stem[..i], &stem[i + 1..]),
                None => stem.rsplit_once('.').unwrap_or((stem, "")),
            };
            let target = LoraTarget::from_module(module)
                .with_context(|| format!("{}: unknown LoRA module in {name}", adapter.display()))?;
            let wname = format!("{layer_prefix}.{}", target.weight_name());
            let w = ck
                .tensors
                .get_mut(&wname)
                .with_context(|| format!("{}: no tensor {wname}", base.display()))?;
            let s = lora_scale(alpha as f32, r, rslora) as f64;
            for o in 0..dout {
                for i in 0..din {
                    let mut acc = 0f64;
                    for k in 0..r {
                        acc += bt.data[o * r + k] as f64 * t.data[k * din + i] as f64;
                    }
                    let v = &mut w.data[o * din + i];
                    *v = (*v as f64 + s * acc) as f32;
                }
            }
        } else if name.ends_with(".lora_B.weight") {
            continue;
        } else {
            // A direct module's tensor replaces the base's.
            ck.insert_tensor(name, HostTensor::new(t.shape.clone(), t.data.clone()));
        }
    }
    Ok(ck)
}
