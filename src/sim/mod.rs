//! Robots, tasks, observations and the vectorised environment.

pub mod cli;
pub mod env_cli;
pub mod generate;
pub mod layout;
pub mod mjcf;
pub mod mjcf_limits;
pub mod mjcf_unused;
pub mod morph_cli;
pub mod morphology;
pub mod observation;
pub mod physics;
pub mod physics_config;
pub mod physics_params;
pub mod rollout;
pub mod task;
pub mod terrain;
pub mod testset;
pub mod vec_env;
