//! `morphadapt demo`: a pretrained base adapted to a robot it has never
//! seen, as a one-seed sweep (`transfer`, checked against the demo's
//! `targets`), or the earlier demo that pretrains the quick config from
//! scratch (`scratch`). An application of `sweep` and `exp`, above both.

pub mod cli;
pub mod scratch;
pub mod targets;
pub mod transfer;
