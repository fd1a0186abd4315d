//! The CPU reference backend: pure Rust, multi-threaded, the oracle of every
//! kernel test and the `cpu` device.
//!
//! One file per kernel family, each an explicit forward and an explicit
//! backward over slices, generic over `Float` (f32 for the device, f64 for
//! the finite-difference tests). `backend` puts the f32 instantiation behind
//! `device::Backend`.

pub mod adam;
pub mod attention;
pub mod backend;
pub mod buffers;
pub mod elementwise;
pub mod embed;
pub mod float;
pub mod gemm;
pub mod layernorm;
pub mod linear;
pub mod lora;
pub mod mlp;
pub mod ppo_head;
pub mod prefix;
pub mod reduce;
#[cfg(target_arch = "x86_64")]
pub mod skinny;

pub use backend::{CpuBackend, CpuTensor};
pub use float::Float;
