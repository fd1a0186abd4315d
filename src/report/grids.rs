//! The report's tables as plain text cells (header and rows), written out
//! by md.rs, html.rs and tex.rs with their own escaping.

use super::aggregates::Aggregates;
use super::configs::option_text;
use super::load::RunResult;
use super::pvalues::PValue;
use super::table::{Cell, Table};
use super::task::Task;

#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

/// Shown where a row has no value.
pub const NONE: &str = "–";

fn robot_header(task: &Task) -> Vec<String> {
    std::iter::once("method".to_string())
        .chain(task.robots.iter().map(|k| k.to_string()))
        .collect()
}

/// The paper's table: `mean†‡ ± std` per robot.
pub fn main_table(task: &Task, table: &Table) -> Grid {
    let rows = table
        .rows
        .iter()
        .map(|r| {
            std::iter::once(r.method.clone())
                .chain(r.cells.iter().map(|c| {
                    c.as_ref()
                        .map_or(NONE.to_string(), |c| c.text("†", "‡", " ± "))
                }))
                .collect()
        })
        .collect();
    Grid {
        header: robot_header(task),
        rows,
    }
}

/// p-values against one reference (`pick` selects it from a cell), with
/// the test, for the rows tested against it.
pub fn p_table(task: &Task, table: &Table, pick: fn(&Cell) -> Option<PValue>) -> Grid {
    let rows = table
        .rows
        .iter()
        .filter(|r| r.cells.iter().flatten().any(|c| pick(c).is_some()))
        .map(|r| {
            std::iter::once(r.method.clone())
                .chain(r.cells.iter().map(|c| {
                    c.as_ref()
                        .and_then(pick)
                        .map_or(NONE.to_string(), |p| p.text())
                }))
                .collect()
        })
        .collect();
    Grid {
        header: robot_header(task),
        rows,
    }
}

/// Every configuration with its selection score; the chosen ones marked.
pub fn configurations(task: &Task, runs: &[RunResult]) -> Grid {
    let rows = task
        .configs
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let options = c.options.as_ref().map_or(NONE.to_string(), |o| {
                o.iter()
                    .map(|(k, v)| format!("{k}={}", option_text(v)))
                    .collect::<Vec<_>>()
                    .join(", ")
            });
            vec![
                c.group.clone(),
                c.label.clone(),
                options,
                format!("{:.4}", c.trainable_percent(runs)),
                c.runs.len().to_string(),
                format!("{:.4}", task.config_score(runs, c)),
                if task.best.contains(&i) { "yes" } else { "" }.to_string(),
            ]
        })
        .collect();
    Grid {
        header: [
            "group",
            "configuration",
            "options",
            "trainable %",
            "runs",
            "score",
            "chosen",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}

/// IQM, mean, median, optimality gap with intervals, and the
/// probabilities of improvement.
pub fn aggregates(aggs: &Aggregates) -> Grid {
    let ci = |v: f64, c: [f64; 2]| format!("{v:.3} [{:.3}, {:.3}]", c[0], c[1]);
    let p = |v: Option<f64>| v.map_or(NONE.to_string(), |v| format!("{v:.3}"));
    let rows = aggs
        .methods
        .iter()
        .map(|m| {
            let a = &m.aggregate;
            vec![
                m.method.clone(),
                m.runs_per_robot.to_string(),
                ci(a.iqm, a.iqm_ci),
                ci(a.mean, a.mean_ci),
                ci(a.median, a.median_ci),
                ci(a.optimality_gap, a.optimality_gap_ci),
                p(m.probability_of_improvement_vs_zero_shot),
                p(m.probability_of_improvement_vs_scratch),
            ]
        })
        .collect();
    Grid {
        header: [
            "method",
            "runs per robot",
            "IQM",
            "mean",
            "median",
            "optimality gap",
            "P(> Zero Shot)",
            "P(> Scratch)",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    }
}
