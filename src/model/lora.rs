//! LoRA on a frozen linear of an encoder layer (Hu et al. 2021, as peft):
//! `y = x·Wᵀ + b + s·(x·Aᵀ)·Bᵀ` with `lora_A [r, in]`, `lora_B [out, r]` in
//! files. In memory the factors are kept as the `lora` kernel takes them,
//! `A [in, r]` and `B [r, out]` (each a transposed parameter, see
//! `Param::file_transposed`), so no transpose runs per step.

use super::params::ParamId;

/// Which linear of an encoder layer a LoRA pair wraps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum LoraTarget {
    /// `self_attn.in_proj` (the packed q, k, v weight `[3d, d]`).
    InProj = 0,
    /// `self_attn.out_proj`.
    OutProj = 1,
    Linear1 = 2,
    Linear2 = 3,
}

pub const LORA_TARGETS: [LoraTarget; 4] = [
    LoraTarget::InProj,
    LoraTarget::OutProj,
    LoraTarget::Linear1,
    LoraTarget::Linear2,
];

impl LoraTarget {
    /// The module name peft's `target_modules` uses (state_dict path without
    /// `.weight`).
    pub fn module(self) -> &'static str {
        match self {
            LoraTarget::InProj => "self_attn.in_proj",
            LoraTarget::OutProj => "self_attn.out_proj",
            LoraTarget::Linear1 => "linear1",
            LoraTarget::Linear2 => "linear2",
        }
    }

    pub fn from_module(s: &str) -> Option<Self> {
        LORA_TARGETS.iter().copied().find(|t| t.module() == s)
    }

    /// The frozen weight's state_dict name within the layer.
    pub fn weight_name(self) -> &'static str {
        match self {
            LoraTarget::InProj => "self_attn.in_proj_weight",
            LoraTarget::OutProj => "self_attn.out_proj.weight",
            LoraTarget::Linear1 => "linear1.weight",
            LoraTarget::Linear2 => "linear2.weight",
        }
    }
}

/// One LoRA pair attached to a linear.
#[derive(Clone, Copy, Debug)]
pub struct LoraSlot {
    /// `A [in, r]` in memory.
    pub a: ParamId,
    /// `B [r, out]` in memory.
    pub b: ParamId,
    /// `alpha / r`, or `alpha / √r` with rsLoRA.
    pub scale: f32,
}

/// The scaling peft applies: `alpha / r`, or `alpha / √r` (rsLoRA).
pub fn lora_scale(alpha: f32, rank: usize, rslora: bool) -> f32 {
    if rslora {
        alpha / (rank as f32).sqrt()
    } else {
        alpha / rank as f32
    }
}
