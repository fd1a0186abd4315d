//! `tables.json`: the table cells as rows, every configuration with its
//! selection score, the aggregates and what was left out.

use super::configs::Kind;
use super::table::json_rows;
use super::Report;
use anyhow::Result;
use serde_json::{json, Value};

pub fn tables_json(report: &Report) -> Result<String> {
    let runs = &report.sweep.runs;
    let mut rows = Vec::new();
    let mut configurations = Vec::new();
    let mut aggregates = Vec::new();
    let mut tasks = Vec::new();
    for t in &report.tasks {
        let task = &t.task;
        rows.extend(json_rows(task, &t.table));
        for (i, c) in task.configs.iter().enumerate() {
            configurations.push(json!({
                "task": task.name,
                "group": c.group,
                "method": c.method,
                "label": c.label,
                "kind": match c.kind {
                    Kind::ZeroShot => "zero-shot",
                    Kind::Scratch => "scratch",
                    Kind::Adapted => "adapted",
                },
                "options": c.options,
                "runs": c.runs.iter().map(|&r| runs[r].id.clone()).collect::<Vec<_>>(),
                "trainable_percent": c.trainable_percent(runs),
                "score": task.config_score(runs, c),
                "best": task.best.contains(&i),
            }));
        }
        aggregates.extend(t.aggregates.methods.iter().map(serde_json::to_value));
        tasks.push(json!({
            "task": task.name,
            "robots": task.robots,
            "normalised": task.baseline.is_some(),
            "raw_reason": task.raw_reason,
            "zero_shot_mean_return": task.baseline,
            "aggregate_notes": t.aggregates.notes,
        }));
    }
    let aggregates: Vec<Value> = aggregates.into_iter().collect::<Result<_, _>>()?;
    let doc = json!({
        "sweep": report.dir.display().to_string(),
        "runs_with_results": runs.len(),
        "runs_planned": report.sweep.planned,
        "missing": report.sweep.missing,
        "bootstrap": {"reps": report.reps, "seed": report.seed},
        "tasks": tasks,
        "rows": rows,
        "configurations": configurations,
        "aggregates": aggregates,
    });
    Ok(serde_json::to_string_pretty(&doc)? + "\n")
}
