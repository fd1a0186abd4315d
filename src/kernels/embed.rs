//! Limb embedding: `((obs·wᵀ + b)·scale + pos[0:L])·(1 − mask)` as one matmul
//! launch and the epilogue of shaders/embed.wgsl; the backward masks dy once
//! and reuses matmul (dW) and colsum (db, dpos).

use super::matmul::{gemm, Gemm};
use super::reduce;
use crate::device::backend::EmbedGrads;
use crate::device::runtime::{Access::*, Kernel, Runtime, Slice, WG};
use crate::device::tensor::GpuTensor;

const SRC: &str = include_str!("../../shaders/embed.wgsl");
const BINDINGS: &[crate::device::runtime::Access] = &[Read, Read, ReadWrite];
pub const FINISH: Kernel = Kernel {
    name: "embed",
    src: SRC,
    entry: "finish",
    bindings: BINDINGS,
};
pub const MASK_GRAD: Kernel = Kernel {
    name: "embed",
    src: SRC,
    entry: "mask_grad",
    bindings: BINDINGS,
};

fn dims3(t: &GpuTensor, what: &str) -> (usize, usize, usize) {
    assert_eq!(
        t.shape.len(),
        3,
        "{what}: want [B, L, c], got {:?}",
        t.shape
    );
    (t.shape[0], t.shape[1], t.shape[2])
}

#[allow(clippy::too_many_arguments)]
pub fn forward(
    rt: &Runtime,
    dummy: &GpuTensor,
    obs: &GpuTensor,
    w: &GpuTensor,
    b: &GpuTensor,
    pos: &GpuTensor,
    mask: &GpuTensor,
    scale: f32,
) -> GpuTensor {
    let (bs, l, f) = dims3(obs, "embed obs");
    assert_eq!(w.shape.len(), 2, "embed: w must be [d, f]");
    let d = w.shape[0];
    assert_eq!(w.shape[1], f, "embed: w width");
    assert_eq!(b.numel(), d, "embed: b must be [d]");
    assert!(
        pos.shape.len() == 2 && pos.shape[0] >= l && pos.shape[1] == d,
        "embed: pos {:?} for L {l}, d {d}",
        pos.shape
    );
    assert_eq!(mask.numel(), bs * l, "embed: mask must be [B, L]");
    let rows = bs * l;
    let mut g = Gemm::new(obs, false, w, true, rows, d, f);
    g.bias = Some(b);
    let y = gemm(rt, dummy, &g, &[bs, l, d]);
    // Chunks of whole samples, so row % L is the limb index.
    for (st, cnt) in rt.row_chunks(bs, &[l * d * 4, l * 4], 1) {
        let n = cnt * l * d;
        rt.dispatch(
            &FINISH,
            &[n as u32, d as u32, l as u32, 0, scale.to_bits(), 0, 0, 0],
            &[
                Slice::whole(pos),
                Slice::rows(mask, l, st, cnt),
                Slice::rows(&y, l * d, st, cnt),
            ],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    y
}

pub fn backward(
    rt: &Runtime,
    dummy: &GpuTensor,
    obs: &GpuTensor,
    mask: &GpuTensor,
    dy: &GpuTensor,
    scale: f32,
) -> EmbedGrads<GpuTensor> {
    let (bs, l, f) = dims3(obs, "embed_backward obs");
    let (_, _, d) = dims3(dy, "embed_backward dy");
    assert_eq!(dy.numel(), bs * l * d, "embed_backward: dy shape");
    let rows = bs * l;
    let gm = rt.alloc(&[rows, d]);
    for (st, cnt) in rt.row_chunks(rows, &[d * 4, 4], 1) {
        let n = cnt * d;
        rt.dispatch(
            &MASK_GRAD,
            &[n as u32, d as u32, l as u32, 0, 0, 0, 0, 0],
            &[
                Slice::rows(dy, d, st, cnt),
                Slice::rows(mask, 1, st, cnt),
                Slice::rows(&gm, d, st, cnt),
            ],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    let mut g = Gemm::new(&gm, true, obs, false, d, f, rows);
    g.alpha = scale;
    let dw = gemm(rt, dummy, &g, &[d, f]);
    let db = reduce::colsum(rt, &gm, rows, d, d, 0, scale);
    let dpos = reduce::colsum(rt, &gm, bs, l * d, l * d, 0, 1.0);
    let dpos = GpuTensor {
        buf: dpos.buf,
        shape: vec![l, d],
    };
    EmbedGrads { dw, db, dpos }
}
