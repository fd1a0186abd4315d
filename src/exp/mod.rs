//! Experiments: pretrain, eval, checkpoints, metrics, reports.

pub mod bench_train;
pub mod checkpoint;
pub mod checkpoint_header;
pub mod cli;
pub mod config;
pub mod demo;
pub mod eval;
pub mod metrics;
pub mod policy_cli;
pub mod pretrain;
pub mod run_cli;
pub mod trace;
