//! `morphadapt bench train`: the paper-size flat model on one device; one PPO
//! minibatch (forward + backward + Adam) and one rollout forward, in samples/s.

use super::policy_cli::{on_device, BackendJob};
use crate::device::backend::{AdamConfig, PpoLossConfig};
use crate::device::select::DeviceArg;
use crate::device::Backend;
use crate::model::{ActorCritic, ModelConfig, ObsBatch, PpoMinibatch};
use crate::peft::MethodSpec;
use anyhow::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchTrainArgs {
    #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
    pub device: DeviceArg,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// PPO minibatch size (Metamorph: 5120).
    #[arg(long, default_value_t = 5120)]
    pub batch: usize,
    /// Environments of the rollout forward (Metamorph: 32).
    #[arg(long, default_value_t = 32)]
    pub envs: usize,
    /// Timed update steps (after one untimed warm-up).
    #[arg(long, default_value_t = 3)]
    pub iters: usize,
    /// Timed rollout forwards (after one untimed warm-up).
    #[arg(long, default_value_t = 50)]
    pub rollout_iters: usize,
    /// Time this pretrain config's model instead of the paper-size one
    /// (its [model] table; --batch and --envs still set the shapes).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
}

#[derive(Serialize, Debug)]
pub struct BenchReport {
    pub update_samples_per_s: f64,
    pub rollout_samples_per_s: f64,
    pub params: usize,
    pub device: String,
    pub threads: usize,
    pub batch: usize,
    pub envs: usize,
    pub update_s: f64,
    pub rollout_s: f64,
}

/// Padded host observations: limb counts drawn in 3..=max_limbs, padded
/// slots zero, second joint slots padded at random.
pub struct HostObs {
    pub proprio: Vec<f32>,
    pub obs_mask: Vec<f32>,
    pub act_mask: Vec<f32>,
}

pub fn random_obs(cfg: &ModelConfig, bsz: usize, rng: &mut ChaCha8Rng) -> HostObs {
    let (l, f, k) = (cfg.max_limbs, cfg.limb_obs, cfg.act_per_limb);
    let mut proprio = vec![0.0f32; bsz * l * f];
    let mut obs_mask = vec![1.0f32; bsz * l];
    let mut act_mask = vec![1.0f32; bsz * l * k];
    for i in 0..bsz {
        let n = rng.gen_range(3.min(l)..=l);
        for j in 0..n {
            obs_mask[i * l + j] = 0.0;
            for a in 0..k {
                if a == 0 || rng.gen_bool(0.6) {
                    act_mask[(i * l + j) * k + a] = 0.0;
                }
            }
            for v in &mut proprio[(i * l + j) * f..(i * l + j + 1) * f] {
                *v = rng.gen_range(-1.0..1.0);
            }
        }
    }
    HostObs {
        proprio,
        obs_mask,
        act_mask,
    }
}

/// Runs the benchmark and returns its figures.
pub fn bench_report(a: &BenchTrainArgs) -> Result<BenchReport> {
    on_device(a.device, Bench { a, spec: None }).map(|(r, _)| r)
}

/// The benchmark with a PEFT method applied to the model first (the
/// model's weights are a fresh init: speed does not depend on them);
/// also returns the trainable count and the bytes of Adam's state.
pub fn bench_method(a: &BenchTrainArgs, spec: &MethodSpec) -> Result<(BenchReport, MethodCost)> {
    on_device(
        a.device,
        Bench {
            a,
            spec: Some(spec),
        },
    )
    .map(|(r, c)| (r, c.expect("a method was applied")))
}

/// What a method trains and keeps.
#[derive(Serialize, Debug, Clone, Copy)]
pub struct MethodCost {
    pub trainable_params: usize,
    pub trainable_ratio: f64,
    pub optimizer_state_bytes: usize,
}

pub fn run_bench_train(a: &BenchTrainArgs) -> Result<()> {
    let r = bench_report(a)?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("device            {} ({} threads)", r.device, r.threads);
        println!("parameters        {}", r.params);
        println!(
            "update            {:.1} samples/s  ({} samples in {:.3} s: forward + backward + Adam)",
            r.update_samples_per_s, r.batch, r.update_s
        );
        println!(
            "rollout forward   {:.1} samples/s  ({} envs in {:.5} s)",
            r.rollout_samples_per_s, r.envs, r.rollout_s
        );
    }
    Ok(())
}

struct Bench<'a> {
    a: &'a BenchTrainArgs,
    spec: Option<&'a MethodSpec>,
}

