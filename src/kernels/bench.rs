//! `morphadapt bench kernels`.
use anyhow::{bail, Result};

#[derive(clap::Args, Debug)]
pub struct BenchKernelsArgs {
    #[arg(long, value_enum, default_value_t = crate::device::DeviceArg::Auto)]
    pub device: crate::device::DeviceArg,
    #[arg(long)]
    pub json: bool,
}

pub fn run(_a: &BenchKernelsArgs) -> Result<()> {
    bail!("bench kernels: not built yet")
}
