//! The parameter-efficient methods on the model: what trains (and only
//! that), the trainable counts against their closed forms, the methods that
//! start exactly at the base, gradients of the added tensors against finite
//! differences (cpu and the software adapter), and backward work that
//! follows what trains.

mod model_common;
use model_common::{batch, tiny_cfg, upload, widen_decoders, Counting, Dev};
use morphadapt::device::backend::AdamConfig;
use morphadapt::device::{Backend, TensorLike};
use morphadapt::model::{ActorCritic, Grads, ModelConfig, Task};
use morphadapt::peft::spec::{AdapterKind, EmbedPart, LoraGroup};
use morphadapt::peft::{self, Counts, Method, MethodOptions, MethodSpec};
use morphadapt::reference::CpuBackend;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn spec(method: Method, o: MethodOptions, layers: usize) -> MethodSpec {
    o.resolve(method, layers).unwrap()
}

fn o() -> MethodOptions {
    MethodOptions::default()
}

/// Every method the tests cover, on a model with `n` layers.
fn all_methods(n: usize) -> Vec<(String, MethodSpec)> {
    let last = n - 1;
    let mut v = vec![
        ("e2e".to_string(), spec(Method::E2e, o(), n)),
        ("layers last".into(), spec(Method::Layers, o(), n)),
        (
            "layers 0".into(),
            spec(
                Method::Layers,
                MethodOptions {
                    layers: Some(vec![0]),
                    ..o()
                },
                n,
            ),
        ),
        (
            "embedding embed".into(),
            spec(
                Method::Embedding,
                MethodOptions {
                    embedding: Some(EmbedPart::Embed),
                    ..o()
                },
                n,
            ),
        ),
        (
            "embedding pos".into(),
            spec(
                Method::Embedding,
                MethodOptions {
                    embedding: Some(EmbedPart::Pos),
                    ..o()
                },
                n,
            ),
        ),
        ("decoder".into(), spec(Method::Decoder, o(), n)),
        (
            "lora attn+mlp r2".into(),
            spec(
                Method::Lora,
                MethodOptions {
                    rank: Some(2),
                    ..o()
                },
                n,
            ),
        ),
        (
            "lora mlp layer 0 rslora".into(),
            spec(
                Method::Lora,
                MethodOptions {
                    rank: Some(3),
                    lora_targets: Some(vec![LoraGroup::Mlp]),
                    layers: Some(vec![0]),
                    rslora: true,
                    ..o()
                },
                n,
            ),
        ),
        (
            "adapter residual".into(),
            spec(
                Method::Adapter,
                MethodOptions {
                    adapter_hidden: Some(6),
                    ..o()
                },
                n,
            ),
        ),
        (
            "adapter direct".into(),
            spec(
                Method::Adapter,
                MethodOptions {
                    adapter_hidden: Some(6),
                    adapter_kind: Some(AdapterKind::Direct),
                    ..o()
                },
                n,
            ),
        ),
        (
            "prefix last".into(),
            spec(
                Method::Prefix,
                MethodOptions {
                    prefix_tokens: Some(3),
                    ..o()
                },
                n,
            ),
        ),
        (
            "prefix 0 per-layer".into(),
            spec(
                Method::Prefix,
                MethodOptions {
                    prefix_tokens: Some(2),
                    prefix_layer: Some(0),
                    prefix_per_layer: true,
                    ..o()
                },
                n,
            ),
        ),
        (
            "decoder, critic full".into(),
            spec(
                Method::Decoder,
                MethodOptions {
                    critic: Some(peft::spec::Critic::Full),
                    ..o()
                },
                n,
            ),
        ),
        (
            "prefix gated".into(),
            spec(
                Method::Prefix,
                MethodOptions {
                    prefix_tokens: Some(3),
                    prefix_gate: true,
                    ..o()
                },
                n,
            ),
        ),
        (
            "prefix 0 gated per-layer".into(),
            spec(
                Method::Prefix,
                MethodOptions {
                    prefix_tokens: Some(2),
                    prefix_layer: Some(0),
                    prefix_per_layer: true,
                    prefix_gate: true,
                    ..o()
                },
                n,
            ),
        ),
    ];
    assert!(last < n);
    v.retain(|_| true);
    v
}

