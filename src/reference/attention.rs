//! Multi-head self-attention core with PyTorch nn.MultiheadAttention
//! semantics, given the in-projection's output `qkv [B, S, 3d]`: q, k, v are
//! the three blocks of d, each split into `heads` contiguous chunks of
//! `dh = d / heads`; scores are scaled by 1/sqrt(dh); a key with mask 1.0 is
//! padding and gets probability zero. The projections around the core are
//! ordinary linears.
//!
//! A query whose keys are all padding would be NaN in PyTorch; here its
//! probabilities and context are zero (no real robot has zero limbs, and the
//! prefix tokens are never masked, so this only guards against NaNs).
use super::buffers::par_zeros;
use super::elementwise::{axpy, dot};
use super::float::Float;
use rayon::prelude::*;

fn check(qkv: usize, b: usize, s: usize, d: usize, heads: usize) {
    assert!(
        heads > 0 && d % heads == 0,
        "attention: d {d} not divisible by heads {heads}"
    );
    assert_eq!(qkv, b * s * 3 * d, "attention: qkv length");
}

/// Forward: returns `(ctx [B, S, d], probs [B, heads, S, S])`.
pub fn attention_forward<F: Float>(
    qkv: &[F],
    key_mask: &[F],
    b: usize,
    s: usize,
    d: usize,
    heads: usize,
) -> (Vec<F>, Vec<F>) {
    check(qkv.len(), b, s, d, heads);
    assert_eq!(key_mask.len(), b * s, "attention: key_mask length");
    let dh = d / heads;
    let scale = F::ONE / F::from_f64(dh as f64).sqrt();
    let mut ctx = par_zeros(b * s * d);
    let mut probs = par_zeros(b * heads * s * s);
    if b == 0 || s == 0 {
        return (ctx, probs);
    }
    ctx.par_chunks_mut(s * d)
        .zip(probs.par_chunks_mut(heads * s * s))
        .enumerate()
        .for_each(|(bi, (cb, pb))| {
            let base = &qkv[bi * s * 3 * d..(bi + 1) * s * 3 * d];
            let mask = &key_mask[bi * s..(bi + 1) * s];
            for h in 0..heads {
                let p_h = &mut pb[h * s * s..(h + 1) * s * s];
                for i in 0..s {
                    let q = &base[i * 3 * d + h * dh..i * 3 * d + (h + 1) * dh];
                    let prow = &mut p_h[i * s..(i + 1) * s];
                    let mut mx = F::NEG_INFINITY;
                    for j in 0..s {
                        prow[j] = if mask[j] > F::from_f64(0.5) {
                            F::NEG_INFINITY
                        } else {
                            let k = &base[j * 3 * d + d + h * dh..j * 3 * d + d + (h + 1) * dh];
                            dot(q, k) * scale
                        };
                        mx = mx.max(prow[j]);
                    }
                    if mx == F::NEG_INFINITY {
                        prow.iter_mut().for_each(|p| *p = F::ZERO);
                        continue;
                    }
                    let mut sum = F::ZERO;
                    for p in prow.iter_mut() {
                        *p = if *p == F::NEG_INFINITY {
                            F::ZERO
                        } else {
                            (*p - mx).exp()
                        };
                        sum += *p;
                    }
                    let inv = F::ONE / sum;
                    prow.iter_mut().for_each(|p| *p *= inv);
                    let out = &mut cb[i * d + h * dh..i * d + (h + 1) * dh];
                    for (j, &p) in prow.iter().enumerate() {
                        if p == F::ZERO {
                            continue;
                        }
                        axpy(
                            out,
                            p,
                            &base[j * 3 * d + 2 * d + h * dh..j * 3 * d + 2 * d + (h + 1) * dh],
                        );
                    }
                }
            }
        });
    (ctx, probs)
}

/// Backward: `dctx [B, S, d]` → `dqkv [B, S, 3d]`.
pub fn attention_backward<F: Float>(
    qkv: &[F],
    probs: &[F],
    dctx: &[F],
    b: usize,
    s: usize,
    d: usize,
    heads: usize,
) -> Vec<F> {
    check(qkv.len(), b, s, d, heads);
    assert_eq!(
        probs.len(),
        b * heads * s * s,
        "attention_backward: probs length"
    );
    assert_eq!(dctx.len(), b * s * d, "attention_backward: dctx length");
    let dh = d / heads;
    let scale = F::ONE / F::from_f64(dh as f64).sqrt();
    let mut dqkv = par_zeros(b * s * 3 * d);
    if b == 0 || s == 0 {
        return dqkv;
    }
    dqkv.par_chunks_mut(s * 3 * d)
        .enumerate()
        .for_each(|(bi, gb)| {
            let base = &qkv[bi * s * 3 * d..(bi + 1) * s * 3 * d];
            let dc = &dctx[bi * s * d..(bi + 1) * s * d];
            let mut ds = vec![F::ZERO; s];
            for h in 0..heads {
                let p_h = &probs[(bi * heads + h) * s * s..(bi * heads + h + 1) * s * s];
                let (qo, ko, vo) = (h * dh, d + h * dh, 2 * d + h * dh);
                for i in 0..s {
                    let prow = &p_h[i * s..(i + 1) * s];
                    let g = &dc[i * d + h * dh..i * d + (h + 1) * dh];
                    // dP_ij = dctx_i · v_j; dS_ij = P_ij (dP_ij − Σ_j' P_ij' dP_ij').
                    let mut dot_pdp = F::ZERO;
                    for j in 0..s {
                        let v = &base[j * 3 * d + vo..j * 3 * d + vo + dh];
                        let dp = dot(g, v);
                        ds[j] = dp;
                        dot_pdp += prow[j] * dp;
                    }
                    for j in 0..s {
                        ds[j] = prow[j] * (ds[j] - dot_pdp) * scale;
                    }
                    // dv_j += P_ij dctx_i; dq_i += Σ_j dS_ij k_j; dk_j += dS_ij q_i.
                    for j in 0..s {
                        let p = prow[j];
                        let dsj = ds[j];
                        if p == F::ZERO && dsj == F::ZERO {
                            continue;
                        }
                        let (ri, rj) = (i * 3 * d, j * 3 * d);
                        axpy(&mut gb[rj + vo..rj + vo + dh], p, g);
                        axpy(
                            &mut gb[ri + qo..ri + qo + dh],
                            dsj,
                            &base[rj + ko..rj + ko + dh],
                        );
                        axpy(
                            &mut gb[rj + ko..rj + ko + dh],
                            dsj,
                            &base[ri + qo..ri + qo + dh],
                        );
                    }
                }
            }
        });
    dqkv
}
