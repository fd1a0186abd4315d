//! `morphadapt finetune` end to end on tiny budgets: the run directory
//! (peft.json, adapters, checkpoints, eval.json), the frozen base bits,
//! `--resume` after a crash reproducing the uninterrupted run, a terrain
//! task, zero-shot, refusals, and pretraining from a base (prefix tokens,
//! or the whole base continued).

mod run_common;
use morphadapt::model::checkpoint::Checkpoint;
use morphadapt::model::Task;
use morphadapt::sim::generate;
use run_common::{morphadapt, s, small_base, standing_robot, succeed};
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-ft-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small base (d 16, 2 layers) for `task`, saved as a checkpoint.
fn base(dir: &Path, task: Task, seed: u64) -> PathBuf {
    small_base(&dir.join(format!("base-{task:?}.safetensors")), task, seed)
}

/// Two generated robots that stand (the demo's picks 47 and 161), in DIR/robots.
fn robots(dir: &Path) -> Vec<PathBuf> {
    generate::write_all(
        &[47, 161]
            .iter()
            .map(|&i| generate::random_robot(i, morphadapt::exp::quick::DEMO_ROBOT_SEED).unwrap())
            .collect::<Vec<_>>(),
        &dir.join("robots"),
    )
    .unwrap()
}

/// Two iterations of 2 envs × 32 steps.
fn config(dir: &Path, task: &str) -> PathBuf {
    let p = dir.join(format!("ft-{task}.toml"));
    std::fs::write(
        &p,
        format!(
            "seed = 4\n[env]\ntask = \"{task}\"\n[ppo]\nnum_envs = 2\ntimesteps = 32\n\
             total_env_steps = 256\nepochs = 2\nminibatch = 32\nlr = 1e-3\n\
             update_obs_norm = false\n[run]\ncheckpoint_every = 1\n"
        ),
    )
    .unwrap();
    p
}

