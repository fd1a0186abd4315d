//! `morphadapt stats compare|aggregate`.

use super::aggregate::{aggregate, probability_of_improvement, Aggregate};
use super::bootstrap::DEFAULT_REPS;
use super::compare::{compare, Comparison};
use super::scores::Scores;
use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Key of the pairwise section in `aggregate --json`; no method may be named so.
const POI_KEY: &str = "probability_of_improvement";

#[derive(clap::Subcommand, Debug)]
pub enum StatsCmd {
    /// Two samples: Shapiro–Wilk on each, Welch's t-test, Mann–Whitney U and
    /// the test the choice rule picks (Welch when both look normal).
    Compare {
        /// First sample, comma-separated (e.g. --a 1.5,2,3.25).
        #[arg(long, allow_hyphen_values = true)]
        a: String,
        /// Second sample, comma-separated.
        #[arg(long, allow_hyphen_values = true)]
        b: String,
        /// Print one JSON object instead of a table (a value JSON cannot hold,
        /// NaN or an infinite t, prints as null).
        #[arg(long)]
        json: bool,
    },
    /// rliable aggregates with 95% stratified bootstrap intervals, and the
    /// probability of improvement between every ordered pair of methods.
    Aggregate {
        /// JSON object: method name -> scores as [run][task] (runs x tasks).
        scores: PathBuf,
        /// Bootstrap replications.
        #[arg(long, default_value_t = DEFAULT_REPS)]
        reps: usize,
        /// Seed of the bootstrap resampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(cmd: StatsCmd) -> Result<()> {
    match cmd {
        StatsCmd::Compare { a, b, json } => {
            let a = parse_sample("--a", &a)?;
            let b = parse_sample("--b", &b)?;
            let c = compare(&a, &b);
            if json {
                println!("{}", serde_json::to_string_pretty(&c)?);
            } else {
                print!("{}", comparison_table(&c));
            }
        }
        StatsCmd::Aggregate {
            scores,
            reps,
            seed,
            json,
        } => {
            if reps == 0 {
                bail!("--reps must be at least 1");
            }
            let methods = read_scores(&scores)?;
            let report = aggregate_report(&methods, reps, seed)
                .with_context(|| format!("{}", scores.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", aggregate_table(&report));
            }
        }
    }
    Ok(())
}

/// Comma-separated finite numbers; errors name `flag` and the bad value.
fn parse_sample(flag: &str, text: &str) -> Result<Vec<f64>> {
    if text.trim().is_empty() {
        bail!("{flag}: empty sample");
    }
    text.split(',')
        .enumerate()
        .map(|(i, s)| {
            let v: f64 = s.trim().parse().map_err(|_| {
                anyhow::anyhow!("{flag}: value {} '{}' is not a number", i + 1, s.trim())
            })?;
            if !v.is_finite() {
                bail!(
                    "{flag}: value {} '{}' is not a finite number",
                    i + 1,
                    s.trim()
                );
            }
            Ok(v)
        })
        .collect()
}

/// Reads `{"method": [[run][task]...]}`; errors name the file and the method.
fn read_scores(path: &PathBuf) -> Result<BTreeMap<String, Scores>> {
    let name = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {name}"))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{name}: not JSON"))?;
    let Some(object) = value.as_object() else {
        bail!("{name}: expected an object of method name -> [run][task] scores");
    };
    if object.is_empty() {
        bail!("{name}: no methods");
    }
    let mut methods = BTreeMap::new();
    for (method, rows) in object {
        if method == POI_KEY {
            bail!("{name}: method name \"{POI_KEY}\" is reserved");
        }
        let rows = number_rows(rows).with_context(|| format!("{name}: method \"{method}\""))?;
        let scores =
            Scores::from_rows(&rows).with_context(|| format!("{name}: method \"{method}\""))?;
        methods.insert(method.clone(), scores);
    }
    Ok(methods)
}

