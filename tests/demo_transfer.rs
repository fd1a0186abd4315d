//! `morphadapt demo` (the transfer): a base and a robot it has not seen,
//! zero-shot then four finetune methods with one step budget, as a
//! one-seed sweep with its report; `--json`'s fields and targets; a second
//! call picks the finished demo up without re-running it, taking what it is
//! not given from the plan and refusing what differs from it; a directory
//! that is not a demo is refused.

use morphadapt::model::{ActorCritic, ModelConfig, Task};
use morphadapt::reference::CpuBackend;
use morphadapt::sim::generate;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-demo-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small flat base: d 16, 3 layers.
fn base(dir: &Path) -> PathBuf {
    let b = CpuBackend::new();
    let mut cfg = ModelConfig {
        d_model: 16,
        layers: 3,
        heads: 2,
        ff: 32,
        std: 0.4,
        ..ModelConfig::default()
    };
    cfg.set_task(Task::Flat, 0).unwrap();
    let m = ActorCritic::new(&b, cfg, 3).unwrap();
    let p = dir.join("base.safetensors");
    m.save(&b, &p).unwrap();
    p
}

fn robot(dir: &Path) -> PathBuf {
    let g = generate::random_robot(47, morphadapt::exp::quick::DEMO_ROBOT_SEED).unwrap();
    generate::write_all(&[g], &dir.join("robot"))
        .unwrap()
        .remove(0)
}

