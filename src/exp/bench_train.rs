//! `morphadapt bench train`.
use anyhow::{bail, Result};

#[derive(clap::Args, Debug)]
pub struct BenchTrainArgs {}

pub fn run_bench_train(_a: &BenchTrainArgs) -> Result<()> {
    bail!("bench train: not built yet")
}
