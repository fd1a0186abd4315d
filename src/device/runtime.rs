//! The wgpu runtime the WGSL launchers use: one device and queue, a pipeline
//! cache (every kernel compiled once), a buffer pool, and one command encoder
//! that collects many dispatches per submit. Only `download` (and the
//! benchmark's timestamp readback) waits for the device.
//!
//! Uniform parameters of the dispatches of one submit live in a host arena
//! that is written to one uniform buffer right before the submit, so no
//! buffer is created per dispatch.

use super::pool::{self, Pool};
use super::tensor::GpuTensor;
use anyhow::{Context, Result};
use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::rc::Rc;

/// Bytes of one dispatch's uniform parameters (also the uniform offset alignment).
const PARAM_SLOT: usize = 256;
/// Dispatches recorded before the encoder is submitted.
const MAX_DISPATCHES_PER_SUBMIT: usize = 512;
/// Invocations per workgroup of the 1-D kernels (elementwise, rows).
pub const WG: u32 = 256;

/// How a kernel binds one storage buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
}

/// One WGSL entry point: binding 0 is its uniform parameters, bindings
/// 1..=n its storage buffers in `bindings` order.
pub struct Kernel {
    pub name: &'static str,
    pub src: &'static str,
    pub entry: &'static str,
    pub bindings: &'static [Access],
}

/// A byte range of a buffer bound to one storage binding.
#[derive(Clone, Copy)]
pub struct Slice<'a> {
    pub buf: &'a wgpu::Buffer,
    pub offset: u64,
    pub size: u64,
}

impl<'a> Slice<'a> {
    pub fn whole(t: &'a GpuTensor) -> Self {
        Slice {
            buf: t.buffer(),
            offset: 0,
            size: t.bytes().max(4),
        }
    }
    /// Rows `start..start + count` of a row-major tensor with `row_elems` per row.
    pub fn rows(t: &'a GpuTensor, row_elems: usize, start: usize, count: usize) -> Self {
        Slice {
            buf: t.buffer(),
            offset: (start * row_elems * 4) as u64,
            size: ((count * row_elems * 4) as u64).max(4),
        }
    }
}

struct Pipeline {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
}

struct Timer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f64,
}

pub struct Runtime {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter_info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pool: Pool,
    pipelines: RefCell<HashMap<(&'static str, &'static str), Rc<Pipeline>>>,
    modules: RefCell<HashMap<&'static str, Rc<wgpu::ShaderModule>>>,
    encoder: RefCell<Option<wgpu::CommandEncoder>>,
    params: RefCell<Vec<u8>>,
    param_buf: wgpu::Buffer,
    dispatches: Cell<usize>,
    staging: RefCell<HashMap<u64, Vec<wgpu::Buffer>>>,
    timer: Option<Timer>,
    /// Submits so far (tests and benchmarks look at batching).
    pub submits: Cell<u64>,
    /// Binding size the chunking plans for: the adapter's limit, or less
    /// when a test wants the chunked paths exercised on small tensors.
    binding_cap: Cell<u64>,
    /// Kernels tuned for adapters that run invocations as CPU SIMD lanes
    /// (lavapipe): barrier-free vec4 register-tile matmul, one row per
    /// invocation layer norm; else workgroup-shared tiles and row trees.
    cpu_style: Cell<bool>,
    /// Subgroups of exactly 8 invocations, so the CPU-style matmul can share
    /// rows of A between lanes with broadcasts (matmul_subgroup.wgsl).
    subgroup8: bool,
    subgroup_kernels: Cell<bool>,
    gpu_tile128: Cell<bool>,
}

/// The kernel family an adapter gets by default (tests switch families on
/// one adapter through `set_cpu_style` / `set_subgroup_kernels`).
#[derive(Clone, Copy, Debug)]
pub struct KernelFamily {
    /// Kernels for adapters that run invocations as CPU SIMD lanes
    /// (lavapipe); MORPHADAPT_KERNELS=cpu|gpu overrides the device type.
    pub cpu_style: bool,
    /// Subgroups of exactly 8 invocations (matmul_subgroup.wgsl's lanes).
    pub subgroup8: bool,
    /// GPU-style products in 128x128 tiles (matmul_tile128.wgsl) instead of
    /// 64x64 (matmul.wgsl): MORPHADAPT_GPU_MATMUL=tile128, until a GPU
    /// benchmark says which should be the default.
    pub gpu_tile128: bool,
}

