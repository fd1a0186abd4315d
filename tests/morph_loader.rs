//! The UNIMAL loader against values worked out by hand for a small inline
//! robot (class defaults, degrees, fromto frames, density × volume masses,
//! world positions at rest, motors).

use morphadapt::sim::mjcf;
use morphadapt::sim::morphology::GeomKind;
use std::f64::consts::PI;

const ROBOT: &str = r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <option timestep=".005"/>
  <default>
    <motor ctrlrange="-1 1" ctrllimited="true"/>
    <default class="normal_joint">
      <joint type="hinge" damping="1" stiffness="1" armature="1" limited="true" range="-120 120"/>
    </default>
    <default class="free">
      <joint limited="false" damping="0" armature="0" stiffness="0"/>
    </default>
    <geom type="capsule" condim="3" friction="0.7 0.1 0.1"/>
  </default>
  <worldbody>
    <light pos="0 0 1"/>
    <body name="torso/0" pos="0 0 0.5">
      <joint name="root" type="free" class="free"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/0" pos="0 0 -0.1">
        <joint name="limbx/0" type="hinge" class="normal_joint" range="-30 60" pos="0 0 0.05" axis="1 0 0"/>
        <joint name="limby/0" class="normal_joint" pos="0 0 0.05" axis="0 2 0"/>
        <geom name="limb/0" fromto="0 0 0 0 0 -0.3" size="0.05" density="500"/>
        <body name="limb/1" pos="0.05 0 -0.3">
          <joint name="limby/1" class="normal_joint" range="0 90" pos="-0.05 0 0" axis="0 1 0" damping="3"/>
          <geom name="limb/1" fromto="0 0 0 0.25 0 0" size="0.05" density="800"/>
        </body>
      </body>
      <body name="limb/2" pos="-0.1 0 0">
        <geom name="limb/2" fromto="0 0 0 -0.2 0 0" size="0.05"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="limbx/0" gear="150"/>
    <motor joint="limby/1" gear="300" name="m1"/>
    <motor joint="limby/0" gear="200"/>
  </actuator>
</mujoco>
"#;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

fn close3(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(b).all(|(x, y)| close(*x, y))
}

/// Capsule volume by hand: cylinder π r² L plus a ball 4/3 π r³.
fn capsule_volume(r: f64, len: f64) -> f64 {
    PI * r * r * len + 4.0 / 3.0 * PI * r * r * r
}

#[test]
fn counts_masses_and_rest_pose() {
    let m = mjcf::parse(ROBOT, "inline.xml").unwrap();
    assert_eq!(m.file, "inline.xml");
    assert_eq!(m.num_limbs, 3);
    assert_eq!(m.dof, 3);
    assert_eq!(m.root_joint, "root");
    assert!(close(m.timestep, 0.005));
    let names: Vec<&str> = m.bodies.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(names, ["torso/0", "limb/0", "limb/1", "limb/2"]);
    let parents: Vec<Option<usize>> = m.bodies.iter().map(|b| b.parent).collect();
    assert_eq!(parents, [None, Some(0), Some(1), Some(0)]);

    let torso_mass = 1000.0 * 4.0 / 3.0 * PI * 0.001;
    let m0 = 500.0 * capsule_volume(0.05, 0.3);
    let m1 = 800.0 * capsule_volume(0.05, 0.25);
    // limb/2 has no density: MuJoCo's default 1000.
    let m2 = 1000.0 * capsule_volume(0.05, 0.2);
    let masses: Vec<f64> = m.bodies.iter().map(|b| b.mass).collect();
    for (got, want) in masses.iter().zip([torso_mass, m0, m1, m2]) {
        assert!(close(*got, want), "mass {got} vs {want}");
    }
    assert!(close(m.total_mass, torso_mass + m0 + m1 + m2));

    // World positions: the body chain of pos attributes.
    assert!(close3(m.bodies[0].world_pos, [0.0, 0.0, 0.5]));
    assert!(close3(m.bodies[1].world_pos, [0.0, 0.0, 0.4]));
    assert!(close3(m.bodies[2].world_pos, [0.05, 0.0, 0.1]));
    assert!(close3(m.bodies[3].world_pos, [-0.1, 0.0, 0.5]));
    assert!(close(m.torso_height(), 0.5));
}

