//! morphadapt: morphology-aware transformer policies for modular robots.
//!
//! The data path, top to bottom:
//! `sim` (robots, tasks, observations, vector env) → `device` + `kernels`
//! (wgpu runtime, one launcher per `shaders/*.wgsl`) and `reference` (the CPU
//! oracle and `cpu` device) → `model` (embedding, attention layer, decoder,
//! actor-critic, named parameters, safetensors checkpoints) → `peft` (the
//! parameter-efficient methods, adapter files) → `rl` (rollouts, GAE,
//! normalisers, PPO, environment factories) → `exp` (pretrain, finetune and
//! eval on one run loop, metrics). `sweep` runs the finetune runs of a
//! study, locally or on Slurm; `demo` (`morphadapt demo`) is a one-seed
//! sweep. `stats` holds the study's statistics (test choice, rliable
//! aggregates); `report` turns a sweep's results into the study's tables and
//! figures. Each module imports only the ones before it (`stats` and
//! `report` sit beside the path, used from `sweep` on):
//! `tests/module_graph.rs` checks that the modules, and the files inside
//! each, import each other without a loop.

pub mod demo;
pub mod device;
pub mod exp;
pub mod kernels;
pub mod model;
pub mod peft;
pub mod reference;
pub mod report;
pub mod rl;
pub mod sim;
pub mod stats;
pub mod sweep;
pub mod util;
