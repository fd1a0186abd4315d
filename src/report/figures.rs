//! A task's figures, from its configurations and aggregates: trainable %
//! against score (the paper's main figure), learning curves per robot, the
//! ablations the sweep holds, and performance profiles.

use super::aggregates::Aggregates;
use super::charts::{Ablation, Curves, Panel, Profiles, Trainable};
use super::configs::{Config, Kind};
use super::curves::band;
use super::load::RunResult;
use super::render::{render, Figure};
use super::task::Task;
use crate::stats::describe::mean;
use anyhow::Result;
use serde_json::Value;

/// An ablation: configurations of one finetune method differing in `keys`
/// (the first on the x axis); drawn when they take two or more values.
struct AblationSpec {
    stem: &'static str,
    title: &'static str,
    method: &'static str,
    keys: &'static [&'static str],
}

const ABLATIONS: [AblationSpec; 3] = [
    AblationSpec {
        stem: "ablation-prefix-tokens",
        title: "Prefix: number of tokens",
        method: "prefix",
        keys: &["prefix_tokens"],
    },
    AblationSpec {
        stem: "ablation-prefix-layer-init",
        title: "Prefix: layer × initialisation",
        method: "prefix",
        keys: &["prefix_layer", "prefix_init"],
    },
    AblationSpec {
        stem: "ablation-lora-targets",
        title: "LoRA: attention against MLP targets",
        method: "lora",
        keys: &["lora_targets"],
    },
];

/// Task names as they may appear in file names.
pub fn file_safe(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn score_desc(task: &Task) -> &'static str {
    if task.baseline.is_some() {
        "zero-shot-normalised return"
    } else {
        "final return (raw, not normalised)"
    }
}

pub fn task_figures(task: &Task, runs: &[RunResult], aggs: &Aggregates) -> Result<Vec<Figure>> {
    let stem = |s: &str| format!("{}-{s}", file_safe(&task.name));
    let mut figures = vec![trainable(task, runs, &stem("trainable"))?];
    figures.push(curves(task, runs, &stem("curves"))?);
    for spec in &ABLATIONS {
        if let Some(f) = ablation(task, runs, spec, &stem(spec.stem))? {
            figures.push(f);
        }
    }
    if !aggs.profiles.is_empty() {
        let plot = Profiles {
            title: format!("{}: performance profiles", task.name),
            x_desc: format!("τ ({})", score_desc(task)),
            taus: aggs.taus.clone(),
            series: aggs.profiles.clone(),
        };
        let caption = format!(
            "Task {}: performance profiles over robots and seeds (rliable): the fraction of \
             runs of each method whose score ({}) exceeds τ.",
            task.name,
            score_desc(task)
        );
        figures.push(render(&stem("profiles"), &caption, &plot)?);
    }
    Ok(figures)
}

fn trainable(task: &Task, runs: &[RunResult], stem: &str) -> Result<Figure> {
    let (mut points, mut left_out) = (Vec::new(), Vec::new());
    for c in &task.configs {
        let pct = c.trainable_percent(runs);
        if pct > 0.0 {
            points.push((c.label.clone(), pct, task.config_score(runs, c)));
        } else if c.kind != Kind::ZeroShot {
            left_out.push(c.label.clone());
        }
    }
    let reference = task.reference(Kind::ZeroShot).map(|z| {
        (
            "Zero Shot".to_string(),
            task.config_score(runs, &task.configs[z]),
        )
    });
    let mut caption = format!(
        "Task {}: trainable parameters (% of the model, log scale) against the {} (mean \
         over robots of the mean over seeds), one point per configuration; the dashed line \
         is Zero Shot, which trains nothing.",
        task.name,
        score_desc(task)
    );
    if !left_out.is_empty() {
        caption += &format!(" Not drawn (0 trainable): {}.", left_out.join(", "));
    }
    let plot = Trainable {
        title: format!("{}: trainable parameters against return", task.name),
        y_desc: score_desc(task).to_string(),
        points,
        reference,
    };
    render(stem, &caption, &plot)
}

