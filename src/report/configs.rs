//! Configurations: the runs of one group that share a method label and
//! options (one point of the trainable-% figure, one candidate row of the
//! table), and the two reference methods, Zero Shot and Scratch.

use super::load::RunResult;
use serde_json::{Map, Value};
use std::collections::BTreeMap;

/// What a configuration is to the report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Finetune method `zero-shot`: the base as it is, the normalising reference.
    ZeroShot,
    /// Finetune method `scratch`: trained from a fresh initialisation.
    Scratch,
    /// Every other method.
    Adapted,
}

/// The kind from the finetune method in `options`, else from the group name.
pub fn kind(run: &RunResult) -> Kind {
    let name = match run.options.as_ref().and_then(|o| o.get("method")) {
        Some(Value::String(m)) => m.clone(),
        _ => run.group.clone(),
    };
    let key: String = name
        .chars()
        .filter(char::is_ascii_alphanumeric)
        .collect::<String>()
        .to_lowercase();
    match key.as_str() {
        "zeroshot" => Kind::ZeroShot,
        "scratch" => Kind::Scratch,
        _ => Kind::Adapted,
    }
}

/// Runs sharing group, method label and options.
#[derive(Clone, Debug)]
pub struct Config {
    pub group: String,
    pub method: String,
    pub options: Option<Map<String, Value>>,
    pub kind: Kind,
    /// Indices into the sweep's runs.
    pub runs: Vec<usize>,
    /// The method label, with the options that tell it apart from other
    /// configurations of the same label.
    pub label: String,
}

impl Config {
    /// Mean trainable share over the runs, in percent.
    pub fn trainable_percent(&self, runs: &[RunResult]) -> f64 {
        let sum: f64 = self.runs.iter().map(|&i| runs[i].trainable_ratio).sum();
        100.0 * sum / self.runs.len() as f64
    }

    /// The option `key` as text ("default" when the configuration does not set it).
    pub fn option(&self, key: &str) -> String {
        match self.options.as_ref().and_then(|o| o.get(key)) {
            Some(v) => option_text(v),
            None => "default".to_string(),
        }
    }
}

/// Option values as a flag would spell them: lists comma-joined.
pub fn option_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Array(a) => a.iter().map(option_text).collect::<Vec<_>>().join(","),
        v => v.to_string(),
    }
}

/// The configurations of the runs `which`, in the order their first run
/// appears (the plan's order).
pub fn configs(runs: &[RunResult], which: &[usize]) -> Vec<Config> {
    let mut order: Vec<(String, String, String)> = Vec::new();
    let mut by_key: BTreeMap<(String, String, String), Config> = BTreeMap::new();
    for &i in which {
        let r = &runs[i];
        let opts = r
            .options
            .as_ref()
            .map(|o| Value::Object(o.clone()).to_string());
        let key = (r.group.clone(), r.method.clone(), opts.unwrap_or_default());
        let c = by_key.entry(key.clone()).or_insert_with(|| {
            order.push(key);
            Config {
                group: r.group.clone(),
                method: r.method.clone(),
                options: r.options.clone(),
                kind: kind(r),
                runs: Vec::new(),
                label: r.method.clone(),
            }
        });
        c.runs.push(i);
    }
    let mut configs: Vec<Config> = order.iter().filter_map(|k| by_key.remove(k)).collect();
    label(&mut configs);
    configs
}

/// Appends to shared method labels the options (or else the group) that
/// differ between the configurations carrying them.
fn label(configs: &mut [Config]) {
    let labels: Vec<String> = (0..configs.len())
        .map(|i| {
            let same: Vec<&Config> = configs
                .iter()
                .filter(|c| c.method == configs[i].method)
                .collect();
            if same.len() == 1 {
                return configs[i].method.clone();
            }
            let mut keys: Vec<&String> = same
                .iter()
                .flat_map(|c| c.options.iter().flat_map(|o| o.keys()))
                .filter(|k| *k != "method")
                .collect();
            keys.sort();
            keys.dedup();
            let differing: Vec<String> = keys
                .into_iter()
                .filter(|k| same.iter().any(|c| c.option(k) != same[0].option(k)))
                .map(|k| format!("{k}={}", configs[i].option(k)))
                .collect();
            if differing.is_empty() {
                format!("{} [{}]", configs[i].method, configs[i].group)
            } else {
                format!("{} ({})", configs[i].method, differing.join(", "))
            }
        })
        .collect();
    for (c, l) in configs.iter_mut().zip(labels) {
        c.label = l;
    }
}
