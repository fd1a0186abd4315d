//! `sweep plan`: one line per run (tasks × methods × robots × seeds), seed i
//! on bases[i], paths relative to the sweep directory (which may move with
//! its inputs), the spec copied, an existing plan refused, finetune's flags
//! built from the options, and the printed count and cost estimate.

mod sweep_common;
use morphadapt::sweep::plan::{relative_to, write_plan, Plan};
use morphadapt::sweep::spec::Spec;
use morphadapt::sweep::task::{finetune_args, option_flags};
use std::path::{Path, PathBuf};
use sweep_common::*;

const SPEC: &str = r#"
name = "two tasks"
tasks = ["flat", "variable"]
config = "cfg/ft.toml"
bases = ["bases/b0.safetensors", "bases/b1.safetensors", "bases/b2.safetensors"]
robots = ["robots", "extra/solo.xml"]
seeds = 2
steps = 1000
eval_episodes = 4
deterministic = true
checkpoint_every = 3

[[method]]
name = "Lora r8"
method = "lora"
lora_targets = ["attn", "mlp"]
layers = [4, 3]
rank = 8
alpha = 16
rslora = true

[[method]]
name = "Adapter"
method = "adapter"
adapter_kind = "residual"
adapter_hidden = 32
prefix_per_layer = false
"#;

/// root/{spec/spec.toml, cfg, bases, robots, extra}; the sweep goes to
/// root/sweeps/one.
fn setup(name: &str) -> PathBuf {
    let root = scratch(name);
    fake_robots(&root.join("robots"), &["r1.xml", "r0.xml"]);
    fake_robots(&root.join("extra"), &["solo.xml"]);
    std::fs::create_dir_all(root.join("bases")).unwrap();
    for i in 0..3 {
        std::fs::write(
            root.join(format!("bases/b{i}.safetensors")),
            format!("base {i}"),
        )
        .unwrap();
    }
    std::fs::create_dir_all(root.join("cfg")).unwrap();
    std::fs::write(root.join("cfg/ft.toml"), "").unwrap();
    std::fs::create_dir_all(root.join("spec")).unwrap();
    let spec = SPEC
        .replace("\"cfg/", "\"../cfg/")
        .replace("\"bases/", "\"../bases/")
        .replace("\"robots\"", "\"../robots\"")
        .replace("\"extra/", "\"../extra/");
    std::fs::write(root.join("spec/spec.toml"), spec).unwrap();
    root
}

fn plan(root: &Path) -> Plan {
    let spec = Spec::load(&root.join("spec/spec.toml")).unwrap();
    write_plan(&spec, &root.join("sweeps/one")).unwrap()
}

fn name(p: &Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}

#[test]
fn one_run_per_task_method_robot_and_seed() {
    let root = setup("count");
    let p = plan(&root);
    assert_eq!(p.runs.len(), 2 * 2 * 3 * 2);
    let loaded = Plan::load(&root.join("sweeps/one")).unwrap();
    assert_eq!(loaded.runs, p.runs, "plan.jsonl reads back as written");
    for (i, r) in p.runs.iter().enumerate() {
        assert_eq!(r.index, i);
        assert_eq!(
            r.base,
            PathBuf::from(format!("../../bases/b{}.safetensors", r.seed)),
            "seed i uses bases[i]"
        );
        assert_eq!(r.steps, 1000);
        assert_eq!(r.eval_episodes, 4);
        assert!(r.deterministic);
        assert_eq!(r.checkpoint_every, Some(3));
    }
    // order: tasks, then methods, then robots, then seeds
    let first = &p.runs[0];
    assert_eq!(
        (
            first.task.as_str(),
            first.method.as_str(),
            first.robot,
            first.seed
        ),
        ("flat", "Lora r8", 1, 0)
    );
    let r = &p.runs[13];
    assert_eq!(
        (r.task.as_str(), r.method.as_str(), r.robot, r.seed),
        ("variable", "Lora r8", 1, 1)
    );
    // robots: the directory's files sorted, then the file; 1-based
    let by_robot: Vec<(usize, String)> = p.runs[..6]
        .iter()
        .map(|r| (r.robot, name(&r.robot_file)))
        .collect();
    assert_eq!(
        by_robot,
        [
            (1, "r0.xml"),
            (1, "r0.xml"),
            (2, "r1.xml"),
            (2, "r1.xml"),
            (3, "solo.xml"),
            (3, "solo.xml")
        ]
        .map(|(i, n)| (i, n.to_string()))
    );
    let ids: std::collections::BTreeSet<_> = p.runs.iter().map(|r| r.id.clone()).collect();
    assert_eq!(ids.len(), p.runs.len(), "ids are unique");
    assert_eq!(first.id, "flat-Lora_r8-r1-s0");
    assert!(p.runs.iter().all(|r| r
        .id
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "._-".contains(c))));
    assert_eq!(first.group, "Lora r8");
    assert_eq!(first.options["method"], "lora");
    assert_eq!(first.options["layers"], serde_json::json!([4, 3]));
    assert_eq!(p.runs[6].options["method"], "adapter");
}

