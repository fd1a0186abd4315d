//! `morphadapt report` on a synthetic sweep with known results: 2 robots,
//! 3 seeds, the groups Lora (two configurations), Prefix (two), Scratch and
//! Zero Shot. The expected tables come from the values written here and
//! from `morphadapt::stats` directly.

use morphadapt::stats::aggregate::probability_of_improvement;
use morphadapt::stats::compare::{compare, Choice};
use morphadapt::stats::scores::Scores;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const ROBOTS: [usize; 2] = [1, 2];
const SEEDS: [u64; 3] = [0, 1, 2];

/// One configuration of the synthetic sweep.
struct Conf {
    group: &'static str,
    method: &'static str,
    options: Value,
    ratio: f64,
    /// Final returns per robot, one per seed.
    returns: [[f64; 3]; 2],
    /// Written into result.json; else only plan.jsonl has the options.
    options_in_result: bool,
}

/// base ± spread: equally spaced, so Shapiro–Wilk takes them as normal.
fn spaced(base: f64, spread: f64) -> [f64; 3] {
    [base - spread, base, base + spread]
}

fn confs() -> Vec<Conf> {
    vec![
        Conf {
            group: "Lora",
            method: "Lora",
            options: json!({"method": "lora", "lora_targets": ["attn"], "rank": 8}),
            ratio: 0.02,
            returns: [spaced(150.0, 5.0), spaced(300.0, 5.0)],
            options_in_result: false,
        },
        Conf {
            group: "Lora",
            method: "Lora",
            options: json!({"method": "lora", "lora_targets": ["mlp"], "rank": 8}),
            ratio: 0.03,
            // Robot 1 against Scratch: Welch p = 0.042, unmarked at 0.01.
            returns: [spaced(172.0, 5.0), spaced(330.0, 5.0)],
            options_in_result: false,
        },
        Conf {
            group: "Prefix",
            method: "Prefix",
            options: json!({"method": "prefix", "prefix_tokens": 4, "prefix_layer": 4, "prefix_init": "normal"}),
            ratio: 0.001,
            returns: [spaced(110.0, 20.0), spaced(205.0, 20.0)],
            options_in_result: true,
        },
        Conf {
            group: "Prefix",
            method: "Prefix",
            options: json!({"method": "prefix", "prefix_tokens": 10, "prefix_layer": 4, "prefix_init": "normal"}),
            ratio: 0.002,
            returns: [spaced(130.0, 5.0), spaced(260.0, 5.0)],
            options_in_result: true,
        },
        Conf {
            group: "Scratch",
            method: "Scratch",
            options: json!({"method": "scratch"}),
            ratio: 1.0,
            // Robot 2 is skewed: Shapiro–Wilk rejects it, Mann–Whitney decides.
            returns: [spaced(160.0, 5.0), [240.0, 241.0, 300.0]],
            options_in_result: true,
        },
        Conf {
            group: "Zero Shot",
            method: "Zero Shot",
            options: json!({"method": "zero-shot"}),
            ratio: 0.0,
            returns: [spaced(100.0, 5.0), spaced(200.0, 5.0)],
            options_in_result: true,
        },
    ]
}

/// Index of the configuration each group's row must show.
const BEST: [(&str, usize); 4] = [("Lora", 1), ("Prefix", 3), ("Scratch", 4), ("Zero Shot", 5)];

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-report-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes the sweep: plan.jsonl with every run plus two without results.
fn write_sweep(dir: &Path) {
    write_runs(dir, &confs());
}

/// The runs of `confs` and their plan.
fn write_runs(dir: &Path, confs: &[Conf]) {
    let mut plan = String::new();
    let mut index = 0;
    for c in confs {
        for (ri, &robot) in ROBOTS.iter().enumerate() {
            for (si, &seed) in SEEDS.iter().enumerate() {
                let id = format!("{index:03}");
                let fin = c.returns[ri][si];
                let curve: Vec<Value> = if c.ratio == 0.0 {
                    vec![]
                } else {
                    (0..5)
                        .map(|i| json!([1000 * i, fin * (0.2 + 0.2 * i as f64) + seed as f64]))
                        .collect()
                };
                let mut result = json!({
                    "index": index, "id": id, "method": c.method, "group": c.group,
                    "robot": robot, "robot_file": format!("robots/r{robot}.xml"), "task": "flat",
                    "seed": seed, "base": "base/ck", "trainable_params": (c.ratio * 1e6) as u64,
                    "trainable_ratio": c.ratio, "final_return_mean": fin,
                    "final_return_std": 3.0, "episodes": 32, "curve": curve,
                });
                if c.options_in_result {
                    result["options"] = c.options.clone();
                }
                let run = dir.join("runs").join(&id);
                std::fs::create_dir_all(&run).unwrap();
                std::fs::write(run.join("result.json"), result.to_string()).unwrap();
                plan += &format!(
                    "{}\n",
                    json!({"index": index, "id": id, "options": c.options})
                );
                index += 1;
            }
        }
    }
    for extra in ["900", "901"] {
        plan += &format!(
            "{}\n",
            json!({"index": 900, "id": extra, "options": {"method": "scratch"}})
        );
    }
    std::fs::write(dir.join("plan.jsonl"), plan).unwrap();
}

