//! `policy init|forward|grad` on files, their input errors, and `bench train`
//! at a tiny batch (the real sizes are timed by hand, see the report).

use morphadapt::device::select::DeviceArg;
use morphadapt::exp::bench_train::{bench_report, BenchTrainArgs};
use morphadapt::exp::policy_cli::{run_policy, InitArgs, PolicyCmd};
use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::model::Task;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir()
        .join(format!("morphadapt-model-cli-{}", std::process::id()))
        .join(name)
}

fn init(out: &PathBuf) {
    run_policy(PolicyCmd::Init(InitArgs {
        out: out.clone(),
        task: Task::Flat,
        seed: 3,
        hfield_dim: None,
        d_model: Some(8),
        layers: Some(1),
        heads: Some(2),
        ff: Some(16),
        decoder_dims: None,
        hfield_dims: None,
    }))
    .unwrap();
}

fn obs_file(bsz: usize, with_act_mask: bool) -> Checkpoint {
    let mut f = Checkpoint::new();
    let mut om = vec![0.0; bsz * 12];
    om[5..12].iter_mut().for_each(|v| *v = 1.0);
    f.insert_tensor(
        "proprioceptive",
        HostTensor::new(
            vec![bsz, 624],
            (0..bsz * 624).map(|i| (i % 7) as f32 * 0.1).collect(),
        ),
    );
    f.insert_tensor("obs_padding_mask", HostTensor::new(vec![bsz, 12], om));
    if with_act_mask {
        f.insert_tensor(
            "act_padding_mask",
            HostTensor::new(vec![bsz, 24], vec![0.0; bsz * 24]),
        );
    }
    f.insert_tensor("act", HostTensor::new(vec![bsz, 24], vec![0.1; bsz * 24]));
    f
}

#[test]
fn forward_and_grad_write_their_outputs() {
    let ck = tmp("c.safetensors");
    init(&ck);
    let obs = tmp("obs.safetensors");
    let mut f = obs_file(2, true);
    f.save(&obs).unwrap();
    let out = tmp("y.safetensors");
    run_policy(PolicyCmd::Forward {
        adapter: None,
        checkpoint: ck.clone(),
        obs: obs.clone(),
        out: out.clone(),
        device: DeviceArg::Cpu,
    })
    .unwrap();
    let y = Checkpoint::load(&out).unwrap();
    assert_eq!(y.get("mu").unwrap().shape, [2, 24]);
    assert_eq!(y.get("val").unwrap().shape, [2, 1]);
    assert_eq!(y.get("logp").unwrap().shape, [2, 1]);
    for k in ["logp_old", "val", "ret", "adv"] {
        f.insert_tensor(k, HostTensor::new(vec![2, 1], vec![0.3, -0.2]));
    }
    let bt = tmp("bt.safetensors");
    f.save(&bt).unwrap();
    let g = tmp("g.safetensors");
    run_policy(PolicyCmd::Grad {
        adapter: None,
        checkpoint: ck,
        batch: bt,
        out: g.clone(),
        device: DeviceArg::Cpu,
    })
    .unwrap();
    let g = Checkpoint::load(&g).unwrap();
    assert_eq!(g.get("mu_net.pos_embedding.pe").unwrap().shape, [12, 1, 8]);
    assert!(g.get("log_std").is_none(), "log_std is not trained");
    assert!(g.get("loss").unwrap().data[0].is_finite());
    assert!(g
        .get("v_net.transformer_encoder.layers.0.linear1.weight")
        .is_some());
}

#[test]
fn bad_inputs_name_the_file_and_field() {
    let ck = tmp("c2.safetensors");
    init(&ck);
    let obs = tmp("obs_bad.safetensors");
    obs_file(2, false).save(&obs).unwrap();
    let e = run_policy(PolicyCmd::Forward {
        adapter: None,
        checkpoint: ck.clone(),
        obs: obs.clone(),
        out: tmp("never.safetensors"),
        device: DeviceArg::Cpu,
    })
    .unwrap_err();
    let e = format!("{e:#}");
    assert!(
        e.contains("obs_bad.safetensors") && e.contains("act_padding_mask"),
        "{e}"
    );
    // A batch file without the PPO fields.
    let bt = tmp("bt_bad.safetensors");
    obs_file(2, true).save(&bt).unwrap();
    let e = run_policy(PolicyCmd::Grad {
        adapter: None,
        checkpoint: ck,
        batch: bt,
        out: tmp("never2.safetensors"),
        device: DeviceArg::Cpu,
    })
    .unwrap_err();
    let e = format!("{e:#}");
    assert!(
        e.contains("bt_bad.safetensors") && e.contains("logp_old"),
        "{e}"
    );
    assert!(!tmp("never.safetensors").exists());
    // Terrain init without a heightfield length.
    let e = run_policy(PolicyCmd::Init(InitArgs {
        out: tmp("t.safetensors"),
        task: Task::Variable,
        seed: 0,
        hfield_dim: None,
        d_model: None,
        layers: None,
        heads: None,
        ff: None,
        decoder_dims: None,
        hfield_dims: None,
    }))
    .unwrap_err();
    assert!(format!("{e:#}").contains("--hfield-dim"));
}

/// `bench train` at a tiny batch, on the paper-size model or `config`'s.
fn tiny_bench(config: Option<PathBuf>) -> BenchTrainArgs {
    BenchTrainArgs {
        device: DeviceArg::Cpu,
        json: true,
        batch: 4,
        envs: 2,
        iters: 1,
        rollout_iters: 1,
        config,
    }
}

#[test]
fn bench_train_reports_paper_size_figures() {
    let r = bench_report(&tiny_bench(None)).unwrap();
    assert_eq!(r.params, 3_315_611);
    assert!(r.update_samples_per_s > 0.0 && r.update_samples_per_s.is_finite());
    assert!(r.rollout_samples_per_s > 0.0 && r.rollout_samples_per_s.is_finite());
}

#[test]
fn bench_train_times_a_configs_model() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/quick/flat.toml");
    let want = morphadapt::exp::config::Config::load(&path)
        .unwrap()
        .model
        .param_count();
    let r = bench_report(&tiny_bench(Some(path))).unwrap();
    assert_eq!(r.params, want);
    assert_ne!(r.params, 3_315_611);
    let missing = tmp("no-such-config.toml");
    let err = format!(
        "{:#}",
        bench_report(&tiny_bench(Some(missing))).unwrap_err()
    );
    assert!(err.contains("no-such-config.toml"), "{err}");
}
