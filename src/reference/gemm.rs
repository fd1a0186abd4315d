//! Matrix products for the reference kernels: one BLAS-like entry point over
//! row-major slices. Every product runs its K loop in order for each output
//! element (or, in `skinny::long_k`, over fixed K parts added in a fixed
//! order) and splits only output tiles or those parts between threads, so
//! results do not depend on the thread count.
//!
//! f32 on a CPU with AVX-512F takes our own packed GEMM (`avx512`, a 14×32
//! micro-kernel): on the 2-core AVX-512 dev machine it matched or beat
//! matrixmultiply (whose sgemm has no AVX-512 kernel) at the linear forward
//! and dx shapes, and roughly matched PyTorch's CPU GEMM at the forward (see
//! `bench_linear_forward`). f32 products with a side of at most 16 (LoRA's
//! rank-r factors, the decoder's outputs) take `super::skinny`, which reads
//! the big operand in place. Everything else (f64, other short or narrow
//! outputs, other CPUs) goes through matrixmultiply.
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
    check_ab(m, n, k, a, b);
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
    if k > 0 && use_avx512::<F>(ta, m, n) {
        let cast = as_f32::<F>;
        let (a32, b32) = (cast(a), cast(b));
        let bias32 = bias.map(cast);
        let c32 = as_f32_mut(c);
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
    } else if use_skinny::<F>(ta, tb, m, n) {
        #[cfg(target_arch = "x86_64")]
        {
            let cast = as_f32::<F>;
            let c32 = as_f32_mut(c);
            let to32 = |v: F| v.to_f64() as f32;
            super::skinny::sgemm(
                ta,
                tb,
                m,
                n,
                k,
                to32(alpha),
                cast(a),
                cast(b),
                to32(beta),
                c32,
            );
        }
    } else {
        gemm_matrixmultiply(ta, tb, m, n, k, alpha, a, b, beta, c);
    }
    if bias.is_some() || relu {
        add_bias_relu(c, n, bias, relu);
    }
}

/// `C[i, j] += bias[j]`, then ReLU, over rows of n (the paths without a fused epilogue).
fn add_bias_relu<F: Float>(c: &mut [F], n: usize, bias: Option<&[F]>, relu: bool) {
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

/// A fresh `relu?(alpha·op(A)·op(B) + bias)` `[m, n]` (`gemm_bias_relu`
/// into a new buffer with `beta = 0`). Where the AVX-512 path runs, the
/// buffer is not zeroed first.
#[allow(clippy::too_many_arguments)]
pub fn gemm_new<F: Float>(
    ta: bool,
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    alpha: F,
    a: &[F],
    b: &[F],
    bias: Option<&[F]>,
    relu: bool,
) -> Vec<F> {
    #[cfg(target_arch = "x86_64")]
    if m > 0 && n > 0 && k > 0 && use_avx512::<F>(ta, m, n) {
        check_ab(m, n, k, a, b);
        let cast = as_f32::<F>;
        let c = avx512::sgemm_new(
            ta,
            tb,
            m,
            n,
            k,
            alpha.to_f64() as f32,
            cast(a),
            cast(b),
            bias.map(cast),
            relu,
        );
        return vec_from_f32(c);
    }
    let mut c = vec![F::ZERO; m * n];
    gemm_bias_relu(ta, tb, m, n, k, alpha, a, b, F::ZERO, &mut c, bias, relu);
    c
}

/// A second product for `gemm_new_plus`: `s·A2·op(B2)` with A2 stored
/// `[m, k]` and B2 stored `[k, n]`, or `[n, k]` when `tb`.
#[derive(Clone, Copy)]
pub struct Plus<'a, F> {
    pub k: usize,
    pub a: &'a [F],
    pub b: &'a [F],
    pub tb: bool,
    pub s: F,
}

