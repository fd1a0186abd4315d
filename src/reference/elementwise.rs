//! Elementwise and layout kernels: add, scale, the heightfield feature
//! broadcast onto every token, and the mean over real tokens.
use super::buffers::{par_new, par_zeros};
use super::float::Float;
use rayon::prelude::*;
use std::mem::MaybeUninit;

pub fn add<F: Float>(a: &[F], b: &[F]) -> Vec<F> {
    assert_eq!(a.len(), b.len(), "add: lengths differ");
    // SAFETY: each piece o gets o.len() sums (a and b are as long as y).
    unsafe {
        par_new(a.len(), |s, o: &mut [MaybeUninit<F>]| {
            let (x, z) = (&a[s..s + o.len()], &b[s..s + o.len()]);
            for ((o, &x), &z) in o.iter_mut().zip(x).zip(z) {
                o.write(x + z);
            }
        })
    }
}

/// `x` by rows of `x.len() / mask.len()`, each times `1 − mask[row]`.
pub fn mask_rows<F: Float>(x: &[F], mask: &[F]) -> Vec<F> {
    let c = x.len() / mask.len().max(1);
    let mut y = par_zeros(x.len());
    if c == 0 {
        return y;
    }
    y.par_chunks_mut(c)
        .zip(x.par_chunks(c))
        .zip(mask.par_iter())
        .for_each(|((o, xr), &m)| {
            let keep = F::ONE - m;
            for (o, &v) in o.iter_mut().zip(xr) {
                *o = v * keep;
            }
        });
    y
}

/// `x` by rows of `g.len()`, each times `g` channel by channel.
pub fn mul_channels<F: Float>(x: &[F], g: &[F]) -> Vec<F> {
    let c = g.len();
    let mut y = par_zeros(x.len());
    if c == 0 {
        return y;
    }
    y.par_chunks_mut(c)
        .zip(x.par_chunks(c))
        .for_each(|(o, xr)| {
            for ((o, &v), &w) in o.iter_mut().zip(xr).zip(g) {
                *o = v * w;
            }
        });
    y
}

/// `dg [c] = Σ_rows dy ⊙ x` over rows of `c`, summed in row order (one
/// accumulator per channel, so the result does not depend on the threads).
pub fn mul_channels_dg<F: Float>(x: &[F], dy: &[F], c: usize) -> Vec<F> {
    assert_eq!(x.len(), dy.len(), "mul_channels backward: x and dy differ");
    let mut dg = vec![F::ZERO; c];
    if c == 0 {
        return dg;
    }
    for (xr, dr) in x.chunks(c).zip(dy.chunks(c)) {
        for ((a, &v), &d) in dg.iter_mut().zip(xr).zip(dr) {
            *a = *a + v * d;
        }
    }
    dg
}

pub fn relu<F: Float>(a: &[F]) -> Vec<F> {
    // SAFETY: each piece o gets o.len() values of a.
    unsafe {
        par_new(a.len(), |s, o: &mut [MaybeUninit<F>]| {
            let x = &a[s..s + o.len()];
            for (o, &x) in o.iter_mut().zip(x) {
                o.write(if x > F::ZERO { x } else { F::ZERO });
            }
        })
    }
}

pub fn scale<F: Float>(a: &[F], s: F) -> Vec<F> {
    // SAFETY: each piece o gets o.len() values of a.
    unsafe {
        par_new(a.len(), |st, o: &mut [MaybeUninit<F>]| {
            let x = &a[st..st + o.len()];
            for (o, &x) in o.iter_mut().zip(x) {
                o.write(x * s);
            }
        })
    }
}

/// `tok [B, S, d]`, `feat [B, h]` → `[B, S, d + h]`.
pub fn concat_broadcast<F: Float>(
    tok: &[F],
    feat: &[F],
    b: usize,
    s: usize,
    d: usize,
    h: usize,
) -> Vec<F> {
    assert_eq!(tok.len(), b * s * d, "concat_broadcast: tok length");
    assert_eq!(feat.len(), b * h, "concat_broadcast: feat length");
    let w = d + h;
    let mut y = par_zeros(b * s * w);
    if w == 0 {
        return y;
    }
    y.par_chunks_mut(w).enumerate().for_each(|(row, o)| {
        let bi = row / s.max(1);
        o[..d].copy_from_slice(&tok[row * d..(row + 1) * d]);
        o[d..].copy_from_slice(&feat[bi * h..(bi + 1) * h]);
    });
    y
}

