//! Non-finite updates through the binary, from a real input: a learning
//! rate far too large. `ppo.lr = 1e30` makes the first Adam step's weights
//! about 1e29, finite, and every forward pass after it overflows (a NaN
//! loss): those updates are skipped and counted, and the third in a row
//! stops the run with exit 1. `ppo.lr = 1e300` is an infinity as the f32 the
//! optimiser uses: the first step makes the weights themselves non-finite,
//! and the checkpoint after it is refused, naming the tensor, with nothing
//! of it written (no checkpoint, no adapter).

mod run_common;
use morphadapt::model::checkpoint::Checkpoint;
use morphadapt::model::Task;
use run_common::{s, small_base, standing_robot, Tiny};
use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "morphadapt-nonfinite-{name}-{}",
        std::process::id()
    ));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One Adam step per iteration (one epoch, the minibatch is the rollout),
/// a checkpoint after every iteration, six iterations.
fn config(dir: &Path, lr: &str) -> PathBuf {
    let p = dir.join("cfg.toml");
    let tiny = Tiny {
        seed: 3,
        num_robots: None,
        num_envs: 2,
        timesteps: 16,
        total_env_steps: 192,
        epochs: 1,
        minibatch: 32,
        checkpoint_every: Some(1),
    };
    let text = tiny.toml().replace("lr = 1e-3", &format!("lr = {lr}"));
    std::fs::write(&p, text).unwrap();
    p
}

fn rows(run: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn overflowing_updates_are_skipped_counted_and_stop_the_run_at_the_third() {
    let d = scratch("skip");
    morphadapt::sim::generate::write_random(2, 11, &d.join("robots")).unwrap();
    let run = d.join("run");
    let o = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["pretrain", "--config", s(&config(&d, "1e30"))])
        .args([
            "--robots",
            s(&d.join("robots")),
            "--out",
            s(&run),
            "--device",
            "cpu",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("iteration 4: 3 PPO updates in a row had a non-finite loss or gradient"),
        "{err}"
    );
    // iteration 1 stepped; 2 and 3 skipped their one update each
    let r = rows(&run);
    let counts: Vec<u64> = r
        .iter()
        .map(|x| x["nonfinite_updates"].as_u64().unwrap())
        .collect();
    assert_eq!(counts, [0, 1, 1], "{r:?}");
    // every checkpoint written loads (finite), and none after the stop
    for i in 1..=3 {
        let p = run.join(format!("checkpoints/iter_{i:06}.safetensors"));
        Checkpoint::load(&p).unwrap();
    }
    assert!(!run.join("checkpoints/iter_000004.safetensors").exists());
    assert!(!run.join("checkpoints/final.safetensors").exists());
    // the skipped updates left the weights as iteration 1 made them
    let (a, b) = (
        Checkpoint::load(&run.join("checkpoints/iter_000001.safetensors")).unwrap(),
        Checkpoint::load(&run.join("checkpoints/iter_000003.safetensors")).unwrap(),
    );
    for (k, t) in &a.tensors {
        if !k.starts_with("obs_rms") {
            assert_eq!(&b.tensors[k], t, "{k} changed in a skipped update");
        }
    }
    assert_eq!(a.metadata["adam.step"], "1");
    assert_eq!(b.metadata["adam.step"], "1", "no Adam step counted");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn weights_made_non_finite_are_never_checkpointed() {
    let d = scratch("nan");
    let base = small_base(&d.join("base.safetensors"), Task::Flat, 2);
    let robot = standing_robot(&d);
    let cfg = d.join("ft.toml");
    std::fs::write(
        &cfg,
        "seed = 4\n[env]\ntask = \"flat\"\n[ppo]\nnum_envs = 2\ntimesteps = 16\n\
         total_env_steps = 96\nepochs = 1\nminibatch = 32\nlr = 1e300\n[run]\ncheckpoint_every = 1\n",
    )
    .unwrap();
    let run = d.join("run");
    let o = Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(["finetune", "--base", s(&base), "--robot", s(&robot)])
        .args(["--config", s(&cfg), "--method", "lora", "--rank", "2"])
        .args(["--out", s(&run), "--device", "cpu", "--eval-episodes", "2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let ck = run.join("checkpoints/iter_000001.safetensors");
    assert!(
        err.contains(&format!("refusing to write {}: tensor ", ck.display()))
            && err.contains("lora_"),
        "{err}"
    );
    assert!(!ck.exists());
    assert!(!run.join("adapter/iter_000001").exists());
    // the init checkpoint and adapter stay as they were written
    Checkpoint::load(&run.join("checkpoints/init.safetensors")).unwrap();
    assert!(run.join("adapter/init/adapter_model.safetensors").is_file());
    std::fs::remove_dir_all(&d).ok();
}
