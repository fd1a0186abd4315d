//! One run of a plan (`sweep task DIR --index I`): runs `morphadapt finetune`
//! into `DIR/runs/<id>/` (with `--resume` when an interrupted attempt left
//! its config.toml and a checkpoint there), passes
//! SIGTERM/SIGINT on to it, and when it completes writes `result.json`, the
//! one file a report reads. A run with `result.json` is done and is skipped.
//!
//! The program that runs finetune is this executable, or the one named by
//! `MORPHADAPT_SWEEP_FINETUNE` (called with the same arguments, `finetune`
//! first): the tests put a stand-in there that writes finetune's files.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::layout::SweepDir;
use super::lock;
use super::plan::{Plan, PlanRun};
use super::signals;
use crate::util::atomic::write_atomic;

pub const FINETUNE_ENV: &str = "MORPHADAPT_SWEEP_FINETUNE";

/// `DIR/runs/<id>/result.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub index: usize,
    pub id: String,
    pub method: String,
    pub group: String,
    pub options: serde_json::Map<String, serde_json::Value>,
    pub robot: usize,
    pub robot_file: PathBuf,
    pub task: String,
    pub seed: u64,
    pub base: PathBuf,
    pub trainable_params: u64,
    pub trainable_ratio: f64,
    pub final_return_mean: f64,
    pub final_return_std: f64,
    pub episodes: usize,
    pub deterministic: bool,
    pub env_steps: u64,
    /// [env_steps, mean_return] per PPO iteration that finished an episode.
    pub curve: Vec<(u64, f64)>,
    /// eval.json's `device` (absent in runs from before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<String>,
}

impl RunResult {
    pub fn load(path: &Path) -> Result<RunResult> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a run result", path.display()))
    }
}

/// finetune's flags for the plan's `options` object: `--snake-case` names,
/// lists comma-joined, `true` as a bare flag, `false` left out; a
/// `prefix_init` directory is relative to the sweep directory;
/// `"pretrained"` is left to `finetune_args`, which knows the run's base.
pub fn option_flags(
    options: &serde_json::Map<String, serde_json::Value>,
    dir: &Path,
) -> Result<Vec<String>> {
    use serde_json::Value;
    let scalar = |k: &str, v: &Value| -> Result<String> {
        Ok(match v {
            Value::String(s) => s.clone(),
            Value::Number(n) => n.to_string(),
            Value::Bool(b) => b.to_string(),
            _ => bail!("option `{k}`: {v} is not a number, string or boolean"),
        })
    };
    let method = options
        .get("method")
        .and_then(Value::as_str)
        .context("the run's options have no `method`")?;
    let mut out = vec!["--method".to_string(), method.to_string()];
    for (k, v) in options {
        if k == "method" {
            continue;
        }
        let flag = format!("--{}", k.replace('_', "-"));
        match v {
            Value::Null | Value::Bool(false) => {}
            Value::Bool(true) => out.push(flag),
            Value::Array(items) => {
                let parts: Vec<String> =
                    items.iter().map(|x| scalar(k, x)).collect::<Result<_>>()?;
                out.push(flag);
                out.push(parts.join(","));
            }
            Value::String(s) if k == "prefix_init" && s == "pretrained" => {}
            Value::String(s) if k == "prefix_init" && s != "zero" && s != "normal" => {
                out.push(flag);
                out.push(dir.join(s).to_string_lossy().into_owned());
            }
            _ => {
                out.push(flag);
                out.push(scalar(k, v)?);
            }
        }
    }
    Ok(out)
}

/// The arguments after the program name: `finetune ...`.
pub fn finetune_args(plan: &Plan, run: &PlanRun, resume: bool) -> Result<Vec<String>> {
    let s = |p: &Path| plan.resolve(p).to_string_lossy().into_owned();
    let mut a = vec![
        "finetune".to_string(),
        "--base".into(),
        s(&run.base),
        "--robot".into(),
        s(&run.robot_file),
        "--task".into(),
        run.task.clone(),
    ];
    if let Some(c) = &run.config {
        a.push("--config".into());
        a.push(s(c));
    }
    a.extend(option_flags(&run.options, &plan.dir.root)?);
    if run.options.get("prefix_init").and_then(|v| v.as_str()) == Some("pretrained") {
        let d = run.prefix_init_dir.as_ref().with_context(|| {
            format!(
                "run {}: prefix_init is \"pretrained\" but the plan names no prefix directory",
                run.id
            )
        })?;
        a.push("--prefix-init".into());
        a.push(s(d));
    }
    a.push("--out".into());
    a.push(plan.dir.run(&run.id).to_string_lossy().into_owned());
    a.push("--steps".into());
    a.push(run.steps.to_string());
    a.push("--seed".into());
    a.push(run.seed.to_string());
    a.push("--eval-episodes".into());
    a.push(run.eval_episodes.to_string());
    if run.deterministic {
        a.push("--eval-deterministic".into());
    }
    if let Some(k) = run.checkpoint_every {
        a.push("--checkpoint-every".into());
        a.push(k.to_string());
    }
    if resume {
        a.push("--resume".into());
    }
    Ok(a)
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: invalid JSON", path.display()))
}

