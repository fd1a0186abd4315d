//! `embedding`: the limb embedding (`limb_embed`, W_embed), the positional
//! table (`pos_embedding.pe`, W_pos), or both.

use super::net::Net;
use super::spec::{EmbedPart, MethodSpec};

/// The state_dict modules that train.
pub fn modules(net: Net, spec: &MethodSpec) -> Vec<String> {
    let p = net.prefix();
    match spec.embedding {
        EmbedPart::Embed => vec![format!("{p}limb_embed")],
        EmbedPart::Pos => vec![format!("{p}pos_embedding")],
        EmbedPart::Both => vec![format!("{p}limb_embed"), format!("{p}pos_embedding")],
    }
}
