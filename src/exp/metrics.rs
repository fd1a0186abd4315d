//! RUN/metrics.jsonl: one JSON row per PPO iteration, rewritten atomically.

use crate::util::atomic::write_atomic;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Counted from 1.
    pub iteration: usize,
    pub env_steps: usize,
    /// Mean return / length of the episodes finished during this iteration
    /// (NaN is written as null when none finished).
    pub mean_return: Option<f64>,
    pub mean_ep_len: Option<f64>,
    pub pi_loss: f64,
    pub val_loss: f64,
    pub approx_kl: f64,
    pub grad_norm: f64,
    pub lr: f64,
    /// Minibatches of the update whose loss or gradients were not finite
    /// (skipped: no Adam step). Rows written before it was counted read 0.
    #[serde(default)]
    pub nonfinite_updates: usize,
    /// Timing (not part of the determinism promise).
    pub fps: f64,
    pub wall_s: f64,
}

impl MetricsRow {
    /// The row without its timing fields: what determinism compares.
    pub fn without_timing(&self) -> MetricsRow {
        MetricsRow {
            fps: 0.0,
            wall_s: 0.0,
            ..self.clone()
        }
    }
}

pub struct MetricsLog {
    path: PathBuf,
    rows: Vec<MetricsRow>,
}

impl MetricsLog {
    /// Opens RUN/metrics.jsonl, keeping the rows already there.
    pub fn open(path: &Path) -> Result<Self> {
        let rows = if path.exists() {
            read_rows(path)?
        } else {
            Vec::new()
        };
        Ok(MetricsLog {
            path: path.to_path_buf(),
            rows,
        })
    }

    pub fn rows(&self) -> &[MetricsRow] {
        &self.rows
    }

    /// Drops every row past `iteration` (a resume from that checkpoint).
    pub fn truncate_after(&mut self, iteration: usize) -> Result<()> {
        self.rows.retain(|r| r.iteration <= iteration);
        self.flush()
    }

    pub fn append(&mut self, row: MetricsRow) -> Result<()> {
        self.rows.push(row);
        self.flush()
    }

    fn flush(&self) -> Result<()> {
        let mut text = String::new();
        for r in &self.rows {
            text.push_str(&serde_json::to_string(r)?);
            text.push('\n');
        }
        write_atomic(&self.path, text.as_bytes())
    }
}

pub fn read_rows(path: &Path) -> Result<Vec<MetricsRow>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("{} line {}: not a metrics row", path.display(), i + 1))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(i: usize) -> MetricsRow {
        MetricsRow {
            iteration: i,
            env_steps: 10 * i,
            mean_return: if i == 1 { None } else { Some(1.5) },
            mean_ep_len: Some(3.0),
            pi_loss: -0.1,
            val_loss: 0.2,
            approx_kl: 0.01,
            grad_norm: 0.4,
            lr: 3e-4,
            nonfinite_updates: 0,
            fps: 100.0,
            wall_s: i as f64,
        }
    }

    #[test]
    fn append_truncate_reopen() {
        let dir = std::env::temp_dir().join(format!("morphadapt-metrics-{}", std::process::id()));
        let p = dir.join("metrics.jsonl");
        let mut m = MetricsLog::open(&p).unwrap();
        for i in 1..=4 {
            m.append(row(i)).unwrap();
        }
        m.truncate_after(2).unwrap();
        let back = MetricsLog::open(&p).unwrap();
        assert_eq!(back.rows(), &[row(1), row(2)]);
        assert!(std::fs::read_to_string(&p)
            .unwrap()
            .contains("\"mean_return\":null"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
