//! Matrix products for the reference kernels: one BLAS-like entry point over
//! row-major slices. Every product runs its K loop in order for each output
//! element and splits only output tiles between threads, so results do not
//! depend on the thread count.
//!
//! f32 on a CPU with AVX-512F takes our own packed GEMM (`avx512`, a 14×32
//! micro-kernel; measured faster than matrixmultiply at the linear shapes,
//! see `bench_linear_forward`); everything else (f64, narrow outputs, other
//! CPUs) goes through matrixmultiply.
use super::float::Float;
use rayon::prelude::*;

/// `C [m, n] = alpha · op(A) · op(B) + beta · C`, all row-major.
/// `A` is stored `[m, k]`, or `[k, m]` when `ta`; `B` is stored `[k, n]`, or
/// `[n, k]` when `tb`. With `beta == 0` the old contents of `C` are ignored.
#[allow(clippy::too_many_arguments)]
pub fn gemm<F: Float>(
    ta: bool,
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    alpha: F,
    a: &[F],
    b: &[F],
    beta: F,
    c: &mut [F],
) {
    gemm_bias_relu(ta, tb, m, n, k, alpha, a, b, beta, c, None, false)
}

/// `gemm`, then `C[i, j] += bias[j]` and ReLU when asked: fused into the
/// AVX-512 path's final store, a separate parallel pass otherwise.
#[allow(clippy::too_many_arguments)]
pub fn gemm_bias_relu<F: Float>(
    ta: bool,
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    alpha: F,
    a: &[F],
    b: &[F],
    beta: F,
    c: &mut [F],
    bias: Option<&[F]>,
    relu: bool,
) {
    assert_eq!(
        a.len(),
        m * k,
        "gemm: A has {} values, want {m}x{k}",
        a.len()
    );
    assert_eq!(
        b.len(),
        k * n,
        "gemm: B has {} values, want {k}x{n}",
        b.len()
    );
    assert_eq!(
        c.len(),
        m * n,
        "gemm: C has {} values, want {m}x{n}",
        c.len()
    );
    if let Some(bias) = bias {
        assert_eq!(
            bias.len(),
            n,
            "gemm: bias has {} values, want {n}",
            bias.len()
        );
    }
    if m == 0 || n == 0 {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if k > 0 && use_avx512::<F>(m, n) {
        // SAFETY: F is f32 (checked by TypeId in use_avx512), so the casts
        // only rename the element type.
        let cast =
            |s: &[F]| unsafe { std::slice::from_raw_parts(s.as_ptr() as *const f32, s.len()) };
        let (a32, b32) = (cast(a), cast(b));
        let bias32 = bias.map(cast);
        let c32 = unsafe { std::slice::from_raw_parts_mut(c.as_mut_ptr() as *mut f32, c.len()) };
        let to32 = |v: F| v.to_f64() as f32;
        avx512::sgemm_bias_relu(
            ta,
            tb,
            m,
            n,
            k,
            to32(alpha),
            a32,
            b32,
            to32(beta),
            c32,
            bias32,
            relu,
        );
        return;
    }
    if k == 0 {
        for v in c.iter_mut() {
            *v = if beta == F::ZERO { F::ZERO } else { *v * beta };
        }
    } else {
        gemm_matrixmultiply(ta, tb, m, n, k, alpha, a, b, beta, c);
    }
    if bias.is_some() || relu {
        c.par_chunks_mut(64 * n).for_each(|rows| {
            for row in rows.chunks_mut(n) {
                if let Some(bias) = bias {
                    for (v, &bb) in row.iter_mut().zip(bias) {
                        *v += bb;
                    }
                }
                if relu {
                    for v in row.iter_mut() {
                        *v = v.max(F::ZERO);
                    }
                }
            }
        });
    }
}

/// The portable path: matrixmultiply's sgemm/dgemm over strided views
/// (its threads split output blocks; K runs in order).
#[allow(clippy::too_many_arguments)]
fn gemm_matrixmultiply<F: Float>(
    ta: bool,
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    alpha: F,
    a: &[F],
    b: &[F],
    beta: F,
    c: &mut [F],
) {
    let (rsa, csa) = if ta { (1, m as isize) } else { (k as isize, 1) };
    let (rsb, csb) = if tb { (1, k as isize) } else { (n as isize, 1) };
    // SAFETY: the caller checked the lengths against these strides, and `c`
    // is a distinct &mut borrow.
    unsafe {
        F::gemm_raw(
            m,
            k,
            n,
            alpha,
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// Whether this call takes the AVX-512 path (f32, the CPU has AVX-512F, and
/// the output is at least one full micro-tile wide and tall).
fn use_avx512<F: Float>(m: usize, n: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::any::TypeId::of::<F>() == std::any::TypeId::of::<f32>()
            && m >= avx512::MR
            && n >= avx512::NR
            && std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (m, n);
        false
    }
}

/// A BLIS-style f32 GEMM with a 14×32 AVX-512 micro-kernel (28 zmm
/// accumulators). B is packed once into 32-column panels; rayon tasks own
/// disjoint blocks of C's rows and pack their own A; K is walked in KC blocks
/// in order, so every output element sees the same sums for any thread count.
#[cfg(target_arch = "x86_64")]
pub mod avx512 {
    use rayon::prelude::*;
    use std::arch::x86_64::*;

    pub const MR: usize = 14;
    pub const NR: usize = 32;
    /// K block: a 32-column B micro-panel of KC rows (32 KiB) stays in L1.
    pub const KC: usize = 256;
    /// Largest row block per task (A block MC×KC = 344 KiB in L2).
    const MC_MAX: usize = 24 * MR;

    /// `B` (stored `[k, n]`, or `[n, k]` when `tb`) as ceil(n/NR) panels of
    /// `[k][NR]`, zero-padded past column n.
    fn pack_b(tb: bool, n: usize, k: usize, b: &[f32]) -> Vec<f32> {
        let panels = n.div_ceil(NR);
        let mut bp = vec![0.0f32; panels * k * NR];
        bp.par_chunks_mut(k * NR).enumerate().for_each(|(jp, dst)| {
            let j0 = jp * NR;
            let w = NR.min(n - j0);
            if tb {
                for j in 0..w {
                    let src = &b[(j0 + j) * k..(j0 + j + 1) * k];
                    for (p, &v) in src.iter().enumerate() {
                        dst[p * NR + j] = v;
                    }
                }
            } else {
                for p in 0..k {
                    dst[p * NR..p * NR + w].copy_from_slice(&b[p * n + j0..p * n + j0 + w]);
                }
            }
        });
        bp
    }

    /// Rows `i0..i0+mc`, depths `p0..p0+kc` of `A` (stored `[m, k]`, or `[k, m]`
    /// when `ta`) as MR-row micro-panels `[kc][MR]`, zero-padded past row m.
    #[allow(clippy::too_many_arguments)]
    fn pack_a(
        ta: bool,
        m: usize,
        k: usize,
        a: &[f32],
        i0: usize,
        mc: usize,
        p0: usize,
        kc: usize,
        dst: &mut [f32],
    ) {
        for (ip, panel) in dst[..mc.div_ceil(MR) * kc * MR]
            .chunks_mut(kc * MR)
            .enumerate()
        {
            let r0 = i0 + ip * MR;
            let h = MR.min(i0 + mc - r0);
            if ta {
                for p in 0..kc {
                    let src = &a[(p0 + p) * m + r0..(p0 + p) * m + r0 + h];
                    panel[p * MR..p * MR + h].copy_from_slice(src);
                    panel[p * MR + h..(p + 1) * MR].fill(0.0);
                }
            } else {
                for i in 0..MR {
                    if i < h {
                        let src = &a[(r0 + i) * k + p0..(r0 + i) * k + p0 + kc];
                        for (p, &v) in src.iter().enumerate() {
                            panel[p * MR + i] = v;
                        }
                    } else {
                        for p in 0..kc {
                            panel[p * MR + i] = 0.0;
                        }
                    }
                }
            }
        }
    }

    /// What the last K block adds after `alpha·acc + beta·C`: a per-column
    /// bias (null: none; else it points at this tile's first column) and ReLU.
    #[derive(Clone, Copy)]
    struct Epilogue {
        bias: *const f32,
        relu: bool,
    }

    /// `acc = Σ_p a[p][0..14] ⊗ b[p][0..32]`, then the tile of C at `c` (row
    /// stride `ldc`, `rows × cols` valid) becomes `alpha·acc + beta·C`
    /// (`beta == 0`: C is not read).
    ///
    /// # Safety
    /// AVX-512F must be available; `a` holds `kc·MR`, `b` `kc·NR` floats, and
    /// the valid tile of C is in bounds.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn micro(
        kc: usize,
        a: *const f32,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
        alpha: f32,
        beta: f32,
        rows: usize,
        cols: usize,
        ep: Epilogue,
    ) {
        // Ask for this tile of C now so the misses overlap the K loop.
        for i in 0..rows {
            let cr = c.add(i * ldc) as *const i8;
            _mm_prefetch::<_MM_HINT_T0>(cr);
            _mm_prefetch::<_MM_HINT_T0>(cr.add(64));
            _mm_prefetch::<_MM_HINT_T0>(cr.add(4 * cols - 4));
        }
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        macro_rules! fma_row {
            ($b0:ident, $b1:ident, $ap:ident, $($i:literal)*) => {$(
                let ai = _mm512_set1_ps(*$ap.add($i));
                acc[$i][0] = _mm512_fmadd_ps(ai, $b0, acc[$i][0]);
                acc[$i][1] = _mm512_fmadd_ps(ai, $b1, acc[$i][1]);
            )*};
        }
        let (mut ap, mut bp) = (a, b);
        for _ in 0..kc {
            let b0 = _mm512_loadu_ps(bp);
            let b1 = _mm512_loadu_ps(bp.add(16));
            fma_row!(b0, b1, ap, 0 1 2 3 4 5 6 7 8 9 10 11 12 13);
            ap = ap.add(MR);
            bp = bp.add(NR);
        }
        let va = _mm512_set1_ps(alpha);
        let vb = _mm512_set1_ps(beta);
        // Column masks for the two halves of a (possibly partial) tile row.
        let m0: __mmask16 = if cols >= 16 {
            0xffff
        } else {
            ((1u32 << cols) - 1) as u16
        };
        let m1: __mmask16 = if cols >= 32 {
            0xffff
        } else if cols > 16 {
            ((1u32 << (cols - 16)) - 1) as u16
        } else {
            0
        };
        for (i, row) in acc.iter().enumerate().take(rows) {
            let cr = c.add(i * ldc);
            let mut r0 = _mm512_mul_ps(va, row[0]);
            let mut r1 = _mm512_mul_ps(va, row[1]);
            if beta != 0.0 {
                r0 = _mm512_fmadd_ps(vb, _mm512_maskz_loadu_ps(m0, cr), r0);
                r1 = _mm512_fmadd_ps(vb, _mm512_maskz_loadu_ps(m1, cr.add(16)), r1);
            }
            if !ep.bias.is_null() {
                r0 = _mm512_add_ps(r0, _mm512_maskz_loadu_ps(m0, ep.bias));
                r1 = _mm512_add_ps(r1, _mm512_maskz_loadu_ps(m1, ep.bias.add(16)));
            }
            if ep.relu {
                r0 = _mm512_max_ps(r0, _mm512_setzero_ps());
                r1 = _mm512_max_ps(r1, _mm512_setzero_ps());
            }
            _mm512_mask_storeu_ps(cr, m0, r0);
            _mm512_mask_storeu_ps(cr.add(16), m1, r1);
        }
    }

    /// Row-major `C = alpha·op(A)·op(B) + beta·C` (see `super::gemm`).
    /// Callers check AVX-512F first.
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
        sgemm_bias_relu(ta, tb, m, n, k, alpha, a, b, beta, c, None, false)
    }

    /// `sgemm`, then `+ bias[col]` and ReLU fused into the final store.
    #[allow(clippy::too_many_arguments)]
    pub fn sgemm_bias_relu(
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
        bias: Option<&[f32]>,
        relu: bool,
    ) {
        assert_eq!(a.len(), m * k, "sgemm: A length");
        assert_eq!(b.len(), k * n, "sgemm: B length");
        assert_eq!(c.len(), m * n, "sgemm: C length");
        if let Some(bias) = bias {
            assert_eq!(bias.len(), n, "sgemm: bias length");
        }
        assert!(m > 0 && n > 0 && k > 0, "sgemm: empty product");
        assert!(
            std::arch::is_x86_feature_detected!("avx512f"),
            "sgemm: AVX-512F missing"
        );
        let bp = pack_b(tb, n, k, b);
        // Enough row blocks to keep every thread busy; MC does not change the bits.
        let tasks = 4 * rayon::current_num_threads();
        let mc = m.div_ceil(tasks).div_ceil(MR).clamp(1, MC_MAX / MR) * MR;
        let panels = n.div_ceil(NR);
        c.par_chunks_mut(mc * n)
            .enumerate()
            .for_each(|(blk, cblk)| {
                let i0 = blk * mc;
                let mcb = cblk.len() / n;
                let mut ap = vec![0.0f32; mcb.div_ceil(MR) * MR * KC.min(k)];
                for p0 in (0..k).step_by(KC) {
                    let kc = KC.min(k - p0);
                    pack_a(ta, m, k, a, i0, mcb, p0, kc, &mut ap);
                    let beta_blk = if p0 == 0 { beta } else { 1.0 };
                    let last = p0 + kc == k;
                    for jp in 0..panels {
                        let j0 = jp * NR;
                        let cols = NR.min(n - j0);
                        let bpanel = &bp[jp * k * NR + p0 * NR..jp * k * NR + (p0 + kc) * NR];
                        for ip in 0..mcb.div_ceil(MR) {
                            let rows = MR.min(mcb - ip * MR);
                            let apanel = &ap[ip * kc * MR..(ip + 1) * kc * MR];
                            // SAFETY: AVX-512F asserted above; the panels hold kc·MR
                            // and kc·NR floats; the tile lies inside this C block.
                            unsafe {
                                micro(
                                    kc,
                                    apanel.as_ptr(),
                                    bpanel.as_ptr(),
                                    cblk.as_mut_ptr().add(ip * MR * n + j0),
                                    n,
                                    alpha,
                                    beta_blk,
                                    rows,
                                    cols,
                                    Epilogue {
                                        bias: match bias {
                                            Some(bv) if last => bv.as_ptr().add(j0),
                                            _ => std::ptr::null(),
                                        },
                                        relu: relu && last,
                                    },
                                );
                            }
                        }
                    }
                }
            });
    }
}

/// One timed GEMM variant at the linear-forward layout `y = x·wᵀ`.
#[derive(Clone, Debug)]
pub struct GemmTiming {
    /// What ran: "linear+bias", "gemm" (our dispatch) or "matrixmultiply".
    pub path: &'static str,
    pub ms: f64,
    pub gflops: f64,
}

/// Times the linear forward `[n × din] · [dout × din]ᵀ + b` (f32) three ways,
/// interleaved, median of `repeats` after one warm-up: our linear (bias fused
/// where the AVX-512 path runs), our `gemm` alone, and matrixmultiply's sgemm
/// alone. For `bench kernels` and the speed figures in the README.
pub fn bench_linear_forward(n: usize, din: usize, dout: usize, repeats: usize) -> Vec<GemmTiming> {
    use std::time::Instant;
    let x: Vec<f32> = (0..n * din)
        .map(|i| ((i * 7919) % 1000) as f32 * 1e-3 - 0.5)
        .collect();
    let w: Vec<f32> = (0..dout * din)
        .map(|i| ((i * 104729) % 1000) as f32 * 1e-3 - 0.5)
        .collect();
    let b: Vec<f32> = (0..dout).map(|i| i as f32 * 1e-3).collect();
    let mut y = vec![0.0f32; n * dout];
    let flops = 2.0 * n as f64 * din as f64 * dout as f64;
    let run = |v: usize, y: &mut [f32]| match v {
        0 => gemm_bias_relu(
            false,
            true,
            n,
            dout,
            din,
            1.0f32,
            &x,
            &w,
            0.0,
            y,
            Some(&b),
            false,
        ),
        1 => gemm(false, true, n, dout, din, 1.0f32, &x, &w, 0.0, y),
        _ => gemm_matrixmultiply(false, true, n, dout, din, 1.0f32, &x, &w, 0.0, y),
    };
    let mut times: [Vec<f64>; 3] = Default::default();
    for rep in 0..=repeats {
        for (v, t) in times.iter_mut().enumerate() {
            let t0 = Instant::now();
            run(v, &mut y);
            if rep > 0 {
                t.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    times
        .iter_mut()
        .zip(["linear+bias", "gemm", "matrixmultiply"])
        .map(|(t, path)| {
            t.sort_by(|a, b| a.total_cmp(b));
            let ms = t[t.len() / 2];
            GemmTiming {
                path,
                ms,
                gflops: flops / (ms * 1e6),
            }
        })
        .collect()
}