/// `dy [B, S, d + h]` → `(dtok [B, S, d], dfeat [B, h])`, dfeat summed over S in order.
pub fn concat_broadcast_backward<F: Float>(
    dy: &[F],
    b: usize,
    s: usize,
    d: usize,
    h: usize,
) -> (Vec<F>, Vec<F>) {
    let w = d + h;
    assert_eq!(dy.len(), b * s * w, "concat_broadcast_backward: dy length");
    let mut dtok = par_zeros(b * s * d);
    let mut dfeat = vec![F::ZERO; b * h];
    if d > 0 {
        dtok.par_chunks_mut(d).enumerate().for_each(|(row, o)| {
            o.copy_from_slice(&dy[row * w..row * w + d]);
        });
    }
    if h > 0 {
        dfeat.par_chunks_mut(h).enumerate().for_each(|(bi, o)| {
            for si in 0..s {
                let row = bi * s + si;
                for (o, &v) in o.iter_mut().zip(&dy[row * w + d..(row + 1) * w]) {
                    *o += v;
                }
            }
        });
    }
    (dtok, dfeat)
}

/// Real-token count per sample (at least 1, so an all-padding sample gives 0).
fn counts<F: Float>(mask: &[F], b: usize, s: usize) -> Vec<F> {
    (0..b)
        .map(|bi| {
            let c: F = mask[bi * s..(bi + 1) * s].iter().map(|&m| F::ONE - m).sum();
            c.max(F::ONE)
        })
        .collect()
}

/// `x [B, S, c]`, `mask [B, S]` → `[B, c]`: mean over the real tokens.
pub fn masked_token_mean<F: Float>(x: &[F], mask: &[F], b: usize, s: usize, c: usize) -> Vec<F> {
    assert_eq!(x.len(), b * s * c, "masked_token_mean: x length");
    assert_eq!(mask.len(), b * s, "masked_token_mean: mask length");
    let cnt = counts(mask, b, s);
    let mut y = vec![F::ZERO; b * c];
    if c == 0 {
        return y;
    }
    y.par_chunks_mut(c).enumerate().for_each(|(bi, o)| {
        for si in 0..s {
            let keep = F::ONE - mask[bi * s + si];
            if keep == F::ZERO {
                continue;
            }
            for (o, &v) in o
                .iter_mut()
                .zip(&x[(bi * s + si) * c..(bi * s + si + 1) * c])
            {
                *o += keep * v;
            }
        }
        let inv = F::ONE / cnt[bi];
        o.iter_mut().for_each(|v| *v *= inv);
    });
    y
}

/// `dy [B, c]` → `dx [B, S, c]`, zero on padding.
pub fn masked_token_mean_backward<F: Float>(
    dy: &[F],
    mask: &[F],
    b: usize,
    s: usize,
    c: usize,
) -> Vec<F> {
    assert_eq!(dy.len(), b * c, "masked_token_mean_backward: dy length");
    assert_eq!(mask.len(), b * s, "masked_token_mean_backward: mask length");
    let cnt = counts(mask, b, s);
    let mut dx = par_zeros(b * s * c);
    if c == 0 {
        return dx;
    }
    dx.par_chunks_mut(c).enumerate().for_each(|(row, o)| {
        let bi = row / s;
        let k = (F::ONE - mask[row]) / cnt[bi];
        for (o, &g) in o.iter_mut().zip(&dy[bi * c..(bi + 1) * c]) {
            *o = g * k;
        }
    });
    dx
}

/// Lanes of the fixed-order dot product below.
const DOT_LANES: usize = 8;

/// `Σ a_i b_i` over `DOT_LANES` interleaved partial sums added in lane order:
/// a fixed order (so deterministic) that the compiler can vectorise.
#[inline]
pub fn dot<F: Float>(a: &[F], b: &[F]) -> F {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [F::ZERO; DOT_LANES];
    let mut ca = a.chunks_exact(DOT_LANES);
    let mut cb = b.chunks_exact(DOT_LANES);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for l in 0..DOT_LANES {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = F::ZERO;
    for v in acc {
        s += v;
    }
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += *x * *y;
    }
    s
}

/// `y += alpha · x`.
#[inline]
pub fn axpy<F: Float>(y: &mut [F], alpha: F, x: &[F]) {
    debug_assert_eq!(x.len(), y.len());
    for (o, &v) in y.iter_mut().zip(x) {
        *o += alpha * v;
    }
}

/// `Σ f(i)` for `i < n` over `DOT_LANES` interleaved partial sums, in the
/// same fixed order as `dot`.
#[inline]
pub fn lane_sum<F: Float>(n: usize, f: impl Fn(usize) -> F) -> F {
    let mut acc = [F::ZERO; DOT_LANES];
    let full = n / DOT_LANES * DOT_LANES;
    for base in (0..full).step_by(DOT_LANES) {
        for (l, a) in acc.iter_mut().enumerate() {
            *a += f(base + l);
        }
    }
    let mut s = F::ZERO;
    for v in acc {
        s += v;
    }
    for i in full..n {
        s += f(i);
    }
    s
}
