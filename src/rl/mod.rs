//! Rollouts, GAE, normalisers, PPO.
