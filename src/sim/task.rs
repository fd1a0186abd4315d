//! Metamorph's locomotion tasks on one robot: the ground each task builds,
//! reset noise, reward (torso Δx / dt) and termination.
//!
//! - flat: an unbounded plane (friction 0.7, the UNIMAL geoms' value).
//! - variable: the 110 × 40 m corridor of `terrain::variable_terrain`,
//!   regenerated at every reset.
//! - obstacle: the 100 × 40 m walled arena with 50 boxes, re-placed at every
//!   reset.
//!
//! Termination (Metamorph's wrappers): the torso's height above the terrain
//! under it (MuJoCo's `hfield_idx` cell, clipped at 0) falls to
//! `STAND_HEIGHT_RATIO × its initial height` (0.5; 0.3 on variable terrain),
//! the initial height being Metamorph's `orig_height`: the torso's rest
//! height less `FLOOR_OFFSET` (`Agent.modify_xml_step`);
//! on the two terrain tasks also within 1 m of the lateral edge. A
//! non-finite or exploding state also ends the episode (counted as
//! unstable). Episodes are truncated after `EPISODE_STEPS` control steps.
use anyhow::{bail, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::physics::{PhysicsParams, RobotTemplate, Sim, CONTROL_DT};
use super::terrain::{self, HeightGrid};

pub const EPISODE_STEPS: u32 = 1000;
/// Uniform reset noise on joint angles and on all velocities (Metamorph 5e-3).
pub const RESET_NOISE: f32 = 5e-3;
pub const GROUND_FRICTION: f32 = 0.7;
/// Metamorph's `cfg.TERRAIN.FLOOR_OFFSET`: its `orig_height`, from which the
/// fall threshold is taken, is the torso's height in the file less this
/// (the UNIMAL files start a robot's lowest point 0.15–0.2 m up).
pub const FLOOR_OFFSET: f32 = 0.2;

/// Metamorph's `orig_height` of a robot: torso rest height − FLOOR_OFFSET.
pub fn initial_height(t: &RobotTemplate) -> f32 {
    t.world.bodies[t.torso()].translation().z - FLOOR_OFFSET
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TaskKind {
    Flat,
    Variable,
    Obstacle,
}

impl TaskKind {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "flat" => Ok(Self::Flat),
            "variable" | "variable_terrain" => Ok(Self::Variable),
            "obstacle" | "obstacles" => Ok(Self::Obstacle),
            _ => bail!("unknown task `{s}` (flat | variable | obstacle)"),
        }
    }

    /// Fall threshold as a fraction of the initial torso height.
    pub fn stand_height_ratio(self) -> f32 {
        match self {
            Self::Variable => 0.3,
            _ => 0.5,
        }
    }

    /// Length of the heightfield observation (0 on flat).
    pub fn hfield_dim(self) -> usize {
        match self {
            Self::Flat => 0,
            _ => terrain::hfield_offsets().len(),
        }
    }

    /// Half the corridor/arena width (lateral edge), if any.
    fn half_width(self) -> Option<f32> {
        match self {
            Self::Flat => None,
            Self::Variable => Some(terrain::VT_WIDTH / 2.0),
            Self::Obstacle => Some(terrain::ARENA_WIDTH / 2.0),
        }
    }
}

/// What one control step produced.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepResult {
    pub reward: f32,
    /// The task ended the episode (fall, edge, or unstable physics).
    pub terminated: bool,
    /// The time limit ended it.
    pub truncated: bool,
    /// Non-finite or exploding state (then `terminated` is set too).
    pub unstable: bool,
}

/// One environment: a robot, its task's ground, and its episode counters.
pub struct Env {
    pub task: TaskKind,
    pub sim: Sim,
    /// Heights for the observation and termination (None on flat).
    pub grid: Option<HeightGrid>,
    pub steps: u32,
    pub ret: f64,
    /// Metamorph's `orig_height` (`initial_height`): the fall threshold is
    /// `stand_height_ratio` × this.
    pub init_height: f32,
    prev_x: f32,
    /// Half-width of the uniform reset noise (RESET_NOISE unless changed).
    pub reset_noise: f32,
    torques: Vec<f32>,
    params: PhysicsParams,
}

impl Env {
    /// A new environment, already reset with `rng`.
    pub fn new(
        t: &RobotTemplate,
        task: TaskKind,
        params: PhysicsParams,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let sim = Sim::new(t, params);
        let init_height = initial_height(t);
        let mut env = Self {
            task,
            sim,
            grid: None,
            steps: 0,
            ret: 0.0,
            init_height,
            prev_x: 0.0,
            reset_noise: RESET_NOISE,
            torques: vec![0.0; t.actuators.len()],
            params,
        };
        env.reset(t, true, rng);
        env
    }