fn field<'a>(v: &'a serde_json::Value, key: &str, path: &Path) -> Result<&'a serde_json::Value> {
    v.get(key)
        .with_context(|| format!("{}: no `{key}`", path.display()))
}

fn num_f64(v: &serde_json::Value, key: &str, path: &Path) -> Result<f64> {
    field(v, key, path)?
        .as_f64()
        .with_context(|| format!("{}: `{key}` is not a number", path.display()))
}

fn num_u64(v: &serde_json::Value, key: &str, path: &Path) -> Result<u64> {
    field(v, key, path)?
        .as_u64()
        .with_context(|| format!("{}: `{key}` is not a whole number", path.display()))
}

/// result.json's contents from a complete finetune run directory.
pub fn collect_result(dir: &SweepDir, run: &PlanRun) -> Result<RunResult> {
    let rd = dir.run(&run.id);
    let peft_path = rd.join("peft.json");
    let peft = read_json(&peft_path)?;
    let eval_path = rd.join("eval.json");
    let eval = read_json(&eval_path)?;
    let metrics_path = rd.join("metrics.jsonl");
    let mut curve = Vec::new();
    if metrics_path.exists() {
        let text = std::fs::read_to_string(&metrics_path)
            .with_context(|| format!("reading {}", metrics_path.display()))?;
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let at = || format!("{} line {}", metrics_path.display(), i + 1);
            let row: serde_json::Value = serde_json::from_str(line).with_context(at)?;
            let steps = row
                .get("env_steps")
                .and_then(|v| v.as_u64())
                .with_context(|| format!("{}: no whole-number `env_steps`", at()))?;
            if let Some(ret) = row.get("mean_return").and_then(|v| v.as_f64()) {
                curve.push((steps, ret));
            }
        }
    } else if num_u64(&peft, "trainable_params", &peft_path)? > 0 {
        bail!(
            "{}: missing (the run trains parameters)",
            metrics_path.display()
        );
    }
    Ok(RunResult {
        index: run.index,
        id: run.id.clone(),
        method: run.method.clone(),
        group: run.group.clone(),
        options: run.options.clone(),
        robot: run.robot,
        robot_file: run.robot_file.clone(),
        task: run.task.clone(),
        seed: run.seed,
        base: run.base.clone(),
        trainable_params: num_u64(&peft, "trainable_params", &peft_path)?,
        trainable_ratio: num_f64(&peft, "trainable_ratio", &peft_path)?,
        final_return_mean: num_f64(&eval, "return_mean", &eval_path)?,
        final_return_std: num_f64(&eval, "return_std", &eval_path)?,
        episodes: num_u64(&eval, "episodes", &eval_path)? as usize,
        deterministic: eval
            .get("deterministic")
            .and_then(|v| v.as_bool())
            .unwrap_or(run.deterministic),
        env_steps: eval.get("env_steps").and_then(|v| v.as_u64()).unwrap_or(0),
        curve,
        device: eval
            .get("device")
            .and_then(|v| v.as_str())
            .map(str::to_string),
    })
}

fn write_result(dir: &SweepDir, run: &PlanRun) -> Result<RunResult> {
    let r = collect_result(dir, run)?;
    let mut text = serde_json::to_string_pretty(&r)?;
    text.push('\n');
    write_atomic(&dir.result(&run.id), text.as_bytes())?;
    Ok(r)
}

fn record_error(dir: &SweepDir, run: &PlanRun, line: &str) {
    let text = format!("{}\n", line.trim());
    if let Err(e) = write_atomic(&dir.error(&run.id), text.as_bytes()) {
        eprintln!("error: recording the failure of run {}: {e:#}", run.id);
    }
}

/// Copies the child's stderr to ours and keeps its last non-empty line
/// (a carriage return ends a line too: progress bars).
fn tee_stderr(
    child_err: std::process::ChildStderr,
    last: Arc<Mutex<String>>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut r = BufReader::new(child_err);
        let mut buf = Vec::new();
        let mut err = std::io::stderr();
        loop {
            buf.clear();
            match r.read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(_) => {
                    err.write_all(&buf).ok();
                    let text = String::from_utf8_lossy(&buf);
                    if let Some(l) = text.split('\r').map(str::trim).rfind(|l| !l.is_empty()) {
                        *last.lock().unwrap() = l.to_string();
                    }
                }
            }
        }
        err.flush().ok();
    })
}

/// Whether finetune can `--resume` the run in `run_dir`: it wrote its
/// `config.toml` and at least one checkpoint (`checkpoints/`, temporary
/// `.`-files aside).
pub fn resumable(run_dir: &Path) -> bool {
    run_dir.join("config.toml").is_file()
        && std::fs::read_dir(run_dir.join("checkpoints")).is_ok_and(|d| {
            d.filter_map(|e| e.ok()).any(|e| {
                !e.file_name().to_string_lossy().starts_with('.')
                    && e.file_type().is_ok_and(|t| t.is_file())
            })
        })
}

