//! `morphadapt adapter merge|info`.

use super::adapter_file::{AdapterDir, CONFIG_FILE};
use super::counts::thousands;
use super::merge::merge;
use anyhow::{bail, Result};
use std::path::PathBuf;

#[derive(clap::Subcommand, Debug)]
pub enum AdapterCmd {
    /// Fold a LoRA or direct adapter into a full checkpoint (outputs equal
    /// base + adapter to 1e-5).
    Merge {
        #[arg(long)]
        base: PathBuf,
        #[arg(long)]
        adapter: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Print an adapter directory's config and tensor counts.
    Info {
        dir: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(c: AdapterCmd) -> Result<()> {
    match c {
        AdapterCmd::Merge { base, adapter, out } => {
            if out.exists() {
                bail!("{} exists: choose another --out", out.display());
            }
            let ck = merge(&base, &adapter)?;
            ck.save(&out)?;
            println!(
                "merged {} into {}: {}",
                adapter.display(),
                base.display(),
                out.display()
            );
            Ok(())
        }
        AdapterCmd::Info { dir, json } => {
            let a = AdapterDir::load(&dir)?;
            let total: usize = a.tensors.tensors.values().map(|t| t.data.len()).sum();
            if json {
                let tensors: serde_json::Map<String, serde_json::Value> = a
                    .tensors
                    .tensors
                    .iter()
                    .map(|(k, t)| (k.clone(), serde_json::json!(t.shape)))
                    .collect();
                let j = serde_json::json!({
                    "config": a.config,
                    "tensors": tensors,
                    "params": total,
                });
                println!("{}", serde_json::to_string_pretty(&j)?);
                return Ok(());
            }
            println!("{}", dir.join(CONFIG_FILE).display());
            println!("{}", serde_json::to_string_pretty(&a.config)?);
            println!(
                "{} tensors, {} parameters",
                a.tensors.tensors.len(),
                thousands(total)
            );
            for (k, t) in &a.tensors.tensors {
                println!("  {k} {:?}", t.shape);
            }
            Ok(())
        }
    }
}
