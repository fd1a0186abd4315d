//! Global gradient norm and Adam with bias correction, after PyTorch:
//! clip_grad_norm_ scales every gradient by min(1, max_norm / (norm + 1e-6)),
//! then `p −= lr/(1−β1ᵗ) · m / (sqrt(v)/sqrt(1−β2ᵗ) + eps)`.
use super::float::Float;
use super::reduce::sum_squares;
use rayon::prelude::*;

/// L2 norm over all the gradients: per-tensor chunked sums of squares in f64,
/// added in tensor order.
pub fn grad_norm<F: Float>(grads: &[&[F]]) -> f64 {
    grads.iter().map(|g| sum_squares(g)).sum::<f64>().sqrt()
}

/// PyTorch's clip coefficient for a pre-clip norm (1 when not clipping).
pub fn clip_coef(norm: f64, max_norm: f64) -> f64 {
    if max_norm > 0.0 {
        (max_norm / (norm + 1e-6)).min(1.0)
    } else {
        1.0
    }
}

/// Hyper-parameters in the kernel's float type.
#[derive(Clone, Copy, Debug)]
pub struct AdamF<F> {
    pub lr: F,
    pub beta1: F,
    pub beta2: F,
    pub eps: F,
}

/// One Adam update of one tensor, the gradient multiplied by `coef` first.
pub fn adam_update<F: Float>(
    param: &mut [F],
    grad: &[F],
    m: &mut [F],
    v: &mut [F],
    coef: F,
    step: u32,
    h: &AdamF<F>,
) {
    assert!(step >= 1, "adam: step counts from 1");
    let n = param.len();
    assert!(
        grad.len() == n && m.len() == n && v.len() == n,
        "adam: param, grad, m, v lengths differ"
    );
    let t = step as i32;
    let bc1 = 1.0 - h.beta1.to_f64().powi(t);
    let bc2_sqrt = (1.0 - h.beta2.to_f64().powi(t)).sqrt();
    let step_size = F::from_f64(h.lr.to_f64() / bc1);
    let bc2_sqrt = F::from_f64(bc2_sqrt);
    let (b1, b2) = (h.beta1, h.beta2);
    let (ob1, ob2) = (F::ONE - b1, F::ONE - b2);
    const CHUNK: usize = 1 << 13;
    param
        .par_chunks_mut(CHUNK)
        .zip(grad.par_chunks(CHUNK))
        .zip(m.par_chunks_mut(CHUNK).zip(v.par_chunks_mut(CHUNK)))
        .for_each(|((p, g), (m, v))| {
            for i in 0..p.len() {
                let gi = g[i] * coef;
                m[i] = b1 * m[i] + ob1 * gi;
                v[i] = b2 * v[i] + ob2 * gi * gi;
                let denom = v[i].sqrt() / bc2_sqrt + h.eps;
                p[i] -= step_size * m[i] / denom;
            }
        });
}