/// A fresh `relu?(alpha·(A·op(B) + s·A2·op(B2)) + bias)` `[m, n]`, A stored
/// `[m, k]`. Where the AVX-512 path runs, both products share one set of
/// accumulators (one pass over C, no zeroing); elsewhere the second is
/// accumulated into the first, then bias and ReLU.
#[allow(clippy::too_many_arguments)]
pub fn gemm_new_plus<F: Float>(
    tb: bool,
    m: usize,
    n: usize,
    k: usize,
    alpha: F,
    a: &[F],
    b: &[F],
    plus: Plus<'_, F>,
    bias: Option<&[F]>,
    relu: bool,
) -> Vec<F> {
    #[cfg(target_arch = "x86_64")]
    if m > 0 && n > 0 && k > 0 && use_avx512::<F>(false, m, n) {
        check_ab(m, n, k, a, b);
        let cast = as_f32::<F>;
        let extra = avx512::Extra {
            k: plus.k,
            a: cast(plus.a),
            b: cast(plus.b),
            tb: plus.tb,
            s: plus.s.to_f64() as f32,
        };
        let c = avx512::sgemm_new_with(
            false,
            tb,
            m,
            n,
            k,
            alpha.to_f64() as f32,
            cast(a),
            cast(b),
            (plus.k > 0).then_some(extra),
            bias.map(cast),
            relu,
        );
        return vec_from_f32(c);
    }
    let mut c = vec![F::ZERO; m * n];
    gemm(false, tb, m, n, k, alpha, a, b, F::ZERO, &mut c);
    gemm(
        false,
        plus.tb,
        m,
        n,
        plus.k,
        alpha * plus.s,
        plus.a,
        plus.b,
        F::ONE,
        &mut c,
    );
    if bias.is_some() || relu {
        add_bias_relu(&mut c, n, bias, relu);
    }
    c
}

/// Asserts that A `[m, k]` and B `[k, n]` hold the values their shapes say.
fn check_ab<F>(m: usize, n: usize, k: usize, a: &[F], b: &[F]) {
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
}

/// The f32 paths' renames of the element type, for an F that is f32 (the
/// paths are chosen by TypeId, and each rename checks it again).
#[cfg(target_arch = "x86_64")]
fn as_f32<F: Float>(s: &[F]) -> &[f32] {
    assert_eq!(std::any::TypeId::of::<F>(), std::any::TypeId::of::<f32>());
    // SAFETY: F is f32.
    unsafe { std::slice::from_raw_parts(s.as_ptr() as *const f32, s.len()) }
}

#[cfg(target_arch = "x86_64")]
fn as_f32_mut<F: Float>(s: &mut [F]) -> &mut [f32] {
    assert_eq!(std::any::TypeId::of::<F>(), std::any::TypeId::of::<f32>());
    // SAFETY: F is f32.
    unsafe { std::slice::from_raw_parts_mut(s.as_mut_ptr() as *mut f32, s.len()) }
}

#[cfg(target_arch = "x86_64")]
fn vec_from_f32<F: Float>(v: Vec<f32>) -> Vec<F> {
    assert_eq!(std::any::TypeId::of::<F>(), std::any::TypeId::of::<f32>());
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: F is f32, so the allocation's layout is the same.
    unsafe { Vec::from_raw_parts(v.as_mut_ptr() as *mut F, v.len(), v.capacity()) }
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

/// Whether this call takes the skinny AVX-512 path (`super::skinny`): f32,
/// AVX-512F, and a side of at most 16 that a packed GEMM tile would waste.
fn use_skinny<F: Float>(ta: bool, tb: bool, m: usize, n: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::any::TypeId::of::<F>() == std::any::TypeId::of::<f32>()
            && super::skinny::applies(ta, tb, m, n)
            && std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (ta, tb, m, n);
        false
    }
}

/// Which f32 GEMM this CPU computes with (named by `device`, which says it
/// beside the cpu device; the choice is `use_avx512`'s and `use_skinny`'s).
pub use crate::device::select::cpu_path;

/// Whether this call takes the AVX-512 path: f32, the CPU has AVX-512F, the
/// output is at least one full micro-tile wide and tall, and A is not stored
/// transposed (the `xᵀ·dy` weight-gradient layout, K = rows: matrixmultiply
/// was faster there in 5 of 6 paired runs).
fn use_avx512<F: Float>(ta: bool, m: usize, n: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::any::TypeId::of::<F>() == std::any::TypeId::of::<f32>()
            && !ta
            && m >= avx512::MR
            && n >= avx512::NR
            && std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (ta, m, n);
        false
    }
}

