//! Welch's two-sided t-test for two samples with unequal variances
//! (`scipy.stats.ttest_ind(a, b, equal_var=False)`).

use super::describe::{mean, variance};
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// t statistic, Welch–Satterthwaite degrees of freedom and two-sided p.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Welch {
    pub t: f64,
    #[serde(skip)]
    pub df: f64,
    pub p: f64,
}

/// Welch's test of equal means. A sample of one value has no variance: t and
/// p are NaN. Both variances zero: t = ±inf and p = 0 when the means
/// differ, NaN when they are equal (scipy's values).
pub fn welch(a: &[f64], b: &[f64]) -> Welch {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let vna = variance(a, 1) / na;
    let vnb = variance(b, 1) / nb;
    let mut df = (vna + vnb).powi(2) / (vna.powi(2) / (na - 1.0) + vnb.powi(2) / (nb - 1.0));
    if df.is_nan() {
        // Zero variances: df does not matter as long as it is a number.
        df = 1.0;
    }
    let t = (mean(a) - mean(b)) / (vna + vnb).sqrt();
    Welch {
        t,
        df,
        p: two_sided_p(t, df),
    }
}

/// 2 P(T > |t|) for Student's t with `df` degrees of freedom; NaN when t or
/// df is not a number.
fn two_sided_p(t: f64, df: f64) -> f64 {
    if t.is_nan() {
        return f64::NAN;
    }
    match StudentsT::new(0.0, 1.0, df) {
        Ok(dist) => 2.0 * dist.sf(t.abs()),
        Err(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed() {
        // a: mean 2, var 1; b: mean 5, var 4 (ddof 1), n = 3 each.
        let r = welch(&[1.0, 2.0, 3.0], &[3.0, 5.0, 7.0]);
        let se = (1.0f64 / 3.0 + 4.0 / 3.0).sqrt();
        assert!((r.t - (-3.0 / se)).abs() < 1e-12);
        let df =
            (5.0f64 / 3.0).powi(2) / ((1.0f64 / 3.0).powi(2) / 2.0 + (4.0f64 / 3.0).powi(2) / 2.0);
        assert!((r.df - df).abs() < 1e-12);
        assert!(r.p > 0.0 && r.p < 1.0);
        // Symmetric in the order of the samples.
        let s = welch(&[3.0, 5.0, 7.0], &[1.0, 2.0, 3.0]);
        assert_eq!(s.t, -r.t);
        assert!((s.p - r.p).abs() < 1e-15);
    }

    #[test]
    fn degenerate_samples() {
        assert!(welch(&[1.0], &[2.0, 3.0]).p.is_nan());
        let r = welch(&[1.0, 1.0], &[2.0, 2.0]);
        assert_eq!((r.t, r.p), (f64::NEG_INFINITY, 0.0));
        let r = welch(&[1.0, 1.0], &[1.0, 1.0]);
        assert!(r.t.is_nan() && r.p.is_nan());
        let r = welch(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]);
        assert_eq!((r.t, r.p), (0.0, 1.0));
    }
}
