//! Sweep spec errors: each names the spec file and the key (or the file) at
//! fault, and `sweep plan` exits 1 with it and writes nothing.

mod sweep_common;
use morphadapt::sweep::spec::Spec;
use std::path::{Path, PathBuf};
use sweep_common::*;

/// A spec directory with three fake robots, two bases and a config.
fn setup(name: &str) -> PathBuf {
    let d = scratch(name);
    fake_robots(&d.join("robots"), &["a.xml", "b.xml"]);
    fake_robots(&d.join("more"), &["c.xml"]);
    std::fs::write(d.join("b0.safetensors"), b"x").unwrap();
    std::fs::write(d.join("b1.safetensors"), b"x").unwrap();
    std::fs::write(d.join("ft.toml"), b"").unwrap();
    d
}

const GOOD: &str = r#"
name = "paper-flat"
task = "flat"
config = "ft.toml"
bases = ["b0.safetensors", "b1.safetensors"]
robots = ["robots", "more/c.xml"]
seeds = 2
steps = 5_000_000
eval_episodes = 8
checkpoint_every = 10

[[method]]
name = "Lora"
method = "lora"
lora_targets = ["attn", "mlp"]
layers = [4]
rank = 8
alpha = 16

[[method]]
name = "E2E"
group = "full"
method = "e2e"
"#;

fn parse(d: &Path, text: &str) -> anyhow::Result<Spec> {
    let p = d.join("spec.toml");
    std::fs::write(&p, text).unwrap();
    Spec::load(&p)
}

fn err(d: &Path, text: &str) -> String {
    let e = format!(
        "{:#}",
        parse(d, text).expect_err("the spec should be refused")
    );
    let file = d.join("spec.toml").display().to_string();
    assert!(
        e.contains(&file),
        "error does not name the spec file {file}: {e}"
    );
    e
}

#[test]
fn a_good_spec_parses_with_defaults() {
    let d = setup("good");
    let s = parse(&d, GOOD).unwrap();
    assert_eq!(s.name, "paper-flat");
    assert_eq!(s.tasks, ["flat"]);
    assert_eq!(s.seeds, 2);
    assert_eq!(s.steps, 5_000_000);
    assert!(!s.deterministic);
    assert_eq!(s.checkpoint_every, Some(10));
    let names: Vec<_> = s
        .robots
        .iter()
        .map(|r| r.file_name().unwrap().to_str().unwrap().to_string())
        .collect();
    assert_eq!(
        names,
        ["a.xml", "b.xml", "c.xml"],
        "directory sorted, then the file"
    );
    assert!(s.robots.iter().all(|r| r.is_absolute() && r.is_file()));
    assert_eq!(s.methods[0].group, "Lora", "group defaults to the name");
    assert_eq!(s.methods[1].group, "full");
    assert_eq!(s.methods[0].options["rank"], 8);
    assert_eq!(
        s.methods[0].options["lora_targets"],
        serde_json::json!(["attn", "mlp"])
    );
    assert!(!s.methods[0].options.contains_key("name"));
}

