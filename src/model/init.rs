//! PyTorch's default initialisers, drawn on the host from a seeded ChaCha
//! stream (same seed → same parameters on every device).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

pub type InitRng = ChaCha8Rng;

pub fn rng(seed: u64) -> InitRng {
    use rand::SeedableRng;
    ChaCha8Rng::seed_from_u64(seed)
}

/// `n` draws from U(−bound, bound).
pub fn uniform(rng: &mut InitRng, n: usize, bound: f32) -> Vec<f32> {
    (0..n)
        .map(|_| {
            if bound > 0.0 {
                rng.gen_range(-bound..bound)
            } else {
                0.0
            }
        })
        .collect()
}

/// `n` draws from N(0, 1) (`torch.randn`).
pub fn normal(rng: &mut InitRng, n: usize) -> Vec<f32> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}

/// nn.Linear's default: kaiming_uniform(a=√5) on `w [out, in]`, which is
/// U(±1/√in), and the bias U(±1/√in).
pub fn linear_default(rng: &mut InitRng, out: usize, inp: usize) -> (Vec<f32>, Vec<f32>) {
    let bound = 1.0 / (inp as f32).sqrt();
    let w = uniform(rng, out * inp, bound);
    let b = uniform(rng, out, bound);
    (w, b)
}

/// xavier_uniform on `w [out, in]`: U(±√(6 / (in + out))).
pub fn xavier_uniform(rng: &mut InitRng, out: usize, inp: usize) -> Vec<f32> {
    let bound = (6.0 / (inp + out) as f32).sqrt();
    uniform(rng, out * inp, bound)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_and_determinism() {
        let a = linear_default(&mut rng(3), 8, 16);
        let b = linear_default(&mut rng(3), 8, 16);
        assert_eq!(a, b);
        assert!(a.0.iter().all(|v| v.abs() <= 0.25));
        let x = xavier_uniform(&mut rng(1), 96, 32);
        let bound = (6.0f32 / 128.0).sqrt();
        assert!(x.iter().all(|v| v.abs() <= bound));
        assert!(x.iter().any(|v| v.abs() > 0.5 * bound));
        let n = normal(&mut rng(2), 4000);
        let mean: f32 = n.iter().sum::<f32>() / 4000.0;
        let var: f32 = n.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 4000.0;
        assert!(mean.abs() < 0.1 && (var - 1.0).abs() < 0.1, "{mean} {var}");
    }
}
