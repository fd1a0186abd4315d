//! Launcher of shaders/attention.wgsl, chunked over the batch when the
//! probabilities `[B, heads, S, S]` exceed one binding.

use crate::device::runtime::{Access::*, Kernel, Runtime, Slice};
use crate::device::tensor::GpuTensor;

const SRC: &str = include_str!("../../shaders/attention.wgsl");
const BINDINGS: &[crate::device::runtime::Access] =
    &[Read, Read, ReadWrite, ReadWrite, ReadWrite, ReadWrite];
pub const FORWARD: Kernel = Kernel {
    name: "attention",
    src: SRC,
    entry: "forward",
    bindings: BINDINGS.split_at(4).0,
};
pub const BACKWARD_Q: Kernel = Kernel {
    name: "attention",
    src: SRC,
    entry: "backward_q",
    bindings: BINDINGS,
};
pub const BACKWARD_KV: Kernel = Kernel {
    name: "attention",
    src: SRC,
    entry: "backward_kv",
    bindings: BINDINGS,
};

const VEC4_SRC: &str = include_str!("../../shaders/attention_vec4.wgsl");
pub const FORWARD4: Kernel = Kernel {
    name: "attention_vec4",
    src: VEC4_SRC,
    entry: "forward",
    bindings: BINDINGS.split_at(4).0,
};
pub const BACKWARD_Q4: Kernel = Kernel {
    name: "attention_vec4",
    src: VEC4_SRC,
    entry: "backward_q",
    bindings: BINDINGS,
};
pub const BACKWARD_KV4: Kernel = Kernel {
    name: "attention_vec4",
    src: VEC4_SRC,
    entry: "backward_kv",
    bindings: BINDINGS,
};

fn dims(qkv: &GpuTensor, heads: usize) -> (usize, usize, usize, usize) {
    assert_eq!(
        qkv.shape.len(),
        3,
        "attention: qkv must be [B, S, 3d], got {:?}",
        qkv.shape
    );
    let (b, s, d3) = (qkv.shape[0], qkv.shape[1], qkv.shape[2]);
    assert_eq!(d3 % 3, 0, "attention: qkv last dim {d3} is not 3d");
    let d = d3 / 3;
    assert!(
        heads > 0 && d % heads == 0,
        "attention: d {d} not divisible by heads {heads}"
    );
    (b, s, d, d / heads)
}

/// Head rows are read as vec4 when the head width allows it.
fn vec4(dh: usize) -> bool {
    dh % 4 == 0
}

fn params(nb: usize, s: usize, d: usize, heads: usize, dh: usize) -> [u32; 8] {
    let scale = 1.0 / (dh as f32).sqrt();
    let u = if vec4(dh) { 4 } else { 1 };
    [
        nb as u32,
        s as u32,
        (d / u) as u32,
        heads as u32,
        (dh / u) as u32,
        scale.to_bits(),
        0,
        0,
    ]
}

pub fn forward(
    rt: &Runtime,
    qkv: &GpuTensor,
    key_mask: &GpuTensor,
    heads: usize,
) -> (GpuTensor, GpuTensor) {
    let (b, s, d, dh) = dims(qkv, heads);
    assert_eq!(
        key_mask.numel(),
        b * s,
        "attention: key_mask must be [B, S]"
    );
    let ctx = rt.alloc(&[b, s, d]);
    let probs = rt.alloc(&[b, heads, s, s]);
    let hss = heads * s * s;
    for (st, cnt) in rt.row_chunks(b, &[s * 3 * d * 4, s * 4, hss * 4, s * d * 4], 1) {
        rt.dispatch(
            if vec4(dh) { &FORWARD4 } else { &FORWARD },
            &params(cnt, s, d, heads, dh),
            &[
                Slice::rows(qkv, s * 3 * d, st, cnt),
                Slice::rows(key_mask, s, st, cnt),
                Slice::rows(&probs, hss, st, cnt),
                Slice::rows(&ctx, s * d, st, cnt),
            ],
            rt.fold((cnt * heads * s).div_ceil(64)),
        );
    }
    (ctx, probs)
}

pub fn backward(
    rt: &Runtime,
    dummy: &GpuTensor,
    qkv: &GpuTensor,
    probs: &GpuTensor,
    dctx: &GpuTensor,
    heads: usize,
) -> GpuTensor {
    let (b, s, d, dh) = dims(qkv, heads);
    assert_eq!(
        probs.numel(),
        b * heads * s * s,
        "attention_backward: probs shape"
    );
    assert_eq!(dctx.numel(), b * s * d, "attention_backward: dctx shape");
    let dqkv = rt.alloc(&qkv.shape);
    let ds = rt.alloc(&[b, heads, s, s]);
    let hss = heads * s * s;
    for (st, cnt) in rt.row_chunks(b, &[s * 3 * d * 4, hss * 4, s * d * 4], 1) {
        let args = [
            Slice::rows(qkv, s * 3 * d, st, cnt),
            Slice::whole(dummy),
            Slice::rows(probs, hss, st, cnt),
            Slice::rows(dctx, s * d, st, cnt),
            Slice::rows(&dqkv, s * 3 * d, st, cnt),
            Slice::rows(&ds, hss, st, cnt),
        ];
        let groups = rt.fold((cnt * heads * s).div_ceil(64));
        let p = params(cnt, s, d, heads, dh);
        let (q, kv) = if vec4(dh) {
            (&BACKWARD_Q4, &BACKWARD_KV4)
        } else {
            (&BACKWARD_Q, &BACKWARD_KV)
        };
        rt.dispatch(q, &p, &args, groups);
        rt.dispatch(kv, &p, &args, groups);
    }
    dqkv
}
