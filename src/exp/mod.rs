//! Experiments: pretrain and finetune on one run loop, eval, checkpoints,
//! metrics.

pub mod bench_finetune;
pub mod bench_memory;
pub mod bench_train;
pub mod checkpoint;
pub mod checkpoint_header;
pub mod cli;
pub mod config;
pub mod demo;
pub mod demo_targets;
pub mod demo_transfer;
pub mod eval;
pub mod finetune;
pub mod metrics;
pub mod policy_cli;
pub mod pretrain;
pub mod robot_record;
pub mod run_cli;
pub mod run_loop;
pub mod trace;
