//! `morphadapt report`: the study's tables, tests, aggregates and figures
//! from a sweep directory.
//!
//! [`load`] reads the finished runs; per task, [`task`] groups them into
//! configurations, normalises by the Zero Shot return and picks each
//! group's best configuration; [`table`] and [`pvalues`] make the paper's
//! per-robot table with its tests (`stats::compare`); [`aggregates`] the
//! rliable summaries (`stats::aggregate`); [`figures`] the charts
//! ([`charts`], drawn by [`render`]). [`json`], [`md`], [`tex`] and
//! [`html`] write them out.

pub mod aggregates;
pub mod charts;
pub mod cli;
pub mod configs;
pub mod curves;
pub mod figures;
pub mod grids;
pub mod html;
pub mod json;
pub mod load;
pub mod md;
pub mod pvalues;
pub mod render;
pub mod scaling;
pub mod table;
pub mod task;
pub mod tex;

use crate::util::atomic::write_atomic;
use aggregates::Aggregates;
use anyhow::{bail, Context, Result};
use load::Sweep;
use render::Figure;
use std::path::{Path, PathBuf};
use table::Table;
use task::Task;

/// Everything the report shows for one task.
pub struct TaskReport {
    pub task: Task,
    pub table: Table,
    pub aggregates: Aggregates,
    pub figures: Vec<Figure>,
}

pub struct Report {
    pub dir: PathBuf,
    pub sweep: Sweep,
    pub tasks: Vec<TaskReport>,
    pub reps: usize,
    pub seed: u64,
}

/// Missing run ids listed by name, at most.
const MISSING_LISTED: usize = 50;

impl Report {
    /// Reads `dir` and computes every table, test, aggregate and figure.
    pub fn build(dir: &Path, reps: usize, seed: u64) -> Result<Report> {
        if reps == 0 {
            bail!("--reps must be at least 1");
        }
        let sweep = load::load(dir)?;
        if sweep.runs.is_empty() {
            bail!("{}: no runs/*/result.json yet", dir.display());
        }
        let mut names: Vec<&str> = Vec::new();
        for r in &sweep.runs {
            if !names.contains(&r.task.as_str()) {
                names.push(&r.task);
            }
        }
        let mut tasks = Vec::new();
        for name in names {
            let task = Task::new(&sweep.runs, name);
            let table = table::table(&task, &sweep.runs);
            let aggregates = aggregates::aggregates(&task, &sweep.runs, reps, seed);
            let figures = figures::task_figures(&task, &sweep.runs, &aggregates)
                .with_context(|| format!("figures of task {name}"))?;
            tasks.push(TaskReport {
                task,
                table,
                aggregates,
                figures,
            });
        }
        Ok(Report {
            dir: dir.to_path_buf(),
            sweep,
            tasks,
            reps,
            seed,
        })
    }

    /// How many runs there are and which are left out.
    pub fn run_summary(&self) -> String {
        let n = self.sweep.runs.len();
        let mut s = match self.sweep.planned {
            Some(p) => format!("{n} of the plan's {p} runs have results"),
            None => format!("{n} runs have results (no plan.jsonl to count the planned runs)"),
        };
        let missing = &self.sweep.missing;
        if !missing.is_empty() {
            let listed: Vec<&str> = missing
                .iter()
                .take(MISSING_LISTED)
                .map(String::as_str)
                .collect();
            s += &format!(
                "; the {} without results are left out: {}{}",
                missing.len(),
                listed.join(", "),
                if missing.len() > MISSING_LISTED {
                    format!(" and {} more", missing.len() - MISSING_LISTED)
                } else {
                    String::new()
                }
            );
        }
        s + "."
    }

    /// The bootstrap's settings, as the aggregate sections state them.
    pub fn bootstrap_summary(&self) -> String {
        format!(
            "rliable aggregates over robots of the scores below: 95% stratified-bootstrap \
             percentile intervals from {} replications (seed {}), runs resampled within each \
             robot; optimality gap with γ = 1; probability of improvement averaged over robots.",
            self.reps, self.seed
        )
    }

    /// Writes the report into `out`, which must not exist or be empty.
    pub fn write(&self, out: &Path) -> Result<()> {
        refuse_non_empty(out)?;
        for t in &self.tasks {
            for f in &t.figures {
                write_atomic(
                    &out.join("figures").join(format!("{}.svg", f.stem)),
                    f.svg.as_bytes(),
                )?;
                write_atomic(&out.join("figures").join(format!("{}.png", f.stem)), &f.png)?;
            }
        }
        write_atomic(
            &out.join("tables.json"),
            json::tables_json(self)?.as_bytes(),
        )?;
        write_atomic(&out.join("tables.tex"), tex::tables_tex(self).as_bytes())?;
        write_atomic(&out.join("report.md"), md::report_md(self).as_bytes())?;
        // Last: a report.html means every other file is there.
        write_atomic(&out.join("report.html"), html::report_html(self).as_bytes())?;
        Ok(())
    }
}

fn refuse_non_empty(out: &Path) -> Result<()> {
    if out.exists() {
        let empty = out.is_dir()
            && std::fs::read_dir(out)
                .with_context(|| format!("reading {}", out.display()))?
                .next()
                .is_none();
        if !empty {
            bail!(
                "{} exists and is not empty; choose another --out",
                out.display()
            );
        }
    }
    Ok(())
}
