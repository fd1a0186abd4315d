//! Aggregate performance over runs and tasks, as rliable defines it
//! (Agarwal et al., "Deep RL at the Edge of the Statistical Precipice",
//! NeurIPS 2021): IQM, mean, median, optimality gap, probability of
//! improvement, performance profiles, and the stratified bootstrap intervals
//! of the first four.

use super::bootstrap::{percentile_cis, CONFIDENCE};
use super::describe;
use super::mann_whitney::u_and_ties;
use super::scores::Scores;
use anyhow::{bail, Result};
use serde::Serialize;

/// Score at or above which a run counts as optimal in the optimality gap.
pub const OPTIMALITY_GAMMA: f64 = 1.0;

/// Interquartile mean: the 25% trimmed mean of all runs and tasks pooled
/// (`scipy.stats.trim_mean(scores, 0.25, axis=None)`: drops the
/// floor(n / 4) lowest and as many highest values).
pub fn iqm(scores: &Scores) -> f64 {
    let mut v = scores.values().to_vec();
    v.sort_by(f64::total_cmp);
    let cut = (0.25 * v.len() as f64) as usize;
    describe::mean(&v[cut..v.len() - cut])
}

/// Mean over tasks of the per-task mean score.
pub fn mean(scores: &Scores) -> f64 {
    describe::mean(&scores.task_means())
}

/// Median over tasks of the per-task mean score.
pub fn median(scores: &Scores) -> f64 {
    describe::median(&scores.task_means())
}

/// How far runs fall short of `gamma`: gamma - mean(min(score, gamma)) over
/// all runs and tasks, i.e. the mean of max(gamma - score, 0).
pub fn optimality_gap(scores: &Scores, gamma: f64) -> f64 {
    let clipped: Vec<f64> = scores.values().iter().map(|&v| v.min(gamma)).collect();
    gamma - describe::mean(&clipped)
}

/// P(X > Y): per task, the probability that a random run of `x` beats a
/// random run of `y` (ties count one half), i.e. the Mann–Whitney U of x
/// over y divided by n_x n_y; averaged over tasks. The two methods may
/// differ in runs, not in tasks.
pub fn probability_of_improvement(x: &Scores, y: &Scores) -> Result<f64> {
    if x.tasks() != y.tasks() {
        bail!("{} tasks against {} tasks", x.tasks(), y.tasks());
    }
    let pairs = (x.runs() * y.runs()) as f64;
    let per_task: Vec<f64> = (0..x.tasks())
        .map(|t| u_and_ties(&x.task(t), &y.task(t)).0 / pairs)
        .collect();
    Ok(describe::mean(&per_task))
}

/// Performance profile (rliable's score distribution): for each threshold
/// tau, the fraction of all runs on all tasks with a score above tau.
pub fn performance_profile(scores: &Scores, taus: &[f64]) -> Vec<f64> {
    let n = scores.values().len() as f64;
    taus.iter()
        .map(|&tau| scores.values().iter().filter(|&&v| v > tau).count() as f64 / n)
        .collect()
}

/// The four point estimates with their 95% stratified bootstrap intervals.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Aggregate {
    pub iqm: f64,
    pub iqm_ci: [f64; 2],
    pub mean: f64,
    pub mean_ci: [f64; 2],
    pub median: f64,
    pub median_ci: [f64; 2],
    pub optimality_gap: f64,
    pub optimality_gap_ci: [f64; 2],
}

/// IQM, mean, median and optimality gap (gamma 1) in that order.
fn estimates(scores: &Scores) -> [f64; 4] {
    [
        iqm(scores),
        mean(scores),
        median(scores),
        optimality_gap(scores, OPTIMALITY_GAMMA),
    ]
}

/// Point estimates and intervals from `reps` (> 0) resamples drawn with
/// `seed`; the same seed gives the same draws for every method of the same
/// shape, whatever other methods are aggregated beside it.
pub fn aggregate(scores: &Scores, reps: usize, seed: u64) -> Aggregate {
    let [iqm, mean, median, optimality_gap] = estimates(scores);
    let [iqm_ci, mean_ci, median_ci, optimality_gap_ci] =
        percentile_cis(scores, reps, CONFIDENCE, seed, estimates);
    Aggregate {
        iqm,
        iqm_ci,
        mean,
        mean_ci,
        median,
        median_ci,
        optimality_gap,
        optimality_gap_ci,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scores(rows: &[&[f64]]) -> Scores {
        Scores::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn point_estimates_by_hand() {
        // 3 runs x 2 tasks; pooled sorted: 0 .1 .2 .5 .9 1.4, cut 1 each side.
        let s = scores(&[&[0.0, 0.9], &[0.2, 1.4], &[0.1, 0.5]]);
        assert!((iqm(&s) - (0.1 + 0.2 + 0.5 + 0.9) / 4.0).abs() < 1e-15);
        // Task means 0.1 and 0.9333...
        assert!((mean(&s) - (0.1 + 2.8 / 3.0) / 2.0).abs() < 1e-15);
        assert!((median(&s) - (0.1 + 2.8 / 3.0) / 2.0).abs() < 1e-15);
        // Shortfalls below 1: 1 .1 .8 0 .9 .5 -> 3.3 / 6.
        assert!((optimality_gap(&s, 1.0) - 3.3 / 6.0).abs() < 1e-15);
        assert_eq!(
            performance_profile(&s, &[-1.0, 0.1, 0.5, 2.0]),
            vec![1.0, 4.0 / 6.0, 2.0 / 6.0, 0.0]
        );
    }

    #[test]
    fn probability_of_improvement_counts_pairs() {
        // Task 0: x beats y in 3 of 4 pairs; task 1: one tie of 4 pairs, else lose.
        let x = scores(&[&[2.0, 1.0], &[4.0, 0.0]]);
        let y = scores(&[&[1.0, 1.0], &[3.0, 5.0]]);
        let p = probability_of_improvement(&x, &y).unwrap();
        assert!((p - (0.75 + 0.125) / 2.0).abs() < 1e-15);
        let q = probability_of_improvement(&y, &x).unwrap();
        assert!((p + q - 1.0).abs() < 1e-15);
        assert_eq!(probability_of_improvement(&x, &x).unwrap(), 0.5);
        let other = scores(&[&[1.0]]);
        assert!(probability_of_improvement(&x, &other).is_err());
    }

    #[test]
    fn constant_scores_have_point_intervals() {
        let s = scores(&[&[0.5, 0.5], &[0.5, 0.5], &[0.5, 0.5]]);
        let a = aggregate(&s, 100, 0);
        assert_eq!(a.iqm_ci, [0.5, 0.5]);
        assert_eq!(a.optimality_gap_ci, [0.5, 0.5]);
    }
}
