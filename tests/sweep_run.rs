//! The local pool and one task, end to end. With the finetune stand-in
//! (tests/sweep_common/finetune_standin.sh, writing the contract's files):
//! results collected, finished runs skipped, failures recorded and listed,
//! the pool stopped (SIGTERM, or SIGKILL of the pool alone) and re-run giving
//! the results of an uninterrupted run. The same with the real
//! `morphadapt finetune` (tiny budgets), also with the pool, its tasks and
//! their finetunes all killed at once; these skip while finetune is missing
//! from the build (MORPHADAPT_TEST_FINETUNE_BIN may name another build's
//! binary).

mod sweep_common;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use sweep_common::*;

#[derive(Clone, PartialEq)]
enum Finetune {
    StandIn,
    /// The program that has `finetune`.
    Real(PathBuf),
}

impl Finetune {
    fn program(&self) -> PathBuf {
        match self {
            Finetune::StandIn => standin(),
            Finetune::Real(p) => p.clone(),
        }
    }
}

/// root/{robots, bases, s.toml}; 2 methods × 2 robots × 2 seeds. The real
/// finetune gets generated robots, `policy init` bases and a tiny budget.
fn setup(name: &str, ft: &Finetune) -> PathBuf {
    let root = scratch(name);
    match ft {
        Finetune::StandIn => {
            fake_robots(&root.join("robots"), &["r0.xml", "r1.xml"]);
            std::fs::write(root.join("b0.safetensors"), "x").unwrap();
            std::fs::write(root.join("b1.safetensors"), "y").unwrap();
        }
        Finetune::Real(_) => {
            generate_robots(&root.join("robots"), 2, 11);
            init_base(&root.join("b0.safetensors"), 0);
            init_base(&root.join("b1.safetensors"), 1);
        }
    }
    std::fs::write(root.join("ft.toml"), TINY_FINETUNE_CONFIG).unwrap();
    // the real finetune: 30 iterations of 2 envs × 32 steps (seconds), so
    // that a run can be stopped in the middle
    let steps = if ft == &Finetune::StandIn { 400 } else { 1920 };
    std::fs::write(
        root.join("s.toml"),
        format!(
            r#"name = "pool"
task = "flat"
bases = ["b0.safetensors", "b1.safetensors"]
robots = ["robots"]
seeds = 2
steps = {steps}
config = "ft.toml"
eval_episodes = 2
checkpoint_every = 1

[[method]]
name = "Lora"
method = "lora"
lora_targets = ["attn"]
rank = 2
alpha = 4

[[method]]
name = "Zero"
method = "zero-shot"
"#
        ),
    )
    .unwrap();
    root
}

fn plan(root: &Path, out: &str) -> PathBuf {
    let dir = root.join(out);
    run_ok(
        bin()
            .args(["sweep", "plan", "--no-estimate"])
            .arg(root.join("s.toml"))
            .arg("--out")
            .arg(&dir),
    );
    dir
}

fn pool(dir: &Path, ft: &Finetune, jobs: usize) -> Command {
    let mut c = bin();
    c.args(["sweep", "run"])
        .arg(dir)
        .args(["--jobs", &jobs.to_string()])
        .env("MORPHADAPT_SWEEP_FINETUNE", ft.program());
    c
}

