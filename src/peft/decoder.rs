//! `decoder`: the decoder MLP, and the heightfield encoder on the terrain
//! tasks (it only feeds the decoder).

use super::net::Net;

/// The state_dict modules that train (`has_hfield`: the base has a
/// heightfield encoder).
pub fn modules(net: Net, has_hfield: bool) -> Vec<String> {
    let p = net.prefix();
    let mut v = vec![format!("{p}decoder")];
    if has_hfield {
        v.push(format!("{p}hfield_encoder"));
    }
    v
}
