//! The plan: every finetune run of a spec, one JSON object per line of
//! `DIR/plan.jsonl`, in the order tasks × methods × robots × seeds. Paths in
//! it are relative to DIR, so a sweep directory moved together with its
//! inputs (same relative layout) still runs.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::layout::SweepDir;
use super::spec::Spec;
use crate::util::atomic::write_atomic;

/// One finetune run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRun {
    /// Position in plan.jsonl, from 0 (the Slurm array index).
    pub index: usize,
    /// `{task}-{method label}-r{robot}-s{seed}`, filesystem-safe; the run
    /// directory's name.
    pub id: String,
    /// The method's label (report row).
    pub method: String,
    pub group: String,
    /// finetune's `method` and options, snake_case keys.
    pub options: serde_json::Map<String, serde_json::Value>,
    /// 1-based position in the spec's robot list.
    pub robot: usize,
    pub robot_file: PathBuf,
    pub task: String,
    pub seed: u64,
    pub base: PathBuf,
    pub steps: u64,
    pub eval_episodes: usize,
    pub deterministic: bool,
    pub config: Option<PathBuf>,
    pub checkpoint_every: Option<usize>,
    /// For `prefix_init = "pretrained"`: this seed's base's prefix adapter
    /// directory (the method's `prefix_inits`), relative to the sweep dir.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prefix_init_dir: Option<PathBuf>,
}

/// A loaded plan with its directory.
#[derive(Clone, Debug)]
pub struct Plan {
    pub dir: SweepDir,
    pub runs: Vec<PlanRun>,
}

/// `name` with everything outside `[A-Za-z0-9._-]` replaced by `_`.
pub fn safe_name(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

pub use crate::util::paths::relative_to;

/// The runs of `spec`, with paths relative to `dir` (which must exist).
pub fn plan_runs(spec: &Spec, dir: &Path) -> Result<Vec<PlanRun>> {
    let rel = |p: &Path| relative_to(p, dir);
    let config = spec.config.as_deref().map(rel).transpose()?;
    let bases: Vec<PathBuf> = spec.bases.iter().map(|b| rel(b)).collect::<Result<_>>()?;
    let robots: Vec<PathBuf> = spec.robots.iter().map(|r| rel(r)).collect::<Result<_>>()?;
    let mut runs = Vec::new();
    let mut ids = BTreeSet::new();
    for task in &spec.tasks {
        for m in &spec.methods {
            let mut options = serde_json::Map::new();
            options.insert("method".into(), m.method.clone().into());
            for (k, v) in &m.options {
                let v = match (k.as_str(), v.as_str()) {
                    ("prefix_init", Some(s))
                        if s != "zero" && s != "normal" && s != "pretrained" =>
                    {
                        rel(Path::new(s))?.to_string_lossy().into_owned().into()
                    }
                    _ => v.clone(),
                };
                options.insert(k.clone(), v);
            }
            let prefix_inits: Vec<PathBuf> = m
                .prefix_inits
                .iter()
                .map(|p| rel(p))
                .collect::<Result<_>>()?;
            for (r, robot_file) in robots.iter().enumerate() {
                for (i, base) in bases.iter().enumerate().take(spec.seeds) {
                    let seed = spec.first_seed + i as u64;
                    let id = safe_name(&format!("{task}-{}-r{}-s{seed}", m.name, r + 1));
                    if !ids.insert(id.clone()) {
                        bail!(
                            "sweep spec {}: two runs get the directory name {id:?}; make the method names differ in letters or digits",
                            spec.path.display()
                        );
                    }
                    runs.push(PlanRun {
                        index: runs.len(),
                        id,
                        method: m.name.clone(),
                        group: m.group.clone(),
                        options: options.clone(),
                        robot: r + 1,
                        robot_file: robot_file.clone(),
                        task: task.clone(),
                        seed,
                        base: base.clone(),
                        steps: spec.steps,
                        eval_episodes: spec.eval_episodes,
                        deterministic: spec.deterministic,
                        config: config.clone(),
                        checkpoint_every: spec.checkpoint_every,
                        prefix_init_dir: prefix_inits.get(i).cloned(),
                    });
                }
            }
        }
    }
    Ok(runs)
}

/// Writes `out/spec.toml` (the spec file's bytes) and `out/plan.jsonl`;
/// refuses a directory that already holds a plan.
pub fn write_plan(spec: &Spec, out: &Path) -> Result<Plan> {
    let dir = SweepDir::new(out);
    if dir.plan().exists() {
        bail!(
            "{} already holds a plan ({}): choose another --out",
            out.display(),
            dir.plan().display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let runs = plan_runs(spec, out)?;
    let spec_bytes = std::fs::read(&spec.path)
        .with_context(|| format!("reading sweep spec {}", spec.path.display()))?;
    write_atomic(&dir.spec_copy(), &spec_bytes)?;
    let mut text = String::new();
    for r in &runs {
        text.push_str(&serde_json::to_string(r)?);
        text.push('\n');
    }
    std::fs::create_dir_all(dir.runs())
        .with_context(|| format!("creating {}", dir.runs().display()))?;
    // last: its presence means the directory holds a plan
    write_atomic(&dir.plan(), text.as_bytes())?;
    Ok(Plan { dir, runs })
}

impl Plan {
    pub fn load(root: &Path) -> Result<Plan> {
        let dir = SweepDir::new(root);
        let path = dir.plan();
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "reading {} (is {} a sweep directory? `sweep plan SPEC --out DIR` makes one)",
                path.display(),
                root.display()
            )
        })?;
        let mut runs = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let r: PlanRun = serde_json::from_str(line)
                .with_context(|| format!("{} line {}", path.display(), i + 1))?;
            if r.index != runs.len() {
                bail!(
                    "{} line {}: index {} where {} was expected",
                    path.display(),
                    i + 1,
                    r.index,
                    runs.len()
                );
            }
            runs.push(r);
        }
        if runs.is_empty() {
            bail!("{}: no runs", path.display());
        }
        Ok(Plan { dir, runs })
    }

    /// A plan path (relative to the sweep directory) as a usable path.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        self.dir.root.join(p)
    }

    pub fn run(&self, index: usize) -> Result<&PlanRun> {
        self.runs.get(index).with_context(|| {
            format!(
                "--index {index}: the plan in {} has runs 0 to {}",
                self.dir.root.display(),
                self.runs.len() - 1
            )
        })
    }
}
