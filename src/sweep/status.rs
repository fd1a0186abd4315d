//! Where each run of a sweep stands (`sweep status DIR [--json]`):
//! - done: `runs/<id>/result.json` exists;
//! - failed: `runs/<id>/error.txt` exists (the last attempt failed);
//! - running: a live `sweep task` holds `runs/<id>.lock`, or the recorded
//!   Slurm job lists that array task as running;
//! - pending: none of these. Among them, `interrupted` counts those whose run
//!   directory already holds files (they resume from their checkpoints).
//!
//! With a recorded Slurm job id, squeue (or sacct, once the job has left the
//! queue) is asked too; when those commands fail that is said and the local
//! view is still printed.

use anyhow::Result;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

use super::layout::SweepDir;
use super::lock;
use super::plan::{Plan, PlanRun};

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RunState {
    Done,
    /// The recorded error line.
    Failed(String),
    Running,
    /// `true` when the run directory holds files already.
    Pending(bool),
}

/// The run's state from its files and lock.
pub fn run_state(dir: &SweepDir, run: &PlanRun) -> RunState {
    if dir.result(&run.id).exists() {
        return RunState::Done;
    }
    if lock::is_held(&dir.lock(&run.id)) {
        return RunState::Running;
    }
    if let Ok(text) = std::fs::read_to_string(dir.error(&run.id)) {
        return RunState::Failed(text.trim().to_string());
    }
    let started = std::fs::read_dir(dir.run(&run.id)).is_ok_and(|mut d| d.next().is_some());
    RunState::Pending(started)
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FailedRun {
    pub index: usize,
    pub id: String,
    pub error: String,
}

/// What squeue / sacct said about the recorded job.
#[derive(Clone, Debug, Serialize, PartialEq, Default)]
pub struct SlurmView {
    pub job_id: String,
    /// Array task count per Slurm state (RUNNING, PENDING, ...), from
    /// squeue; absent when squeue failed.
    pub squeue: Option<BTreeMap<String, usize>>,
    pub squeue_error: Option<String>,
    /// From sacct, asked when squeue no longer lists the job.
    pub sacct: Option<BTreeMap<String, usize>>,
    pub sacct_error: Option<String>,
    /// Array indices squeue lists as RUNNING.
    #[serde(skip)]
    pub running: BTreeSet<usize>,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Status {
    pub total: usize,
    pub done: usize,
    pub running: usize,
    pub failed: usize,
    pub pending: usize,
    /// Pending runs that have files already (they will resume).
    pub interrupted: usize,
    pub failed_runs: Vec<FailedRun>,
    pub slurm: Option<SlurmView>,
}

fn first_line(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes)
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or("")
        .to_string()
}

/// Runs `program args`, its stdout or a one-line reason it failed.
fn run_command(program: &str, args: &[&str]) -> std::result::Result<String, String> {
    match Command::new(program).args(args).output() {
        Err(e) => Err(format!("{program}: {e}")),
        Ok(o) if !o.status.success() => {
            let why = first_line(&o.stderr);
            Err(format!("{program} exited {}: {why}", o.status))
        }
        Ok(o) => Ok(String::from_utf8_lossy(&o.stdout).into_owned()),
    }
}

/// Reads `<index>|<STATE>` lines.
fn count_states(text: &str, running: &mut BTreeSet<usize>) -> BTreeMap<String, usize> {
    let mut counts = BTreeMap::new();
    for line in text.lines() {
        let Some((idx, state)) = line.trim().split_once('|') else {
            continue;
        };
        // sacct says "CANCELLED by 0"
        let state = state.split_whitespace().next().unwrap_or("").to_string();
        if state.is_empty() {
            continue;
        }
        if state == "RUNNING" {
            if let Ok(i) = idx.trim().parse() {
                running.insert(i);
            }
        }
        *counts.entry(state).or_insert(0) += 1;
    }
    counts
}

/// squeue (and, when the job has left the queue, sacct) on `job_id`.
pub fn slurm_view(job_id: &str) -> SlurmView {
    let mut v = SlurmView {
        job_id: job_id.to_string(),
        ..Default::default()
    };
    // -r: one line per array task; %K: the array index
    match run_command("squeue", &["-h", "-r", "-j", job_id, "-o", "%K|%T"]) {
        Ok(text) => {
            let counts = count_states(&text, &mut v.running);
            let empty = counts.is_empty();
            v.squeue = Some(counts);
            if !empty {
                return v;
            }
        }
        // squeue refuses an id it no longer knows: fall through to sacct
        Err(e) => v.squeue_error = Some(e),
    }
    match run_command(
        "sacct",
        &["-n", "-X", "-P", "-j", job_id, "-o", "JobID,State"],
    ) {
        Ok(text) => {
            // JobID is 42_3: keep the array index
            let text: String = text
                .lines()
                .map(|l| match l.split_once('_') {
                    Some((_, rest)) => format!("{rest}\n"),
                    None => format!("{l}\n"),
                })
                .collect();
            let mut ignored = BTreeSet::new();
            v.sacct = Some(count_states(&text, &mut ignored));
        }
        Err(e) => v.sacct_error = Some(e),
    }
    v
}

pub fn status(root: &Path) -> Result<Status> {
    let plan = Plan::load(root)?;
    let slurm = std::fs::read_to_string(plan.dir.job_id())
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .map(|id| slurm_view(&id));
    let mut s = Status {
        total: plan.runs.len(),
        done: 0,
        running: 0,
        failed: 0,
        pending: 0,
        interrupted: 0,
        failed_runs: Vec::new(),
        slurm: None,
    };
    for r in &plan.runs {
        let mut state = run_state(&plan.dir, r);
        let slurm_running = slurm.as_ref().is_some_and(|v| v.running.contains(&r.index));
        if slurm_running && !matches!(state, RunState::Done) {
            state = RunState::Running;
        }
        match state {
            RunState::Done => s.done += 1,
            RunState::Running => s.running += 1,
            RunState::Failed(error) => {
                s.failed += 1;
                s.failed_runs.push(FailedRun {
                    index: r.index,
                    id: r.id.clone(),
                    error,
                });
            }
            RunState::Pending(started) => {
                s.pending += 1;
                s.interrupted += started as usize;
            }
        }
    }
    s.slurm = slurm;
    Ok(s)
}

/// The text `sweep status` prints without `--json`.
pub fn format_status(s: &Status) -> String {
    let mut out = format!(
        "{} runs: {} done, {} running, {} failed, {} pending ({} of them interrupted, will resume)\n",
        s.total, s.done, s.running, s.failed, s.pending, s.interrupted
    );
    for f in &s.failed_runs {
        out.push_str(&format!("failed {} ({}): {}\n", f.id, f.index, f.error));
    }
    if let Some(v) = &s.slurm {
        let fmt = |m: &BTreeMap<String, usize>| {
            m.iter()
                .map(|(k, n)| format!("{n} {k}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        match (&v.squeue, &v.squeue_error) {
            (Some(m), _) if !m.is_empty() => {
                out.push_str(&format!("slurm job {}: {} (squeue)\n", v.job_id, fmt(m)))
            }
            (Some(_), _) => out.push_str(&format!("slurm job {}: not in the queue\n", v.job_id)),
            (None, Some(e)) => out.push_str(&format!(
                "slurm job {}: squeue failed ({e}); the counts above are from the files only\n",
                v.job_id
            )),
            _ => {}
        }
        match (&v.sacct, &v.sacct_error) {
            (Some(m), _) if !m.is_empty() => {
                out.push_str(&format!("slurm job {}: {} (sacct)\n", v.job_id, fmt(m)))
            }
            (None, Some(e)) => {
                out.push_str(&format!("slurm job {}: sacct failed ({e})\n", v.job_id))
            }
            _ => {}
        }
    }
    out
}
