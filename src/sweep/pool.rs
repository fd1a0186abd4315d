//! The local runner (`sweep run DIR --jobs N`): N `sweep task` processes at
//! once, the machine's threads split between them, finished runs skipped.
//! Each task's output goes to `DIR/logs/<id>.log`. Stopping the pool (a
//! signal, or killing it) stops its tasks, which checkpoint; running it again
//! resumes every unfinished run.

use anyhow::{bail, Context, Result};
use std::fs::OpenOptions;
use std::io::IsTerminal;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use super::plan::{Plan, PlanRun};
use super::signals;
use super::status::{run_state, RunState};
use super::task::RunResult;

/// Threads per job: the machine's, shared evenly.
pub fn threads_per_job(jobs: usize) -> usize {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cpus / jobs.max(1)).max(1)
}

struct Running {
    run: PlanRun,
    child: Child,
}

/// What the pool ended with.
pub struct PoolOutcome {
    /// 0, or 128 + the signal that stopped the pool.
    pub code: i32,
    pub done: usize,
    pub total: usize,
}

fn spawn_task(plan: &Plan, run: &PlanRun, threads: usize) -> Result<Child> {
    let exe = std::env::current_exe().context("locating the morphadapt executable")?;
    let log_path = plan.dir.log(&run.id);
    if let Some(d) = log_path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let log = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("opening {}", log_path.display()))?;
    let mut cmd = Command::new(&exe);
    cmd.arg("sweep")
        .arg("task")
        .arg(&plan.dir.root)
        .arg("--index")
        .arg(run.index.to_string())
        .arg("--threads")
        .arg(threads.to_string())
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    signals::supervise(&mut cmd);
    cmd.spawn()
        .with_context(|| format!("starting {} sweep task", exe.display()))
}

/// Runs every unfinished run of the plan in `root`, `jobs` at a time.
pub fn run_pool(root: &Path, jobs: usize) -> Result<PoolOutcome> {
    if jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let plan = Plan::load(root)?;
    let total = plan.runs.len();
    let mut queue = Vec::new();
    let mut done = 0;
    let mut elsewhere = Vec::new();
    for r in &plan.runs {
        match run_state(&plan.dir, r) {
            RunState::Done => done += 1,
            RunState::Running => elsewhere.push(r.id.clone()),
            _ => queue.push(r.clone()),
        }
    }
    queue.reverse(); // pop() takes them in plan order
    let threads = threads_per_job(jobs);
    let tty = std::io::stderr().is_terminal();
    let bar = if tty {
        indicatif::ProgressBar::new(total as u64).with_position(done as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:30} {pos}/{len} runs done, {msg} [{elapsed_precise}, ETA {eta}]",
        )
        .expect("valid template"),
    );
    bar.reset_eta();
    let say = |s: String| {
        if tty {
            bar.println(s);
        } else {
            eprintln!("{s}");
        }
    };
    say(format!(
        "sweep run: {total} runs, {done} done, {} to run, {jobs} at a time with {threads} threads each; logs in {}",
        queue.len(),
        plan.dir.root.join("logs").display()
    ));
    signals::install();
    let mut running: Vec<Running> = Vec::new();
    let mut failed: Vec<(String, String)> = Vec::new();
    let mut forwarded = None;
    loop {
        let stop = signals::received();
        if let Some(sig) = stop {
            if forwarded != Some(sig) {
                for r in &running {
                    signals::send(r.child.id(), sig);
                }
                forwarded = Some(sig);
            }
        }
        while stop.is_none() && running.len() < jobs {
            let Some(run) = queue.pop() else { break };
            match spawn_task(&plan, &run, threads) {
                Ok(child) => running.push(Running { run, child }),
                Err(e) => failed.push((run.id.clone(), format!("{e:#}"))),
            }
        }
        if running.is_empty() {
            break;
        }
        let mut i = 0;
        while i < running.len() {
            let st = running[i]
                .child
                .try_wait()
                .context("waiting for sweep task")?;
            let Some(st) = st else {
                i += 1;
                continue;
            };
            let r = running.swap_remove(i);
            let code = signals::exit_code(st);
            match run_state(&plan.dir, &r.run) {
                RunState::Done => {
                    done += 1;
                    bar.inc(1);
                    let ret = RunResult::load(&plan.dir.result(&r.run.id))
                        .map(|x| {
                            format!(
                                "return {:.2} ± {:.2}",
                                x.final_return_mean, x.final_return_std
                            )
                        })
                        .unwrap_or_default();
                    say(format!("[{done}/{total}] {} done: {ret}", r.run.id));
                }
                _ if forwarded.is_some() => {}
                RunState::Failed(line) => {
                    say(format!("{} failed: {line}", r.run.id));
                    failed.push((r.run.id.clone(), line));
                }
                _ => {
                    let line = format!(
                        "sweep task exited {code} without a result; see {}",
                        plan.dir.log(&r.run.id).display()
                    );
                    say(format!("{} failed: {line}", r.run.id));
                    failed.push((r.run.id.clone(), line));
                }
            }
        }
        bar.set_message(format!("{} running", running.len()));
        std::thread::sleep(Duration::from_millis(100));
    }
    bar.finish_and_clear();
    if let Some(sig) = forwarded {
        eprintln!(
            "sweep run: stopped by signal {sig} with {done}/{total} runs done; run it again to resume"
        );
        return Ok(PoolOutcome {
            code: 128 + sig,
            done,
            total,
        });
    }
    let mut problems = Vec::new();
    for (id, line) in &failed {
        problems.push(format!("  {id}: {line}"));
    }
    for id in &elsewhere {
        problems.push(format!("  {id}: running in another process (skipped)"));
    }
    if !problems.is_empty() {
        bail!(
            "{} of {total} runs did not complete ({done} done):\n{}",
            failed.len() + elsewhere.len(),
            problems.join("\n")
        );
    }
    eprintln!("sweep run: all {total} runs done");
    Ok(PoolOutcome {
        code: 0,
        done,
        total,
    })
}