#[test]
fn paths_are_relative_to_the_sweep_directory_and_survive_a_move() {
    let root = setup("move");
    let p = plan(&root);
    for r in &p.runs {
        for path in [&r.robot_file, &r.base, r.config.as_ref().unwrap()] {
            assert!(path.is_relative(), "{} is absolute", path.display());
            assert!(
                p.resolve(path).is_file(),
                "{} does not resolve",
                path.display()
            );
        }
    }
    let line = std::fs::read_to_string(root.join("sweeps/one/plan.jsonl")).unwrap();
    assert!(
        !line.contains(&*root.to_string_lossy()),
        "no absolute path in plan.jsonl"
    );
    // move the whole tree: the plan still points at the (moved) inputs
    let moved = root.with_file_name(format!("{}-moved", name(&root)));
    let _ = std::fs::remove_dir_all(&moved);
    std::fs::rename(&root, &moved).unwrap();
    let q = Plan::load(&moved.join("sweeps/one")).unwrap();
    for r in &q.runs {
        let robot = q.resolve(&r.robot_file);
        assert!(robot.is_file(), "{} gone after the move", robot.display());
        assert!(robot
            .canonicalize()
            .unwrap()
            .starts_with(moved.canonicalize().unwrap()));
        let args = finetune_args(&q, r, false).unwrap();
        let base = &args[args.iter().position(|a| a == "--base").unwrap() + 1];
        assert!(Path::new(base).is_file(), "{base}");
        assert_eq!(
            std::fs::read_to_string(base).unwrap(),
            format!("base {}", r.seed)
        );
    }
    std::fs::remove_dir_all(&moved).ok();
}

#[test]
fn the_spec_is_copied_and_an_existing_plan_is_refused() {
    let root = setup("refuse");
    plan(&root);
    assert_eq!(
        std::fs::read(root.join("sweeps/one/spec.toml")).unwrap(),
        std::fs::read(root.join("spec/spec.toml")).unwrap()
    );
    assert!(root.join("sweeps/one/runs").is_dir());
    let before = std::fs::read(root.join("sweeps/one/plan.jsonl")).unwrap();
    let spec = Spec::load(&root.join("spec/spec.toml")).unwrap();
    let e = format!(
        "{:#}",
        write_plan(&spec, &root.join("sweeps/one")).unwrap_err()
    );
    assert!(
        e.contains("already holds a plan") && e.contains("another --out"),
        "{e}"
    );
    assert_eq!(
        std::fs::read(root.join("sweeps/one/plan.jsonl")).unwrap(),
        before
    );
}

