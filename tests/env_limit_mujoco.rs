//! `joint_limits = "mujoco"` follows MuJoCo's own soft limits: a limb
//! pressed into both ends of its range, released and pushed weakly, against
//! MuJoCo 4.0.1's trajectory of the same file (tests/data/limit_reference.json,
//! made by scripts/limit_reference_mujoco.py), for the UNIMAL files'
//! solimplimit, MuJoCo's defaults and a soft, slow custom curve. The rigid
//! limits (`hard`, `fast`'s speculative ones) are compared too: they must
//! be far off, so the agreement is the limit model's. All of it with
//! explicit Coriolis forces, as MuJoCo integrates them.

mod mujoco_reference;

use morphadapt::sim::physics::{Coriolis, JointLimits, PhysicsParams, RobotTemplate, Sim};
use mujoco_reference::{floats, reference, worst};
use std::path::Path;

/// Hinge angle after every control step of `actions`.
fn angles(xml: &str, p: PhysicsParams, actions: &[f32]) -> Vec<f32> {
    let t = RobotTemplate::from_str(xml, Path::new("one_limb.xml")).unwrap();
    let a = &t.actuators[0];
    let mut sim = Sim::new(&t, p);
    actions
        .iter()
        .map(|&u| {
            sim.step(&t, &[a.gear * u.clamp(-1.0, 1.0)]);
            sim.joint_state(a).0
        })
        .collect()
}

/// MuJoCo's step: 4 × 0.005 s per control step.
fn mujoco_steps(joint_limits: JointLimits) -> PhysicsParams {
    PhysicsParams {
        joint_limits,
        substeps: 1,
        solver_iterations: 4,
        coriolis: Coriolis::Explicit,
        ..PhysicsParams::fast()
    }
}

#[test]
fn mujoco_limits_follow_mujoco_trajectories() {
    let r = reference("limit_reference.json");
    let actions = floats(&r["actions"]);
    for case in r["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let xml = case["xml"].as_str().unwrap();
        let q_mj = floats(&case["q"]);
        let run = |p: PhysicsParams| worst(&angles(xml, p, &actions), &q_mj);
        let ours = run(mujoco_steps(JointLimits::Mujoco));
        let implicit = run(PhysicsParams {
            coriolis: Coriolis::Implicit,
            ..mujoco_steps(JointLimits::Mujoco)
        });
        let hard = run(mujoco_steps(JointLimits::Hard));
        let fast = run(PhysicsParams::fast());
        eprintln!(
            "{name}: worst |Δq| vs MuJoCo: mujoco limits {ours:.4}, with implicit Coriolis \
             {implicit:.4}, hard limits {hard:.4}, fast {fast:.4} rad"
        );
        // 0.15 rad: the joints swing through 1–2.5 rad at up to 90 rad/s
        assert!(ours < 0.15, "{name}: mujoco limits {ours} rad from MuJoCo");
        assert!(
            hard > 3.0 * ours && fast > 3.0 * ours,
            "{name}: hard {hard}, fast {fast}, mujoco limits {ours}"
        );
    }
}

/// A floating robot whose motor holds a joint on its limit must not spin
/// up: the internal torque and the limit's reaction cancel on the torso.
/// rapier's semi-implicit Coriolis terms break that (the spin grows with
/// itself); with the explicit ones it stays below 0.5 rad/s (MuJoCo: 0.13).
#[test]
fn a_joint_held_on_its_limit_does_not_spin_the_torso() {
    let r = reference("limit_reference.json");
    let xml = r["cases"][0]["xml"].as_str().unwrap();
    let spin = |coriolis: Coriolis| {
        let t = RobotTemplate::from_str(xml, Path::new("one_limb.xml")).unwrap();
        let a = &t.actuators[0];
        let p = PhysicsParams {
            coriolis,
            ..mujoco_steps(JointLimits::Mujoco)
        };
        let mut sim = Sim::new(&t, p);
        for _ in 0..50 {
            sim.step(&t, &[-a.gear]);
        }
        let mut v = Vec::new();
        sim.body_velocities(&t, &mut v);
        v[0].1.length()
    };
    let (explicit, implicit) = (spin(Coriolis::Explicit), spin(Coriolis::Implicit));
    eprintln!(
        "torso spin after 1 s on the limit: explicit {explicit:.3}, implicit {implicit:.3} rad/s"
    );
    assert!(
        explicit < 0.5,
        "explicit Coriolis: torso spins at {explicit} rad/s"
    );
    assert!(
        implicit > 4.0 * explicit,
        "implicit {implicit} vs explicit {explicit}"
    );
}
