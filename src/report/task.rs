//! One task of the sweep: its robots, its configurations, the zero-shot
//! normalisation and each group's best configuration.

use super::configs::{configs, Config, Kind};
use super::load::RunResult;
use crate::stats::describe::mean;
use std::collections::{BTreeMap, BTreeSet};

#[derive(Clone, Debug)]
pub struct Task {
    pub name: String,
    /// Robot indices (1-based) with at least one result, ascending.
    pub robots: Vec<usize>,
    pub configs: Vec<Config>,
    /// Mean Zero Shot return per robot when every robot has a positive
    /// one; `None`: scores are raw returns.
    pub baseline: Option<BTreeMap<usize, f64>>,
    /// Why the scores are raw returns, when they are.
    pub raw_reason: Option<String>,
    /// Index into `configs` of each group's best configuration, in plan order.
    pub best: Vec<usize>,
}

impl Task {
    /// The runs of `task` out of `runs`.
    pub fn new(runs: &[RunResult], task: &str) -> Task {
        let which: Vec<usize> = (0..runs.len()).filter(|&i| runs[i].task == task).collect();
        let robots: BTreeSet<usize> = which.iter().map(|&i| runs[i].robot).collect();
        let configs = configs(runs, &which);
        let (baseline, raw_reason) = match baseline(runs, &configs, &robots) {
            Ok(b) => (Some(b), None),
            Err(why) => (None, Some(why)),
        };
        let mut task = Task {
            name: task.to_string(),
            robots: robots.into_iter().collect(),
            configs,
            baseline,
            raw_reason,
            best: Vec::new(),
        };
        task.best = task.best_per_group(runs);
        task
    }

    /// The score of a run: its final return over the robot's mean Zero Shot
    /// return, or the raw return without a baseline.
    pub fn score(&self, run: &RunResult) -> f64 {
        match &self.baseline {
            Some(b) => run.final_return_mean / b[&run.robot],
            None => run.final_return_mean,
        }
    }

    /// Scores of configuration `c` on `robot`, ordered by seed.
    pub fn robot_scores(&self, runs: &[RunResult], c: &Config, robot: usize) -> Vec<f64> {
        self.robot_runs(runs, c, robot)
            .map(|r| self.score(r))
            .collect()
    }

    /// Runs of configuration `c` on `robot`, ordered by seed.
    pub fn robot_runs<'a>(
        &self,
        runs: &'a [RunResult],
        c: &Config,
        robot: usize,
    ) -> impl Iterator<Item = &'a RunResult> {
        let mut v: Vec<&RunResult> = c
            .runs
            .iter()
            .map(|&i| &runs[i])
            .filter(|r| r.robot == robot)
            .collect();
        v.sort_by_key(|r| r.seed);
        v.into_iter()
    }

    /// The selection score: mean over the robots it ran on of the mean
    /// score over seeds.
    pub fn config_score(&self, runs: &[RunResult], c: &Config) -> f64 {
        let per_robot: Vec<f64> = self
            .robots
            .iter()
            .map(|&k| self.robot_scores(runs, c, k))
            .filter(|s| !s.is_empty())
            .map(|s| mean(&s))
            .collect();
        mean(&per_robot)
    }

    /// Index into `configs` of the best configuration of the first group of
    /// that kind.
    pub fn reference(&self, kind: Kind) -> Option<usize> {
        self.best
            .iter()
            .copied()
            .find(|&c| self.configs[c].kind == kind)
    }

    fn best_per_group(&self, runs: &[RunResult]) -> Vec<usize> {
        let mut groups: Vec<&str> = Vec::new();
        for c in &self.configs {
            if !groups.contains(&c.group.as_str()) {
                groups.push(&c.group);
            }
        }
        groups
            .iter()
            .filter_map(|g| {
                // Highest score; the earlier configuration on a tie.
                (0..self.configs.len())
                    .filter(|&i| self.configs[i].group == *g)
                    .map(|i| (i, self.config_score(runs, &self.configs[i])))
                    .reduce(|a, b| if b.1 > a.1 { b } else { a })
                    .map(|(i, _)| i)
            })
            .collect()
    }
}

/// Mean Zero Shot return per robot (pooled over Zero Shot configurations),
/// or why there is none to normalise by.
fn baseline(
    runs: &[RunResult],
    configs: &[Config],
    robots: &BTreeSet<usize>,
) -> Result<BTreeMap<usize, f64>, String> {
    let zero: Vec<&RunResult> = configs
        .iter()
        .filter(|c| c.kind == Kind::ZeroShot)
        .flat_map(|c| c.runs.iter().map(|&i| &runs[i]))
        .collect();
    if zero.is_empty() {
        return Err("there are no Zero Shot results".to_string());
    }
    let mut b = BTreeMap::new();
    for &k in robots {
        let v: Vec<f64> = zero
            .iter()
            .filter(|r| r.robot == k)
            .map(|r| r.final_return_mean)
            .collect();
        if v.is_empty() {
            return Err(format!("robot {k} has no Zero Shot results"));
        }
        let m = mean(&v);
        if m <= 0.0 {
            return Err(format!(
                "the mean Zero Shot return on robot {k} is {m:.2}, not positive"
            ));
        }
        b.insert(k, m);
    }
    Ok(b)
}
