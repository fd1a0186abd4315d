//! Robot files in, errors out: bad files name themselves; the CLI's JSON;
//! every shared UNIMAL robot loads and steps (when the checkout has them).
mod env_common;
use env_common::*;

use std::process::Command;

use morphadapt::sim::layout::ACT_SLOTS;
use morphadapt::sim::task::TaskKind;
use morphadapt::sim::vec_env::VecEnv;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
}

#[test]
fn bad_files_are_errors_that_name_the_file() {
    let dir = scratch("files-bad");
    let missing = dir.join("missing.xml");
    let truncated = dir.join("truncated.xml");
    std::fs::write(&truncated, &THREE_BODY[..THREE_BODY.len() / 2]).unwrap();
    let not_unimal = dir.join("not_unimal.xml");
    std::fs::write(&not_unimal, "<mujoco><worldbody><body name=\"a\"><geom type=\"box\" size=\"1 1 1\"/></body></worldbody></mujoco>").unwrap();
    for f in [&missing, &truncated, &not_unimal] {
        let e = VecEnv::new(&[f.clone()], TaskKind::Flat, 1, 0)
            .err()
            .expect("must fail");
        let msg = format!("{e:#}");
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            msg.contains(&name),
            "error for {name} does not name it: {msg}"
        );
        let out = bin()
            .args(["env", "rollout", "--robot"])
            .arg(f)
            .args(["--steps", "3", "--json"])
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains(&name));
        assert!(out.stdout.is_empty(), "nothing is printed on failure");
    }
}

#[test]
fn rollout_and_bench_print_their_json() {
    let dir = scratch("files-cli");
    let f = write_quad(&dir);
    let out = bin()
        .args(["env", "rollout", "--robot"])
        .arg(&f)
        .args([
            "--task",
            "flat",
            "--steps",
            "30",
            "--seed",
            "2",
            "--actions",
            "random",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(j["steps"].as_u64().unwrap() <= 30);
    assert!(j["return"].as_f64().unwrap().is_finite());
    assert!(j["terminated_at"].is_null() || j["terminated_at"].is_u64());
    assert_eq!(j["torso_final"].as_array().unwrap().len(), 3);
    // Same seed, same numbers.
    let again = bin()
        .args(["env", "rollout", "--robot"])
        .arg(&f)
        .args([
            "--task",
            "flat",
            "--steps",
            "30",
            "--seed",
            "2",
            "--actions",
            "random",
            "--json",
        ])
        .output()
        .unwrap();
    assert_eq!(out.stdout, again.stdout);

    generated(&dir.join("robots"), 3, 1);
    let out = bin()
        .args(["bench", "env", "--robots"])
        .arg(dir.join("robots"))
        .args([
            "--limit",
            "2",
            "--task",
            "obstacle",
            "--threads",
            "2",
            "--steps",
            "5",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(j["env_steps_per_s"].as_f64().unwrap() > 0.0);
    assert!(j["per_core"].as_f64().unwrap() > 0.0);
    assert_eq!(j["threads"].as_u64(), Some(2));
    assert_eq!(j["robots"].as_u64(), Some(2));
}

#[test]
fn shared_unimal_robots_load_and_step() {
    let Some(root) = shared_unimal() else {
        eprintln!("no shared/unimal in this checkout: skipped");
        return;
    };
    for split in ["train", "holdout"] {
        let files = morphadapt::sim::vec_env::list_robot_files(&root.join(split)).unwrap();
        assert_eq!(files.len(), 100, "{split}");
        let n = files.len();
        let mut v = VecEnv::new(&files, TaskKind::Flat, n, 0).unwrap();
        let zero = vec![0.0f32; n * ACT_SLOTS];
        for _ in 0..10 {
            let out = v.step(&zero);
            assert!(out.reward.iter().all(|r| r.is_finite()));
        }
        assert_eq!(v.unstable_episodes(), 0, "{split}");
        assert!(v.obs().obs.iter().all(|x| x.is_finite()));
    }
}
