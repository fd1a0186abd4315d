//! Shared by the kernel tests: the adapter they run on, random inputs, and
//! the error measure.
#![allow(dead_code)]

use morphadapt::device::select::{adapters, SOFTWARE_ADAPTER_PACKAGE};
use morphadapt::kernels::GpuBackend;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The software adapter (device type Cpu), or the first adapter when
/// MORPHADAPT_TEST_ADAPTER=gpu. No adapter is a failure, never a skip.
pub fn gpu() -> GpuBackend {
    let list = adapters();
    let want_gpu = std::env::var("MORPHADAPT_TEST_ADAPTER").is_ok_and(|v| v == "gpu");
    let chosen = if want_gpu {
        list.into_iter().next()
    } else {
        list.into_iter()
            .find(|a| a.get_info().device_type == wgpu::DeviceType::Cpu)
    };
    let adapter = chosen.unwrap_or_else(|| {
        panic!(
            "no {} adapter for the kernel tests: install Mesa's Vulkan software driver \
             (Debian/Ubuntu: apt-get install {SOFTWARE_ADAPTER_PACKAGE}), or set \
             MORPHADAPT_TEST_ADAPTER=gpu on a machine with a GPU",
            if want_gpu {
                "GPU"
            } else {
                "software (lavapipe)"
            }
        )
    });
    GpuBackend::new(adapter).expect("creating the wgpu device")
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Uniform in [-1, 1).
pub fn rand_vec(r: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| r.gen_range(-1.0f32..1.0)).collect()
}

/// A `[b, s]` padding mask (1 = padding) whose first `real[b]` tokens are real.
pub fn pad_mask(b: usize, s: usize, real: impl Fn(usize) -> usize) -> Vec<f32> {
    let mut m = vec![0.0; b * s];
    for bi in 0..b {
        for si in real(bi).min(s)..s {
            m[bi * s + si] = 1.0;
        }
    }
    m
}

/// Relative error: max |got − want| / max(max |want|, 1e-6).
pub fn rel_err(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len(), "length differs");
    let mut diff = 0f32;
    let mut scale = 0f32;
    for (&g, &w) in got.iter().zip(want) {
        if g.is_nan() != w.is_nan() {
            return f32::INFINITY;
        }
        diff = diff.max((g - w).abs());
        scale = scale.max(w.abs());
    }
    diff / scale.max(1e-6)
}

pub const FWD_TOL: f32 = 1e-4;
pub const BWD_TOL: f32 = 1e-3;

#[track_caller]
pub fn check(what: &str, got: &[f32], want: &[f32], tol: f32) {
    let e = rel_err(got, want);
    assert!(e <= tol, "{what}: relative error {e:.3e} > {tol:.0e}");
}
