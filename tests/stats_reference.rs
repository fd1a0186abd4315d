//! src/stats against scipy and rliable: tests/data/stats_reference.json holds
//! samples and the values scipy.stats and rliable computed for them
//! (scripts/stats_reference.py). Deterministic statistics must agree to
//! 1e-6 (relative, or absolute below 1); bootstrap intervals, which come
//! from different random draws, to the Monte Carlo tolerance stated at
//! `CI_TOLERANCE`. Also the `morphadapt stats` commands, good and bad input.

use morphadapt::stats::aggregate::{
    aggregate, iqm, mean, median, optimality_gap, performance_profile, probability_of_improvement,
};
use morphadapt::stats::compare::{compare, Choice};
use morphadapt::stats::mann_whitney::{two_sided, Method};
use morphadapt::stats::scores::Scores;
use morphadapt::stats::shapiro::shapiro;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Command, Output};

/// Agreement required of every deterministic value.
const TOL: f64 = 1e-6;

/// Bootstrap interval ends must lie within this fraction of rliable's
/// interval width of rliable's ends. With 50000 replications the Monte Carlo
/// standard error of a 2.5% / 97.5% percentile is about 0.3% of the width
/// for a smooth bootstrap distribution (sqrt(0.025 * 0.975 / 50000) /
/// phi(1.96) / 3.92), so two independent bootstraps differ by about 0.4%;
/// 4% allows for the lattice of the coarse case while still refusing a
/// 90% interval (ends 8% of the width inward) or resampling over tasks.
const CI_TOLERANCE: f64 = 0.04;

fn reference() -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/stats_reference.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(floats).collect()
}

/// The reference's number: JSON null stands for NaN, "inf" and "-inf" for
/// the infinities.
fn number(v: &Value) -> f64 {
    match v {
        Value::Null => f64::NAN,
        Value::String(s) if s == "inf" => f64::INFINITY,
        Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
        _ => v.as_f64().unwrap_or_else(|| panic!("not a number: {v}")),
    }
}

/// `ours` equals `expected` to `TOL` (relative above 1, absolute below).
fn close(label: &str, ours: f64, expected: &Value) {
    let e = number(expected);
    if !e.is_finite() {
        assert!(
            ours == e || (ours.is_nan() && e.is_nan()),
            "{label}: ours {ours}, expected {e}"
        );
        return;
    }
    assert!(
        (ours - e).abs() <= TOL * e.abs().max(1.0),
        "{label}: ours {ours}, expected {e} (diff {:e})",
        ours - e
    );
}

/// A p-value: to `TOL` relative as well, so tiny p-values count too.
fn close_p(label: &str, ours: f64, expected: &Value) {
    close(label, ours, expected);
    let e = number(expected);
    if e.is_finite() {
        assert!(
            (ours - e).abs() <= TOL * e.abs() || (ours - e).abs() < 1e-15,
            "{label}: ours {ours:e}, expected {e:e} (relative)"
        );
    }
}

#[test]
fn shapiro_wilk_matches_scipy() {
    let r = reference();
    let cases = r["shapiro"].as_array().unwrap();
    assert!(cases.len() >= 30);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let ours = shapiro(&floats(&c["x"])).unwrap();
        close(&format!("{name} W"), ours.w, &c["expected"]["W"]);
        close_p(&format!("{name} p"), ours.p, &c["expected"]["p"]);
    }
}

