//! `pretrain --resume` goes on bit for bit: a run that crashes in its third
//! iteration (after iter_000002 was written) and is resumed to the end
//! gives the same metrics rows (timing apart) and the same final checkpoint
//! (every tensor, byte string and metadata value) as a run never stopped.
//! On the real physics env (generated robots) and on the toy env. A resume
//! from the same checkpoint with its environment state removed (the older
//! format) must differ, which shows the comparison can fail; eval still
//! reads such a checkpoint.

mod run_common;
use anyhow::{bail, Result};
use morphadapt::exp::eval::eval;
use morphadapt::exp::metrics::read_rows;
use morphadapt::exp::pretrain::{pretrain, EnvFactory, PretrainOptions, RunLayout};
use morphadapt::model::checkpoint::Checkpoint;
use morphadapt::rl::env_api::{ObsBatch, StepOut, VecEnvApi};
use morphadapt::rl::physics_env::PhysicsFactory;
use morphadapt::rl::state_io::{BLOB_ENV_STATE, BLOB_PENDING_OBS};
use morphadapt::rl::toy_env::ToyFactory;
use morphadapt::sim::physics_params::PhysicsParams;
use run_common::{eval_opts, pretrain_opts, Tiny};
use std::path::{Path, PathBuf};

/// An env that fails its step number `crash_at` (counted from 0) as a
/// killed process would stop: whatever was written before stays.
struct CrashEnv<E> {
    inner: E,
    left: usize,
}

impl<E: VecEnvApi> VecEnvApi for CrashEnv<E> {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    fn num_robots(&self) -> usize {
        self.inner.num_robots()
    }
    fn observe(&self) -> ObsBatch {
        self.inner.observe()
    }
    fn step(&mut self, act: &[f32]) -> Result<StepOut> {
        if self.left == 0 {
            bail!("simulated crash");
        }
        self.left -= 1;
        self.inner.step(act)
    }
    fn set_robot_weights(&mut self, w: &[f64]) -> Result<()> {
        self.inner.set_robot_weights(w)
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        self.inner.save_state()
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        self.inner.load_state(bytes)
    }
}

struct CrashFactory<'a, F> {
    inner: &'a F,
    crash_at: usize,
}

impl<F: EnvFactory> EnvFactory for CrashFactory<'_, F> {
    type Env = CrashEnv<F::Env>;
    fn make(
        &self,
        robots: &[PathBuf],
        task: &str,
        n: usize,
        seed: u64,
        physics: &PhysicsParams,
    ) -> Result<Self::Env> {
        Ok(CrashEnv {
            inner: self.inner.make(robots, task, n, seed, physics)?,
            left: self.crash_at,
        })
    }
}

fn opts(d: &Path, out: &str) -> PretrainOptions {
    pretrain_opts(d, &d.join(out))
}

fn resume_opts(d: &Path, out: &str) -> PretrainOptions {
    PretrainOptions {
        config: None,
        robots: None,
        resume: true,
        ..opts(d, out)
    }
}

/// The rows as written, each line up to its timing fields (text, so that a
/// float that did not survive a re-read on resume shows up).
fn rows(d: &Path, out: &str) -> Vec<String> {
    let p = RunLayout::new(&d.join(out)).metrics();
    let n = read_rows(&p).unwrap().len();
    let lines: Vec<String> = std::fs::read_to_string(&p)
        .unwrap()
        .lines()
        .map(|l| {
            let cut = l.find(",\"fps\":").expect("a row with its timing fields");
            l[..cut].to_string()
        })
        .collect();
    assert_eq!(lines.len(), n);
    lines
}

/// Every entry of two checkpoints, f32 tensors compared by their bits.
fn assert_same_checkpoint(a: &Path, b: &Path) {
    let (a, b) = (Checkpoint::load(a).unwrap(), Checkpoint::load(b).unwrap());
    assert_eq!(
        a.tensors.keys().collect::<Vec<_>>(),
        b.tensors.keys().collect::<Vec<_>>()
    );
    for (k, ta) in &a.tensors {
        let tb = &b.tensors[k];
        assert_eq!(ta.shape, tb.shape, "{k}");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert!(bits(&ta.data) == bits(&tb.data), "tensor {k} differs");
    }
    assert!(a.blobs == b.blobs, "saved environment state differs");
    assert_eq!(a.metadata, b.metadata);
}

