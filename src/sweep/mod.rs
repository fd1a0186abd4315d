//! Sweeps: the finetune runs of a study, planned from a spec, run locally
//! (a process pool) or on Slurm (a job array), and tracked per run.
//!
//! `spec` (the TOML) → `plan` (`DIR/plan.jsonl`, with `cost`'s estimate) →
//! `task` (one run: finetune, then `result.json`), driven by `pool` or by
//! `slurm`'s sbatch script; `status` reads what the runs left (`layout`),
//! `lock` and `signals` keep one task per run and let a stopped run resume.

pub mod cli;
pub mod cost;
pub mod layout;
pub mod lock;
pub mod plan;
pub mod pool;
pub mod signals;
pub mod slurm;
pub mod spec;
pub mod status;
pub mod task;
