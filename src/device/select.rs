//! `--device auto|gpu|software|cpu`: which adapter a command computes on, and
//! `morphadapt info`.

use anyhow::{bail, Result};
use serde::Serialize;

/// The package that provides the software adapter on Debian/Ubuntu.
pub const SOFTWARE_ADAPTER_PACKAGE: &str = "mesa-vulkan-drivers";

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum DeviceArg {
    /// The best hardware GPU, else cpu (said once on stderr). The software
    /// adapter runs only when asked for by name: on a machine without a
    /// GPU the cpu device is an order of magnitude faster.
    #[default]
    Auto,
    /// A hardware GPU adapter; an error when there is none.
    Gpu,
    /// The software adapter (Mesa lavapipe through Vulkan); an error when absent.
    Software,
    /// The native CPU reference backend.
    Cpu,
}

/// What `--device` resolved to.
pub enum Resolved {
    Cpu,
    Wgpu(wgpu::Adapter),
}

impl Resolved {
    pub fn describe(&self) -> DeviceInfo {
        match self {
            Resolved::Cpu => DeviceInfo::cpu(),
            Resolved::Wgpu(a) => DeviceInfo::of(a),
        }
    }
}

/// Which f32 GEMM the cpu device (`reference::gemm`) computes with on this
/// CPU: its AVX-512F kernels, or matrixmultiply's. The two sum in different
/// orders, so runs on CPUs of the two kinds differ in the last bits and then
/// diverge: results record it beside the device.
pub fn cpu_path() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "AVX-512F GEMM";
        }
    }
    "matrixmultiply GEMM"
}

/// What reports and `--json` outputs say about a device.
#[derive(Clone, Debug, Serialize)]
pub struct DeviceInfo {
    pub name: String,
    pub backend: String,
    #[serde(rename = "type")]
    pub kind: String,
}

impl DeviceInfo {
    pub fn cpu() -> Self {
        DeviceInfo {
            name: format!(
                "cpu ({} threads, {})",
                rayon::current_num_threads(),
                cpu_path()
            ),
            backend: "native".into(),
            kind: "cpu".into(),
        }
    }
    pub fn of(a: &wgpu::Adapter) -> Self {
        let i = a.get_info();
        DeviceInfo {
            name: i.name.clone(),
            backend: format!("{:?}", i.backend).to_lowercase(),
            kind: device_type_name(i.device_type).into(),
        }
    }
}

fn device_type_name(t: wgpu::DeviceType) -> &'static str {
    match t {
        wgpu::DeviceType::DiscreteGpu => "discrete_gpu",
        wgpu::DeviceType::IntegratedGpu => "integrated_gpu",
        wgpu::DeviceType::VirtualGpu => "virtual_gpu",
        wgpu::DeviceType::Cpu => "software",
        wgpu::DeviceType::Other => "other",
    }
}

fn is_software(a: &wgpu::Adapter) -> bool {
    a.get_info().device_type == wgpu::DeviceType::Cpu
}

/// Every compute-capable adapter wgpu sees (Vulkan, Metal, DX12; not GL,
/// whose compute support is too thin for these kernels).
pub fn adapters() -> Vec<wgpu::Adapter> {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        // lavapipe warns on every start without it; the value is never used for compute.
        // SAFETY: set before any thread of ours reads the environment.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir()) };
    }
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends = desc_backends();
    let instance = wgpu::Instance::new(desc);
    let mut list = pollster::block_on(instance.enumerate_adapters(desc_backends()));
    list.retain(|a| {
        a.get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
    });
    // Hardware first (discrete before integrated), software last.
    list.sort_by_key(|a| match a.get_info().device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    });
    list
}

