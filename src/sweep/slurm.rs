//! A plan as a Slurm job array (`sweep slurm DIR`): `DIR/slurm/sweep.sbatch`
//! runs `sweep task DIR --index $SLURM_ARRAY_TASK_ID` per array task, with
//! the task's CPUs as its threads. Requeueable: a task that is signalled
//! checkpoints (finetune's SIGTERM handling) and resumes when it runs again.
//! Sixty seconds before the time limit Slurm sends USR1 to the batch shell,
//! which stops the run (SIGTERM, a checkpoint) and requeues the task.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

use super::plan::Plan;
use crate::util::atomic::write_atomic;

#[derive(Clone, Debug, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    /// HH:MM:SS (or any time format sbatch takes).
    pub time: Option<String>,
    pub cpus_per_task: usize,
    pub gpus: Option<usize>,
    /// At most this many array tasks at once (`%K`).
    pub max_parallel: Option<usize>,
    pub submit: bool,
}

/// Single-quoted for bash.
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn check_time(t: &str) -> Result<()> {
    // sbatch's formats: M, M:S, H:M:S, D-H, D-H:M, D-H:M:S
    let ok = !t.is_empty()
        && t.chars()
            .all(|c| c.is_ascii_digit() || c == ':' || c == '-')
        && t.split(['-', ':']).all(|p| !p.is_empty());
    if !ok {
        bail!("--time {t:?}: want HH:MM:SS (or D-HH:MM:SS)");
    }
    Ok(())
}

/// The job name: the spec's `name` from `DIR/spec.toml`, made safe.
fn job_name(plan: &Plan) -> String {
    std::fs::read_to_string(plan.dir.spec_copy())
        .ok()
        .and_then(|t| t.parse::<toml::Table>().ok())
        .and_then(|t| t.get("name").and_then(|v| v.as_str()).map(str::to_string))
        .map(|n| super::plan::safe_name(&n))
        .unwrap_or_else(|| "sweep".to_string())
}

/// The sbatch script for `plan`; `exe` and the sweep directory are absolute.
pub fn sbatch_script(plan: &Plan, exe: &Path, root_abs: &Path, o: &SlurmOptions) -> Result<String> {
    if o.cpus_per_task == 0 {
        bail!("--cpus-per-task must be at least 1");
    }
    if let Some(t) = &o.time {
        check_time(t)?;
    }
    let n = plan.runs.len();
    let array = match o.max_parallel {
        Some(0) => bail!("--max-parallel must be at least 1"),
        Some(k) => format!("0-{}%{k}", n - 1),
        None => format!("0-{}", n - 1),
    };
    let logs = root_abs.join("slurm").join("logs");
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str(&format!(
        "# Written by `morphadapt sweep slurm`: one array task per run of\n# {} ({n} runs). Submit with sbatch; each task skips a finished run and\n# resumes an interrupted one.\n",
        root_abs.join("plan.jsonl").display()
    ));
    s.push_str(&format!("#SBATCH --job-name={}\n", job_name(plan)));
    s.push_str(&format!("#SBATCH --array={array}\n"));
    s.push_str("#SBATCH --ntasks=1\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", o.cpus_per_task));
    if let Some(g) = o.gpus {
        s.push_str(&format!("#SBATCH --gpus={g}\n"));
    }
    if let Some(p) = &o.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(t) = &o.time {
        s.push_str(&format!("#SBATCH --time={t}\n"));
    }
    s.push_str("#SBATCH --requeue\n");
    s.push_str("#SBATCH --signal=B:USR1@60\n");
    s.push_str("#SBATCH --open-mode=append\n");
    s.push_str(&format!("#SBATCH --output={}/%A_%a.log\n", logs.display()));
    s.push_str(&format!(
        r#"
# SIGTERM/SIGINT (scancel, requeue, preemption) go on to morphadapt, which
# checkpoints and exits 143/130; USR1 (60 s before the time limit) does the
# same and then requeues this task.
child=
requeue=0
forward() {{ [ -n "$child" ] && kill -s "$1" "$child" 2>/dev/null; }}
trap 'forward TERM' TERM
trap 'forward INT' INT
trap 'requeue=1; forward TERM' USR1
{exe} sweep task {dir} --index "$SLURM_ARRAY_TASK_ID" --threads "${{SLURM_CPUS_PER_TASK:-1}}" &
child=$!
# wait returns early when a trapped signal arrives: wait until the child is gone
while :; do
  wait "$child"
  rc=$?
  kill -0 "$child" 2>/dev/null || break
done
if [ "$requeue" = 1 ] && [ "$rc" != 0 ]; then
  scontrol requeue "$SLURM_JOB_ID"
fi
exit "$rc"
"#,
        exe = sh_quote(&exe.to_string_lossy()),
        dir = sh_quote(&root_abs.to_string_lossy()),
    ));
    Ok(s)
}

/// Writes `DIR/slurm/sweep.sbatch` (and makes `DIR/slurm/logs/`); with
/// `submit`, runs `sbatch --parsable` and records the job id in
/// `DIR/slurm/job_id`. Returns the script's path and the job id.
pub fn write_sbatch(root: &Path, o: &SlurmOptions) -> Result<(PathBuf, Option<String>)> {
    let plan = Plan::load(root)?;
    let root_abs = root
        .canonicalize()
        .with_context(|| format!("resolving {}", root.display()))?;
    let exe = std::env::current_exe().context("locating the morphadapt executable")?;
    let text = sbatch_script(&plan, &exe, &root_abs, o)?;
    let logs = plan.dir.slurm_logs();
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let path = plan.dir.sbatch();
    write_atomic(&path, text.as_bytes())?;
    if !o.submit {
        return Ok((path, None));
    }
    if let Ok(old) = std::fs::read_to_string(plan.dir.job_id()) {
        let old = old.trim();
        let live = Command::new("squeue")
            .args(["-h", "-j", old, "-o", "%i"])
            .output()
            .is_ok_and(|o| o.status.success() && !o.stdout.trim_ascii().is_empty());
        if live {
            bail!(
                "slurm job {old} of this sweep ({}) is still queued or running: scancel it first or wait",
                plan.dir.job_id().display()
            );
        }
    }
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(&path)
        .output()
        .context(
            "running sbatch (is Slurm installed? scripts/slurm-up.sh starts a one-node Slurm)",
        )?;
    if !out.status.success() {
        bail!(
            "sbatch {} failed ({}): {}",
            path.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    // --parsable prints "id" or "id;cluster"
    let stdout = String::from_utf8_lossy(&out.stdout);
    let id = stdout.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch printed {:?}, not a job id", stdout.trim());
    }
    write_atomic(&plan.dir.job_id(), format!("{id}\n").as_bytes())?;
    Ok((path, Some(id)))
}
