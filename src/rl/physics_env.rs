//! `VecEnvApi` for the physics `VecEnv` (rapier UNIMAL robots): copies its
//! batch buffers out and keeps only the final observations PPO bootstraps
//! from (truncated, not terminated, episodes).

use super::env_api::{EnvFactory, Episode, ObsBatch, StepOut, VecEnvApi};
use crate::sim::physics_params::PhysicsParams;
use crate::sim::task::TaskKind;
use crate::sim::vec_env::VecEnv;
use anyhow::Result;
use std::path::PathBuf;

pub struct PhysicsEnv {
    pub inner: VecEnv,
}

impl VecEnvApi for PhysicsEnv {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    fn num_robots(&self) -> usize {
        self.inner.num_robots()
    }
    fn observe(&self) -> ObsBatch {
        let o = self.inner.obs();
        ObsBatch {
            n: o.num_envs,
            obs: o.obs.to_vec(),
            obs_mask: o.obs_padding_mask.to_vec(),
            act_mask: o.act_padding_mask.to_vec(),
            hfield: o.hfield.to_vec(),
        }
    }
    fn step(&mut self, act: &[f32]) -> Result<StepOut> {
        let n = self.inner.num_envs();
        let o = self.inner.step(act);
        let terminated: Vec<bool> = o.terminated.iter().map(|&x| x > 0.5).collect();
        let truncated: Vec<bool> = (0..n)
            .map(|e| o.truncated[e] > 0.5 && !terminated[e])
            .collect();
        let final_envs: Vec<usize> = (0..n).filter(|&e| truncated[e]).collect();
        let all = ObsBatch {
            n,
            obs: o.final_obs.clone(),
            obs_mask: o.final_obs_padding_mask.clone(),
            act_mask: o.final_act_padding_mask.clone(),
            hfield: o.final_hfield.clone(),
        };
        let final_obs = if final_envs.is_empty() {
            ObsBatch::default()
        } else {
            all.select(&final_envs)
        };
        Ok(StepOut {
            reward: o.reward.clone(),
            terminated,
            truncated,
            final_envs,
            final_obs,
            episodes: o
                .episodes
                .iter()
                .map(|e| Episode {
                    env: e.env,
                    robot: e.robot,
                    ret: e.ret,
                    len: e.len as usize,
                })
                .collect(),
        })
    }
    fn set_robot_weights(&mut self, w: &[f64]) -> Result<()> {
        self.inner.set_robot_weights(w)
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        self.inner.snapshot().map(Some)
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        self.inner.restore(bytes)
    }
}

/// Builds `PhysicsEnv`s from robot files.
pub struct PhysicsFactory;

impl EnvFactory for PhysicsFactory {
    type Env = PhysicsEnv;
    fn make(
        &self,
        robots: &[PathBuf],
        task: &str,
        num_envs: usize,
        seed: u64,
        physics: &PhysicsParams,
    ) -> Result<PhysicsEnv> {
        Ok(PhysicsEnv {
            inner: VecEnv::with_params(robots, TaskKind::parse(task)?, num_envs, seed, *physics)?,
        })
    }
}
