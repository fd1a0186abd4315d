//! WGSL kernels under wgpu: one launcher per `shaders/*.wgsl`, and the GPU
//! backend that strings them together.

pub mod bench;
