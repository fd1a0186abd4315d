//! `morphadapt morph inspect|generate`.
use anyhow::{bail, Result};

#[derive(clap::Subcommand, Debug)]
pub enum MorphCmd {
    /// Print what a robot file compiles to.
    Inspect {
        files: Vec<std::path::PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

pub fn run_morph(_cmd: MorphCmd) -> Result<()> {
    bail!("morph: not built yet")
}
