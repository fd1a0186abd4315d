//! rliable aggregates over the robots of a task, on the scores of
//! `Task::score` (zero-shot-normalised where possible): IQM, mean, median
//! and optimality gap with 95% stratified bootstrap intervals (runs
//! resampled within each robot), the probability of improvement over Zero
//! Shot and over Scratch, and performance profiles.

use super::configs::Kind;
use super::load::RunResult;
use super::task::Task;
use crate::stats::aggregate::{
    aggregate, performance_profile, probability_of_improvement, Aggregate,
};
use crate::stats::scores::Scores;
use serde::Serialize;

/// Thresholds of a performance profile.
pub const PROFILE_POINTS: usize = 101;

#[derive(Clone, Debug, Serialize)]
pub struct MethodAggregate {
    pub task: String,
    pub method: String,
    pub group: String,
    /// Runs per robot that entered (the fewest any robot has).
    pub runs_per_robot: usize,
    #[serde(flatten)]
    pub aggregate: Aggregate,
    pub probability_of_improvement_vs_zero_shot: Option<f64>,
    pub probability_of_improvement_vs_scratch: Option<f64>,
}

#[derive(Clone, Debug)]
pub struct Aggregates {
    pub methods: Vec<MethodAggregate>,
    /// Rows left out or cut, and why.
    pub notes: Vec<String>,
    pub taus: Vec<f64>,
    /// `(method, fraction of runs above each tau)`.
    pub profiles: Vec<(String, Vec<f64>)>,
}

/// Aggregates of the table's rows (each group's best configuration).
pub fn aggregates(task: &Task, runs: &[RunResult], reps: usize, seed: u64) -> Aggregates {
    let mut notes = Vec::new();
    let mut entries: Vec<(usize, Scores)> = Vec::new();
    for &c in &task.best {
        let config = &task.configs[c];
        let per_robot: Vec<Vec<f64>> = task
            .robots
            .iter()
            .map(|&k| task.robot_scores(runs, config, k))
            .collect();
        let n = per_robot.iter().map(Vec::len).min().unwrap_or(0);
        if n == 0 {
            notes.push(format!(
                "{}: left out, no results on some robots",
                config.method
            ));
            continue;
        }
        if per_robot.iter().any(|s| s.len() > n) {
            notes.push(format!(
                "{}: the {n} lowest seeds per robot are used (robots differ in finished runs)",
                config.method
            ));
        }
        // Scores wants runs x robots; within a robot the runs are ordered by seed.
        let rows: Vec<Vec<f64>> = (0..n)
            .map(|r| per_robot.iter().map(|s| s[r]).collect())
            .collect();
        match Scores::from_rows(&rows) {
            Ok(s) => entries.push((c, s)),
            Err(e) => notes.push(format!("{}: left out: {e}", config.method)),
        }
    }
    let reference = |kind: Kind| {
        entries
            .iter()
            .find(|(c, _)| Some(*c) == task.reference(kind))
            .map(|(_, s)| s)
    };
    let (zero, scratch) = (reference(Kind::ZeroShot), reference(Kind::Scratch));
    // Against the other reference only: a method is not compared with itself.
    let poi = |s: &Scores, r: Option<&Scores>| {
        r.filter(|r| !std::ptr::eq(*r, s))
            .and_then(|r| probability_of_improvement(s, r).ok())
    };
    let methods = entries
        .iter()
        .map(|(c, s)| MethodAggregate {
            task: task.name.clone(),
            method: task.configs[*c].method.clone(),
            group: task.configs[*c].group.clone(),
            runs_per_robot: s.runs(),
            aggregate: aggregate(s, reps, seed),
            probability_of_improvement_vs_zero_shot: poi(s, zero),
            probability_of_improvement_vs_scratch: poi(s, scratch),
        })
        .collect();
    let all: Vec<f64> = entries
        .iter()
        .flat_map(|(_, s)| s.values().to_vec())
        .collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min).min(0.0);
    let hi = all
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        .max(lo + 1e-9);
    let taus: Vec<f64> = (0..PROFILE_POINTS)
        .map(|i| lo + (hi - lo) * i as f64 / (PROFILE_POINTS - 1) as f64)
        .collect();
    let profiles = entries
        .iter()
        .map(|(c, s)| {
            (
                task.configs[*c].method.clone(),
                performance_profile(s, &taus),
            )
        })
        .collect();
    Aggregates {
        methods,
        notes,
        taus,
        profiles,
    }
}
