//! Checkpoints: round trip, Metamorph layout, mismatches named, Adam state.

mod model_common;
use model_common::{batch, tiny_cfg, upload, widen_decoders};
use morphadapt::device::backend::AdamConfig;
use morphadapt::device::{Backend, TensorLike};
use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::model::{ActorCritic, ModelConfig, PpoMinibatch, Task};
use morphadapt::reference::CpuBackend;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir()
        .join(format!("morphadapt-model-ckpt-{}", std::process::id()))
        .join(name)
}

#[test]
fn save_load_gives_identical_forward() {
    let b = CpuBackend::new();
    for task in [Task::Flat, Task::Obstacle] {
        let cfg = tiny_cfg(task);
        let mut m = ActorCritic::new(&b, cfg.clone(), 3).unwrap();
        widen_decoders(&b, &mut m, 4);
        let path = tmp(&format!("rt-{task:?}.safetensors"));
        let mut ck = m.to_checkpoint(&b);
        ck.insert_tensor("obs_rms.mean", HostTensor::new(vec![2], vec![1.5, -2.0]));
        ck.set_metadata("iteration", "17");
        ck.save(&path).unwrap();
        let (m2, ck2) = ActorCritic::<CpuBackend>::load(&b, &path).unwrap();
        assert_eq!(m2.config(), &cfg);
        assert_eq!(ck2.meta("nhead"), Some("2"));
        assert_eq!(ck2.meta("iteration"), Some("17"));
        assert_eq!(ck2.get("obs_rms.mean").unwrap().data, vec![1.5, -2.0]);
        assert_eq!(ck2.get("mu_net.pos_embedding.pe").unwrap().shape, [4, 1, 8]);
        let hb = batch(&cfg, 9);
        let d = upload(&b, &cfg, &hb);
        let (mu1, v1) = m.act(&b, &d.obs());
        let (mu2, v2) = m2.act(&b, &d.obs());
        assert_eq!(b.download(&mu1), b.download(&mu2));
        assert_eq!(b.download(&v1), b.download(&v2));
    }
}

fn expect_err(ck: &Checkpoint, needles: &[&str]) {
    let b = CpuBackend::new();
    let e = match ActorCritic::<CpuBackend>::from_checkpoint(&b, ck) {
        Ok(_) => panic!("loading should fail ({needles:?})"),
        Err(e) => format!("{e:#}"),
    };
    for n in needles {
        assert!(e.contains(n), "error {e:?} should name {n:?}");
    }
}

#[test]
fn mismatched_checkpoints_name_file_and_key() {
    let b = CpuBackend::new();
    let m = ActorCritic::new(&b, tiny_cfg(Task::Variable), 0).unwrap();
    let path = tmp("good.safetensors");
    m.save(&b, &path).unwrap();
    let good = Checkpoint::load(&path).unwrap();
    let file = "good.safetensors";

    let key = "v_net.transformer_encoder.layers.1.self_attn.out_proj.bias";
    let mut c = good.clone();
    c.tensors.remove(key);
    expect_err(&c, &[file, key, "missing"]);

    let key = "mu_net.transformer_encoder.layers.0.linear2.weight";
    let mut c = good.clone();
    c.insert_tensor(key, HostTensor::new(vec![8, 15], vec![0.0; 120]));
    expect_err(&c, &[file, key, "[8, 15]"]);

    let key = "v_net.decoder.4.weight";
    let mut c = good.clone();
    c.insert_tensor(key, HostTensor::new(vec![1, 6], vec![0.0; 6]));
    expect_err(&c, &[file, key, "unexpected"]);

    let mut c = good.clone();
    c.tensors.remove("log_std");
    expect_err(&c, &[file, "log_std"]);

    let mut c = good.clone();
    c.set_metadata("nhead", "3");
    expect_err(&c, &[file, "heads"]);

    let mut c = good.clone();
    c.set_metadata("nhead", "4");
    let m4 = ActorCritic::<CpuBackend>::from_checkpoint(&b, &c).unwrap();
    assert_eq!(m4.config().heads, 4);

    // Not a safetensors file at all.
    let bad = tmp("bad.safetensors");
    std::fs::write(&bad, b"not a checkpoint").unwrap();
    let e = format!(
        "{:#}",
        ActorCritic::<CpuBackend>::load(&b, &bad).err().unwrap()
    );
    assert!(e.contains("bad.safetensors"), "{e}");
}

