//! Experiments: pretrain and finetune on one run loop (`run_loop`), eval,
//! and what the three share (`shared`); metrics, training benchmarks, and
//! the quick config (`quick`). Checkpoints are `model::checkpoint`.

pub mod bench_finetune;
pub mod bench_memory;
pub mod bench_train;
pub mod cli;
pub mod config;
pub mod eval;
pub mod finetune;
pub mod metrics;
pub mod policy_cli;
pub mod pretrain;
pub mod quick;
pub mod robot_record;
pub mod run_cli;
pub mod run_loop;
pub mod shared;
pub mod trace;

/// The checkpoint format moved to `model`; this path stays.
pub use crate::model::checkpoint;