fn demo(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .arg("demo")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn transfer_demo_runs_each_method_and_reports() {
    let d = scratch("transfer");
    let b = base(&d);
    let r = robot(&d);
    let out = d.join("demo");
    let args = [
        "--base",
        b.to_str().unwrap(),
        "--robot",
        r.to_str().unwrap(),
        "--steps",
        "2048",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    let o = demo(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "demo failed: {err}");
    let j: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not one JSON object ({e}): {}",
            String::from_utf8_lossy(&o.stdout)
        )
    });
    // paths relative to the working directory (the child's is ours)
    let here = std::env::current_dir().unwrap();
    let named = |k: &str| {
        let p = j[k].as_str().unwrap();
        assert!(Path::new(p).is_relative(), "{k}: {p}");
        here.join(p).canonicalize().unwrap()
    };
    assert_eq!(named("base"), b.canonicalize().unwrap());
    assert_eq!(
        (j["seed"].as_u64(), j["steps"].as_u64()),
        (Some(1), Some(2048))
    );
    assert_eq!(named("robot"), r.canonicalize().unwrap());
    let rows = j["rows"].as_array().unwrap();
    let methods: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(
        methods,
        [
            "Zero Shot",
            "Decoder Only",
            "Lora (layer 2)",
            "Prefix (layer 2)",
            "Full Model (e2e)"
        ]
    );
    for row in rows {
        for k in [
            "trainable_params",
            "trainable_ratio",
            "return_mean",
            "return_std",
            "wall_s",
        ] {
            assert!(row[k].is_number(), "{k} in {row}");
        }
    }
    let ratio = |i: usize| rows[i]["trainable_ratio"].as_f64().unwrap();
    assert_eq!(rows[0]["trainable_params"], 0);
    // e2e trains all but the fixed action std
    assert!(ratio(4) > 0.99 && ratio(4) < 1.0, "{}", ratio(4));
    for i in 1..4 {
        assert!(
            ratio(i) > 0.0 && ratio(i) < 0.5,
            "{}: {}",
            methods[i],
            ratio(i)
        );
    }
    // every finetune ran one iteration: its wall time is recorded
    for row in &rows[1..] {
        assert!(row["wall_s"].as_f64().unwrap() > 0.0, "{row}");
    }
    // the targets, recomputed from the rows: 20 % above Zero Shot (either
    // sign), e2e within the best row's std of the best, the demo's own wall
    let ret = |i: usize| rows[i]["return_mean"].as_f64().unwrap();
    let t = &j["targets"];
    let floor = ret(0) + 0.2 * ret(0).abs();
    assert!((t["floor"].as_f64().unwrap() - floor).abs() < 1e-9, "{t}");
    let below: Vec<&str> = (1..5)
        .filter(|&i| ret(i) < floor)
        .map(|i| methods[i])
        .collect();
    let named: Vec<&str> = t["below_floor"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    assert_eq!(named, below);
    let best = (0..5).max_by(|&a, &b| ret(a).total_cmp(&ret(b))).unwrap();
    let best_std = rows[best]["return_std"].as_f64().unwrap();
    assert_eq!(
        t["e2e_best"].as_bool().unwrap(),
        ret(4) >= ret(best) - best_std
    );
    let wall = j["wall_s"].as_f64().unwrap();
    let run_walls: f64 = rows.iter().map(|r| r["wall_s"].as_f64().unwrap()).sum();
    // two runs at a time: the demo takes at least half the runs' time
    assert!(wall >= run_walls / 2.0, "demo {wall} s, runs {run_walls} s");
    assert_eq!(t["within_wall"].as_bool().unwrap(), wall <= 900.0);
    assert!(out.join("report/report.html").is_file());
    assert!(out.join("plan.jsonl").is_file());
    // a second call finds every run finished: the same rows, nothing re-run
    let again = demo(&args);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let j2: Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(j2["rows"], j["rows"]);
    assert!(String::from_utf8_lossy(&again.stderr).contains("0 to run"));
    // it did not time the runs it picked up
    assert!(j2["wall_s"].is_null() && j2["targets"]["within_wall"].is_null());
    assert_eq!(j2["targets"]["below_floor"], j["targets"]["below_floor"]);
    // picked up by --out alone: the plan's base, robot, seed and budget
    let bare = demo(&["--out", out.to_str().unwrap(), "--json"]);
    assert!(
        bare.status.success(),
        "{}",
        String::from_utf8_lossy(&bare.stderr)
    );
    let j3: Value = serde_json::from_slice(&bare.stdout).unwrap();
    for k in ["rows", "base", "robot", "seed", "steps"] {
        assert_eq!(j3[k], j[k], "{k}");
    }
    // a value given again that differs from the plan's is refused, naming it
    for (flag, value) in [
        ("--seed", "5"),
        ("--steps", "4096"),
        ("--base", r.to_str().unwrap()),
    ] {
        let o = demo(&["--out", out.to_str().unwrap(), flag, value]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{flag}: {err}");
        assert!(err.contains(flag) && err.contains("holds a demo"), "{err}");
    }
    // without --json: the table with each method's gain, then the targets
    let table = demo(&args[..args.len() - 1]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(table.status.success(), "{text}");
    assert!(
        text.contains("vs Zero Shot") && text.contains("targets:"),
        "{text}"
    );
    let gain = format!("{:+.1}", ret(4) - ret(0));
    let e2e_line = text
        .lines()
        .find(|l| l.starts_with("Full Model (e2e)"))
        .unwrap();
    assert!(e2e_line.contains(&gain), "{gain} not in {e2e_line}");
    assert!(
        text.contains("not known (this call picked up an earlier demo)"),
        "{text}"
    );
}

#[test]
fn demo_refuses_a_directory_that_is_not_a_demo() {
    let d = scratch("refuse");
    let b = base(&d);
    let r = robot(&d);
    // each refusal exits 1 and names what it refused; returns stderr
    let refused = |base: &Path, robot: &Path, out: &Path| {
        let o = demo(&[
            "--base",
            base.to_str().unwrap(),
            "--robot",
            robot.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(1));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let out = d.join("busy");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let err = refused(&b, &r, &out);
    assert!(err.contains("busy") && err.contains("--out"), "{err}");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
    // a base that is not a checkpoint: no directory made
    let err = refused(&r, &r, &d.join("new"));
    assert!(
        err.contains(r.file_name().unwrap().to_str().unwrap()),
        "{err}"
    );
    assert!(!d.join("new").exists());
    // a robot that does not exist: no directory made
    let err = refused(&b, &d.join("no-such-robot.xml"), &d.join("new"));
    assert!(err.contains("no-such-robot.xml"), "{err}");
    assert!(!d.join("new").exists());
}
