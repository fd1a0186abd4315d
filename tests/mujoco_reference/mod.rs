//! Helpers shared by the tests that compare a trajectory with MuJoCo's
//! (tests/env_limit_mujoco.rs, tests/env_contact_mujoco.rs): the reference
//! files in tests/data, which scripts/*_reference_mujoco.py write.
#![allow(dead_code)]

use serde_json::Value;
use std::path::Path;

/// tests/data/NAME.
pub fn reference(name: &str) -> Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

pub fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

/// The largest |a − b| over two trajectories.
pub fn worst(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}