/// A JSON array of arrays of numbers.
fn number_rows(value: &serde_json::Value) -> Result<Vec<Vec<f64>>> {
    let Some(rows) = value.as_array() else {
        bail!("expected an array of runs, each an array of task scores");
    };
    rows.iter()
        .enumerate()
        .map(|(run, row)| {
            let Some(cells) = row.as_array() else {
                bail!("run {run} is not an array of task scores");
            };
            cells
                .iter()
                .enumerate()
                .map(|(task, v)| {
                    v.as_f64()
                        .with_context(|| format!("run {run}, task {task}: {v} is not a number"))
                })
                .collect()
        })
        .collect()
}

/// Per method its aggregates, then the pairwise probabilities of improvement.
#[derive(serde::Serialize)]
struct AggregateReport {
    #[serde(flatten)]
    methods: BTreeMap<String, Aggregate>,
    probability_of_improvement: BTreeMap<String, f64>,
}

fn aggregate_report(
    methods: &BTreeMap<String, Scores>,
    reps: usize,
    seed: u64,
) -> Result<AggregateReport> {
    let mut poi = BTreeMap::new();
    for (a, sa) in methods {
        for (b, sb) in methods {
            if a != b {
                let p = probability_of_improvement(sa, sb).with_context(|| {
                    format!("probability of improvement of \"{a}\" over \"{b}\"")
                })?;
                poi.insert(format!("{a}>{b}"), p);
            }
        }
    }
    Ok(AggregateReport {
        methods: methods
            .iter()
            .map(|(m, s)| (m.clone(), aggregate(s, reps, seed)))
            .collect(),
        probability_of_improvement: poi,
    })
}

fn opt(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.4}"))
}

fn comparison_table(c: &Comparison) -> String {
    let mut s = String::new();
    s += &format!(
        "{:<10} {:>4} {:>12} {:>12} {:>10} {:>10}\n",
        "sample", "n", "mean", "std", "shapiro W", "shapiro p"
    );
    for (name, n, m, sd, sw) in [
        ("a", c.n_a, c.mean_a, c.std_a, c.shapiro_a),
        ("b", c.n_b, c.mean_b, c.std_b, c.shapiro_b),
    ] {
        s += &format!(
            "{:<10} {:>4} {:>12.6} {:>12.6} {:>10} {:>10}\n",
            name,
            n,
            m,
            sd,
            opt(sw.map(|x| x.w)),
            opt(sw.map(|x| x.p))
        );
    }
    s += &format!(
        "welch         t = {:.4}  p = {:.4e}\n",
        c.welch.t, c.welch.p
    );
    s += &format!(
        "mann-whitney  U = {}  p = {:.4e} ({})\n",
        c.mann_whitney.u,
        c.mann_whitney.p,
        format!("{:?}", c.mann_whitney.method).to_lowercase()
    );
    s += &format!("chosen {:?}  p = {:.4e}\n", c.chosen, c.p);
    s
}

fn aggregate_table(r: &AggregateReport) -> String {
    let ci = |v: f64, c: [f64; 2]| format!("{v:.4} [{:.4}, {:.4}]", c[0], c[1]);
    let mut s = format!(
        "{:<16} {:>26} {:>26} {:>26} {:>26}\n",
        "method", "IQM", "mean", "median", "optimality gap"
    );
    for (m, a) in &r.methods {
        s += &format!(
            "{:<16} {:>26} {:>26} {:>26} {:>26}\n",
            m,
            ci(a.iqm, a.iqm_ci),
            ci(a.mean, a.mean_ci),
            ci(a.median, a.median_ci),
            ci(a.optimality_gap, a.optimality_gap_ci)
        );
    }
    for (pair, p) in &r.probability_of_improvement {
        s += &format!("P({pair}) = {p:.4}\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_parse_or_name_the_flag() {
        assert_eq!(
            parse_sample("--a", "1, -2.5,3e1").unwrap(),
            vec![1.0, -2.5, 30.0]
        );
        let err = |t: &str| parse_sample("--b", t).unwrap_err().to_string();
        assert!(err("").contains("--b: empty sample"));
        assert!(err("1,x,3").contains("--b: value 2 'x' is not a number"));
        assert!(err("1,,3").contains("value 2 '' is not a number"));
        assert!(err("1,nan").contains("not a finite number"));
        assert!(err("inf").contains("not a finite number"));
    }
}
