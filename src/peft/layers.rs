//! `layers`: all tensors of the given encoder layers.

use super::net::Net;
use super::spec::MethodSpec;

/// The state_dict modules that train.
pub fn modules(net: Net, spec: &MethodSpec) -> Vec<String> {
    spec.layers
        .iter()
        .map(|i| format!("{}transformer_encoder.layers.{i}", net.prefix()))
        .collect()
}
