//! The baselines: e2e (everything of the base trains), scratch (a fresh
//! model of the base's sizes, everything trains; the caller builds it) and
//! zero-shot (nothing trains).

use super::net::Net;
use crate::device::Backend;
use crate::model::ActorCritic;

/// Every tensor of `net` trains.
pub fn train_whole<B: Backend>(model: &mut ActorCritic<B>, net: Net) {
    let p = net.prefix();
    model
        .params_mut()
        .set_trainable_where(|n| n.starts_with(p), true);
}
