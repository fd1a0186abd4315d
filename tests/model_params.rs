//! Parameter registry: the paper-size count, Metamorph's names and shapes, init.

mod model_common;
use model_common::tiny_cfg;
use morphadapt::device::{Backend, TensorLike};
use morphadapt::model::{ActorCritic, ModelConfig, Task};
use morphadapt::reference::CpuBackend;

#[test]
fn paper_size_flat_count() {
    // Per transformer: embed 52·128+128, pe 12·128, per layer
    // (3·128²+3·128) + (128²+128) + (128·1024+1024) + (1024·128+128) + 4·128,
    // decoder 128·out+out; plus log_std 24.
    let per_layer = (3 * 128 * 128 + 3 * 128)
        + (128 * 128 + 128)
        + (128 * 1024 + 1024)
        + (1024 * 128 + 128)
        + 4 * 128;
    let trunk = 52 * 128 + 128 + 12 * 128 + 5 * per_layer;
    let expect = (trunk + 128 * 2 + 2) + (trunk + 128 + 1) + 24;
    assert_eq!(expect, 3_315_611);
    let cfg = ModelConfig::default();
    assert_eq!(cfg.param_count(), expect);
    let b = CpuBackend::new();
    let m = ActorCritic::new(&b, cfg, 0).unwrap();
    assert_eq!(m.params().numel(), expect);
    assert_eq!(
        m.params().trainable_numel(),
        expect - 24,
        "log_std is frozen"
    );
}

#[test]
fn terrain_count_matches_formula() {
    let b = CpuBackend::new();
    for task in [Task::Variable, Task::Obstacle] {
        let cfg = ModelConfig::for_task(task, 40).unwrap();
        let m = ActorCritic::new(&b, cfg.clone(), 0).unwrap();
        assert_eq!(m.params().numel(), cfg.param_count(), "{task:?}");
    }
}

#[test]
fn metamorph_names_and_shapes() {
    let b = CpuBackend::new();
    let cfg = ModelConfig::for_task(Task::Obstacle, 40).unwrap();
    let m = ActorCritic::new(&b, cfg, 0).unwrap();
    let shape = |n: &str| {
        m.params()
            .by_name(n)
            .unwrap_or_else(|| panic!("no parameter {n}"))
            .value
            .shape()
            .to_vec()
    };
    for net in ["mu_net", "v_net"] {
        assert_eq!(shape(&format!("{net}.limb_embed.weight")), [128, 52]);
        assert_eq!(shape(&format!("{net}.pos_embedding.pe")), [12, 128]);
        let pe = m
            .params()
            .by_name(&format!("{net}.pos_embedding.pe"))
            .unwrap();
        assert_eq!(pe.file_shape.as_deref(), Some(&[12, 1, 128][..]));
        let l = format!("{net}.transformer_encoder.layers.4.");
        assert_eq!(shape(&format!("{l}self_attn.in_proj_weight")), [384, 128]);
        assert_eq!(shape(&format!("{l}self_attn.in_proj_bias")), [384]);
        assert_eq!(shape(&format!("{l}self_attn.out_proj.weight")), [128, 128]);
        assert_eq!(shape(&format!("{l}linear1.weight")), [1024, 128]);
        assert_eq!(shape(&format!("{l}linear2.weight")), [128, 1024]);
        assert_eq!(shape(&format!("{l}norm2.bias")), [128]);
        assert_eq!(
            shape(&format!("{net}.hfield_encoder.encoder.0.weight")),
            [64, 40]
        );
        assert_eq!(
            shape(&format!("{net}.hfield_encoder.encoder.2.weight")),
            [64, 64]
        );
        assert_eq!(shape(&format!("{net}.decoder.0.weight")), [64, 192]);
        assert_eq!(shape(&format!("{net}.decoder.2.weight")), [64, 64]);
    }
    assert_eq!(shape("mu_net.decoder.4.weight"), [2, 64]);
    assert_eq!(shape("v_net.decoder.4.weight"), [1, 64]);
    assert_eq!(shape("log_std"), [1, 24]);
    assert!(m
        .params()
        .by_name("mu_net.transformer_encoder.layers.5.linear1.weight")
        .is_none());
}

#[test]
fn init_follows_metamorph_and_is_seeded() {
    let b = CpuBackend::new();
    let m = ActorCritic::new(&b, ModelConfig::default(), 5).unwrap();
    let get = |n: &str| b.download(&m.params().by_name(n).unwrap().value);
    let maxabs = |v: &[f32]| v.iter().fold(0f32, |a, x| a.max(x.abs()));
    let w = get("mu_net.limb_embed.weight");
    assert!(maxabs(&w) <= 0.1 && maxabs(&w) > 0.09);
    let dec = get("v_net.decoder.0.weight");
    assert!(maxabs(&dec) <= 0.01 && maxabs(&dec) > 0.009);
    assert!(get("v_net.decoder.0.bias").iter().all(|&x| x == 0.0));
    let l = "mu_net.transformer_encoder.layers.0.";
    assert!(get(&format!("{l}self_attn.in_proj_bias"))
        .iter()
        .all(|&x| x == 0.0));
    assert!(get(&format!("{l}self_attn.out_proj.bias"))
        .iter()
        .all(|&x| x == 0.0));
    let xav = (6.0f32 / (128.0 + 384.0)).sqrt();
    assert!(maxabs(&get(&format!("{l}self_attn.in_proj_weight"))) <= xav);
    let kaiming = 1.0 / 128f32.sqrt();
    let l1 = get(&format!("{l}linear1.weight"));
    assert!(maxabs(&l1) <= kaiming && maxabs(&l1) > 0.9 * kaiming);
    assert!(get(&format!("{l}norm1.weight")).iter().all(|&x| x == 1.0));
    let pe = get("mu_net.pos_embedding.pe");
    let var = pe.iter().map(|x| x * x).sum::<f32>() / pe.len() as f32;
    assert!((var - 1.0).abs() < 0.15, "pe ~ N(0,1), var {var}");
    let ls = get("log_std");
    assert!(ls.iter().all(|&x| (x - 0.9f32.ln()).abs() < 1e-7));
    // Same seed, same numbers; another seed, others.
    let m2 = ActorCritic::new(&b, ModelConfig::default(), 5).unwrap();
    let m3 = ActorCritic::new(&b, ModelConfig::default(), 6).unwrap();
    let n = "v_net.transformer_encoder.layers.3.linear2.weight";
    let v2 = b.download(&m2.params().by_name(n).unwrap().value);
    let v3 = b.download(&m3.params().by_name(n).unwrap().value);
    assert_eq!(get(n), v2);
    assert_ne!(get(n), v3);
}

#[test]
fn bad_configs_are_errors() {
    let b = CpuBackend::new();
    let mut c = tiny_cfg(Task::Flat);
    c.heads = 3;
    assert!(ActorCritic::new(&b, c, 0).is_err());
    let mut c = tiny_cfg(Task::Flat);
    c.layers = 0;
    assert!(ActorCritic::new(&b, c, 0).is_err());
}
