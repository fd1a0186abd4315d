//! Every physics setting of a `[physics]` section changes the simulation
//! the way it says: substeps and solver iterations change a trajectory,
//! soft limits let a joint pass its range further than the speculative cut
//! (and less the stiffer they are), contact softness changes how deep a
//! body rests on the ground, the prediction distance changes a trajectory,
//! and MuJoCo's max friction rule how far a box slides. Each comparison also runs the base setting twice, so a
//! difference is the setting's and not noise.

use morphadapt::sim::generate;
use morphadapt::sim::physics::{
    Contacts, Coriolis, FrictionCombine, FrictionCone, JointLimits, PhysicsParams, RobotTemplate,
    Sim,
};
use morphadapt::sim::task::{Env, TaskKind};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Torso positions over `steps` control steps of the flat task under
/// seeded random actions.
fn trajectory(t: &RobotTemplate, p: PhysicsParams, steps: usize) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut env = Env::new(t, TaskKind::Flat, p, &mut rng);
    let mut act_rng = ChaCha8Rng::seed_from_u64(4);
    let mut out = Vec::new();
    for _ in 0..steps {
        let a: Vec<f32> = (0..t.actuators.len())
            .map(|_| rand::Rng::gen_range(&mut act_rng, -1.0..=1.0))
            .collect();
        env.step(t, &a);
        let x = env.torso_pos(t);
        out.push([x.x, x.y, x.z]);
    }
    out
}

fn max_diff(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |k| (x[k] - y[k]).abs()))
        .fold(0.0, f32::max)
}

fn generated_robot() -> RobotTemplate {
    let robots = generate::random_robots(1, 11).unwrap();
    let d = std::env::temp_dir().join(format!("morphadapt-physset-{}", std::process::id()));
    let files = generate::write_all(&robots, &d).unwrap();
    RobotTemplate::load(&files[0]).unwrap()
}

#[test]
fn every_solver_and_contact_setting_changes_a_trajectory() {
    let t = generated_robot();
    let base = PhysicsParams::fast();
    let steps = 60;
    let a = trajectory(&t, base, steps);
    assert_eq!(
        max_diff(&a, &trajectory(&t, base, steps)),
        0.0,
        "not deterministic"
    );
    let variants: [(&str, PhysicsParams); 12] = [
        (
            "substeps",
            PhysicsParams {
                substeps: 2,
                ..base
            },
        ),
        (
            "solver_iterations",
            PhysicsParams {
                solver_iterations: 2,
                ..base
            },
        ),
        (
            "joint_limits hard",
            PhysicsParams {
                joint_limits: JointLimits::Hard,
                ..base
            },
        ),
        (
            "joint_limits soft",
            PhysicsParams {
                joint_limits: JointLimits::Soft,
                ..base
            },
        ),
        (
            "joint_limits mujoco",
            PhysicsParams {
                joint_limits: JointLimits::Mujoco,
                ..base
            },
        ),
        (
            "coriolis explicit",
            PhysicsParams {
                coriolis: Coriolis::Explicit,
                ..base
            },
        ),
        (
            "contacts mujoco",
            PhysicsParams {
                contacts: Contacts::Mujoco,
                ..base
            },
        ),
        (
            "contact_frequency",
            PhysicsParams {
                contact_frequency: 8.0,
                ..base
            },
        ),
        (
            "contact_damping_ratio",
            PhysicsParams {
                contact_damping_ratio: 1.0,
                ..base
            },
        ),
        (
            "prediction_distance",
            PhysicsParams {
                prediction_distance: 0.0,
                ..base
            },
        ),
        (
            "self_contacts",
            PhysicsParams {
                self_contacts: false,
                ..base
            },
        ),
        (
            "friction_cone pyramidal",
            PhysicsParams {
                friction_cone: FrictionCone::Pyramidal,
                ..base
            },
        ),
    ];
    for (name, p) in variants {
        let b = trajectory(&t, p, steps);
        assert!(
            max_diff(&a, &b) > 1e-4,
            "{name}: the trajectory did not change ({})",
            max_diff(&a, &b)
        );
    }
}

