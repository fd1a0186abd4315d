//! A table cell against a reference method: the p-value of the test the
//! choice rule of `stats::compare` picks (Welch "T" or Mann–Whitney "M"),
//! on the per-seed final returns.

use crate::stats::compare::{compare, Choice};

/// p below which a cell is marked († against Zero Shot, ‡ against Scratch).
pub const ALPHA: f64 = 0.01;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PValue {
    /// `None` where the test has no p (e.g. one seed on a side for Welch).
    pub p: Option<f64>,
    pub test: Choice,
}

impl PValue {
    pub fn of(sample: &[f64], reference: &[f64]) -> PValue {
        let c = compare(sample, reference);
        PValue {
            p: c.p.is_finite().then_some(c.p),
            test: c.chosen,
        }
    }

    pub fn significant(&self) -> bool {
        self.p.is_some_and(|p| p < ALPHA)
    }

    /// `1.23e-04 T`.
    pub fn text(&self) -> String {
        let p = self.p.map_or("n/a".to_string(), |p| {
            if p < 1e-3 {
                format!("{p:.2e}")
            } else {
                format!("{p:.4}")
            }
        });
        format!("{p} {:?}", self.test)
    }
}
