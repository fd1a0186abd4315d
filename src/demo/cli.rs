//! `morphadapt demo`: argument types and dispatch only.

use super::{scratch, transfer};
use crate::device::DeviceArg;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Where to put the robots, the runs and the report (default: a new
    /// temporary directory, named at the start). An unfinished demo
    /// directory is picked up where it stopped.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The base to adapt (default: the shipped flat base,
    /// assets/bases/flat-mujoco-s3/base.safetensors; a picked-up demo: its
    /// own).
    #[arg(long, conflicts_with = "from_scratch")]
    pub base: Option<PathBuf>,
    /// The robot to adapt to (default: the first generated robot that
    /// stands and survives random actions; a picked-up demo: its own).
    #[arg(long, conflicts_with = "from_scratch")]
    pub robot: Option<PathBuf>,
    /// Env steps of each finetune run (default: 400000; a picked-up demo:
    /// its own).
    #[arg(long, conflicts_with = "from_scratch")]
    pub steps: Option<u64>,
    /// Seed of every finetune run (default: 1; a picked-up demo: its own).
    #[arg(long, conflicts_with = "from_scratch")]
    pub seed: Option<u64>,
    /// Finetune runs at a time (the CPU threads are split between them).
    #[arg(long, default_value_t = 2, conflicts_with = "from_scratch")]
    pub jobs: usize,
    /// Print the result as one JSON object on stdout (progress goes to stderr).
    #[arg(long)]
    pub json: bool,
    /// The earlier demo instead: pretrain the quick config from scratch on
    /// 3 generated robots and compare the untrained and trained policy.
    #[arg(long)]
    pub from_scratch: bool,
    #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
    pub device: DeviceArg,
    /// With --from-scratch: override the quick config's iteration count.
    #[arg(long, requires = "from_scratch")]
    pub iterations: Option<usize>,
    /// With --from-scratch: train on the first viable robots of this
    /// directory (e.g. ../shared/unimal/train) instead of generated ones.
    #[arg(long, requires = "from_scratch")]
    pub robots: Option<PathBuf>,
}

pub fn run_demo(a: &DemoArgs) -> Result<()> {
    if a.from_scratch {
        anyhow::ensure!(
            !a.json,
            "--json is for the transfer demo, not --from-scratch"
        );
        return scratch::demo(&scratch::DemoOptions {
            out: a.out.clone(),
            device: a.device,
            iterations: a.iterations,
            robots: a.robots.clone(),
        })
        .map(|_| ());
    }
    if a.base.is_none() {
        if let Err(e) = transfer::shipped_base() {
            // Until a base ships, the main job stays the from-scratch demo.
            anyhow::ensure!(!a.json && a.robot.is_none(), "{e:#}");
            eprintln!(
                "demo: {e:#}\ndemo: running the from-scratch demo instead (`demo --from-scratch`)"
            );
            return scratch::demo(&scratch::DemoOptions {
                out: a.out.clone(),
                device: a.device,
                iterations: None,
                robots: None,
            })
            .map(|_| ());
        }
    }
    anyhow::ensure!(
        a.device == DeviceArg::Auto,
        "the transfer demo runs each finetune on the default device (auto); --device is for --from-scratch"
    );
    let r = transfer::transfer(&transfer::TransferOptions {
        base: a.base.clone(),
        robot: a.robot.clone(),
        out: a.out.clone(),
        steps: a.steps,
        seed: a.seed,
        jobs: a.jobs,
    })?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!();
        print!("{}", r.table());
        println!(
            "\nruns and report: {} (report.html: {})",
            r.dir.display(),
            r.dir.join("report/report.html").display()
        );
    }
    Ok(())
}
