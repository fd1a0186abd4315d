//! Rollouts, GAE, normalisers, PPO and its config section; the
//! environments a run builds (`EnvFactory`).

pub mod device_policy;
pub mod env_api;
pub mod gae;
pub mod normalizer;
pub mod physics_env;
pub mod ppo;
pub mod ppo_config;
pub mod robot_sampler;
pub mod rollout;
pub mod schedule;
pub mod state_io;
pub mod toy_env;
