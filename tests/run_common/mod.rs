//! The tiny pretrain config that the tests running the binary share: a d 8,
//! one-layer model on the flat task and a few PPO steps. Each test picks its
//! PPO sizes, so that its run is only as long as it needs.
#![allow(dead_code)]

use std::path::Path;

/// What a test picks; the rest is fixed: d 8, 1 layer, 2 heads, FF 16, lr 1e-3.
#[derive(Clone, Copy)]
pub struct Tiny {
    pub seed: u64,
    /// `[env] num_robots` (None: the key is left out, so every robot trains).
    pub num_robots: Option<usize>,
    pub num_envs: usize,
    pub timesteps: usize,
    pub total_env_steps: usize,
    pub epochs: usize,
    pub minibatch: usize,
    /// `[run] checkpoint_every` (None: no `[run]` section).
    pub checkpoint_every: Option<usize>,
}

impl Tiny {
    /// Two robots, 2 envs × 24 steps, 4 iterations of one minibatch each, a
    /// checkpoint after every iteration.
    pub fn new(seed: u64) -> Self {
        Tiny {
            seed,
            num_robots: Some(2),
            num_envs: 2,
            timesteps: 24,
            total_env_steps: 96,
            epochs: 1,
            minibatch: 24,
            checkpoint_every: Some(1),
        }
    }

    /// The config file's text, one `key = value` per line (tests edit it by
    /// replacing a line).
    pub fn toml(&self) -> String {
        let robots = self
            .num_robots
            .map_or(String::new(), |n| format!("num_robots = {n}\n"));
        let run = self.checkpoint_every.map_or(String::new(), |k| {
            format!("[run]\ncheckpoint_every = {k}\n")
        });
        format!(
            "seed = {}\n[env]\ntask = \"flat\"\n{robots}[model]\nd_model = 8\nlayers = 1\n\
             heads = 2\nff = 16\n[ppo]\nnum_envs = {}\ntimesteps = {}\ntotal_env_steps = {}\n\
             epochs = {}\nminibatch = {}\nlr = 1e-3\n{run}",
            self.seed,
            self.num_envs,
            self.timesteps,
            self.total_env_steps,
            self.epochs,
            self.minibatch
        )
    }
}

/// A path as the `&str` an argument list takes.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}
