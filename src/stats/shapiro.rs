//! Shapiro–Wilk test of normality: W and its p-value by Royston's algorithm
//! AS R94 (Applied Statistics 44(4), 1995), as `scipy.stats.shapiro` computes
//! them (scipy's double-precision translation of the Fortran, uncensored).
//!
//! The coefficients come from Royston's polynomial approximations of the
//! normal order-statistic weights, the normal quantiles from AS 111 (`ppnd`)
//! and the normal tail from AS 66 (`alnorm`): the same approximations scipy
//! uses, so W and p agree with it to rounding, not only to the accuracy of
//! the approximations.

use serde::Serialize;

/// The statistic and its p-value (small p: evidence against normality).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Shapiro {
    #[serde(rename = "W")]
    pub w: f64,
    pub p: f64,
}

// Royston's polynomial coefficients, lowest order first.
const C1: [f64; 6] = [0.0, 0.221157, -0.147981, -2.07119, 4.434685, -2.706056];
const C2: [f64; 6] = [0.0, 0.042981, -0.293762, -1.752461, 5.682633, -3.582633];
const C3: [f64; 4] = [0.5440, -0.39978, 0.025054, -0.6714e-3];
const C4: [f64; 4] = [1.3822, -0.77857, 0.062767, -0.20322e-2];
const C5: [f64; 4] = [-1.5861, -0.31082, -0.083751, 0.38915e-2];
const C6: [f64; 3] = [-0.4803, -0.082676, 0.30302e-2];
const G: [f64; 2] = [-2.273, 0.459];
/// The p-value reported when W is beyond the range of the n <= 11 fit.
const SMALL: f64 = 1e-19;

/// Shapiro–Wilk W and p of the sample `x`; `None` for fewer than 3 values
/// (undefined). A sample of zero range gives W = 1, p = 1, as scipy returns
/// (it warns that the result may not be accurate).
pub fn shapiro(x: &[f64]) -> Option<Shapiro> {
    let n = x.len();
    if n < 3 {
        return None;
    }
    let mut y = x.to_vec();
    y.sort_by(f64::total_cmp);
    // scipy shifts by a middle value of the unsorted input (gh-15777): the
    // statistic is shift-invariant, the rounding is not.
    let shift = x[n / 2];
    for v in &mut y {
        *v -= shift;
    }
    Some(swilk(&y, &coefficients(n)))
}

/// The upper half of the antisymmetric weights a_1..a_{n/2} (positive; the
/// weight of the i-th smallest value is -a_i, of the i-th largest +a_i).
fn coefficients(n: usize) -> Vec<f64> {
    let nn2 = n / 2;
    let mut a = vec![0.0; nn2];
    if n == 3 {
        a[0] = std::f64::consts::SQRT_2 / 2.0;
        return a;
    }
    let an = n as f64;
    let an25 = an + 0.25;
    let mut summ2 = 0.0;
    for (i, ai) in a.iter_mut().enumerate() {
        *ai = ppnd((i as f64 + 1.0 - 0.375) / an25);
        summ2 += *ai * *ai;
    }
    summ2 *= 2.0;
    let ssumm2 = summ2.sqrt();
    let rsn = 1.0 / an.sqrt();
    let a1 = poly(&C1, rsn) - a[0] / ssumm2;
    let (first_scaled, fac) = if n > 5 {
        let a2 = -a[1] / ssumm2 + poly(&C2, rsn);
        let fac = ((summ2 - 2.0 * a[0] * a[0] - 2.0 * a[1] * a[1])
            / (1.0 - 2.0 * a1 * a1 - 2.0 * a2 * a2))
            .sqrt();
        a[1] = a2;
        (2, fac)
    } else {
        let fac = ((summ2 - 2.0 * a[0] * a[0]) / (1.0 - 2.0 * a1 * a1)).sqrt();
        (1, fac)
    };
    a[0] = a1;
    for ai in &mut a[first_scaled..] {
        *ai *= -1.0 / fac;
    }
    a
}

