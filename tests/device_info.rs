//! `morphadapt info --json`: the adapters with the limits and features that
//! matter here, and the matmul shader each one's products take.

use std::process::Command;

#[test]
fn info_lists_the_software_adapter_and_its_kernels() {
    let out = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["info", "--json"])
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .env_remove("MORPHADAPT_KERNELS")
        .output()
        .expect("running morphadapt info");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("info --json is JSON");
    let adapters = v["adapters"].as_array().expect("adapters list");
    let sw = adapters
        .iter()
        .find(|a| a["type"] == "software")
        .unwrap_or_else(|| {
            panic!("no software adapter in {adapters:?} (install mesa-vulkan-drivers)")
        });
    for key in [
        "name",
        "backend",
        "max_storage_buffers_per_shader_stage",
        "max_buffer_size",
        "max_storage_buffer_binding_size",
        "max_compute_workgroup_storage_size",
        "subgroup_min_size",
        "subgroup_max_size",
        "timestamp_query",
        "shader_f16",
    ] {
        assert!(!sw[key].is_null(), "info: {key} missing from {sw}");
    }
    let eight = sw["subgroup_min_size"] == 8 && sw["subgroup_max_size"] == 8;
    let want = if eight {
        "matmul_subgroup.wgsl"
    } else {
        "matmul_vec4.wgsl"
    };
    assert_eq!(sw["matmul_kernels"], want, "{sw}");
    assert_eq!(v["cpu"]["backend"], "native", "{v}");
}