fn grads_of<B: Backend>(
    b: &B,
    m: &ActorCritic<B>,
    d: &Dev<B::Tensor>,
    r_mu: &B::Tensor,
    r_val: &B::Tensor,
) -> Grads<B::Tensor> {
    let f = m.forward(b, &d.obs());
    m.backward(b, &d.obs(), &f.cache, r_mu, r_val)
}

struct Fixture<B: Backend> {
    cfg: ModelConfig,
    d: Dev<B::Tensor>,
    r_mu: Vec<f32>,
    r_val: Vec<f32>,
}

fn fixture<B: Backend>(b: &B, task: Task, seed: u64) -> Fixture<B> {
    let cfg = tiny_cfg(task);
    let hb = batch(&cfg, seed + 2);
    let d = upload(b, &cfg, &hb);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 3);
    let mut r = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect() };
    let r_mu = r(hb.bsz * cfg.num_actions());
    let r_val = r(hb.bsz);
    Fixture {
        cfg,
        d,
        r_mu,
        r_val,
    }
}

fn base<B: Backend>(b: &B, cfg: &ModelConfig, seed: u64) -> ActorCritic<B> {
    let mut m = ActorCritic::new(b, cfg.clone(), seed).unwrap();
    widen_decoders(b, &mut m, seed + 1);
    m
}

#[test]
fn each_method_trains_what_it_names_and_nothing_else() {
    let b = CpuBackend::new();
    for task in [Task::Flat, Task::Variable] {
        let fx = fixture(&b, task, 11);
        let n = fx.r_mu.len() / fx.cfg.num_actions();
        let r_mu = b.upload(&fx.r_mu, &[n, fx.cfg.num_actions()]);
        let r_val = b.upload(&fx.r_val, &[n, 1]);
        for (label, s) in all_methods(fx.cfg.layers) {
            let mut m = base(&b, &fx.cfg, 5);
            peft::apply(&b, &mut m, &s, 9, None).unwrap();
            let before: Vec<Vec<f32>> = m.params().iter().map(|p| p.value.data.clone()).collect();
            let adam = AdamConfig {
                lr: 1e-2,
                ..Default::default()
            };
            for _ in 0..3 {
                let g = grads_of(&b, &m, &fx.d, &r_mu, &r_val);
                for (id, p) in m.params().iter().enumerate() {
                    assert_eq!(
                        g.get(id).is_some(),
                        p.trainable,
                        "{task:?} {label}: {} trainable {} but gradient {}",
                        p.name,
                        p.trainable,
                        g.get(id).is_some()
                    );
                }
                m.adam_step(&b, &g, &adam).unwrap();
            }
            let c = Counts::of(&m);
            assert_eq!(m.optimizer_state_bytes(), 8 * c.trainable, "{label}");
            for (p, old) in m.params().iter().zip(&before) {
                if p.trainable {
                    assert_ne!(
                        &p.value.data, old,
                        "{task:?} {label}: {} trains but did not move",
                        p.name
                    );
                } else {
                    assert_eq!(
                        &p.value.data, old,
                        "{task:?} {label}: frozen {} changed",
                        p.name
                    );
                }
            }
            // The trainable set by name.
            let trains = |n: &str| m.params().by_name(n).is_some_and(|p| p.trainable);
            match label.as_str() {
                "e2e" => assert_eq!(c.trainable, c.base - fx.cfg.num_actions()),
                "decoder" => {
                    assert!(trains("mu_net.decoder.0.weight") && trains("v_net.decoder.0.weight"));
                    assert_eq!(
                        trains("mu_net.hfield_encoder.encoder.0.weight"),
                        task != Task::Flat
                    );
                    assert!(!trains("mu_net.limb_embed.weight"));
                }
                "decoder, critic full" => {
                    assert!(
                        trains("v_net.limb_embed.weight") && !trains("mu_net.limb_embed.weight")
                    );
                }
                "embedding pos" => {
                    assert!(
                        trains("mu_net.pos_embedding.pe") && !trains("mu_net.limb_embed.weight")
                    );
                }
                _ => {}
            }
            assert!(!trains("log_std"));
        }
    }
}