impl BackendJob for Bench<'_> {
    type Out = (BenchReport, Option<MethodCost>);
    fn run<B: Backend>(self, b: &B) -> Result<(BenchReport, Option<MethodCost>)> {
        let a = self.a;
        let cfg = match &a.config {
            Some(path) => super::config::Config::load(path)?.model,
            None => ModelConfig::default(),
        };
        let mut m = ActorCritic::new(b, cfg.clone(), 0)?;
        if let Some(spec) = self.spec {
            crate::peft::apply(b, &mut m, spec, 0, None)?;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let na = cfg.num_actions();

        // ---- update minibatch ----
        let o = random_obs(&cfg, a.batch, &mut rng);
        let col = |rng: &mut ChaCha8Rng, s: f32| -> Vec<f32> {
            (0..a.batch).map(|_| rng.gen_range(-s..s)).collect()
        };
        let act: Vec<f32> = (0..a.batch * na)
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        let (lo, vo, ret, adv) = (
            col(&mut rng, 1.0)
                .iter()
                .map(|v| v - 20.0)
                .collect::<Vec<_>>(),
            col(&mut rng, 0.1),
            col(&mut rng, 1.0),
            col(&mut rng, 1.0),
        );
        let bs = a.batch;
        let p = b.upload(&o.proprio, &[bs, cfg.proprio_dim()]);
        let om = b.upload(&o.obs_mask, &[bs, cfg.max_limbs]);
        let am = b.upload(&o.act_mask, &[bs, na]);
        let act = b.upload(&act, &[bs, na]);
        let (lo, vo, ret, adv) = (
            b.upload(&lo, &[bs, 1]),
            b.upload(&vo, &[bs, 1]),
            b.upload(&ret, &[bs, 1]),
            b.upload(&adv, &[bs, 1]),
        );
        let adam = AdamConfig::default();
        let loss = PpoLossConfig::default();
        let step = |m: &mut ActorCritic<B>| -> Result<()> {
            let mb = PpoMinibatch {
                obs: ObsBatch {
                    proprio: &p,
                    obs_mask: &om,
                    act_mask: &am,
                    hfield: None,
                },
                act: &act,
                logp_old: &lo,
                val_old: &vo,
                ret: &ret,
                adv: &adv,
            };
            let g = m.ppo_grads(b, &mb, &loss);
            if m.params().trainable_numel() > 0 {
                m.adam_step(b, &g.grads, &adam)?;
            }
            Ok(())
        };
        // `bench finetune` draws its own bar over the methods
        let bar = if self.spec.is_none() {
            crate::util::progress::bar(
                (a.iters.max(1) + a.rollout_iters.max(1)) as u64,
                "updates, then rollout forwards",
            )
        } else {
            indicatif::ProgressBar::hidden()
        };
        step(&mut m)?;
        b.sync();
        let t0 = Instant::now();
        for _ in 0..a.iters.max(1) {
            step(&mut m)?;
            bar.inc(1);
        }
        b.sync();
        let update_s = t0.elapsed().as_secs_f64() / a.iters.max(1) as f64;

        // ---- rollout forward: upload the observation batch, act, download ----
        let ro = random_obs(&cfg, a.envs, &mut rng);
        let rollout = || {
            let p = b.upload(&ro.proprio, &[a.envs, cfg.proprio_dim()]);
            let om = b.upload(&ro.obs_mask, &[a.envs, cfg.max_limbs]);
            let am = b.upload(&ro.act_mask, &[a.envs, na]);
            let obs = ObsBatch {
                proprio: &p,
                obs_mask: &om,
                act_mask: &am,
                hfield: None,
            };
            let (mu, val) = m.act(b, &obs);
            let _ = (b.download(&mu), b.download(&val));
        };
        rollout();
        let t0 = Instant::now();
        for _ in 0..a.rollout_iters.max(1) {
            rollout();
            bar.inc(1);
        }
        let rollout_s = t0.elapsed().as_secs_f64() / a.rollout_iters.max(1) as f64;
        bar.finish_and_clear();
        let cost = self.spec.map(|_| {
            let c = crate::peft::Counts::of(&m);
            MethodCost {
                trainable_params: c.trainable,
                trainable_ratio: c.ratio(),
                optimizer_state_bytes: m.optimizer_state_bytes(),
            }
        });
        let report = BenchReport {
            update_samples_per_s: a.batch as f64 / update_s,
            rollout_samples_per_s: a.envs as f64 / rollout_s,
            params: m.params().numel(),
            device: b.name(),
            threads: rayon::current_num_threads(),
            batch: a.batch,
            envs: a.envs,
            update_s,
            rollout_s,
        };
        Ok((report, cost))
    }
}