fn report(dir: &Path, out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args([
            "report",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--reps", "300", "--seed", "1"])
        .output()
        .unwrap()
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "report failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn std0(x: &[f64]) -> f64 {
    let m = mean(x);
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len() as f64).sqrt()
}

fn close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{what}: {a} != {b}"
    );
}

/// The p and test tables.json must show: `None` where that row is not tested.
fn expected_p(sample: &[f64], reference: &[f64]) -> (f64, &'static str) {
    let c = compare(sample, reference);
    (c.p, if c.chosen == Choice::T { "T" } else { "M" })
}

#[test]
fn report_of_a_synthetic_sweep() {
    let root = temp_dir("ok");
    let (dir, out) = (root.join("sweep"), root.join("report"));
    write_sweep(&dir);
    ok(&report(&dir, &out));
    let confs = confs();
    let zero = &confs[5].returns;
    let scratch = &confs[4].returns;
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables.json")).unwrap()).unwrap();

    // Runs: 36 results of 38 planned; the two others are named as missing.
    assert_eq!(doc["runs_with_results"], 36);
    assert_eq!(doc["runs_planned"], 38);
    assert_eq!(doc["missing"], json!(["900", "901"]));
    assert_eq!(doc["tasks"][0]["normalised"], true);

    // Every configuration's score (mean over robots of the mean normalised
    // return), and each group's best, with options from the plan for Lora.
    let configs = doc["configurations"].as_array().unwrap();
    assert_eq!(configs.len(), confs.len());
    for (c, j) in confs.iter().zip(configs) {
        let score = mean(&[0, 1].map(|r| mean(&c.returns[r]) / mean(&zero[r])));
        close(j["score"].as_f64().unwrap(), score, "configuration score");
        assert_eq!(j["options"], c.options);
        let best = BEST
            .iter()
            .any(|&(g, i)| g == c.group && std::ptr::eq(c, &confs[i]));
        assert_eq!(j["best"], best, "{j}");
    }
    assert_eq!(configs[1]["label"], "Lora (lora_targets=mlp)");
    assert_eq!(configs[3]["label"], "Prefix (prefix_tokens=10)");

    // Table cells: the best configuration's mean and std (ddof 0) and p-values
    // against Zero Shot (all but Zero Shot) and Scratch (all but both references).
    let rows = doc["rows"].as_array().unwrap();
    assert_eq!(rows.len(), BEST.len() * ROBOTS.len());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let (mut daggers, mut plain, mut ddaggers, mut mw) = (0, 0, 0, 0);
    for (k, &(group, ci)) in BEST.iter().enumerate() {
        // The first line of this row in report.md is in the main table.
        let md_row = md
            .lines()
            .find(|l| l.starts_with(&format!("| {group} |")))
            .unwrap();
        let md_cells: Vec<&str> = md_row
            .trim_matches('|')
            .split(" | ")
            .map(str::trim)
            .collect();
        for (ri, &robot) in ROBOTS.iter().enumerate() {
            let v = &confs[ci].returns[ri];
            let row = &rows[k * 2 + ri];
            assert_eq!(
                (row["method"].as_str(), row["robot"].as_u64()),
                (Some(group), Some(robot as u64))
            );
            assert_eq!(row["n"], 3);
            close(row["mean"].as_f64().unwrap(), mean(v), "mean");
            close(row["std"].as_f64().unwrap(), std0(v), "std");
            let vs_zero = (group != "Zero Shot").then(|| expected_p(v, &zero[ri]));
            let vs_scratch =
                (group != "Zero Shot" && group != "Scratch").then(|| expected_p(v, &scratch[ri]));
            for (p, key) in [(vs_zero, "zero_shot"), (vs_scratch, "scratch")] {
                match p {
                    Some((p, test)) => {
                        close(row[format!("p_vs_{key}")].as_f64().unwrap(), p, "p");
                        assert_eq!(row[format!("test_vs_{key}")], test);
                        mw += (test == "M") as usize;
                    }
                    None => {
                        assert!(row[format!("p_vs_{key}")].is_null());
                        assert!(row[format!("test_vs_{key}")].is_null());
                    }
                }
            }
            let dagger = vs_zero.is_some_and(|p| p.0 < 0.01);
            let ddagger = vs_scratch.is_some_and(|p| p.0 < 0.01);
            let marks = format!(
                "{}{}",
                if dagger { "†" } else { "" },
                if ddagger { "‡" } else { "" }
            );
            assert_eq!(
                md_cells[1 + ri],
                format!("{:.2}{marks} ± {:.2}", mean(v), std0(v)),
                "{group} robot {robot}"
            );
            daggers += dagger as usize;
            plain += (!dagger && vs_zero.is_some()) as usize;
            ddaggers += ddagger as usize;
        }
    }
    // The data exercise both outcomes and both tests, and a p between 0.01 and 0.05.
    assert!(
        daggers > 0 && plain > 0 && ddaggers > 0 && mw > 0,
        "{daggers} {plain} {ddaggers} {mw}"
    );
    assert!(rows.iter().any(|r| r["p_vs_scratch"]
        .as_f64()
        .is_some_and(|p| 0.01 < p && p < 0.05)));
    assert!(md.contains("36 of the plan's 38 runs have results"));
    assert!(md.contains("the 2 without results are left out: 900, 901"));

    // Aggregates: Zero Shot normalises to 1 on average; probabilities of
    // improvement as stats computes them on the normalised scores.
    let norm = |c: &Conf| {
        let rows: Vec<Vec<f64>> = (0..3)
            .map(|s| (0..2).map(|r| c.returns[r][s] / mean(&zero[r])).collect())
            .collect();
        Scores::from_rows(&rows).unwrap()
    };
    let aggs = doc["aggregates"].as_array().unwrap();
    assert_eq!(aggs.len(), BEST.len());
    for (a, &(group, ci)) in aggs.iter().zip(&BEST) {
        assert_eq!(a["method"], group);
        let s = norm(&confs[ci]);
        close(
            a["mean"].as_f64().unwrap(),
            mean(&s.task_means()),
            "aggregate mean",
        );
        let ci_ = a["mean_ci"].as_array().unwrap();
        assert!(ci_[0].as_f64().unwrap() <= a["mean"].as_f64().unwrap());
        // Each reference is not compared with itself.
        let vs_zero = &a["probability_of_improvement_vs_zero_shot"];
        if group == "Zero Shot" {
            assert!(vs_zero.is_null());
        } else {
            let p = probability_of_improvement(&s, &norm(&confs[5])).unwrap();
            close(vs_zero.as_f64().unwrap(), p, "poi");
        }
        assert_eq!(
            a["probability_of_improvement_vs_scratch"].is_null(),
            group == "Scratch"
        );
    }
    close(
        aggs[3]["mean"].as_f64().unwrap(),
        1.0,
        "Zero Shot normalised mean",
    );

    // Figures: SVG and PNG of each, the ablations the sweep holds and no other.
    let stems = [
        "flat-trainable",
        "flat-curves",
        "flat-ablation-prefix-tokens",
        "flat-ablation-lora-targets",
        "flat-profiles",
    ];
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(!html.contains("http://") && !html.contains("https://"));
    assert!(!html.contains("<link") && !html.contains("<script") && !html.contains("src="));
    assert_eq!(html.matches("<svg").count(), stems.len());
    for stem in stems {
        let svg = std::fs::read_to_string(out.join(format!("figures/{stem}.svg"))).unwrap();
        assert!(svg.len() > 2000 && svg.contains("<svg"), "{stem}.svg");
        assert!(
            html.contains(&format!("<figure id=\"{stem}\">")),
            "{stem} not in the page"
        );
        assert!(md.contains(&format!("figures/{stem}.png")));
        check_png(&out.join(format!("figures/{stem}.png")));
    }
    assert!(!out
        .join("figures/flat-ablation-prefix-layer-init.svg")
        .exists());
    let names: Vec<String> = std::fs::read_dir(out.join("figures"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2 * stems.len(), "{names:?}");

    let tex = std::fs::read_to_string(out.join("tables.tex")).unwrap();
    for needle in [
        r"\toprule",
        r"\midrule",
        r"\bottomrule",
        r"$^{\dagger}$",
        r"$\pm$",
    ] {
        assert!(tex.contains(needle), "tables.tex lacks {needle}");
    }

    // Deterministic: a second report is byte-identical.
    let again = root.join("again");
    ok(&report(&dir, &again));
    for f in [
        "tables.json",
        "report.md",
        "tables.tex",
        "report.html",
        "figures/flat-curves.png",
    ] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(again.join(f)).unwrap(),
            "{f}"
        );
    }

    // An existing non-empty report directory is refused.
    let refused = report(&dir, &out);
    assert_eq!(refused.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("choose another --out"));
    std::fs::remove_dir_all(&root).ok();
}

