//! Shared helpers for the sweep_* tests (included with `mod sweep_common;`).
#![allow(dead_code)]
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
}

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!(
        "morphadapt-sweep-{name}-{}-{k}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The stand-in for `morphadapt finetune` (see the script's header).
pub fn standin() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/sweep_common/finetune_standin.sh")
}

pub fn run_ok(cmd: &mut Command) -> Output {
    let o = cmd.output().expect("spawn");
    assert!(
        o.status.success(),
        "{:?} failed ({}):\nstdout: {}\nstderr: {}",
        cmd,
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// `morph generate`: DIR/xml/*.xml.
pub fn generate_robots(out: &Path, count: usize, seed: u64) {
    run_ok(
        bin()
            .args([
                "morph",
                "generate",
                "--count",
                &count.to_string(),
                "--seed",
                &seed.to_string(),
                "--out",
            ])
            .arg(out),
    );
}

/// Fake robot files (for tests that never load them).
pub fn fake_robots(dir: &Path, names: &[&str]) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    names
        .iter()
        .map(|n| {
            let p = dir.join(n);
            std::fs::write(&p, format!("<mujoco model=\"{n}\"/>\n")).unwrap();
            p
        })
        .collect()
}

/// A tiny base checkpoint from `policy init`.
pub fn init_base(out: &Path, seed: u64) {
    run_ok(
        bin()
            .args([
                "policy",
                "init",
                "--d-model",
                "8",
                "--layers",
                "1",
                "--heads",
                "2",
                "--ff",
                "16",
                "--seed",
                &seed.to_string(),
                "--out",
            ])
            .arg(out),
    );
}

/// The program to run as finetune in the real-finetune tests: this build's
/// `morphadapt` once it has `finetune`, else the one named by
/// MORPHADAPT_TEST_FINETUNE_BIN (another build's binary, to check the sweep
/// against it); `None`, printing why, when neither has it.
pub fn real_finetune(test: &str) -> Option<PathBuf> {
    let has = |p: &Path| {
        Command::new(p)
            .args(["finetune", "--help"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let own = PathBuf::from(env!("CARGO_BIN_EXE_morphadapt"));
    if has(&own) {
        return Some(own);
    }
    if let Some(other) = std::env::var_os("MORPHADAPT_TEST_FINETUNE_BIN") {
        let other = PathBuf::from(other);
        if has(&other) {
            return Some(other);
        }
        skip(
            test,
            &format!(
                "MORPHADAPT_TEST_FINETUNE_BIN={} has no working `finetune`",
                other.display()
            ),
        );
        return None;
    }
    skip(
        test,
        "`morphadapt finetune --help` fails in this build (finetune not merged yet)",
    );
    None
}

/// Two PPO iterations' worth of finetune config: 2 envs × 32 steps.
pub const TINY_FINETUNE_CONFIG: &str = "seed = 4\n[env]\ntask = \"flat\"\n[ppo]\nnum_envs = 2\ntimesteps = 32\ntotal_env_steps = 256\nepochs = 2\nminibatch = 32\nlr = 1e-3\nupdate_obs_norm = false\n[run]\ncheckpoint_every = 1\n";

/// Says on the terminal that `test` is skipped and why (written to the
/// stderr descriptor, which the test harness does not capture).
pub fn skip(test: &str, why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "SKIPPED {test}: {why}");
}

/// Waits until `f` holds, panicking after `limit`.
pub fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        if t0.elapsed() > limit {
            panic!("timed out after {limit:?} waiting for {what}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every run's result.json of a sweep directory, by run id.
pub fn results(dir: &Path) -> std::collections::BTreeMap<String, serde_json::Value> {
    let mut out = std::collections::BTreeMap::new();
    for e in std::fs::read_dir(dir.join("runs")).unwrap() {
        let p = e.unwrap().path();
        let r = p.join("result.json");
        if r.exists() {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&r).unwrap()).unwrap();
            out.insert(p.file_name().unwrap().to_string_lossy().into_owned(), v);
        }
    }
    out
}

pub fn status_json(dir: &Path) -> serde_json::Value {
    let o = run_ok(bin().args(["sweep", "status", "--json"]).arg(dir));
    serde_json::from_slice(&o.stdout).expect("status --json prints JSON")
}