/// Trainable counts in closed form, per method, for a model's sizes.
fn closed_form(c: &ModelConfig, label: &str, s: &MethodSpec) -> usize {
    let (d, ff, f, l) = (c.d_model, c.ff, c.limb_obs, c.max_limbs);
    let layer = 4 * d * d + 4 * d + 2 * d * ff + ff + d + 4 * d;
    let nets = 2;
    match s.method {
        Method::E2e => c.param_count() - c.num_actions(),
        Method::Layers => nets * layer * s.layers.len(),
        Method::Embedding => match s.embedding {
            EmbedPart::Embed => nets * (f * d + d),
            EmbedPart::Pos => nets * l * d,
            EmbedPart::Both => nets * (f * d + d + l * d),
        },
        Method::Decoder => (d * c.act_per_limb + c.act_per_limb) + (d + 1),
        Method::Lora => {
            let r = s.rank;
            let mut per = 0;
            if s.lora_targets.contains(&LoraGroup::Attn) {
                per += r * (d + 3 * d) + r * (d + d);
            }
            if s.lora_targets.contains(&LoraGroup::Mlp) {
                per += r * (d + ff) + r * (ff + d);
            }
            nets * per * s.layers.len()
        }
        Method::Adapter => nets * (2 * s.adapter_hidden * f + s.adapter_hidden + f),
        Method::Prefix => {
            let sets = if s.prefix_per_layer {
                c.layers - s.prefix_layer
            } else {
                1
            };
            // a gated prefix: d gains in every layer from K on
            let gains = if s.prefix_gate {
                c.layers - s.prefix_layer
            } else {
                0
            };
            nets * (sets * s.prefix_tokens * d + gains * d)
        }
        _ => panic!("{label}: no closed form"),
    }
}

#[test]
fn trainable_counts_equal_their_closed_forms() {
    let b = CpuBackend::new();
    let quick = ModelConfig {
        d_model: 32,
        layers: 1,
        heads: 2,
        ff: 64,
        ..ModelConfig::default()
    };
    let paper = ModelConfig::default();
    for cfg in [quick, paper] {
        let n = cfg.layers;
        let mut methods: Vec<(String, MethodSpec)> = all_methods(n)
            .into_iter()
            .filter(|(l, _)| l != "decoder, critic full")
            .collect();
        methods.push((
            "lora r8 paper".into(),
            spec(
                Method::Lora,
                MethodOptions {
                    rank: Some(8),
                    ..o()
                },
                n,
            ),
        ));
        methods.push(("adapter 256".into(), spec(Method::Adapter, o(), n)));
        for (label, s) in methods {
            let mut m = ActorCritic::new(&b, cfg.clone(), 0).unwrap();
            peft::apply(&b, &mut m, &s, 0, None).unwrap();
            let c = Counts::of(&m);
            assert_eq!(c.base, cfg.param_count(), "{label}");
            assert_eq!(
                c.trainable,
                closed_form(&cfg, &label, &s),
                "d{} {label}",
                cfg.d_model
            );
            let added = if matches!(s.method, Method::Lora | Method::Adapter | Method::Prefix) {
                c.trainable
            } else {
                0
            };
            assert_eq!(c.all, c.base + added, "{label}");
        }
    }
}