fn curves(task: &Task, runs: &[RunResult], stem: &str) -> Result<Figure> {
    let methods: Vec<&Config> = task
        .best
        .iter()
        .map(|&c| &task.configs[c])
        .filter(|c| c.kind != Kind::ZeroShot)
        .collect();
    let zero = task.reference(Kind::ZeroShot).map(|z| &task.configs[z]);
    let panels = task
        .robots
        .iter()
        .map(|&k| Panel {
            title: format!("robot {k}"),
            series: methods
                .iter()
                .enumerate()
                .filter_map(|(i, c)| {
                    let curves: Vec<&[(f64, f64)]> = task
                        .robot_runs(runs, c, k)
                        .map(|r| r.curve.as_slice())
                        .collect();
                    band(&curves).map(|b| (i, b))
                })
                .collect(),
            zero_shot: zero.and_then(|z| {
                let v: Vec<f64> = task
                    .robot_runs(runs, z, k)
                    .map(|r| r.final_return_mean)
                    .collect();
                (!v.is_empty()).then(|| mean(&v))
            }),
        })
        .collect();
    let caption = format!(
        "Task {}: learning curves per robot, mean training-episode return ± std (ddof 0) over \
         seeds on a common env-steps grid (each curve interpolated linearly over the range all \
         seeds cover), for each group's best configuration; dashed: the mean Zero Shot return.",
        task.name
    );
    let plot = Curves {
        title: format!("{}: learning curves", task.name),
        names: methods.iter().map(|c| c.method.clone()).collect(),
        panels,
    };
    render(stem, &caption, &plot)
}

fn ablation(
    task: &Task,
    runs: &[RunResult],
    spec: &AblationSpec,
    stem: &str,
) -> Result<Option<Figure>> {
    let configs: Vec<&Config> = task
        .configs
        .iter()
        .filter(|c| {
            c.options
                .as_ref()
                .and_then(|o| o.get("method"))
                .and_then(Value::as_str)
                == Some(spec.method)
        })
        .collect();
    let studied = |c: &Config| spec.keys.iter().map(|k| c.option(k)).collect::<Vec<_>>();
    let mut combos: Vec<Vec<String>> = configs.iter().map(|c| studied(c)).collect();
    combos.sort();
    combos.dedup();
    if combos.len() < 2 {
        return Ok(None);
    }
    let x_key = spec.keys[0];
    let mut x_values: Vec<String> = configs.iter().map(|c| c.option(x_key)).collect();
    sort_values(&mut x_values);
    // Series: every other option that differs among these configurations.
    let mut other: Vec<String> = configs
        .iter()
        .flat_map(|c| c.options.iter().flat_map(|o| o.keys().cloned()))
        .filter(|k| k != "method" && k != x_key)
        .collect();
    other.sort();
    other.dedup();
    other.retain(|k| configs.iter().any(|c| c.option(k) != configs[0].option(k)));
    let series_name = |c: &Config| {
        if other.is_empty() {
            c.method.clone()
        } else {
            other
                .iter()
                .map(|k| format!("{k}={}", c.option(k)))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let mut series: Vec<(String, Vec<Option<f64>>)> = Vec::new();
    for c in &configs {
        let name = series_name(c);
        let at = x_values
            .iter()
            .position(|v| *v == c.option(x_key))
            .unwrap_or(0);
        let i = match series.iter().position(|s| s.0 == name) {
            Some(i) => i,
            None => {
                series.push((name, vec![None; x_values.len()]));
                series.len() - 1
            }
        };
        series[i].1[at] = Some(task.config_score(runs, c));
    }
    let caption = format!(
        "Task {}: {} — the {} (mean over robots of the mean over seeds) of each \
         configuration of the {} method, against {x_key}{}.",
        task.name,
        spec.title,
        score_desc(task),
        spec.method,
        if other.is_empty() {
            String::new()
        } else {
            format!("; one line per value of {}", other.join(", "))
        }
    );
    let plot = Ablation {
        title: format!("{}: {}", task.name, spec.title),
        x_desc: x_key.to_string(),
        y_desc: score_desc(task).to_string(),
        x_values,
        series,
    };
    render(stem, &caption, &plot).map(Some)
}

/// Distinct values, numbers in numeric order before other text.
fn sort_values(v: &mut Vec<String>) {
    v.sort_by(|a, b| match (a.parse::<f64>(), b.parse::<f64>()) {
        (Ok(x), Ok(y)) => x.total_cmp(&y),
        (Ok(_), Err(_)) => std::cmp::Ordering::Less,
        (Err(_), Ok(_)) => std::cmp::Ordering::Greater,
        _ => a.cmp(b),
    });
    v.dedup();
}
