//! Launcher of shaders/prefix.wgsl; dp sums over the batch in order (colsum).

use super::reduce;
use crate::device::runtime::{Access::*, Kernel, Runtime, Slice, WG};
use crate::device::tensor::GpuTensor;

const SRC: &str = include_str!("../../shaders/prefix.wgsl");
const BINDINGS: &[crate::device::runtime::Access] = &[Read, Read, ReadWrite];
pub const CONCAT: Kernel = Kernel {
    name: "prefix",
    src: SRC,
    entry: "concat",
    bindings: BINDINGS,
};
pub const BACKWARD_DX: Kernel = Kernel {
    name: "prefix",
    src: SRC,
    entry: "backward_dx",
    bindings: BINDINGS,
};

pub fn concat(rt: &Runtime, p: &GpuTensor, x: &GpuTensor) -> GpuTensor {
    assert_eq!(x.shape.len(), 3, "prefix_concat: x must be [B, L, d]");
    let (b, l, d) = (x.shape[0], x.shape[1], x.shape[2]);
    assert_eq!(p.shape.len(), 2, "prefix_concat: p must be [m, d]");
    assert_eq!(p.shape[1], d, "prefix_concat: p width");
    let m = p.shape[0];
    let y = rt.alloc(&[b, m + l, d]);
    for (st, cnt) in rt.row_chunks(b, &[l * d * 4, (m + l) * d * 4], 1) {
        let n = cnt * (m + l) * d;
        rt.dispatch(
            &CONCAT,
            &[n as u32, m as u32, l as u32, d as u32],
            &[
                Slice::whole(p),
                Slice::rows(x, l * d, st, cnt),
                Slice::rows(&y, (m + l) * d, st, cnt),
            ],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    y
}

pub fn backward(rt: &Runtime, dy: &GpuTensor, m: usize) -> (GpuTensor, GpuTensor) {
    assert_eq!(
        dy.shape.len(),
        3,
        "prefix_concat_backward: dy must be [B, m + L, d]"
    );
    let (b, ml, d) = (dy.shape[0], dy.shape[1], dy.shape[2]);
    assert!(m <= ml, "prefix_concat_backward: m {m} > tokens {ml}");
    let l = ml - m;
    let dx = rt.alloc(&[b, l, d]);
    for (st, cnt) in rt.row_chunks(b, &[ml * d * 4, l * d * 4], 1) {
        let n = cnt * l * d;
        let dys = Slice::rows(dy, ml * d, st, cnt);
        rt.dispatch(
            &BACKWARD_DX,
            &[n as u32, m as u32, l as u32, d as u32],
            &[dys, dys, Slice::rows(&dx, l * d, st, cnt)],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    let dp = reduce::colsum(rt, dy, b, m * d, ml * d, 0, 1.0);
    let dp = GpuTensor {
        buf: dp.buf,
        shape: vec![m, d],
    };
    (dp, dx)
}
