//! Stratified bootstrap percentile confidence intervals (rliable's
//! `get_interval_estimates(..., method='percentile')`): each resample draws,
//! for every (run, task) cell, a run of that task with replacement, so the
//! tasks stay fixed and only the runs vary.
//!
//! The resampling is seeded (ChaCha8), so intervals are reproducible; they
//! cannot match rliable's numpy draws, only agree to Monte Carlo error.

use super::describe::percentile_sorted;
use super::scores::Scores;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// rliable's default number of bootstrap replications.
pub const DEFAULT_REPS: usize = 50_000;
/// Coverage of the intervals.
pub const CONFIDENCE: f64 = 0.95;

/// One stratified resample of `scores`.
pub fn resample(scores: &Scores, rng: &mut impl Rng) -> Scores {
    let (runs, tasks) = (scores.runs(), scores.tasks());
    let mut values = Vec::with_capacity(runs * tasks);
    for _ in 0..runs {
        for task in 0..tasks {
            let run = rng.gen_range(0..runs as u32) as usize;
            values.push(scores.get(run, task));
        }
    }
    Scores::from_parts(runs, tasks, values)
}

/// `[lower, upper]` percentile intervals of coverage `confidence` for each
/// of the `K` statistics `stat` computes, from `reps` (> 0) resamples drawn
/// with `seed`.
pub fn percentile_cis<const K: usize>(
    scores: &Scores,
    reps: usize,
    confidence: f64,
    seed: u64,
    stat: impl Fn(&Scores) -> [f64; K],
) -> [[f64; 2]; K] {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws: [Vec<f64>; K] = std::array::from_fn(|_| Vec::with_capacity(reps));
    for _ in 0..reps {
        let values = stat(&resample(scores, &mut rng));
        for (d, v) in draws.iter_mut().zip(values) {
            d.push(v);
        }
    }
    // arch's percentile interval: the alpha and 1 - alpha quantiles.
    let alpha = (1.0 - confidence) / 2.0;
    draws.map(|mut d| {
        d.sort_by(f64::total_cmp);
        [
            percentile_sorted(&d, 100.0 * alpha),
            percentile_sorted(&d, 100.0 * (1.0 - alpha)),
        ]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_all(s: &Scores) -> [f64; 1] {
        [s.values().iter().sum::<f64>() / s.values().len() as f64]
    }

    #[test]
    fn resample_stays_within_each_task() {
        // Task t only holds values 10 t + run; a resample must keep that.
        let rows: Vec<Vec<f64>> = (0..5)
            .map(|r| (0..4).map(|t| (10 * t + r) as f64).collect())
            .collect();
        let s = Scores::from_rows(&rows).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let r = resample(&s, &mut rng);
        for run in 0..5 {
            for task in 0..4 {
                let v = r.get(run, task);
                assert!((10 * task) as f64 <= v && v < (10 * task + 5) as f64);
            }
        }
    }

    #[test]
    fn one_run_per_task_has_no_spread() {
        // Stratified: a single run per task is always redrawn as itself
        // (pooled resampling over all cells would give a wide interval).
        let s = Scores::from_rows(&[vec![0.1, 0.9, 0.4, 0.7]]).unwrap();
        let [ci] = percentile_cis(&s, 200, CONFIDENCE, 1, mean_all);
        assert_eq!(ci, [mean_all(&s)[0]; 2]);
    }

    #[test]
    fn seeded_and_ordered() {
        let rows: Vec<Vec<f64>> = (0..6)
            .map(|r| vec![r as f64, (r * r) as f64 / 5.0])
            .collect();
        let s = Scores::from_rows(&rows).unwrap();
        let a = percentile_cis(&s, 500, CONFIDENCE, 7, mean_all);
        assert_eq!(a, percentile_cis(&s, 500, CONFIDENCE, 7, mean_all));
        assert_ne!(a, percentile_cis(&s, 500, CONFIDENCE, 8, mean_all));
        let point = mean_all(&s)[0];
        assert!(a[0][0] < point && point < a[0][1], "{a:?} around {point}");
        // A wider coverage gives a wider interval from the same draws.
        let b = percentile_cis(&s, 500, 0.99, 7, mean_all);
        assert!(b[0][0] <= a[0][0] && a[0][1] <= b[0][1]);
    }
}
