//! Layer norm over the last dimension, affine, eps 1e-5 (PyTorch's).
use super::buffers::par_zeros;
use super::elementwise::{dot, lane_sum};
use super::float::Float;
use super::reduce::col_sum_map;
use rayon::prelude::*;

pub const LN_EPS: f64 = 1e-5;
const ROWS_PER_TASK: usize = 64;

/// Forward over `x [n, c]`: returns `(y, mean [n], rstd [n])`.
pub fn layernorm_forward<F: Float>(
    x: &[F],
    gamma: &[F],
    beta: &[F],
    n: usize,
    c: usize,
) -> (Vec<F>, Vec<F>, Vec<F>) {
    assert_eq!(x.len(), n * c, "layernorm: x length");
    assert_eq!(gamma.len(), c, "layernorm: gamma length");
    assert_eq!(beta.len(), c, "layernorm: beta length");
    let mut y = par_zeros(n * c);
    let mut mean = vec![F::ZERO; n];
    let mut rstd = vec![F::ZERO; n];
    let eps = F::from_f64(LN_EPS);
    let inv_c = F::ONE / F::from_f64(c as f64);
    let step = ROWS_PER_TASK * c;
    y.par_chunks_mut(step.max(1))
        .zip(mean.par_chunks_mut(ROWS_PER_TASK))
        .zip(rstd.par_chunks_mut(ROWS_PER_TASK))
        .enumerate()
        .for_each(|(t, ((yc, mc), rc))| {
            for (i, (yr, (m_out, r_out))) in yc
                .chunks_mut(c)
                .zip(mc.iter_mut().zip(rc.iter_mut()))
                .enumerate()
            {
                let row = t * ROWS_PER_TASK + i;
                let xr = &x[row * c..(row + 1) * c];
                // Two passes: mean, then the centred variance (biased, as PyTorch).
                let m = lane_sum(c, |i| xr[i]) * inv_c;
                let var = lane_sum(c, |i| (xr[i] - m) * (xr[i] - m)) * inv_c;
                let r = F::ONE / (var + eps).sqrt();
                for ((o, &v), (&g, &b)) in yr.iter_mut().zip(xr).zip(gamma.iter().zip(beta)) {
                    *o = (v - m) * r * g + b;
                }
                *m_out = m;
                *r_out = r;
            }
        });
    (y, mean, rstd)
}

/// Backward: `dx`, and `(dgamma, dbeta)` when `want_param_grads`.
#[allow(clippy::type_complexity)]
pub fn layernorm_backward<F: Float>(
    x: &[F],
    gamma: &[F],
    mean: &[F],
    rstd: &[F],
    dy: &[F],
    n: usize,
    c: usize,
    want_param_grads: bool,
) -> (Vec<F>, Option<(Vec<F>, Vec<F>)>) {
    assert_eq!(x.len(), n * c, "layernorm_backward: x length");
    assert_eq!(dy.len(), n * c, "layernorm_backward: dy length");
    assert_eq!(mean.len(), n, "layernorm_backward: mean length");
    assert_eq!(rstd.len(), n, "layernorm_backward: rstd length");
    let inv_c = F::ONE / F::from_f64(c as f64);
    let mut dx = par_zeros(n * c);
    dx.par_chunks_mut((ROWS_PER_TASK * c).max(1))
        .enumerate()
        .for_each(|(t, dxc)| {
            for (i, dxr) in dxc.chunks_mut(c).enumerate() {
                let row = t * ROWS_PER_TASK + i;
                let xr = &x[row * c..(row + 1) * c];
                let gr = &dy[row * c..(row + 1) * c];
                let (m, r) = (mean[row], rstd[row]);
                // dx = rstd · (dxhat − mean(dxhat) − xhat · mean(dxhat · xhat)).
                let s1 = dot(gr, gamma) * inv_c;
                let s2 = lane_sum(c, |i| gr[i] * gamma[i] * (xr[i] - m) * r) * inv_c;
                for (((o, &v), &g), &ga) in dxr.iter_mut().zip(xr).zip(gr).zip(gamma) {
                    let xh = (v - m) * r;
                    *o = r * (g * ga - s1 - xh * s2);
                }
            }
        });
    let params = want_param_grads.then(|| {
        // One pass gives [dgamma | dbeta] side by side.
        let both = col_sum_map(n, 2 * c, |row, acc| {
            let xr = &x[row * c..(row + 1) * c];
            let gr = &dy[row * c..(row + 1) * c];
            let (m, r) = (mean[row], rstd[row]);
            let (ag, ab) = acc.split_at_mut(c);
            for (((a, b), &v), &g) in ag.iter_mut().zip(ab.iter_mut()).zip(xr).zip(gr) {
                *a += g * (v - m) * r;
                *b += g;
            }
        });
        (both[..c].to_vec(), both[c..].to_vec())
    });
    (dx, params)
}
