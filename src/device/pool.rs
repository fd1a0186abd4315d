//! Buffer pool: device buffers are recycled by exact (rounded) size, so the
//! steady state of a training step, which asks for the same sizes every
//! step, allocates nothing.
//!
//! Reuse is safe without waiting for the device: every command goes through
//! one queue in order, so a buffer handed out again is only written by
//! commands recorded after the last reader of its previous life.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;

/// Sizes are rounded up to this many bytes (also keeps binding offsets and
/// copy sizes aligned).
const GRANULE: u64 = 256;
/// Free bytes kept for reuse; beyond this, released buffers are dropped.
const MAX_FREE_BYTES: u64 = 3 << 30;

pub struct PoolInner {
    free: HashMap<u64, Vec<wgpu::Buffer>>,
    free_bytes: u64,
    /// Buffers created so far (tests check the steady state allocates none).
    pub allocations: u64,
}

pub type Pool = Rc<RefCell<PoolInner>>;

pub fn new_pool() -> Pool {
    Rc::new(RefCell::new(PoolInner {
        free: HashMap::new(),
        free_bytes: 0,
        allocations: 0,
    }))
}

/// A buffer on loan from the pool; it returns there when dropped.
pub struct PooledBuffer {
    buf: Option<wgpu::Buffer>,
    /// The rounded size of the buffer in bytes.
    pub size: u64,
    pool: Pool,
}

impl PooledBuffer {
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buf.as_ref().expect("pooled buffer present until drop")
    }
}

impl Drop for PooledBuffer {
    fn drop(&mut self) {
        if let Some(b) = self.buf.take() {
            let mut p = self.pool.borrow_mut();
            if p.free_bytes + self.size <= MAX_FREE_BYTES {
                p.free_bytes += self.size;
                p.free.entry(self.size).or_default().push(b);
            }
        }
    }
}

pub fn rounded(bytes: u64) -> u64 {
    bytes.max(4).div_ceil(GRANULE) * GRANULE
}

/// A storage buffer of at least `bytes` (usable as copy source and target).
pub fn take(pool: &Pool, device: &wgpu::Device, bytes: u64) -> PooledBuffer {
    let size = rounded(bytes);
    let reused = {
        let mut p = pool.borrow_mut();
        let b = p.free.get_mut(&size).and_then(|v| v.pop());
        if b.is_some() {
            p.free_bytes -= size;
        }
        b
    };
    let buf = reused.unwrap_or_else(|| {
        pool.borrow_mut().allocations += 1;
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("morphadapt tensor"),
            size,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    });
    PooledBuffer {
        buf: Some(buf),
        size,
        pool: pool.clone(),
    }
}
