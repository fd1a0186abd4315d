//! `morphadapt bench finetune`: what a PEFT method costs per PPO update at
//! the paper's size (d 128, 5 layers, 2 heads, FF 1024): one update
//! minibatch (5120 samples) and one rollout forward, with the method's
//! trainable count and Adam's state. `--all` times every method of the
//! README's table in one process, e2e first, with each ratio to e2e.

use super::bench_train::{bench_method, BenchTrainArgs};
use crate::peft::spec::LoraGroup;
use crate::peft::{Method, MethodOptions, MethodSpec};
use anyhow::{bail, Result};
use serde::Serialize;

#[derive(clap::Args, Debug)]
pub struct BenchFinetuneArgs {
    #[command(flatten)]
    pub common: BenchTrainArgs,
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    #[command(flatten)]
    pub options: MethodOptions,
    /// Every method of the comparison table, e2e first.
    #[arg(long)]
    pub all: bool,
}

#[derive(Serialize, Debug)]
pub struct MethodBench {
    pub method: String,
    pub options: serde_json::Value,
    pub trainable_params: usize,
    pub trainable_ratio: f64,
    pub update_samples_per_s: f64,
    pub rollout_samples_per_s: f64,
    pub optimizer_state_bytes: usize,
    pub device: String,
    /// update_samples_per_s over e2e's in the same run (with --all).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub update_vs_e2e: Option<f64>,
}

/// The table's methods at paper size (5 layers: the last is 4).
pub fn table_methods(n_layers: usize) -> Result<Vec<MethodSpec>> {
    let o = MethodOptions::default;
    let mut v = vec![
        o().resolve(Method::E2e, n_layers)?,
        o().resolve(Method::Decoder, n_layers)?,
        o().resolve(Method::Layers, n_layers)?,
        MethodOptions {
            lora_targets: Some(vec![LoraGroup::Attn, LoraGroup::Mlp]),
            rank: Some(8),
            ..o()
        }
        .resolve(Method::Lora, n_layers)?,
        o().resolve(Method::Embedding, n_layers)?,
        o().resolve(Method::Adapter, n_layers)?,
        MethodOptions {
            prefix_tokens: Some(10),
            ..o()
        }
        .resolve(Method::Prefix, n_layers)?,
    ];
    v.push(
        MethodOptions {
            prefix_tokens: Some(50),
            prefix_layer: Some(0),
            ..o()
        }
        .resolve(Method::Prefix, n_layers)?,
    );
    Ok(v)
}

fn one(a: &BenchTrainArgs, spec: &MethodSpec) -> Result<MethodBench> {
    let (r, c) = bench_method(a, spec)?;
    Ok(MethodBench {
        method: spec.method.name().to_string(),
        options: spec.options_json(),
        trainable_params: c.trainable_params,
        trainable_ratio: c.trainable_ratio,
        update_samples_per_s: r.update_samples_per_s,
        rollout_samples_per_s: r.rollout_samples_per_s,
        optimizer_state_bytes: c.optimizer_state_bytes,
        device: r.device,
        update_vs_e2e: None,
    })
}

pub fn run(a: &BenchFinetuneArgs) -> Result<()> {
    let n_layers = match &a.common.config {
        Some(p) => super::config::Config::load(p)?.model.layers,
        None => crate::model::ModelConfig::default().layers,
    };
    let specs = match (a.all, a.method) {
        (true, None) => table_methods(n_layers)?,
        (false, Some(m)) => vec![a.options.resolve(m, n_layers)?],
        (true, Some(_)) => bail!("--all times every method: leave out --method"),
        (false, None) => bail!("give --method M (with its options) or --all"),
    };
    let bar = crate::util::progress::bar(specs.len() as u64, "methods");
    let mut rows = Vec::new();
    for s in &specs {
        bar.set_message(s.method.name());
        rows.push(one(&a.common, s)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    if a.all {
        let e2e = rows[0].update_samples_per_s;
        for r in &mut rows {
            r.update_vs_e2e = Some(r.update_samples_per_s / e2e);
        }
    }
    if a.common.json {
        if rows.len() == 1 {
            println!("{}", serde_json::to_string(&rows[0])?);
        } else {
            println!("{}", serde_json::to_string_pretty(&rows)?);
        }
        return Ok(());
    }
    println!(
        "{:<10} {:<40} {:>10} {:>9} {:>10} {:>8} {:>10} {:>12}",
        "method", "options", "trainable", "ratio", "update/s", "vs e2e", "rollout/s", "adam bytes"
    );
    for r in &rows {
        println!(
            "{:<10} {:<40} {:>10} {:>9.5} {:>10.1} {:>8} {:>10.1} {:>12}",
            r.method,
            r.options.to_string(),
            r.trainable_params,
            r.trainable_ratio,
            r.update_samples_per_s,
            r.update_vs_e2e.map_or("-".into(), |x| format!("{x:.2}x")),
            r.rollout_samples_per_s,
            r.optimizer_state_bytes
        );
    }
    println!("device: {}", rows[0].device);
    Ok(())
}
