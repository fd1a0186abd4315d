//! Launcher of shaders/layernorm.wgsl (rows chunked past one binding);
//! dgamma and dbeta are fixed-order column sums.

use super::reduce;
use crate::device::backend::{LayerNormGrads, LayerNormSaved};
use crate::device::runtime::{Access::*, Kernel, Runtime, Slice};
use crate::device::tensor::GpuTensor;

const SRC: &str = include_str!("../../shaders/layernorm.wgsl");
const BINDINGS: &[crate::device::runtime::Access] =
    &[Read, Read, Read, ReadWrite, ReadWrite, ReadWrite, ReadWrite];
pub const FORWARD: Kernel = Kernel {
    name: "layernorm",
    src: SRC,
    entry: "forward",
    bindings: BINDINGS.split_at(6).0,
};
pub const BACKWARD: Kernel = Kernel {
    name: "layernorm",
    src: SRC,
    entry: "backward",
    bindings: BINDINGS,
};

pub const FORWARD_ROWWISE: Kernel = Kernel {
    name: "layernorm",
    src: SRC,
    entry: "forward_rowwise",
    bindings: BINDINGS.split_at(6).0,
};
pub const BACKWARD_ROWWISE: Kernel = Kernel {
    name: "layernorm",
    src: SRC,
    entry: "backward_rowwise",
    bindings: BINDINGS,
};

/// The kernel and its grid for `rows` rows: a workgroup per row with tree
/// sums, or (CPU adapters) an invocation per row.
fn pick<'k>(
    rt: &Runtime,
    tree: &'k Kernel,
    rowwise: &'k Kernel,
    rows: usize,
) -> (&'k Kernel, [u32; 3]) {
    if rt.cpu_style() {
        (rowwise, rt.fold(rows.div_ceil(64)))
    } else {
        (tree, rt.fold(rows))
    }
}

pub const EPS: f32 = 1e-5;

fn rows_cols(x: &GpuTensor) -> (usize, usize) {
    let c = *x.shape.last().expect("layernorm: scalar tensor");
    (x.numel() / c.max(1), c)
}

pub fn forward(
    rt: &Runtime,
    x: &GpuTensor,
    gamma: &GpuTensor,
    beta: &GpuTensor,
) -> (GpuTensor, LayerNormSaved<GpuTensor>) {
    let (n, d) = rows_cols(x);
    assert_eq!(gamma.numel(), d, "layernorm: gamma length");
    assert_eq!(beta.numel(), d, "layernorm: beta length");
    let y = rt.alloc(&x.shape);
    let mean = rt.alloc(&[n]);
    let rstd = rt.alloc(&[n]);
    for (s, cnt) in rt.row_chunks(n, &[d * 4, 4], 1) {
        let (k, grid) = pick(rt, &FORWARD, &FORWARD_ROWWISE, cnt);
        rt.dispatch(
            k,
            &[cnt as u32, d as u32, EPS.to_bits(), 0],
            &[
                Slice::rows(x, d, s, cnt),
                Slice::whole(gamma),
                Slice::whole(beta),
                Slice::rows(&mean, 1, s, cnt),
                Slice::rows(&rstd, 1, s, cnt),
                Slice::rows(&y, d, s, cnt),
            ],
            grid,
        );
    }
    (y, LayerNormSaved { mean, rstd })
}

pub fn backward(
    rt: &Runtime,
    x: &GpuTensor,
    gamma: &GpuTensor,
    saved: &LayerNormSaved<GpuTensor>,
    dy: &GpuTensor,
    want_param_grads: bool,
) -> LayerNormGrads<GpuTensor> {
    let (n, d) = rows_cols(x);
    assert_eq!(dy.numel(), n * d, "layernorm_backward: dy shape");
    let dx = rt.alloc(&x.shape);
    let dyxhat = rt.alloc(&[n, d]);
    for (s, cnt) in rt.row_chunks(n, &[d * 4, 4], 1) {
        let (k, grid) = pick(rt, &BACKWARD, &BACKWARD_ROWWISE, cnt);
        rt.dispatch(
            k,
            &[cnt as u32, d as u32, EPS.to_bits(), 0],
            &[
                Slice::rows(x, d, s, cnt),
                Slice::whole(gamma),
                Slice::rows(dy, d, s, cnt),
                Slice::rows(&saved.mean, 1, s, cnt),
                Slice::rows(&saved.rstd, 1, s, cnt),
                Slice::rows(&dx, d, s, cnt),
                Slice::rows(&dyxhat, d, s, cnt),
            ],
            grid,
        );
    }
    let (dgamma, dbeta) = if want_param_grads {
        (
            Some(reduce::colsum(rt, &dyxhat, n, d, d, 0, 1.0)),
            Some(reduce::colsum(rt, dy, n, d, d, 0, 1.0)),
        )
    } else {
        (None, None)
    };
    LayerNormGrads { dx, dgamma, dbeta }
}
