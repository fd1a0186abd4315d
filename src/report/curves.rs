//! Learning curves of several seeds on one env-steps grid: each curve is
//! linearly interpolated onto evenly spaced steps over the range every
//! curve covers, then averaged.

use crate::stats::describe::{mean, std};

/// Points of the common grid.
pub const GRID_POINTS: usize = 100;

#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    pub steps: Vec<f64>,
    pub mean: Vec<f64>,
    /// ddof 0, over the curves.
    pub std: Vec<f64>,
}

/// Mean ± std of `curves` (each sorted by steps); `None` when they share
/// no range of steps (an empty curve, or no overlap).
pub fn band(curves: &[&[(f64, f64)]]) -> Option<Band> {
    if curves.is_empty() || curves.iter().any(|c| c.is_empty()) {
        return None;
    }
    let lo = curves
        .iter()
        .map(|c| c[0].0)
        .fold(f64::NEG_INFINITY, f64::max);
    let hi = curves
        .iter()
        .map(|c| c[c.len() - 1].0)
        .fold(f64::INFINITY, f64::min);
    if lo > hi {
        return None;
    }
    let points = if lo == hi { 1 } else { GRID_POINTS };
    let steps: Vec<f64> = (0..points)
        .map(|i| lo + (hi - lo) * i as f64 / (points.max(2) - 1) as f64)
        .collect();
    let at: Vec<Vec<f64>> = steps
        .iter()
        .map(|&x| curves.iter().map(|c| interpolate(c, x)).collect())
        .collect();
    Some(Band {
        mean: at.iter().map(|v| mean(v)).collect(),
        std: at.iter().map(|v| std(v)).collect(),
        steps,
    })
}

/// The curve's value at `x`, inside its range.
fn interpolate(curve: &[(f64, f64)], x: f64) -> f64 {
    let i = curve.partition_point(|p| p.0 < x);
    if i == 0 {
        return curve[0].1;
    }
    if i == curve.len() {
        return curve[i - 1].1;
    }
    let ((x0, y0), (x1, y1)) = (curve[i - 1], curve[i]);
    if x1 == x0 {
        y1
    } else {
        y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_over_the_shared_range() {
        let a = [(0.0, 0.0), (10.0, 10.0), (20.0, 20.0)];
        let b = [(5.0, 0.0), (15.0, 20.0)];
        let band = band(&[&a, &b]).unwrap();
        assert_eq!(band.steps.len(), GRID_POINTS);
        assert_eq!((band.steps[0], band.steps[GRID_POINTS - 1]), (5.0, 15.0));
        // At 5: a = 5, b = 0; at 15: a = 15, b = 20.
        assert_eq!((band.mean[0], band.std[0]), (2.5, 2.5));
        assert_eq!(
            (band.mean[GRID_POINTS - 1], band.std[GRID_POINTS - 1]),
            (17.5, 2.5)
        );
        assert!(super::band(&[&a, &[(30.0, 1.0)]]).is_none());
        assert!(super::band(&[&a, &[]]).is_none());
    }
}
