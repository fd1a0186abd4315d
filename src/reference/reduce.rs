//! Thread-count-independent reductions: rows are cut into fixed-size chunks,
//! each chunk is summed in row order, and the chunk partials are combined in
//! chunk order. The bits depend on the data and `ROW_CHUNK`, never on how
//! many rayon threads ran.
use super::float::Float;
use rayon::prelude::*;

/// Rows per partial sum. Fixed: changing it changes the bits.
pub const ROW_CHUNK: usize = 256;

/// Column sums of a row-major `[n, c]` matrix: `[c]`.
pub fn col_sum<F: Float>(x: &[F], n: usize, c: usize) -> Vec<F> {
    assert_eq!(x.len(), n * c, "col_sum: data length");
    col_sum_map(n, c, |r, out| {
        for (o, v) in out.iter_mut().zip(&x[r * c..(r + 1) * c]) {
            *o += *v;
        }
    })
}

/// Sum over rows `r` of a per-row contribution that `add_row(r, acc)` adds
/// into the `[c]` accumulator. Chunked and combined as described above.
pub fn col_sum_map<F: Float>(
    n: usize,
    c: usize,
    add_row: impl Fn(usize, &mut [F]) + Sync,
) -> Vec<F> {
    let chunks = n.div_ceil(ROW_CHUNK);
    let partials: Vec<Vec<F>> = (0..chunks)
        .into_par_iter()
        .map(|ci| {
            let mut acc = vec![F::ZERO; c];
            for r in ci * ROW_CHUNK..((ci + 1) * ROW_CHUNK).min(n) {
                add_row(r, &mut acc);
            }
            acc
        })
        .collect();
    let mut out = vec![F::ZERO; c];
    for p in &partials {
        for (o, v) in out.iter_mut().zip(p) {
            *o += *v;
        }
    }
    out
}

/// Sum of squares of a slice in f64, chunked the same way.
pub fn sum_squares<F: Float>(x: &[F]) -> f64 {
    const CHUNK: usize = 1 << 14;
    let partials: Vec<f64> = x
        .par_chunks(CHUNK)
        .map(|ch| ch.iter().map(|v| v.to_f64() * v.to_f64()).sum::<f64>())
        .collect();
    partials.iter().sum()
}
