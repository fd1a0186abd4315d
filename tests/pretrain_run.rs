//! The pretrain run directory on the toy task (fast, no physics): metrics
//! rows and checkpoints, resume without duplicated rows, determinism, eval's
//! JSON, and config errors.

mod run_common;
use morphadapt::exp::eval::eval;
use morphadapt::exp::metrics::read_rows;
use morphadapt::exp::pretrain::{pretrain, PretrainOptions, RunLayout};
use morphadapt::rl::toy_env::ToyFactory;
use run_common::{eval_opts, pretrain_opts, Tiny};
use std::path::{Path, PathBuf};

/// The tiny run this file's tests train.
fn tiny() -> String {
    Tiny {
        seed: 3,
        num_robots: None,
        num_envs: 4,
        timesteps: 16,
        total_env_steps: 128,
        epochs: 2,
        minibatch: 32,
        checkpoint_every: Some(1),
    }
    .toml()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(d.join("robots")).unwrap();
    for i in 0..3 {
        // the toy factory only counts robot files
        std::fs::write(d.join("robots").join(format!("r{i}.xml")), "<mujoco/>").unwrap();
    }
    std::fs::write(d.join("cfg.toml"), tiny()).unwrap();
    d
}

fn opts(d: &Path, out: &str) -> PretrainOptions {
    pretrain_opts(d, &d.join(out))
}

const TOY: ToyFactory = ToyFactory { episode_steps: 10 };

#[test]
fn two_iterations_write_metrics_and_checkpoints() {
    let d = scratch("pt-basic");
    let s = pretrain(&opts(&d, "run"), &TOY).unwrap();
    assert_eq!(s.iterations, 2);
    let l = RunLayout::new(&d.join("run"));
    let rows = read_rows(&l.metrics()).unwrap();
    assert_eq!(
        rows.iter().map(|r| r.iteration).collect::<Vec<_>>(),
        vec![1, 2]
    );
    assert_eq!(rows[1].env_steps, 128);
    assert!(rows
        .iter()
        .all(|r| r.mean_return.is_some() && r.lr > 0.0 && r.fps > 0.0));
    assert!(l.init().exists() && l.iter(1).exists() && l.final_().exists());
    assert!(
        !l.iter(2).exists(),
        "the last iteration is saved as final only"
    );
    assert!(l.config().exists() && l.robots().exists());
    // a second fresh run into the same directory is refused
    let e = pretrain(&opts(&d, "run"), &TOY).unwrap_err();
    assert!(format!("{e:#}").contains("--resume"), "{e:#}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn resume_continues_without_duplicate_rows() {
    let d = scratch("pt-resume");
    let mut o = opts(&d, "run");
    o.iterations = Some(3);
    pretrain(&o, &TOY).unwrap();
    let l = RunLayout::new(&d.join("run"));
    // simulate a crash after iteration 3's row was written but before its
    // checkpoint: only iter_000001 and iter_000002 survive
    std::fs::remove_file(l.final_()).unwrap();
    assert_eq!(read_rows(&l.metrics()).unwrap().len(), 3);
    let mut r = opts(&d, "run");
    r.config = None;
    r.robots = None;
    r.resume = true;
    r.iterations = Some(4);
    pretrain(&r, &TOY).unwrap();
    let rows = read_rows(&l.metrics()).unwrap();
    assert_eq!(
        rows.iter().map(|r| r.iteration).collect::<Vec<_>>(),
        vec![1, 2, 3, 4]
    );
    assert!(l.final_().exists());
    // resuming a finished run with no more iterations adds nothing
    r.iterations = None;
    pretrain(&r, &TOY).unwrap();
    assert_eq!(read_rows(&l.metrics()).unwrap().len(), 4);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn same_seed_same_rows_apart_from_timing() {
    let d = scratch("pt-determinism");
    pretrain(&opts(&d, "a"), &TOY).unwrap();
    pretrain(&opts(&d, "b"), &TOY).unwrap();
    let mut o = opts(&d, "c");
    o.seed = Some(4);
    pretrain(&o, &TOY).unwrap();
    let rows = |n: &str| -> Vec<_> {
        read_rows(&d.join(n).join("metrics.jsonl"))
            .unwrap()
            .iter()
            .map(|r| r.without_timing())
            .collect()
    };
    assert_eq!(rows("a"), rows("b"));
    assert_ne!(rows("a"), rows("c"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn eval_reports_every_robot_as_json() {
    let d = scratch("pt-eval");
    pretrain(&opts(&d, "run"), &TOY).unwrap();
    let rep = eval(&eval_opts(&d.join("run"), 3, 0), &TOY).unwrap();
    let v = serde_json::to_value(&rep).unwrap();
    let robots = v["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 3);
    for r in robots {
        assert!(r["robot"].is_string() && r["mean_return"].is_f64() && r["std_return"].is_f64());
        assert_eq!(r["episodes"], 3);
    }
    let mean = robots
        .iter()
        .map(|r| r["mean_return"].as_f64().unwrap())
        .sum::<f64>()
        / 3.0;
    assert!((v["mean_return"].as_f64().unwrap() - mean).abs() < 1e-9);
    assert!(rep.table().contains("r1"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn unknown_config_key_is_an_error_naming_key_and_file() {
    let d = scratch("pt-badkey");
    std::fs::write(
        d.join("cfg.toml"),
        tiny().replace("epochs = 2", "epochs = 2\nepoch_count = 4"),
    )
    .unwrap();
    let e = format!("{:#}", pretrain(&opts(&d, "run"), &TOY).unwrap_err());
    assert!(e.contains("epoch_count") && e.contains("cfg.toml"), "{e}");
    assert!(!d.join("run").exists());
    std::fs::remove_dir_all(&d).ok();
}