/// Drops the environment state from a checkpoint, as the previous format
/// wrote it.
fn strip_env_state(p: &Path) {
    let mut ck = Checkpoint::load(p).unwrap();
    assert!(ck.blobs.remove(BLOB_ENV_STATE).is_some());
    assert!(ck.blobs.remove(BLOB_PENDING_OBS).is_some());
    ck.save(p).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let dst = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// The uninterrupted run "a", the crashed-and-resumed run "b", and "c":
/// b's crashed state resumed after stripping the env state.
fn crash_and_resume<F: EnvFactory>(d: &Path, factory: &F, steps_per_iter: usize) {
    pretrain(&opts(d, "a"), factory).unwrap();
    let a = rows(d, "a");
    assert_eq!(a.len(), 4);

    let crash = CrashFactory {
        inner: factory,
        crash_at: 2 * steps_per_iter + steps_per_iter / 2,
    };
    let e = pretrain(&opts(d, "b"), &crash).unwrap_err();
    assert!(format!("{e:#}").contains("simulated crash"), "{e:#}");
    let lb = RunLayout::new(&d.join("b"));
    assert_eq!(rows(d, "b"), a[..2].to_vec());
    assert!(lb.iter(2).exists() && !lb.final_().exists());
    assert_eq!(lb.latest_checkpoint().unwrap().unwrap().1, 2);
    copy_dir(&d.join("b"), &d.join("c"));

    pretrain(&resume_opts(d, "b"), factory).unwrap();
    assert_eq!(
        rows(d, "b"),
        a,
        "resumed rows differ from the uninterrupted run"
    );
    let la = RunLayout::new(&d.join("a"));
    assert_same_checkpoint(&la.final_(), &lb.final_());

    // the same resume without the environment state: a different run
    strip_env_state(&RunLayout::new(&d.join("c")).iter(2));
    pretrain(&resume_opts(d, "c"), factory).unwrap();
    let c = rows(d, "c");
    assert_eq!(c.len(), 4);
    assert_eq!(c[..2], a[..2]);
    assert_ne!(c[2..], a[2..], "a resume without env state cannot match");
}

/// The tiny run this file's tests train.
fn tiny() -> String {
    Tiny {
        seed: 5,
        num_robots: Some(2),
        num_envs: 3,
        timesteps: 16,
        total_env_steps: 192,
        epochs: 2,
        minibatch: 24,
        checkpoint_every: Some(1),
    }
    .toml()
}

#[test]
fn physics_run_resumed_after_a_crash_matches_the_uninterrupted_run() {
    let d = std::env::temp_dir().join(format!("morphadapt-ptexact-phys-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    morphadapt::sim::generate::write_random(2, 11, &d.join("robots")).unwrap();
    std::fs::write(d.join("cfg.toml"), tiny()).unwrap();
    crash_and_resume(&d, &PhysicsFactory, 16);

    // eval reads a checkpoint without env state (the previous format)
    let old = RunLayout::new(&d.join("c")).iter(2);
    let rep = eval(&eval_opts(&old, 1, 0), &PhysicsFactory).unwrap();
    assert_eq!(rep.robots.len(), 2);
    assert!(rep.mean_return.is_finite());
    std::fs::remove_dir_all(&d).ok();
}

/// The toy run (three robots, episodes of 7 steps).
fn toy_cfg() -> String {
    Tiny {
        seed: 8,
        num_robots: None,
        num_envs: 4,
        timesteps: 12,
        total_env_steps: 192,
        epochs: 2,
        minibatch: 16,
        checkpoint_every: Some(1),
    }
    .toml()
}

/// A scratch directory with three toy robots and `cfg` as cfg.toml.
fn toy_dir(name: &str, cfg: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-ptexact-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(d.join("robots")).unwrap();
    for i in 0..3 {
        std::fs::write(d.join("robots").join(format!("r{i}.xml")), "<mujoco/>").unwrap();
    }
    std::fs::write(d.join("cfg.toml"), cfg).unwrap();
    d
}

#[test]
fn toy_run_resumed_after_a_crash_matches_the_uninterrupted_run() {
    let d = toy_dir("toy", &toy_cfg());
    // episodes of 7 steps end inside every iteration and across its end
    crash_and_resume(&d, &ToyFactory { episode_steps: 7 }, 12);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_run_resumed_inside_its_critic_warmup_matches_the_uninterrupted_run() {
    // the checkpoint it resumes from (iteration 2 of 4) has no Adam moments
    // for the actor yet, which joins at iteration 4
    let cfg = toy_cfg().replace("lr = 1e-3", "lr = 1e-3\ncritic_warmup_iters = 3");
    let d = toy_dir("warm", &cfg);
    crash_and_resume(&d, &ToyFactory { episode_steps: 7 }, 12);
    let ck = Checkpoint::load(&RunLayout::new(&d.join("b")).iter(2)).unwrap();
    assert!(ck.tensors.keys().any(|k| k.starts_with("adam.m.v_net.")));
    assert!(
        !ck.tensors.keys().any(|k| k.starts_with("adam.m.mu_net.")),
        "the actor stepped in the warm-up"
    );
    std::fs::remove_dir_all(&d).ok();
}