#[test]
fn options_become_finetune_flags() {
    let root = setup("flags");
    let p = plan(&root);
    let flags = option_flags(&p.runs[0].options, Path::new("/x")).unwrap();
    assert_eq!(
        flags,
        [
            "--method",
            "lora",
            "--alpha",
            "16",
            "--layers",
            "4,3",
            "--lora-targets",
            "attn,mlp",
            "--rank",
            "8",
            "--rslora"
        ]
    );
    let flags = option_flags(&p.runs[6].options, Path::new("/x")).unwrap();
    assert_eq!(
        flags,
        [
            "--method",
            "adapter",
            "--adapter-hidden",
            "32",
            "--adapter-kind",
            "residual"
        ],
        "false booleans are left out"
    );
    let r = &p.runs[1];
    let a = finetune_args(&p, r, true).unwrap();
    assert_eq!(a[0], "finetune");
    let val = |f: &str| {
        a[a.iter()
            .position(|x| x == f)
            .unwrap_or_else(|| panic!("no {f} in {a:?}"))
            + 1]
        .clone()
    };
    assert_eq!(val("--task"), "flat");
    assert_eq!(val("--steps"), "1000");
    assert_eq!(val("--seed"), "1");
    assert_eq!(val("--eval-episodes"), "4");
    assert_eq!(val("--checkpoint-every"), "3");
    assert_eq!(PathBuf::from(val("--out")), p.dir.run(&r.id));
    assert!(Path::new(&val("--config")).is_file());
    assert!(a.contains(&"--eval-deterministic".to_string()));
    assert_eq!(a.last().unwrap(), "--resume");
    assert!(!finetune_args(&p, r, false)
        .unwrap()
        .contains(&"--resume".to_string()));
}

#[test]
fn a_prefix_init_directory_is_stored_relative() {
    let root = setup("prefix");
    std::fs::create_dir_all(root.join("prefix-run")).unwrap();
    let spec = std::fs::read_to_string(root.join("spec/spec.toml")).unwrap()
        + "\n[[method]]\nname = \"Prefix\"\nmethod = \"prefix\"\nprefix_init = \"../prefix-run\"\n";
    std::fs::write(root.join("spec/spec.toml"), spec).unwrap();
    let p = plan(&root);
    let r = p.runs.iter().find(|r| r.method == "Prefix").unwrap();
    assert_eq!(r.options["prefix_init"], "../../prefix-run");
    let flags = option_flags(&r.options, &p.dir.root).unwrap();
    assert!(p.dir.root.join("../../prefix-run").is_dir());
    assert_eq!(
        flags[3],
        p.dir.root.join("../../prefix-run").to_string_lossy()
    );
}

#[test]
fn pretrained_prefixes_follow_each_seeds_base() {
    let root = setup("pretrained");
    for i in 0..2 {
        std::fs::create_dir_all(root.join(format!("prefixes/p{i}"))).unwrap();
    }
    let base = std::fs::read_to_string(root.join("spec/spec.toml")).unwrap();
    let with = |extra: &str| {
        base.clone()
            + "\n[[method]]\nname = \"Prefix pre\"\nmethod = \"prefix\"\nprefix_init = \"pretrained\"\n"
            + extra
    };
    // refused without `prefix_inits`, and with fewer than one per seed
    for extra in ["", "prefix_inits = [\"../prefixes/p0\"]\n"] {
        std::fs::write(root.join("spec/spec.toml"), with(extra)).unwrap();
        let e = format!(
            "{:#}",
            Spec::load(&root.join("spec/spec.toml")).unwrap_err()
        );
        assert!(e.contains("prefix_inits") && e.contains("spec.toml"), "{e}");
    }
    let spec = with("prefix_inits = [\"../prefixes/p0\", \"../prefixes/p1\"]\n");
    std::fs::write(root.join("spec/spec.toml"), spec).unwrap();
    let p = plan(&root);
    let runs: Vec<_> = p.runs.iter().filter(|r| r.method == "Prefix pre").collect();
    assert!(!runs.is_empty());
    for r in &runs {
        // the report groups by options: the label stays "pretrained"
        assert_eq!(r.options["prefix_init"], "pretrained");
        let want = format!("../../prefixes/p{}", r.seed);
        assert_eq!(r.prefix_init_dir.as_deref(), Some(Path::new(&want)));
        let a = finetune_args(&p, r, false).unwrap();
        let i = a.iter().position(|x| x == "--prefix-init").unwrap();
        assert_eq!(a[i + 1], p.dir.root.join(&want).to_string_lossy());
        assert_eq!(a.iter().filter(|x| *x == "--prefix-init").count(), 1);
    }
    assert!(p.runs.iter().any(|r| r.prefix_init_dir.is_none()));
    // the plan written and read back keeps the directories
    let back = Plan::load(&p.dir.root).unwrap();
    assert_eq!(back.runs, p.runs);
}

