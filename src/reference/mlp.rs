//! Transformer feed-forward: `h = relu(x·w1ᵀ + b1)`, `y = h·w2ᵀ + b2`.
use super::float::Float;
use super::linear::{linear_backward, linear_new};

/// Returns `(y [n, dout], h [n, hidden])` (h after the ReLU).
#[allow(clippy::too_many_arguments)]
pub fn mlp_forward<F: Float>(
    x: &[F],
    w1: &[F],
    b1: &[F],
    w2: &[F],
    b2: &[F],
    n: usize,
    din: usize,
    hidden: usize,
    dout: usize,
) -> (Vec<F>, Vec<F>) {
    let h = linear_new(x, w1, Some(b1), true, n, din, hidden);
    let y = linear_new(&h, w2, Some(b2), false, n, hidden, dout);
    (y, h)
}

/// Gradients `(dx, dw1, db1, dw2, db2)`.
pub struct MlpGradsF<F> {
    pub dx: Option<Vec<F>>,
    pub dw1: Vec<F>,
    pub db1: Vec<F>,
    pub dw2: Vec<F>,
    pub db2: Vec<F>,
}

#[allow(clippy::too_many_arguments)]
pub fn mlp_backward<F: Float>(
    x: &[F],
    w1: &[F],
    w2: &[F],
    h: &[F],
    dy: &[F],
    want_dx: bool,
    n: usize,
    din: usize,
    hidden: usize,
    dout: usize,
) -> MlpGradsF<F> {
    let g2 = linear_backward(h, w2, None, dy, false, true, true, true, n, hidden, dout);
    let dh = g2.dx.expect("mlp_backward: dh");
    // The first linear's ReLU output is h itself.
    let g1 = linear_backward(
        x,
        w1,
        Some(h),
        &dh,
        true,
        true,
        want_dx,
        true,
        n,
        din,
        hidden,
    );
    MlpGradsF {
        dx: g1.dx,
        dw1: g1.dw.expect("dw1"),
        db1: g1.db.expect("db1"),
        dw2: g2.dw.expect("dw2"),
        db2: g2.db.expect("db2"),
    }
}
