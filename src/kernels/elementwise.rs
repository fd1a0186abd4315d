//! Launcher of shaders/elementwise.wgsl: add, scale, ReLU and its backward,
//! channel gains and their backward, concat-broadcast and masked token
//! means (chunked over rows or batches where a tensor exceeds one binding).

use crate::device::runtime::{Access, Access::*, Kernel, Runtime, Slice, WG};
use crate::device::tensor::GpuTensor;

const SRC: &str = include_str!("../../shaders/elementwise.wgsl");
const B3: &[Access] = &[Read, Read, ReadWrite];
const fn k(entry: &'static str) -> Kernel {
    Kernel {
        name: "elementwise",
        src: SRC,
        entry,
        bindings: B3,
    }
}
pub const ADD: Kernel = k("add");
pub const SCALE: Kernel = k("scale");
pub const RELU: Kernel = k("relu");
pub const MASK_ROWS: Kernel = k("mask_rows");
pub const MUL_CHANNELS: Kernel = k("mul_channels");
pub const MUL: Kernel = k("mul");
pub const RELU_BACKWARD: Kernel = k("relu_backward");
pub const CONCAT_BROADCAST: Kernel = k("concat_broadcast");
pub const CONCAT_DTOK: Kernel = k("concat_broadcast_dtok");
pub const CONCAT_DFEAT: Kernel = k("concat_broadcast_dfeat");
pub const MASKED_MEAN: Kernel = k("masked_token_mean");
pub const MASKED_MEAN_BACKWARD: Kernel = k("masked_token_mean_backward");

fn params(n: usize, d0: usize, d1: usize, d2: usize, s: f32) -> [u32; 8] {
    [
        n as u32,
        d0 as u32,
        d1 as u32,
        d2 as u32,
        s.to_bits(),
        0,
        0,
        0,
    ]
}

/// A flat elementwise kernel over `n` elements, chunked by elements.
fn flat(rt: &Runtime, kern: &Kernel, x0: &GpuTensor, x1: &GpuTensor, y: &GpuTensor, s: f32) {
    let n = y.numel();
    for (st, cnt) in rt.row_chunks(n, &[4, 4, 4], 1) {
        let x1s = if x1.numel() == n {
            Slice::rows(x1, 1, st, cnt)
        } else {
            Slice::whole(x1)
        };
        rt.dispatch(
            kern,
            &params(cnt, 0, 0, 0, s),
            &[Slice::rows(x0, 1, st, cnt), x1s, Slice::rows(y, 1, st, cnt)],
            rt.fold(cnt.div_ceil(WG as usize)),
        );
    }
}

pub fn add(rt: &Runtime, a: &GpuTensor, b: &GpuTensor) -> GpuTensor {
    assert_eq!(a.shape, b.shape, "add: shapes differ");
    let y = rt.alloc(&a.shape);
    flat(rt, &ADD, a, b, &y, 0.0);
    y
}

pub fn scale(rt: &Runtime, a: &GpuTensor, s: f32) -> GpuTensor {
    let y = rt.alloc(&a.shape);
    flat(rt, &SCALE, a, a, &y, s);
    y
}

/// `x · (1 − mask[row])` over rows of `x.numel() / mask.numel()`.
pub fn mask_rows(rt: &Runtime, x: &GpuTensor, mask: &GpuTensor) -> GpuTensor {
    let rows = mask.numel();
    assert!(
        rows > 0 && x.numel() % rows == 0,
        "mask_rows: {:?} by a mask of {rows}",
        x.shape
    );
    let c = x.numel() / rows;
    let y = rt.alloc(&x.shape);
    for (st, cnt) in rt.row_chunks(rows, &[4 * c, 4, 4 * c], 1) {
        rt.dispatch(
            &MASK_ROWS,
            &params(cnt * c, c, 0, 0, 0.0),
            &[
                Slice::rows(x, c, st, cnt),
                Slice::rows(mask, 1, st, cnt),
                Slice::rows(&y, c, st, cnt),
            ],
            rt.fold((cnt * c).div_ceil(WG as usize)),
        );
    }
    y
}

/// `x [..., c] ⊙ g [c]`, chunked by whole rows so that the channel of
/// element i stays `i % c`.
pub fn mul_channels(rt: &Runtime, x: &GpuTensor, g: &GpuTensor) -> GpuTensor {
    let c = g.numel();
    assert!(
        g.shape.len() == 1 && x.shape.last() == Some(&c),
        "mul_channels: {:?} by gains {:?}",
        x.shape,
        g.shape
    );
    let y = rt.alloc(&x.shape);
    let rows = x.numel() / c.max(1);
    if rows == 0 {
        return y;
    }
    for (st, cnt) in rt.row_chunks(rows, &[4 * c, 4, 4 * c], 1) {
        rt.dispatch(
            &MUL_CHANNELS,
            &params(cnt * c, c, 0, 0, 0.0),
            &[
                Slice::rows(x, c, st, cnt),
                Slice::whole(g),
                Slice::rows(&y, c, st, cnt),
            ],
            rt.fold((cnt * c).div_ceil(WG as usize)),
        );
    }
    y
}