/// `"llvmpipe (LLVM 15.0.7, 256 bits) [vulkan / software]"`, comma separated;
/// `"none"` when the list is empty.
pub fn describe_adapters(list: &[wgpu::Adapter]) -> String {
    if list.is_empty() {
        return "none".into();
    }
    list.iter()
        .map(|a| {
            let d = DeviceInfo::of(a);
            format!("{} [{} / {}]", d.name, d.backend, d.kind)
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The wgpu backends searched, as text (`WGPU_BACKEND` or the default set).
fn backends_name() -> String {
    match std::env::var("WGPU_BACKEND") {
        Ok(s) => format!("WGPU_BACKEND={s}"),
        Err(_) => "Vulkan/Metal/DX12".into(),
    }
}

fn desc_backends() -> wgpu::Backends {
    match std::env::var("WGPU_BACKEND") {
        Ok(s) => wgpu::Backends::from_comma_list(&s),
        Err(_) => wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12,
    }
}

/// Resolves `--device`. `auto` falls back to cpu, saying so once per process.
pub fn resolve(arg: DeviceArg) -> Result<Resolved> {
    if arg == DeviceArg::Cpu {
        return Ok(Resolved::Cpu);
    }
    let list = adapters();
    match arg {
        DeviceArg::Cpu => unreachable!(),
        DeviceArg::Gpu => {
            let found = describe_adapters(&list);
            match list.into_iter().find(|a| !is_software(a)) {
                Some(a) => Ok(Resolved::Wgpu(a)),
                None => bail!("--device gpu: no hardware GPU adapter found; adapters found: {found} (through {}); use --device software or --device cpu", backends_name()),
            }
        }
        DeviceArg::Software => match list.into_iter().find(is_software) {
            Some(a) => Ok(Resolved::Wgpu(a)),
            None => bail!("--device software: no software adapter found; install Mesa's Vulkan software driver (Debian/Ubuntu: apt-get install {SOFTWARE_ADAPTER_PACKAGE})"),
        },
        DeviceArg::Auto => match list.into_iter().find(|a| !is_software(a)) {
            Some(a) => Ok(Resolved::Wgpu(a)),
            None => {
                static SAID: std::sync::Once = std::sync::Once::new();
                SAID.call_once(|| {
                    eprintln!("no hardware GPU found: computing on the cpu device (--device software runs the WGSL kernels on Mesa's lavapipe)");
                });
                Ok(Resolved::Cpu)
            }
        },
    }
}

#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct AdapterReport {
    name: String,
    backend: String,
    #[serde(rename = "type")]
    kind: String,
    driver: String,
    max_storage_buffers_per_shader_stage: u32,
    max_buffer_size: u64,
    max_storage_buffer_binding_size: u64,
    max_compute_workgroup_storage_size: u32,
    max_compute_invocations_per_workgroup: u32,
    max_compute_workgroups_per_dimension: u32,
    subgroup_min_size: u32,
    subgroup_max_size: u32,
    timestamp_query: bool,
    shader_f16: bool,
    /// The matmul shader this adapter's products take (`KernelFamily`).
    matmul_kernels: &'static str,
}

fn report(a: &wgpu::Adapter) -> AdapterReport {
    let i = a.get_info();
    let l = a.limits();
    let f = a.features();
    AdapterReport {
        name: i.name.clone(),
        backend: format!("{:?}", i.backend).to_lowercase(),
        kind: device_type_name(i.device_type).into(),
        driver: format!("{} {}", i.driver, i.driver_info).trim().to_string(),
        max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
        max_buffer_size: l.max_buffer_size,
        max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
        max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
        max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
        max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        subgroup_min_size: i.subgroup_min_size,
        subgroup_max_size: i.subgroup_max_size,
        timestamp_query: f.contains(wgpu::Features::TIMESTAMP_QUERY),
        shader_f16: f.contains(wgpu::Features::SHADER_F16),
        matmul_kernels: crate::device::runtime::KernelFamily::for_adapter(a).matmul_shader(),
    }
}

pub fn run_info(args: &InfoArgs) -> Result<()> {
    let list: Vec<AdapterReport> = adapters().iter().map(report).collect();
    let cpu = DeviceInfo::cpu();
    if args.json {
        let v = serde_json::json!({ "adapters": list, "cpu": cpu });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    if list.is_empty() {
        println!("no GPU or software adapter (install {SOFTWARE_ADAPTER_PACKAGE} for the software adapter)");
    }
    for (k, a) in list.iter().enumerate() {
        println!(
            "adapter {k}: {} [{} / {}] {}",
            a.name, a.backend, a.kind, a.driver
        );
        println!(
            "  storage buffers per stage {}, max buffer {} MiB, max binding {} MiB",
            a.max_storage_buffers_per_shader_stage,
            a.max_buffer_size >> 20,
            a.max_storage_buffer_binding_size >> 20
        );
        println!(
            "  workgroup memory {} B, invocations/workgroup {}, workgroups/dim {}",
            a.max_compute_workgroup_storage_size,
            a.max_compute_invocations_per_workgroup,
            a.max_compute_workgroups_per_dimension
        );
        println!(
            "  subgroups {}..{}, timestamp queries {}, f16 {}, matmul kernels {}",
            a.subgroup_min_size,
            a.subgroup_max_size,
            a.timestamp_query,
            a.shader_f16,
            a.matmul_kernels
        );
    }
    println!("cpu: {} [{}]", cpu.name, cpu.backend);
    Ok(())
}