#[test]
fn lora_residual_adapter_and_gated_prefix_start_exactly_at_the_base() {
    let b = CpuBackend::new();
    for task in [Task::Flat, Task::Obstacle] {
        let fx = fixture(&b, task, 21);
        let m0 = base(&b, &fx.cfg, 3);
        let (mu0, v0) = m0.act(&b, &fx.d.obs());
        let n = fx.cfg.layers;
        let starts_at_base = [
            spec(
                Method::Lora,
                MethodOptions {
                    rank: Some(2),
                    layers: Some((0..n).collect()),
                    ..o()
                },
                n,
            ),
            spec(
                Method::Adapter,
                MethodOptions {
                    adapter_hidden: Some(5),
                    ..o()
                },
                n,
            ),
        ];
        // and gated prefixes, whatever their tokens
        let gated: Vec<MethodSpec> = all_methods(n)
            .into_iter()
            .filter(|(l, _)| l.contains("gated"))
            .map(|(_, s)| s)
            .collect();
        assert_eq!(gated.len(), 2);
        for s in starts_at_base.into_iter().chain(gated) {
            let mut m = base(&b, &fx.cfg, 3);
            peft::apply(&b, &mut m, &s, 4, None).unwrap();
            let (mu, v) = m.act(&b, &fx.d.obs());
            assert_eq!(
                mu.data, mu0.data,
                "{task:?} {:?}: mu differs at init",
                s.method
            );
            assert_eq!(
                v.data, v0.data,
                "{task:?} {:?}: val differs at init",
                s.method
            );
        }
        // An ungated prefix or a direct adapter changes the outputs from step 0.
        let mut m = base(&b, &fx.cfg, 3);
        peft::apply(&b, &mut m, &all_methods(n)[10].1, 4, None).unwrap();
        assert_ne!(m.act(&b, &fx.d.obs()).0.data, mu0.data);
    }
}