/// A BLIS-style f32 GEMM with a 14×32 AVX-512 micro-kernel (28 zmm
/// accumulators). B is packed once into contiguous 32-column panels; A stored
/// `[m, k]` is read in place (strided broadcasts), A stored `[k, m]` and a
/// short last micro-panel are copied into a 14-row panel. Each rayon task owns
/// a block of C's rows and sweeps each 14-row A micro-panel (it stays in L1)
/// across every B panel. K is walked in KC blocks in order, so each
/// output element sees the same sums for any thread count or block size.
#[cfg(target_arch = "x86_64")]
pub mod avx512 {
    use rayon::prelude::*;
    use std::arch::x86_64::*;
    use std::mem::MaybeUninit;

    pub const MR: usize = 14;
    pub const NR: usize = 32;
    /// K block: a 14×KC A micro-panel (7 KiB) and a KC×32 B slab (16 KiB) in L1.
    pub const KC: usize = 128;
    /// Row-block bounds per task (the block sizes do not change the bits).
    const MC_SHORT_K: usize = 24 * MR;
    const MC_LONG_K: usize = 146 * MR;

    /// `B` (stored `[k, n]`, or `[n, k]` when `tb`) as ceil(n/NR) contiguous
    /// panels of `[k][NR]`, zero-padded past column n.
    fn pack_b(tb: bool, n: usize, k: usize, b: &[f32], extra: Option<&Extra>) -> Vec<f32> {
        let panels = n.div_ceil(NR);
        let k2 = extra.map_or(0, |e| e.k);
        let kt = k + k2;
        let mut bp = vec![0.0f32; panels * kt * NR];
        // Rows 0..k of a panel from B, rows k..k+k2 from s·B2.
        let fill = |dst: &mut [f32], tb: bool, k: usize, b: &[f32], j0: usize, w: usize, s: f32| {
            if tb {
                for j in 0..w {
                    for (p, &v) in b[(j0 + j) * k..(j0 + j + 1) * k].iter().enumerate() {
                        dst[p * NR + j] = s * v;
                    }
                }
            } else {
                for p in 0..k {
                    for (d, &v) in dst[p * NR..p * NR + w]
                        .iter_mut()
                        .zip(&b[p * n + j0..p * n + j0 + w])
                    {
                        *d = s * v;
                    }
                }
            }
        };
        bp.par_chunks_mut(kt * NR)
            .enumerate()
            .for_each(|(jp, dst)| {
                let j0 = jp * NR;
                let w = NR.min(n - j0);
                let (main, rest) = dst.split_at_mut(k * NR);
                fill(main, tb, k, b, j0, w, 1.0);
                if let Some(e) = extra {
                    fill(rest, e.tb, e.k, e.b, j0, w, e.s);
                }
            });
        bp
    }

    /// Rows `r0..r0+h` (h ≤ MR), depths `p0..p0+kc` of `A` (stored `[m, k]`, or
    /// `[k, m]` when `ta`) as one micro-panel `[kc][MR]`, zero past row h.
    #[allow(clippy::too_many_arguments)]
    fn pack_a(
        ta: bool,
        m: usize,
        k: usize,
        a: &[f32],
        r0: usize,
        h: usize,
        p0: usize,
        kc: usize,
        dst: &mut [f32],
    ) {
        if ta {
            for p in 0..kc {
                let src = &a[(p0 + p) * m + r0..(p0 + p) * m + r0 + h];
                dst[p * MR..p * MR + h].copy_from_slice(src);
                dst[p * MR + h..(p + 1) * MR].fill(0.0);
            }
        } else {
            if h < MR {
                dst[..kc * MR].fill(0.0);
            }
            for i in 0..h {
                let src = &a[(r0 + i) * k + p0..(r0 + i) * k + p0 + kc];
                for (p, &v) in src.iter().enumerate() {
                    dst[p * MR + i] = v;
                }
            }
        }
    }

    /// What the last K block adds: `k2` more depths of a second product
    /// into the same accumulators (A2 at `a2` with strides `rsa2`/`csa2`;
    /// its B rows follow B's in the packed panel), then, after
    /// `alpha·acc + beta·C`, a per-column bias (null: none; else it points
    /// at this tile's first column) and ReLU.
    #[derive(Clone, Copy)]
    struct Epilogue {
        k2: usize,
        a2: *const f32,
        rsa2: usize,
        csa2: usize,
        bias: *const f32,
        relu: bool,
    }

