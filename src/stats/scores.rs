//! A method's scores in rliable's layout: `runs × tasks` (score of run n on
//! task m at row n, column m).

use anyhow::{bail, Result};

/// Finite scores, every run with a score on every task.
#[derive(Clone, Debug, PartialEq)]
pub struct Scores {
    runs: usize,
    tasks: usize,
    /// Row-major: `values[run * tasks + task]`.
    values: Vec<f64>,
}

impl Scores {
    /// From one row per run; refuses no runs, no tasks, rows of different
    /// lengths and non-finite values, naming the run (and task).
    pub fn from_rows(rows: &[Vec<f64>]) -> Result<Scores> {
        let Some(first) = rows.first() else {
            bail!("no runs");
        };
        let tasks = first.len();
        if tasks == 0 {
            bail!("run 0 has no tasks");
        }
        let mut values = Vec::with_capacity(rows.len() * tasks);
        for (run, row) in rows.iter().enumerate() {
            if row.len() != tasks {
                bail!(
                    "run {run} has {} tasks, run 0 has {tasks} (ragged array)",
                    row.len()
                );
            }
            for (task, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    bail!("run {run}, task {task}: {v} is not a finite score");
                }
            }
            values.extend_from_slice(row);
        }
        Ok(Scores {
            runs: rows.len(),
            tasks,
            values,
        })
    }

    /// From row-major values (`values.len() == runs * tasks`, both > 0);
    /// used by the bootstrap for its resamples.
    pub(super) fn from_parts(runs: usize, tasks: usize, values: Vec<f64>) -> Scores {
        debug_assert!(runs > 0 && tasks > 0 && values.len() == runs * tasks);
        Scores {
            runs,
            tasks,
            values,
        }
    }

    pub fn runs(&self) -> usize {
        self.runs
    }

    pub fn tasks(&self) -> usize {
        self.tasks
    }

    /// Score of `run` on `task`.
    pub fn get(&self, run: usize, task: usize) -> f64 {
        self.values[run * self.tasks + task]
    }

    /// All scores, row-major.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The scores of every run on `task`.
    pub fn task(&self, task: usize) -> Vec<f64> {
        (0..self.runs).map(|r| self.get(r, task)).collect()
    }

    /// Mean over runs of each task.
    pub fn task_means(&self) -> Vec<f64> {
        (0..self.tasks)
            .map(|t| (0..self.runs).map(|r| self.get(r, t)).sum::<f64>() / self.runs as f64)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_and_refusals() {
        let s = Scores::from_rows(&[vec![1.0, 2.0, 3.0], vec![3.0, 4.0, 5.0]]).unwrap();
        assert_eq!((s.runs(), s.tasks()), (2, 3));
        assert_eq!(s.get(1, 0), 3.0);
        assert_eq!(s.task(2), vec![3.0, 5.0]);
        assert_eq!(s.task_means(), vec![2.0, 3.0, 4.0]);
        let err = |rows: &[Vec<f64>]| Scores::from_rows(rows).unwrap_err().to_string();
        assert!(err(&[]).contains("no runs"));
        assert!(err(&[vec![]]).contains("no tasks"));
        assert!(err(&[vec![1.0, 2.0], vec![1.0]]).contains("run 1 has 1 tasks"));
        assert!(err(&[vec![1.0, f64::NAN]]).contains("run 0, task 1"));
    }
}