/// Directional central differences over each trainable tensor, as
/// tests/model_gradients.rs does for the base (f32 forward, eps 2.5e-4,
/// tolerance 2 % of |⟨g, u⟩| plus 2e-3).
fn check_fd<B: Backend>(b: &B, label: &str, task: Task, s: &MethodSpec, seed: u64) {
    let fx = fixture(b, task, seed);
    let mut m = base(b, &fx.cfg, seed);
    peft::apply(b, &mut m, s, seed + 7, None).unwrap();
    // Move the added tensors off their init (LoRA's A = 0, the residual
    // adapter's zero output layer), so every gradient path is exercised.
    // Prefix tokens get the scale of limb tokens: tokens of norm ~0.01
    // make the layer norm they enter very curved, and finite differences
    // then measure curvature, not the gradient.
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 9);
    for i in 0..m.params().len() {
        if m.params().trainable(i) {
            let prefix = m.params().name(i).contains(".prefix.");
            let p = m.params_mut().param_mut(i);
            let shape = p.value.shape().to_vec();
            let old = b.download(&p.value);
            let v: Vec<f32> = old
                .iter()
                .map(|x| {
                    if prefix {
                        rng.gen_range(-1.5..1.5)
                    } else {
                        x + rng.gen_range(-0.05..0.05)
                    }
                })
                .collect();
            p.value = b.upload(&v, &shape);
        }
    }
    let bsz = fx.r_mu.len() / fx.cfg.num_actions();
    let r_mu = b.upload(&fx.r_mu, &[bsz, fx.cfg.num_actions()]);
    let r_val = b.upload(&fx.r_val, &[bsz, 1]);
    let objective = |m: &ActorCritic<B>| -> f64 {
        let (mu, val) = m.act(b, &fx.d.obs());
        let dot = |x: &[f32], r: &[f32]| -> f64 {
            x.iter().zip(r).map(|(a, c)| *a as f64 * *c as f64).sum()
        };
        dot(&b.download(&mu), &fx.r_mu) + dot(&b.download(&val), &fx.r_val)
    };
    let g = grads_of(b, &m, &fx.d, &r_mu, &r_val);
    let ids: Vec<usize> = (0..m.params().len())
        .filter(|&i| m.params().trainable(i))
        .collect();
    assert!(!ids.is_empty());
    let eps = 2.5e-4f32;
    for id in ids {
        let name = m.params().name(id).to_string();
        let gd = b.download(
            g.get(id)
                .unwrap_or_else(|| panic!("{label}: no gradient for {name}")),
        );
        let orig = b.download(m.params().get(id));
        let shape = m.params().get(id).shape().to_vec();
        // A direction may cross a ReLU kink within ±eps (the added tensors
        // drive many pre-activations): up to 4 random directions are tried,
        // and one must agree. A wrong gradient disagrees in every direction
        // (⟨error, u⟩ is of the error's size for random signs u).
        let mut last = String::new();
        let mut passed = false;
        for _try in 0..4 {
            let u: Vec<f32> = (0..orig.len())
                .map(|_| if rng.gen_bool(0.5) { 1.0 } else { -1.0 })
                .collect();
            let analytic: f64 = gd.iter().zip(&u).map(|(a, c)| *a as f64 * *c as f64).sum();
            let mut quotient = |e: f32| {
                let mut at = |sgn: f32| {
                    let v: Vec<f32> = orig.iter().zip(&u).map(|(x, d)| x + sgn * e * d).collect();
                    m.params_mut().param_mut(id).value = b.upload(&v, &shape);
                    objective(&m)
                };
                let (lp, lm) = (at(1.0), at(-1.0));
                (lp - lm) / (2.0 * e as f64)
            };
            let (fd, fd2) = (quotient(eps), quotient(eps / 2.0));
            m.params_mut().param_mut(id).value = b.upload(&orig, &shape);
            let tol = 2e-2 * analytic.abs() + 2e-3;
            if (fd - analytic).abs() <= tol {
                passed = true;
                break;
            }
            last.push_str(&format!(
                "\n  finite difference {fd:.6} (eps/2: {fd2:.6}) vs backward {analytic:.6} (tol {tol:.2e})"
            ));
        }
        assert!(
            passed,
            "{} {task:?} {label} {name}: no direction agrees:{last}",
            b.name()
        );
    }
}

fn fd_methods(n: usize) -> Vec<(String, MethodSpec)> {
    all_methods(n)
        .into_iter()
        .filter(|(l, _)| {
            l.starts_with("lora") || l.starts_with("prefix") || l.starts_with("adapter")
        })
        .collect()
}

#[test]
fn added_tensors_match_finite_differences_on_cpu() {
    let b = CpuBackend::new();
    for (k, (label, s)) in fd_methods(2).iter().enumerate() {
        for task in [Task::Flat, Task::Obstacle] {
            check_fd(&b, label, task, s, 300 + k as u64);
        }
    }
}

#[test]
fn added_tensors_match_finite_differences_on_the_software_adapter() {
    let Some(adapter) = morphadapt::device::select::adapters()
        .into_iter()
        .find(|a| a.get_info().device_type == wgpu::DeviceType::Cpu)
    else {
        panic!("the software adapter (lavapipe) is needed: scripts/test.sh installs it");
    };
    let b = morphadapt::kernels::GpuBackend::new(adapter).unwrap();
    for (k, (label, s)) in fd_methods(2).iter().enumerate() {
        check_fd(&b, label, Task::Flat, s, 400 + k as u64);
    }
}

