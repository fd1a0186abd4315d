//! Comparing two samples of final scores: Welch's t-test when both look
//! normal, Mann–Whitney U otherwise.
//!
//! The rule: Shapiro–Wilk on each sample; when both have at least 3 values,
//! non-zero variance and Shapiro p > 0.05, Welch ("T"), else Mann–Whitney
//! ("M"). The reported p is the chosen test's.

use super::describe::{mean, std};
use super::mann_whitney::{mann_whitney, MannWhitney};
use super::shapiro::{shapiro, Shapiro};
use super::welch::{welch, Welch};
use serde::Serialize;

/// Shapiro–Wilk p above which a sample is taken as normal.
pub const NORMALITY_ALPHA: f64 = 0.05;

/// Which test decides.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Choice {
    /// Welch's t-test.
    T,
    /// Mann–Whitney U.
    M,
}

/// Both tests, the normality checks and the choice between them.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub n_a: usize,
    pub n_b: usize,
    pub mean_a: f64,
    pub std_a: f64,
    pub mean_b: f64,
    pub std_b: f64,
    /// `None` (JSON null) below 3 values.
    pub shapiro_a: Option<Shapiro>,
    pub shapiro_b: Option<Shapiro>,
    pub welch: Welch,
    pub mann_whitney: MannWhitney,
    pub chosen: Choice,
    /// p-value of the chosen test.
    pub p: f64,
}

/// Compares `a` with `b` (both non-empty); the Mann–Whitney U is `a`'s.
pub fn compare(a: &[f64], b: &[f64]) -> Comparison {
    let shapiro_a = shapiro(a);
    let shapiro_b = shapiro(b);
    let (std_a, std_b) = (std(a), std(b));
    let welch = welch(a, b);
    let mann_whitney = mann_whitney(a, b);
    let chosen = choose(shapiro_a, std_a, shapiro_b, std_b);
    Comparison {
        n_a: a.len(),
        n_b: b.len(),
        mean_a: mean(a),
        std_a,
        mean_b: mean(b),
        std_b,
        shapiro_a,
        shapiro_b,
        welch,
        mann_whitney,
        chosen,
        p: match chosen {
            Choice::T => welch.p,
            Choice::M => mann_whitney.p,
        },
    }
}

/// The choice rule from the two samples' Shapiro results (`None`: fewer than
/// 3 values) and standard deviations.
pub fn choose(
    shapiro_a: Option<Shapiro>,
    std_a: f64,
    shapiro_b: Option<Shapiro>,
    std_b: f64,
) -> Choice {
    let normal =
        |s: Option<Shapiro>, sd: f64| matches!(s, Some(s) if s.p > NORMALITY_ALPHA) && sd > 0.0;
    if normal(shapiro_a, std_a) && normal(shapiro_b, std_b) {
        Choice::T
    } else {
        Choice::M
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sw(p: f64) -> Option<Shapiro> {
        Some(Shapiro { w: 0.9, p })
    }

    #[test]
    fn rule() {
        assert_eq!(choose(sw(0.5), 1.0, sw(0.06), 1.0), Choice::T);
        assert_eq!(choose(sw(0.05), 1.0, sw(0.5), 1.0), Choice::M);
        assert_eq!(choose(sw(0.5), 1.0, sw(0.04), 1.0), Choice::M);
        assert_eq!(choose(None, 1.0, sw(0.5), 1.0), Choice::M);
        assert_eq!(choose(sw(1.0), 0.0, sw(0.5), 1.0), Choice::M);
    }

    #[test]
    fn constant_sample_goes_to_mann_whitney() {
        // Shapiro gives p = 1 for a constant sample; the variance check decides.
        let c = compare(&[1.0, 1.0, 1.0, 1.0], &[0.5, 1.5, 1.0, 2.0]);
        assert_eq!(c.shapiro_a.unwrap().p, 1.0);
        assert_eq!(c.chosen, Choice::M);
        assert_eq!(c.p, c.mann_whitney.p);
    }

    #[test]
    fn normal_looking_samples_go_to_welch() {
        let a = [4.1, 5.0, 5.3, 4.7, 5.9, 5.2, 4.4, 4.9];
        let b = [6.0, 6.4, 5.5, 6.9, 6.2, 5.8, 6.6, 7.1];
        let c = compare(&a, &b);
        assert_eq!(c.chosen, Choice::T, "{c:?}");
        assert_eq!(c.p, c.welch.p);
        assert_eq!((c.n_a, c.n_b), (8, 8));
    }
}
