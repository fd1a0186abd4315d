//! `morphadapt eval --trace FILE`: one episode per robot at the policy mean,
//! recorded step by step (actuator actions, torso position, reward), so a
//! gait can be inspected or replayed open loop in another simulator
//! (scripts/replay_mujoco.py does that in MuJoCo).

use super::eval::{load_eval_setup, resolve_checkpoint, EvalSetup};
use crate::device::{Backend, DeviceArg};
use crate::rl::device_policy::DevicePolicy;
use crate::rl::env_api::{ObsBatch, PolicyApi};
use crate::sim::physics_config::PhysicsArgs;
use crate::sim::physics_params::PhysicsParams;
use crate::sim::task::TaskKind;
use crate::sim::vec_env::VecEnv;
use anyhow::{Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One recorded episode.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeTrace {
    pub robot: String,
    pub file: PathBuf,
    pub task: String,
    /// Motor (joint) names in actuator (MJCF `<actuator>`) order.
    pub actuators: Vec<String>,
    /// Hinge angles / velocities after the reset, actuator order.
    pub qpos0: Vec<f32>,
    pub qvel0: Vec<f32>,
    /// Torso position after the reset.
    pub torso0: [f32; 3],
    /// The raw (unnormalised) observation after the reset, [12·52], and the
    /// masks: what a port of the observation to another simulator checks
    /// itself against, and where it takes the static features from.
    pub obs0: Vec<f32>,
    pub obs_padding_mask: Vec<f32>,
    pub act_padding_mask: Vec<f32>,
    /// The raw observation after the first control step (empty if the
    /// episode ended there): checks the velocity features of a port.
    pub obs1: Vec<f32>,
    /// Each motor's action slot (token · 2 + joint slot).
    pub actuator_slot: Vec<usize>,
    /// Per control step: the raw observation the policy saw, [12·52].
    pub obs: Vec<Vec<f32>>,
    /// Per control step: the action fed to each motor (clipped to [−1, 1]).
    pub actions: Vec<Vec<f32>>,
    /// Per control step: the torso position after it (the last step of a
    /// terminated episode is left out: the env has already reset).
    pub torso: Vec<[f32; 3]>,
    pub rewards: Vec<f32>,
    pub ret: f64,
    pub len: usize,
    pub terminated: bool,
    /// The physics the episode ran in.
    pub physics: PhysicsParams,
}

pub struct TraceOptions {
    pub checkpoint: PathBuf,
    pub robots: Vec<PathBuf>,
    pub task: Option<String>,
    pub device: DeviceArg,
    pub seed: u64,
    pub out: PathBuf,
    /// Changes to the checkpoint's own physics.
    pub physics: PhysicsArgs,
}

/// Records one episode per robot and writes them (a JSON list) to `o.out`.
pub fn trace(o: &TraceOptions) -> Result<Vec<EpisodeTrace>> {
    let path = resolve_checkpoint(&o.checkpoint)?;
    let eps = match crate::device::select::resolve(o.device)? {
        crate::device::Resolved::Cpu => trace_on(&crate::reference::CpuBackend::new(), &path, o)?,
        crate::device::Resolved::Wgpu(a) => {
            trace_on(&crate::kernels::GpuBackend::new(a)?, &path, o)?
        }
    };
    crate::util::atomic::write_atomic(&o.out, &serde_json::to_vec(&eps)?)
        .with_context(|| format!("writing the trace {}", o.out.display()))?;
    Ok(eps)
}

fn trace_on<B: Backend>(b: &B, path: &Path, o: &TraceOptions) -> Result<Vec<EpisodeTrace>> {
    let EvalSetup {
        model,
        robots,
        task,
        obs_norm,
        physics,
    } = load_eval_setup(b, path, None, &o.robots, o.task.as_deref())?;
    let physics = o.physics.apply(&physics)?.params();
    let mut policy = DevicePolicy::new(b, model);
    let mut out = Vec::new();
    for (k, file) in robots.iter().enumerate() {
        let mut env = VecEnv::with_params(
            std::slice::from_ref(file),
            TaskKind::parse(&task)?,
            1,
            o.seed.wrapping_add(k as u64),
            physics,
        )?;
        out.push(record_episode(
            &mut env,
            file,
            &task,
            &mut policy,
            &obs_norm,
        )?);
    }
    Ok(out)
}

/// Runs env 0 of `env` to the end of its current episode at the policy mean.
pub fn record_episode<P: PolicyApi>(
    env: &mut VecEnv,
    file: &Path,
    task: &str,
    policy: &mut P,
    obs_norm: &crate::rl::normalizer::ObsNormalizer,
) -> Result<EpisodeTrace> {
    let robot = env.robots()[env.robot_of(0)].clone();
    let (q0, v0) = env.joint_state(0);
    let o0 = env.obs();
    let mut t = EpisodeTrace {
        robot: robot.name().to_string(),
        file: file.to_path_buf(),
        task: task.to_string(),
        actuators: robot
            .template
            .actuators
            .iter()
            .map(|a| a.name.clone())
            .collect(),
        qpos0: q0.to_vec(),
        qvel0: v0.to_vec(),
        torso0: env.torso_position(0),
        obs0: o0.obs.to_vec(),
        obs_padding_mask: o0.obs_padding_mask.to_vec(),
        act_padding_mask: o0.act_padding_mask.to_vec(),
        obs1: Vec::new(),
        actuator_slot: robot.layout.actuator_slot.clone(),
        obs: Vec::new(),
        actions: Vec::new(),
        torso: Vec::new(),
        rewards: Vec::new(),
        ret: 0.0,
        len: 0,
        terminated: false,
        physics: env.params(),
    };
    // the time limit ends every episode; this only guards a broken env
    for _ in 0..100_000 {
        let o = env.obs();
        t.obs.push(o.obs.to_vec());
        let mut batch = ObsBatch {
            n: 1,
            obs: o.obs.to_vec(),
            obs_mask: o.obs_padding_mask.to_vec(),
            act_mask: o.act_padding_mask.to_vec(),
            hfield: o.hfield.to_vec(),
        };
        obs_norm.normalize(&mut batch.obs);
        let (mu, _) = policy.act(&batch)?;
        t.actions.push(
            robot
                .layout
                .actuator_slot
                .iter()
                .map(|&s| mu[s].clamp(-1.0, 1.0))
                .collect(),
        );
        let step = env.step(&mu);
        t.rewards.push(step.reward[0]);
        if let Some(ep) = step.episodes.first() {
            t.ret = ep.ret;
            t.len = ep.len as usize;
            t.terminated = step.terminated[0] > 0.5;
            return Ok(t);
        }
        t.torso.push(env.torso_position(0));
        if t.obs1.is_empty() {
            t.obs1 = env.obs().obs.to_vec();
        }
    }
    anyhow::bail!("{}: the traced episode never ended", file.display())
}
