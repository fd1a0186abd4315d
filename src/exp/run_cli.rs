//! `morphadapt pretrain|eval|demo`.
use anyhow::{bail, Result};

#[derive(clap::Args, Debug)]
pub struct PretrainArgs {
    #[arg(long)]
    pub config: std::path::PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    #[arg(long)]
    pub checkpoint: std::path::PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct DemoArgs {}

pub fn run_pretrain(_a: &PretrainArgs) -> Result<()> {
    bail!("pretrain: not built yet")
}
pub fn run_eval(_a: &EvalArgs) -> Result<()> {
    bail!("eval: not built yet")
}
pub fn run_demo(_a: &DemoArgs) -> Result<()> {
    bail!("demo: not built yet")
}