    /// A second product `s·A2·op(B2)` summed into the accumulators of
    /// `sgemm_new_with`: A2 stored `[m, k]`, B2 stored `[k, n]`, or `[n, k]`
    /// when `tb`. LoRA's low-rank term rides on the frozen product this way
    /// instead of a second pass over C.
    #[derive(Clone, Copy)]
    pub struct Extra<'a> {
        pub k: usize,
        pub a: &'a [f32],
        pub b: &'a [f32],
        pub tb: bool,
        pub s: f32,
    }

    /// Column masks for the two 16-lane halves of a tile `cols` wide.
    fn col_masks(cols: usize) -> (__mmask16, __mmask16) {
        let m0 = if cols >= 16 {
            0xffff
        } else {
            ((1u32 << cols) - 1) as u16
        };
        let m1 = if cols >= 32 {
            0xffff
        } else if cols > 16 {
            ((1u32 << (cols - 16)) - 1) as u16
        } else {
            0
        };
        (m0, m1)
    }

    /// `acc = Σ_p a[i·rsa + p·csa] ⊗ b[p·ldb .. p·ldb + 32]` (lanes past `cols`
    /// read as zero), then the tile of C at `c` (row stride `ldc`, `rows × cols`
    /// valid) becomes `alpha·acc + beta·C` (`beta == 0`: C is not read), then
    /// the epilogue.
    ///
    /// # Safety
    /// AVX-512F must be available; `a` holds the MR×kc strided panel, `b` the first
    /// `cols` floats of each of its `kc` rows, and the valid tile of C is in bounds.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn micro(
        kc: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        b: *const f32,
        ldb: usize,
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
            _mm_prefetch::<_MM_HINT_T1>(cr);
            _mm_prefetch::<_MM_HINT_T1>(cr.wrapping_add(64));
            _mm_prefetch::<_MM_HINT_T1>(cr.add(4 * cols - 4));
        }
        let (m0, m1) = col_masks(cols);
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        // Row offsets computed once, wrapping pointer steps and loads by
        // intrinsic only: with debug assertions on (the dev profile the
        // benchmarks build) a `*ap.add(i * rsa)` per broadcast carries
        // overflow and alignment checks that pushed accumulators to the stack.
        let offs: [usize; MR] = std::array::from_fn(|i| i.wrapping_mul(rsa));
        macro_rules! fma_row {
            ($b0:ident, $b1:ident, $ap:ident, $offs:ident, $($i:literal)*) => {$(
                let ai = _mm512_broadcastss_ps(_mm_load_ss($ap.wrapping_add($offs[$i])));
                acc[$i][0] = _mm512_fmadd_ps(ai, $b0, acc[$i][0]);
                acc[$i][1] = _mm512_fmadd_ps(ai, $b1, acc[$i][1]);
            )*};
        }
        let (mut ap, mut bp) = (a, b);
        for _ in 0..kc {
            let b0 = _mm512_maskz_loadu_ps(m0, bp);
            let b1 = _mm512_maskz_loadu_ps(m1, bp.wrapping_add(16));
            fma_row!(b0, b1, ap, offs, 0 1 2 3 4 5 6 7 8 9 10 11 12 13);
            ap = ap.wrapping_add(csa);
            bp = bp.wrapping_add(ldb);
        }
        if ep.k2 > 0 {
            let offs2: [usize; MR] = std::array::from_fn(|i| i.wrapping_mul(ep.rsa2));
            let mut ap = ep.a2;
            for _ in 0..ep.k2 {
                let b0 = _mm512_maskz_loadu_ps(m0, bp);
                let b1 = _mm512_maskz_loadu_ps(m1, bp.wrapping_add(16));
                fma_row!(b0, b1, ap, offs2, 0 1 2 3 4 5 6 7 8 9 10 11 12 13);
                ap = ap.wrapping_add(ep.csa2);
                bp = bp.wrapping_add(ldb);
            }
        }
        let va = _mm512_set1_ps(alpha);
        let vb = _mm512_set1_ps(beta);
        for (i, row) in acc.iter().enumerate().take(rows) {
            let cr = c.add(i * ldc);
            let mut r0 = _mm512_mul_ps(va, row[0]);
            let mut r1 = _mm512_mul_ps(va, row[1]);
            if beta != 0.0 {
                r0 = _mm512_fmadd_ps(vb, _mm512_maskz_loadu_ps(m0, cr), r0);
                r1 = _mm512_fmadd_ps(vb, _mm512_maskz_loadu_ps(m1, cr.wrapping_add(16)), r1);
            }
            if !ep.bias.is_null() {
                r0 = _mm512_add_ps(r0, _mm512_maskz_loadu_ps(m0, ep.bias));
                r1 = _mm512_add_ps(r1, _mm512_maskz_loadu_ps(m1, ep.bias.wrapping_add(16)));
            }
            if ep.relu {
                r0 = _mm512_max_ps(r0, _mm512_setzero_ps());
                r1 = _mm512_max_ps(r1, _mm512_setzero_ps());
            }
            _mm512_mask_storeu_ps(cr, m0, r0);
            _mm512_mask_storeu_ps(cr.wrapping_add(16), m1, r1);
        }
    }

    /// Row-major `C = alpha·op(A)·op(B) + beta·C` (see `super::gemm`).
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
        // SAFETY: C is initialised, and the kernel stores only f32 values.
        let cu = unsafe { &mut *(c as *mut [f32] as *mut [MaybeUninit<f32>]) };
        unsafe { sgemm_core(ta, tb, m, n, k, alpha, a, b, beta, cu, None, bias, relu) }
    }

    /// A fresh `relu?(alpha·op(A)·op(B) + bias)` `[m, n]`: every element is
    /// stored once by the kernel, so the buffer is never zeroed first (a
    /// serial memset of the whole output, 250 MB for the feed-forward
    /// hidden layer at paper size).
    #[allow(clippy::too_many_arguments)]
    pub fn sgemm_new(
        ta: bool,
        tb: bool,
        m: usize,
        n: usize,
        k: usize,
        alpha: f32,
        a: &[f32],
        b: &[f32],
        bias: Option<&[f32]>,
        relu: bool,
    ) -> Vec<f32> {
        sgemm_new_with(ta, tb, m, n, k, alpha, a, b, None, bias, relu)
    }

    /// `sgemm_new` of `relu?(alpha·(op(A)·op(B) + s·A2·op(B2)) + bias)`, the
    /// second product from `extra` summed in the same accumulators.
    #[allow(clippy::too_many_arguments)]
    pub fn sgemm_new_with(
        ta: bool,
        tb: bool,
        m: usize,
        n: usize,
        k: usize,
        alpha: f32,
        a: &[f32],
        b: &[f32],
        extra: Option<Extra>,
        bias: Option<&[f32]>,
        relu: bool,
    ) -> Vec<f32> {
        let mut c = Vec::with_capacity(m * n);
        // SAFETY: beta = 0, so C is only written; `sgemm_core` stores every
        // element of its m×n output (each row block, each K block from the
        // first), which makes all m·n values initialised before set_len.
        unsafe {
            sgemm_core(
                ta,
                tb,
                m,
                n,
                k,
                alpha,
                a,
                b,
                0.0,
                &mut c.spare_capacity_mut()[..m * n],
                extra,
                bias,
                relu,
            );
            c.set_len(m * n);
        }
        c
    }

    /// The kernel behind `sgemm_bias_relu` and `sgemm_new`.
    ///
    /// # Safety
    /// With `beta != 0`, every element of `c` must be initialised.
    #[allow(clippy::too_many_arguments)]
    unsafe fn sgemm_core(
        ta: bool,
        tb: bool,
        m: usize,
        n: usize,
        k: usize,
        alpha: f32,
        a: &[f32],
        b: &[f32],
        beta: f32,
        c: &mut [MaybeUninit<f32>],
        extra: Option<Extra>,
        bias: Option<&[f32]>,
        relu: bool,
    ) {
        assert!(
            std::arch::is_x86_feature_detected!("avx512f"),
            "sgemm: AVX-512F missing"
        );
        assert_eq!(a.len(), m * k, "sgemm: A length");
        assert_eq!(b.len(), k * n, "sgemm: B length");
        assert_eq!(c.len(), m * n, "sgemm: C length");
        if let Some(bias) = bias {
            assert_eq!(bias.len(), n, "sgemm: bias length");
        }
        if let Some(e) = &extra {
            assert!(!ta, "sgemm: a second product needs A stored [m, k]");
            assert_eq!(e.a.len(), m * e.k, "sgemm: A2 length");
            assert_eq!(e.b.len(), e.k * n, "sgemm: B2 length");
        }
        assert!(m > 0 && n > 0 && k > 0, "sgemm: empty product");
        let k2 = extra.as_ref().map_or(0, |e| e.k);
        // Packed B panels are contiguous: a strided [k, n] B with n a
        // multiple of 128 floats would crowd a few L1 sets instead.
        let packed = pack_b(tb, n, k, b, extra.as_ref());
        let (bsrc, ldb, pstride): (&[f32], usize, usize) = (&packed, NR, (k + k2) * NR);
        // A long K streams B once per task: fewer, taller row blocks then.
        let threads = rayon::current_num_threads();
        let (tasks, mc_max) = if k >= 2048 {
            (threads, MC_LONG_K)
        } else {
            (4 * threads, MC_SHORT_K)
        };
        let mc = m.div_ceil(tasks).div_ceil(MR).clamp(1, mc_max / MR) * MR;
        let panels = n.div_ceil(NR);
        c.par_chunks_mut(mc * n)
            .enumerate()
            .for_each(|(blk, cblk)| {
                let i0 = blk * mc;
                let mcb = cblk.len() / n;
                let mut ap = vec![0.0f32; KC.min(k) * MR];
                let mut ap2 = vec![0.0f32; k2 * MR];
                for p0 in (0..k).step_by(KC) {
                    let kc = KC.min(k - p0);
                    let beta_blk = if p0 == 0 { beta } else { 1.0 };
                    let last = p0 + kc == k;
                    for ip in 0..mcb.div_ceil(MR) {
                        let rows = MR.min(mcb - ip * MR);
                        let r0 = i0 + ip * MR;
                        // A stored [m, k] is read in place (row i, depth p at i·rsa +
                        // p·csa). Stored [k, m], its depths are m apart (often a multiple
                        // of 4 KiB, which thrashes one L1 set), so it is copied into a
                        // contiguous panel, as is a short last panel.
                        let (apan, rsa, csa) = if rows < MR || ta {
                            pack_a(ta, m, k, a, r0, rows, p0, kc, &mut ap);
                            (&ap[..], 1, MR)
                        } else {
                            (&a[r0 * k + p0..], k, 1)
                        };
                        // The second product's rows (read in place, or a
                        // zero-padded copy for a short last panel).
                        let (a2, rsa2, csa2) = match &extra {
                            Some(e) if last && rows < MR => {
                                pack_a(false, m, e.k, e.a, r0, rows, 0, e.k, &mut ap2);
                                (ap2.as_ptr(), 1, MR)
                            }
                            Some(e) if last => (e.a[r0 * e.k..].as_ptr(), e.k, 1),
                            _ => (std::ptr::null(), 0, 0),
                        };
                        for jp in 0..panels {
                            let j0 = jp * NR;
                            let cols = NR.min(n - j0);
                            let ep = Epilogue {
                                k2: if last { k2 } else { 0 },
                                a2,
                                rsa2,
                                csa2,
                                bias: match bias {
                                    Some(bv) if last => bv[j0..].as_ptr(),
                                    _ => std::ptr::null(),
                                },
                                relu: relu && last,
                            };
                            // SAFETY: AVX-512F asserted above; the A panel has MR rows
                            // of kc depths at these strides inside `a` (or `ap`), and
                            // in the last block A2's MR rows of k2 depths inside
                            // `e.a` (or `ap2`); the B rows p0..p0+kc (then k..k+k2 in
                            // the last block) of this panel have `cols` valid floats
                            // from this offset; the tile lies inside this C block.
                            unsafe {
                                micro(
                                    kc,
                                    apan.as_ptr(),
                                    rsa,
                                    csa,
                                    bsrc.as_ptr().add(jp * pstride + p0 * ldb),
                                    ldb,
                                    cblk.as_mut_ptr().add(ip * MR * n + j0) as *mut f32,
                                    n,
                                    alpha,
                                    beta_blk,
                                    rows,
                                    cols,
                                    ep,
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
