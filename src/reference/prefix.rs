//! Prefix tokens: `p [m, d]`, shared by the batch, placed before `x [B, L, d]`.
use super::buffers::par_zeros;
use super::float::Float;
use rayon::prelude::*;

/// `[B, m + L, d]`.
pub fn prefix_concat<F: Float>(p: &[F], x: &[F], m: usize, b: usize, l: usize, d: usize) -> Vec<F> {
    assert_eq!(p.len(), m * d, "prefix_concat: p length");
    assert_eq!(x.len(), b * l * d, "prefix_concat: x length");
    let mut y = par_zeros(b * (m + l) * d);
    if (m + l) * d == 0 {
        return y;
    }
    y.par_chunks_mut((m + l) * d)
        .enumerate()
        .for_each(|(bi, yb)| {
            yb[..m * d].copy_from_slice(p);
            yb[m * d..].copy_from_slice(&x[bi * l * d..(bi + 1) * l * d]);
        });
    y
}

/// `dy [B, m + L, d]` → `(dp [m, d]` summed over the batch in batch order, `dx [B, L, d])`.
pub fn prefix_concat_backward<F: Float>(
    dy: &[F],
    m: usize,
    b: usize,
    l: usize,
    d: usize,
) -> (Vec<F>, Vec<F>) {
    let t = m + l;
    assert_eq!(dy.len(), b * t * d, "prefix_concat_backward: dy length");
    let mut dp = vec![F::ZERO; m * d];
    // Each task owns a column block of dp and walks the batch in order.
    dp.par_chunks_mut(64).enumerate().for_each(|(ci, out)| {
        let off = ci * 64;
        for bi in 0..b {
            let src = &dy[bi * t * d + off..bi * t * d + off + out.len()];
            for (o, &v) in out.iter_mut().zip(src) {
                *o += v;
            }
        }
    });
    let mut dx = par_zeros(b * l * d);
    if l * d > 0 {
        dx.par_chunks_mut(l * d).enumerate().for_each(|(bi, o)| {
            o.copy_from_slice(&dy[bi * t * d + m * d..(bi + 1) * t * d]);
        });
    }
    (dp, dx)
}