fn spawn_pool(dir: &Path, ft: &Finetune, iter_sleep: &str) -> Child {
    pool(dir, ft, 2)
        .env("STANDIN_ITER_SLEEP", iter_sleep)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn any_metrics(dir: &Path) -> bool {
    std::fs::read_dir(dir.join("runs")).unwrap().any(|e| {
        let p = e.unwrap().path().join("metrics.jsonl");
        std::fs::read_to_string(p).is_ok_and(|t| t.lines().count() >= 1)
    })
}

fn no_lock_held(dir: &Path) -> bool {
    std::fs::read_dir(dir.join("runs")).unwrap().all(|e| {
        let p = e.unwrap().path();
        !p.extension().is_some_and(|x| x == "lock") || !morphadapt::sweep::lock::is_held(&p)
    })
}

/// Runs the runs are compared on: everything in result.json.
fn assert_same_results(a: &Path, b: &Path) {
    let (ra, rb) = (results(a), results(b));
    assert_eq!(ra.len(), 8);
    assert_eq!(
        ra,
        rb,
        "results differ between {} and {}",
        a.display(),
        b.display()
    );
}

#[test]
fn the_pool_runs_every_run_and_collects_results() {
    let root = setup("pool", &Finetune::StandIn);
    let dir = plan(&root, "sw");
    let o = run_ok(&mut pool(&dir, &Finetune::StandIn, 2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("all 8 runs done"), "{err}");
    let rs = results(&dir);
    assert_eq!(rs.len(), 8);
    let lora = &rs["flat-Lora-r1-s1"];
    assert_eq!(lora["method"], "Lora");
    assert_eq!(lora["group"], "Lora");
    assert_eq!(lora["robot"], 1);
    assert_eq!(lora["seed"], 1);
    assert_eq!(lora["base"], "../b1.safetensors");
    assert_eq!(lora["robot_file"], "../robots/r0.xml");
    assert_eq!(lora["trainable_params"], 1004);
    assert_eq!(lora["trainable_ratio"], 0.01004);
    assert_eq!(lora["episodes"], 2);
    assert_eq!(lora["final_return_std"], 1.5);
    // eval.json's device, carried over
    assert_eq!(lora["device"], "stand-in");
    // the stand-in's first row has a null mean_return: skipped
    let curve = lora["curve"].as_array().unwrap();
    assert_eq!(curve.len(), 3, "{curve:?}");
    assert_eq!(curve[0][0], 200);
    assert_eq!(curve[2][0], 400);
    let zero = &rs["flat-Zero-r2-s0"];
    assert_eq!(zero["trainable_params"], 0);
    assert_eq!(zero["curve"], serde_json::json!([]));
    // threads: the machine's split between 2 jobs
    let cpus = std::thread::available_parallelism().unwrap().get();
    let argv = std::fs::read_to_string(dir.join("runs/flat-Lora-r1-s0/argv.log")).unwrap();
    assert!(
        argv.contains(&format!("threads={}", (cpus / 2).max(1))),
        "{argv}"
    );
    assert!(dir.join("logs/flat-Lora-r1-s0.log").is_file());
    let s = status_json(&dir);
    assert_eq!(
        (s["done"].as_u64(), s["pending"].as_u64()),
        (Some(8), Some(0))
    );

    // a second run skips everything: finetune is not called again
    let o = run_ok(&mut pool(&dir, &Finetune::StandIn, 3));
    assert!(String::from_utf8_lossy(&o.stderr).contains("8 done, 0 to run"));
    assert_eq!(
        std::fs::read_to_string(dir.join("runs/flat-Lora-r1-s0/argv.log")).unwrap(),
        argv
    );
    // and so does a task
    let o = run_ok(
        bin()
            .env("MORPHADAPT_SWEEP_FINETUNE", standin())
            .args(["sweep", "task"])
            .arg(&dir)
            .args(["--index", "0"]),
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("is done"));
}

#[test]
fn failures_are_recorded_listed_and_retried() {
    let root = setup("fail", &Finetune::StandIn);
    let dir = plan(&root, "sw");
    let o = pool(&dir, &Finetune::StandIn, 2)
        .env("STANDIN_FAIL_ROBOT", "r1.xml")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    // robot 2 is r1.xml; its zero-shot runs fail too (the stand-in fails
    // before the method matters)
    assert!(err.contains("4 of 8 runs did not complete"), "{err}");
    assert!(
        err.contains("flat-Lora-r2-s0: error: stand-in failure for r1.xml"),
        "{err}"
    );
    let e = std::fs::read_to_string(dir.join("runs/flat-Lora-r2-s1/error.txt")).unwrap();
    assert_eq!(
        e, "error: stand-in failure for r1.xml\n",
        "the last stderr line"
    );
    let s = status_json(&dir);
    assert_eq!(
        (s["done"].as_u64(), s["failed"].as_u64()),
        (Some(4), Some(4)),
        "{s}"
    );
    assert_eq!(
        s["failed_runs"][0]["error"],
        "error: stand-in failure for r1.xml"
    );
    // one task alone: non-zero exit, the error recorded again
    let o = bin()
        .env("MORPHADAPT_SWEEP_FINETUNE", standin())
        .env("STANDIN_FAIL_ROBOT", "r1.xml")
        .args(["sweep", "task"])
        .arg(&dir)
        .args(["--index", "2"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(dir.join("runs/flat-Lora-r2-s0/error.txt").is_file());
    // fixed: the failed runs are retried and their errors go
    run_ok(&mut pool(&dir, &Finetune::StandIn, 2));
    assert_eq!(results(&dir).len(), 8);
    assert!(!dir.join("runs/flat-Lora-r2-s0/error.txt").exists());
    // the failed attempt stopped before config.toml: set aside, not resumed
    let aside = dir.join("runs/flat-Lora-r2-s0.attempt-1");
    assert_eq!(
        std::fs::read_to_string(aside.join("error.txt")).unwrap(),
        "error: stand-in failure for r1.xml\n"
    );
    let argv = std::fs::read_to_string(dir.join("runs/flat-Lora-r2-s0/argv.log")).unwrap();
    assert_eq!(argv.lines().count(), 1, "a fresh start: {argv}");
    assert!(argv.starts_with("resume=false"));
    let s = status_json(&dir);
    assert_eq!(
        (s["done"].as_u64(), s["failed"].as_u64()),
        (Some(8), Some(0))
    );
}

#[test]
fn bad_arguments_exit_1() {
    let root = setup("bad-args", &Finetune::StandIn);
    let dir = plan(&root, "sw");
    for args in [
        vec!["task", "--index", "8"],
        vec!["run", "--jobs", "0"],
        vec!["task", "--index", "0", "--threads", "0"],
    ] {
        let mut c = bin();
        c.arg("sweep").arg(args[0]).arg(&dir).args(&args[1..]);
        let o = c
            .env("MORPHADAPT_SWEEP_FINETUNE", standin())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).starts_with("error: "),
            "{args:?}"
        );
    }
    // a run already locked by another task
    let held = morphadapt::sweep::lock::try_lock(&dir.join("runs/flat-Lora-r1-s0.lock"))
        .unwrap()
        .unwrap();
    let o = bin()
        .env("MORPHADAPT_SWEEP_FINETUNE", standin())
        .args(["sweep", "task"])
        .arg(&dir)
        .args(["--index", "0"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("running in another process"));
    drop(held);
}

/// The children of every process, from /proc.
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
            continue;
        };
        // "pid (comm) state ppid ...": comm may hold spaces and parentheses
        let rest = &stat[stat.rfind(')').unwrap() + 2..];
        let ppid: u32 = rest.split(' ').nth(1).unwrap().parse().unwrap();
        if ppid == pid {
            out.push(p);
        }
    }
    out
}