#[test]
fn layer_count_and_decoder_depth_come_from_keys() {
    let b = CpuBackend::new();
    let mut cfg = tiny_cfg(Task::Obstacle);
    cfg.layers = 3;
    cfg.decoder_dims = vec![5, 4, 3];
    cfg.hfield_dims = vec![9];
    let m = ActorCritic::new(&b, cfg.clone(), 0).unwrap();
    let mut ck = m.to_checkpoint(&b);
    ck.metadata.clear(); // a Metamorph export may carry no metadata at all
    let m2 = ActorCritic::<CpuBackend>::from_checkpoint(&b, &ck).unwrap();
    assert_eq!(m2.config(), &cfg);
}

#[test]
fn adam_state_round_trips() {
    let b = CpuBackend::new();
    let cfg = tiny_cfg(Task::Flat);
    let mut m = ActorCritic::new(&b, cfg.clone(), 1).unwrap();
    widen_decoders(&b, &mut m, 2);
    let hb = batch(&cfg, 3);
    let d = upload(&b, &cfg, &hb);
    let col = |v: f32| b.upload(&[v, -v, 0.5 * v], &[3, 1]);
    let (lo, vo, ret, adv) = (col(-5.0), col(0.1), col(1.0), col(1.0));
    let step = |m: &mut ActorCritic<CpuBackend>| {
        let mb = PpoMinibatch {
            obs: d.obs(),
            act: &d.act,
            logp_old: &lo,
            val_old: &vo,
            ret: &ret,
            adv: &adv,
        };
        let g = m.ppo_grads(&b, &mb, &Default::default());
        m.adam_step(&b, &g.grads, &AdamConfig::default()).unwrap();
    };
    step(&mut m);
    let mut ck = m.to_checkpoint(&b);
    m.adam_to_checkpoint(&b, &mut ck);
    let path = tmp("adam.safetensors");
    ck.save(&path).unwrap();
    let (mut m2, ck2) = ActorCritic::<CpuBackend>::load(&b, &path).unwrap();
    m2.adam_from_checkpoint(&b, &ck2).unwrap();
    assert_eq!(m2.adam_steps(), 1);
    step(&mut m);
    step(&mut m2);
    for (p, q) in m.params().iter().zip(m2.params().iter()) {
        assert_eq!(b.download(&p.value), b.download(&q.value), "{}", p.name);
        assert_eq!(p.value.shape(), q.value.shape());
    }
}

/// A model without a positional table (`pos_embedding = false`) saves a zero
/// table, and a zero table loads as that model; tables that disagree
/// between the nets are an error naming the tensor.
#[test]
fn a_zero_positional_table_loads_as_a_model_without_one() {
    let b = CpuBackend::new();
    let cfg = ModelConfig {
        pos_embedding: false,
        ..tiny_cfg(Task::Flat)
    };
    let m = ActorCritic::new(&b, cfg.clone(), 3).unwrap();
    let ck = m.to_checkpoint(&b);
    for net in ["mu_net", "v_net"] {
        let pe = ck.get(&format!("{net}.pos_embedding.pe")).unwrap();
        assert!(pe.data.iter().all(|&v| v == 0.0), "{net}: table not zero");
    }
    let m2 = ActorCritic::<CpuBackend>::from_checkpoint(&b, &ck).unwrap();
    assert_eq!(m2.config(), &cfg);
    let pe = m2.params().by_name("mu_net.pos_embedding.pe").unwrap();
    assert!(pe.fixed && !pe.trainable);
    // The same seed with a learnt table: every other tensor is equal.
    let learnt = ActorCritic::new(&b, tiny_cfg(Task::Flat), 3).unwrap();
    let lk = learnt.to_checkpoint(&b);
    assert!(
        ActorCritic::<CpuBackend>::from_checkpoint(&b, &lk)
            .unwrap()
            .config()
            .pos_embedding
    );
    for (name, t) in &lk.tensors {
        if !name.ends_with("pos_embedding.pe") {
            assert_eq!(ck.get(name).unwrap().data, t.data, "{name}");
        }
    }
    let mut mixed = ck.clone();
    mixed.insert_tensor(
        "v_net.pos_embedding.pe",
        lk.get("v_net.pos_embedding.pe").unwrap().clone(),
    );
    expect_err(&mixed, &["v_net.pos_embedding.pe", "not all zero"]);
}