/// A PNG of the stated size that is mostly not blank.
fn check_png(path: &Path) {
    let file = std::fs::File::open(path).unwrap();
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(
        info.width >= 600 && info.height >= 360,
        "{}",
        path.display()
    );
    let px = &buf[..info.buffer_size()];
    let inked = px.chunks(3).filter(|p| p.iter().any(|&c| c < 200)).count();
    let total = px.len() / 3;
    assert!(
        inked * 100 > total,
        "{}: {inked} of {total} pixels drawn",
        path.display()
    );
}

#[test]
fn without_zero_shot_or_plan_the_scores_are_raw() {
    let root = temp_dir("raw");
    let (dir, out) = (root.join("sweep"), root.join("report"));
    let confs: Vec<Conf> = confs()
        .into_iter()
        .filter(|c| c.group != "Zero Shot")
        .collect();
    write_runs(&dir, &confs);
    std::fs::remove_file(dir.join("plan.jsonl")).unwrap();
    ok(&report(&dir, &out));
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("tables.json")).unwrap()).unwrap();
    assert!(doc["runs_planned"].is_null());
    assert_eq!(doc["tasks"][0]["normalised"], false);
    assert_eq!(
        doc["tasks"][0]["raw_reason"],
        "there are no Zero Shot results"
    );
    // Without options, Lora's two configurations cannot be told apart.
    let configs = doc["configurations"].as_array().unwrap();
    assert_eq!(configs.len(), 4);
    let lora: Vec<f64> = confs[..2].iter().flat_map(|c| c.returns.concat()).collect();
    close(
        configs[0]["score"].as_f64().unwrap(),
        mean(&lora),
        "raw score",
    );
    for row in doc["rows"].as_array().unwrap() {
        assert!(row["p_vs_zero_shot"].is_null(), "{row}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("raw final return (not normalised: there are no Zero Shot results)"));
    assert!(md.contains("no plan.jsonl"));
    assert!(md.contains("no Zero Shot results for this task: no † markers"));
    let table_rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| Lora |")).collect();
    assert!(
        !table_rows.is_empty() && !table_rows[0].contains('†'),
        "{table_rows:?}"
    );
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn malformed_results_name_the_file_and_field() {
    type Corrupt = fn(&mut Value);
    let cases: [(&str, Corrupt, &str); 4] = [
        ("robot", |v| v["robot"] = json!("two"), "field \"robot\""),
        (
            "missing",
            |v| drop(v.as_object_mut().unwrap().remove("final_return_mean")),
            "missing field \"final_return_mean\"",
        ),
        (
            "curve",
            |v| v["curve"] = json!([[0, 1.0], [1000, "high"]]),
            "field \"curve[1]\"",
        ),
        (
            "options",
            |v| v["options"] = json!({"rank": 4}),
            "field \"options\"",
        ),
    ];
    for (name, corrupt, needle) in cases {
        let root = temp_dir(name);
        let (dir, out) = (root.join("sweep"), root.join("report"));
        write_sweep(&dir);
        let path = dir.join("runs/007/result.json");
        let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        corrupt(&mut v);
        std::fs::write(&path, v.to_string()).unwrap();
        let r = report(&dir, &out);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{name}: {err}");
        assert!(
            err.starts_with("error:") && err.contains(&path.display().to_string()),
            "{name}: {err}"
        );
        assert!(err.contains(needle), "{name}: {err}");
        assert!(!out.exists(), "{name}: a report was written");
        std::fs::remove_dir_all(&root).ok();
    }
    // Not JSON at all.
    let root = temp_dir("garbage");
    let dir = root.join("sweep");
    write_sweep(&dir);
    std::fs::write(dir.join("runs/003/result.json"), "{\"index\": 3,").unwrap();
    let r = report(&dir, &root.join("report"));
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1));
    assert!(err.contains("runs/003/result.json: not JSON"), "{err}");
    std::fs::remove_dir_all(&root).ok();
}
