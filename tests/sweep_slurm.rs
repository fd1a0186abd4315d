//! `sweep slurm`: the sbatch script's directives and task line, and the
//! script itself run by bash as Slurm would (no Slurm needed): it runs the
//! array task's run, passes SIGTERM on to morphadapt (the run stops with its
//! checkpoint, exit 143, no error recorded), and after USR1 (the time limit's
//! warning) stops the run and requeues itself.

mod sweep_common;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;
use sweep_common::*;

/// A planned sweep of 4 stand-in runs (2 robots × 2 seeds) in root/sw.
fn setup(name: &str) -> PathBuf {
    let root = scratch(name);
    fake_robots(&root.join("robots"), &["a.xml", "b.xml"]);
    std::fs::write(root.join("b0"), "x").unwrap();
    std::fs::write(root.join("b1"), "x").unwrap();
    std::fs::write(
        root.join("s.toml"),
        "name = \"my study\"\ntask = \"flat\"\nbases = [\"b0\", \"b1\"]\nrobots = [\"robots\"]\nseeds = 2\nsteps = 400\n[[method]]\nname = \"Lora\"\nmethod = \"lora\"\nrank = 4\n",
    )
    .unwrap();
    run_ok(
        bin()
            .args(["sweep", "plan", "--no-estimate"])
            .arg(root.join("s.toml"))
            .arg("--out")
            .arg(root.join("sw")),
    );
    root
}

fn write_sbatch(root: &Path, extra: &[&str]) -> String {
    let o = run_ok(
        bin()
            .args(["sweep", "slurm"])
            .arg(root.join("sw"))
            .args(extra),
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("sweep.sbatch"));
    std::fs::read_to_string(root.join("sw/slurm/sweep.sbatch")).unwrap()
}

#[test]
fn the_script_has_the_array_and_the_task_line() {
    let root = setup("sbatch");
    let s = write_sbatch(
        &root,
        &[
            "--partition",
            "cpu",
            "--time",
            "02:30:00",
            "--cpus-per-task",
            "3",
            "--gpus",
            "1",
            "--max-parallel",
            "2",
        ],
    );
    let abs = root.join("sw").canonicalize().unwrap();
    for line in [
        "#!/bin/bash",
        "#SBATCH --job-name=my_study",
        "#SBATCH --array=0-3%2",
        "#SBATCH --cpus-per-task=3",
        "#SBATCH --gpus=1",
        "#SBATCH --partition=cpu",
        "#SBATCH --time=02:30:00",
        "#SBATCH --requeue",
        "#SBATCH --signal=B:USR1@60",
        "#SBATCH --open-mode=append",
        &format!("#SBATCH --output={}/slurm/logs/%A_%a.log", abs.display()),
    ] {
        assert!(s.lines().any(|l| l == line), "no line {line:?} in\n{s}");
    }
    let exe = Path::new(env!("CARGO_BIN_EXE_morphadapt"))
        .canonicalize()
        .unwrap();
    let task = format!(
        "'{}' sweep task '{}' --index \"$SLURM_ARRAY_TASK_ID\" --threads \"${{SLURM_CPUS_PER_TASK:-1}}\" &",
        exe.display(),
        abs.display()
    );
    assert!(
        s.lines().any(|l| l == task),
        "no task line {task:?} in\n{s}"
    );
    assert!(
        s.contains("trap 'forward TERM' TERM") && s.contains("scontrol requeue \"$SLURM_JOB_ID\"")
    );
    assert!(
        root.join("sw/slurm/logs").is_dir(),
        "sbatch needs the log directory to exist"
    );
    let syntax = Command::new("bash")
        .arg("-n")
        .arg(root.join("sw/slurm/sweep.sbatch"))
        .status()
        .unwrap();
    assert!(syntax.success());

    // defaults: no %K, no partition/time/gpus lines, one CPU
    let s = write_sbatch(&root, &[]);
    assert!(s.lines().any(|l| l == "#SBATCH --array=0-3"), "{s}");
    assert!(s.lines().any(|l| l == "#SBATCH --cpus-per-task=1"), "{s}");
    assert!(
        !s.contains("--partition") && !s.contains("--time=") && !s.contains("--gpus"),
        "{s}"
    );
}

