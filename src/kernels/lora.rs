//! LoRA linear `y = x·wᵀ + b + s·(x·A)·B` (w frozen: no dW), as matmul
//! launches: the low-rank term accumulates into the frozen product.

use super::matmul::{gemm, gemm_into, Gemm};
use crate::device::backend::LoraGrads;
use crate::device::runtime::Runtime;
use crate::device::tensor::GpuTensor;

fn dims(
    x: &GpuTensor,
    w: &GpuTensor,
    a: &GpuTensor,
    bm: &GpuTensor,
) -> (usize, usize, usize, usize) {
    assert_eq!(w.shape.len(), 2, "lora: w must be [out, in]");
    let (dout, din) = (w.shape[0], w.shape[1]);
    assert_eq!(*x.shape.last().expect("lora: x"), din, "lora: x width");
    assert!(
        a.shape.len() == 2 && a.shape[0] == din,
        "lora: A must be [in, r], got {:?}",
        a.shape
    );
    let r = a.shape[1];
    assert_eq!(bm.shape, vec![r, dout], "lora: B must be [r, out]");
    (x.numel() / din.max(1), din, dout, r)
}

#[allow(clippy::too_many_arguments)]
pub fn forward(
    rt: &Runtime,
    dummy: &GpuTensor,
    x: &GpuTensor,
    w: &GpuTensor,
    b: Option<&GpuTensor>,
    a: &GpuTensor,
    bm: &GpuTensor,
    s: f32,
) -> (GpuTensor, GpuTensor) {
    let (n, din, dout, r) = dims(x, w, a, bm);
    let xa = gemm(
        rt,
        dummy,
        &Gemm::new(x, false, a, false, n, r, din),
        &[n, r],
    );
    let mut shape = x.shape.clone();
    *shape.last_mut().expect("shape") = dout;
    let mut g = Gemm::new(x, false, w, true, n, dout, din);
    g.bias = b;
    let y = gemm(rt, dummy, &g, &shape);
    let mut up = Gemm::new(&xa, false, bm, false, n, dout, r);
    up.alpha = s;
    up.accumulate = true;
    gemm_into(rt, dummy, &up, &y);
    (y, xa)
}

#[allow(clippy::too_many_arguments)]
pub fn backward(
    rt: &Runtime,
    dummy: &GpuTensor,
    x: &GpuTensor,
    w: &GpuTensor,
    a: &GpuTensor,
    bm: &GpuTensor,
    xa: &GpuTensor,
    dy: &GpuTensor,
    s: f32,
    want_dx: bool,
) -> LoraGrads<GpuTensor> {
    let (n, din, dout, r) = dims(x, w, a, bm);
    assert_eq!(dy.numel(), n * dout, "lora_backward: dy shape");
    assert_eq!(xa.numel(), n * r, "lora_backward: xa shape");
    // t = dy·Bᵀ [n, r]
    let t = gemm(
        rt,
        dummy,
        &Gemm::new(dy, false, bm, true, n, r, dout),
        &[n, r],
    );
    let mut ga = Gemm::new(x, true, &t, false, din, r, n);
    ga.alpha = s;
    let da = gemm(rt, dummy, &ga, &[din, r]);
    let mut gb = Gemm::new(xa, true, dy, false, r, dout, n);
    gb.alpha = s;
    let dbm = gemm(rt, dummy, &gb, &[r, dout]);
    let dx = want_dx.then(|| {
        let dx = gemm(
            rt,
            dummy,
            &Gemm::new(dy, false, w, false, n, din, dout),
            &x.shape,
        );
        let mut low = Gemm::new(&t, false, a, true, n, din, r);
        low.alpha = s;
        low.accumulate = true;
        gemm_into(rt, dummy, &low, &dx);
        dx
    });
    LoraGrads { dx, da, dbm }
}
