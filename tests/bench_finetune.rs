//! `morphadapt bench finetune`: the rows it prints, on the quick config's
//! model (1 layer, d 32) at a small batch. The figures themselves are
//! timings; what is checked is what they are of: the trainable counts,
//! Adam's 8 bytes per trainable parameter, e2e first at 1.00x, and the
//! long prefix timed at the batch that keeps e2e's token count.

use std::process::Command;

fn bench(args: &[&str]) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["bench", "finetune", "--json", "--device", "cpu"])
        .args(["--config", "configs/quick/flat.toml", "--envs", "2"])
        .args(["--iters", "1", "--rollout-iters", "1"])
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "bench finetune {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn all_times_every_method_against_e2e() {
    let rows = bench(&["--all", "--batch", "62"]);
    let rows = rows.as_array().expect("--all --json prints an array");
    let methods: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(
        methods,
        [
            "e2e",
            "decoder",
            "layers",
            "lora",
            "embedding",
            "adapter",
            "prefix",
            "prefix"
        ]
    );
    assert_eq!(rows[0]["update_vs_e2e"].as_f64(), Some(1.0));
    for r in rows {
        // (the input adapter's 256 hidden units outnumber the d-32 model)
        let t = r["trainable_params"].as_u64().unwrap();
        assert!(t > 0, "{r}");
        assert_eq!(r["optimizer_state_bytes"].as_u64(), Some(8 * t), "{r}");
        assert!(r["update_samples_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["rollout_samples_per_s"].as_f64().unwrap() > 0.0, "{r}");
        let ratio = r["update_samples_per_s"].as_f64().unwrap()
            / rows[0]["update_samples_per_s"].as_f64().unwrap();
        assert!((r["update_vs_e2e"].as_f64().unwrap() - ratio).abs() < 1e-12);
    }
    // 50 prefix tokens at layer 0: 62 tokens per sequence instead of 12.
    let long = &rows[7];
    assert_eq!(long["options"]["prefix_tokens"].as_u64(), Some(50));
    assert_eq!(long["batch"].as_u64(), Some(62 * 12 / 62));
    assert!(rows[..7].iter().all(|r| r["batch"].as_u64() == Some(62)));
    // The decoder's count in closed form: mu's linear d -> 2 per limb and
    // v's d -> 1, at d 32.
    assert_eq!(
        rows[1]["trainable_params"].as_u64(),
        Some(32 * 2 + 2 + 32 + 1)
    );
}

#[test]
fn one_method_keeps_the_batch_given() {
    let r = bench(&[
        "--method",
        "prefix",
        "--prefix-tokens",
        "50",
        "--prefix-layer",
        "0",
        "--batch",
        "8",
    ]);
    assert_eq!(r["batch"].as_u64(), Some(8));
    assert_eq!(r["trainable_params"].as_u64(), Some(2 * 50 * 32));
    assert!(r.get("update_vs_e2e").is_none());
}

#[test]
fn all_and_method_together_is_refused() {
    let o = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args([
            "bench", "finetune", "--all", "--method", "e2e", "--device", "cpu",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("leave out --method"));
}
