//! Fresh output buffers filled in parallel. Every op returns a new Vec, many
//! of them tens to hundreds of MB at the update's size; `vec![0.0; n]` on
//! memory the allocator reuses is a serial memset of the whole buffer
//! before the op's parallel work (about a tenth of a PPO update's wall time
//! at paper size went to these memsets).
use super::float::Float;
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Elements per parallel piece.
pub const PIECE: usize = 1 << 14;

/// A fresh `n`-value Vec whose `PIECE`-long pieces (the last one shorter)
/// `fill(start, piece)` writes in parallel, with no zeroing first.
///
/// # Safety
/// `fill` must write every element of every piece it is given.
pub(crate) unsafe fn par_new<F: Float>(
    n: usize,
    fill: impl Fn(usize, &mut [MaybeUninit<F>]) + Sync + Send,
) -> Vec<F> {
    let mut y = Vec::with_capacity(n);
    y.spare_capacity_mut()[..n]
        .par_chunks_mut(PIECE)
        .enumerate()
        .for_each(|(i, o)| fill(i * PIECE, o));
    // SAFETY: the caller's `fill` wrote all n values.
    unsafe { y.set_len(n) };
    y
}

/// `n` zeros, written in parallel (for outputs that kernels accumulate into).
pub fn par_zeros<F: Float>(n: usize) -> Vec<F> {
    // SAFETY: every piece is filled with zeros.
    unsafe {
        par_new(n, |_, o: &mut [MaybeUninit<F>]| {
            for v in o.iter_mut() {
                v.write(F::ZERO);
            }
        })
    }
}
