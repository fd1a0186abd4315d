//! LoRA linear `y = x·wᵀ + b + s·(x·A)·B` with `w [out, in]` and `b` frozen,
//! `A [in, r]`, `B [r, out]`. The backward gives dx, dA, dB and never dW.
use super::float::Float;
use super::gemm::gemm;
use super::linear::linear_forward;

/// Forward: returns `(y [n, dout], xa = x·A [n, r])`.
#[allow(clippy::too_many_arguments)]
pub fn lora_forward<F: Float>(
    x: &[F],
    w: &[F],
    b: Option<&[F]>,
    a: &[F],
    bm: &[F],
    s: F,
    n: usize,
    din: usize,
    dout: usize,
    r: usize,
) -> (Vec<F>, Vec<F>) {
    assert_eq!(a.len(), din * r, "lora: A must be [in, r]");
    assert_eq!(bm.len(), r * dout, "lora: B must be [r, out]");
    let mut y = vec![F::ZERO; n * dout];
    linear_forward(x, w, b, false, n, din, dout, &mut y);
    let mut xa = vec![F::ZERO; n * r];
    gemm(false, false, n, r, din, F::ONE, x, a, F::ZERO, &mut xa);
    gemm(false, false, n, dout, r, s, &xa, bm, F::ONE, &mut y);
    (y, xa)
}

/// Gradients of the LoRA linear: `dx [n, in]` (when asked), `dA [in, r]`, `dB [r, out]`.
pub struct LoraGradsF<F> {
    pub dx: Option<Vec<F>>,
    pub da: Vec<F>,
    pub dbm: Vec<F>,
}

#[allow(clippy::too_many_arguments)]
pub fn lora_backward<F: Float>(
    x: &[F],
    w: &[F],
    a: &[F],
    bm: &[F],
    xa: &[F],
    dy: &[F],
    s: F,
    want_dx: bool,
    n: usize,
    din: usize,
    dout: usize,
    r: usize,
) -> LoraGradsF<F> {
    assert_eq!(dy.len(), n * dout, "lora_backward: dy length");
    assert_eq!(xa.len(), n * r, "lora_backward: xa length");
    // dB = s·(xA)ᵀ·dy; dxa = s·dy·Bᵀ; dA = xᵀ·dxa; dx = dy·w + dxa·Aᵀ.
    let mut dbm = vec![F::ZERO; r * dout];
    gemm(true, false, r, dout, n, s, xa, dy, F::ZERO, &mut dbm);
    let mut dxa = vec![F::ZERO; n * r];
    gemm(false, true, n, r, dout, s, dy, bm, F::ZERO, &mut dxa);
    let mut da = vec![F::ZERO; din * r];
    gemm(true, false, din, r, n, F::ONE, x, &dxa, F::ZERO, &mut da);
    let dx = want_dx.then(|| {
        let mut dx = vec![F::ZERO; n * din];
        gemm(false, false, n, din, dout, F::ONE, dy, w, F::ZERO, &mut dx);
        gemm(false, true, n, din, r, F::ONE, &dxa, a, F::ONE, &mut dx);
        dx
    });
    LoraGradsF { dx, da, dbm }
}
