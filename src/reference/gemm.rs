//! Matrix products for the reference kernels: one BLAS-like entry point over
//! row-major slices. Every product runs its K loop in order for each output
//! element and splits only output tiles between threads, so results do not
//! depend on the thread count.
use super::float::Float;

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
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        for v in c.iter_mut() {
            *v = if beta == F::ZERO { F::ZERO } else { *v * beta };
        }
        return;
    }
    let (rsa, csa) = if ta { (1, m as isize) } else { (k as isize, 1) };
    let (rsb, csb) = if tb { (1, k as isize) } else { (n as isize, 1) };
    // SAFETY: the lengths were checked above against the strides chosen here,
    // and `c` is a distinct &mut borrow.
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
