//! Devices: the backend trait the model runs on, adapter selection, and the
//! wgpu runtime (tensor handles over device buffers, buffer pool, pipeline
//! cache) that the WGSL kernel launchers in `kernels` use.

pub mod backend;
pub mod pool;
pub mod runtime;
pub mod select;
pub mod tensor;

pub use backend::{Backend, TensorLike};
pub use select::{DeviceArg, Resolved};
