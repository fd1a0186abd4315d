//! A sweep as a real Slurm job array on a one-node Slurm started by
//! scripts/slurm-up.sh: its results equal the local pool's, also after one
//! array task got SIGTERM (`scancel --signal=TERM --batch`) and was requeued,
//! and another was requeued while running (`scontrol requeue`).
//!
//! Skips (printing why) unless it runs as root with Slurm installed (or
//! MORPHADAPT_TEST_SLURM_INSTALL=1, which lets slurm-up.sh install it) and
//! slurm-up.sh brings the node up. The real-finetune variant also skips while
//! `morphadapt finetune` is missing from the build.

mod sweep_common;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;
use sweep_common::*;

/// One Slurm, so one test at a time.
static SLURM: Mutex<()> = Mutex::new(());

fn slurm_up(test: &str) -> bool {
    let root = unsafe { libc::geteuid() } == 0;
    let installed = Command::new("sh")
        .args(["-c", "command -v sbatch && command -v slurmctld"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !root {
        skip(test, "starting Slurm (scripts/slurm-up.sh) needs root");
        return false;
    }
    if !installed && std::env::var_os("MORPHADAPT_TEST_SLURM_INSTALL").is_none() {
        skip(test, "Slurm is not installed (run scripts/slurm-up.sh as root, or set MORPHADAPT_TEST_SLURM_INSTALL=1)");
        return false;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-up.sh");
    // a requeued task may start again cred_expire + 1 s later (Slurm's default: 120)
    let o = Command::new(&script).env("SLURM_CRED_EXPIRE", "5").output();
    match o {
        Ok(o) if o.status.success() => true,
        Ok(o) => {
            skip(
                test,
                &format!(
                    "scripts/slurm-up.sh failed: {}",
                    String::from_utf8_lossy(&o.stderr)
                ),
            );
            false
        }
        Err(e) => {
            skip(test, &format!("cannot run scripts/slurm-up.sh: {e}"));
            false
        }
    }
}

#[derive(Clone, PartialEq)]
enum Finetune {
    StandIn,
    /// The program that has `finetune`.
    Real(PathBuf),
}

/// 1 method × 2 robots × 2 seeds.
fn setup(name: &str, ft: &Finetune) -> PathBuf {
    let root = scratch(name);
    let steps = match ft {
        Finetune::StandIn => {
            fake_robots(&root.join("robots"), &["r0.xml", "r1.xml"]);
            std::fs::write(root.join("b0"), "x").unwrap();
            std::fs::write(root.join("b1"), "y").unwrap();
            400
        }
        Finetune::Real(_) => {
            generate_robots(&root.join("robots"), 2, 21);
            init_base(&root.join("b0"), 0);
            init_base(&root.join("b1"), 1);
            // 40 iterations of 2 envs × 32 steps: long enough to be signalled
            2560
        }
    };
    std::fs::write(root.join("ft.toml"), TINY_FINETUNE_CONFIG).unwrap();
    std::fs::write(
        root.join("s.toml"),
        format!("name = \"slurm e2e\"\ntask = \"flat\"\nbases = [\"b0\", \"b1\"]\nrobots = [\"robots\"]\nseeds = 2\nsteps = {steps}\nconfig = \"ft.toml\"\neval_episodes = 2\ncheckpoint_every = 1\n[[method]]\nname = \"Lora\"\nmethod = \"lora\"\nrank = 2\n"),
    )
    .unwrap();
    for out in ["ref", "sl"] {
        run_ok(
            bin()
                .args(["sweep", "plan", "--no-estimate"])
                .arg(root.join("s.toml"))
                .arg("--out")
                .arg(root.join(out)),
        );
    }
    root
}

fn with_finetune<'a>(c: &'a mut Command, ft: &Finetune, iter_sleep: &str) -> &'a mut Command {
    match ft {
        Finetune::StandIn => c
            .env("MORPHADAPT_SWEEP_FINETUNE", standin())
            .env("STANDIN_ITER_SLEEP", iter_sleep),
        Finetune::Real(p) => c.env("MORPHADAPT_SWEEP_FINETUNE", p),
    }
}

fn squeue_state(job: &str, task: usize) -> String {
    let o = Command::new("squeue")
        .args(["-h", "-r", "-j", job, "-o", "%K|%T"])
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{task}|")).map(str::to_string))
        .unwrap_or_default()
}

fn rows(dir: &Path, id: &str) -> usize {
    std::fs::read_to_string(dir.join("runs").join(id).join("metrics.jsonl"))
        .map_or(0, |t| t.lines().count())
}

fn array_matches_pool(ft: &Finetune, name: &str) {
    let root = setup(name, ft);
    run_ok(with_finetune(
        &mut bin()
            .args(["sweep", "run"])
            .arg(root.join("ref"))
            .args(["--jobs", "2"]),
        ft,
        "0",
    ));
    let dir = root.join("sl");
    // the submitting environment (stand-in, its pace) reaches the tasks: sbatch --export=ALL
    let o = run_ok(with_finetune(
        &mut bin()
            .args(["sweep", "slurm"])
            .arg(&dir)
            .args(["--submit", "--max-parallel", "2"]),
        ft,
        "3",
    ));
    let job = std::fs::read_to_string(dir.join("slurm/job_id"))
        .unwrap()
        .trim()
        .to_string();
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("submitted job {job}")));
    let plan = morphadapt::sweep::plan::Plan::load(&dir).unwrap();
    let (id0, id1) = (plan.runs[0].id.clone(), plan.runs[1].id.clone());

    // both running: task 0 gets SIGTERM at its batch shell, which stops the
    // run (exit 143) and is requeued after; task 1 is requeued while it runs
    // (Slurm signals it; it checkpoints)
    wait_for("tasks 0 and 1 to train", Duration::from_secs(180), || {
        rows(&dir, &id0) >= 1 && rows(&dir, &id1) >= 1
    });
    assert_eq!(
        (
            squeue_state(&job, 0).as_str(),
            squeue_state(&job, 1).as_str()
        ),
        ("RUNNING", "RUNNING")
    );
    run_ok(Command::new("scontrol").args(["requeue", &format!("{job}_1")]));
    // scancel retries for a while when slurmctld answers "try again later",
    // and may then exit ESLURM_ALREADY_DONE (229) although the signal went
    // through: the effect is checked instead
    Command::new("scancel")
        .args(["--signal=TERM", "--batch", &format!("{job}_0")])
        .status()
        .unwrap();
    wait_for("task 0 to stop", Duration::from_secs(60), || {
        squeue_state(&job, 0) != "RUNNING"
    });
    assert!(
        !dir.join("runs").join(&id0).join("eval.json").exists(),
        "stopped before the end"
    );
    assert!(
        !dir.join("runs").join(&id0).join("error.txt").exists(),
        "a signal is not a failure"
    );
    run_ok(Command::new("scontrol").args(["requeue", &format!("{job}_0")]));

    let s = status_json(&dir);
    assert_eq!(s["slurm"]["job_id"], job.as_str());
    assert!(s["slurm"]["squeue"].is_object(), "{s}");

    wait_for(
        "every array task to finish",
        Duration::from_secs(600),
        || {
            results(&dir).len() == 4
                && squeue_state(&job, 0).is_empty()
                && squeue_state(&job, 1).is_empty()
        },
    );
    assert_eq!(
        results(&root.join("ref")),
        results(&dir),
        "the job array's results equal the local pool's"
    );
    if ft == &Finetune::StandIn {
        for id in [&id0, &id1] {
            let argv = std::fs::read_to_string(dir.join("runs").join(id).join("argv.log")).unwrap();
            assert!(
                argv.lines()
                    .nth(1)
                    .is_some_and(|l| l.starts_with("resume=true")),
                "{id} resumed: {argv}"
            );
            assert!(argv.contains("threads=1"), "--cpus-per-task 1: {argv}");
        }
    }
    let logs: Vec<_> = std::fs::read_dir(dir.join("slurm/logs")).unwrap().collect();
    assert_eq!(logs.len(), 4, "one log per array task (a requeue appends)");
}

#[test]
fn slurm_array_with_signal_and_requeue_matches_the_pool() {
    let _one = SLURM.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_up("slurm_array_with_signal_and_requeue_matches_the_pool") {
        return;
    }
    array_matches_pool(&Finetune::StandIn, "slurm-standin");
}

#[test]
fn real_finetune_slurm_array_matches_the_pool() {
    let _one = SLURM.lock().unwrap_or_else(|e| e.into_inner());
    let name = "real_finetune_slurm_array_matches_the_pool";
    let Some(program) = real_finetune(name) else {
        return;
    };
    if !slurm_up(name) {
        return;
    }
    array_matches_pool(&Finetune::Real(program), "slurm-real");
}