#[test]
fn first_seed_offsets_run_seeds_not_bases() {
    let root = setup("first-seed");
    let spec = std::fs::read_to_string(root.join("spec/spec.toml"))
        .unwrap()
        .replacen("seeds = 2", "seeds = 2\nfirst_seed = 3", 1);
    std::fs::write(root.join("spec/spec.toml"), spec).unwrap();
    let p = plan(&root);
    for r in &p.runs {
        assert!(r.seed == 3 || r.seed == 4, "{}", r.seed);
        assert!(r.id.ends_with(&format!("-s{}", r.seed)), "{}", r.id);
        // the i-th seed still finetunes bases[i]
        assert_eq!(name(&r.base), format!("b{}.safetensors", r.seed - 3));
    }
}

#[test]
fn relative_to_walks_up_and_down() {
    let root = scratch("rel");
    std::fs::create_dir_all(root.join("a/b")).unwrap();
    std::fs::create_dir_all(root.join("c")).unwrap();
    std::fs::write(root.join("c/f.xml"), "").unwrap();
    assert_eq!(
        relative_to(&root.join("c/f.xml"), &root.join("a/b")).unwrap(),
        PathBuf::from("../../c/f.xml")
    );
    assert_eq!(
        relative_to(&root.join("c/f.xml"), &root).unwrap(),
        PathBuf::from("c/f.xml")
    );
    assert_eq!(
        relative_to(&root.join("a/../c/f.xml"), &root.join("c")).unwrap(),
        PathBuf::from("f.xml")
    );
}

#[test]
fn the_command_prints_the_count_and_a_measured_estimate() {
    let root = scratch("cli");
    generate_robots(&root.join("robots"), 2, 5);
    std::fs::write(root.join("b0.safetensors"), "x").unwrap();
    std::fs::write(
        root.join("s.toml"),
        "name = \"n\"\ntask = \"flat\"\nbases = [\"b0.safetensors\"]\nrobots = [\"robots\"]\nseeds = 1\nsteps = 100000\n[[method]]\nname = \"E2E\"\nmethod = \"e2e\"\n[[method]]\nname = \"Zero\"\nmethod = \"zero-shot\"\n",
    ).unwrap();
    let o = run_ok(
        bin()
            .args(["sweep", "plan"])
            .arg(root.join("s.toml"))
            .arg("--out")
            .arg(root.join("sw")),
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.starts_with("4 runs (1 tasks × 2 methods × 2 robots × 1 seeds)"),
        "{out}"
    );
    assert!(out.contains("cost: 400000 env steps"), "{out}");
    // the rate is measured, so only its form is checked
    let rate: f64 = out
        .split("at the ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no rate in {out}"));
    assert!(rate > 10.0, "{out}");
    assert_eq!(
        std::fs::read_to_string(root.join("sw/plan.jsonl"))
            .unwrap()
            .lines()
            .count(),
        4
    );
    let again = bin()
        .args(["sweep", "plan"])
        .arg(root.join("s.toml"))
        .arg("--out")
        .arg(root.join("sw"))
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("another --out"));
}