/// Backward of `mul_channels`: `dx = dy ⊙ g`; `dg = Σ_rows dy ⊙ x`, the
/// product elementwise, then the column sums in a fixed order.
pub fn mul_channels_backward(
    rt: &Runtime,
    x: &GpuTensor,
    g: &GpuTensor,
    dy: &GpuTensor,
) -> (GpuTensor, GpuTensor) {
    assert_eq!(x.shape, dy.shape, "mul_channels backward: x and dy differ");
    let dx = mul_channels(rt, dy, g);
    let prod = rt.alloc(&x.shape);
    flat(rt, &MUL, dy, x, &prod, 0.0);
    let c = g.numel();
    let rows = x.numel() / c.max(1);
    let dg = super::reduce::colsum(rt, &prod, rows, c, c, 0, 1.0);
    (dx, dg)
}

/// `max(a, 0)`.
pub fn relu(rt: &Runtime, a: &GpuTensor) -> GpuTensor {
    let y = rt.alloc(&a.shape);
    flat(rt, &RELU, a, a, &y, 0.0);
    y
}

/// `dy · [y > 0]`.
pub fn relu_backward(rt: &Runtime, dy: &GpuTensor, y: &GpuTensor) -> GpuTensor {
    assert_eq!(dy.numel(), y.numel(), "relu backward: dy and y differ");
    let out = rt.alloc(&dy.shape);
    flat(rt, &RELU_BACKWARD, dy, y, &out, 0.0);
    out
}

fn dims3(t: &GpuTensor, what: &str) -> (usize, usize, usize) {
    assert_eq!(
        t.shape.len(),
        3,
        "{what}: want [B, S, c], got {:?}",
        t.shape
    );
    (t.shape[0], t.shape[1], t.shape[2])
}

pub fn concat_broadcast(rt: &Runtime, tok: &GpuTensor, feat: &GpuTensor) -> GpuTensor {
    let (b, s, d) = dims3(tok, "concat_broadcast tok");
    assert_eq!(feat.shape.len(), 2, "concat_broadcast: feat must be [B, h]");
    assert_eq!(feat.shape[0], b, "concat_broadcast: feat batch");
    let h = feat.shape[1];
    let y = rt.alloc(&[b, s, d + h]);
    for (st, cnt) in rt.row_chunks(b, &[s * d * 4, h * 4, s * (d + h) * 4], 1) {
        let n = cnt * s * (d + h);
        rt.dispatch(
            &CONCAT_BROADCAST,
            &params(n, s, d, h, 0.0),
            &[
                Slice::rows(tok, s * d, st, cnt),
                Slice::rows(feat, h, st, cnt),
                Slice::rows(&y, s * (d + h), st, cnt),
            ],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    y
}

pub fn concat_broadcast_backward(rt: &Runtime, dy: &GpuTensor, d: usize) -> (GpuTensor, GpuTensor) {
    let (b, s, w) = dims3(dy, "concat_broadcast_backward dy");
    assert!(d <= w, "concat_broadcast_backward: d {d} > width {w}");
    let h = w - d;
    let dtok = rt.alloc(&[b, s, d]);
    let dfeat = rt.alloc(&[b, h]);
    for (st, cnt) in rt.row_chunks(b, &[s * w * 4, s * d * 4, h * 4], 1) {
        let dys = Slice::rows(dy, s * w, st, cnt);
        let n = cnt * s * d;
        rt.dispatch(
            &CONCAT_DTOK,
            &params(n, s, d, h, 0.0),
            &[dys, dys, Slice::rows(&dtok, s * d, st, cnt)],
            rt.fold(n.div_ceil(WG as usize)),
        );
        let n = cnt * h;
        rt.dispatch(
            &CONCAT_DFEAT,
            &params(n, s, d, h, 0.0),
            &[dys, dys, Slice::rows(&dfeat, h, st, cnt)],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    (dtok, dfeat)
}

pub fn masked_token_mean(rt: &Runtime, x: &GpuTensor, mask: &GpuTensor) -> GpuTensor {
    let (b, s, c) = dims3(x, "masked_token_mean x");
    assert_eq!(
        mask.numel(),
        b * s,
        "masked_token_mean: mask must be [B, S]"
    );
    let y = rt.alloc(&[b, c]);
    for (st, cnt) in rt.row_chunks(b, &[s * c * 4, s * 4, c * 4], 1) {
        let n = cnt * c;
        rt.dispatch(
            &MASKED_MEAN,
            &params(n, s, c, 0, 0.0),
            &[
                Slice::rows(x, s * c, st, cnt),
                Slice::rows(mask, s, st, cnt),
                Slice::rows(&y, c, st, cnt),
            ],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    y
}

pub fn masked_token_mean_backward(rt: &Runtime, dy: &GpuTensor, mask: &GpuTensor) -> GpuTensor {
    assert_eq!(
        dy.shape.len(),
        2,
        "masked_token_mean_backward: dy must be [B, c]"
    );
    assert_eq!(
        mask.shape.len(),
        2,
        "masked_token_mean_backward: mask must be [B, S]"
    );
    let (b, c) = (dy.shape[0], dy.shape[1]);
    let s = mask.shape[1];
    assert_eq!(mask.shape[0], b, "masked_token_mean_backward: mask batch");
    let dx = rt.alloc(&[b, s, c]);
    for (st, cnt) in rt.row_chunks(b, &[c * 4, s * 4, s * c * 4], 1) {
        let n = cnt * s * c;
        rt.dispatch(
            &MASKED_MEAN_BACKWARD,
            &params(n, s, c, 0, 0.0),
            &[
                Slice::rows(dy, c, st, cnt),
                Slice::rows(mask, s, st, cnt),
                Slice::rows(&dx, s * c, st, cnt),
            ],
            rt.fold(n.div_ceil(WG as usize)),
        );
    }
    dx
}
