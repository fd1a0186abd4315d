//! Launcher of shaders/reduce.wgsl: column sums (two passes past 2048 rows),
//! the global gradient norm, and the PPO scalars; all in a fixed order.

use crate::device::runtime::{Access::*, Kernel, Runtime, Slice, WG};
use crate::device::tensor::GpuTensor;

const SRC: &str = include_str!("../../shaders/reduce.wgsl");
const XY: &[crate::device::runtime::Access] = &[Read, ReadWrite];
pub const COLSUM: Kernel = Kernel {
    name: "reduce",
    src: SRC,
    entry: "colsum",
    bindings: XY,
};
pub const SUMSQ: Kernel = Kernel {
    name: "reduce",
    src: SRC,
    entry: "sumsq_partial",
    bindings: XY,
};
pub const SUM_SQRT: Kernel = Kernel {
    name: "reduce",
    src: SRC,
    entry: "sum_sqrt",
    bindings: XY,
};
pub const PPO_SCALARS: Kernel = Kernel {
    name: "reduce",
    src: SRC,
    entry: "ppo_scalars",
    bindings: XY,
};

/// Rows a single pass sums per column before a second pass takes over.
const SINGLE_PASS_ROWS: usize = 2048;
/// Rows per block of the first pass.
const BLOCK: usize = 256;
/// Elements per workgroup of `sumsq_partial`.
const SUMSQ_BLOCK: usize = 256 * 16;

#[allow(clippy::too_many_arguments)]
fn pass(
    rt: &Runtime,
    x: Slice,
    rows: usize,
    cols: usize,
    ld: usize,
    col_off: usize,
    rpb: usize,
    block_base: usize,
    y: Slice,
    alpha: f32,
    accumulate: bool,
) {
    let nblk = rows.div_ceil(rpb);
    let params = [
        rows as u32,
        cols as u32,
        ld as u32,
        col_off as u32,
        rpb as u32,
        block_base as u32,
        accumulate as u32,
        alpha.to_bits(),
    ];
    rt.dispatch(
        &COLSUM,
        &params,
        &[x, y],
        rt.fold((nblk * cols).div_ceil(WG as usize)),
    );
}

/// `y [cols] (+)= alpha · Σ_r x[r·ld + col_off + c]`, rows summed in order
/// within blocks and blocks in order.
#[allow(clippy::too_many_arguments)]
pub fn colsum_into(
    rt: &Runtime,
    x: &GpuTensor,
    rows: usize,
    cols: usize,
    ld: usize,
    col_off: usize,
    y: &GpuTensor,
    alpha: f32,
    accumulate: bool,
) {
    assert!(y.numel() >= cols, "colsum: output too small");
    assert!(
        rows == 0 || (rows - 1) * ld + col_off + cols <= x.numel(),
        "colsum: x too small"
    );
    if cols == 0 {
        return;
    }
    if rows == 0 {
        if !accumulate {
            rt.clear(y);
        }
        return;
    }
    let chunks = rt.row_chunks(rows, &[ld * 4], 1);
    if rows <= SINGLE_PASS_ROWS && chunks.len() == 1 {
        pass(
            rt,
            Slice::whole(x),
            rows,
            cols,
            ld,
            col_off,
            rows,
            0,
            Slice::whole(y),
            alpha,
            accumulate,
        );
        return;
    }
    // Pass 1: blocks of BLOCK rows per chunk, numbered across the chunks in order.
    let nblk: usize = chunks.iter().map(|&(_, cnt)| cnt.div_ceil(BLOCK)).sum();
    let partial = rt.alloc(&[nblk, cols]);
    let mut base = 0;
    for (s, cnt) in chunks {
        let bytes = ((cnt - 1) * ld + col_off + cols) * 4;
        let xs = Slice {
            buf: x.buffer(),
            offset: (s * ld * 4) as u64,
            size: bytes as u64,
        };
        pass(
            rt,
            xs,
            cnt,
            cols,
            ld,
            col_off,
            BLOCK,
            base,
            Slice::whole(&partial),
            1.0,
            false,
        );
        base += cnt.div_ceil(BLOCK);
    }
    pass(
        rt,
        Slice::whole(&partial),
        nblk,
        cols,
        cols,
        0,
        nblk,
        0,
        Slice::whole(y),
        alpha,
        accumulate,
    );
}

pub fn colsum(
    rt: &Runtime,
    x: &GpuTensor,
    rows: usize,
    cols: usize,
    ld: usize,
    col_off: usize,
    alpha: f32,
) -> GpuTensor {
    let y = rt.alloc(&[cols]);
    colsum_into(rt, x, rows, cols, ld, col_off, &y, alpha, false);
    y
}

/// The L2 norm over all the tensors, `[1]`: per-block sums of squares in
/// tensor order, then one fixed-order tree.
pub fn global_norm(rt: &Runtime, ts: &[&GpuTensor]) -> GpuTensor {
    let blocks: Vec<usize> = ts.iter().map(|t| t.numel().div_ceil(SUMSQ_BLOCK)).collect();
    let total: usize = blocks.iter().sum();
    let partial = rt.alloc(&[total.max(1)]);
    let out = rt.alloc(&[1]);
    if total == 0 {
        return rt.zeros(&[1]);
    }
    let mut off = 0;
    for (t, &nb) in ts.iter().zip(&blocks) {
        if nb == 0 {
            continue;
        }
        assert!(
            t.bytes() <= rt.limits.max_storage_buffer_binding_size,
            "grad_norm: tensor {:?} exceeds one binding",
            t.shape
        );
        let params = [t.numel() as u32, 0, 0, off as u32, 0, 0, 0, 0];
        rt.dispatch(
            &SUMSQ,
            &params,
            &[Slice::whole(t), Slice::whole(&partial)],
            rt.fold(nb),
        );
        off += nb;
    }
    let params = [total as u32, 0, 0, 0, 0, 0, 0, 0];
    rt.dispatch(
        &SUM_SQRT,
        &params,
        &[Slice::whole(&partial), Slice::whole(&out)],
        [1, 1, 1],
    );
    out
}

/// `[loss, pi_loss, val_loss, approx_kl]` from the per-sample terms `[b, 3]`.
pub fn ppo_scalars(rt: &Runtime, terms: &GpuTensor, b: usize, value_coef: f32) -> GpuTensor {
    let out = rt.alloc(&[4]);
    let params = [b as u32, 3, 3, 0, 0, 0, 0, value_coef.to_bits()];
    rt.dispatch(
        &PPO_SCALARS,
        &params,
        &[Slice::whole(terms), Slice::whole(&out)],
        [1, 1, 1],
    );
    out
}
