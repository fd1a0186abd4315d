//! One environment stepped with fixed (zero) or uniformly random actions:
//! what `morphadapt env rollout` prints, and the demo's viability test for
//! generated designs.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::physics::{PhysicsParams, RobotTemplate};
use super::task::{Env, TaskKind};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ActionKind {
    Zero,
    Random,
}

pub struct RolloutSpec {
    pub task: TaskKind,
    pub steps: usize,
    pub seed: u64,
    pub actions: ActionKind,
    /// Keep stepping after a termination (drop tests).
    pub no_terminate: bool,
    /// Replaces the task's reset noise (then the robot is reset once more).
    pub reset_noise: Option<f32>,
    pub params: PhysicsParams,
}

impl RolloutSpec {
    /// A plain episode of the flat task with the default physics.
    pub fn flat(steps: usize, seed: u64, actions: ActionKind) -> Self {
        RolloutSpec {
            task: TaskKind::Flat,
            steps,
            seed,
            actions,
            no_terminate: false,
            reset_noise: None,
            params: PhysicsParams::default(),
        }
    }
}

pub struct RolloutResult {
    pub steps: usize,
    pub ret: f64,
    /// The first step whose state met the task's termination test.
    pub terminated_at: Option<usize>,
    pub torso_final: [f32; 3],
    /// Hinge angles at the end (rad, actuator order).
    pub qpos_final: Vec<f32>,
}

pub fn rollout(t: &RobotTemplate, s: &RolloutSpec) -> RolloutResult {
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let mut env = Env::new(t, s.task, s.params, &mut rng);
    if let Some(c) = s.reset_noise {
        env.reset_noise = c;
        env.reset(t, false, &mut rng);
    }
    // a stream of its own, so that the actions do not depend on how many
    // draws the reset took
    let mut act_rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x9e37_79b9_7f4a_7c15);
    let mut action = vec![0.0f32; t.actuators.len()];
    let mut ret = 0.0f64;
    let mut terminated_at = None;
    let mut done_steps = 0;
    for step in 0..s.steps {
        if s.actions == ActionKind::Random {
            for a in action.iter_mut() {
                *a = act_rng.gen_range(-1.0..=1.0);
            }
        }
        let r = env.step(t, &action);
        done_steps = step + 1;
        ret += r.reward as f64;
        if r.terminated && terminated_at.is_none() {
            terminated_at = Some(step);
            if !s.no_terminate {
                break;
            }
        }
        if r.unstable {
            break;
        }
    }
    let p = env.torso_pos(t);
    RolloutResult {
        steps: done_steps,
        ret,
        terminated_at,
        torso_final: [p.x, p.y, p.z],
        qpos_final: t
            .actuators
            .iter()
            .map(|a| env.sim.joint_state(a).0)
            .collect(),
    }
}
