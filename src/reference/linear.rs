//! Linear layer `y = relu?(x·wᵀ + b)`, `w [out, in]` (PyTorch layout).
use super::buffers::par_new;
use super::float::Float;
use super::gemm::{gemm, gemm_bias_relu, gemm_new};
use super::reduce::col_sum;
use std::mem::MaybeUninit;

/// Forward: `y [n, dout] = relu?(x [n, din] · w [dout, din]ᵀ + b)`.
#[allow(clippy::too_many_arguments)]
pub fn linear_forward<F: Float>(
    x: &[F],
    w: &[F],
    b: Option<&[F]>,
    relu: bool,
    n: usize,
    din: usize,
    dout: usize,
    y: &mut [F],
) {
    if let Some(b) = b {
        assert_eq!(b.len(), dout, "linear: bias length");
    }
    gemm_bias_relu(false, true, n, dout, din, F::ONE, x, w, F::ZERO, y, b, relu);
}

/// A fresh `y [n, dout] = relu?(x [n, din] · w [dout, din]ᵀ + b)`.
#[allow(clippy::too_many_arguments)]
pub fn linear_new<F: Float>(
    x: &[F],
    w: &[F],
    b: Option<&[F]>,
    relu: bool,
    n: usize,
    din: usize,
    dout: usize,
) -> Vec<F> {
    if let Some(b) = b {
        assert_eq!(b.len(), dout, "linear: bias length");
    }
    gemm_new(false, true, n, dout, din, F::ONE, x, w, b, relu)
}

/// `dz = dy · 1[y > 0]` (the ReLU's gradient given its output).
pub fn relu_backward<F: Float>(y: &[F], dy: &[F]) -> Vec<F> {
    assert_eq!(y.len(), dy.len(), "relu_backward: lengths");
    // Both loads before the select, over equal-length slices, so LLVM
    // vectorises it (a load of dy only under the branch compiled to a
    // scalar branch per element).
    // SAFETY: each piece o gets o.len() values.
    unsafe {
        par_new(dy.len(), |s, o: &mut [MaybeUninit<F>]| {
            let n = o.len();
            let (g, yy) = (&dy[s..s + n], &y[s..s + n]);
            for i in 0..n {
                let (gi, yi) = (g[i], yy[i]);
                o[i].write(if yi > F::ZERO { gi } else { F::ZERO });
            }
        })
    }
}

/// What a linear backward returns: `dx [n, din]`, `dw [dout, din]`, `db [dout]`.
pub struct LinearGradsF<F> {
    pub dx: Option<Vec<F>>,
    pub dw: Option<Vec<F>>,
    pub db: Option<Vec<F>>,
}

/// Backward of `linear_forward`. `y` (the forward output) is needed only with
/// `relu`; `db` comes with `want_dw` when `has_bias`.
#[allow(clippy::too_many_arguments)]
pub fn linear_backward<F: Float>(
    x: &[F],
    w: &[F],
    y: Option<&[F]>,
    dy: &[F],
    relu: bool,
    has_bias: bool,
    want_dx: bool,
    want_dw: bool,
    n: usize,
    din: usize,
    dout: usize,
) -> LinearGradsF<F> {
    assert_eq!(dy.len(), n * dout, "linear_backward: dy length");
    let dz_owned;
    let dz: &[F] = if relu {
        let y = y.expect("linear_backward: relu needs the forward output y");
        dz_owned = relu_backward(y, dy);
        &dz_owned
    } else {
        dy
    };
    let dx = want_dx.then(|| gemm_new(false, false, n, din, dout, F::ONE, dz, w, None, false));
    let dw = want_dw.then(|| {
        let mut dw = vec![F::ZERO; dout * din];
        gemm(true, false, dout, din, n, F::ONE, dz, x, F::ZERO, &mut dw);
        dw
    });
    let db = (want_dw && has_bias).then(|| col_sum(dz, n, dout));
    LinearGradsF { dx, dw, db }
}
