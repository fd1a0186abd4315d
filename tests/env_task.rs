//! Task rules: reward = torso Δx / dt, fall / edge termination, truncation,
//! terrain regeneration, unstable states.
mod env_common;
use env_common::*;

use morphadapt::sim::physics::{PhysicsParams, RobotTemplate, CONTROL_DT};
use morphadapt::sim::task::{Env, TaskKind, EPISODE_STEPS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

fn env(task: TaskKind) -> (RobotTemplate, Env) {
    let dir = scratch(&format!("task-{task:?}"));
    let t = RobotTemplate::load(&write_quad(&dir)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let e = Env::new(&t, task, PhysicsParams::default(), &mut rng);
    (t, e)
}

fn teleport(t: &RobotTemplate, e: &mut Env, dx: f32, dy: f32, z: Option<f32>) {
    let mut pose = *e.sim.world.bodies[t.torso()].position();
    pose.translation.x += dx;
    pose.translation.y += dy;
    if let Some(z) = z {
        pose.translation.z = z;
    }
    e.sim.set_torso_pose(t, pose);
}

#[test]
fn reward_is_torso_dx_over_dt() {
    let (t, mut e) = env(TaskKind::Flat);
    let zero = vec![0.0; t.actuators.len()];
    for _ in 0..20 {
        e.step(&t, &zero);
    }
    let x0 = e.torso_pos(&t).x;
    teleport(&t, &mut e, 0.1, 0.0, None);
    let r = e.step(&t, &zero);
    let x1 = e.torso_pos(&t).x;
    assert!(((r.reward - (x1 - x0) / CONTROL_DT) / r.reward).abs() < 1e-4);
    assert!(
        (r.reward - 0.1 / CONTROL_DT).abs() < 0.5,
        "reward {}",
        r.reward
    );
    assert!(!r.terminated && !r.truncated);
    // Backwards is negative.
    teleport(&t, &mut e, -0.2, 0.0, None);
    assert!(e.step(&t, &zero).reward < -5.0);
}

#[test]
fn a_low_torso_terminates_and_a_standing_one_does_not() {
    let (t, mut e) = env(TaskKind::Flat);
    let zero = vec![0.0; t.actuators.len()];
    let r = e.step(&t, &zero);
    assert!(!r.terminated);
    // Metamorph's initial height is the rest height less FLOOR_OFFSET:
    // 0.3 − 0.2 = 0.1 m, so the fall threshold is 0.05 m. A torso resting
    // on the ground (0.1 m, its radius) has not fallen...
    assert!((e.init_height - 0.1).abs() < 1e-5, "{}", e.init_height);
    teleport(&t, &mut e, 0.0, 0.0, Some(0.1));
    assert!(!e.step(&t, &zero).terminated);
    // ...one pushed under the floor has.
    teleport(&t, &mut e, 0.0, 0.0, Some(-0.5));
    assert!(e.step(&t, &zero).terminated);
}

#[test]
fn episodes_are_truncated_at_the_time_limit() {
    let (t, mut e) = env(TaskKind::Flat);
    let zero = vec![0.0; t.actuators.len()];
    for s in 1..=EPISODE_STEPS {
        let r = e.step(&t, &zero);
        // A robot that starts standing and gets no torque must not fall.
        assert!(!r.terminated, "terminated at step {s}");
        assert_eq!(r.truncated, s == EPISODE_STEPS);
    }
}

#[test]
fn terrain_tasks_end_near_the_lateral_edge() {
    for task in [TaskKind::Variable, TaskKind::Obstacle] {
        let (t, mut e) = env(task);
        let zero = vec![0.0; t.actuators.len()];
        assert!(!e.step(&t, &zero).terminated, "{task:?} at start");
        teleport(&t, &mut e, 0.0, 19.5, None);
        assert!(e.step(&t, &zero).terminated, "{task:?} at the edge");
    }
}

#[test]
fn variable_terrain_is_regenerated_at_reset() {
    let (t, mut e) = env(TaskKind::Variable);
    let first = e.grid.as_ref().unwrap().heights.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    e.reset(&t, false, &mut rng);
    assert_ne!(first, e.grid.as_ref().unwrap().heights);
    // The start is flat and the robot stands on it.
    let zero = vec![0.0; t.actuators.len()];
    for _ in 0..50 {
        assert!(!e.step(&t, &zero).terminated);
    }
}

#[test]
fn a_non_finite_state_ends_the_episode_as_unstable() {
    let (t, mut e) = env(TaskKind::Flat);
    let zero = vec![0.0; t.actuators.len()];
    e.sim.world.bodies[t.torso()].set_linvel(Vector::new(f32::NAN, 0.0, 0.0), true);
    let r = e.step(&t, &zero);
    assert!(r.unstable && r.terminated);
    // An exploding state (here a torso flung at 1e5 m/s) too.
    let (t, mut e) = env(TaskKind::Flat);
    e.sim.world.bodies[t.torso()].set_linvel(Vector::new(1.0e5, 0.0, 0.0), true);
    let r = e.step(&t, &zero);
    assert!(r.unstable && r.terminated);
    // NaN actions are treated as zero, not propagated.
    let (t, mut e) = env(TaskKind::Flat);
    let r = e.step(&t, &vec![f32::NAN; t.actuators.len()]);
    assert!(!r.unstable && r.reward.is_finite());
}

#[test]
fn robots_stand_on_the_heightfield_not_through_it() {
    let (t, mut e) = env(TaskKind::Variable);
    let g = e.grid.clone().unwrap();
    // The first raised cell along the centre line, then somewhere 0.4 m+ high.
    let (x, h) = (0..g.nx)
        .map(|ix| g.x0 + ix as f32 * morphadapt::sim::terrain::CELL)
        .map(|x| (x, g.height_at(x, 0.0)))
        .find(|&(_, h)| h > 0.4)
        .expect("some terrain above 0.4 m");
    teleport(&t, &mut e, x, 0.0, Some(h + 0.35));
    let zero = vec![0.0; t.actuators.len()];
    for _ in 0..50 {
        e.step(&t, &zero);
    }
    let p = e.torso_pos(&t);
    let ground = g.height_at(p.x, p.y);
    assert!(
        p.z - ground > 0.1,
        "torso {} m above the terrain ({ground} m at x {})",
        p.z - ground,
        p.x
    );
    assert!(p.z > 0.4, "fell through the heightfield to z {}", p.z);
}

#[test]
fn obstacle_boxes_block_the_robot() {
    let (t, mut e) = env(TaskKind::Obstacle);
    // Drop the robot onto the middle of a box: it must rest on its 4 m top.
    let g = e.grid.clone().unwrap();
    let ny = g.ny;
    let (ix, iy) = (0..g.nx)
        .flat_map(|ix| (0..ny).map(move |iy| (ix, iy)))
        .find(|&(ix, iy)| {
            ix > 10
                && iy > 10
                && iy < ny - 10
                && (0..5).all(|d| {
                    g.heights[(ix + d) * ny + iy + d] > 3.9
                        && g.heights[(ix - d) * ny + iy - d] > 3.9
                })
        })
        .expect("a box");
    let cell = morphadapt::sim::terrain::CELL;
    let (bx, by) = (g.x0 + ix as f32 * cell, g.y0 + iy as f32 * cell);
    teleport(&t, &mut e, bx, by, Some(4.4));
    let zero = vec![0.0; t.actuators.len()];
    for _ in 0..30 {
        e.step(&t, &zero);
    }
    assert!(
        e.torso_pos(&t).z > 4.1,
        "torso z {} (box top at 4 m)",
        e.torso_pos(&t).z
    );
}
