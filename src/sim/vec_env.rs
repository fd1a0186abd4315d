//! N environments over M robots, stepped in parallel with rayon, writing
//! straight into contiguous f32 batch buffers in the layout the device
//! buffers take (row-major, one row per environment; `bytemuck::cast_slice`
//! them as they are).
//!
//! API (used by the PPO code):
//! - `VecEnv::new(&files, task, num_envs, seed)` or
//!   `VecEnv::from_robots(robots, task, num_envs, seed, params)`: env i starts
//!   on robot i mod M; later resets draw the robot ∝ `set_robot_weights`.
//! - `obs()` → [`BatchObs`]: `obs` [N, 12·52], `obs_padding_mask` [N, 12],
//!   `act_padding_mask` [N, 24] (1.0 = padding), `hfield` [N, H] (H = 0 on
//!   flat, `hfield_dim()` otherwise).
//! - `step(&actions /* [N, 24], slot k = token k/2, joint k%2 */)` →
//!   [`StepOutput`]: reward [N], terminated [N], truncated [N] (1.0/0.0), the
//!   final observation (and its masks / hfield) of every env that finished
//!   this step, taken before its auto-reset (rows of other envs are stale),
//!   and the episodes that finished (env, robot, return, length).
//!   `obs()` afterwards holds the first observation of the new episodes.
//! - `unstable_episodes()`: episodes ended by a non-finite or exploding state
//!   (they count as terminated; their final observation is zeroed).
//!
//! Every env has its own RNG stream (seed, env index), so results are
//! bit-identical for any thread count; `step` runs in the current rayon pool
//! (`pool.install(|| venv.step(..))` to choose the threads).
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::layout::{ACT_SLOTS, MAX_LIMBS, OBS_DIM};
use super::morphology::Morphology;
use super::observation::{write_obs, BodyState, ObsLayout};
use super::physics::{PhysicsParams, RobotTemplate};
use super::task::{Env, TaskKind};
use super::terrain;

/// A robot loaded for simulation: the rapier template, MuJoCo-compiled
/// morphology and the observation layout built from it.
pub struct Robot {
    pub template: RobotTemplate,
    pub morph: Morphology,
    pub layout: ObsLayout,
}

impl Robot {
    pub fn load(path: &Path) -> Result<Self> {
        let morph = super::mjcf::load(path)?;
        let layout = ObsLayout::new(&morph)?;
        let template = RobotTemplate::load(path)?;
        let file = path.display();
        if template.body_names.len() != morph.bodies.len() {
            bail!(
                "robot file {file}: rapier built {} bodies, MuJoCo's compile has {}",
                template.body_names.len(),
                morph.bodies.len()
            );
        }
        for (a, b) in template.body_names.iter().zip(&morph.bodies) {
            if a != &b.name {
                bail!(
                    "robot file {file}: body order differs (`{a}` vs `{}`)",
                    b.name
                );
            }
        }
        if template.actuators.len() != morph.dof {
            bail!(
                "robot file {file}: {} motors in rapier, {} in the morphology",
                template.actuators.len(),
                morph.dof
            );
        }
        for (i, a) in template.actuators.iter().enumerate() {
            let (b, j) = morph
                .joints()
                .find(|(_, j)| j.actuator == Some(i))
                .with_context(|| format!("robot file {file}: motor {i} has no joint"))?;
            if j.name != a.name || b != a.body_index {
                bail!(
                    "robot file {file}: motor {i} drives `{}` in rapier, `{}` in MuJoCo's compile",
                    a.name,
                    j.name
                );
            }
        }
        Ok(Self {
            template,
            morph,
            layout,
        })
    }

    pub fn name(&self) -> &str {
        &self.template.name
    }
}

/// Robot files of a directory (its `xml/` subdirectory if there is one), in
/// file-name order.
pub fn list_robot_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let d = if dir.join("xml").is_dir() {
        dir.join("xml")
    } else {
        dir.to_path_buf()
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&d)
        .with_context(|| format!("robot directory {}: cannot read", d.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "xml"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("robot directory {}: no .xml files", d.display());
    }
    Ok(files)
}

/// The batch buffers, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct BatchObs<'a> {
    pub num_envs: usize,
    pub hfield_dim: usize,
    /// [N, MAX_LIMBS · LIMB_FEATS]
    pub obs: &'a [f32],
    /// [N, MAX_LIMBS], 1.0 = padding token
    pub obs_padding_mask: &'a [f32],
    /// [N, ACT_SLOTS], 1.0 = no joint in that slot
    pub act_padding_mask: &'a [f32],
    /// [N, hfield_dim]
    pub hfield: &'a [f32],
}

/// One finished episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeInfo {
    pub env: usize,
    pub robot: usize,
    pub ret: f64,
    pub len: u32,
    pub unstable: bool,
    pub truncated: bool,
}

/// What `step` returns (buffers reused between steps).
#[derive(Clone, Debug, Default)]
pub struct StepOutput {
    pub reward: Vec<f32>,
    pub terminated: Vec<f32>,
    pub truncated: Vec<f32>,
    /// Rows valid where terminated or truncated is 1: the observation the
    /// episode ended in (before the auto-reset), with its robot's masks.
    pub final_obs: Vec<f32>,
    pub final_obs_padding_mask: Vec<f32>,
    pub final_act_padding_mask: Vec<f32>,
    pub final_hfield: Vec<f32>,
    /// Episodes finished this step, in env order.
    pub episodes: Vec<EpisodeInfo>,
}

