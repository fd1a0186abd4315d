//! `morphadapt policy forward|grad`.
use anyhow::{bail, Result};

#[derive(clap::Subcommand, Debug)]
pub enum PolicyCmd {
    /// Forward pass on given observations.
    Forward {
        #[arg(long)]
        checkpoint: std::path::PathBuf,
    },
}

pub fn run_policy(_c: PolicyCmd) -> Result<()> {
    bail!("policy: not built yet")
}
