//! f32 AVX-512 products with one side at most `MAX_W` (16) wide: LoRA's
//! rank-r factors (`x·A`, `dy·Bᵀ`, `(xA)ᵀ·dy`, `xᵀ·dxa`) and the decoder's
//! few outputs. A BLIS-style GEMM packs the big operand for a tile it can
//! barely fill (matrixmultiply spent most of a rank-8 LoRA backward packing),
//! so these loops read the big operand once, in place, and pack only the
//! small one.
//!
//! Two shapes:
//! - `narrow`: `C [m, n≤16] = alpha·A·op(B) + beta·C`, A stored `[m, k]`.
//!   Each output row is one zmm accumulator over the K loop, in order.
//! - `long_k`: `C [m, n] = alpha·Aᵀ·B + beta·C`, A stored `[k, m]`, B stored
//!   `[k, n]`, with m or n at most 16 (a sum of k outer products, k long).
//!   K is cut into fixed parts of `KPART` depths, each summed in order; the
//!   parts are then added in order. The parts do not depend on the thread
//!   count, so neither do the bits.
//!
//! Both split work between rayon tasks by output block (narrow) or by
//! (K part, column block) (long_k) and never let a sum's order depend on
//! which task runs where.
use rayon::prelude::*;
use std::arch::x86_64::*;

/// The widest small side these kernels take.
pub const MAX_W: usize = 16;
/// Rows of A per `narrow` micro-tile (one accumulator each).
const NARROW_ROWS: usize = 16;
/// Depths of one `long_k` part (the unit of its deterministic K split).
pub const KPART: usize = 2048;
/// Depths per `long_k` visit of a column tile: its accumulators are
/// reloaded from the part's partial every KSUB rows, so V is read along
/// whole rows (16 rows at a time) rather than down a column tile, which at
/// a 4 KiB row stride touched a new page per row (KSUB 256 ran at half the
/// speed of 16 on [61440×1024], single thread).
const KSUB: usize = 16;
/// Columns of the wide side per `long_k` task.
const QCHUNK: usize = 512;
/// Rows of the small side per `long_k` micro-tile (two zmm columns each).
const LK_ROWS: usize = 8;

/// Whether `gemm`'s f32 AVX-512 dispatch sends `op(A)·op(B)` here.
pub fn applies(ta: bool, tb: bool, m: usize, n: usize) -> bool {
    (!ta && n <= MAX_W) || (ta && !tb && (m <= MAX_W || n <= MAX_W))
}

/// `C = alpha·op(A)·op(B) + beta·C` for a shape `applies` accepts.
#[allow(clippy::too_many_arguments)]
pub fn sgemm(
    ta: bool,
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: &[f32],
    b: &[f32],
    beta: f32,
    c: &mut [f32],
) {
    assert!(applies(ta, tb, m, n), "skinny: {m}x{n} ta={ta} tb={tb}");
    if ta {
        long_k(m, n, k, alpha, a, b, beta, c);
    } else {
        narrow(tb, m, n, k, alpha, a, b, beta, c);
    }
}

fn lane_mask(w: usize) -> __mmask16 {
    if w >= 16 {
        0xffff
    } else {
        ((1u32 << w) - 1) as u16
    }
}

/// `C [m, n] = alpha·A·op(B) + beta·C` with A stored `[m, k]` and B stored
/// `[k, n]` (or `[n, k]` when `tb`), n ≤ 16.
#[allow(clippy::too_many_arguments)]
pub fn narrow(
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: &[f32],
    b: &[f32],
    beta: f32,
    c: &mut [f32],
) {
    assert!(
        std::arch::is_x86_feature_detected!("avx512f"),
        "skinny: AVX-512F missing"
    );
    assert!(n >= 1 && n <= MAX_W, "skinny narrow: n {n} not in 1..=16");
    assert!(m > 0 && k > 0, "skinny narrow: empty product");
    assert_eq!(a.len(), m * k, "skinny narrow: A length");
    assert_eq!(b.len(), k * n, "skinny narrow: B length");
    assert_eq!(c.len(), m * n, "skinny narrow: C length");
    // B as [k][16], zero past column n: one aligned-width load per depth.
    let mut bp = vec![0.0f32; k * MAX_W];
    for (p, row) in bp.chunks_mut(MAX_W).enumerate() {
        for (j, v) in row.iter_mut().take(n).enumerate() {
            *v = if tb { b[j * k + p] } else { b[p * n + j] };
        }
    }
    let threads = rayon::current_num_threads();
    let blk = m.div_ceil(4 * threads).div_ceil(NARROW_ROWS).clamp(1, 64) * NARROW_ROWS;
    let mask = lane_mask(n);
    c.par_chunks_mut(blk * n)
        .enumerate()
        .for_each(|(bi, cblk)| {
            let r0 = bi * blk;
            let rows = cblk.len() / n;
            let mut i = 0;
            while i < rows {
                let h = NARROW_ROWS.min(rows - i);
                let ap = a[(r0 + i) * k..].as_ptr();
                let cp = cblk[i * n..].as_mut_ptr();
                // SAFETY: AVX-512F checked above; rows r0+i .. r0+i+h of A
                // hold k floats each, bp holds k rows of 16, and the h rows
                // of C from cp lie inside this block (n floats each, masked).
                unsafe {
                    if h == NARROW_ROWS {
                        narrow_micro::<NARROW_ROWS>(k, ap, bp.as_ptr(), cp, n, mask, alpha, beta);
                    } else {
                        for t in 0..h {
                            narrow_micro::<1>(
                                k,
                                ap.add(t * k),
                                bp.as_ptr(),
                                cp.add(t * n),
                                n,
                                mask,
                                alpha,
                                beta,
                            );
                        }
                    }
                }
                i += h;
            }
        });
}

