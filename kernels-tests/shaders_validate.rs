//! naga parses and validates every WGSL file in shaders/ (the directory is
//! listed, so a new file is covered without touching this test).

use std::path::Path;

#[test]
fn every_shader_parses_and_validates() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("reading {}: {e}", dir.display()))
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "wgsl"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 8,
        "expected the kernel families in {}, found {files:?}",
        dir.display()
    );
    let mut failures = Vec::new();
    for f in &files {
        let src = std::fs::read_to_string(f).expect("read shader");
        let module = match naga::front::wgsl::parse_str(&src) {
            Ok(m) => m,
            Err(e) => {
                failures.push(format!(
                    "{}: parse: {}",
                    f.display(),
                    e.emit_to_string(&src)
                ));
                continue;
            }
        };
        // Subgroup operations are a device feature the launchers check
        // before they pick such a shader; every other file must validate
        // without it.
        let caps = if src.contains("subgroupBroadcast") {
            naga::valid::Capabilities::default() | naga::valid::Capabilities::SUBGROUP
        } else {
            naga::valid::Capabilities::default()
        };
        let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps);
        if let Err(e) = v.validate(&module) {
            failures.push(format!(
                "{}: validate: {}",
                f.display(),
                e.emit_to_string(&src)
            ));
        }
        assert!(
            !module.entry_points.is_empty(),
            "{} has no entry point",
            f.display()
        );
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn generated_matmul_shader_is_current() {
    // shaders/matmul_subgroup.wgsl is written by a script; a hand edit to
    // the shader, or a script change not rerun, fails here.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let script = root.join("scripts/gen_matmul_subgroup.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg("--check")
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "running python3 {}: {e} (install python3)",
                script.display()
            )
        });
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
