//! `morphadapt report DIR --out REPORT [--reps N] [--seed S]`.

use super::Report;
use crate::stats::bootstrap::DEFAULT_REPS;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Sweep directory: plan.jsonl (optional) and runs/<id>/result.json.
    pub dir: PathBuf,
    /// Report directory to create (must not exist or be empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Bootstrap replications of the aggregate intervals.
    #[arg(long, default_value_t = DEFAULT_REPS)]
    pub reps: usize,
    /// Seed of the bootstrap resampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(a: &ReportArgs) -> Result<()> {
    let report = Report::build(&a.dir, a.reps, a.seed)?;
    report.write(&a.out)?;
    let figures: usize = report.tasks.iter().map(|t| t.figures.len()).sum();
    println!(
        "report of {} task(s), {} figure(s) written to {}: {}",
        report.tasks.len(),
        figures,
        a.out.display(),
        report.run_summary()
    );
    Ok(())
}
