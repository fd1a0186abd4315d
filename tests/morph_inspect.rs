//! `morphadapt morph inspect`: the JSON summary's shape and values, the full
//! dump, and the table.

use morphadapt::sim::mjcf;
use morphadapt::sim::morphology::Morphology;
use serde_json::Value;
use std::f64::consts::PI;
use std::path::PathBuf;
use std::process::Command;

const ROBOT: &str = r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <default>
    <default class="normal_joint">
      <joint type="hinge" damping="1" stiffness="1" armature="1" limited="true" range="-120 120"/>
    </default>
    <geom type="capsule" friction="0.7 0.1 0.1"/>
  </default>
  <worldbody>
    <body name="torso/0" pos="0 0 0.6">
      <freejoint name="root"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/0" pos="0 0.1 0">
        <joint name="limbx/0" class="normal_joint" range="-45 45" pos="0 -0.05 0" axis="1 0 0"/>
        <geom name="limb/0" fromto="0 0 0 0 0.35 0" size="0.05" density="600"/>
        <body name="limb/1" pos="0 0.35 -0.05">
          <joint name="limby/1" class="normal_joint" range="-90 0" pos="0 0 0.05" axis="0 1 0"/>
          <geom name="limb/1" fromto="0 0 0 0 0 -0.25" size="0.05" density="700"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="limby/1" gear="250"/>
    <motor joint="limbx/0" gear="150"/>
  </actuator>
</mujoco>
"#;

fn robot_file() -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-inspect-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join("robot.xml");
    std::fs::write(&p, ROBOT).unwrap();
    p
}

fn inspect(args: &[&str], file: &PathBuf) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["morph", "inspect"])
        .args(args)
        .arg(file)
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

#[test]
fn json_summary_has_the_documented_shape_and_values() {
    let p = robot_file();
    let list: Value = serde_json::from_str(&inspect(&["--json"], &p)).unwrap();
    let list = list.as_array().unwrap();
    assert_eq!(list.len(), 2, "one object per file argument");
    let r = &list[0];
    let mut keys: Vec<&str> = r.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(keys, ["dof", "file", "limbs", "num_limbs", "total_mass"]);
    assert_eq!(r["file"], p.display().to_string());
    assert_eq!(r["num_limbs"], 2);
    assert_eq!(r["dof"], 2);
    let capsule = |len: f64| PI * 0.0025 * len + 4.0 / 3.0 * PI * 0.05f64.powi(3);
    let masses = [
        1000.0 * 4.0 / 3.0 * PI * 0.001,
        600.0 * capsule(0.35),
        700.0 * capsule(0.25),
    ];
    assert!((f(&r["total_mass"]) - masses.iter().sum::<f64>()).abs() < 1e-12);

    let limbs = r["limbs"].as_array().unwrap();
    let names: Vec<&str> = limbs.iter().map(|l| l["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["torso/0", "limb/0", "limb/1"]);
    assert!(limbs[0]["parent"].is_null());
    assert_eq!(limbs[1]["parent"], 0);
    assert_eq!(limbs[2]["parent"], 1);
    let want_pos = [[0.0, 0.0, 0.6], [0.0, 0.1, 0.6], [0.0, 0.45, 0.55]];
    for (l, (m, pos)) in limbs.iter().zip(masses.iter().zip(want_pos)) {
        assert!((f(&l["mass"]) - m).abs() < 1e-12);
        for (got, want) in l["pos"].as_array().unwrap().iter().zip(pos) {
            assert!((f(got) - want).abs() < 1e-12, "{} pos", l["name"]);
        }
    }
    assert!(
        limbs[0]["joints"].as_array().unwrap().is_empty(),
        "the free joint is not listed"
    );
    let j = &limbs[2]["joints"][0];
    assert_eq!(j["name"], "limby/1");
    assert_eq!(j["axis"], serde_json::json!([0.0, 1.0, 0.0]));
    assert_eq!(j["range_deg"], serde_json::json!([-90.0, 0.0]));
    assert_eq!(j["gear"], 250.0);
    assert_eq!(limbs[1]["joints"][0]["gear"], 150.0);
}

#[test]
fn full_dump_is_the_morphology_and_the_table_names_every_body() {
    let p = robot_file();
    let text = inspect(&["--json", "--full"], &p);
    let full: Vec<Morphology> = serde_json::from_str(&text).unwrap();
    assert_eq!(full.len(), 2);
    // Exact: the dump is the loaded morphology's own serialisation (serde_json
    // prints shortest round-trip floats; its parser alone may lose the last bit).
    let m = mjcf::load(&p).unwrap();
    assert_eq!(
        text.trim_end(),
        serde_json::to_string_pretty(&vec![m.clone(), m.clone()]).unwrap()
    );
    assert_eq!(full[0].bodies.len(), m.bodies.len());
    assert_eq!(full[0].bodies[2].joints[0].name, "limby/1");
    let table = inspect(&[], &p);
    for name in ["torso/0", "limb/0", "limb/1", "limby/1", "2 limbs, 2 dof"] {
        assert!(table.contains(name), "table lacks {name}:\n{table}");
    }
}
