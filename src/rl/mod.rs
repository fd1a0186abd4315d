//! Rollouts, GAE, normalisers, PPO.

pub mod gae;
pub mod normalizer;
pub mod robot_sampler;
pub mod rollout;
pub mod schedule;