/// SIGKILL to `pid` and all its descendants at once: each is stopped
/// (SIGSTOP) first, so that none sees another die (a task recording its
/// finetune's death, a finetune getting its parent's death signal).
fn kill_tree(pid: u32) -> usize {
    let mut frozen = vec![pid];
    unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
    let mut i = 0;
    while i < frozen.len() {
        for c in children_of(frozen[i]) {
            if !frozen.contains(&c) {
                unsafe { libc::kill(c as i32, libc::SIGSTOP) };
                frozen.push(c);
            }
        }
        i += 1;
    }
    for &p in &frozen {
        unsafe { libc::kill(p as i32, libc::SIGKILL) };
    }
    frozen.len()
}

/// How a running pool is stopped.
#[derive(Clone, Copy)]
enum Stop {
    /// A signal to the pool process alone.
    Pool(i32),
    /// SIGKILL to the pool, its tasks and their finetunes.
    Tree,
}

fn stop_and_rerun(ft: &Finetune, name: &str, sig: i32) {
    stop_and_rerun_with(ft, name, Stop::Pool(sig));
}

fn stop_and_rerun_with(ft: &Finetune, name: &str, stop: Stop) {
    let root = setup(name, ft);
    let reference = plan(&root, "ref");
    run_ok(&mut pool(&reference, ft, 2));
    let dir = plan(&root, "sw");
    let mut p = spawn_pool(&dir, ft, "0.4");
    wait_for("a first metrics row", Duration::from_secs(120), || {
        any_metrics(&dir)
    });
    match stop {
        Stop::Pool(sig) => unsafe {
            libc::kill(p.id() as i32, sig);
        },
        Stop::Tree => {
            let n = kill_tree(p.id());
            // the pool, at least one task and its finetune
            assert!(n >= 3, "killed {n} processes");
        }
    }
    let st = p.wait().unwrap();
    if let Stop::Pool(libc::SIGTERM) = stop {
        assert_eq!(st.code(), Some(143), "the pool passes the signal's code on");
    }
    // a killed pool's tasks get SIGTERM (parent death) and stop too
    wait_for("every task to stop", Duration::from_secs(60), || {
        no_lock_held(&dir)
    });
    let s = status_json(&dir);
    assert!(
        s["done"].as_u64().unwrap() < 8,
        "stopped too late to test a resume: {s}"
    );
    assert!(s["interrupted"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(
        s["failed"], 0,
        "an interrupted run is not a failed one: {s}"
    );
    let o = run_ok(&mut pool(&dir, ft, 2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("all 8 runs done"));
    assert_same_results(&reference, &dir);
    // sweep task says so in the run's log when it passes --resume
    let resumed = std::fs::read_dir(dir.join("logs"))
        .unwrap()
        .filter_map(|e| std::fs::read_to_string(e.unwrap().path()).ok())
        .filter(|t| t.contains("): resuming"))
        .count();
    assert!(resumed >= 1, "a stopped run resumes");
}

#[test]
fn sigterm_to_the_pool_then_a_rerun_gives_the_same_results() {
    stop_and_rerun(&Finetune::StandIn, "sigterm", libc::SIGTERM);
}

#[test]
fn killing_the_pool_then_a_rerun_gives_the_same_results() {
    stop_and_rerun(&Finetune::StandIn, "sigkill", libc::SIGKILL);
}

#[test]
fn real_finetune_pool_killed_and_rerun_matches() {
    let Some(program) = real_finetune("real_finetune_pool_killed_and_rerun_matches") else {
        return;
    };
    stop_and_rerun(&Finetune::Real(program), "real-kill", libc::SIGKILL);
}

#[test]
fn real_finetune_pool_and_children_killed_then_rerun_matches() {
    let Some(program) = real_finetune("real_finetune_pool_and_children_killed_then_rerun_matches")
    else {
        return;
    };
    // the finetunes leave their run locks and partial files behind
    stop_and_rerun_with(&Finetune::Real(program), "real-tree", Stop::Tree);
}

#[test]
fn a_run_held_by_another_process_is_skipped_and_listed() {
    let root = setup("held", &Finetune::StandIn);
    let dir = plan(&root, "sw");
    let held = morphadapt::sweep::lock::try_lock(&dir.join("runs/flat-Zero-r1-s0.lock"))
        .unwrap()
        .unwrap();
    let o = pool(&dir, &Finetune::StandIn, 2).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("1 of 8 runs did not complete (7 done)")
            && err.contains("flat-Zero-r1-s0: running in another process (skipped)"),
        "{err}"
    );
    assert!(!dir.join("runs/flat-Zero-r1-s0").exists(), "not touched");
    let s = status_json(&dir);
    assert_eq!(
        (s["done"].as_u64(), s["running"].as_u64()),
        (Some(7), Some(1))
    );
    drop(held);
    run_ok(&mut pool(&dir, &Finetune::StandIn, 2));
    assert_eq!(results(&dir).len(), 8);
}
