//! The paper's per-robot table for one task: rows are the best
//! configuration of each group, cells the mean ± std (ddof 0) over seeds of
//! the final return, with the p-values against Zero Shot and Scratch.

use super::configs::Kind;
use super::load::RunResult;
use super::pvalues::PValue;
use super::task::Task;
use crate::stats::describe::{mean, std};
use serde::Serialize;

#[derive(Clone, Debug)]
pub struct Cell {
    /// Final returns, one per seed, ordered by seed.
    pub values: Vec<f64>,
    pub mean: f64,
    pub std: f64,
    pub vs_zero_shot: Option<PValue>,
    pub vs_scratch: Option<PValue>,
}

impl Cell {
    /// `4281.46†‡ ± 181.77` (markers as given, for text or LaTeX).
    pub fn text(&self, dagger: &str, ddagger: &str, pm: &str) -> String {
        let mut s = format!("{:.2}", self.mean);
        if self.vs_zero_shot.is_some_and(|p| p.significant()) {
            s += dagger;
        }
        if self.vs_scratch.is_some_and(|p| p.significant()) {
            s += ddagger;
        }
        format!("{s}{pm}{:.2}", self.std)
    }
}

#[derive(Clone, Debug)]
pub struct Row {
    /// Index into the task's configurations.
    pub config: usize,
    pub method: String,
    pub group: String,
    /// One per robot of the task; `None` without results there.
    pub cells: Vec<Option<Cell>>,
}

#[derive(Clone, Debug)]
pub struct Table {
    pub rows: Vec<Row>,
    pub has_zero_shot: bool,
    pub has_scratch: bool,
}

/// The table of `task`. Every row but Zero Shot's is tested against Zero
/// Shot; every row but Zero Shot's and Scratch's against Scratch (the
/// paper's layout).
pub fn table(task: &Task, runs: &[RunResult]) -> Table {
    let zero = task.reference(Kind::ZeroShot);
    let scratch = task.reference(Kind::Scratch);
    let returns = |c: usize, k: usize| -> Vec<f64> {
        task.robot_runs(runs, &task.configs[c], k)
            .map(|r| r.final_return_mean)
            .collect()
    };
    let against = |values: &[f64], reference: Option<usize>, k: usize| {
        let r = returns(reference?, k);
        (!r.is_empty()).then(|| PValue::of(values, &r))
    };
    let rows = task
        .best
        .iter()
        .map(|&c| {
            let kind = task.configs[c].kind;
            let cells = task
                .robots
                .iter()
                .map(|&k| {
                    let values = returns(c, k);
                    if values.is_empty() {
                        return None;
                    }
                    let vs_zero_shot = match kind {
                        Kind::ZeroShot => None,
                        _ => against(&values, zero, k),
                    };
                    let vs_scratch = match kind {
                        Kind::Adapted => against(&values, scratch, k),
                        _ => None,
                    };
                    Some(Cell {
                        mean: mean(&values),
                        std: std(&values),
                        values,
                        vs_zero_shot,
                        vs_scratch,
                    })
                })
                .collect();
            Row {
                config: c,
                method: task.configs[c].method.clone(),
                group: task.configs[c].group.clone(),
                cells,
            }
        })
        .collect();
    Table {
        rows,
        has_zero_shot: zero.is_some(),
        has_scratch: scratch.is_some(),
    }
}

/// One row of `tables.json`: a table cell.
#[derive(Serialize)]
pub struct JsonRow {
    pub task: String,
    pub method: String,
    pub group: String,
    pub robot: usize,
    pub n: usize,
    pub mean: f64,
    pub std: f64,
    pub p_vs_zero_shot: Option<f64>,
    pub test_vs_zero_shot: Option<String>,
    pub p_vs_scratch: Option<f64>,
    pub test_vs_scratch: Option<String>,
}

pub fn json_rows(task: &Task, table: &Table) -> Vec<JsonRow> {
    let p = |v: Option<PValue>| v.and_then(|v| v.p);
    let test = |v: Option<PValue>| v.map(|v| format!("{:?}", v.test));
    let mut out = Vec::new();
    for row in &table.rows {
        for (&robot, cell) in task.robots.iter().zip(&row.cells) {
            let Some(c) = cell else { continue };
            out.push(JsonRow {
                task: task.name.clone(),
                method: row.method.clone(),
                group: row.group.clone(),
                robot,
                n: c.values.len(),
                mean: c.mean,
                std: c.std,
                p_vs_zero_shot: p(c.vs_zero_shot),
                test_vs_zero_shot: test(c.vs_zero_shot),
                p_vs_scratch: p(c.vs_scratch),
                test_vs_scratch: test(c.vs_scratch),
            });
        }
    }
    out
}

/// The caption, with the normalisation and the conventions spelled out.
pub fn caption(task: &Task, table: &Table) -> String {
    let seeds: Vec<usize> = table
        .rows
        .iter()
        .flat_map(|r| r.cells.iter().flatten().map(|c| c.values.len()))
        .collect();
    let (lo, hi) = (
        seeds.iter().min().copied().unwrap_or(0),
        seeds.iter().max().copied().unwrap_or(0),
    );
    let n = if lo == hi {
        format!("{lo}")
    } else {
        format!("{lo}–{hi}")
    };
    let mut s = format!(
        "Task {}: final return per robot after finetuning, mean ± std over {n} seeds \
         (std with ddof 0). Each row is its group's best configuration by {}. ",
        task.name,
        selection_text(task)
    );
    s += "† p < 0.01 against Zero Shot, ‡ p < 0.01 against Scratch (Welch's t-test when \
          both samples pass Shapiro–Wilk at 0.05, else Mann–Whitney U; every row but Zero \
          Shot is tested against Zero Shot, every row but Zero Shot and Scratch against \
          Scratch).";
    if !table.has_zero_shot {
        s += " The sweep has no Zero Shot results for this task: no † markers.";
    }
    if !table.has_scratch {
        s += " The sweep has no Scratch results for this task: no ‡ markers.";
    }
    s
}

/// How configurations are ranked, as the captions say it.
pub fn selection_text(task: &Task) -> String {
    match &task.raw_reason {
        None => "the mean over robots of the zero-shot-normalised return (normalised score \
                 = final_return_mean / mean Zero Shot return on that robot)"
            .to_string(),
        Some(why) => {
            format!("the mean over robots of the raw final return (not normalised: {why})")
        }
    }
}