#[test]
fn comparisons_match_scipy() {
    let r = reference();
    let cases = r["compare"].as_array().unwrap();
    let mut seen = BTreeMap::new();
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let (a, b) = (floats(&c["a"]), floats(&c["b"]));
        let e = &c["expected"];
        let ours = compare(&a, &b);
        assert_eq!(ours.n_a as u64, e["n_a"].as_u64().unwrap(), "{name}");
        assert_eq!(ours.n_b as u64, e["n_b"].as_u64().unwrap(), "{name}");
        for (key, v) in [
            ("mean_a", ours.mean_a),
            ("std_a", ours.std_a),
            ("mean_b", ours.mean_b),
            ("std_b", ours.std_b),
        ] {
            close(&format!("{name} {key}"), v, &e[key]);
        }
        for (key, s) in [("shapiro_a", ours.shapiro_a), ("shapiro_b", ours.shapiro_b)] {
            match s {
                None => assert!(
                    e[key].is_null(),
                    "{name} {key}: ours undefined, scipy {}",
                    e[key]
                ),
                Some(s) => {
                    close(&format!("{name} {key} W"), s.w, &e[key]["W"]);
                    close_p(&format!("{name} {key} p"), s.p, &e[key]["p"]);
                }
            }
        }
        close(&format!("{name} welch t"), ours.welch.t, &e["welch"]["t"]);
        close_p(&format!("{name} welch p"), ours.welch.p, &e["welch"]["p"]);
        let mw = &e["mann_whitney"];
        close(&format!("{name} U"), ours.mann_whitney.u, &mw["U"]);
        close_p(
            &format!("{name} mann-whitney p"),
            ours.mann_whitney.p,
            &mw["p"],
        );
        let method = match ours.mann_whitney.method {
            Method::Exact => "exact",
            Method::Asymptotic => "asymptotic",
        };
        assert_eq!(
            method,
            mw["method"].as_str().unwrap(),
            "{name}: auto method"
        );
        *seen.entry(method).or_insert(0) += 1;
        let chosen = match ours.chosen {
            Choice::T => "T",
            Choice::M => "M",
        };
        assert_eq!(chosen, e["chosen"].as_str().unwrap(), "{name}: chosen test");
        *seen.entry(chosen).or_insert(0) += 1;
        close_p(&format!("{name} chosen p"), ours.p, &e["p"]);
    }
    // The cases exercise both methods and both choices.
    for k in ["exact", "asymptotic", "T", "M"] {
        assert!(
            seen.get(k).copied().unwrap_or(0) >= 3,
            "few cases with {k}: {seen:?}"
        );
    }
}

#[test]
fn mann_whitney_methods_match_scipy() {
    let r = reference();
    let mut exact_cases = 0;
    let mut continuity_visible = 0;
    for c in r["compare"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let (a, b) = (floats(&c["a"]), floats(&c["b"]));
        let m = &c["mann_whitney_methods"];
        let asy = two_sided(&a, &b, Method::Asymptotic, true);
        close(&format!("{name} U"), asy.u, &m["asymptotic"]["U"]);
        close_p(
            &format!("{name} asymptotic p"),
            asy.p,
            &m["asymptotic"]["p"],
        );
        if let Some(exact) = m.get("exact") {
            let ex = two_sided(&a, &b, Method::Exact, true);
            assert_eq!(ex.method, Method::Exact);
            close_p(&format!("{name} exact p"), ex.p, &exact["p"]);
            exact_cases += 1;
        }
        let plain = two_sided(&a, &b, Method::Asymptotic, false);
        let no_cc = &m["asymptotic_no_continuity"]["p"];
        close_p(
            &format!("{name} asymptotic p without continuity"),
            plain.p,
            no_cc,
        );
        // A missing continuity correction would fail the check above.
        let with_cc = m["asymptotic"]["p"].as_f64().unwrap();
        if (with_cc - number(no_cc)).abs() > 100.0 * TOL {
            continuity_visible += 1;
        }
    }
    assert!(exact_cases >= 10, "{exact_cases} exact cases");
    assert!(
        continuity_visible >= 15,
        "continuity correction visible in {continuity_visible} cases"
    );
}

/// Every method's scores of one aggregate case.
fn methods(case: &Value) -> BTreeMap<String, Scores> {
    case["scores"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), Scores::from_rows(&rows(v)).unwrap()))
        .collect()
}

#[test]
fn aggregates_match_rliable() {
    let r = reference();
    for case in r["aggregate"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let methods = methods(case);
        let taus = floats(&case["profile_taus"]);
        for (m, s) in &methods {
            let e = &case["expected"][m];
            close(&format!("{name} {m} iqm"), iqm(s), &e["iqm"]);
            close(&format!("{name} {m} mean"), mean(s), &e["mean"]);
            close(&format!("{name} {m} median"), median(s), &e["median"]);
            close(
                &format!("{name} {m} optimality gap"),
                optimality_gap(s, 1.0),
                &e["optimality_gap"],
            );
            let profile = performance_profile(s, &taus);
            for (i, (p, q)) in profile.iter().zip(floats(&case["profiles"][m])).enumerate() {
                assert!(
                    (p - q).abs() < 1e-12,
                    "{name} {m} profile at tau {}: {p} vs {q}",
                    taus[i]
                );
            }
        }
        let poi = case["probability_of_improvement"].as_object().unwrap();
        assert_eq!(poi.len(), methods.len() * (methods.len() - 1));
        for (pair, expected) in poi {
            let (a, b) = pair.split_once('>').unwrap();
            let p = probability_of_improvement(&methods[a], &methods[b]).unwrap();
            close(&format!("{name} P({pair})"), p, expected);
        }
    }
}