    /// Start a new episode. `new_robot` rebuilds the rapier world from `t`
    /// (the robot changed); otherwise the robot is put back at rest.
    pub fn reset(&mut self, t: &RobotTemplate, new_robot: bool, rng: &mut ChaCha8Rng) {
        if new_robot {
            self.sim = Sim::new(t, self.params);
            self.torques = vec![0.0; t.actuators.len()];
            self.init_height = initial_height(t);
        } else {
            self.sim.clear_statics();
        }
        match self.task {
            TaskKind::Flat => {
                self.sim.add_static(
                    ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z))
                        .friction(GROUND_FRICTION)
                        .build(),
                );
                self.grid = None;
            }
            TaskKind::Variable => {
                let g = terrain::variable_terrain(rng);
                self.sim.add_static(g.collider(GROUND_FRICTION));
                self.grid = Some(g);
            }
            TaskKind::Obstacle => {
                let boxes = terrain::arena_boxes(rng);
                for c in terrain::arena_colliders(&boxes, GROUND_FRICTION) {
                    self.sim.add_static(c);
                }
                self.grid = Some(terrain::arena_grid(&boxes));
            }
        }
        let n = t.actuators.len();
        let c = self.reset_noise;
        let mut noise = |k: usize| -> Vec<f32> {
            (0..k)
                .map(|_| if c > 0.0 { rng.gen_range(-c..=c) } else { 0.0 })
                .collect()
        };
        let qpos = noise(n);
        let qvel = noise(n);
        let root_vel = noise(6);
        let rest = *t.world.bodies[t.torso()].position();
        self.sim.set_state(t, rest, &qpos, &qvel);
        self.sim.set_torso_velocity(
            t,
            Vector::new(root_vel[0], root_vel[1], root_vel[2]),
            Vector::new(root_vel[3], root_vel[4], root_vel[5]),
        );
        self.steps = 0;
        self.ret = 0.0;
        self.prev_x = self.torso_pos(t).x;
    }

    pub fn torso_pos(&self, t: &RobotTemplate) -> Vector {
        self.sim.world.bodies[t.torso()].translation()
    }

    /// Height of the ground under (x, y) used for the fall test.
    fn ground_height(&self, x: f32, y: f32) -> f32 {
        match (&self.grid, self.task) {
            (Some(g), TaskKind::Variable) => g.height_at(x, y).max(0.0),
            _ => 0.0,
        }
    }

    /// One control step with `action` in actuator order (clipped to [−1, 1]
    /// and scaled by the gears here).
    pub fn step(&mut self, t: &RobotTemplate, action: &[f32]) -> StepResult {
        for ((tq, a), act) in self.torques.iter_mut().zip(&t.actuators).zip(action) {
            let u = if act.is_finite() {
                act.clamp(-1.0, 1.0)
            } else {
                0.0
            };
            *tq = a.gear * u;
        }
        let mut r = StepResult::default();
        // A broken state must end the episode, never the run: check before
        // stepping, and catch a panic from inside rapier (the world is
        // rebuilt at the next reset).
        let stepped = !self.sim.is_unstable(t)
            && std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                self.sim.step(t, &self.torques)
            }))
            .is_ok();
        self.steps += 1;
        if !stepped || self.sim.is_unstable(t) {
            r.unstable = true;
            r.terminated = true;
            return r;
        }
        let p = self.torso_pos(t);
        r.reward = (p.x - self.prev_x) / CONTROL_DT;
        self.prev_x = p.x;
        self.ret += r.reward as f64;
        let height = p.z - self.ground_height(p.x, p.y);
        if height <= self.task.stand_height_ratio() * self.init_height {
            r.terminated = true;
        }
        if let Some(hw) = self.task.half_width() {
            if hw - p.y.abs() <= 1.0 {
                r.terminated = true;
            }
        }
        if !r.terminated && self.steps >= EPISODE_STEPS {
            r.truncated = true;
        }
        r
    }

    /// Heading (yaw) of the torso's x axis in the ground plane.
    pub fn torso_yaw(&self, t: &RobotTemplate) -> f32 {
        let rot = *self.sim.world.bodies[t.torso()].rotation();
        let x = rot * Vector::X;
        x.y.atan2(x.x)
    }

    /// Write the heightfield observation (no-op on flat).
    pub fn write_hfield(&self, t: &RobotTemplate, offsets: &[(f32, f32)], out: &mut [f32]) {
        if let Some(g) = &self.grid {
            let p = self.torso_pos(t);
            terrain::hfield_obs(g, offsets, p.x, p.y, self.torso_yaw(t), out);
        }
    }
}

impl Env {
    /// The torso x the next step's reward is measured from (checkpoints
    /// save it with the rest of the env's state).
    pub fn prev_x(&self) -> f32 {
        self.prev_x
    }

    pub fn set_prev_x(&mut self, x: f32) {
        self.prev_x = x;
    }
}
