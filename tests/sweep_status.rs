//! `sweep status` on a synthetic sweep directory: done (result.json),
//! failed (error.txt, with its line), running (a held lock, or an array task
//! squeue lists as running), pending (with `interrupted` for runs that hold
//! files already); a Slurm job whose squeue/sacct fail is reported and the
//! counts still come.

mod sweep_common;
use morphadapt::sweep::lock;
use morphadapt::sweep::plan::{write_plan, Plan};
use morphadapt::sweep::spec::Spec;
use morphadapt::sweep::status::{run_state, status, RunState};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use sweep_common::*;

/// A planned sweep of 6 runs (3 robots × 2 seeds) in root/sw.
fn setup(name: &str) -> (PathBuf, Plan) {
    let root = scratch(name);
    fake_robots(&root.join("robots"), &["a.xml", "b.xml", "c.xml"]);
    std::fs::write(root.join("b0"), "x").unwrap();
    std::fs::write(root.join("b1"), "x").unwrap();
    std::fs::write(
        root.join("s.toml"),
        "name = \"st\"\ntask = \"flat\"\nbases = [\"b0\", \"b1\"]\nrobots = [\"robots\"]\nseeds = 2\nsteps = 10\n[[method]]\nname = \"E2E\"\nmethod = \"e2e\"\n",
    )
    .unwrap();
    let spec = Spec::load(&root.join("s.toml")).unwrap();
    let plan = write_plan(&spec, &root.join("sw")).unwrap();
    (root, plan)
}

fn write(p: &Path, text: &str) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

/// A directory of fake `squeue`/`sacct` scripts to put first on PATH.
fn fake_bin(root: &Path, scripts: &[(&str, &str)]) -> String {
    let d = root.join("fakebin");
    std::fs::create_dir_all(&d).unwrap();
    for (name, body) in scripts {
        let p = d.join(name);
        std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    format!(
        "{}:{}",
        d.display(),
        std::env::var("PATH").unwrap_or_default()
    )
}

#[test]
fn counts_each_state_from_the_files_and_locks() {
    let (root, plan) = setup("counts");
    let d = &plan.dir;
    let ids: Vec<String> = plan.runs.iter().map(|r| r.id.clone()).collect();
    write(&d.result(&ids[0]), "{}");
    write(&d.error(&ids[1]), "error: the robot fell apart\n");
    let held = lock::try_lock(&d.lock(&ids[2]))
        .unwrap()
        .expect("free lock");
    write(&d.run(&ids[3]).join("metrics.jsonl"), "{}\n");
    // a lock file nobody holds any more (its writer died): not running.
    // Written, not locked and dropped: a process that another test forks
    // meanwhile would hold an open lock until it execs.
    write(&d.lock(&ids[4]), "pid 1 host gone\n");
    assert_eq!(run_state(d, &plan.runs[0]), RunState::Done);
    assert_eq!(
        run_state(d, &plan.runs[1]),
        RunState::Failed("error: the robot fell apart".into())
    );
    assert_eq!(run_state(d, &plan.runs[2]), RunState::Running);
    assert_eq!(run_state(d, &plan.runs[3]), RunState::Pending(true));
    assert_eq!(run_state(d, &plan.runs[4]), RunState::Pending(false));
    let s = status(&root.join("sw")).unwrap();
    assert_eq!(
        (
            s.total,
            s.done,
            s.running,
            s.failed,
            s.pending,
            s.interrupted
        ),
        (6, 1, 1, 1, 3, 1)
    );
    assert_eq!(s.failed_runs.len(), 1);
    assert_eq!(s.failed_runs[0].id, ids[1]);
    assert_eq!(s.failed_runs[0].error, "error: the robot fell apart");
    assert!(s.slurm.is_none());

    // the command, as JSON: the lock is held by this (live) process
    let j = status_json(&root.join("sw"));
    for (k, n) in [
        ("total", 6),
        ("done", 1),
        ("running", 1),
        ("failed", 1),
        ("pending", 3),
    ] {
        assert_eq!(j[k], n, "{k} in {j}");
    }
    assert_eq!(j["failed_runs"][0]["error"], "error: the robot fell apart");
    drop(held);
    let j = status_json(&root.join("sw"));
    assert_eq!(
        (j["running"].as_u64(), j["pending"].as_u64()),
        (Some(0), Some(4))
    );
    let text = run_ok(bin().args(["sweep", "status"]).arg(root.join("sw")));
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.starts_with("6 runs: 1 done, 0 running, 1 failed, 4 pending"),
        "{text}"
    );
    assert!(
        text.contains(&format!("failed {}", ids[1])) && text.contains("fell apart"),
        "{text}"
    );
}