struct Slot {
    env: Env,
    robot: usize,
    rng: ChaCha8Rng,
    actions: Vec<f32>,
    bodies: Vec<BodyState>,
    qpos: Vec<f32>,
    qvel: Vec<f32>,
    /// Scratch for the body velocities read each step (no per-step allocation).
    vels: Vec<(rapier3d::prelude::Vector, rapier3d::prelude::Vector)>,
}

/// Mutable rows of one env in every batch buffer.
struct Rows<'a> {
    obs: &'a mut [f32],
    obs_mask: &'a mut [f32],
    act_mask: &'a mut [f32],
    hfield: &'a mut [f32],
    final_obs: &'a mut [f32],
    final_obs_mask: &'a mut [f32],
    final_act_mask: &'a mut [f32],
    final_hfield: &'a mut [f32],
    reward: &'a mut f32,
    terminated: &'a mut f32,
    truncated: &'a mut f32,
}

fn rows(buf: &mut [f32], width: usize, n: usize) -> Vec<&mut [f32]> {
    if width == 0 {
        (0..n).map(|_| <&mut [f32]>::default()).collect()
    } else {
        buf.chunks_mut(width).collect()
    }
}

/// Index k with probability weights[k] / total.
fn draw_robot(rng: &mut ChaCha8Rng, weights: &[f64], total: f64) -> usize {
    let mut u = rng.gen::<f64>() * total;
    for (k, w) in weights.iter().enumerate() {
        if u < *w {
            return k;
        }
        u -= w;
    }
    // Rounding at the top end: the last robot with a non-zero weight.
    weights.iter().rposition(|w| *w > 0.0).unwrap_or(0)
}

pub struct VecEnv {
    robots: Vec<Arc<Robot>>,
    task: TaskKind,
    params: PhysicsParams,
    slots: Vec<Slot>,
    weights: Vec<f64>,
    hfield_offsets: Vec<(f32, f32)>,
    hfield_dim: usize,
    obs: Vec<f32>,
    obs_mask: Vec<f32>,
    act_mask: Vec<f32>,
    hfield: Vec<f32>,
    out: StepOutput,
    unstable_episodes: u64,
}

impl VecEnv {
    /// Load `robot_files` and build `num_envs` environments.
    pub fn new(
        robot_files: &[PathBuf],
        task: TaskKind,
        num_envs: usize,
        seed: u64,
    ) -> Result<Self> {
        Self::with_params(robot_files, task, num_envs, seed, PhysicsParams::default())
    }

    pub fn with_params(
        robot_files: &[PathBuf],
        task: TaskKind,
        num_envs: usize,
        seed: u64,
        params: PhysicsParams,
    ) -> Result<Self> {
        let robots = robot_files
            .iter()
            .map(|p| Robot::load(p).map(Arc::new))
            .collect::<Result<Vec<_>>>()?;
        Self::from_robots(robots, task, num_envs, seed, params)
    }