#[test]
fn backward_work_follows_what_trains() {
    let c = Counting::default();
    let fx = fixture(&c, Task::Flat, 31);
    let bsz = fx.r_mu.len() / fx.cfg.num_actions();
    let r_mu = c.upload(&fx.r_mu, &[bsz, fx.cfg.num_actions()]);
    let r_val = c.upload(&fx.r_val, &[bsz, 1]);
    let n = fx.cfg.layers; // 2: the last is 1
    let run = |s: &MethodSpec| {
        let mut m = base(&c, &fx.cfg, 3);
        peft::apply(&c, &mut m, s, 1, None).unwrap();
        c.reset();
        grads_of(&c, &m, &fx.d, &r_mu, &r_val);
    };
    // Decoder only: never into the transformer.
    run(&spec(Method::Decoder, o(), n));
    assert_eq!(c.count("attention_backward"), 0);
    assert_eq!(c.count("layernorm_backward"), 0);
    assert_eq!(c.count("linear_backward.dx"), 0);
    // The last layer: its attention only, once per net.
    run(&spec(Method::Layers, o(), n));
    assert_eq!(c.count("attention_backward"), 2);
    assert_eq!(c.count("embed_backward"), 0);
    // LoRA in the last layer: no dW of any frozen linear.
    run(&spec(Method::Lora, o(), n));
    assert_eq!(c.count("attention_backward"), 2);
    assert_eq!(c.count("lora_backward"), 8, "4 linears × 2 nets");
    assert_eq!(c.count("linear_backward.dw"), 0);
    // A prefix at the last layer: that layer only.
    run(&spec(Method::Prefix, o(), n));
    assert_eq!(c.count("attention_backward"), 2);
    assert_eq!(c.count("linear_backward.dw"), 0);
    assert_eq!(c.count("embed_backward"), 0);
    // A prefix at layer 0: both layers.
    run(&spec(
        Method::Prefix,
        MethodOptions {
            prefix_layer: Some(0),
            ..o()
        },
        n,
    ));
    assert_eq!(c.count("attention_backward"), 4);
    assert_eq!(c.count("linear_backward.dw"), 0);
    // A gated prefix at the last layer: its two attentions, once per net.
    run(&spec(
        Method::Prefix,
        MethodOptions {
            prefix_gate: true,
            ..o()
        },
        n,
    ));
    assert_eq!(c.count("attention_backward"), 4);
    assert_eq!(c.count("mul_channels_backward"), 2);
    assert_eq!(c.count("embed_backward"), 0);
}

/// On a base without a positional table, no method trains it: it stays zero
/// through training, e2e trains everything else, and the one choice that
/// would train only it (`--embedding pos`) is refused.
#[test]
fn a_base_without_positional_table_keeps_it_zero_under_every_method() {
    let b = CpuBackend::new();
    let mut fx = fixture(&b, Task::Flat, 13);
    fx.cfg.pos_embedding = false;
    let n = fx.r_mu.len() / fx.cfg.num_actions();
    let r_mu = b.upload(&fx.r_mu, &[n, fx.cfg.num_actions()]);
    let r_val = b.upload(&fx.r_val, &[n, 1]);
    let adam = AdamConfig {
        lr: 1e-2,
        ..Default::default()
    };
    let tables = ["mu_net.pos_embedding.pe", "v_net.pos_embedding.pe"];
    for (label, s) in all_methods(fx.cfg.layers) {
        let mut m = base(&b, &fx.cfg, 5);
        if label == "embedding pos" {
            let e = peft::apply(&b, &mut m, &s, 9, None).unwrap_err();
            assert!(e.to_string().contains("pos_embedding = false"), "{e}");
            continue;
        }
        peft::apply(&b, &mut m, &s, 9, None).unwrap();
        for _ in 0..2 {
            let g = grads_of(&b, &m, &fx.d, &r_mu, &r_val);
            m.adam_step(&b, &g, &adam).unwrap();
        }
        for t in tables {
            let p = m.params().by_name(t).unwrap();
            assert!(!p.trainable, "{label}: {t} trains");
            assert!(p.value.data.iter().all(|&v| v == 0.0), "{label}: {t} moved");
        }
        if label == "e2e" {
            let c = Counts::of(&m);
            let pe = 2 * fx.cfg.max_limbs * fx.cfg.d_model;
            assert_eq!(c.trainable, c.base - fx.cfg.num_actions() - pe);
        }
    }
}
