//! Sample summaries with numpy's conventions: mean, variance with `ddof`,
//! standard deviation (ddof 0), median and linear-interpolation percentiles.

/// Arithmetic mean; NaN for an empty sample.
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sum of squared deviations from the mean divided by `n - ddof`
/// (`numpy.var(x, ddof=ddof)`); NaN when `n <= ddof`.
pub fn variance(x: &[f64], ddof: usize) -> f64 {
    if x.len() <= ddof {
        return f64::NAN;
    }
    let m = mean(x);
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - ddof) as f64
}

/// Population standard deviation, ddof 0 (`numpy.std(x)`).
pub fn std(x: &[f64]) -> f64 {
    variance(x, 0).sqrt()
}

/// `numpy.percentile(x, q)` with the default linear method, `q` in [0, 100];
/// NaN for an empty sample.
pub fn percentile(x: &[f64], q: f64) -> f64 {
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    percentile_sorted(&s, q)
}

/// [`percentile`] of an already sorted sample.
pub fn percentile_sorted(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = q / 100.0 * (n - 1) as f64;
    let lo = (h.floor() as usize).min(n - 1);
    let hi = (lo + 1).min(n - 1);
    let (a, b, t) = (sorted[lo], sorted[hi], h - lo as f64);
    // numpy's lerp: from the nearer end, so t = 1 gives b exactly.
    let d = b - a;
    if t >= 0.5 {
        b - d * (1.0 - t)
    } else {
        a + d * t
    }
}

/// Median (`numpy.median`): mean of the two middle values for even `n`.
pub fn median(x: &[f64]) -> f64 {
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_conventions() {
        let x = [1.0, 2.0, 4.0, 7.0];
        assert_eq!(mean(&x), 3.5);
        assert_eq!(variance(&x, 0), 5.25);
        assert_eq!(variance(&x, 1), 7.0);
        assert_eq!(std(&x), 5.25f64.sqrt());
        assert_eq!(median(&x), 3.0);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        // numpy.percentile([1,2,4,7], [0, 25, 50, 97.5, 100])
        assert_eq!(percentile(&x, 0.0), 1.0);
        assert_eq!(percentile(&x, 25.0), 1.75);
        assert_eq!(percentile(&x, 50.0), 3.0);
        assert!((percentile(&x, 97.5) - 6.775).abs() < 1e-12);
        assert_eq!(percentile(&x, 100.0), 7.0);
        assert!(mean(&[]).is_nan());
        assert!(variance(&[1.0], 1).is_nan());
    }
}
