//! Adapter directories in peft's layout without morphadapt's `method` key,
//! as a PyTorch port writes them: for every adapter method a finetuned
//! adapter, its `method` taken out, gives `policy forward` and `eval` the
//! same results as with it; a DIRECT file whose `modules_to_save` tells no
//! one method is refused (exit 1, naming the file and the field).

use morphadapt::model::actor_critic::infer_config;
use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::model::{ActorCritic, ModelConfig, Task};
use morphadapt::reference::CpuBackend;
use morphadapt::sim::generate;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-nomethod-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn morphadapt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(args: &[&str]) -> String {
    let o = morphadapt(args);
    assert!(
        o.status.success(),
        "morphadapt {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A base (d 16, 2 layers, flat), a robot that stands, a one-iteration
/// finetune config and an observation file for `policy forward`.
struct Fixture {
    dir: PathBuf,
    base: PathBuf,
    robot: PathBuf,
    config: PathBuf,
    obs: PathBuf,
}

fn fixture(name: &str) -> Fixture {
    let dir = scratch(name);
    let b = CpuBackend::new();
    let mut cfg = ModelConfig {
        d_model: 16,
        layers: 2,
        heads: 2,
        ff: 32,
        std: 0.4,
        ..ModelConfig::default()
    };
    cfg.set_task(Task::Flat, 0).unwrap();
    let base = dir.join("base.safetensors");
    ActorCritic::new(&b, cfg, 1)
        .unwrap()
        .save(&b, &base)
        .unwrap();
    let g = generate::random_robot(47, morphadapt::exp::quick::DEMO_ROBOT_SEED).unwrap();
    let robot = generate::write_all(&[g], &dir.join("robot"))
        .unwrap()
        .remove(0);
    let config = dir.join("ft.toml");
    std::fs::write(
        &config,
        "seed = 4\n[env]\ntask = \"flat\"\n[ppo]\nnum_envs = 2\ntimesteps = 32\n\
         total_env_steps = 64\nepochs = 1\nminibatch = 32\nlr = 1e-2\n\
         update_obs_norm = false\n",
    )
    .unwrap();
    let cfg = infer_config(&Checkpoint::load(&base).unwrap()).unwrap();
    let bsz = 3;
    let mut obs = Checkpoint::new();
    let mut om = vec![1.0; bsz * cfg.max_limbs];
    for (i, row) in om.chunks_mut(cfg.max_limbs).enumerate() {
        row[..=i + 1].iter_mut().for_each(|v| *v = 0.0);
    }
    obs.insert_tensor(
        "proprioceptive",
        HostTensor::new(
            vec![bsz, cfg.proprio_dim()],
            (0..bsz * cfg.proprio_dim())
                .map(|i| ((i * 7) % 11) as f32 * 0.1 - 0.5)
                .collect(),
        ),
    );
    obs.insert_tensor(
        "obs_padding_mask",
        HostTensor::new(vec![bsz, cfg.max_limbs], om),
    );
    obs.insert_tensor(
        "act_padding_mask",
        HostTensor::new(
            vec![bsz, cfg.num_actions()],
            vec![0.0; bsz * cfg.num_actions()],
        ),
    );
    let obs_path = dir.join("obs.safetensors");
    obs.save(&obs_path).unwrap();
    Fixture {
        dir,
        base,
        robot,
        config,
        obs: obs_path,
    }
}

/// `policy forward` on the fixture's observations: mu and val.
fn forward(f: &Fixture, adapter: Option<&Path>, tag: &str) -> (HostTensor, HostTensor) {
    let out = f.dir.join(format!("forward-{tag}.safetensors"));
    let mut args = vec![
        "policy",
        "forward",
        "--device",
        "cpu",
        "--checkpoint",
        s(&f.base),
        "--obs",
        s(&f.obs),
        "--out",
        s(&out),
    ];
    if let Some(a) = adapter {
        args.extend(["--adapter", s(a)]);
    }
    ok(&args);
    let y = Checkpoint::load(&out).unwrap();
    (y.get("mu").unwrap().clone(), y.get("val").unwrap().clone())
}

/// `eval --json` of base + adapter on the fixture's robot.
fn eval(f: &Fixture, adapter: &Path) -> serde_json::Value {
    let out = ok(&[
        "eval",
        "--checkpoint",
        s(&f.base),
        "--adapter",
        s(adapter),
        "--robots",
        s(&f.robot),
        "--task",
        "flat",
        "--episodes",
        "2",
        "--json",
        "--device",
        "cpu",
    ]);
    serde_json::from_str(&out[out.find('{').unwrap()..]).unwrap()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

fn edit_config(dir: &Path, f: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>)) {
    let p = dir.join("adapter_config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(v.as_object_mut().unwrap());
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

/// `finetune --method M OPTIONS` for one iteration; its final adapter.
fn finetune(f: &Fixture, tag: &str, method: &str, options: &[&str]) -> PathBuf {
    let run = f.dir.join(format!("run-{tag}"));
    let mut args = vec![
        "finetune",
        "--base",
        s(&f.base),
        "--robot",
        s(&f.robot),
        "--config",
        s(&f.config),
        "--method",
        method,
        "--out",
        s(&run),
        "--device",
        "cpu",
        "--eval-episodes",
        "1",
    ];
    args.extend(options);
    ok(&args);
    run.join("adapter/final")
}

#[test]
fn every_adapter_method_loads_without_its_method_key() {
    let f = fixture("all");
    let base_out = forward(&f, None, "base");
    let methods: [(&str, &str, &[&str], &str); 8] = [
        ("lora", "lora", &["--rank", "2"], "LORA"),
        (
            "prefix",
            "prefix",
            &["--prefix-tokens", "2"],
            "PREFIX_TUNING",
        ),
        (
            "adapter",
            "adapter",
            &["--adapter-hidden", "4"],
            "INPUT_ADAPTER",
        ),
        ("layers", "layers", &["--layers", "0,1"], "DIRECT"),
        ("embedding", "embedding", &[], "DIRECT"),
        (
            "embed-only",
            "embedding",
            &["--embedding", "embed"],
            "DIRECT",
        ),
        ("decoder", "decoder", &[], "DIRECT"),
        // modules_to_save holds "v_net" beside the actor's decoder
        (
            "decoder-critic-full",
            "decoder",
            &["--critic", "full"],
            "DIRECT",
        ),
    ];
    for (tag, method, options, peft_type) in methods {
        let with = finetune(&f, tag, method, options);
        let without = f.dir.join(format!("nomethod-{tag}"));
        copy_dir(&with, &without);
        edit_config(&without, |c| {
            assert_eq!(c["method"], method, "{tag}: finetune writes method");
            assert_eq!(c["peft_type"], peft_type, "{tag}");
            c.remove("method");
        });
        assert!(
            !std::fs::read_to_string(without.join("adapter_config.json"))
                .unwrap()
                .contains("\"method\"")
        );
        let got = forward(&f, Some(&without), &format!("{tag}-without"));
        let want = forward(&f, Some(&with), &format!("{tag}-with"));
        assert_eq!(got, want, "{tag}: policy forward without method");
        // the adapter is in effect: its policy is not the base's
        assert_ne!(got.0, base_out.0, "{tag}: the adapter changed nothing");
        assert_eq!(
            eval(&f, &without),
            eval(&f, &with),
            "{tag}: eval without method"
        );
        // `adapter info` reads the file as it is
        let info = ok(&["adapter", "info", s(&without), "--json"]);
        let j: serde_json::Value = serde_json::from_str(&info).unwrap();
        assert!(j["config"].get("method").is_none(), "{tag}: {info}");
    }
    std::fs::remove_dir_all(&f.dir).ok();
}

#[test]
fn direct_files_whose_modules_tell_no_method_are_refused() {
    let f = fixture("refused");
    let good = finetune(&f, "decoder", "decoder", &[]);
    type Edit = fn(&mut serde_json::Map<String, serde_json::Value>);
    let cases: [(&str, Edit, &[&str]); 5] = [
        (
            "unknown module",
            |c| {
                c.remove("method");
                c.insert(
                    "modules_to_save".into(),
                    serde_json::json!(["mu_net.head", "v_net.head"]),
                );
            },
            &["\"mu_net.head\" is not a module a DIRECT adapter saves"],
        ),
        (
            "ambiguous",
            |c| {
                c.remove("method");
                c.insert(
                    "modules_to_save".into(),
                    serde_json::json!(["mu_net.decoder", "v_net.transformer_encoder.layers.1"]),
                );
            },
            &["is ambiguous", "decoder", "layers"],
        ),
        (
            "empty",
            |c| {
                c.remove("method");
                c.insert("modules_to_save".into(), serde_json::json!([]));
            },
            &["names no module"],
        ),
        (
            "only the critic",
            |c| {
                c.remove("method");
                c.insert("target_networks".into(), serde_json::json!(["mu_net"]));
                c.insert("modules_to_save".into(), serde_json::json!(["v_net"]));
            },
            &["names no module"],
        ),
        // a method that is given must agree with the modules
        (
            "method disagrees",
            |c| {
                c.insert("method".into(), "layers".into());
            },
            &["method layers does not fit", "decoder adapter's modules"],
        ),
    ];
    for (what, edit, needles) in cases {
        let dir = f.dir.join(format!("bad-{}", what.replace(' ', "-")));
        copy_dir(&good, &dir);
        edit_config(&dir, |c| edit(c));
        let cfg = dir.join("adapter_config.json");
        for args in [
            vec![
                "policy",
                "forward",
                "--device",
                "cpu",
                "--checkpoint",
                s(&f.base),
                "--obs",
                s(&f.obs),
                "--adapter",
                s(&dir),
                "--out",
                s(&f.dir.join("never.safetensors")),
            ],
            vec![
                "eval",
                "--checkpoint",
                s(&f.base),
                "--adapter",
                s(&dir),
                "--robots",
                s(&f.robot),
                "--task",
                "flat",
                "--episodes",
                "1",
                "--device",
                "cpu",
            ],
        ] {
            let o = morphadapt(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(1), "{what} {}: {err}", args[0]);
            assert!(
                err.contains(s(&cfg)) && err.contains("modules_to_save"),
                "{what} {}: {err}",
                args[0]
            );
            for n in needles {
                assert!(err.contains(n), "{what} {}: {n:?} not in {err}", args[0]);
            }
            assert!(!f.dir.join("never.safetensors").exists());
        }
    }
    std::fs::remove_dir_all(&f.dir).ok();
}
