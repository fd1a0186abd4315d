//! The demo's targets, checked on its own rows so that every `morphadapt
//! demo` says whether it met them: each finetuned method at least 20 %
//! above Zero Shot, e2e the best or within one std of the best, and the
//! whole demo within 15 minutes. `scripts/demo_targets.py` applies the same
//! rules to many `demo --json` outputs.

use serde::Serialize;

/// One line of the demo's table (and of `--json`'s `rows`).
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub method: String,
    pub trainable_params: u64,
    pub trainable_ratio: f64,
    pub return_mean: f64,
    pub return_std: f64,
    pub wall_s: f64,
}

pub const ZERO_SHOT: &str = "Zero Shot";
pub const E2E: &str = "Full Model (e2e)";
/// The demo's wall-time target, in seconds.
pub const WALL_TARGET_S: f64 = 15.0 * 60.0;

/// What a method must return to count as 20 % above a zero-shot return of
/// `zs`: `zs + 0.2 |zs|`, so that a negative zero-shot return has a target
/// too.
pub fn above_zero_shot_floor(zs: f64) -> f64 {
    zs + 0.2 * zs.abs()
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Targets {
    /// The return each finetuned method had to reach (none without a Zero
    /// Shot row).
    pub floor: Option<f64>,
    /// The finetuned methods below `floor`.
    pub below_floor: Vec<String>,
    /// e2e's return is the best, or within the best row's std of it (none
    /// without an e2e row).
    pub e2e_best: Option<bool>,
    /// The demo took at most 15 minutes (none when this call picked up an
    /// earlier one, whose time it does not know).
    pub within_wall: Option<bool>,
}

impl Targets {
    pub fn check(rows: &[Row], wall_s: Option<f64>) -> Targets {
        let floor = rows
            .iter()
            .find(|r| r.method == ZERO_SHOT)
            .map(|r| above_zero_shot_floor(r.return_mean));
        let below_floor = match floor {
            Some(f) => rows
                .iter()
                .filter(|r| r.method != ZERO_SHOT && r.return_mean < f)
                .map(|r| r.method.clone())
                .collect(),
            None => Vec::new(),
        };
        let best = rows
            .iter()
            .max_by(|a, b| a.return_mean.total_cmp(&b.return_mean));
        let e2e_best = match (rows.iter().find(|r| r.method == E2E), best) {
            (Some(e), Some(b)) => Some(e.return_mean >= b.return_mean - b.return_std),
            _ => None,
        };
        Targets {
            floor,
            below_floor,
            e2e_best,
            within_wall: wall_s.map(|w| w <= WALL_TARGET_S),
        }
    }

    /// Every target that could be checked holds.
    pub fn all_hold(&self) -> bool {
        self.floor.is_some()
            && self.below_floor.is_empty()
            && self.e2e_best != Some(false)
            && self.within_wall != Some(false)
    }

    /// The lines under the demo's table.
    pub fn summary(&self, rows: &[Row], wall_s: Option<f64>) -> String {
        let yes_no = |b: bool| if b { "yes" } else { "no" };
        let mut s = String::from("targets:\n");
        match self.floor {
            Some(f) => {
                let misses: Vec<String> = self
                    .below_floor
                    .iter()
                    .filter_map(|m| rows.iter().find(|r| &r.method == m))
                    .map(|r| format!("{} {:.1}", r.method, r.return_mean))
                    .collect();
                s.push_str(&format!(
                    "  every finetuned method >= 20 % above Zero Shot (>= {f:.1}): {}{}\n",
                    yes_no(misses.is_empty()),
                    if misses.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", misses.join(", "))
                    }
                ));
            }
            None => s.push_str("  20 % above Zero Shot: no Zero Shot row\n"),
        }
        match self.e2e_best {
            Some(b) => s.push_str(&format!(
                "  e2e the best, or within one std of it: {}\n",
                yes_no(b)
            )),
            None => s.push_str("  e2e the best: no e2e row\n"),
        }
        match (self.within_wall, wall_s) {
            (Some(b), Some(w)) => s.push_str(&format!(
                "  <= 15 min in all: {} ({:.1} min)\n",
                yes_no(b),
                w / 60.0
            )),
            _ => {
                s.push_str("  <= 15 min in all: not known (this call picked up an earlier demo)\n")
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str, mean: f64, std: f64) -> Row {
        Row {
            method: method.into(),
            trainable_params: 1,
            trainable_ratio: 0.1,
            return_mean: mean,
            return_std: std,
            wall_s: 1.0,
        }
    }

    #[test]
    fn floor_is_twenty_percent_above_for_either_sign() {
        assert!((above_zero_shot_floor(10.0) - 12.0).abs() < 1e-12);
        assert!((above_zero_shot_floor(-10.0) - -8.0).abs() < 1e-12);
        assert_eq!(above_zero_shot_floor(0.0), 0.0);
    }

    #[test]
    fn a_method_below_the_floor_is_named() {
        // the default demo robot with seed 3 (docs/results/demo/)
        let rows = [
            row(ZERO_SHOT, 15.4, 3.6),
            row("Decoder Only", 17.2, 1.9),
            row("Lora (layer 2)", 76.5, 10.9),
            row("Prefix (layer 2)", 11.2, 0.9),
            row(E2E, 1036.0, 13.3),
        ];
        let t = Targets::check(&rows, Some(546.0));
        assert!((t.floor.unwrap() - 18.48).abs() < 1e-9);
        assert_eq!(t.below_floor, ["Decoder Only", "Prefix (layer 2)"]);
        assert_eq!(t.e2e_best, Some(true));
        assert_eq!(t.within_wall, Some(true));
        assert!(!t.all_hold());
        let s = t.summary(&rows, Some(546.0));
        assert!(
            s.contains("(>= 18.5): no (Decoder Only 17.2, Prefix (layer 2) 11.2)"),
            "{s}"
        );
        assert!(s.contains("<= 15 min in all: yes (9.1 min)"), "{s}");
    }

    #[test]
    fn e2e_within_one_std_of_the_best_counts_as_best() {
        let mut rows = vec![
            row(ZERO_SHOT, -13.0, 1.0),
            row("Lora (layer 2)", 41.3, 40.2),
            row(E2E, 4.9, 2.0),
        ];
        let t = Targets::check(&rows, Some(900.0));
        assert_eq!(t.e2e_best, Some(true));
        assert!(t.below_floor.is_empty());
        assert!(t.all_hold());
        rows[1].return_std = 30.0;
        let t = Targets::check(&rows, Some(900.5));
        assert_eq!(t.e2e_best, Some(false));
        assert_eq!(t.within_wall, Some(false));
        assert!(!t.all_hold());
    }

    #[test]
    fn a_picked_up_demo_leaves_the_wall_unknown() {
        let rows = [row(ZERO_SHOT, 1.0, 0.0), row(E2E, 2.0, 0.0)];
        let t = Targets::check(&rows, None);
        assert_eq!(t.within_wall, None);
        assert!(t.all_hold());
        assert!(t.summary(&rows, None).contains("not known"));
    }
}
