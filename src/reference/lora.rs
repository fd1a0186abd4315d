//! LoRA linear `y = x·wᵀ + b + s·(x·A)·B` with `w [out, in]` and `b` frozen,
//! `A [in, r]`, `B [r, out]`. The backward gives dx, dA, dB and never dW.
use super::float::Float;
use super::gemm::{gemm, gemm_new_plus, Plus};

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
    if let Some(b) = b {
        assert_eq!(b.len(), dout, "lora: bias length");
    }
    let mut xa = vec![F::ZERO; n * r];
    gemm(false, false, n, r, din, F::ONE, x, a, F::ZERO, &mut xa);
    // x·wᵀ and s·(xA)·B in one product (one pass over y), then the bias.
    let plus = Plus {
        k: r,
        a: &xa,
        b: bm,
        tb: false,
        s,
    };
    let y = gemm_new_plus(true, n, dout, din, F::ONE, x, w, plus, b, false);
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
    // dy·w and dxa·Aᵀ in one product.
    let dx = want_dx.then(|| {
        let plus = Plus {
            k: r,
            a: &dxa,
            b: a,
            tb: true,
            s: F::ONE,
        };
        gemm_new_plus(false, n, din, dout, F::ONE, dy, w, plus, None, false)
    });
    LoraGradsF { dx, da, dbm }
}
