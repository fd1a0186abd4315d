//! The tiny pretrain config that the tests running the binary share: a d 8,
//! one-layer model on the flat task and a few PPO steps. Each test picks its
//! PPO sizes, so that its run is only as long as it needs. Beside it, what
//! those tests make their inputs with: a small base, a robot that stands,
//! pretrain and eval options, an observation file, finetune's arguments, and
//! the binary's run.
#![allow(dead_code)]

use morphadapt::device::DeviceArg;
use morphadapt::exp::eval::EvalOptions;
use morphadapt::exp::pretrain::PretrainOptions;
use morphadapt::exp::quick::DEMO_ROBOT_SEED;
use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::model::{ActorCritic, ModelConfig, Task};
use morphadapt::reference::CpuBackend;
use morphadapt::sim::generate;
use morphadapt::sim::task::TaskKind;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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

/// `morphadapt ARGS`, run to its end.
pub fn morphadapt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(args)
        .output()
        .unwrap()
}

/// A small base (d 16, 2 layers, 2 heads, FF 32, std 0.4) for `task`, saved
/// at `path`, which it returns.
pub fn small_base(path: &Path, task: Task, seed: u64) -> PathBuf {
    let b = CpuBackend::new();
    let hf = TaskKind::parse(&format!("{task:?}").to_lowercase())
        .unwrap()
        .hfield_dim();
    let mut cfg = ModelConfig {
        d_model: 16,
        layers: 2,
        heads: 2,
        ff: 32,
        std: 0.4,
        ..ModelConfig::default()
    };
    cfg.set_task(task, hf).unwrap();
    ActorCritic::new(&b, cfg, seed)
        .unwrap()
        .save(&b, path)
        .unwrap();
    path.to_path_buf()
}

/// A generated robot that stands (the demo's generated pick 47), in DIR/robot.
pub fn standing_robot(dir: &Path) -> PathBuf {
    let g = generate::random_robot(47, DEMO_ROBOT_SEED).unwrap();
    generate::write_all(&[g], &dir.join("robot"))
        .unwrap()
        .remove(0)
}

/// A fresh pretrain of DIR/cfg.toml on DIR/robots into `out`, on the cpu.
pub fn pretrain_opts(dir: &Path, out: &Path) -> PretrainOptions {
    PretrainOptions {
        config: Some(dir.join("cfg.toml")),
        robots: Some(dir.join("robots")),
        out: out.to_path_buf(),
        device: DeviceArg::Cpu,
        iterations: None,
        seed: None,
        checkpoint_every: None,
        keep_checkpoints: None,
        resume: false,
        progress: false,
        physics: Default::default(),
        base: None,
    }
}

/// Writes an observation file for `policy forward`: `proprio` (bsz ×
/// proprio_dim), `obs_mask` (bsz × max_limbs) and no action padding.
pub fn save_obs(path: &Path, cfg: &ModelConfig, bsz: usize, proprio: Vec<f32>, obs_mask: Vec<f32>) {
    let mut obs = Checkpoint::new();
    obs.insert_tensor(
        "proprioceptive",
        HostTensor::new(vec![bsz, cfg.proprio_dim()], proprio),
    );
    obs.insert_tensor(
        "obs_padding_mask",
        HostTensor::new(vec![bsz, cfg.max_limbs], obs_mask),
    );
    obs.insert_tensor(
        "act_padding_mask",
        HostTensor::new(
            vec![bsz, cfg.num_actions()],
            vec![0.0; bsz * cfg.num_actions()],
        ),
    );
    obs.save(path).unwrap();
}

/// `finetune --base BASE --robot ROBOT --config CONFIG --method METHOD`
/// (more arguments to follow).
pub fn finetune_args<'a>(
    base: &'a Path,
    robot: &'a Path,
    config: &'a Path,
    method: &'a str,
) -> Vec<&'a str> {
    vec![
        "finetune",
        "--base",
        s(base),
        "--robot",
        s(robot),
        "--config",
        s(config),
        "--method",
        method,
    ]
}

/// `morphadapt ARGS`, which must succeed (else the test fails with its stderr).
pub fn succeed(args: &[&str]) -> Output {
    let o = morphadapt(args);
    assert!(
        o.status.success(),
        "morphadapt {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// An evaluation of `checkpoint` on its run's robots and task, on the cpu,
/// deterministic actions.
pub fn eval_opts(checkpoint: &Path, episodes: usize, seed: u64) -> EvalOptions {
    EvalOptions {
        checkpoint: checkpoint.to_path_buf(),
        robots: vec![],
        task: None,
        episodes,
        device: DeviceArg::Cpu,
        seed,
        adapter: None,
        sampled: false,
        physics: Default::default(),
    }
}
