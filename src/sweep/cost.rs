//! What a plan costs, in env steps and in the CPU time physics alone takes:
//! one robot of the plan is stepped with random actions on one thread for
//! about a second and a half, here, now.

use anyhow::Result;
use std::path::Path;
use std::time::{Duration, Instant};

use crate::sim::physics::PhysicsParams;
use crate::sim::rollout::{rollout, ActionKind, RolloutSpec};
use crate::sim::task::TaskKind;
use crate::sim::vec_env::Robot;

/// Env steps per second of one robot on one thread.
pub struct EnvRate {
    pub steps_per_s: f64,
    pub steps: usize,
    pub seconds: f64,
}

/// Steps `robot` on `task` (random actions, episodes run through falls)
/// until `budget` has passed.
pub fn measure_env_rate(robot: &Path, task: &str, budget: Duration) -> Result<EnvRate> {
    let loaded = Robot::load(robot)?;
    let task = TaskKind::parse(task)?;
    let t0 = Instant::now();
    let mut steps = 0;
    let mut seed = 0;
    while t0.elapsed() < budget {
        let r = rollout(
            &loaded.template,
            &RolloutSpec {
                task,
                steps: 250,
                seed,
                actions: ActionKind::Random,
                no_terminate: true,
                reset_noise: None,
                params: PhysicsParams::default(),
            },
        );
        steps += r.steps.max(1);
        seed += 1;
    }
    let seconds = t0.elapsed().as_secs_f64();
    Ok(EnvRate {
        steps_per_s: steps as f64 / seconds,
        steps,
        seconds,
    })
}
