//! Adapter directories in peft's layout without morphadapt's `method` key,
//! as a PyTorch port writes them: for every adapter method a finetuned
//! adapter, its `method` taken out, gives `policy forward` and `eval` the
//! same results as with it; a DIRECT file whose `modules_to_save` tells no
//! one method is refused (exit 1, naming the file and the field).

mod run_common;
use morphadapt::model::actor_critic::infer_config;
use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::model::Task;
use run_common::{finetune_args, morphadapt, s, save_obs, small_base, standing_robot, succeed};
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-nomethod-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(args: &[&str]) -> String {
    String::from_utf8_lossy(&succeed(args).stdout).into_owned()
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
    let base = small_base(&dir.join("base.safetensors"), Task::Flat, 1);
    let robot = standing_robot(&dir);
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
    let mut om = vec![1.0; bsz * cfg.max_limbs];
    for (i, row) in om.chunks_mut(cfg.max_limbs).enumerate() {
        row[..=i + 1].iter_mut().for_each(|v| *v = 0.0);
    }
    let proprio = (0..bsz * cfg.proprio_dim())
        .map(|i| ((i * 7) % 11) as f32 * 0.1 - 0.5)
        .collect();
    let obs_path = dir.join("obs.safetensors");
    save_obs(&obs_path, &cfg, bsz, proprio, om);
    Fixture {
        dir,
        base,
        robot,
        config,
        obs: obs_path,
    }
}

/// `policy forward` of the fixture's base on its observations (more
/// arguments to follow).
fn forward_args(f: &Fixture) -> Vec<&str> {
    vec![
        "policy",
        "forward",
        "--device",
        "cpu",
        "--checkpoint",
        s(&f.base),
        "--obs",
        s(&f.obs),
    ]
}

/// `eval` of base + adapter on the fixture's robot for `episodes` (more
/// arguments to follow).
fn eval_args<'a>(f: &'a Fixture, adapter: &'a Path, episodes: &'a str) -> Vec<&'a str> {
    vec![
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
        episodes,
    ]
}

/// `policy forward` on the fixture's observations: mu and val.
fn forward(f: &Fixture, adapter: Option<&Path>, tag: &str) -> (HostTensor, HostTensor) {
    let out = f.dir.join(format!("forward-{tag}.safetensors"));
    let mut args = forward_args(f);
    args.extend(["--out", s(&out)]);
    if let Some(a) = adapter {
        args.extend(["--adapter", s(a)]);
    }
    ok(&args);
    let y = Checkpoint::load(&out).unwrap();
    (y.get("mu").unwrap().clone(), y.get("val").unwrap().clone())
}

/// `eval --json` of base + adapter on the fixture's robot.
fn eval(f: &Fixture, adapter: &Path) -> serde_json::Value {
    let mut args = eval_args(f, adapter, "2");
    args.extend(["--json", "--device", "cpu"]);
    let out = ok(&args);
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
    let mut args = finetune_args(&f.base, &f.robot, &f.config, method);
    args.extend(["--out", s(&run), "--device", "cpu", "--eval-episodes", "1"]);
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
        let never = f.dir.join("never.safetensors");
        let mut forward_bad = forward_args(&f);
        forward_bad.extend(["--adapter", s(&dir), "--out", s(&never)]);
        let mut eval_bad = eval_args(&f, &dir, "1");
        eval_bad.extend(["--device", "cpu"]);
        for args in [forward_bad, eval_bad] {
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