impl KernelFamily {
    pub fn for_adapter(adapter: &wgpu::Adapter) -> Self {
        let info = adapter.get_info();
        let cpu_style = match std::env::var("MORPHADAPT_KERNELS").as_deref() {
            Ok("gpu") => false,
            Ok("cpu") => true,
            _ => info.device_type == wgpu::DeviceType::Cpu,
        };
        let subgroup8 = adapter.features().contains(wgpu::Features::SUBGROUP)
            && info.subgroup_min_size == 8
            && info.subgroup_max_size == 8;
        let gpu_tile128 = std::env::var("MORPHADAPT_GPU_MATMUL").is_ok_and(|v| v == "tile128");
        KernelFamily {
            cpu_style,
            subgroup8,
            gpu_tile128,
        }
    }

    /// The shader the wide matrix products take (`morphadapt info` shows it).
    pub fn matmul_shader(&self) -> &'static str {
        match (self.cpu_style, self.subgroup8) {
            (false, _) if self.gpu_tile128 => "matmul_tile128.wgsl",
            (false, _) => "matmul.wgsl",
            (true, true) => "matmul_subgroup.wgsl",
            (true, false) => "matmul_vec4.wgsl",
        }
    }
}

impl Runtime {
    pub fn new(adapter: wgpu::Adapter) -> Result<Self> {
        let al = adapter.limits();
        // Default limits (8 storage buffers per stage, 65535 workgroups per
        // dimension), except the buffer sizes, which large batches need.
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: al.max_storage_buffer_binding_size,
            max_buffer_size: al.max_buffer_size,
            ..wgpu::Limits::default()
        };
        let want =
            wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let timing = adapter.features().contains(want);
        let family = KernelFamily::for_adapter(&adapter);
        let mut features = wgpu::Features::empty();
        if timing {
            features |= want;
        }
        if family.subgroup8 {
            features |= wgpu::Features::SUBGROUP;
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("morphadapt"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::default(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .with_context(|| {
            format!(
                "requesting a device from adapter {}",
                adapter.get_info().name
            )
        })?;
        let max_binding = limits.max_storage_buffer_binding_size;
        let param_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kernel params"),
            size: (PARAM_SLOT * MAX_DISPATCHES_PER_SUBMIT) as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let timer = timing.then(|| Timer {
            set: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("bench timer"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            }),
            resolve: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timer resolve"),
                size: 16,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            read: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timer read"),
                size: 16,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            period_ns: queue.get_timestamp_period() as f64,
        });
        Ok(Runtime {
            adapter_info: adapter.get_info(),
            device,
            queue,
            limits,
            pool: pool::new_pool(),
            pipelines: RefCell::new(HashMap::new()),
            modules: RefCell::new(HashMap::new()),
            encoder: RefCell::new(None),
            params: RefCell::new(Vec::with_capacity(PARAM_SLOT * MAX_DISPATCHES_PER_SUBMIT)),
            param_buf,
            dispatches: Cell::new(0),
            staging: RefCell::new(HashMap::new()),
            timer,
            submits: Cell::new(0),
            binding_cap: Cell::new(max_binding),
            cpu_style: Cell::new(family.cpu_style),
            subgroup8: family.subgroup8,
            subgroup_kernels: Cell::new(family.subgroup8),
            gpu_tile128: Cell::new(family.gpu_tile128),
        })
    }

    /// Device buffers created so far.
    pub fn allocations(&self) -> u64 {
        self.pool.borrow().allocations
    }

    // ---- memory ----

    /// A tensor with undefined contents (every kernel writes all its outputs).
    pub fn alloc(&self, shape: &[usize]) -> GpuTensor {
        let bytes = shape.iter().product::<usize>() as u64 * 4;
        assert!(
            bytes <= self.limits.max_buffer_size,
            "tensor {shape:?} needs {bytes} bytes, more than the adapter's max buffer size {}",
            self.limits.max_buffer_size
        );
        GpuTensor {
            buf: Rc::new(pool::take(&self.pool, &self.device, bytes)),
            shape: shape.to_vec(),
        }
    }

    pub fn zeros(&self, shape: &[usize]) -> GpuTensor {
        let t = self.alloc(shape);
        self.with_encoder(|e| e.clear_buffer(t.buffer(), 0, None));
        t
    }

    /// Sets every byte of `t` to zero (recorded in order).
    pub fn clear(&self, t: &GpuTensor) {
        self.with_encoder(|e| e.clear_buffer(t.buffer(), 0, None));
    }

    pub fn upload(&self, data: &[f32], shape: &[usize]) -> GpuTensor {
        assert_eq!(
            data.len(),
            shape.iter().product::<usize>(),
            "upload: {} values for shape {shape:?}",
            data.len()
        );
        let t = self.alloc(shape);
        if !data.is_empty() {
            // A queue write lands before the next submit: submit what is
            // recorded first, since it may still read this recycled buffer.
            self.flush();
            self.queue
                .write_buffer(t.buffer(), 0, bytemuck::cast_slice(data));
        }
        t
    }

    /// A copy of `src` with a new shape (same numel).
    pub fn copy(&self, src: &GpuTensor, shape: &[usize]) -> GpuTensor {
        let t = self.alloc(shape);
        assert_eq!(t.numel(), src.numel(), "copy: numel differs");
        if src.bytes() > 0 {
            self.with_encoder(|e| {
                e.copy_buffer_to_buffer(src.buffer(), 0, t.buffer(), 0, src.bytes())
            });
        }
        t
    }

    /// Copies `count` elements of `src` from element `src_at` into `dst` at `dst_at`.
    pub fn copy_region(
        &self,
        src: &GpuTensor,
        src_at: usize,
        dst: &GpuTensor,
        dst_at: usize,
        count: usize,
    ) {
        assert!(
            src_at + count <= src.numel() && dst_at + count <= dst.numel(),
            "copy_region out of range"
        );
        if count > 0 {
            self.with_encoder(|e| {
                e.copy_buffer_to_buffer(
                    src.buffer(),
                    (src_at * 4) as u64,
                    dst.buffer(),
                    (dst_at * 4) as u64,
                    (count * 4) as u64,
                )
            });
        }
    }

    pub fn download(&self, t: &GpuTensor) -> Vec<f32> {
        let bytes = t.bytes();
        if bytes == 0 {
            return Vec::new();
        }
        let size = pool::rounded(bytes);
        let staging = self
            .staging
            .borrow_mut()
            .get_mut(&size)
            .and_then(|v| v.pop())
            .unwrap_or_else(|| {
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("download staging"),
                    size,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            });
        self.with_encoder(|e| e.copy_buffer_to_buffer(t.buffer(), 0, &staging, 0, bytes));
        self.flush();
        let out = self.read_mapped(&staging, bytes);
        self.staging
            .borrow_mut()
            .entry(size)
            .or_default()
            .push(staging);
        out
    }

    fn read_mapped(&self, buf: &wgpu::Buffer, bytes: u64) -> Vec<f32> {
        let slice = buf.slice(0..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("device lost while waiting for a download");
        rx.recv()
            .expect("map callback ran")
            .expect("mapping a download buffer");
        let out = {
            let view = slice
                .get_mapped_range()
                .expect("mapped range of a download");
            bytemuck::cast_slice::<u8, f32>(&view).to_vec()
        };
        buf.unmap();
        out
    }

    /// Submits everything recorded and waits for the device.
    pub fn sync(&self) {
        self.flush();
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("device lost while waiting");
    }

    // ---- recording ----

    fn with_encoder<R>(&self, f: impl FnOnce(&mut wgpu::CommandEncoder) -> R) -> R {
        let mut slot = self.encoder.borrow_mut();
        let enc = slot.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
        });
        f(enc)
    }