/// Weight of the `i`-th order statistic (0-based) of `n` from the half `a`.
fn weight(a: &[f64], n: usize, i: usize) -> f64 {
    let j = n - 1 - i;
    match i.cmp(&j) {
        std::cmp::Ordering::Less => -a[i],
        std::cmp::Ordering::Greater => a[j],
        std::cmp::Ordering::Equal => 0.0,
    }
}

/// AS R94 on sorted `x` with weights `a` (no censoring).
fn swilk(x: &[f64], a: &[f64]) -> Shapiro {
    let n = x.len();
    let an = n as f64;
    let range = x[n - 1] - x[0];
    if range < SMALL {
        return Shapiro { w: 1.0, p: 1.0 };
    }
    // W as the squared correlation of weights and values, scaled by the range
    // for accuracy (Royston's form: 1 - W computed without cancellation).
    let mut sa = 0.0;
    let mut sx = 0.0;
    for (i, &xi) in x.iter().enumerate() {
        sx += xi / range;
        sa += weight(a, n, i);
    }
    sa /= an;
    sx /= an;
    let (mut ssa, mut ssx, mut sax) = (0.0, 0.0, 0.0);
    for (i, &xi) in x.iter().enumerate() {
        let asa = weight(a, n, i) - sa;
        let xsx = xi / range - sx;
        ssa += asa * asa;
        ssx += xsx * xsx;
        sax += asa * xsx;
    }
    let ssassx = (ssa * ssx).sqrt();
    let w1 = (ssassx - sax) * (ssassx + sax) / (ssa * ssx);
    let w = 1.0 - w1;

    if n == 3 {
        // Exact for n = 3; W >= 3/4 in theory, clamped as scipy does (gh-18322).
        if w < 0.75 {
            return Shapiro { w: 0.75, p: 0.0 };
        }
        let pi6 = 6.0 / std::f64::consts::PI;
        return Shapiro {
            w,
            p: 1.0 - pi6 * w.sqrt().acos(),
        };
    }

    // Normalising transform of 1 - W (Royston 1992), then the normal tail.
    let mut y = w1.ln();
    let lnn = an.ln();
    let (m, s) = if n <= 11 {
        let gamma = poly(&G, an);
        if y >= gamma {
            return Shapiro { w, p: SMALL };
        }
        y = -(gamma - y).ln();
        (poly(&C3, an), poly(&C4, an).exp())
    } else {
        (poly(&C5, lnn), poly(&C6, lnn).exp())
    };
    Shapiro {
        w,
        p: alnorm_upper((y - m) / s),
    }
}

/// c[0] + c[1] x + c[2] x^2 + ..., in AS R94's order of operations.
fn poly(c: &[f64], x: f64) -> f64 {
    let nord = c.len();
    let mut res = c[0];
    if nord == 1 {
        return res;
    }
    let mut p = x * c[nord - 1];
    if nord == 2 {
        return res + p;
    }
    for &ci in c[1..nord - 1].iter().rev() {
        p = (p + ci) * x;
    }
    res += p;
    res
}

/// Upper tail of the standard normal from `x` (AS 66, with the 2001 wider
/// upper cut-off), as AS R94 uses it.
fn alnorm_upper(x: f64) -> f64 {
    const LTONE: f64 = 7.0;
    const UTZERO: f64 = 38.0;
    const CON: f64 = 1.28;
    let mut upper = true;
    let mut z = x;
    // NaN takes this branch too, as in AS 66.
    if z.is_nan() || z <= 0.0 {
        upper = false;
        z = -z;
    }
    if !(z <= LTONE || (upper && z <= UTZERO)) {
        return if upper { 0.0 } else { 1.0 };
    }
    let y = 0.5 * z * z;
    let tail = if z <= CON {
        0.5 - z
            * (0.398942280444
                - 0.399903438504 * y
                    / (y + 5.75885480458
                        - 29.8213557808
                            / (y + 2.62433121679 + 48.6959930692 / (y + 5.92885724438))))
    } else {
        0.398942280385 * (-y).exp()
            / (z - 3.8052e-8
                + 1.00000615302
                    / (z + 3.98064794e-4
                        + 1.98615381364
                            / (z - 0.151679116635
                                + 5.29330324926
                                    / (z + 4.8385912808
                                        - 15.1508972451
                                            / (z + 0.742380924027
                                                + 30.789933034 / (z + 3.99019417011))))))
    };
    if upper {
        tail
    } else {
        1.0 - tail
    }
}