fn ok(args: &[&str]) -> String {
    let o = succeed(args);
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn lora_finetune_writes_its_run_and_keeps_the_base_bits() {
    let d = scratch("lora");
    let base = base(&d, Task::Flat, 1);
    let base_bytes = std::fs::read(&base).unwrap();
    let (robot, cfg, run) = (standing_robot(&d), config(&d, "flat"), d.join("run"));
    let out = ok(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robot),
        "--config",
        s(&cfg),
        "--method",
        "lora",
        "--rank",
        "2",
        "--out",
        s(&run),
        "--device",
        "cpu",
        "--eval-episodes",
        "2",
        "--steps",
        "128",
    ]);
    // peft's line: counts with separators and four decimals
    let line = out
        .lines()
        .find(|l| l.starts_with("trainable params: "))
        .unwrap();
    let peft = json(&run.join("peft.json"));
    let t = peft["trainable_params"].as_u64().unwrap();
    let bp = peft["base_params"].as_u64().unwrap();
    // d 16, ff 32, r 2, layer 1: in_proj 2·(16+48), out_proj 2·32, linear1/2 2·48 each; 2 nets
    assert_eq!(t, 2 * (2 * 64 + 2 * 32 + 2 * 48 * 2));
    let want = format!(
        "trainable params: {} || all params: {} || trainable%: {:.4}",
        morphadapt::peft::counts::thousands(t as usize),
        morphadapt::peft::counts::thousands((bp + t) as usize),
        100.0 * t as f64 / (bp + t) as f64
    );
    assert_eq!(line, want);
    assert_eq!(peft["method"], "lora");
    assert_eq!(peft["options"]["rank"], 2);
    assert_eq!(peft["options"]["layers"], serde_json::json!([1]));
    assert!((peft["trainable_ratio"].as_f64().unwrap() - t as f64 / bp as f64).abs() < 1e-12);
    assert_eq!(
        peft["base_sha256"].as_str().unwrap(),
        morphadapt::peft::adapter_file::sha256_file(&base).unwrap()
    );
    for tag in ["init", "iter_000001", "final"] {
        let a = run.join("adapter").join(tag);
        let c = json(&a.join("adapter_config.json"));
        assert_eq!(c["peft_type"], "LORA");
        assert_eq!(c["r"], 2);
        assert_eq!(c["task_type"], "METAMORPH");
        assert_eq!(c["target_networks"], serde_json::json!(["mu_net", "v_net"]));
        let ck = Checkpoint::load(&a.join("adapter_model.safetensors")).unwrap();
        let la = ck
            .get("base_model.model.mu_net.transformer_encoder.layers.1.self_attn.in_proj.lora_A.weight")
            .unwrap();
        assert_eq!(la.shape, vec![2, 16], "lora_A [r, in]");
        let lb = ck
            .get("base_model.model.mu_net.transformer_encoder.layers.1.self_attn.in_proj.lora_B.weight")
            .unwrap();
        assert_eq!(lb.shape, vec![48, 2], "lora_B [out, r]");
        assert_eq!(ck.tensors.len(), 16, "4 linears × (A, B) × 2 nets");
    }
    let ev = json(&run.join("eval.json"));
    assert_eq!(ev["episodes"], 2);
    assert_eq!(ev["env_steps"], 128);
    // the device that computed it, with the CPU's GEMM (runs of one seed
    // agree bit for bit only on the same kind)
    let dev = ev["device"].as_str().expect("eval.json names its device");
    assert!(
        dev == "cpu (AVX-512F GEMM)" || dev == "cpu (matrixmultiply GEMM)",
        "{dev}"
    );
    assert!(ev["return_mean"].as_f64().unwrap().is_finite());
    // The base file is untouched, and every base tensor is bit-identical in
    // the final checkpoint (frozen means frozen).
    assert_eq!(std::fs::read(&base).unwrap(), base_bytes);
    let b = Checkpoint::load(&base).unwrap();
    let f = Checkpoint::load(&run.join("checkpoints/final.safetensors")).unwrap();
    for (k, t) in &b.tensors {
        assert_eq!(f.get(k).unwrap(), t, "{k} changed");
    }
    let init_a = Checkpoint::load(&run.join("adapter/init/adapter_model.safetensors")).unwrap();
    let final_a = Checkpoint::load(&run.join("adapter/final/adapter_model.safetensors")).unwrap();
    assert_ne!(init_a.tensors, final_a.tensors, "the adapter trained");
    // eval with base + adapter gives the finetuned run's policy
    let e1 = ok(&[
        "eval",
        "--checkpoint",
        s(&base),
        "--adapter",
        s(&run.join("adapter/final")),
        "--robots",
        s(&robot),
        "--task",
        "flat",
        "--episodes",
        "2",
        "--json",
        "--device",
        "cpu",
    ]);
    let e2 = ok(&[
        "eval",
        "--checkpoint",
        s(&run.join("checkpoints/final.safetensors")),
        "--robots",
        s(&robot),
        "--task",
        "flat",
        "--episodes",
        "2",
        "--json",
        "--device",
        "cpu",
    ]);
    let ret = |o: &str| {
        let j: serde_json::Value = serde_json::from_str(&o[o.find('{').unwrap()..]).unwrap();
        j["mean_return"].as_f64().unwrap()
    };
    assert_eq!(ret(&e1), ret(&e2));
    // A second finetune into the same directory is refused.
    let o = morphadapt(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robot),
        "--config",
        s(&cfg),
        "--method",
        "decoder",
        "--out",
        s(&run),
        "--device",
        "cpu",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn resume_after_a_crash_reproduces_the_uninterrupted_run() {
    let d = scratch("resume");
    let base = base(&d, Task::Flat, 2);
    let (robot, cfg) = (standing_robot(&d), config(&d, "flat"));
    let full = d.join("full");
    let args = |out: &Path| {
        vec![
            "finetune".to_string(),
            "--base".into(),
            s(&base).into(),
            "--robot".into(),
            s(&robot).into(),
            "--config".into(),
            s(&cfg).into(),
            "--method".into(),
            "prefix".into(),
            "--prefix-tokens".into(),
            "2".into(),
            "--out".into(),
            s(out).into(),
            "--device".into(),
            "cpu".into(),
            "--eval-episodes".into(),
            "2".into(),
        ]
    };
    let a: Vec<String> = args(&full);
    ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    // The crash: copy the run as it stood after iteration 2 of 4.
    let cut = d.join("cut");
    copy_dir(&full, &cut);
    for f in [
        "checkpoints/final.safetensors",
        "checkpoints/iter_000003.safetensors",
        "eval.json",
    ] {
        std::fs::remove_file(cut.join(f)).unwrap();
    }
    std::fs::remove_dir_all(cut.join("adapter/final")).unwrap();
    std::fs::remove_dir_all(cut.join("adapter/iter_000003")).unwrap();
    let rows: Vec<&str> = std::fs::read_to_string(full.join("metrics.jsonl"))
        .unwrap()
        .leak()
        .lines()
        .collect();
    assert_eq!(rows.len(), 4);
    // a row of iteration 3 written before the crash: resume drops it
    std::fs::write(cut.join("metrics.jsonl"), rows[..3].join("\n") + "\n").unwrap();
    ok(&["finetune", "--resume", "--out", s(&cut), "--device", "cpu"]);
    let strip = |p: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                v.as_object_mut().unwrap().remove("wall_s");
                v.as_object_mut().unwrap().remove("fps");
                v
            })
            .collect()
    };
    assert_eq!(
        strip(&full.join("metrics.jsonl")),
        strip(&cut.join("metrics.jsonl"))
    );
    let (cf, cc) = (
        Checkpoint::load(&full.join("checkpoints/final.safetensors")).unwrap(),
        Checkpoint::load(&cut.join("checkpoints/final.safetensors")).unwrap(),
    );
    assert_eq!(cf.tensors, cc.tensors);
    assert_eq!(
        std::fs::read(full.join("adapter/final/adapter_model.safetensors")).unwrap(),
        std::fs::read(cut.join("adapter/final/adapter_model.safetensors")).unwrap()
    );
    assert_eq!(json(&full.join("eval.json")), json(&cut.join("eval.json")));
    // A finished run resumes to nothing.
    let o = ok(&["finetune", "--resume", "--out", s(&cut)]);
    assert!(o.contains("complete"), "{o}");
    std::fs::remove_dir_all(&d).ok();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let t = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            std::fs::copy(e.path(), t).unwrap();
        }
    }
}