    /// Submits the recorded commands (no wait).
    pub fn flush(&self) {
        let enc = self.encoder.borrow_mut().take();
        if let Some(enc) = enc {
            let params = std::mem::take(&mut *self.params.borrow_mut());
            if !params.is_empty() {
                self.queue.write_buffer(&self.param_buf, 0, &params);
            }
            self.queue.submit([enc.finish()]);
            self.submits.set(self.submits.get() + 1);
            let mut p = params;
            p.clear();
            *self.params.borrow_mut() = p;
            self.dispatches.set(0);
        }
    }

    fn pipeline(&self, k: &Kernel) -> Rc<Pipeline> {
        if let Some(p) = self.pipelines.borrow().get(&(k.name, k.entry)) {
            return p.clone();
        }
        let module = {
            let mut mods = self.modules.borrow_mut();
            mods.entry(k.name)
                .or_insert_with(|| {
                    Rc::new(
                        self.device
                            .create_shader_module(wgpu::ShaderModuleDescriptor {
                                label: Some(k.name),
                                source: wgpu::ShaderSource::Wgsl(k.src.into()),
                            }),
                    )
                })
                .clone()
        };
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        for (i, a) in k.bindings.iter().enumerate() {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: i as u32 + 1,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage {
                        read_only: *a == Access::Read,
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let layout = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(k.entry),
                entries: &entries,
            });
        let pl = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(k.entry),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(k.entry),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(k.entry),
                compilation_options: Default::default(),
                cache: None,
            });
        let p = Rc::new(Pipeline { pipeline, layout });
        self.pipelines
            .borrow_mut()
            .insert((k.name, k.entry), p.clone());
        p
    }

    /// Records one dispatch. `params` are the uniform's 4-byte words
    /// (u32, or f32 through `to_bits`).
    pub fn dispatch(&self, k: &Kernel, params: &[u32], args: &[Slice<'_>], groups: [u32; 3]) {
        assert_eq!(
            args.len(),
            k.bindings.len(),
            "{}::{}: {} buffers for {} bindings",
            k.name,
            k.entry,
            args.len(),
            k.bindings.len()
        );
        assert!(params.len() * 4 <= PARAM_SLOT, "too many params");
        if groups.iter().any(|&g| g == 0) {
            return;
        }
        if self.dispatches.get() >= MAX_DISPATCHES_PER_SUBMIT {
            self.flush();
        }
        let pipe = self.pipeline(k);
        let offset = {
            let mut p = self.params.borrow_mut();
            let off = p.len();
            p.extend_from_slice(bytemuck::cast_slice(params));
            p.resize(off + PARAM_SLOT, 0);
            off as u64
        };
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &self.param_buf,
                offset,
                size: wgpu::BufferSize::new(PARAM_SLOT as u64),
            }),
        }];
        for (i, s) in args.iter().enumerate() {
            debug_assert!(s.size <= self.limits.max_storage_buffer_binding_size);
            entries.push(wgpu::BindGroupEntry {
                binding: i as u32 + 1,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: s.buf,
                    offset: s.offset,
                    size: wgpu::BufferSize::new(s.size),
                }),
            });
        }
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipe.layout,
            entries: &entries,
        });
        self.with_encoder(|e| {
            let mut pass = e.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipe.pipeline);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        });
        self.dispatches.set(self.dispatches.get() + 1);
    }

    // ---- launch geometry ----

    /// A grid of `n` workgroups, folded into y past 65535 per dimension.
    /// Kernels recover the linear id as `wid.x + wid.y * nwg.x`.
    pub fn fold(&self, n: usize) -> [u32; 3] {
        let max = self.limits.max_compute_workgroups_per_dimension as usize;
        if n <= max {
            [n as u32, 1, 1]
        } else {
            let y = n.div_ceil(max);
            [n.div_ceil(y) as u32, y as u32, 1]
        }
    }

    /// Splits `rows` into chunks whose bindings fit the adapter's max binding
    /// size. `row_bytes` lists the bytes per row of every row-chunked binding;
    /// `quantum` is a row count every chunk start must be a multiple of (on
    /// top of the offset alignment). One chunk when everything fits.
    pub fn row_chunks(
        &self,
        rows: usize,
        row_bytes: &[usize],
        quantum: usize,
    ) -> Vec<(usize, usize)> {
        let max_bind = self.binding_cap.get() as usize;
        let widest = row_bytes.iter().copied().max().unwrap_or(4).max(4);
        if rows * widest <= max_bind {
            return vec![(0, rows)];
        }
        let align = self.limits.min_storage_buffer_offset_alignment as usize;
        let mut q = quantum.max(1);
        for &rb in row_bytes {
            let need = align / gcd(align, rb.max(1));
            q = lcm(q, need);
        }
        let per = (max_bind / widest) / q * q;
        assert!(
            per > 0,
            "one row group of {widest} bytes x {q} exceeds the max binding size"
        );
        (0..rows)
            .step_by(per)
            .map(|s| (s, per.min(rows - s)))
            .collect()
    }

    /// Plans chunks as if bindings could hold at most `bytes` (tests use this
    /// to run the chunked paths on small tensors).
    pub fn set_binding_cap(&self, bytes: u64) {
        self.binding_cap
            .set(bytes.clamp(1024, self.limits.max_storage_buffer_binding_size));
    }

    pub fn cpu_style(&self) -> bool {
        self.cpu_style.get()
    }

    /// Chooses the kernel family (tests run both on one adapter).
    pub fn set_cpu_style(&self, on: bool) {
        self.cpu_style.set(on);
    }

    /// Whether CPU-style matmuls use the subgroup-broadcast kernels (on by
    /// default where subgroups have exactly 8 invocations).
    pub fn subgroup_kernels(&self) -> bool {
        self.subgroup_kernels.get()
    }

    /// Turns the subgroup kernels off (tests run the vec4 family too) or
    /// back on; on is refused where the adapter lacks subgroups of 8.
    pub fn set_subgroup_kernels(&self, on: bool) {
        assert!(
            !on || self.subgroup8,
            "set_subgroup_kernels: the adapter has no subgroups of exactly 8"
        );
        self.subgroup_kernels.set(on);
    }

    /// Whether GPU-style matmuls take 128x128 tiles (matmul_tile128.wgsl).
    pub fn gpu_tile128(&self) -> bool {
        self.gpu_tile128.get()
    }

    /// Chooses the GPU-style matmul's tile (tests run both on one adapter).
    pub fn set_gpu_tile128(&self, on: bool) {
        self.gpu_tile128.set(on);
    }

    // ---- timing (benchmarks) ----

    pub fn has_timestamps(&self) -> bool {
        self.timer.is_some()
    }

    /// Writes the start timestamp into the command stream.
    pub fn timer_begin(&self) {
        if let Some(t) = &self.timer {
            self.with_encoder(|e| e.write_timestamp(&t.set, 0));
        }
    }

    /// Writes the end timestamp, waits, and returns the milliseconds between
    /// the two (None without timestamp queries).
    pub fn timer_end(&self) -> Option<f64> {
        let t = self.timer.as_ref()?;
        self.with_encoder(|e| {
            e.write_timestamp(&t.set, 1);
            e.resolve_query_set(&t.set, 0..2, &t.resolve, 0);
            e.copy_buffer_to_buffer(&t.resolve, 0, &t.read, 0, 16);
        });
        self.flush();
        let slice = t.read.slice(0..16);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("device lost while timing");
        rx.recv().ok()?.ok()?;
        let ticks: [u64; 2] = {
            let view = slice.get_mapped_range().ok()?;
            let v = bytemuck::cast_slice::<u8, u64>(&view);
            [v[0], v[1]]
        };
        t.read.unmap();
        Some(ticks[1].wrapping_sub(ticks[0]) as f64 * t.period_ns / 1e6)
    }
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

fn lcm(a: usize, b: usize) -> usize {
    a / gcd(a, b) * b
}