/// A torso and one limb on a ±30° hinge at full gear 100, in the air.
const ONE_LIMB: &str = r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <option timestep=".005"><flag filterparent="disable"/></option>
  <worldbody>
    <body name="torso/0" pos="0 0 1">
      <joint name="root" type="free" limited="false" damping="0" armature="0" stiffness="0"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/1" pos="0 0 -0.1">
        <joint name="limbx/1" type="hinge" axis="1 0 0" pos="0 0 0" range="-30 30"
               limited="true" damping="0.2" stiffness="1" armature="0.01"/>
        <geom name="limb/1" type="capsule" fromto="0 0 0 0 0 -0.3" size="0.05" density="500"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="limbx/1" gear="100" ctrlrange="-1 1" ctrllimited="true"/></actuator>
</mujoco>"#;

/// Largest angle past the upper limit (rad) under full torque for 25 steps.
fn overshoot(p: PhysicsParams) -> f32 {
    let t = RobotTemplate::from_str(ONE_LIMB, Path::new("one_limb.xml")).unwrap();
    let a = &t.actuators[0];
    let hi = a.limits.unwrap()[1];
    let mut sim = Sim::new(&t, p);
    let mut worst = 0f32;
    for _ in 0..25 {
        sim.step(&t, &[a.gear]);
        worst = worst.max(sim.joint_state(a).0 - hi);
    }
    assert!(!sim.is_unstable(&t));
    worst
}

#[test]
fn soft_limits_give_way_as_far_as_their_stiffness_says() {
    let base = PhysicsParams {
        substeps: 4,
        ..PhysicsParams::fast()
    };
    let spec = overshoot(base);
    let soft = |hz: f64| {
        overshoot(PhysicsParams {
            joint_limits: JointLimits::Soft,
            limit_frequency: hz,
            ..base
        })
    };
    let (soft8, soft80) = (soft(8.0), soft(80.0));
    assert!(
        soft8 > 2.0 * spec,
        "soft 8 Hz {soft8} vs speculative {spec}"
    );
    assert!(soft80 < 0.5 * soft8, "soft 80 Hz {soft80} vs 8 Hz {soft8}");
    // a softer damping ratio lets it swing further
    let underdamped = overshoot(PhysicsParams {
        joint_limits: JointLimits::Soft,
        limit_frequency: 8.0,
        limit_damping_ratio: 0.1,
        ..base
    });
    assert!(underdamped > soft8, "ζ 0.1 {underdamped} vs ζ 1 {soft8}");
}