/// R rows of `C = alpha·A·B + beta·C`: `a` is row 0 of R rows `k` apart,
/// `bp` the packed `[k][16]` B, `c` row 0 of R rows `ldc` apart (lanes
/// outside `mask` untouched).
///
/// Pointer steps are wrapping and every load an intrinsic, so that builds
/// with debug assertions (the dev profile) keep the accumulators in
/// registers (see `gemm::avx512::micro`).
///
/// # Safety
/// AVX-512F; the pointed-to rows are in bounds.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn narrow_micro<const R: usize>(
    k: usize,
    a: *const f32,
    bp: *const f32,
    c: *mut f32,
    ldc: usize,
    mask: __mmask16,
    alpha: f32,
    beta: f32,
) {
    let mut acc = [_mm512_setzero_ps(); R];
    macro_rules! rows {
        ($($i:literal)*) => {{
            let offs = [$(($i as usize).wrapping_mul(k)),*];
            let (mut ap, mut bq) = (a, bp);
            for _ in 0..k {
                // (a masked load: `_mm512_loadu_ps` went through the stack)
                let bv = _mm512_maskz_loadu_ps(0xffff, bq);
                $(
                    if $i < R {
                        let ai = _mm512_broadcastss_ps(_mm_load_ss(ap.wrapping_add(offs[$i])));
                        acc[$i % R] = _mm512_fmadd_ps(ai, bv, acc[$i % R]);
                    }
                )*
                ap = ap.wrapping_add(1);
                bq = bq.wrapping_add(MAX_W);
            }
        }};
    }
    rows!(0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
    let va = _mm512_set1_ps(alpha);
    let vb = _mm512_set1_ps(beta);
    for (i, acc) in acc.iter().enumerate() {
        let cr = c.wrapping_add(i.wrapping_mul(ldc));
        let mut r = _mm512_mul_ps(va, *acc);
        if beta != 0.0 {
            r = _mm512_fmadd_ps(vb, _mm512_maskz_loadu_ps(mask, cr), r);
        }
        _mm512_mask_storeu_ps(cr, mask, r);
    }
}

/// `C [m, n] = alpha·Aᵀ·B + beta·C` with A stored `[k, m]`, B stored
/// `[k, n]`, and m or n at most 16.
#[allow(clippy::too_many_arguments)]
pub fn long_k(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: &[f32],
    b: &[f32],
    beta: f32,
    c: &mut [f32],
) {
    assert!(
        std::arch::is_x86_feature_detected!("avx512f"),
        "skinny: AVX-512F missing"
    );
    assert!(
        m.min(n) <= MAX_W,
        "skinny long_k: {m}x{n}, neither side ≤ 16"
    );
    assert!(m > 0 && n > 0 && k > 0, "skinny long_k: empty product");
    assert_eq!(a.len(), k * m, "skinny long_k: A length");
    assert_eq!(b.len(), k * n, "skinny long_k: B length");
    assert_eq!(c.len(), m * n, "skinny long_k: C length");
    // Sum Uᵀ·V with U the small side [k, p], V the wide side [k, q]; when
    // m is the wide side this computes Cᵀ and the final pass transposes.
    let trans = m > MAX_W || (n <= MAX_W && n < m);
    let (u, v, p, q) = if trans { (b, a, n, m) } else { (a, b, m, n) };
    let parts = k.div_ceil(KPART);
    let qchunks = q.div_ceil(QCHUNK);
    // partial[part][qchunk] is a [p][qw] block (qw = that chunk's width).
    let block = p * QCHUNK;
    let mut partial = vec![0.0f32; parts * qchunks * block];
    partial
        .par_chunks_mut(block)
        .enumerate()
        .for_each(|(task, out)| {
            let (part, qc) = (task / qchunks, task % qchunks);
            let (t0, t1) = (part * KPART, (part * KPART + KPART).min(k));
            let (j0, qw) = (qc * QCHUNK, QCHUNK.min(q - qc * QCHUNK));
            for s0 in (t0..t1).step_by(KSUB) {
                let kb = KSUB.min(t1 - s0);
                for i0 in (0..p).step_by(LK_ROWS) {
                    let rows = LK_ROWS.min(p - i0);
                    for jt in (0..qw).step_by(32) {
                        let cols = 32.min(qw - jt);
                        // SAFETY: AVX-512F checked above; U rows s0..s0+kb
                        // have p floats (columns i0..i0+rows used), V rows
                        // have q floats (columns j0+jt.. +cols used, masked),
                        // and the tile of `out` is rows × cols at stride qw.
                        unsafe {
                            long_k_micro(
                                kb,
                                u.as_ptr().add(s0 * p + i0),
                                p,
                                v.as_ptr().add(s0 * q + j0 + jt),
                                q,
                                out.as_mut_ptr().add(i0 * qw + jt),
                                qw,
                                rows,
                                cols,
                                s0 == t0,
                            );
                        }
                    }
                }
            }
        });
    // C = alpha·(part 0 + part 1 + …) + beta·C, each element in part order.
    let at = |part: usize, i: usize, j: usize| {
        let (qc, jj) = (j / QCHUNK, j % QCHUNK);
        let qw = QCHUNK.min(q - qc * QCHUNK);
        partial[(part * qchunks + qc) * block + i * qw + jj]
    };
    c.par_chunks_mut(n).enumerate().for_each(|(ci, crow)| {
        for (cj, cv) in crow.iter_mut().enumerate() {
            let (i, j) = if trans { (cj, ci) } else { (ci, cj) };
            let mut s = at(0, i, j);
            for part in 1..parts {
                s += at(part, i, j);
            }
            *cv = if beta == 0.0 {
                alpha * s
            } else {
                alpha * s + beta * *cv
            };
        }
    });
}

/// `out[i, j] (+)= Σ_t u[t·ldu + i]·v[t·ldv + j]` for i < rows ≤ 8 and
/// j < cols ≤ 32, t < kb in order; `first`: start from zero, else from
/// what `out` holds (which keeps one sum in order across calls).
///
/// # Safety
/// AVX-512F; the addressed elements are in bounds.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn long_k_micro(
    kb: usize,
    u: *const f32,
    ldu: usize,
    v: *const f32,
    ldv: usize,
    out: *mut f32,
    ldo: usize,
    rows: usize,
    cols: usize,
    first: bool,
) {
    match rows {
        8 => long_k_rows::<8>(kb, u, ldu, v, ldv, out, ldo, cols, first),
        7 => long_k_rows::<7>(kb, u, ldu, v, ldv, out, ldo, cols, first),
        6 => long_k_rows::<6>(kb, u, ldu, v, ldv, out, ldo, cols, first),
        5 => long_k_rows::<5>(kb, u, ldu, v, ldv, out, ldo, cols, first),
        4 => long_k_rows::<4>(kb, u, ldu, v, ldv, out, ldo, cols, first),
        3 => long_k_rows::<3>(kb, u, ldu, v, ldv, out, ldo, cols, first),
        2 => long_k_rows::<2>(kb, u, ldu, v, ldv, out, ldo, cols, first),
        _ => long_k_rows::<1>(kb, u, ldu, v, ldv, out, ldo, cols, first),
    }
}

