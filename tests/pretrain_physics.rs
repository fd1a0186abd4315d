//! pretrain and eval on the real physics VecEnv with generated robots: a
//! tiny 2-iteration run writes its rows and checkpoints, runs again to the
//! same rows (determinism: same config, seed, device and threads), and
//! eval's JSON has one entry per robot.

mod run_common;
use morphadapt::exp::eval::eval;
use morphadapt::exp::metrics::read_rows;
use morphadapt::exp::pretrain::{pretrain, RunLayout};
use morphadapt::rl::physics_env::PhysicsFactory;
use run_common::{eval_opts, pretrain_opts, Tiny};
use std::path::{Path, PathBuf};

/// The tiny run this file's tests train.
fn tiny() -> String {
    Tiny {
        seed: 2,
        num_robots: Some(2),
        num_envs: 3,
        timesteps: 24,
        total_env_steps: 144,
        epochs: 2,
        minibatch: 36,
        checkpoint_every: Some(1),
    }
    .toml()
}

fn setup() -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-ptphys-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    morphadapt::sim::generate::write_random(2, 7, &d.join("robots")).unwrap();
    std::fs::write(d.join("cfg.toml"), tiny()).unwrap();
    d
}

fn run(d: &Path, out: &str) -> Vec<morphadapt::exp::metrics::MetricsRow> {
    pretrain(&pretrain_opts(d, &d.join(out)), &PhysicsFactory).unwrap();
    read_rows(&d.join(out).join("metrics.jsonl")).unwrap()
}

#[test]
fn tiny_physics_run_is_deterministic_and_evaluates() {
    let d = setup();
    let a = run(&d, "a");
    assert_eq!(a.len(), 2);
    assert_eq!(a[1].env_steps, 144);
    assert!(a
        .iter()
        .all(|r| r.pi_loss.is_finite() && r.val_loss.is_finite()));
    let l = RunLayout::new(&d.join("a"));
    assert!(l.init().exists() && l.iter(1).exists() && l.final_().exists());
    let b = run(&d, "b");
    let strip = |v: &[morphadapt::exp::metrics::MetricsRow]| -> Vec<_> {
        v.iter().map(|r| r.without_timing()).collect()
    };
    assert_eq!(strip(&a), strip(&b), "same seed, different rows");

    let rep = eval(&eval_opts(&d.join("a"), 2, 0), &PhysicsFactory).unwrap();
    let v = serde_json::to_value(&rep).unwrap();
    let robots = v["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 2);
    assert_eq!(robots[0]["robot"], "gen-s7-0000");
    assert_eq!(robots[0]["episodes"], 2);
    assert!(v["mean_return"].as_f64().unwrap().is_finite());
    std::fs::remove_dir_all(&d).ok();
}