#[test]
fn failing_slurm_commands_are_reported_and_the_counts_still_come() {
    let (root, plan) = setup("slurm-fail");
    write(&plan.dir.job_id(), "4242\n");
    write(&plan.dir.result(&plan.runs[0].id), "{}");
    let path = fake_bin(
        &root,
        &[
            (
                "squeue",
                "echo 'squeue: error: Invalid job id specified' >&2; exit 1",
            ),
            (
                "sacct",
                "echo 'sacct: error: Slurm accounting storage is disabled' >&2; exit 1",
            ),
        ],
    );
    let o = run_ok(
        bin()
            .env("PATH", &path)
            .args(["sweep", "status", "--json"])
            .arg(root.join("sw")),
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (
            j["total"].as_u64(),
            j["done"].as_u64(),
            j["pending"].as_u64()
        ),
        (Some(6), Some(1), Some(5))
    );
    assert_eq!(j["slurm"]["job_id"], "4242");
    assert!(
        j["slurm"]["squeue_error"]
            .as_str()
            .unwrap()
            .contains("Invalid job id"),
        "{j}"
    );
    assert!(
        j["slurm"]["sacct_error"]
            .as_str()
            .unwrap()
            .contains("accounting storage is disabled"),
        "{j}"
    );
    let o = run_ok(
        bin()
            .env("PATH", &path)
            .args(["sweep", "status"])
            .arg(root.join("sw")),
    );
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("squeue failed") && text.contains("sacct failed"),
        "{text}"
    );
    // no squeue at all on PATH
    let o = run_ok(
        bin()
            .env("PATH", root.join("nothing-here"))
            .args(["sweep", "status", "--json"])
            .arg(root.join("sw")),
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["done"], 1);
    assert!(
        j["slurm"]["squeue_error"]
            .as_str()
            .unwrap()
            .starts_with("squeue:"),
        "{j}"
    );
}

#[test]
fn squeue_running_tasks_count_as_running() {
    let (root, plan) = setup("slurm-ok");
    write(&plan.dir.job_id(), "77\n");
    write(&plan.dir.result(&plan.runs[0].id), "{}");
    // squeue -r -o %K|%T: one line per array task
    let path = fake_bin(
        &root,
        &[
            ("squeue", "case \"$*\" in *'-j 77'*) printf '0|RUNNING\\n2|RUNNING\\n3|PENDING\\n4|PENDING\\n' ;; *) exit 1 ;; esac"),
            ("sacct", "exit 1"),
        ],
    );
    let o = run_ok(
        bin()
            .env("PATH", &path)
            .args(["sweep", "status", "--json"])
            .arg(root.join("sw")),
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // run 0 has its result: done, whatever squeue says
    assert_eq!(
        (
            j["done"].as_u64(),
            j["running"].as_u64(),
            j["pending"].as_u64()
        ),
        (Some(1), Some(1), Some(4)),
        "{j}"
    );
    assert_eq!(j["slurm"]["squeue"]["RUNNING"], 2);
    assert_eq!(j["slurm"]["squeue"]["PENDING"], 2);
    assert!(
        j["slurm"]["sacct"].is_null(),
        "sacct only once the job left the queue: {j}"
    );
}
