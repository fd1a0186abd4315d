//! Two-sided Mann–Whitney U test, as `scipy.stats.mannwhitneyu(x, y,
//! alternative='two-sided', use_continuity=True, method='auto')`.
//!
//! U is the statistic of the first sample (pairs with x > y, ties counted
//! one half). scipy's 'auto' rule: the exact null distribution when at least
//! one sample has at most 8 values and there are no ties; otherwise the
//! normal approximation with the tie-corrected variance and the continuity
//! correction.

use super::rank::average_ranks;
use serde::Serialize;
use statrs::function::erf::erfc;

/// How the p-value was computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Exact,
    Asymptotic,
}

/// U of the first sample, the two-sided p-value and how it was computed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MannWhitney {
    #[serde(rename = "U")]
    pub u: f64,
    pub p: f64,
    pub method: Method,
}

/// Largest size of the smaller sample for which 'auto' uses the exact test.
const EXACT_MAX_N: usize = 8;

/// The test with scipy's defaults ('auto' method, continuity correction).
/// Both samples must be non-empty.
pub fn mann_whitney(x: &[f64], y: &[f64]) -> MannWhitney {
    let (_, ties) = u_and_ties(x, y);
    let any_tie = ties.iter().any(|&t| t > 1);
    let method = if (x.len() > EXACT_MAX_N && y.len() > EXACT_MAX_N) || any_tie {
        Method::Asymptotic
    } else {
        Method::Exact
    };
    two_sided(x, y, method, true)
}

/// The test with the p-value computed by `method`; `continuity` applies to
/// the normal approximation only. With ties the exact p-value treats U as
/// the integer below it, as scipy does.
pub fn two_sided(x: &[f64], y: &[f64], method: Method, continuity: bool) -> MannWhitney {
    let (u1, ties) = u_and_ties(x, y);
    let (n1, n2) = (x.len(), y.len());
    let u = u1.max((n1 * n2) as f64 - u1);
    let exact = match method {
        Method::Exact => exact_sf(u as u64, n1, n2),
        Method::Asymptotic => None,
    };
    let (p, method) = match exact {
        Some(sf) => (2.0 * sf, Method::Exact),
        None => (
            2.0 * asymptotic_sf(u, n1, n2, &ties, continuity),
            Method::Asymptotic,
        ),
    };
    MannWhitney {
        u: u1,
        p: p.clamp(0.0, 1.0),
        method,
    }
}

/// U of `x` over `y`: the rank sum of `x` in the pooled sample minus its
/// least possible value; also the tie group sizes of the pooled sample.
pub fn u_and_ties(x: &[f64], y: &[f64]) -> (f64, Vec<usize>) {
    let pooled: Vec<f64> = x.iter().chain(y).copied().collect();
    let (ranks, ties) = average_ranks(&pooled);
    let n1 = x.len() as f64;
    let r1: f64 = ranks[..x.len()].iter().sum();
    (r1 - n1 * (n1 + 1.0) / 2.0, ties)
}

/// P(U >= k) under the null for samples of sizes `n1`, `n2` without ties,
/// from the exact count of arrangements; `None` when a count would not fit
/// in 128 bits (far beyond 8 values beside 10^5).
pub fn exact_sf(k: u64, n1: usize, n2: usize) -> Option<f64> {
    let counts = u_counts(n1, n2)?;
    let mn = (n1 * n2) as u64;
    // By symmetry P(U >= k) = P(U <= mn - k).
    let kc = mn.checked_sub(k)? as usize;
    let tail: f64 = counts[..=kc].iter().map(|&c| c as f64).sum();
    let total: f64 = counts.iter().map(|&c| c as f64).sum();
    Some(tail / total)
}

/// How many of the C(n1+n2, n1) arrangements give each U = 0..=n1 n2: the
/// coefficients of the Gaussian binomial [n1+n2 choose m]_q with
/// m = min(n1, n2), built as prod_{i=1..m} (1 - q^(n+i)) / (1 - q^i).
fn u_counts(n1: usize, n2: usize) -> Option<Vec<u128>> {
    let (m, n) = (n1.min(n2), n1.max(n2));
    let len = m * n + m + 1;
    let mut c = vec![0i128; len];
    c[0] = 1;
    for i in 1..=m {
        // Multiply by (1 - q^(n+i)), high coefficients first.
        let shift = n + i;
        for k in (shift..len).rev() {
            c[k] = c[k].checked_sub(c[k - shift])?;
        }
        // Divide by (1 - q^i) (exact): c[k] += c[k - i], low first.
        for k in i..len {
            c[k] = c[k].checked_add(c[k - i])?;
        }
    }
    c.truncate(m * n + 1);
    c.into_iter().map(|v| u128::try_from(v).ok()).collect()
}

