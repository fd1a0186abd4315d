//! The GPU tensor handle: a shape over a pooled device buffer.

use super::backend::TensorLike;
use super::pool::PooledBuffer;
use std::rc::Rc;

pub struct GpuTensor {
    pub(crate) buf: Rc<PooledBuffer>,
    pub(crate) shape: Vec<usize>,
}

impl GpuTensor {
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buf.buffer()
    }
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    /// Bytes the data occupies (the buffer may be larger).
    pub fn bytes(&self) -> u64 {
        self.numel() as u64 * 4
    }
}

impl TensorLike for GpuTensor {
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn numel(&self) -> usize {
        GpuTensor::numel(self)
    }
}

impl std::fmt::Debug for GpuTensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuTensor{:?}", self.shape)
    }
}
