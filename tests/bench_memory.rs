//! `morphadapt bench memory`: the report it prints, on a short run, and (an
//! ignored test, minutes long) the promise itself: over 300 iterations of the
//! quick config the peak resident memory grows less than 5 % after
//! iteration 10.

use std::process::Command;

fn bench(args: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["bench", "memory", "--json", "--device", "cpu"])
        .args(args)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "bench memory {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_short_run_reports_the_two_readings() {
    let out = std::env::temp_dir().join(format!("morphadapt-benchmem-{}", std::process::id()));
    std::fs::remove_dir_all(&out).ok();
    let r = bench(&[
        "--iterations",
        "4",
        "--early",
        "2",
        "--envs",
        "2",
        "--timesteps",
        "32",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r["iterations"], 4);
    assert_eq!(r["early_iteration"], 2);
    assert_eq!(
        (r["num_envs"].as_u64(), r["timesteps"].as_u64()),
        (Some(2), Some(32))
    );
    let kib = |which: &str, k: &str| r[which][k].as_u64().unwrap();
    assert!(kib("early", "peak_kib") >= kib("early", "now_kib") && kib("early", "now_kib") > 1024);
    assert!(
        kib("end", "peak_kib") >= kib("early", "peak_kib"),
        "a peak never falls"
    );
    let growth = r["peak_growth_pct"].as_f64().unwrap();
    let want = 100.0 * (kib("end", "peak_kib") as f64 - kib("early", "peak_kib") as f64)
        / kib("early", "peak_kib") as f64;
    assert!((growth - want).abs() < 1e-9);
    // the run it measured: 4 rows, checkpoints pruned to the last 2
    let run = out.join("run");
    let rows = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.lines().count(), 4);
    assert!(run.join("checkpoints/final.safetensors").exists());
    // --early must fall inside the run
    let o = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["bench", "memory", "--iterations", "5", "--early", "5"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--early 5"));
    std::fs::remove_dir_all(&out).ok();
}

/// The full quick config: 4–25 minutes with an optimised build
/// (`CARGO_PROFILE_DEV_OPT_LEVEL=3 cargo test --test bench_memory --
/// --ignored`), about an hour in the debug one.
#[test]
#[ignore]
fn memory_stays_flat_over_300_quick_config_iterations() {
    let r = bench(&[]);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    let growth = r["peak_growth_pct"].as_f64().unwrap();
    assert!(
        growth < 5.0,
        "peak RSS grew {growth:.2} % from iteration 10 to 300"
    );
}