/// A box torso (no joints but one stiff, unactuated-in-effect hinge) on
/// the ground, optionally with its own friction.
fn box_robot(friction: f32) -> RobotTemplate {
    torso_robot(
        &format!(r#"type="box" size="0.2 0.2 0.1" friction="{friction} 0.1 0.1""#),
        0.1,
    )
}

/// A robot of one torso geom (`geom`: its attributes), resting with its
/// centre `half_height` above the ground, and a small hinge limb on top.
fn torso_robot(geom: &str, half_height: f32) -> RobotTemplate {
    let xml = format!(
        r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <option timestep=".005"><flag filterparent="disable"/></option>
  <worldbody>
    <body name="torso/0" pos="0 0 {half_height}">
      <joint name="root" type="free" limited="false" damping="0" armature="0" stiffness="0"/>
      <geom name="torso/0" {geom} density="500"/>
      <body name="limb/1" pos="0 0 {half_height}">
        <joint name="limbx/1" type="hinge" axis="1 0 0" pos="0 0 0" range="-30 30"
               limited="true" damping="5" stiffness="10" armature="0.01"/>
        <geom name="limb/1" type="capsule" fromto="0 0 0 0 0 0.1" size="0.02" density="100"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="limbx/1" gear="10" ctrlrange="-1 1" ctrllimited="true"/></actuator>
</mujoco>"#
    );
    RobotTemplate::from_str(&xml, Path::new("torso.xml")).unwrap()
}

/// Torso height after resting on the flat ground for 50 control steps.
fn rest_height(p: PhysicsParams) -> f32 {
    let t = box_robot(0.7);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut env = Env::new(&t, TaskKind::Flat, p, &mut rng);
    for _ in 0..50 {
        env.step(&t, &[0.0]);
    }
    env.torso_pos(&t).z
}

#[test]
fn contact_settings_set_how_deep_a_body_rests() {
    let base = PhysicsParams {
        solver_iterations: 4,
        ..PhysicsParams::fast()
    };
    // the box's half height is 0.1 m: rapier's stiff default rests on it
    let stiff = rest_height(base);
    assert!((stiff - 0.1).abs() < 2e-3, "60 Hz contacts: {stiff}");
    // a soft contact sinks further, the softer the deeper
    let soft = |hz: f64| {
        rest_height(PhysicsParams {
            contact_frequency: hz,
            contact_damping_ratio: 1.0,
            ..base
        })
    };
    let (s8, s2) = (soft(8.0), soft(2.0));
    assert!(s8 < stiff - 1e-4, "8 Hz contacts {s8} vs 60 Hz {stiff}");
    assert!(s2 < s8 - 1e-3, "2 Hz contacts {s2} vs 8 Hz {s8}");
}

/// Distance a box slides in 0.5 s from 2 m/s along x.
fn slide(friction: f32, rule: FrictionCombine) -> f32 {
    let p = PhysicsParams {
        friction_combine: rule,
        solver_iterations: 2,
        ..PhysicsParams::fast()
    };
    slide_along(box_robot(friction), p, [2.0, 0.0])
}

/// Distance (m) the box of `t` slides in 0.5 s from 2 m/s in the ground
/// plane's direction `dir` (normalised here).
fn slide_along(t: RobotTemplate, p: PhysicsParams, dir: [f32; 2]) -> f32 {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut env = Env::new(&t, TaskKind::Flat, p, &mut rng);
    for _ in 0..10 {
        env.step(&t, &[0.0]);
    }
    let x0 = env.torso_pos(&t);
    let ang = env.sim.world.bodies[t.torso()].angvel();
    let n = (dir[0] * dir[0] + dir[1] * dir[1]).sqrt();
    let v = rapier3d::prelude::Vector::new(2.0 * dir[0] / n, 2.0 * dir[1] / n, 0.0);
    env.sim.set_torso_velocity(&t, v, ang);
    for _ in 0..25 {
        env.step(&t, &[0.0]);
    }
    let d = env.torso_pos(&t) - x0;
    (d.x * d.x + d.y * d.y).sqrt()
}

#[test]
fn the_pyramidal_cone_lets_a_diagonal_slide_go_root_two_further() {
    // v²/(2μg) with μ = 0.7 along an axis, where both cones hold the same
    // friction; on the diagonal the diamond |f₁| + |f₂| ≤ μ f_n holds only
    // μ f_n / √2, so the box slides √2 as far
    let axis = 4.0 / (2.0 * 0.7 * 9.81);
    for base in cone_bases() {
        let cone = |c: FrictionCone, dir: [f32; 2]| slide_in_cone(box_robot(0.7), base, c, dir);
        let (ex, ed) = (
            cone(FrictionCone::Elliptic, [1.0, 0.0]),
            cone(FrictionCone::Elliptic, [1.0, 1.0]),
        );
        let (px, py, pd) = (
            cone(FrictionCone::Pyramidal, [1.0, 0.0]),
            cone(FrictionCone::Pyramidal, [0.0, -1.0]),
            cone(FrictionCone::Pyramidal, [-1.0, 1.0]),
        );
        // the circle is the same in every direction
        assert!((ex - axis).abs() < 0.05, "elliptic along x: {ex} vs {axis}");
        assert!((ed - ex).abs() < 0.02, "elliptic: diagonal {ed} vs x {ex}");
        // the diamond's vertices lie on the circle: the same along an axis
        assert!((px - ex).abs() < 0.02, "pyramidal along x {px} vs {ex}");
        assert!((py - ex).abs() < 0.02, "pyramidal along -y {py} vs {ex}");
        let root2 = std::f32::consts::SQRT_2 * axis;
        assert!(
            (pd - root2).abs() < 0.07,
            "pyramidal diagonal {pd} vs {root2}"
        );
    }
}

/// A capsule torso lying on the ground along the diagonal (1, 1).
fn diagonal_capsule_robot() -> RobotTemplate {
    torso_robot(
        r#"type="capsule" fromto="-0.2 -0.2 0 0.2 0.2 0" size="0.05" friction="0.7 0.1 0.1""#,
        0.05,
    )
}

/// The two settings the cone tests run on: `fast` with 2 iterations, and
/// the default's joints and contacts.
fn cone_bases() -> [PhysicsParams; 2] {
    [
        PhysicsParams {
            solver_iterations: 2,
            ..PhysicsParams::fast()
        },
        PhysicsParams::default(),
    ]
}

/// `slide_along` under `base` with the friction cone `c`.
fn slide_in_cone(t: RobotTemplate, base: PhysicsParams, c: FrictionCone, dir: [f32; 2]) -> f32 {
    let p = PhysicsParams {
        friction_cone: c,
        ..base
    };
    slide_along(t, p, dir)
}

#[test]
fn the_pyramid_of_a_capsule_on_the_floor_lies_along_its_axis() {
    // MuJoCo's capsule-plane contact takes the capsule's axis as its first
    // friction direction (mjc_PlaneCapsule), so a capsule sliding along its
    // own axis meets a vertex of the diamond: the full mu f_n, as under the
    // circle, even when the axis is a world diagonal. In the world's x / y
    // frame it would slide root two as far.
    let axis = 4.0 / (2.0 * 0.7 * 9.81);
    for base in cone_bases() {
        let cone = |c: FrictionCone| slide_in_cone(diagonal_capsule_robot(), base, c, [1.0, 1.0]);
        let (e, p) = (cone(FrictionCone::Elliptic), cone(FrictionCone::Pyramidal));
        assert!(
            (e - axis).abs() < 0.05,
            "elliptic along the axis: {e} vs {axis}"
        );
        assert!(
            (p - e).abs() < 0.02,
            "pyramidal along the axis {p} vs elliptic {e}"
        );
    }
    // the frame itself, against MuJoCo 4.0.1's d.contact.frame: a capsule
    // from (-0.2, -0.1, 0) to (0.2, 0.1, 0.02) on the floor has the first
    // tangent (-0.894, -0.447, 0); a sphere's is the world y axis
    use rapier3d::dynamics::{mujoco_default_tangent, mujoco_friction_tangent};
    use rapier3d::math::{Pose, Vector};
    use rapier3d::parry::shape::{Capsule, HalfSpace};
    let capsule = Capsule::new(
        Vector::new(-0.2, -0.1, 0.0),
        Vector::new(0.2, 0.1, 0.02),
        0.05,
    );
    let floor = HalfSpace::new(Vector::Z);
    let id = Pose::IDENTITY;
    let t = mujoco_friction_tangent((&floor, &id), (&capsule, &id), Vector::Z).unwrap();
    let mj = Vector::new(-0.894, -0.447, 0.0).normalize();
    assert!(
        t.dot(mj).abs() > 0.999_99,
        "capsule tangent {t:?} vs MuJoCo's {mj:?}"
    );
    assert!(mujoco_friction_tangent((&floor, &id), (&floor, &id), Vector::Z).is_none());
    assert!((mujoco_default_tangent(Vector::Z) - Vector::Y).length() < 1e-6);
    // a normal near y takes z as its seed
    let n = Vector::new(0.0, 0.8, 0.6);
    let t = mujoco_default_tangent(n);
    assert!(t.dot(n).abs() < 1e-6 && t.z > 0.0, "{t:?}");
}

#[test]
fn the_pyramid_projection_is_the_nearest_point_of_the_diamond() {
    use rapier3d::dynamics::project_onto_friction_pyramid as project;
    use rapier3d::na::Vector2;
    // inside: unchanged, bit for bit
    let v = Vector2::new(0.3f32, -0.2);
    assert_eq!(project(v, 1.0), v);
    // an edge: both components shrink by the same amount
    let p = project(Vector2::new(2.0, 1.5), 1.0);
    assert!((p - Vector2::new(0.75, 0.25)).norm() < 1e-6, "{p:?}");
    // past the vertex: the larger component's vertex, signs kept
    assert_eq!(
        project(Vector2::new(-3.0, 0.5), 1.0),
        Vector2::new(-1.0, 0.0)
    );
    assert_eq!(
        project(Vector2::new(0.1, -2.0), 1.0),
        Vector2::new(0.0, -1.0)
    );
    assert_eq!(project(Vector2::new(1.0, 1.0), 0.0), Vector2::zeros());
    // against a brute-force nearest point over the diamond's boundary
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..200 {
        let v = Vector2::new(
            rand::Rng::gen_range(&mut rng, -3.0f32..3.0),
            rand::Rng::gen_range(&mut rng, -3.0f32..3.0),
        );
        let l = rand::Rng::gen_range(&mut rng, 0.1f32..2.0);
        let p = project(v, l);
        assert!(
            p.x.abs() + p.y.abs() <= l * (1.0 + 1e-5),
            "{v:?} {l}: {p:?}"
        );
        if v.x.abs() + v.y.abs() <= l {
            continue;
        }
        let best = (0..4000)
            .map(|k| {
                let a = k as f32 / 4000.0 * 4.0;
                let (q, r) = (a.floor(), a.fract());
                // walk the four edges counter-clockwise from (l, 0)
                let (x, y) = match q as i32 {
                    0 => (l * (1.0 - r), l * r),
                    1 => (-l * r, l * (1.0 - r)),
                    2 => (-l * (1.0 - r), -l * r),
                    _ => (l * r, -l * (1.0 - r)),
                };
                (Vector2::new(x, y) - v).norm()
            })
            .fold(f32::INFINITY, f32::min);
        let got = (p - v).norm();
        assert!(got <= best + 1e-3, "{v:?} {l}: {got} vs {best}");
    }
}

#[test]
fn max_friction_rule_takes_the_larger_coefficient() {
    // geoms at the ground's 0.7 (every UNIMAL geom): the rule is moot
    let same_avg = slide(0.7, FrictionCombine::Average);
    let same_max = slide(0.7, FrictionCombine::Max);
    assert!(
        (same_avg - same_max).abs() < 1e-5,
        "{same_avg} vs {same_max}"
    );
    // a grippier box: the mean (1.1) lets it slide further than the max (1.5)
    let avg = slide(1.5, FrictionCombine::Average);
    let max = slide(1.5, FrictionCombine::Max);
    assert!(max < avg - 0.01, "max {max} vs average {avg}");
    // v²/(2μg) with μ = 1.5 and with μ = 1.1, give or take the contact's give
    assert!((max - 4.0 / (2.0 * 1.5 * 9.81)).abs() < 0.05, "max {max}");
    assert!(
        (avg - 4.0 / (2.0 * 1.1 * 9.81)).abs() < 0.05,
        "average {avg}"
    );
}

/// The default profile is `mujoco-pyramidal`: an empty section, the
/// profile named, and `mujoco` with the pyramid and 0.03 m spelled out all
/// step alike; `mujoco` (the circle) and `fast` step differently.
#[test]
fn default_profile_is_mujoco_pyramidal() {
    use morphadapt::sim::physics_config::PhysicsConfig;
    let t = generated_robot();
    let parse = |text: &str| -> PhysicsParams {
        let c: PhysicsConfig = toml::from_str(text).unwrap();
        c.validate().unwrap();
        c.params()
    };
    let default = parse("");
    assert_eq!(default, PhysicsParams::default());
    assert_eq!(default, parse("profile = \"mujoco-pyramidal\"\n"));
    let spelled =
        parse("profile = \"mujoco\"\nfriction_cone = \"pyramidal\"\nprediction_distance = 0.03\n");
    assert_eq!(default, spelled);
    let steps = 60;
    let d = trajectory(&t, default, steps);
    assert_eq!(max_diff(&d, &trajectory(&t, spelled, steps)), 0.0);
    // and not the mujoco profile (the circle), nor the fast one
    let mujoco = PhysicsParams::mujoco();
    assert!(max_diff(&d, &trajectory(&t, mujoco, steps)) > 1e-4);
    assert!(max_diff(&d, &trajectory(&t, PhysicsParams::fast(), steps)) > 1e-4);
}