#[test]
fn bootstrap_intervals_agree_with_rliable() {
    let r = reference();
    for case in r["aggregate"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let reps = case["reps"].as_u64().unwrap() as usize;
        for (m, s) in &methods(case) {
            let ours = aggregate(s, reps, 0);
            for (key, ci) in [
                ("iqm_ci", ours.iqm_ci),
                ("mean_ci", ours.mean_ci),
                ("median_ci", ours.median_ci),
                ("optimality_gap_ci", ours.optimality_gap_ci),
            ] {
                let theirs = floats(&case["expected"][m][key]);
                let rerun = floats(&case["rliable_rerun"][m][key]);
                let width = theirs[1] - theirs[0];
                assert!(
                    width > 0.0,
                    "{name} {m} {key}: degenerate reference interval"
                );
                let tol = CI_TOLERANCE * width;
                // The tolerance holds between two rliable bootstraps as well.
                for i in 0..2 {
                    assert!(
                        (rerun[i] - theirs[i]).abs() <= tol,
                        "{name} {m} {key}: rliable reruns differ"
                    );
                    assert!(
                        (ci[i] - theirs[i]).abs() <= tol,
                        "{name} {m} {key}: ours {ci:?}, rliable {theirs:?} (tolerance {tol:e})"
                    );
                }
            }
        }
    }
}

fn morphadapt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(args)
        .output()
        .expect("running morphadapt")
}

fn stdout_json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

