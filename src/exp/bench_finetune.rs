//! `morphadapt bench finetune`: what a PEFT method costs per PPO update at
//! the paper's size (d 128, 5 layers, 2 heads, FF 1024): one update
//! minibatch (5120 samples) and one rollout forward, with the method's
//! trainable count and Adam's state. `--all` times every method of the
//! README's table in one process, e2e first, with each ratio to e2e; a
//! prefix that more than doubles the tokens the layers see is timed at a
//! smaller batch (`all_batch`), so that the table fits where e2e does.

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
    /// The update minibatch it was timed at.
    pub batch: usize,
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
        batch: a.batch,
        update_vs_e2e: None,
    })
}

/// `--all`'s batch for one method. Prefix tokens at layer K lengthen the
/// sequences of layers K.. from S (max_limbs) to S + M, and every token's
/// activations are kept for the backward; where that more than doubles the
/// tokens summed over the layers (50 tokens at layer 0: 62 instead of 12,
/// ~30 GB at batch 5120), the batch shrinks so the token count stays e2e's.
/// Per-sample rates barely depend on the batch at these sizes
/// (docs/PEFT.md), and the row names its batch.
pub fn all_batch(spec: &MethodSpec, batch: usize, max_limbs: usize, n_layers: usize) -> usize {
    if spec.method != Method::Prefix || n_layers == 0 {
        return batch;
    }
    let layers_with = n_layers.saturating_sub(spec.prefix_layer) as f64;
    let extra = spec.prefix_tokens as f64 * layers_with / (n_layers as f64 * max_limbs as f64);
    if extra <= 1.0 {
        return batch;
    }
    let per_seq = (max_limbs + spec.prefix_tokens) as f64 / max_limbs as f64;
    ((batch as f64 / per_seq).floor() as usize).max(1)
}

pub fn run(a: &BenchFinetuneArgs) -> Result<()> {
    let model = match &a.common.config {
        Some(p) => super::config::Config::load(p)?.model,
        None => crate::model::ModelConfig::default(),
    };
    let n_layers = model.layers;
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
        let mut common = a.common.clone();
        if a.all {
            common.batch = all_batch(s, a.common.batch, model.max_limbs, n_layers);
        }
        rows.push(one(&common, s)?);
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
        "{:<10} {:<40} {:>10} {:>9} {:>6} {:>10} {:>8} {:>10} {:>12}",
        "method",
        "options",
        "trainable",
        "ratio",
        "batch",
        "update/s",
        "vs e2e",
        "rollout/s",
        "adam bytes"
    );
    for r in &rows {
        println!(
            "{:<10} {:<40} {:>10} {:>9.5} {:>6} {:>10.1} {:>8} {:>10.1} {:>12}",
            r.method,
            r.options.to_string(),
            r.trainable_params,
            r.trainable_ratio,
            r.batch,
            r.update_samples_per_s,
            r.update_vs_e2e.map_or("-".into(), |x| format!("{x:.2}x")),
            r.rollout_samples_per_s,
            r.optimizer_state_bytes
        );
    }
    println!("device: {}", rows[0].device);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prefix(tokens: usize, layer: usize) -> MethodSpec {
        MethodOptions {
            prefix_tokens: Some(tokens),
            prefix_layer: Some(layer),
            ..MethodOptions::default()
        }
        .resolve(Method::Prefix, 5)
        .unwrap()
    }

    #[test]
    fn only_prefixes_that_more_than_double_the_tokens_shrink_the_batch() {
        // 50 at layer 0: 62 tokens instead of 12 everywhere.
        assert_eq!(all_batch(&prefix(50, 0), 5120, 12, 5), 5120 * 12 / 62);
        // 10 at layer 4: one layer of five sees 22: 1.17x the tokens.
        assert_eq!(all_batch(&prefix(10, 4), 5120, 12, 5), 5120);
        // 12 at layer 0 exactly doubles them: kept.
        assert_eq!(all_batch(&prefix(12, 0), 5120, 12, 5), 5120);
        let e2e = MethodOptions::default().resolve(Method::E2e, 5).unwrap();
        assert_eq!(all_batch(&e2e, 5120, 12, 5), 5120);
        assert_eq!(all_batch(&prefix(50, 0), 3, 12, 5), 1);
    }
}