#[test]
fn finetune_on_variable_terrain_trains_the_decoder_and_heightfield_encoder() {
    let d = scratch("variable");
    let base = base(&d, Task::Variable, 3);
    let (robot, cfg, run) = (standing_robot(&d), config(&d, "variable"), d.join("run"));
    ok(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robot),
        "--config",
        s(&cfg),
        "--method",
        "decoder",
        "--out",
        s(&run),
        "--device",
        "cpu",
        "--eval-episodes",
        "2",
        "--steps",
        "64",
    ]);
    let c = json(&run.join("adapter/final/adapter_config.json"));
    assert_eq!(c["peft_type"], "DIRECT");
    assert_eq!(
        c["modules_to_save"],
        serde_json::json!([
            "mu_net.decoder",
            "mu_net.hfield_encoder",
            "v_net.decoder",
            "v_net.hfield_encoder"
        ])
    );
    assert!(json(&run.join("eval.json"))["return_mean"]
        .as_f64()
        .unwrap()
        .is_finite());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn zero_shot_records_the_base_and_trains_nothing() {
    let d = scratch("zero");
    let base = base(&d, Task::Flat, 4);
    let (robot, run) = (standing_robot(&d), d.join("run"));
    ok(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robot),
        "--method",
        "zero-shot",
        "--out",
        s(&run),
        "--device",
        "cpu",
        "--eval-episodes",
        "2",
    ]);
    let p = json(&run.join("peft.json"));
    assert_eq!(p["trainable_params"], 0);
    assert_eq!(p["trainable_ratio"], 0.0);
    assert!(!run.join("checkpoints").exists());
    let e = json(&run.join("eval.json"));
    assert_eq!(e["env_steps"], 0);
    // the base evaluated with sampled actions, from the same seed: twice the same
    let run2 = d.join("run2");
    ok(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robot),
        "--method",
        "zero-shot",
        "--out",
        s(&run2),
        "--device",
        "cpu",
        "--eval-episodes",
        "2",
    ]);
    assert_eq!(json(&run2.join("eval.json")), e);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_method_options_and_models_are_refused() {
    let d = scratch("bad");
    let base = base(&d, Task::Flat, 5);
    let (robot, run) = (standing_robot(&d), d.join("run"));
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--method", "decoder", "--rank", "4"], "--rank"),
        (vec!["--method", "layers", "--layers", "7"], "layer 7"),
        (
            vec!["--method", "prefix", "--prefix-layer", "2"],
            "--prefix-layer 2",
        ),
        (vec!["--method", "lora", "--rank", "0"], "--rank"),
    ];
    for (extra, needle) in cases {
        let mut a = vec![
            "finetune",
            "--base",
            s(&base),
            "--robot",
            s(&robot),
            "--out",
            s(&run),
            "--device",
            "cpu",
        ];
        a.extend(extra.iter());
        let o = morphadapt(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{a:?}: {err}");
        assert!(err.contains(needle), "{a:?}: {err}");
        assert!(!run.exists(), "{a:?} wrote {}", run.display());
    }
    // a [model] that disagrees with the base
    let cfg = d.join("wrong.toml");
    std::fs::write(
        &cfg,
        "[env]\ntask = \"flat\"\n[model]\nd_model = 32\n[ppo]\nnum_envs = 2\ntimesteps = 32\n\
         total_env_steps = 64\nepochs = 1\nminibatch = 32\nlr = 1e-3\n",
    )
    .unwrap();
    let o = morphadapt(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robot),
        "--config",
        s(&cfg),
        "--method",
        "e2e",
        "--out",
        s(&run),
        "--device",
        "cpu",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("wrong.toml") && err.contains("model.d_model"),
        "{err}"
    );
    assert!(!run.exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn prefix_tokens_pretrained_over_robots_start_a_finetune() {
    let d = scratch("preprefix");
    let base = base(&d, Task::Flat, 6);
    let robots = robots(&d);
    let cfg = config(&d, "flat");
    let pre = d.join("pre");
    ok(&[
        "pretrain",
        "--base",
        s(&base),
        "--method",
        "prefix",
        "--prefix-tokens",
        "2",
        "--robots",
        s(&d.join("robots")),
        "--config",
        s(&cfg),
        "--out",
        s(&pre),
        "--device",
        "cpu",
        "--iterations",
        "2",
    ]);
    let p = json(&pre.join("peft.json"));
    assert_eq!(p["method"], "prefix");
    assert_eq!(
        p["trainable_params"],
        2 * 2 * 16,
        "2 tokens × d 16 × 2 nets"
    );
    let tokens = Checkpoint::load(&pre.join("adapter/final/adapter_model.safetensors")).unwrap();
    // the base stayed frozen through the prefix's pretraining
    let bck = Checkpoint::load(&base).unwrap();
    let fck = Checkpoint::load(&pre.join("checkpoints/final.safetensors")).unwrap();
    for (k, t) in &bck.tensors {
        assert_eq!(fck.get(k).unwrap(), t, "{k}");
    }
    let run = d.join("ft");
    let init = pre.join("adapter/final");
    ok(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robots[0]),
        "--config",
        s(&cfg),
        "--method",
        "prefix",
        "--prefix-tokens",
        "2",
        "--prefix-init",
        s(&init),
        "--out",
        s(&run),
        "--device",
        "cpu",
        "--eval-episodes",
        "2",
        "--steps",
        "64",
    ]);
    let start = Checkpoint::load(&run.join("adapter/init/adapter_model.safetensors")).unwrap();
    assert_eq!(
        start.tensors, tokens.tensors,
        "the finetune starts from the pretrained tokens"
    );
    // tokens of another shape are refused, naming the option
    let o = morphadapt(&[
        "finetune",
        "--base",
        s(&base),
        "--robot",
        s(&robots[0]),
        "--config",
        s(&cfg),
        "--method",
        "prefix",
        "--prefix-tokens",
        "3",
        "--prefix-init",
        s(&init),
        "--out",
        s(&d.join("ft3")),
        "--device",
        "cpu",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--prefix-init") && err.contains("[2, 16]"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_base_continues_over_robots_end_to_end() {
    let d = scratch("continue");
    let base = base(&d, Task::Flat, 8);
    robots(&d);
    let cfg = config(&d, "flat");
    let pretrain = |method: &str, out: &Path| {
        morphadapt(&[
            "pretrain",
            "--base",
            s(&base),
            "--method",
            method,
            "--robots",
            s(&d.join("robots")),
            "--config",
            s(&cfg),
            "--out",
            s(out),
            "--device",
            "cpu",
            "--iterations",
            "2",
        ])
    };
    let run = d.join("e2e");
    let o = pretrain("e2e", &run);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p = json(&run.join("peft.json"));
    assert_eq!(p["method"], "e2e");
    // everything trains but the fixed action std (24 slots)
    assert_eq!(
        p["trainable_params"].as_u64().unwrap(),
        p["base_params"].as_u64().unwrap() - 24
    );
    assert!(!run.join("adapter").exists(), "e2e writes no adapter");
    assert_eq!(json(&run.join("robots.json")).as_array().unwrap().len(), 2);
    let bck = Checkpoint::load(&base).unwrap();
    let fck = Checkpoint::load(&run.join("checkpoints/final.safetensors")).unwrap();
    for k in [
        "mu_net.limb_embed.weight",
        "mu_net.transformer_encoder.layers.1.linear1.weight",
        "mu_net.decoder.0.weight",
        "v_net.limb_embed.weight",
        "v_net.decoder.0.weight",
    ] {
        assert_ne!(
            fck.get(k).unwrap(),
            bck.get(k).unwrap(),
            "{k} did not train"
        );
    }
    assert_eq!(fck.get("log_std").unwrap(), bck.get("log_std").unwrap());
    // the continued base is a base: it evaluates, and a finetune starts from it
    let continued = run.join("checkpoints/final.safetensors");
    ok(&[
        "eval",
        "--checkpoint",
        s(&run),
        "--episodes",
        "1",
        "--device",
        "cpu",
    ]);
    let ft = d.join("ft");
    ok(&[
        "finetune",
        "--base",
        s(&continued),
        "--robot",
        s(&standing_robot(&d)),
        "--config",
        s(&cfg),
        "--method",
        "decoder",
        "--out",
        s(&ft),
        "--device",
        "cpu",
        "--eval-episodes",
        "1",
        "--steps",
        "64",
    ]);
    let init = Checkpoint::load(&ft.join("checkpoints/init.safetensors")).unwrap();
    assert_eq!(
        init.get("mu_net.limb_embed.weight").unwrap(),
        fck.get("mu_net.limb_embed.weight").unwrap()
    );
    // scratch and zero-shot have nothing of the base to train: refused, nothing written
    for (method, says) in [
        ("scratch", "without --base"),
        ("zero-shot", "eval --checkpoint"),
    ] {
        let out = d.join(method);
        let o = pretrain(method, &out);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(method) && err.contains(says), "{err}");
        assert!(!out.exists());
    }
    std::fs::remove_dir_all(&d).ok();
}