/// P(U >= u) by the normal approximation: mean n1 n2 / 2, variance
/// n1 n2 / 12 ((n + 1) - sum(t^3 - t) / (n (n - 1))) over tie groups t, and
/// U lowered by 1/2 when `continuity`.
pub fn asymptotic_sf(u: f64, n1: usize, n2: usize, ties: &[usize], continuity: bool) -> f64 {
    let (a, b) = (n1 as f64, n2 as f64);
    let n = a + b;
    let tie_term: f64 = ties.iter().map(|&t| (t as f64).powi(3) - t as f64).sum();
    let s = (a * b / 12.0 * ((n + 1.0) - tie_term / (n * (n - 1.0)))).sqrt();
    let mut num = u - a * b / 2.0;
    if continuity {
        num -= 0.5;
    }
    let z = num / s;
    if z.is_nan() {
        return f64::NAN;
    }
    // Phi(-z) = erfc(z / sqrt 2) / 2; infinite z (all values equal) gives 0 or 1.
    0.5 * erfc(z / std::f64::consts::SQRT_2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_are_the_gaussian_binomial() {
        // Sizes 2 and 3: U in 0..=6 with counts 1 1 2 2 2 1 1 (sum C(5,2) = 10).
        let c = u_counts(2, 3).unwrap();
        assert_eq!(c, vec![1, 1, 2, 2, 2, 1, 1]);
        assert_eq!(u_counts(3, 2).unwrap(), c);
        let c = u_counts(8, 8).unwrap();
        assert_eq!(c.iter().sum::<u128>(), 12870);
        // Symmetric around n1 n2 / 2.
        assert!(c.iter().eq(c.iter().rev()));
    }

    #[test]
    fn exact_two_sided_p() {
        // x entirely above y, sizes 3 and 4: P(U >= 12) = 1/35, two-sided 2/35.
        let r = mann_whitney(&[5.0, 6.0, 7.0], &[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(r.method, Method::Exact);
        assert_eq!(r.u, 12.0);
        assert!((r.p - 2.0 / 35.0).abs() < 1e-15);
        // The statistic is the first sample's, the p-value symmetric.
        let s = mann_whitney(&[1.0, 2.0, 3.0, 4.0], &[5.0, 6.0, 7.0]);
        assert_eq!(s.u, 0.0);
        assert_eq!(s.p, r.p);
    }

    #[test]
    fn auto_rule() {
        let small: Vec<f64> = (0..8).map(|i| i as f64).collect();
        let large: Vec<f64> = (0..30).map(|i| i as f64 + 0.5).collect();
        assert_eq!(mann_whitney(&small, &large).method, Method::Exact);
        assert_eq!(
            mann_whitney(&large[..9], &large[9..18]).method,
            Method::Asymptotic
        );
        assert_eq!(
            mann_whitney(&[1.0, 2.0, 2.0], &[3.0, 4.0]).method,
            Method::Asymptotic
        );
    }

    #[test]
    fn all_equal_gives_one() {
        let r = mann_whitney(&[1.0; 4], &[1.0; 5]);
        assert_eq!(r.method, Method::Asymptotic);
        assert_eq!(r.u, 10.0);
        assert_eq!(r.p, 1.0);
    }

    #[test]
    fn exact_with_one_large_sample() {
        // 8 values against 2000: still exact under 'auto', and close to the
        // normal approximation at that size.
        let x: Vec<f64> = (0..8).map(|i| 3.0 * i as f64 + 1000.5).collect();
        let y: Vec<f64> = (0..2000).map(|i| i as f64).collect();
        let r = mann_whitney(&x, &y);
        assert_eq!(r.method, Method::Exact);
        let a = two_sided(&x, &y, Method::Asymptotic, true);
        assert!(r.p > 0.0 && (r.p - a.p).abs() < 0.01, "{r:?} {a:?}");
        assert_eq!(exact_sf(17, 2, 8), None);
    }
}