#[test]
fn bad_options_are_refused() {
    let root = setup("sbatch-bad");
    for args in [
        vec!["--time", "two hours"],
        vec!["--max-parallel", "0"],
        vec!["--cpus-per-task", "0"],
    ] {
        let o = bin()
            .args(["sweep", "slurm"])
            .arg(root.join("sw"))
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        assert!(String::from_utf8_lossy(&o.stderr).starts_with("error: "));
    }
    let o = bin()
        .args(["sweep", "slurm"])
        .arg(root.join("nope"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("plan.jsonl"));
}

/// bash running the sbatch script for array task `index`, as slurmstepd
/// would (fake `scontrol` on PATH records its arguments).
fn run_script(root: &Path, index: usize, iter_sleep: &str) -> std::process::Child {
    let fake = root.join("fakebin");
    std::fs::create_dir_all(&fake).unwrap();
    let sc = fake.join("scontrol");
    std::fs::write(
        &sc,
        format!(
            "#!/bin/sh\necho \"$*\" >> '{}'\n",
            root.join("scontrol.log").display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&sc, std::fs::Permissions::from_mode(0o755)).unwrap();
    Command::new("bash")
        .arg(root.join("sw/slurm/sweep.sbatch"))
        .env(
            "PATH",
            format!("{}:{}", fake.display(), std::env::var("PATH").unwrap()),
        )
        .env("SLURM_ARRAY_TASK_ID", index.to_string())
        .env("SLURM_CPUS_PER_TASK", "2")
        .env("SLURM_JOB_ID", format!("9{index}"))
        .env("MORPHADAPT_SWEEP_FINETUNE", standin())
        .env("STANDIN_ITER_SLEEP", iter_sleep)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn metrics_rows(root: &Path, index: usize) -> usize {
    let plan = morphadapt::sweep::plan::Plan::load(&root.join("sw")).unwrap();
    std::fs::read_to_string(plan.dir.run(&plan.runs[index].id).join("metrics.jsonl"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

fn run_dir(root: &Path, index: usize) -> PathBuf {
    let plan = morphadapt::sweep::plan::Plan::load(&root.join("sw")).unwrap();
    plan.dir.run(&plan.runs[index].id)
}

#[test]
fn the_script_runs_its_task_and_forwards_sigterm() {
    let root = setup("script");
    write_sbatch(&root, &[]);
    // a plain run of task 1
    let st = run_script(&root, 1, "0").wait().unwrap();
    assert!(st.success());
    assert!(run_dir(&root, 1).join("result.json").is_file());
    let argv = std::fs::read_to_string(run_dir(&root, 1).join("argv.log")).unwrap();
    assert!(
        argv.contains("threads=2"),
        "SLURM_CPUS_PER_TASK becomes the threads: {argv}"
    );

    // SIGTERM to the batch shell (scancel --signal=TERM --batch)
    let mut child = run_script(&root, 0, "0.5");
    wait_for("a first metrics row", Duration::from_secs(30), || {
        metrics_rows(&root, 0) >= 1
    });
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let st = child.wait().unwrap();
    assert_eq!(st.code(), Some(143), "the run's 143 is the job's exit code");
    let rd = run_dir(&root, 0);
    assert!(!rd.join("eval.json").exists() && !rd.join("error.txt").exists());
    assert!(
        !root.join("scontrol.log").exists(),
        "no requeue on a plain SIGTERM"
    );
    // the requeued task resumes
    assert!(run_script(&root, 0, "0").wait().unwrap().success());
    let argv = std::fs::read_to_string(rd.join("argv.log")).unwrap();
    assert_eq!(argv.lines().count(), 2, "{argv}");
    assert!(
        argv.lines().nth(1).unwrap().starts_with("resume=true"),
        "{argv}"
    );
    assert!(rd.join("result.json").is_file());
}

#[test]
fn usr1_stops_the_run_and_requeues_the_task() {
    let root = setup("script-usr1");
    write_sbatch(&root, &[]);
    let mut child = run_script(&root, 2, "0.5");
    wait_for("a first metrics row", Duration::from_secs(30), || {
        metrics_rows(&root, 2) >= 1
    });
    unsafe { libc::kill(child.id() as i32, libc::SIGUSR1) };
    let st = child.wait().unwrap();
    assert_eq!(st.code(), Some(143));
    let log = std::fs::read_to_string(root.join("scontrol.log")).unwrap();
    assert_eq!(log.trim(), "requeue 92");
    assert!(!run_dir(&root, 2).join("error.txt").exists());
}
