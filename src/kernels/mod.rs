//! WGSL kernels under wgpu: one launcher per `shaders/*.wgsl`, and the GPU
//! backend that strings them together.

pub mod adam;
pub mod attention;
pub mod bench;
pub mod elementwise;
pub mod embed;
pub mod gpu_backend;
pub mod layernorm;
pub mod linear;
pub mod lora;
pub mod matmul;
pub mod ppo_head;
pub mod prefix;
pub mod reduce;

pub use gpu_backend::GpuBackend;
