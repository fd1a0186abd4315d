//! A tiny vectorised task with Metamorph's observation layout, for testing
//! the trainer without physics (and fast): each robot has 2–4 limbs, one
//! joint on every limb but the torso; each episode draws a sign s = ±1 per
//! joint, shown in its limb's first feature, and rewards
//! `1 − mean_j (clip(a_j) − 0.8·s_j)²` per step. An episode ends after
//! `episode_steps` (truncation) or when a step's reward falls below −1.5
//! (termination), so both episode ends occur.

use super::env_api::{Episode, ObsBatch, StepOut, VecEnvApi};
use crate::sim::layout::{ACT_SLOTS, JOINTS_PER_LIMB, LIMB_FEATS, MAX_LIMBS, OBS_DIM};
use anyhow::{ensure, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub struct ToyEnv {
    num_robots: usize,
    episode_steps: usize,
    rng: ChaCha8Rng,
    weights: Vec<f64>,
    robot: Vec<usize>,
    sign: Vec<Vec<f32>>,
    t: Vec<usize>,
    ret: Vec<f64>,
}

impl ToyEnv {
    pub fn new(num_robots: usize, num_envs: usize, episode_steps: usize, seed: u64) -> Self {
        let mut e = ToyEnv {
            num_robots,
            episode_steps,
            rng: ChaCha8Rng::seed_from_u64(seed),
            weights: vec![1.0 / num_robots as f64; num_robots],
            robot: vec![0; num_envs],
            sign: vec![Vec::new(); num_envs],
            t: vec![0; num_envs],
            ret: vec![0.0; num_envs],
        };
        for i in 0..num_envs {
            e.reset(i);
        }
        e
    }

    /// Limbs of robot `r`, torso included.
    fn limbs(r: usize) -> usize {
        2 + r % 3
    }

    fn reset(&mut self, i: usize) {
        let u: f64 = self.rng.gen();
        let mut acc = 0.0;
        let mut r = self.num_robots - 1;
        for (k, w) in self.weights.iter().enumerate() {
            acc += w;
            if u < acc {
                r = k;
                break;
            }
        }
        self.robot[i] = r;
        self.sign[i] = (1..Self::limbs(r))
            .map(|_| if self.rng.gen::<bool>() { 1.0 } else { -1.0 })
            .collect();
        self.t[i] = 0;
        self.ret[i] = 0.0;
    }

    /// Env `i`'s observation into row `k` of `b`.
    fn write_obs(&self, i: usize, b: &mut ObsBatch, k: usize) {
        let r = self.robot[i];
        let o = &mut b.obs[k * OBS_DIM..(k + 1) * OBS_DIM];
        let m = &mut b.obs_mask[k * MAX_LIMBS..(k + 1) * MAX_LIMBS];
        let a = &mut b.act_mask[k * ACT_SLOTS..(k + 1) * ACT_SLOTS];
        m.fill(1.0);
        a.fill(1.0);
        for l in 0..Self::limbs(r) {
            m[l] = 0.0;
            o[l * LIMB_FEATS + 1] = self.t[i] as f32 / self.episode_steps as f32;
            o[l * LIMB_FEATS + 2] = 1.0;
            if l > 0 {
                o[l * LIMB_FEATS] = self.sign[i][l - 1];
                a[l * JOINTS_PER_LIMB] = 0.0;
            }
        }
    }

    fn empty(n: usize) -> ObsBatch {
        ObsBatch {
            n,
            obs: vec![0.0; n * OBS_DIM],
            obs_mask: vec![0.0; n * MAX_LIMBS],
            act_mask: vec![0.0; n * ACT_SLOTS],
            hfield: Vec::new(),
        }
    }
}

impl VecEnvApi for ToyEnv {
    fn num_envs(&self) -> usize {
        self.robot.len()
    }
    fn num_robots(&self) -> usize {
        self.num_robots
    }
    fn observe(&self) -> ObsBatch {
        let mut b = Self::empty(self.num_envs());
        for i in 0..self.num_envs() {
            self.write_obs(i, &mut b, i);
        }
        b
    }
    fn step(&mut self, act: &[f32]) -> Result<StepOut> {
        let n = self.num_envs();
        ensure!(
            act.len() == n * ACT_SLOTS,
            "toy env: actions are not [N, 24]"
        );
        let mut out = StepOut {
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            ..Default::default()
        };
        let mut finals = Vec::new();
        for i in 0..n {
            let s = &self.sign[i];
            let mut err = 0f32;
            for (j, sj) in s.iter().enumerate() {
                let a = act[i * ACT_SLOTS + (j + 1) * JOINTS_PER_LIMB].clamp(-1.0, 1.0);
                err += (a - 0.8 * sj).powi(2);
            }
            let r = 1.0 - err / s.len() as f32;
            out.reward[i] = r;
            self.ret[i] += r as f64;
            self.t[i] += 1;
            out.terminated[i] = r < -1.5;
            out.truncated[i] = !out.terminated[i] && self.t[i] >= self.episode_steps;
            if out.terminated[i] || out.truncated[i] {
                if out.truncated[i] {
                    finals.push(i);
                }
                out.episodes.push(Episode {
                    env: i,
                    robot: self.robot[i],
                    ret: self.ret[i],
                    len: self.t[i],
                });
            }
        }
        let mut fin = Self::empty(finals.len());
        for (k, &i) in finals.iter().enumerate() {
            self.write_obs(i, &mut fin, k);
        }
        out.final_envs = finals;
        out.final_obs = fin;
        for ep in &out.episodes {
            let i = ep.env;
            self.reset(i);
        }
        Ok(out)
    }
    fn set_robot_weights(&mut self, w: &[f64]) -> Result<()> {
        ensure!(w.len() == self.num_robots, "toy env: one weight per robot");
        self.weights = w.to_vec();
        Ok(())
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let p = self.rng.get_word_pos();
        let st = ToyState {
            num_robots: self.num_robots,
            episode_steps: self.episode_steps,
            rng_seed: self.rng.get_seed(),
            rng_stream: self.rng.get_stream(),
            rng_word_pos: [p as u64, (p >> 64) as u64],
            weights: self.weights.clone(),
            robot: self.robot.clone(),
            sign: self.sign.clone(),
            t: self.t.clone(),
            ret: self.ret.clone(),
        };
        Ok(Some(bincode::serialize(&st)?))
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let s: ToyState = bincode::deserialize(bytes)
            .map_err(|e| anyhow::anyhow!("saved toy env state is malformed: {e}"))?;
        ensure!(
            s.num_robots == self.num_robots
                && s.episode_steps == self.episode_steps
                && s.robot.len() == self.num_envs(),
            "saved toy env state has {} robots, {} steps per episode and {} envs; \
             this env has {}, {} and {}",
            s.num_robots,
            s.episode_steps,
            s.robot.len(),
            self.num_robots,
            self.episode_steps,
            self.num_envs()
        );
        let mut rng = ChaCha8Rng::from_seed(s.rng_seed);
        rng.set_stream(s.rng_stream);
        rng.set_word_pos(s.rng_word_pos[0] as u128 | ((s.rng_word_pos[1] as u128) << 64));
        self.rng = rng;
        self.weights = s.weights;
        self.robot = s.robot;
        self.sign = s.sign;
        self.t = s.t;
        self.ret = s.ret;
        Ok(())
    }
}

/// Everything a `ToyEnv` carries between steps.
#[derive(serde::Serialize, serde::Deserialize)]
struct ToyState {
    num_robots: usize,
    episode_steps: usize,
    rng_seed: [u8; 32],
    rng_stream: u64,
    rng_word_pos: [u64; 2],
    weights: Vec<f64>,
    robot: Vec<usize>,
    sign: Vec<Vec<f32>>,
    t: Vec<usize>,
    ret: Vec<f64>,
}

/// `EnvFactory` for the toy task (robot files are only counted).
pub struct ToyFactory {
    pub episode_steps: usize,
}

impl super::env_api::EnvFactory for ToyFactory {
    type Env = ToyEnv;
    fn make(
        &self,
        robots: &[std::path::PathBuf],
        _task: &str,
        num_envs: usize,
        seed: u64,
        _physics: &crate::sim::physics_params::PhysicsParams,
    ) -> Result<ToyEnv> {
        Ok(ToyEnv::new(
            robots.len(),
            num_envs,
            self.episode_steps,
            seed,
        ))
    }
}