#[test]
fn a_robot_directory_uses_its_xml_subdirectory() {
    let d = setup("xmlsub");
    fake_robots(&d.join("set/xml"), &["z.xml", "y.xml"]);
    std::fs::write(d.join("set/notes.xml"), "not a robot").unwrap();
    let s = parse(
        &d,
        &GOOD.replace(r#"["robots", "more/c.xml"]"#, r#"["set"]"#),
    )
    .unwrap();
    let names: Vec<_> = s
        .robots
        .iter()
        .map(|r| r.file_name().unwrap().to_owned())
        .collect();
    assert_eq!(names, ["y.xml", "z.xml"]);
}

#[test]
fn an_unknown_top_level_key_is_named() {
    let d = setup("unknown-top");
    let e = err(&d, &GOOD.replace("seeds = 2", "seeds = 2\nseed_count = 3"));
    assert!(e.contains("seed_count"), "{e}");
}

#[test]
fn an_unknown_method_option_is_named() {
    let d = setup("unknown-opt");
    let e = err(&d, &GOOD.replace("rank = 8", "rank = 8\nlora_rank = 4"));
    assert!(
        e.contains("lora_rank") && e.contains("[[method]] #1"),
        "{e}"
    );
}

#[test]
fn a_wrongly_typed_option_is_refused() {
    let d = setup("bad-type");
    let e = err(&d, &GOOD.replace("rank = 8", "rank = \"eight\""));
    assert!(e.contains("rank") || e.contains("eight"), "{e}");
    let e = err(
        &d,
        &GOOD.replace(r#"["attn", "mlp"]"#, r#"["attn", "ffn"]"#),
    );
    assert!(e.contains("lora_targets") && e.contains("ffn"), "{e}");
}

#[test]
fn an_unknown_method_is_refused() {
    let d = setup("bad-method");
    let e = err(
        &d,
        &GOOD.replace(r#"method = "e2e""#, r#"method = "full-ft""#),
    );
    assert!(e.contains("method") && e.contains("full-ft"), "{e}");
}

#[test]
fn no_robots_is_an_error() {
    let d = setup("no-robots");
    let e = err(&d, &GOOD.replace(r#"["robots", "more/c.xml"]"#, "[]"));
    assert!(e.contains("robots"), "{e}");
}

#[test]
fn a_missing_robot_path_is_named() {
    let d = setup("missing-robot");
    let e = err(&d, &GOOD.replace("more/c.xml", "more/nope.xml"));
    assert!(e.contains("nope.xml"), "{e}");
}

#[test]
fn a_missing_base_is_named() {
    let d = setup("missing-base");
    let e = err(&d, &GOOD.replace("b1.safetensors", "b9.safetensors"));
    assert!(e.contains("b9.safetensors") && e.contains("bases"), "{e}");
}

#[test]
fn fewer_bases_than_seeds_is_an_error() {
    let d = setup("few-bases");
    let e = err(&d, &GOOD.replace("seeds = 2", "seeds = 3"));
    assert!(e.contains("bases") && e.contains("3 seeds"), "{e}");
}

#[test]
fn duplicate_method_names_are_an_error() {
    let d = setup("dup-names");
    let e = err(&d, &GOOD.replace(r#"name = "E2E""#, r#"name = "Lora""#));
    assert!(e.contains("Lora") && e.contains("twice"), "{e}");
}

#[test]
fn zero_seeds_or_steps_are_errors() {
    let d = setup("zeros");
    let e = err(&d, &GOOD.replace("seeds = 2", "seeds = 0"));
    assert!(e.contains("seeds"), "{e}");
    let e = err(&d, &GOOD.replace("steps = 5_000_000", "steps = 0"));
    assert!(e.contains("steps"), "{e}");
}

#[test]
fn task_and_tasks_are_checked() {
    let d = setup("tasks");
    let e = err(
        &d,
        &GOOD.replace(
            r#"task = "flat""#,
            r#"task = "flat"
tasks = ["flat"]"#,
        ),
    );
    assert!(e.contains("task"), "{e}");
    let e = err(&d, &GOOD.replace(r#"task = "flat""#, r#"task = "hills""#));
    assert!(e.contains("hills"), "{e}");
    let s = parse(
        &d,
        &GOOD.replace(
            r#"task = "flat""#,
            r#"tasks = ["flat", "variable_terrain"]"#,
        ),
    )
    .unwrap();
    assert_eq!(s.tasks, ["flat", "variable"]);
}

#[test]
fn a_missing_config_is_named() {
    let d = setup("missing-config");
    let e = err(&d, &GOOD.replace("ft.toml", "nope.toml"));
    assert!(e.contains("nope.toml") && e.contains("config"), "{e}");
}

#[test]
fn sweep_plan_exits_1_naming_the_file_and_writes_nothing() {
    let d = setup("cli");
    let spec = d.join("spec.toml");
    std::fs::write(&spec, GOOD.replace("rank = 8", "rank = 8\nranks = 4")).unwrap();
    let o = bin()
        .args(["sweep", "plan"])
        .arg(&spec)
        .arg("--out")
        .arg(d.join("out"))
        .arg("--no-estimate")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.starts_with("error: ")
            && err.contains("ranks")
            && err.contains(&spec.display().to_string()),
        "{err}"
    );
    assert!(!d.join("out").exists(), "nothing written for a bad spec");
}
