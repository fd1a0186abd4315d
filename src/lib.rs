//! morphadapt: morphology-aware transformer policies for modular robots.
//!
//! The data path, top to bottom:
//! `sim` (robots, tasks, observations, vector env) → `device` + `kernels`
//! (wgpu runtime, one launcher per `shaders/*.wgsl`) and `reference` (the CPU
//! oracle and `cpu` device) → `model` (embedding, attention layer, decoder,
//! actor-critic, named parameters) → `peft` (the parameter-efficient methods,
//! adapter files) → `rl` (rollouts, GAE, normalisers, PPO) → `exp`
//! (pretrain and finetune on one run loop, eval, checkpoints, metrics).
//! `stats` holds the study's statistics (test choice, rliable aggregates).
//! `sweep` runs the finetune runs of a study, locally or on Slurm.
//! `report` turns a sweep's results into the study's tables and figures.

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