/// An attempt that stopped before its first checkpoint cannot be resumed,
/// and finetune refuses a new run into a non-empty directory: its files move
/// to `runs/<id>.attempt-<k>/` (kept, not deleted).
fn set_aside_unresumable(run_dir: &Path) -> Result<()> {
    let Ok(mut entries) = std::fs::read_dir(run_dir) else {
        return Ok(());
    };
    if entries.next().is_none() {
        return Ok(());
    }
    let name = run_dir
        .file_name()
        .context("a run directory has a name")?
        .to_string_lossy()
        .into_owned();
    let aside = (1..)
        .map(|k| run_dir.with_file_name(format!("{name}.attempt-{k}")))
        .find(|p| !p.exists())
        .expect("a free name");
    std::fs::rename(run_dir, &aside)
        .with_context(|| format!("moving {} to {}", run_dir.display(), aside.display()))?;
    eprintln!(
        "sweep task: {} held an attempt that cannot resume (no config.toml or no checkpoint): moved to {}",
        run_dir.display(),
        aside.display()
    );
    Ok(())
}

/// Runs run `index` of the plan in `root`; the exit code to end with: 0 when
/// the run is complete, finetune's code otherwise (143 after SIGTERM).
pub fn run_task(root: &Path, index: usize, threads: Option<usize>) -> Result<i32> {
    if threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    let plan = Plan::load(root)?;
    let run = plan.run(index)?.clone();
    let dir = &plan.dir;
    if dir.result(&run.id).exists() {
        eprintln!("sweep task: run {} ({index}) is done", run.id);
        return Ok(0);
    }
    let lock_path = dir.lock(&run.id);
    let Some(_lock) = lock::try_lock(&lock_path)? else {
        bail!(
            "run {} ({index}) is running in another process (it holds {})",
            run.id,
            lock_path.display()
        );
    };
    let run_dir = dir.run(&run.id);
    if !run_dir.join("eval.json").exists() {
        signals::install();
        let resume = resumable(&run_dir);
        if !resume {
            // with its error.txt, if any
            set_aside_unresumable(&run_dir)?;
        }
        // a new attempt: the last one's error no longer describes the run
        std::fs::remove_file(dir.error(&run.id)).ok();
        let args = finetune_args(&plan, &run, resume)?;
        let program = match std::env::var_os(FINETUNE_ENV) {
            Some(p) if !p.is_empty() => PathBuf::from(p),
            _ => std::env::current_exe().context("locating the morphadapt executable")?,
        };
        eprintln!(
            "sweep task: run {} ({index}){}",
            run.id,
            if resume { ": resuming" } else { "" }
        );
        let mut cmd = Command::new(&program);
        cmd.args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::inherit())
            .stderr(Stdio::piped());
        if let Some(t) = threads {
            // rayon (physics, cpu backend) and matrixmultiply's GEMM threads
            cmd.env("RAYON_NUM_THREADS", t.to_string())
                .env("MATMUL_NUM_THREADS", t.to_string());
        }
        signals::supervise(&mut cmd);
        // a signal that came before the spawn is passed on right after it
        let mut child = cmd
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        let last = Arc::new(Mutex::new(String::new()));
        let tee = tee_stderr(child.stderr.take().expect("piped"), last.clone());
        let mut forwarded = None;
        let status = loop {
            if let Some(sig) = signals::received() {
                if forwarded != Some(sig) {
                    signals::send(child.id(), sig);
                    forwarded = Some(sig);
                }
            }
            if let Some(st) = child.try_wait().context("waiting for finetune")? {
                break st;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        tee.join().ok();
        let code = signals::exit_code(status);
        if code != 0 {
            if forwarded.is_some() {
                // interrupted, not failed: the next attempt resumes
                eprintln!(
                    "sweep task: run {} interrupted (finetune exited {code})",
                    run.id
                );
                return Ok(code);
            }
            let line = last.lock().unwrap().clone();
            let line = if line.is_empty() {
                format!("finetune exited with code {code} and printed nothing on stderr")
            } else {
                line
            };
            record_error(dir, &run, &line);
            eprintln!("error: run {} failed: {line}", run.id);
            return Ok(code);
        }
        if !run_dir.join("eval.json").exists() {
            let line = format!(
                "finetune exited 0 but {} does not exist",
                run_dir.join("eval.json").display()
            );
            record_error(dir, &run, &line);
            bail!("run {}: {line}", run.id);
        }
    }
    match write_result(dir, &run) {
        Ok(r) => {
            eprintln!(
                "sweep task: run {} done: return {:.2} ± {:.2} over {} episodes",
                run.id, r.final_return_mean, r.final_return_std, r.episodes
            );
            Ok(0)
        }
        Err(e) => {
            record_error(dir, &run, &format!("{e:#}"));
            Err(e.context(format!("run {}: collecting its result", run.id)))
        }
    }
}