fn refused(out: &Output, needles: &[&str]) {
    assert_eq!(
        out.status.code(),
        Some(1),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "expected '{n}' in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

fn joined(v: &[f64]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

#[test]
fn cli_compare_json() {
    let r = reference();
    for name in ["n6_ties_vs_n5", "n20_vs_n25_normal", "n2_vs_n4"] {
        let c = r["compare"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == name)
            .unwrap();
        let (a, b) = (joined(&floats(&c["a"])), joined(&floats(&c["b"])));
        let out = stdout_json(&morphadapt(&[
            "stats", "compare", "--a", &a, "--b", &b, "--json",
        ]));
        let e = &c["expected"];
        for key in ["n_a", "n_b", "mean_a", "std_a", "mean_b", "std_b", "chosen"] {
            assert!(out.get(key).is_some(), "{name}: no {key} in {out}");
        }
        assert_eq!(out["n_a"], e["n_a"]);
        assert_eq!(out["chosen"], e["chosen"]);
        close(
            &format!("{name} cli mean_b"),
            out["mean_b"].as_f64().unwrap(),
            &e["mean_b"],
        );
        close(
            &format!("{name} cli welch t"),
            out["welch"]["t"].as_f64().unwrap(),
            &e["welch"]["t"],
        );
        close(
            &format!("{name} cli welch p"),
            out["welch"]["p"].as_f64().unwrap(),
            &e["welch"]["p"],
        );
        close(
            &format!("{name} cli U"),
            out["mann_whitney"]["U"].as_f64().unwrap(),
            &e["mann_whitney"]["U"],
        );
        close(
            &format!("{name} cli MW p"),
            out["mann_whitney"]["p"].as_f64().unwrap(),
            &e["mann_whitney"]["p"],
        );
        assert_eq!(out["mann_whitney"]["method"], e["mann_whitney"]["method"]);
        close(
            &format!("{name} cli p"),
            out["p"].as_f64().unwrap(),
            &e["p"],
        );
        for key in ["shapiro_a", "shapiro_b"] {
            if e[key].is_null() {
                assert!(out[key].is_null(), "{name} {key}: {}", out[key]);
            } else {
                close(
                    &format!("{name} cli {key} W"),
                    out[key]["W"].as_f64().unwrap(),
                    &e[key]["W"],
                );
                close(
                    &format!("{name} cli {key} p"),
                    out[key]["p"].as_f64().unwrap(),
                    &e[key]["p"],
                );
            }
        }
    }
    // Negative values after the flag, and the table form.
    let out = morphadapt(&["stats", "compare", "--a", "-1,-2.5,0.5,3", "--b", "2,4,6,8"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("chosen"));
}

#[test]
fn cli_compare_bad_input() {
    refused(
        &morphadapt(&["stats", "compare", "--a", "1,x,3", "--b", "1,2", "--json"]),
        &["--a", "'x' is not a number"],
    );
    refused(
        &morphadapt(&["stats", "compare", "--a", "1,2,3", "--b", "", "--json"]),
        &["--b", "empty sample"],
    );
    refused(
        &morphadapt(&["stats", "compare", "--a", "1,2,3", "--b", "1,inf"]),
        &["--b", "not a finite number"],
    );
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("morphadapt-stats-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn cli_aggregate_json() {
    let r = reference();
    let case = &r["aggregate"][0];
    let path = temp_file("scores.json", &case["scores"].to_string());
    let args = [
        "stats",
        "aggregate",
        path.to_str().unwrap(),
        "--reps",
        "2000",
        "--seed",
        "3",
        "--json",
    ];
    let first = morphadapt(&args);
    let out = stdout_json(&first);
    for (m, e) in case["expected"].as_object().unwrap() {
        for key in ["iqm", "mean", "median", "optimality_gap"] {
            close(
                &format!("cli {m} {key}"),
                out[m][key].as_f64().unwrap(),
                &e[key],
            );
            let ci = floats(&out[m][format!("{key}_ci")]);
            assert!(ci.len() == 2 && ci[0] < ci[1], "cli {m} {key}_ci: {ci:?}");
        }
    }
    let poi = out["probability_of_improvement"].as_object().unwrap();
    assert_eq!(poi.len(), 6);
    for (pair, expected) in case["probability_of_improvement"].as_object().unwrap() {
        close(
            &format!("cli P({pair})"),
            poi[pair].as_f64().unwrap(),
            expected,
        );
    }
    // Seeded: the same command prints the same intervals.
    assert_eq!(first.stdout, morphadapt(&args).stdout);
    let other_seed = morphadapt(&[
        "stats",
        "aggregate",
        path.to_str().unwrap(),
        "--reps",
        "2000",
        "--seed",
        "4",
        "--json",
    ]);
    assert_ne!(first.stdout, other_seed.stdout);
}

#[test]
fn cli_aggregate_bad_input() {
    let ragged = temp_file(
        "ragged.json",
        r#"{"A": [[0.1, 0.2], [0.3]], "B": [[0.5, 0.6]]}"#,
    );
    refused(
        &morphadapt(&["stats", "aggregate", ragged.to_str().unwrap(), "--json"]),
        &[
            ragged.to_str().unwrap(),
            "\"A\"",
            "run 1 has 1 tasks",
            "ragged",
        ],
    );
    let word = temp_file("word.json", r#"{"A": [[0.1, "high"]]}"#);
    refused(
        &morphadapt(&["stats", "aggregate", word.to_str().unwrap()]),
        &[
            word.to_str().unwrap(),
            "\"A\"",
            "run 0, task 1",
            "not a number",
        ],
    );
    let empty = temp_file("empty.json", r#"{"A": []}"#);
    refused(
        &morphadapt(&["stats", "aggregate", empty.to_str().unwrap()]),
        &[empty.to_str().unwrap(), "no runs"],
    );
    let tasks = temp_file("tasks.json", r#"{"A": [[0.1, 0.2]], "B": [[0.5]]}"#);
    refused(
        &morphadapt(&["stats", "aggregate", tasks.to_str().unwrap()]),
        &[tasks.to_str().unwrap(), "2 tasks against 1 tasks"],
    );
    let missing = std::env::temp_dir().join("morphadapt-stats-no-such-file.json");
    refused(
        &morphadapt(&["stats", "aggregate", missing.to_str().unwrap()]),
        &[missing.to_str().unwrap(), "reading"],
    );
    let ok = temp_file("ok.json", r#"{"A": [[0.1]]}"#);
    refused(
        &morphadapt(&["stats", "aggregate", ok.to_str().unwrap(), "--reps", "0"]),
        &["--reps"],
    );
}