    pub fn from_robots(
        robots: Vec<Arc<Robot>>,
        task: TaskKind,
        num_envs: usize,
        seed: u64,
        params: PhysicsParams,
    ) -> Result<Self> {
        if robots.is_empty() {
            bail!("VecEnv: no robots");
        }
        if num_envs == 0 {
            bail!("VecEnv: num_envs must be at least 1");
        }
        let hfield_offsets = if task == TaskKind::Flat {
            Vec::new()
        } else {
            terrain::hfield_offsets()
        };
        let hfield_dim = hfield_offsets.len();
        let slots: Vec<Slot> = (0..num_envs)
            .into_par_iter()
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(i as u64);
                let robot = i % robots.len();
                let r = &robots[robot];
                let env = Env::new(&r.template, task, params, &mut rng);
                Slot {
                    env,
                    robot,
                    rng,
                    actions: vec![0.0; r.template.actuators.len()],
                    bodies: vec![BodyState::default(); r.template.body_handles.len()],
                    qpos: vec![0.0; r.template.actuators.len()],
                    qvel: vec![0.0; r.template.actuators.len()],
                    vels: Vec::new(),
                }
            })
            .collect();
        let m = robots.len();
        let mut v = Self {
            robots,
            task,
            params,
            slots,
            weights: vec![1.0; m],
            hfield_offsets,
            hfield_dim,
            obs: vec![0.0; num_envs * OBS_DIM],
            obs_mask: vec![0.0; num_envs * MAX_LIMBS],
            act_mask: vec![0.0; num_envs * ACT_SLOTS],
            hfield: vec![0.0; num_envs * hfield_dim],
            out: StepOutput {
                reward: vec![0.0; num_envs],
                terminated: vec![0.0; num_envs],
                truncated: vec![0.0; num_envs],
                final_obs: vec![0.0; num_envs * OBS_DIM],
                final_obs_padding_mask: vec![0.0; num_envs * MAX_LIMBS],
                final_act_padding_mask: vec![0.0; num_envs * ACT_SLOTS],
                final_hfield: vec![0.0; num_envs * hfield_dim],
                episodes: Vec::new(),
            },
            unstable_episodes: 0,
        };
        v.write_all_obs();
        Ok(v)
    }

    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }
    pub fn num_robots(&self) -> usize {
        self.robots.len()
    }
    pub fn task(&self) -> TaskKind {
        self.task
    }
    pub fn params(&self) -> PhysicsParams {
        self.params
    }
    pub fn hfield_dim(&self) -> usize {
        self.hfield_dim
    }
    pub fn robots(&self) -> &[Arc<Robot>] {
        &self.robots
    }
    pub fn robot_names(&self) -> Vec<String> {
        self.robots.iter().map(|r| r.name().to_string()).collect()
    }
    /// The robot each env is running now.
    pub fn env_robots(&self) -> Vec<usize> {
        self.slots.iter().map(|s| s.robot).collect()
    }
    pub fn unstable_episodes(&self) -> u64 {
        self.unstable_episodes
    }

    /// Resets draw robot r with probability weights[r] / Σ weights.
    pub fn set_robot_weights(&mut self, weights: &[f64]) -> Result<()> {
        if weights.len() != self.robots.len() {
            bail!(
                "set_robot_weights: {} weights for {} robots",
                weights.len(),
                self.robots.len()
            );
        }
        if weights.iter().any(|w| !w.is_finite() || *w < 0.0) || weights.iter().sum::<f64>() <= 0.0
        {
            bail!("set_robot_weights: weights must be finite, ≥ 0 and not all 0");
        }
        self.weights = weights.to_vec();
        Ok(())
    }

    /// Put env i on robot i mod M and start new episodes everywhere.
    pub fn assign_robots_round_robin(&mut self) {
        let m = self.robots.len();
        let robots = &self.robots;
        self.slots.par_iter_mut().enumerate().for_each(|(i, s)| {
            let r = i % m;
            let changed = r != s.robot;
            s.robot = r;
            Self::reset_slot(s, &robots[r], changed);
        });
        self.write_all_obs();
    }

    /// Set env `env`'s torso velocity (world frame), e.g. to NaN to check the
    /// instability handling. For tests and diagnostics.
    pub fn set_torso_velocity(&mut self, env: usize, v: [f32; 3]) {
        let s = &mut self.slots[env];
        let t = &self.robots[s.robot].template;
        let ang = s.env.sim.world.bodies[t.torso()].angvel();
        s.env
            .sim
            .set_torso_velocity(t, rapier3d::prelude::Vector::new(v[0], v[1], v[2]), ang);
    }

    /// Teleport env `env`'s torso to `p` (world frame), joints unchanged.
    /// For tests and diagnostics.
    pub fn set_torso_position(&mut self, env: usize, p: [f32; 3]) {
        let s = &mut self.slots[env];
        let t = &self.robots[s.robot].template;
        let mut pose = *s.env.sim.world.bodies[t.torso()].position();
        pose.translation = rapier3d::prelude::Vector::new(p[0], p[1], p[2]);
        s.env.sim.set_torso_pose(t, pose);
    }

    /// Env `env`'s torso position (world frame), for traces.
    pub fn torso_position(&self, env: usize) -> [f32; 3] {
        let s = &self.slots[env];
        let p = s.env.torso_pos(&self.robots[s.robot].template);
        [p.x, p.y, p.z]
    }

    /// Env `env`'s hinge angles and velocities (rad, rad/s) in actuator
    /// order, as of its last observation.
    pub fn joint_state(&self, env: usize) -> (&[f32], &[f32]) {
        let s = &self.slots[env];
        (&s.qpos, &s.qvel)
    }

    /// The robot env `env` currently runs (index into `robots()`).
    pub fn robot_of(&self, env: usize) -> usize {
        self.slots[env].robot
    }

    pub fn obs(&self) -> BatchObs<'_> {
        BatchObs {
            num_envs: self.slots.len(),
            hfield_dim: self.hfield_dim,
            obs: &self.obs,
            obs_padding_mask: &self.obs_mask,
            act_padding_mask: &self.act_mask,
            hfield: &self.hfield,
        }
    }

    fn reset_slot(s: &mut Slot, robot: &Robot, changed: bool) {
        s.env.reset(&robot.template, changed, &mut s.rng);
        if changed {
            let n = robot.template.actuators.len();
            s.actions = vec![0.0; n];
            s.qpos = vec![0.0; n];
            s.qvel = vec![0.0; n];
            s.bodies = vec![BodyState::default(); robot.template.body_handles.len()];
        }
    }

    fn read_state(s: &mut Slot, robot: &Robot) {
        let t = &robot.template;
        // velocities from the joint state, not the lagging rigid-body copies
        s.env.sim.body_velocities(t, &mut s.vels);
        for ((b, &h), &(v, w)) in s.bodies.iter_mut().zip(&t.body_handles).zip(&s.vels) {
            let rb = &s.env.sim.world.bodies[h];
            let p = rb.translation();
            let q = *rb.rotation();
            *b = BodyState {
                pos: [p.x, p.y, p.z],
                linvel: [v.x, v.y, v.z],
                angvel: [w.x, w.y, w.z],
                quat: [q.w, q.x, q.y, q.z],
            };
        }
        for (i, a) in t.actuators.iter().enumerate() {
            let (q, v) = s.env.sim.joint_state(a);
            s.qpos[i] = q;
            s.qvel[i] = v;
        }
    }

    fn write_rows(
        s: &mut Slot,
        robot: &Robot,
        offsets: &[(f32, f32)],
        obs: &mut [f32],
        obs_mask: &mut [f32],
        act_mask: &mut [f32],
        hfield: &mut [f32],
    ) {
        Self::read_state(s, robot);
        write_obs(&robot.layout, &s.bodies, &s.qpos, &s.qvel, obs);
        obs_mask.copy_from_slice(&robot.layout.obs_padding_mask);
        act_mask.copy_from_slice(&robot.layout.act_padding_mask);
        s.env.write_hfield(&robot.template, offsets, hfield);
    }

    fn write_all_obs(&mut self) {
        let n = self.slots.len();
        let h = self.hfield_dim;
        let robots = &self.robots;
        let offsets = &self.hfield_offsets;
        let obs = self.obs.chunks_mut(OBS_DIM);
        let om = self.obs_mask.chunks_mut(MAX_LIMBS);
        let am = self.act_mask.chunks_mut(ACT_SLOTS);
        let hf = rows(&mut self.hfield, h, n);
        let mut rows: Vec<_> = obs.zip(om).zip(am).zip(hf).collect();
        self.slots
            .par_iter_mut()
            .zip(rows.par_iter_mut())
            .for_each(|(s, (((o, om), am), hf))| {
                let r = &robots[s.robot];
                Self::write_rows(s, r, offsets, o, om, am, hf);
            });
    }

    /// Step every env with `actions` [N, ACT_SLOTS] (padding slots ignored).
    pub fn step(&mut self, actions: &[f32]) -> &StepOutput {
        let n = self.slots.len();
        assert_eq!(
            actions.len(),
            n * ACT_SLOTS,
            "actions must be [num_envs, {ACT_SLOTS}]"
        );
        let h = self.hfield_dim;
        let robots = &self.robots;
        let offsets = &self.hfield_offsets;
        let weights = &self.weights;
        let total_w: f64 = weights.iter().sum();
        let out = &mut self.out;
        let mut all: Vec<Rows> = self
            .obs
            .chunks_mut(OBS_DIM)
            .zip(self.obs_mask.chunks_mut(MAX_LIMBS))
            .zip(self.act_mask.chunks_mut(ACT_SLOTS))
            .zip(rows(&mut self.hfield, h, n))
            .zip(out.final_obs.chunks_mut(OBS_DIM))
            .zip(out.final_obs_padding_mask.chunks_mut(MAX_LIMBS))
            .zip(out.final_act_padding_mask.chunks_mut(ACT_SLOTS))
            .zip(rows(&mut out.final_hfield, h, n))
            .zip(out.reward.iter_mut())
            .zip(out.terminated.iter_mut())
            .zip(out.truncated.iter_mut())
            .map(
                |(
                    (
                        (
                            (
                                (
                                    (
                                        ((((obs, obs_mask), act_mask), hfield), final_obs),
                                        final_obs_mask,
                                    ),
                                    final_act_mask,
                                ),
                                final_hfield,
                            ),
                            reward,
                        ),
                        terminated,
                    ),
                    truncated,
                )| Rows {
                    obs,
                    obs_mask,
                    act_mask,
                    hfield,
                    final_obs,
                    final_obs_mask,
                    final_act_mask,
                    final_hfield,
                    reward,
                    terminated,
                    truncated,
                },
            )
            .collect();
        let finished: Vec<Option<EpisodeInfo>> = self
            .slots
            .par_iter_mut()
            .zip(all.par_iter_mut())
            .zip(actions.par_chunks(ACT_SLOTS))
            .enumerate()
            // One env per task: envs differ in cost (robot size, contacts),
            // and rayon's default chunks leave a thread idle at the end of
            // the step while the other finishes a chunk it cannot share.
            .with_max_len(1)
            .map(|(i, ((s, rw), act))| {
                let robot = &robots[s.robot];
                for (a, &slot) in s.actions.iter_mut().zip(&robot.layout.actuator_slot) {
                    *a = act[slot];
                }
                let r = s.env.step(&robot.template, &s.actions);
                *rw.reward = if r.unstable { 0.0 } else { r.reward };
                *rw.terminated = r.terminated as u8 as f32;
                *rw.truncated = r.truncated as u8 as f32;
                if r.unstable {
                    rw.final_obs.fill(0.0);
                    rw.final_hfield.fill(0.0);
                    rw.final_obs_mask
                        .copy_from_slice(&robot.layout.obs_padding_mask);
                    rw.final_act_mask
                        .copy_from_slice(&robot.layout.act_padding_mask);
                } else {
                    Self::write_rows(
                        s,
                        robot,
                        offsets,
                        rw.obs,
                        rw.obs_mask,
                        rw.act_mask,
                        rw.hfield,
                    );
                }
                if !(r.terminated || r.truncated) {
                    return None;
                }
                if !r.unstable {
                    rw.final_obs.copy_from_slice(rw.obs);
                    rw.final_obs_mask.copy_from_slice(rw.obs_mask);
                    rw.final_act_mask.copy_from_slice(rw.act_mask);
                    rw.final_hfield.copy_from_slice(rw.hfield);
                }
                let info = EpisodeInfo {
                    env: i,
                    robot: s.robot,
                    ret: s.env.ret,
                    len: s.env.steps,
                    unstable: r.unstable,
                    truncated: r.truncated,
                };
                // Draw the next robot ∝ weight from this env's own stream.
                let next = draw_robot(&mut s.rng, weights, total_w);
                let changed = next != s.robot || r.unstable;
                s.robot = next;
                let robot = &robots[next];
                Self::reset_slot(s, robot, changed);
                Self::write_rows(
                    s,
                    robot,
                    offsets,
                    rw.obs,
                    rw.obs_mask,
                    rw.act_mask,
                    rw.hfield,
                );
                Some(info)
            })
            .collect();
        drop(all);
        self.out.episodes.clear();
        for e in finished.into_iter().flatten() {
            if e.unstable {
                self.unstable_episodes += 1;
            }
            self.out.episodes.push(e);
        }
        &self.out
    }
}

