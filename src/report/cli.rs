//! `morphadapt report DIR --out REPORT [--reps N] [--seed S]`, and
//! `morphadapt report --scaling DIR` (the bases' scaling curve).

use super::Report;
use crate::stats::bootstrap::DEFAULT_REPS;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Sweep directory: plan.jsonl (optional) and runs/<id>/result.json.
    pub dir: PathBuf,
    /// Report directory to create (must not exist or be empty).
    #[arg(long, required_unless_present = "scaling")]
    pub out: Option<PathBuf>,
    /// DIR holds scaling curves (`scripts/scaling_eval.sh`, e.g.
    /// docs/results/scaling): draw them into DIR/scaling.svg and .png and
    /// table them in DIR/scaling.md.
    #[arg(long, conflicts_with = "out")]
    pub scaling: bool,
    /// Bootstrap replications of the aggregate intervals.
    #[arg(long, default_value_t = DEFAULT_REPS)]
    pub reps: usize,
    /// Seed of the bootstrap resampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(a: &ReportArgs) -> Result<()> {
    let Some(out) = &a.out else {
        let curves = super::scaling::write(&a.dir)?;
        println!(
            "scaling curve of {} run(s) written to {}: scaling.svg, scaling.png, scaling.md",
            curves.len(),
            a.dir.display()
        );
        return Ok(());
    };
    let report = Report::build(&a.dir, a.reps, a.seed)?;
    report.write(out)?;
    let figures: usize = report.tasks.iter().map(|t| t.figures.len()).sum();
    println!(
        "report of {} task(s), {} figure(s) written to {}: {}",
        report.tasks.len(),
        figures,
        out.display(),
        report.run_summary()
    );
    Ok(())
}
