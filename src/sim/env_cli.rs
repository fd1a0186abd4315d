//! `morphadapt env rollout` and `morphadapt bench env`.
use anyhow::{bail, Result};

#[derive(clap::Subcommand, Debug)]
pub enum EnvCmd {
    /// One environment, fixed actions.
    Rollout {
        #[arg(long)]
        robot: std::path::PathBuf,
    },
}

#[derive(clap::Args, Debug)]
pub struct BenchEnvArgs {
    #[arg(long)]
    pub robots: std::path::PathBuf,
}

pub fn run_env(_cmd: EnvCmd) -> Result<()> {
    bail!("env: not built yet")
}

pub fn run_bench_env(_a: &BenchEnvArgs) -> Result<()> {
    bail!("bench env: not built yet")
}