/// Version of the bytes `VecEnv::snapshot` writes. 3: parent–child
/// contacts filtered and Metamorph's fall height, so a state saved under
/// the older physics must not be resumed as if it were this one. 4: every
/// physics setting (`PhysicsParams`) instead of four of them; format 3 is
/// still read (its four settings are the `fast` profile's or not). 5: the
/// Coriolis setting; format 4 is read as implicit Coriolis, as it ran. 6:
/// the contact model; format 5 is read as spring contacts. 7: the friction
/// cone; format 6 is read as the elliptic one.
pub const SNAPSHOT_FORMAT: u32 = 7;

/// A ChaCha8 stream exactly: seed, stream and position.
#[derive(serde::Serialize, serde::Deserialize)]
struct RngState {
    seed: [u8; 32],
    stream: u64,
    /// The 128-bit word position, low then high half.
    word_pos: [u64; 2],
}

impl RngState {
    fn of(r: &ChaCha8Rng) -> Self {
        let p = r.get_word_pos();
        Self {
            seed: r.get_seed(),
            stream: r.get_stream(),
            word_pos: [p as u64, (p >> 64) as u64],
        }
    }
    fn rng(&self) -> ChaCha8Rng {
        let mut r = ChaCha8Rng::from_seed(self.seed);
        r.set_stream(self.stream);
        r.set_word_pos(self.word_pos[0] as u128 | ((self.word_pos[1] as u128) << 64));
        r
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct GridState {
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    heights: Vec<f32>,
}

/// One env: its robot, reset stream, rapier world, terrain and episode
/// counters. The per-step scratch (actions, body states) is recomputed.
#[derive(serde::Serialize, serde::Deserialize)]
struct SlotState {
    robot: usize,
    rng: RngState,
    sim: Vec<u8>,
    grid: Option<GridState>,
    steps: u32,
    ret: f64,
    init_height: f32,
    prev_x: f32,
    reset_noise: f32,
}

/// The snapshot's layout, generic in how it stores the physics: each
/// format differs from the current one only there.
#[derive(serde::Serialize, serde::Deserialize)]
struct EnvStateLayout<P> {
    format: u32,
    task: String,
    /// The physics (must match on restore).
    params: P,
    robot_names: Vec<String>,
    weights: Vec<f64>,
    unstable_episodes: u64,
    slots: Vec<SlotState>,
    /// The observation batch at the time of the snapshot: a restore
    /// recomputes it from the state and must get these bits back.
    obs: Vec<f32>,
    obs_mask: Vec<f32>,
    act_mask: Vec<f32>,
    hfield: Vec<f32>,
}

/// The current format.
type VecEnvState = EnvStateLayout<PhysicsParams>;
/// Format 6: `PhysicsParams` without `friction_cone`.
type VecEnvStateV6 = EnvStateLayout<PhysicsParamsV6>;
/// Format 5: `PhysicsParams` without `contacts`.
type VecEnvStateV5 = EnvStateLayout<PhysicsParamsV5>;
/// Format 4: `PhysicsParams` without `contacts` and `coriolis`.
type VecEnvStateV4 = EnvStateLayout<PhysicsParamsV4>;
/// Format 3: four physics settings (substeps, solver iterations,
/// speculative limits, self contacts).
type VecEnvStateV3 = EnvStateLayout<(usize, usize, bool, bool)>;

impl<P> EnvStateLayout<P> {
    /// The same state with its physics stored as `f` makes it.
    fn map_params<Q>(self, f: impl FnOnce(P) -> Q) -> EnvStateLayout<Q> {
        EnvStateLayout {
            format: self.format,
            task: self.task,
            params: f(self.params),
            robot_names: self.robot_names,
            weights: self.weights,
            unstable_episodes: self.unstable_episodes,
            slots: self.slots,
            obs: self.obs,
            obs_mask: self.obs_mask,
            act_mask: self.act_mask,
            hfield: self.hfield,
        }
    }
}

/// `PhysicsParams` as format 6 wrote it: without `friction_cone`.
#[derive(serde::Serialize, serde::Deserialize)]
struct PhysicsParamsV6 {
    v5: PhysicsParamsV5,
    contacts: super::physics::Contacts,
}

/// `PhysicsParams` as format 5 wrote it: without `contacts`.
#[derive(serde::Serialize, serde::Deserialize)]
struct PhysicsParamsV5 {
    v4: PhysicsParamsV4,
    coriolis: super::physics::Coriolis,
}

/// `PhysicsParams` as format 4 wrote it: without `coriolis`.
#[derive(serde::Serialize, serde::Deserialize)]
struct PhysicsParamsV4 {
    substeps: usize,
    solver_iterations: usize,
    joint_limits: super::physics::JointLimits,
    limit_frequency: f64,
    limit_damping_ratio: f64,
    contact_frequency: f64,
    contact_damping_ratio: f64,
    prediction_distance: f64,
    friction_combine: super::physics::FrictionCombine,
    self_contacts: bool,
}

impl VecEnvStateV6 {
    /// Format 6 was written with rapier's circular friction bound.
    fn upgrade(self) -> VecEnvState {
        self.map_params(|p| PhysicsParams {
            contacts: p.contacts,
            ..p.v5.v4.params(p.v5.coriolis)
        })
    }
}

impl VecEnvStateV5 {
    /// Format 5 was written with rapier's spring contacts.
    fn upgrade(self) -> VecEnvState {
        self.map_params(|p| p.v4.params(p.coriolis))
    }
}

impl VecEnvStateV4 {
    /// Format 4 was written with rapier's implicit Coriolis terms.
    fn upgrade(self) -> VecEnvState {
        self.map_params(|p| p.params(super::physics::Coriolis::Implicit))
    }
}

impl PhysicsParamsV4 {
    /// These settings with `coriolis`, spring contacts and the elliptic
    /// friction cone.
    fn params(self, coriolis: super::physics::Coriolis) -> PhysicsParams {
        let p = self;
        PhysicsParams {
            substeps: p.substeps,
            solver_iterations: p.solver_iterations,
            joint_limits: p.joint_limits,
            limit_frequency: p.limit_frequency,
            limit_damping_ratio: p.limit_damping_ratio,
            contact_frequency: p.contact_frequency,
            contact_damping_ratio: p.contact_damping_ratio,
            prediction_distance: p.prediction_distance,
            friction_combine: p.friction_combine,
            self_contacts: p.self_contacts,
            coriolis,
            contacts: super::physics::Contacts::Spring,
            friction_cone: super::physics::FrictionCone::Elliptic,
        }
    }
}

impl VecEnvStateV3 {
    /// Format 3 was written by the physics that is now the `fast`
    /// profile, with at most these four settings changed.
    fn upgrade(self) -> VecEnvState {
        self.map_params(
            |(substeps, solver_iterations, speculative, self_contacts)| PhysicsParams {
                substeps,
                solver_iterations,
                joint_limits: if speculative {
                    super::physics::JointLimits::Speculative
                } else {
                    super::physics::JointLimits::Hard
                },
                self_contacts,
                ..PhysicsParams::fast()
            },
        )
    }
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

impl VecEnv {
    /// Every env's full state as bytes (bincode), for a checkpoint: what
    /// `restore` needs to go on exactly as this VecEnv would.
    pub fn snapshot(&self) -> Result<Vec<u8>> {
        let robots = &self.robots;
        let slots = self
            .slots
            .par_iter()
            .map(|s| {
                let e = &s.env;
                Ok(SlotState {
                    robot: s.robot,
                    rng: RngState::of(&s.rng),
                    sim: e
                        .sim
                        .snapshot()
                        .with_context(|| format!("env on robot {}", robots[s.robot].name()))?,
                    grid: e.grid.as_ref().map(|g| GridState {
                        x0: g.x0,
                        y0: g.y0,
                        nx: g.nx,
                        ny: g.ny,
                        heights: g.heights.clone(),
                    }),
                    steps: e.steps,
                    ret: e.ret,
                    init_height: e.init_height,
                    prev_x: e.prev_x(),
                    reset_noise: e.reset_noise,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        bincode::serialize(&VecEnvState {
            format: SNAPSHOT_FORMAT,
            task: format!("{:?}", self.task),
            params: self.params,
            robot_names: self.robot_names(),
            weights: self.weights.clone(),
            unstable_episodes: self.unstable_episodes,
            slots,
            obs: self.obs.clone(),
            obs_mask: self.obs_mask.clone(),
            act_mask: self.act_mask.clone(),
            hfield: self.hfield.clone(),
        })
        .context("serialising the environments")
    }

    /// Puts every env in the state `snapshot` wrote. The VecEnv must have
    /// the same robots (by name, in order), task, physics parameters and
    /// env count; anything else is an error saying which differs.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        // the format comes first in every layout
        let format: u32 =
            bincode::deserialize(bytes).context("saved environment state is malformed")?;
        let s: VecEnvState = match format {
            SNAPSHOT_FORMAT => {
                bincode::deserialize(bytes).context("saved environment state is malformed")?
            }
            6 => bincode::deserialize::<VecEnvStateV6>(bytes)
                .context("saved environment state (format 6) is malformed")?
                .upgrade(),
            5 => bincode::deserialize::<VecEnvStateV5>(bytes)
                .context("saved environment state (format 5) is malformed")?
                .upgrade(),
            4 => bincode::deserialize::<VecEnvStateV4>(bytes)
                .context("saved environment state (format 4) is malformed")?
                .upgrade(),
            3 => bincode::deserialize::<VecEnvStateV3>(bytes)
                .context("saved environment state (format 3) is malformed")?
                .upgrade(),
            f => bail!(
                "saved environment state has format {f}, this build reads 3 to {SNAPSHOT_FORMAT}"
            ),
        };
        let task = format!("{:?}", self.task);
        if s.task != task {
            bail!("saved environments ran task {}, these run {task}", s.task);
        }
        if s.params != self.params {
            bail!(
                "saved environments used physics {:?}, these use {:?}",
                s.params,
                self.params
            );
        }
        if s.robot_names != self.robot_names() {
            bail!(
                "saved environments ran robots {:?}, these run {:?}",
                s.robot_names,
                self.robot_names()
            );
        }
        if s.slots.len() != self.slots.len() {
            bail!(
                "saved state holds {} environments, this VecEnv has {}",
                s.slots.len(),
                self.slots.len()
            );
        }
        if s.weights.len() != self.robots.len()
            || s.slots.iter().any(|x| x.robot >= self.robots.len())
        {
            bail!("saved environment state refers to robots that are not there");
        }
        let (robots, task, params) = (&self.robots, self.task, self.params);
        let slots = s
            .slots
            .into_par_iter()
            .map(|st| {
                let r = &robots[st.robot];
                let t = &r.template;
                // Env::new's reset draws from a throw-away stream; every
                // field it set is overwritten below.
                let mut env = Env::new(t, task, params, &mut ChaCha8Rng::seed_from_u64(0));
                env.sim = super::physics::Sim::from_snapshot(t, params, &st.sim)
                    .with_context(|| format!("env on robot {}", r.name()))?;
                env.grid = st.grid.map(|g| terrain::HeightGrid {
                    x0: g.x0,
                    y0: g.y0,
                    nx: g.nx,
                    ny: g.ny,
                    heights: g.heights,
                });
                env.steps = st.steps;
                env.ret = st.ret;
                env.init_height = st.init_height;
                env.set_prev_x(st.prev_x);
                env.reset_noise = st.reset_noise;
                let n = t.actuators.len();
                Ok(Slot {
                    env,
                    robot: st.robot,
                    rng: st.rng.rng(),
                    actions: vec![0.0; n],
                    bodies: vec![BodyState::default(); t.body_handles.len()],
                    qpos: vec![0.0; n],
                    qvel: vec![0.0; n],
                    vels: Vec::new(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        self.slots = slots;
        self.weights = s.weights;
        self.unstable_episodes = s.unstable_episodes;
        self.write_all_obs();
        if !(same_bits(&self.obs, &s.obs)
            && same_bits(&self.obs_mask, &s.obs_mask)
            && same_bits(&self.act_mask, &s.act_mask)
            && same_bits(&self.hfield, &s.hfield))
        {
            bail!("the restored environments do not reproduce the saved observation");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A VecEnv's snapshot rewritten in format 3's layout with the four
    /// settings that format kept.
    fn as_format_3(bytes: &[u8], four: (usize, usize, bool, bool)) -> Vec<u8> {
        let s: VecEnvState = bincode::deserialize(bytes).unwrap();
        let mut v3 = s.map_params(|_| four);
        v3.format = 3;
        bincode::serialize(&v3).unwrap()
    }

    #[test]
    fn format_3_states_restore_as_the_fast_profile_only() {
        let d = std::env::temp_dir().join(format!("morphadapt-v3state-{}", std::process::id()));
        let files = super::super::generate::write_random(1, 3, &d).unwrap();
        let fast = PhysicsParams::fast();
        let mut a = VecEnv::with_params(&files, TaskKind::Flat, 2, 5, fast).unwrap();
        a.step(&vec![0.3; 2 * ACT_SLOTS]);
        let v3 = as_format_3(&a.snapshot().unwrap(), (1, 1, true, true));
        let mut b = VecEnv::with_params(&files, TaskKind::Flat, 2, 9, fast).unwrap();
        b.restore(&v3).unwrap();
        assert_eq!(a.obs().obs, b.obs().obs);
        let (sa, sb) = (
            a.step(&vec![-0.5; 2 * ACT_SLOTS]).reward.clone(),
            b.step(&vec![-0.5; 2 * ACT_SLOTS]).reward.clone(),
        );
        assert_eq!(sa, sb);
        // format 3 written with two iterations is not the fast profile
        let v3 = as_format_3(&a.snapshot().unwrap(), (1, 2, true, true));
        let e = format!("{:#}", b.restore(&v3).unwrap_err());
        assert!(e.contains("physics"), "{e}");
        // nor is any format-3 state the default profile, once that differs
        let mut c = VecEnv::with_params(
            &files,
            TaskKind::Flat,
            2,
            9,
            PhysicsParams {
                solver_iterations: 3,
                ..fast
            },
        )
        .unwrap();
        let v3 = as_format_3(&a.snapshot().unwrap(), (1, 1, true, true));
        assert!(c.restore(&v3).is_err());
        let mut bad = v3.clone();
        bad[..4].copy_from_slice(&2u32.to_le_bytes());
        let e = format!("{:#}", b.restore(&bad).unwrap_err());
        assert!(e.contains("format 2"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }

    /// Format 4's physics: the current settings without Coriolis and contacts.
    fn v4_params(p: PhysicsParams) -> PhysicsParamsV4 {
        PhysicsParamsV4 {
            substeps: p.substeps,
            solver_iterations: p.solver_iterations,
            joint_limits: p.joint_limits,
            limit_frequency: p.limit_frequency,
            limit_damping_ratio: p.limit_damping_ratio,
            contact_frequency: p.contact_frequency,
            contact_damping_ratio: p.contact_damping_ratio,
            prediction_distance: p.prediction_distance,
            friction_combine: p.friction_combine,
            self_contacts: p.self_contacts,
        }
    }

    /// A VecEnv's snapshot rewritten in format 4's layout (no Coriolis).
    fn as_format_4(bytes: &[u8]) -> Vec<u8> {
        let s: VecEnvState = bincode::deserialize(bytes).unwrap();
        let mut v4 = s.map_params(v4_params);
        v4.format = 4;
        bincode::serialize(&v4).unwrap()
    }

    /// A VecEnv's snapshot rewritten in format 5's layout (no contact model).
    fn as_format_5(bytes: &[u8]) -> Vec<u8> {
        let s: VecEnvState = bincode::deserialize(bytes).unwrap();
        let mut v5 = s.map_params(|p| PhysicsParamsV5 {
            v4: v4_params(p),
            coriolis: p.coriolis,
        });
        v5.format = 5;
        bincode::serialize(&v5).unwrap()
    }

    /// A VecEnv's snapshot rewritten in format 6's layout (no friction cone).
    fn as_format_6(bytes: &[u8]) -> Vec<u8> {
        let s: VecEnvState = bincode::deserialize(bytes).unwrap();
        let mut v6 = s.map_params(|p| PhysicsParamsV6 {
            v5: PhysicsParamsV5 {
                v4: v4_params(p),
                coriolis: p.coriolis,
            },
            contacts: p.contacts,
        });
        v6.format = 6;
        bincode::serialize(&v6).unwrap()
    }

    #[test]
    fn format_6_states_restore_with_the_elliptic_cone_only() {
        let pyramidal = PhysicsParams {
            friction_cone: super::super::physics::FrictionCone::Pyramidal,
            ..PhysicsParams::mujoco()
        };
        old_format_restores_only_as("v6state", PhysicsParams::mujoco(), pyramidal, as_format_6);
    }

    #[test]
    fn format_5_states_restore_with_spring_contacts_only() {
        // the mujoco profile as format 5 knew it: spring contacts
        let spring = PhysicsParams {
            contacts: super::super::physics::Contacts::Spring,
            ..PhysicsParams::mujoco()
        };
        old_format_restores_only_as("v5state", spring, PhysicsParams::mujoco(), as_format_5);
    }

    /// A state saved with `saved` and rewritten by `downgrade` into an
    /// older format restores onto a VecEnv with `saved` (which then steps
    /// exactly as the original) and onto none with `other`.
    fn old_format_restores_only_as(
        tag: &str,
        saved: PhysicsParams,
        other: PhysicsParams,
        downgrade: fn(&[u8]) -> Vec<u8>,
    ) {
        let d = std::env::temp_dir().join(format!("morphadapt-{tag}-{}", std::process::id()));
        let files = super::super::generate::write_random(1, 3, &d).unwrap();
        let mut a = VecEnv::with_params(&files, TaskKind::Flat, 2, 5, saved).unwrap();
        a.step(&vec![0.3; 2 * ACT_SLOTS]);
        let old = downgrade(&a.snapshot().unwrap());
        let mut b = VecEnv::with_params(&files, TaskKind::Flat, 2, 9, saved).unwrap();
        b.restore(&old).unwrap();
        let (sa, sb) = (
            a.step(&vec![-0.5; 2 * ACT_SLOTS]).reward.clone(),
            b.step(&vec![-0.5; 2 * ACT_SLOTS]).reward.clone(),
        );
        assert_eq!(sa, sb);
        let mut c = VecEnv::with_params(&files, TaskKind::Flat, 2, 9, other).unwrap();
        let e = format!("{:#}", c.restore(&old).unwrap_err());
        assert!(e.contains("physics"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn format_4_states_restore_with_implicit_coriolis_only() {
        let fast = PhysicsParams::fast();
        let explicit = PhysicsParams {
            coriolis: super::super::physics::Coriolis::Explicit,
            ..fast
        };
        old_format_restores_only_as("v4state", fast, explicit, as_format_4);
    }

    #[test]
    fn robots_are_drawn_in_proportion_to_their_weights() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let w = [1.0, 0.0, 3.0];
        let mut counts = [0usize; 3];
        for _ in 0..40_000 {
            counts[draw_robot(&mut rng, &w, 4.0)] += 1;
        }
        assert_eq!(counts[1], 0);
        let frac = counts[2] as f64 / 40_000.0;
        assert!((frac - 0.75).abs() < 0.01, "robot 2 drawn {frac}");
    }
}
