//! Prefix tokens (prefix tuning / P-tuning v2 deep prompts): `m` learned
//! tokens placed before the limb tokens at the input of encoder layer K,
//! with no positional embedding and never masked. Every later layer keeps
//! the m positions; with one set per layer, the m positions at the input of
//! each layer k > K are replaced by that layer's own set. The decoders read
//! only the limb positions. A gated prefix (each layer from K on holding
//! `EncoderLayer::gate`) reaches the limbs only through those gains, which
//! start at zero (LLaMA-Adapter's zero-init attention), so training starts
//! at the base.

use super::params::ParamId;

pub struct PrefixTokens {
    /// Tokens per set.
    pub m: usize,
    /// The injection layer K (0-based).
    pub layer: usize,
    /// `(layer k, P_k [m, d])`, ascending from K: one set, or one for each of
    /// K, K+1, …, L−1.
    pub sets: Vec<(usize, ParamId)>,
}

impl PrefixTokens {
    /// The set entering layer `k`, if any.
    pub fn at(&self, k: usize) -> Option<ParamId> {
        self.sets.iter().find(|(l, _)| *l == k).map(|&(_, id)| id)
    }

    pub fn ids(&self) -> Vec<ParamId> {
        self.sets.iter().map(|&(_, id)| id).collect()
    }
}

/// The state_dict-style name of the set at layer `k` of net `prefix`
/// (`mu_net.prefix.4`).
pub fn prefix_name(net_prefix: &str, k: usize) -> String {
    format!("{net_prefix}prefix.{k}")
}

/// The name of layer `k`'s gains on a gated prefix (`mu_net.prefix.gate.4`).
pub fn prefix_gate_name(net_prefix: &str, k: usize) -> String {
    format!("{net_prefix}prefix.gate.{k}")
}
