//! Adapter directories: save → load gives the same outputs, merge equals
//! base + adapter to 1e-5, and each bad adapter file is refused with an
//! error naming both files and the tensor (exit 1, nothing written).

mod model_common;
use model_common::{batch, tiny_cfg, upload, widen_decoders};
use morphadapt::device::{Backend, TensorLike};
use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::model::{ActorCritic, Task};
use morphadapt::peft::adapter_file::{self, sha256_file, AdapterConfig, AdapterDir};
use morphadapt::peft::spec::AdapterKind;
use morphadapt::peft::{self, Method, MethodOptions, MethodSpec};
use morphadapt::reference::CpuBackend;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-adapter-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A base on disk, and an adapter of `spec` for it whose tensors are moved
/// off their init (as after training).
fn base_and_adapter(d: &Path, task: Task, spec: &MethodSpec) -> (PathBuf, PathBuf) {
    let b = CpuBackend::new();
    let cfg = tiny_cfg(task);
    let mut m = ActorCritic::new(&b, cfg, 1).unwrap();
    widen_decoders(&b, &mut m, 2);
    let base = d.join("base.safetensors");
    m.save(&b, &base).unwrap();
    peft::apply(&b, &mut m, spec, 3, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for i in 0..m.params().len() {
        if m.params().trainable(i) {
            let p = m.params_mut().param_mut(i);
            let shape = p.value.shape().to_vec();
            let v: Vec<f32> = (0..p.value.numel())
                .map(|_| rng.gen_range(-0.2..0.2))
                .collect();
            p.value = b.upload(&v, &shape);
        }
    }
    let cfg = AdapterConfig::new(
        spec,
        &base,
        &sha256_file(&base).unwrap(),
        m.config().has_hfield(),
    );
    let dir = d.join("adapter");
    adapter_file::save(&b, &m, &cfg, &dir).unwrap();
    // the in-memory model's outputs, for the round trip
    let hb = batch(m.config(), 9);
    let dv = upload(&b, m.config(), &hb);
    let (mu, val) = m.act(&b, &dv.obs());
    std::fs::write(
        d.join("want.json"),
        serde_json::to_string(&(mu.data, val.data)).unwrap(),
    )
    .unwrap();
    (base, dir)
}

fn outputs(m: &ActorCritic<CpuBackend>) -> (Vec<f32>, Vec<f32>) {
    let b = CpuBackend::new();
    let hb = batch(m.config(), 9);
    let dv = upload(&b, m.config(), &hb);
    let (mu, val) = m.act(&b, &dv.obs());
    (mu.data, val.data)
}

fn methods() -> Vec<MethodSpec> {
    let o = MethodOptions::default;
    let n = 2;
    vec![
        MethodOptions {
            rank: Some(2),
            ..o()
        }
        .resolve(Method::Lora, n)
        .unwrap(),
        MethodOptions {
            rank: Some(3),
            rslora: true,
            layers: Some(vec![0, 1]),
            ..o()
        }
        .resolve(Method::Lora, n)
        .unwrap(),
        o().resolve(Method::Layers, n).unwrap(),
        o().resolve(Method::Decoder, n).unwrap(),
        o().resolve(Method::Embedding, n).unwrap(),
        MethodOptions {
            adapter_hidden: Some(4),
            adapter_kind: Some(AdapterKind::Direct),
            ..o()
        }
        .resolve(Method::Adapter, n)
        .unwrap(),
        MethodOptions {
            prefix_tokens: Some(2),
            prefix_layer: Some(0),
            prefix_per_layer: true,
            ..o()
        }
        .resolve(Method::Prefix, n)
        .unwrap(),
        MethodOptions {
            rank: Some(2),
            critic: Some(peft::spec::Critic::Full),
            ..o()
        }
        .resolve(Method::Lora, n)
        .unwrap(),
        // the gains come back with the tokens
        MethodOptions {
            prefix_tokens: Some(3),
            prefix_layer: Some(0),
            prefix_gate: true,
            ..o()
        }
        .resolve(Method::Prefix, n)
        .unwrap(),
    ]
}

#[test]
fn save_then_load_gives_the_same_outputs_and_merge_matches() {
    for task in [Task::Flat, Task::Variable] {
        for (k, spec) in methods().iter().enumerate() {
            let d = scratch(&format!("rt{k}{task:?}"));
            let (base, dir) = base_and_adapter(&d, task, spec);
            let want: (Vec<f32>, Vec<f32>) =
                serde_json::from_str(&std::fs::read_to_string(d.join("want.json")).unwrap())
                    .unwrap();
            let (m, _) = peft::load_with_adapter(&CpuBackend::new(), &base, Some(&dir)).unwrap();
            assert_eq!(outputs(&m), want, "{task:?} {:?}: round trip", spec.method);
            let mergeable = !matches!(spec.method, Method::Prefix | Method::Adapter);
            match peft::merge::merge(&base, &dir) {
                Ok(ck) => {
                    assert!(mergeable, "{:?} merged", spec.method);
                    let merged = d.join("merged.safetensors");
                    ck.save(&merged).unwrap();
                    let (mm, _) = peft::load_model(&CpuBackend::new(), &merged).unwrap();
                    let got = outputs(&mm);
                    let err = got
                        .0
                        .iter()
                        .chain(&got.1)
                        .zip(want.0.iter().chain(&want.1))
                        .fold(0f32, |a, (x, y)| a.max((x - y).abs()));
                    assert!(
                        err <= 1e-5,
                        "{task:?} {:?}: merged differs by {err}",
                        spec.method
                    );
                }
                Err(e) => {
                    assert!(!mergeable, "{:?}: {e:#}", spec.method);
                    assert!(format!("{e:#}").contains("cannot be merged"), "{e:#}");
                }
            }
            std::fs::remove_dir_all(&d).ok();
        }
    }
}

fn morphadapt(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

/// Rewrites the adapter's tensors through `f`.
fn edit_tensors(dir: &Path, f: impl FnOnce(&mut Checkpoint)) {
    let p = dir.join("adapter_model.safetensors");
    let mut ck = Checkpoint::load(&p).unwrap();
    f(&mut ck);
    ck.save(&p).unwrap();
}

fn edit_config(dir: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = dir.join("adapter_config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
}

#[test]
fn bad_adapter_files_are_refused_with_both_files_named() {
    let d = scratch("bad");
    let lora = &methods()[0];
    let (base, good) = base_and_adapter(&d, Task::Flat, lora);
    let a_name = "base_model.model.mu_net.transformer_encoder.layers.1.linear1.lora_A.weight";
    type Case = (&'static str, Box<dyn Fn(&Path)>, Vec<&'static str>);
    let cases: Vec<Case> = vec![
        (
            "another base (sha)",
            Box::new(|p: &Path| edit_config(p, |v| v["base_model_sha256"] = "00".into())),
            vec!["sha256", "adapter_config.json", "base.safetensors"],
        ),
        (
            "wrong shape",
            Box::new(move |p: &Path| {
                edit_tensors(p, |ck| {
                    ck.insert_tensor(a_name, HostTensor::new(vec![2, 9], vec![0.0; 18]));
                })
            }),
            vec!["shape", "lora", "adapter_model.safetensors"],
        ),
        (
            "missing tensor",
            Box::new(move |p: &Path| {
                edit_tensors(p, |ck| {
                    ck.tensors.remove(a_name);
                })
            }),
            vec!["missing tensor", a_name],
        ),
        (
            "extra tensor",
            Box::new(|p: &Path| {
                edit_tensors(p, |ck| {
                    ck.insert_tensor(
                        "base_model.model.mu_net.extra.weight",
                        HostTensor::new(vec![1], vec![0.0]),
                    );
                })
            }),
            vec!["unexpected tensor", "mu_net.extra.weight"],
        ),
        (
            "ranks disagree",
            Box::new(move |p: &Path| {
                edit_tensors(p, |ck| {
                    ck.insert_tensor(a_name, HostTensor::new(vec![3, 8], vec![0.0; 24]));
                })
            }),
            vec!["ranks disagree", "lora_A"],
        ),
        (
            "unknown peft_type",
            Box::new(|p: &Path| edit_config(p, |v| v["peft_type"] = "IA3".into())),
            vec!["peft_type", "IA3"],
        ),
        (
            "NaN weights",
            Box::new(move |p: &Path| {
                edit_tensors(p, |ck| {
                    let t = ck.tensors.get_mut(a_name).unwrap();
                    t.data[0] = f32::NAN;
                })
            }),
            vec!["NaN", a_name],
        ),
        (
            "config not JSON",
            Box::new(|p: &Path| std::fs::write(p.join("adapter_config.json"), "{r: 8").unwrap()),
            vec!["adapter_config.json", "JSON"],
        ),
    ];
    let robot_dir = d.join("robots");
    let robot = morphadapt::sim::generate::write_random(1, 3, &robot_dir)
        .unwrap()
        .remove(0);
    for (what, edit, needles) in cases {
        let dir = d.join(format!("bad-{}", what.replace(' ', "_")));
        copy_dir(&good, &dir);
        edit(&dir);
        let before = std::fs::read(&base).unwrap();
        let merged = d.join("merged.safetensors");
        for args in [
            vec![
                "adapter",
                "merge",
                "--base",
                base.to_str().unwrap(),
                "--adapter",
                dir.to_str().unwrap(),
                "--out",
                merged.to_str().unwrap(),
            ],
            vec![
                "eval",
                "--checkpoint",
                base.to_str().unwrap(),
                "--adapter",
                dir.to_str().unwrap(),
                "--robots",
                robot.to_str().unwrap(),
                "--task",
                "flat",
                "--episodes",
                "1",
                "--device",
                "cpu",
            ],
        ] {
            let (code, err) = morphadapt(&args);
            assert_eq!(code, Some(1), "{what} {}: {err}", args[0]);
            for n in &needles {
                assert!(err.contains(n), "{what} {}: {n:?} not in: {err}", args[0]);
            }
            assert!(!merged.exists(), "{what}: merge wrote its output");
        }
        assert_eq!(std::fs::read(&base).unwrap(), before);
    }
    // unknown keys only warn, as in peft
    let dir = d.join("extra-key");
    copy_dir(&good, &dir);
    edit_config(&dir, |v| v["inference_mode"] = true.into());
    let (code, err) = morphadapt(&["adapter", "info", dir.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("warning") && err.contains("inference_mode"),
        "{err}"
    );
    // prefix adapters cannot be merged
    let d2 = scratch("bad-prefix");
    let (base2, pref) = base_and_adapter(&d2, Task::Flat, &methods()[6]);
    let out = d2.join("m.safetensors");
    let (code, err) = morphadapt(&[
        "adapter",
        "merge",
        "--base",
        base2.to_str().unwrap(),
        "--adapter",
        pref.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1));
    assert!(err.contains("cannot be merged"), "{err}");
    assert!(!out.exists());
    let _ = AdapterDir::load(&good).unwrap();
    std::fs::remove_dir_all(&d).ok();
    std::fs::remove_dir_all(&d2).ok();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

#[test]
fn policy_grad_with_an_adapter_writes_only_the_adapters_tensors() {
    let d = scratch("grad");
    let spec = &methods()[0];
    let (base, dir) = base_and_adapter(&d, Task::Flat, spec);
    let cfg = tiny_cfg(Task::Flat);
    let hb = batch(&cfg, 5);
    let n = hb.bsz;
    let mut f = Checkpoint::new();
    f.insert_tensor(
        "proprioceptive",
        HostTensor::new(vec![n, cfg.proprio_dim()], hb.proprio.clone()),
    );
    f.insert_tensor(
        "obs_padding_mask",
        HostTensor::new(vec![n, cfg.max_limbs], hb.obs_mask.clone()),
    );
    f.insert_tensor(
        "act_padding_mask",
        HostTensor::new(vec![n, cfg.num_actions()], hb.act_mask.clone()),
    );
    f.insert_tensor(
        "act",
        HostTensor::new(vec![n, cfg.num_actions()], hb.act.clone()),
    );
    for (k, v) in [
        ("logp_old", -3.0f32),
        ("val", 0.1),
        ("ret", 0.5),
        ("adv", 1.0),
    ] {
        f.insert_tensor(
            k,
            HostTensor::new(vec![n, 1], (0..n).map(|i| v + 0.1 * i as f32).collect()),
        );
    }
    let batch_file = d.join("batch.safetensors");
    f.save(&batch_file).unwrap();
    let out = d.join("grads.safetensors");
    let (code, err) = morphadapt(&[
        "policy",
        "grad",
        "--checkpoint",
        base.to_str().unwrap(),
        "--adapter",
        dir.to_str().unwrap(),
        "--batch",
        batch_file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--device",
        "cpu",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let g = Checkpoint::load(&out).unwrap();
    let a = AdapterDir::load(&dir).unwrap();
    let names: Vec<String> = g
        .tensors
        .keys()
        .filter(|k| k.starts_with("base_model."))
        .cloned()
        .collect();
    let want: Vec<String> = a
        .tensors
        .tensors
        .keys()
        .map(|k| format!("base_model.model.{k}"))
        .collect();
    assert_eq!(names, want, "gradients for the adapter's tensors only");
    for k in ["loss", "pi_loss", "val_loss"] {
        assert!(g.get(k).is_some(), "{k}");
    }
    assert_eq!(
        g.tensors.len(),
        want.len() + 5,
        "adapter tensors, loss scalars, approx_kl, logp"
    );
    // each in the adapter file's shape (lora_A [r, in], lora_B [out, r])
    for (k, t) in &a.tensors.tensors {
        assert_eq!(
            g.get(&format!("base_model.model.{k}")).unwrap().shape,
            t.shape,
            "{k}"
        );
    }
    // the same gradients as the model gives (the base frozen)
    let b = CpuBackend::new();
    let (mut m, _) = peft::load_with_adapter(&b, &base, Some(&dir)).unwrap();
    m.params_mut()
        .set_trainable_where(|n| n.contains(".lora_"), true);
    let dv = upload(&b, &cfg, &hb);
    let col = |v: f32| {
        b.upload(
            &(0..n).map(|i| v + 0.1 * i as f32).collect::<Vec<_>>(),
            &[n, 1],
        )
    };
    let (lo, vo, ret, adv) = (col(-3.0), col(0.1), col(0.5), col(1.0));
    let pg = m.ppo_grads(
        &b,
        &morphadapt::model::PpoMinibatch {
            obs: dv.obs(),
            act: &dv.act,
            logp_old: &lo,
            val_old: &vo,
            ret: &ret,
            adv: &adv,
        },
        &morphadapt::device::backend::PpoLossConfig::default(),
    );
    for (id, t) in pg.grads.iter() {
        let p = m.params().param(id);
        let got = g.get(&format!("base_model.model.{}", p.name)).unwrap();
        assert_eq!(got.data, p.to_file(t.data.clone()), "{}", p.name);
    }
    std::fs::remove_dir_all(&d).ok();
}
