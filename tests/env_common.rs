//! Shared helpers for the env_* tests (included with `mod env_common;`).
#![allow(dead_code)]
use std::path::PathBuf;

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("morphadapt-{name}-{}-{k}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small UNIMAL robot: torso, limb/0 with two hinges (x then y), limb/1
/// with one y hinge. Motors listed out of body order on purpose.
pub const THREE_BODY: &str = r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <option timestep=".005"><flag filterparent="disable"/></option>
  <default>
    <motor ctrlrange="-1 1" ctrllimited="true"/>
    <default class="normal_joint">
      <joint type="hinge" damping="1" stiffness="1" armature="1" limited="true" range="-120 120" solimplimit="0 0.99 0.01"/>
    </default>
    <default class="free">
      <joint limited="false" damping="0" armature="0" stiffness="0"/>
    </default>
    <geom type="capsule" condim="3" friction="0.7 0.1 0.1"/>
  </default>
  <worldbody>
    <body name="torso/0" pos="0 0 0.3">
      <joint name="root" type="free" class="free"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/0" pos="0.1 0.0 0.0">
        <joint name="limbx/0" type="hinge" class="normal_joint" range="-30 30" pos="-0.05 0.0 0.0" axis="1.0 0.0 0.0"/>
        <joint name="limby/0" type="hinge" class="normal_joint" range="-60 0" pos="-0.05 0.0 0.0" axis="0.0 1.0 0.0"/>
        <geom name="limb/0" type="capsule" fromto="0.0 0.0 0.0 0.2 0.0 -0.2" size="0.05" density="500"/>
      </body>
      <body name="limb/1" pos="-0.1 0.0 0.0">
        <joint name="limby/1" type="hinge" class="normal_joint" range="0 45" pos="0.05 0.0 0.0" axis="0.0 1.0 0.0"/>
        <geom name="limb/1" type="capsule" fromto="0.0 0.0 0.0 -0.2 0.0 -0.2" size="0.05" density="800"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="limby/1" gear="200" name="limby/1"/>
    <motor joint="limbx/0" gear="150" name="limbx/0"/>
    <motor joint="limby/0" gear="250" name="limby/0"/>
  </actuator>
</mujoco>
"#;

pub fn write_three_body(dir: &std::path::Path) -> PathBuf {
    let p = dir.join("three_body.xml");
    std::fs::write(&p, THREE_BODY).unwrap();
    p
}

/// `count` robots from the project's UNIMAL generator.
pub fn generated(dir: &std::path::Path, count: usize, seed: u64) -> Vec<PathBuf> {
    morphadapt::sim::generate::write_random(count, seed, dir).unwrap()
}

/// The shared UNIMAL robots, when this checkout has them.
pub fn shared_unimal() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    [
        root.join("shared/unimal"),
        root.join("../shared/unimal"),
        root.join("../../shared/unimal"),
    ]
    .into_iter()
    .find(|p| p.join("train/xml").is_dir())
}

/// THREE_BODY plus a third leg along +y and one along −y: it stands.
pub fn write_quad(dir: &std::path::Path) -> PathBuf {
    let legs = r#"<body name="limb/2" pos="0.0 0.1 0.0">
        <joint name="limbx/2" type="hinge" class="normal_joint" range="-30 30" pos="0.0 -0.05 0.0" axis="1.0 0.0 0.0"/>
        <geom name="limb/2" type="capsule" fromto="0.0 0.0 0.0 0.0 0.2 -0.2" size="0.05" density="500"/>
      </body>
      <body name="limb/3" pos="0.0 -0.1 0.0">
        <joint name="limbx/3" type="hinge" class="normal_joint" range="-30 30" pos="0.0 0.05 0.0" axis="1.0 0.0 0.0"/>
        <geom name="limb/3" type="capsule" fromto="0.0 0.0 0.0 0.0 -0.2 -0.2" size="0.05" density="500"/>
      </body>
    </body>
  </worldbody>"#;
    let xml = THREE_BODY
        .replace("    </body>\n  </worldbody>", legs)
        .replace(
            "  </actuator>",
            "    <motor joint=\"limbx/2\" gear=\"150\" name=\"limbx/2\"/>\n    <motor joint=\"limbx/3\" gear=\"150\" name=\"limbx/3\"/>\n  </actuator>",
        );
    assert!(xml.contains("limb/3") && xml.contains("motor joint=\"limbx/3\""));
    let p = dir.join("quad.xml");
    std::fs::write(&p, xml).unwrap();
    p
}