/// Normal quantile of `p` (AS 111, about 7 digits), as AS R94 uses it for
/// the expected normal order statistics.
fn ppnd(p: f64) -> f64 {
    const SPLIT: f64 = 0.42;
    let q = p - 0.5;
    if q.abs() <= SPLIT {
        let r = q * q;
        let num = q
            * (((-25.44106049637 * r + 41.39119773534) * r + -18.61500062529) * r + 2.50662823884);
        return num
            / ((((3.13082909833 * r + -21.06224101826) * r + 23.08336743743) * r
                + -8.47351093090)
                * r
                + 1.0);
    }
    let mut r = if q > 0.0 { 1.0 - p } else { p };
    if r > 0.0 {
        r = (-r.ln()).sqrt();
    } else {
        return 0.0;
    }
    let num = ((2.32121276858 * r + 4.85014127135) * r + -2.29796479134) * r + -2.78718931138;
    let v = num / ((1.63706781897 * r + 3.54388924762) * r + 1.0);
    if q < 0.0 {
        -v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undefined_below_three() {
        assert_eq!(shapiro(&[]), None);
        assert_eq!(shapiro(&[1.0, 2.0]), None);
    }

    #[test]
    fn n3_equally_spaced_is_perfectly_normal() {
        // Three equally spaced values: W = 1 and the exact p = 1.
        let r = shapiro(&[1.0, 2.0, 3.0]).unwrap();
        assert!((r.w - 1.0).abs() < 1e-12, "{r:?}");
        assert!((r.p - 1.0).abs() < 1e-6, "{r:?}");
    }

    #[test]
    fn statistic_ignores_order_shift_and_scale() {
        let x = [
            0.3, -1.2, 2.5, 0.8, 0.1, -0.4, 1.9, 0.0, 3.3, -2.1, 0.6, 1.1, 0.2,
        ];
        let base = shapiro(&x).unwrap();
        let moved: Vec<f64> = x.iter().rev().map(|v| 10.0 + 3.0 * v).collect();
        let other = shapiro(&moved).unwrap();
        assert!((base.w - other.w).abs() < 1e-12);
        assert!((base.p - other.p).abs() < 1e-10);
        assert!(base.w > 0.0 && base.w <= 1.0 && base.p > 0.0 && base.p <= 1.0);
    }

    #[test]
    fn constant_sample_as_scipy() {
        assert_eq!(shapiro(&[2.0; 5]), Some(Shapiro { w: 1.0, p: 1.0 }));
    }

    #[test]
    fn helpers_match_their_tables() {
        assert!((ppnd(0.975) - 1.959964).abs() < 1e-6);
        assert!((ppnd(0.025) + 1.959964).abs() < 1e-6);
        assert!((ppnd(0.001) + 3.090232).abs() < 1e-5);
        assert!((alnorm_upper(1.959964) - 0.025).abs() < 1e-7);
        assert!((alnorm_upper(-1.0) - 0.841344746).abs() < 1e-8);
        assert!((alnorm_upper(3.0) - 0.001349898).abs() < 1e-8);
        assert_eq!(poly(&[1.0, 2.0, 3.0], 2.0), 17.0);
    }
}