#[test]
fn joints_ranges_defaults_and_gears() {
    let m = mjcf::parse(ROBOT, "inline.xml").unwrap();
    let limb0 = &m.bodies[1];
    assert_eq!(limb0.joints.len(), 2);
    let jx = &limb0.joints[0];
    assert_eq!(jx.name, "limbx/0");
    assert_eq!(jx.class.as_deref(), Some("normal_joint"));
    assert!(jx.limited);
    assert_eq!(jx.range_deg, [-30.0, 60.0]);
    assert!(close(jx.range_rad[0], -PI / 6.0) && close(jx.range_rad[1], PI / 3.0));
    assert_eq!(jx.gear, 150.0);
    assert_eq!(jx.actuator, Some(0));
    assert!(close3(jx.pos, [0.0, 0.0, 0.05]));
    assert_eq!((jx.damping, jx.stiffness, jx.armature), (1.0, 1.0, 1.0));

    // Range and type from the class; the axis normalised as MuJoCo does.
    let jy = &limb0.joints[1];
    assert_eq!(jy.range_deg, [-120.0, 120.0]);
    assert!(close(jy.range_rad[1], 2.0 * PI / 3.0));
    assert!(close3(jy.axis, [0.0, 1.0, 0.0]));
    assert_eq!(jy.gear, 200.0);
    assert_eq!(jy.actuator, Some(2));

    // An attribute on the element beats the class default.
    let j1 = &m.bodies[2].joints[0];
    assert_eq!(j1.damping, 3.0);
    assert_eq!(j1.range_deg, [0.0, 90.0]);
    assert!(close(j1.range_rad[1], PI / 2.0));
    assert_eq!(j1.gear, 300.0);
    assert_eq!(j1.actuator, Some(1));

    // A limb without joints is allowed and has none.
    assert!(m.bodies[3].joints.is_empty());
    assert_eq!(m.joints().count(), 3);
}

#[test]
fn geom_frames_and_inertia() {
    let m = mjcf::parse(ROBOT, "inline.xml").unwrap();
    let torso = &m.bodies[0];
    assert_eq!(torso.geom.kind, GeomKind::Sphere);
    assert!(close(torso.geom.radius, 0.1));
    let i = 0.4 * torso.mass * 0.01;
    assert!(close3(torso.inertia, [i, i, i]));
    assert_eq!(torso.geom.friction, [0.7, 0.1, 0.1]);
    assert_eq!(torso.geom.condim, 3);

    // limb/0 runs down -z: its z axis is from - to = +z, identity frame.
    let l0 = &m.bodies[1];
    assert_eq!(l0.geom.kind, GeomKind::Capsule);
    assert!(close(l0.geom.half_length, 0.15));
    assert!(close3(l0.geom.pos, [0.0, 0.0, -0.15]));
    assert_eq!(l0.geom.quat, [1.0, 0.0, 0.0, 0.0]);
    assert_eq!(l0.ipos, l0.geom.pos);

    // limb/1 runs along +x: z axis along -x, a -90° turn about y.
    let l1 = &m.bodies[2];
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let q = l1.geom.quat;
    assert!(close(q[0], h) && close(q[1], 0.0) && close(q[2], -h) && close(q[3], 0.0));
    assert!(close3(l1.ipos, [0.125, 0.0, 0.0]));
    assert_eq!(l1.iquat, l1.geom.quat);
    assert_eq!(l1.geom.fromto, Some([[0.0; 3], [0.25, 0.0, 0.0]]));

    // Capsule inertia: cylinder plus two displaced hemispheres (by hand).
    let (r, len) = (0.05, 0.3);
    let vol = capsule_volume(r, len);
    let ms = l0.mass * (4.0 / 3.0 * PI * r * r * r) / vol;
    let mc = l0.mass - ms;
    let axial = mc * r * r / 2.0 + 0.4 * ms * r * r;
    let perp = mc * (3.0 * r * r + len * len) / 12.0
        + 0.4 * ms * r * r
        + ms * len * (3.0 * r + 2.0 * len) / 8.0;
    assert!(close3(l0.inertia, [perp, perp, axial]));
}

#[test]
fn radians_when_the_compiler_says_so() {
    let text = ROBOT
        .replace("angle=\"degree\"", "angle=\"radian\"")
        .replace("range=\"-30 60\"", "range=\"-0.5 1\"");
    let m = mjcf::parse(&text, "rad.xml").unwrap();
    let j = &m.bodies[1].joints[0];
    assert_eq!(j.range_rad, [-0.5, 1.0]);
    assert!(close(j.range_deg[1], 1.0f64.to_degrees()));
}
