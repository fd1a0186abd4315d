//! `contacts = "mujoco"` follows MuJoCo's own soft contacts: small robots
//! dropped onto the floor, left to settle, their limbs pressed into the
//! ground and let go, against MuJoCo 4.0.1's trajectory of the same file
//! (tests/data/contact_reference.json, made by
//! scripts/contact_reference_mujoco.py). Both runs take MuJoCo's step
//! otherwise (4 solver iterations, its limits, explicit Coriolis), so the
//! difference left is the contact model; rapier's spring contacts at
//! MuJoCo's softness are compared too and must be further off.

mod mujoco_reference;

use morphadapt::sim::physics::{
    Contacts, Coriolis, JointLimits, PhysicsParams, RobotTemplate, Sim,
};
use morphadapt::sim::physics_params::MUJOCO_CONTACT_HZ;
use morphadapt::sim::task::GROUND_FRICTION;
use mujoco_reference::{floats, reference, worst};
use rapier3d::prelude::*;
use std::path::Path;

/// Torso height and forward position after every control step of
/// `actions` (the same action on every motor), on a flat floor.
fn trajectory(xml: &str, p: PhysicsParams, actions: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let t = RobotTemplate::from_str(xml, Path::new("contact.xml")).unwrap();
    let mut sim = Sim::new(&t, p);
    sim.add_static(
        ColliderBuilder::halfspace(rapier3d::na::Unit::new_unchecked(Vector::Z))
            .friction(GROUND_FRICTION)
            .build(),
    );
    let (mut z, mut x) = (Vec::new(), Vec::new());
    for &u in actions {
        let torques: Vec<f32> = t.actuators.iter().map(|a| a.gear * u).collect();
        sim.step(&t, &torques);
        let pos = sim.world.bodies[t.torso()].translation();
        z.push(pos.z);
        x.push(pos.x);
    }
    (z, x)
}

/// MuJoCo's step (4 × 0.005 s, its limits, explicit Coriolis) with the
/// given contact model.
fn with_contacts(contacts: Contacts) -> PhysicsParams {
    PhysicsParams {
        contacts,
        contact_frequency: MUJOCO_CONTACT_HZ,
        contact_damping_ratio: 1.0,
        ..PhysicsParams::mujoco()
    }
}

#[test]
fn mujoco_contacts_follow_mujoco_trajectories() {
    let r = reference("contact_reference.json");
    let actions = floats(&r["actions"]);
    // the robots have settled by then: the resting height
    let rest = 39;
    for case in r["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let xml = case["xml"].as_str().unwrap();
        let (z_mj, x_mj) = (floats(&case["z"]), floats(&case["x"]));
        let run = |p: PhysicsParams| {
            let (z, x) = trajectory(xml, p, &actions);
            (
                (z[rest] - z_mj[rest]).abs(),
                worst(&z, &z_mj),
                worst(&x, &x_mj),
            )
        };
        let (rest_ours, z_ours, x_ours) = run(with_contacts(Contacts::Mujoco));
        let (rest_spring, z_spring, x_spring) = run(with_contacts(Contacts::Spring));
        let p = with_contacts(Contacts::Mujoco);
        assert_eq!(
            (p.joint_limits, p.coriolis, p.solver_iterations),
            (JointLimits::Mujoco, Coriolis::Explicit, 4)
        );
        eprintln!(
            "{name}: |Δz| at rest: mujoco contacts {:.3} mm, spring {:.3} mm; worst |Δz| {z_ours:.4} / \
             {z_spring:.4} m; worst |Δx| {x_ours:.4} / {x_spring:.4} m",
            rest_ours * 1e3,
            rest_spring * 1e3
        );
        // every robot rests within 5 mm of MuJoCo's height; the tables
        // less close, as MuJoCo's soft friction lets their feet creep apart
        // and rapier's friction holds them (docs/FIDELITY.md)
        assert!(rest_ours < 0.005, "{name}: rests {rest_ours} m from MuJoCo");
        if name == "sphere-limb" {
            // on a sphere and a capsule: MuJoCo's sink of a fraction of a
            // millimetre, where the spring sinks millimetres
            assert!(
                rest_ours < 0.00005,
                "{name}: rests {rest_ours} m from MuJoCo"
            );
            assert!(
                rest_spring > 10.0 * rest_ours.max(0.00001),
                "{name}: spring {rest_spring}, mujoco contacts {rest_ours}"
            );
        }
    }
}
