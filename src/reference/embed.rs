//! Limb embedding `y [B, L, d] = ((obs·wᵀ + b)·scale + pos[0:L])·(1 − mask)`,
//! `obs [B, L, f]`, `w [d, f]`, `pos [P, d]` (P ≥ L), `mask [B, L]` (1 = pad).
use super::buffers::par_zeros;
use super::float::Float;
use super::gemm::{gemm, gemm_new};
use super::reduce::{col_sum, col_sum_map};
use rayon::prelude::*;

#[allow(clippy::too_many_arguments)]
pub fn embed_forward<F: Float>(
    obs: &[F],
    w: &[F],
    b: &[F],
    pos: &[F],
    mask: &[F],
    scale: F,
    bsz: usize,
    l: usize,
    f: usize,
    d: usize,
) -> Vec<F> {
    assert_eq!(obs.len(), bsz * l * f, "embed: obs length");
    assert_eq!(w.len(), d * f, "embed: w must be [d, f]");
    assert_eq!(b.len(), d, "embed: b length");
    assert!(
        pos.len() >= l * d && pos.len() % d.max(1) == 0,
        "embed: pos must be [P >= L, d]"
    );
    assert_eq!(mask.len(), bsz * l, "embed: mask length");
    let n = bsz * l;
    let mut y = gemm_new(false, true, n, d, f, F::ONE, obs, w, None, false);
    if d == 0 {
        return y;
    }
    y.par_chunks_mut(d).enumerate().for_each(|(row, yr)| {
        let keep = F::ONE - mask[row];
        let pr = &pos[(row % l) * d..(row % l + 1) * d];
        for ((v, &bb), &pp) in yr.iter_mut().zip(b).zip(pr) {
            *v = ((*v + bb) * scale + pp) * keep;
        }
    });
    y
}

/// Returns `(dw [d, f], db [d], dpos [L, d])`.
#[allow(clippy::too_many_arguments)]
pub fn embed_backward<F: Float>(
    obs: &[F],
    mask: &[F],
    dy: &[F],
    scale: F,
    bsz: usize,
    l: usize,
    f: usize,
    d: usize,
) -> (Vec<F>, Vec<F>, Vec<F>) {
    let n = bsz * l;
    assert_eq!(obs.len(), n * f, "embed_backward: obs length");
    assert_eq!(mask.len(), n, "embed_backward: mask length");
    assert_eq!(dy.len(), n * d, "embed_backward: dy length");
    // dz = dy·(1 − mask)·scale feeds w and b; dy·(1 − mask) feeds pos.
    let mut dz = par_zeros(n * d);
    if d > 0 {
        dz.par_chunks_mut(d).enumerate().for_each(|(row, o)| {
            let k = (F::ONE - mask[row]) * scale;
            for (o, &g) in o.iter_mut().zip(&dy[row * d..(row + 1) * d]) {
                *o = g * k;
            }
        });
    }
    let mut dw = vec![F::ZERO; d * f];
    gemm(true, false, d, f, n, F::ONE, &dz, obs, F::ZERO, &mut dw);
    let db = col_sum(&dz, n, d);
    let dpos = col_sum_map(bsz, l * d, |bi, acc| {
        for li in 0..l {
            let keep = F::ONE - mask[bi * l + li];
            let g = &dy[(bi * l + li) * d..(bi * l + li + 1) * d];
            for (a, &v) in acc[li * d..(li + 1) * d].iter_mut().zip(g) {
                *a += v * keep;
            }
        }
    });
    (dw, db, dpos)
}
