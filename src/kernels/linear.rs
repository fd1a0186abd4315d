//! Linear layers (reported as `matmul`): forward, backward, and the MLP,
//! composed from matmul, reduce and elementwise launches.

use super::elementwise;
use super::matmul::{gemm, Gemm};
use super::reduce;
use crate::device::backend::LinearGrads;
use crate::device::runtime::Runtime;
use crate::device::tensor::GpuTensor;

fn rows_in(x: &GpuTensor, w: &GpuTensor, what: &str) -> (usize, usize, usize) {
    assert_eq!(w.shape.len(), 2, "{what}: w must be [out, in]");
    let (dout, din) = (w.shape[0], w.shape[1]);
    let last = *x.shape.last().unwrap_or_else(|| panic!("{what}: scalar x"));
    assert_eq!(
        last, din,
        "{what}: w {:?} does not take x {:?}",
        w.shape, x.shape
    );
    (x.numel() / din.max(1), din, dout)
}

fn with_last(shape: &[usize], last: usize) -> Vec<usize> {
    let mut s = shape.to_vec();
    *s.last_mut().expect("shape") = last;
    s
}

pub fn forward(
    rt: &Runtime,
    dummy: &GpuTensor,
    x: &GpuTensor,
    w: &GpuTensor,
    b: Option<&GpuTensor>,
    relu: bool,
) -> GpuTensor {
    let (n, din, dout) = rows_in(x, w, "linear");
    if let Some(b) = b {
        assert_eq!(b.numel(), dout, "linear: bias must be [out]");
    }
    let mut g = Gemm::new(x, false, w, true, n, dout, din);
    g.bias = b;
    g.relu = relu;
    gemm(rt, dummy, &g, &with_last(&x.shape, dout))
}

#[allow(clippy::too_many_arguments)]
pub fn backward(
    rt: &Runtime,
    dummy: &GpuTensor,
    x: &GpuTensor,
    w: &GpuTensor,
    y: Option<&GpuTensor>,
    dy: &GpuTensor,
    relu: bool,
    has_bias: bool,
    want_dx: bool,
    want_dw: bool,
) -> LinearGrads<GpuTensor> {
    let (n, din, dout) = rows_in(x, w, "linear_backward");
    assert_eq!(dy.numel(), n * dout, "linear_backward: dy shape");
    let masked;
    let g = if relu {
        let y = y.expect("linear_backward: relu needs the forward output y");
        masked = elementwise::relu_backward(rt, dy, y);
        &masked
    } else {
        dy
    };
    let dx = want_dx.then(|| {
        gemm(
            rt,
            dummy,
            &Gemm::new(g, false, w, false, n, din, dout),
            &x.shape,
        )
    });
    let dw = want_dw.then(|| {
        gemm(
            rt,
            dummy,
            &Gemm::new(g, true, x, false, dout, din, n),
            &[dout, din],
        )
    });
    let db = (want_dw && has_bias).then(|| reduce::colsum(rt, g, n, dout, dout, 0, 1.0));
    LinearGrads { dx, dw, db }
}