/// `long_k_micro` for a fixed row count R ≤ 8 (accumulators in registers).
///
/// # Safety
/// As `long_k_micro`.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn long_k_rows<const R: usize>(
    kb: usize,
    u: *const f32,
    ldu: usize,
    v: *const f32,
    ldv: usize,
    out: *mut f32,
    ldo: usize,
    cols: usize,
    first: bool,
) {
    let m0 = lane_mask(cols);
    let m1 = lane_mask(cols.saturating_sub(16));
    let mut acc = [[_mm512_setzero_ps(); 2]; R];
    if !first {
        for (i, a) in acc.iter_mut().enumerate() {
            let o = out.wrapping_add(i * ldo);
            a[0] = _mm512_maskz_loadu_ps(m0, o);
            a[1] = _mm512_maskz_loadu_ps(m1, o.wrapping_add(16));
        }
    }
    macro_rules! sweep {
        ($($i:literal)*) => {{
            let (mut ur, mut vr) = (u, v);
            for _ in 0..kb {
                let v0 = _mm512_maskz_loadu_ps(m0, vr);
                let v1 = _mm512_maskz_loadu_ps(m1, vr.wrapping_add(16));
                $(
                    if $i < R {
                        let ui = _mm512_broadcastss_ps(_mm_load_ss(ur.wrapping_add($i)));
                        acc[$i % R][0] = _mm512_fmadd_ps(ui, v0, acc[$i % R][0]);
                        acc[$i % R][1] = _mm512_fmadd_ps(ui, v1, acc[$i % R][1]);
                    }
                )*
                ur = ur.wrapping_add(ldu);
                vr = vr.wrapping_add(ldv);
            }
        }};
    }
    sweep!(0 1 2 3 4 5 6 7);
    for (i, a) in acc.iter().enumerate() {
        let o = out.wrapping_add(i * ldo);
        _mm512_mask_storeu_ps(o, m0, a[0]);
        _mm512_mask_storeu_ps(o.wrapping_add(16), m1, a[1]);
    }
}
