//! Parent–child contacts are filtered, as in Metamorph's MuJoCo (its loader
//! turns filterparent back on), while other robot parts still collide.
//! A limb's capsule starts inside its parent's geom at every UNIMAL joint,
//! so without the filter every joint carries a permanent contact.

use morphadapt::sim::generate;
use morphadapt::sim::physics::{PhysicsParams, RobotTemplate, Sim};
use rapier3d::prelude::*;

/// Rigid-body pairs with an active contact (one the solver acts on) now.
fn touching(sim: &Sim) -> Vec<(RigidBodyHandle, RigidBodyHandle)> {
    let w = &sim.world;
    w.narrow_phase
        .contact_pairs()
        .filter(|p| p.has_any_active_contact())
        .filter_map(|p| {
            let a = w.colliders.get(p.collider1)?.parent()?;
            let b = w.colliders.get(p.collider2)?.parent()?;
            Some((a, b))
        })
        .collect()
}

#[test]
fn a_limb_never_touches_its_parent_but_other_parts_can() {
    let dir = std::env::temp_dir().join(format!("morphadapt-contacts-{}", std::process::id()));
    let robots = generate::random_robots(6, 5).unwrap();
    let files = generate::write_all(&robots, &dir).unwrap();
    let mut two_hinge_limbs = 0;
    for f in &files {
        let t = RobotTemplate::load(f).unwrap();
        // One pair per limb (every body but the torso has one parent).
        assert_eq!(
            t.parent_child.len(),
            t.body_handles.len() - 1,
            "{}",
            f.display()
        );
        two_hinge_limbs += t.actuators.len() - (t.body_handles.len() - 1);
        let mut sim = Sim::new(&t, PhysicsParams::default());
        let zero = vec![0.0; t.actuators.len()];
        for _ in 0..5 {
            sim.step(&t, &zero);
            for (a, b) in touching(&sim) {
                let pc = t
                    .parent_child
                    .iter()
                    .any(|&(p, c)| (p, c) == (a, b) || (c, p) == (a, b));
                assert!(!pc, "{}: a parent–child contact", f.display());
            }
        }
    }
    // The generator draws two-hinge limbs (intermediate bodies) often enough
    // that these robots exercise the filter across them.
    assert!(two_hinge_limbs > 0);
}

#[test]
fn non_adjacent_parts_still_collide() {
    // The torso and a grandchild limb (two joints apart) folded onto it:
    // the filter must leave that pair alone.
    let dir = std::env::temp_dir().join(format!("morphadapt-contacts2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let xml = r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <option timestep=".005"><flag filterparent="disable"/></option>
  <default>
    <motor ctrlrange="-1 1" ctrllimited="true"/>
    <default class="normal_joint">
      <joint type="hinge" damping="1" stiffness="1" armature="1" limited="true" range="-120 120"/>
    </default>
    <geom type="capsule" condim="3" friction="0.7 0.1 0.1"/>
  </default>
  <worldbody>
    <body name="torso/0" pos="0 0 0.5">
      <joint name="root" type="free" limited="false" damping="0" armature="0" stiffness="0"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/1" pos="0.1 0 0">
        <joint name="limby/1" class="normal_joint" pos="0 0 0" axis="0 1 0"/>
        <geom name="limb/1" fromto="0 0 0 0.3 0 0" size="0.05" density="500"/>
        <body name="limb/2" pos="0.3 0 0">
          <joint name="limby/2" class="normal_joint" pos="0 0 0" axis="0 1 0"/>
          <geom name="limb/2" fromto="0 0 0 -0.3 0 0.05" size="0.05" density="500"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="limby/1" gear="150" name="limby/1"/>
    <motor joint="limby/2" gear="150" name="limby/2"/>
  </actuator>
</mujoco>"#;
    let f = dir.join("folded.xml");
    std::fs::write(&f, xml).unwrap();
    let t = RobotTemplate::load(&f).unwrap();
    assert_eq!(t.parent_child.len(), 2);
    let mut sim = Sim::new(&t, PhysicsParams::default());
    sim.step(&t, &[0.0, 0.0]);
    let (torso, grandchild) = (t.body_handles[0], t.body_handles[2]);
    let pairs = touching(&sim);
    assert!(
        pairs
            .iter()
            .any(|&p| p == (torso, grandchild) || p == (grandchild, torso)),
        "the folded limb's tip lies inside the torso: they must collide ({pairs:?})"
    );
}
