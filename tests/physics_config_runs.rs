//! `[physics]` end to end through the binary: a run writes its physics out
//! in full (config.toml and checkpoint metadata), eval and traces run in
//! the checkpoint's physics unless `--physics` / `--physics-set` change
//! it, a resume refuses a config whose physics was edited, a finetune
//! without `[physics]` keeps its base's, and bad keys name key and file.

mod run_common;
use run_common::{s, Tiny};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The tiny run this file's tests train.
fn tiny() -> String {
    Tiny::new(2).toml()
}

/// A scratch directory with two generated robots under robots/, and the
/// first robot's file.
fn scratch(name: &str) -> (PathBuf, PathBuf) {
    let d = std::env::temp_dir().join(format!("morphadapt-physcfg-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    let files = morphadapt::sim::generate::write_random(2, 7, &d.join("robots")).unwrap();
    (d, files[0].clone())
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> String {
    let o = run(args);
    assert!(
        o.status.success(),
        "morphadapt {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// stderr of a command that must fail with exit status 1.
fn fails(args: &[&str]) -> String {
    let o = run(args);
    assert_eq!(o.status.code(), Some(1), "morphadapt {args:?} should fail");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn physics_of(config_toml: &Path) -> toml::Table {
    let t: toml::Table = toml::from_str(&std::fs::read_to_string(config_toml).unwrap()).unwrap();
    t["physics"].as_table().unwrap().clone()
}

fn mean_return(json: &str) -> f64 {
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    v["mean_return"].as_f64().unwrap()
}

#[test]
fn runs_state_keep_and_evaluate_in_their_physics() {
    let (d, robot) = scratch("a");
    let robots = d.join("robots");
    let cfg = d.join("cfg.toml");
    std::fs::write(
        &cfg,
        tiny() + "\n[physics]\nprofile = \"fast\"\nsubsteps = 2\n",
    )
    .unwrap();
    let a = d.join("a");
    ok(&[
        "pretrain",
        "--config",
        s(&cfg),
        "--robots",
        s(&robots),
        "--out",
        s(&a),
        "--device",
        "cpu",
    ]);
    // every factor written out, the override kept
    let p = physics_of(&a.join("config.toml"));
    assert_eq!(p["profile"].as_str(), Some("fast"));
    assert_eq!(p["substeps"].as_integer(), Some(2));
    assert_eq!(p["solver_iterations"].as_integer(), Some(1));
    assert_eq!(p["joint_limits"].as_str(), Some("speculative"));
    for key in [
        "limit_frequency",
        "limit_damping_ratio",
        "contact_frequency",
        "contact_damping_ratio",
        "prediction_distance",
        "friction_combine",
        "self_contacts",
    ] {
        assert!(p.contains_key(key), "config.toml lacks physics.{key}");
    }
    // the checkpoint carries the same
    let ck =
        morphadapt::model::checkpoint::Checkpoint::load(&a.join("checkpoints/final.safetensors"))
            .unwrap();
    let meta: toml::Table = toml::from_str(ck.meta("morphadapt.config").unwrap()).unwrap();
    assert_eq!(meta["physics"].as_table().unwrap(), &p);

    // eval runs in the checkpoint's physics unless told otherwise
    let ev = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--checkpoint",
            s(&a),
            "--episodes",
            "2",
            "--device",
            "cpu",
            "--json",
        ];
        args.extend_from_slice(extra);
        mean_return(&ok(&args))
    };
    let own = ev(&[]);
    let same = ev(&["--physics", "fast", "--physics-set", "substeps=2"]);
    let other = ev(&["--physics", "fast"]);
    assert_eq!(own, same, "the checkpoint's physics written out by hand");
    assert_ne!(own, other, "one substep instead of two changed nothing");
    let e = fails(&["eval", "--checkpoint", s(&a), "--physics-set", "bogus=1"]);
    assert!(e.contains("bogus") && e.contains("--physics-set"), "{e}");

    // traces record the physics they ran in
    let tr = d.join("t.json");
    ok(&[
        "eval",
        "--checkpoint",
        s(&a),
        "--trace",
        s(&tr),
        "--device",
        "cpu",
        "--physics-set",
        "substeps=3",
    ]);
    let t: serde_json::Value = serde_json::from_slice(&std::fs::read(&tr).unwrap()).unwrap();
    assert_eq!(t[0]["physics"]["substeps"], 3);
    assert_eq!(t[0]["physics"]["joint_limits"], "speculative");

    // a finetune config without [physics] adapts in the base's physics
    let ft = d.join("ft");
    ok(&[
        "finetune",
        "--base",
        s(&a.join("checkpoints/final.safetensors")),
        "--robot",
        s(&robot),
        "--method",
        "zero-shot",
        "--out",
        s(&ft),
        "--eval-episodes",
        "1",
        "--device",
        "cpu",
    ]);
    assert_eq!(physics_of(&ft.join("config.toml")), p);

    // a resume refuses an edited physics, and physics flags
    let text = std::fs::read_to_string(a.join("config.toml")).unwrap();
    std::fs::write(
        a.join("config.toml"),
        text.replace("substeps = 2", "substeps = 3"),
    )
    .unwrap();
    let e = fails(&[
        "pretrain",
        "--out",
        s(&a),
        "--resume",
        "--iterations",
        "3",
        "--device",
        "cpu",
    ]);
    assert!(e.contains("physics") && e.contains("config.toml"), "{e}");
    std::fs::write(a.join("config.toml"), &text).unwrap();
    let e = fails(&[
        "pretrain",
        "--out",
        s(&a),
        "--resume",
        "--iterations",
        "3",
        "--device",
        "cpu",
        "--physics",
        "fast",
    ]);
    assert!(e.contains("--resume"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_config_without_physics_runs_the_default_profile_and_flags_amend_it() {
    let (d, robot) = scratch("b");
    let robots = d.join("robots");
    let cfg = d.join("cfg.toml");
    std::fs::write(
        &cfg,
        tiny().replace("total_env_steps = 96", "total_env_steps = 48"),
    )
    .unwrap();
    let b = d.join("b");
    ok(&[
        "pretrain",
        "--config",
        s(&cfg),
        "--robots",
        s(&robots),
        "--out",
        s(&b),
        "--device",
        "cpu",
        "--physics-set",
        "solver_iterations=3",
    ]);
    let p = physics_of(&b.join("config.toml"));
    assert_eq!(p["profile"].as_str(), Some("default"));
    assert_eq!(p["solver_iterations"].as_integer(), Some(3));
    let d0 = morphadapt::sim::physics::PhysicsParams::default();
    assert_eq!(p["substeps"].as_integer(), Some(d0.substeps as i64));

    // an unknown key in [physics] names the key and the file
    std::fs::write(&cfg, tiny() + "\n[physics]\nsubstep = 2\n").unwrap();
    let e = fails(&[
        "pretrain",
        "--config",
        s(&cfg),
        "--robots",
        s(&robots),
        "--out",
        s(&d.join("c")),
        "--device",
        "cpu",
    ]);
    assert!(e.contains("substep") && e.contains("cfg.toml"), "{e}");
    assert!(!d.join("c").exists(), "a refused run left a directory");

    // env rollout and bench env take the same flags
    let out = ok(&[
        "env",
        "rollout",
        "--robot",
        s(&robot),
        "--steps",
        "5",
        "--json",
        "--physics",
        "fast",
        "--physics-set",
        "joint_limits=soft",
    ]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["params"]["joint_limits"], "soft");
    assert_eq!(v["params"]["substeps"], 1);
    let out = ok(&[
        "bench",
        "env",
        "--robots",
        s(&robots),
        "--steps",
        "3",
        "--json",
        "--physics-set",
        "substeps=2",
    ]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["params"]["substeps"], 2);
    let e = fails(&[
        "bench",
        "env",
        "--robots",
        s(&robots),
        "--steps",
        "3",
        "--physics-set",
        "substeps=0",
    ]);
    assert!(e.contains("physics.substeps"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}
