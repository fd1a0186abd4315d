//! The bases' scaling curve (`report --scaling DIR`): the three figures
//! `scripts/scaling_eval.sh` records per snapshot of a base run (the mean
//! return over its training robots, zero-shot on the near and the far test
//! sets) against env steps, one line per run, drawn into DIR/scaling.svg
//! and .png, and tabled in DIR/scaling.md.

use super::render::{color, render, steps_text, tick_text, with_legend, Plot, FONT};
use crate::util::atomic::write_atomic;
use anyhow::{bail, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Deserialize;
use std::path::Path;

/// The three sets a point is measured on, in the figure's order.
pub const SETS: [&str; 3] = ["train", "near", "far"];

#[derive(Deserialize)]
struct Figure3 {
    mean_return: f64,
}

#[derive(Deserialize)]
struct RawPoint {
    env_steps: u64,
    train: Figure3,
    near: Figure3,
    far: Figure3,
}

#[derive(Deserialize)]
struct RawCurve {
    name: String,
    points: Vec<RawPoint>,
}

/// One point: env steps and the mean return on each of [`SETS`].
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub env_steps: u64,
    pub returns: [f64; 3],
}

/// One base run's curve.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    pub name: String,
    pub points: Vec<Point>,
}

/// Reads every `*.json` curve in `dir` (by file name); a file that is not
/// one is an error naming it.
pub fn load_dir(dir: &Path) -> Result<Vec<Curve>> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("{}: no scaling curve (*.json) to draw", dir.display());
    }
    files.iter().map(|p| load(p)).collect()
}

fn load(path: &Path) -> Result<Curve> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let raw: RawCurve = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a scaling curve", path.display()))?;
    let mut points: Vec<Point> = raw
        .points
        .into_iter()
        .map(|p| Point {
            env_steps: p.env_steps,
            returns: [p.train.mean_return, p.near.mean_return, p.far.mean_return],
        })
        .collect();
    if let Some(p) = points
        .iter()
        .find(|p| p.env_steps == 0 || p.returns.iter().any(|r| !r.is_finite()))
    {
        bail!(
            "{}: point at {} env steps: env_steps must be > 0 and every mean_return finite",
            path.display(),
            p.env_steps
        );
    }
    points.sort_by_key(|p| p.env_steps);
    Ok(Curve {
        name: raw.name,
        points,
    })
}

/// Three panels (training robots, near, far) of return against env steps
/// (log x), one coloured line per curve.
pub struct Scaling {
    pub curves: Vec<Curve>,
}

const TITLES: [&str; 3] = [
    "training robots (4 sampled episodes)",
    "near test set, zero-shot (16)",
    "far test set, zero-shot (16)",
];

impl Plot for Scaling {
    fn size(&self) -> (u32, u32) {
        let names: Vec<String> = self.curves.iter().map(|c| c.name.clone()).collect();
        (3 * 420 + super::render::legend_width(names.iter()), 380)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let root = root.titled("Bases: return against pretraining env steps", (FONT, 20))?;
        let entries: Vec<_> = self
            .curves
            .iter()
            .enumerate()
            .map(|(i, c)| (c.name.clone(), color(i)))
            .collect();
        let area = with_legend(
            &root,
            super::render::legend_width(entries.iter().map(|e| &e.0)),
            &entries,
        )?;
        let xs = self
            .curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.env_steps as f64));
        let xlo = xs.clone().fold(f64::INFINITY, f64::min);
        let xhi = xs.fold(0.0, f64::max);
        let (xlo, xhi) = if xlo.is_finite() && xhi > xlo {
            (xlo / 1.2, xhi * 1.2)
        } else {
            (1e5, 1e8)
        };
        for (k, cell) in area.split_evenly((1, 3)).iter().enumerate() {
            let ys = self
                .curves
                .iter()
                .flat_map(|c| c.points.iter().map(|p| p.returns[k]));
            let lo = ys.clone().fold(0.0, f64::min);
            let hi = ys.fold(1.0, f64::max);
            let pad = 0.05 * (hi - lo);
            let mut chart = ChartBuilder::on(cell)
                .caption(TITLES[k], (FONT, 15))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d((xlo..xhi).log_scale(), (lo - pad)..(hi + pad))?;
            chart
                .configure_mesh()
                .x_desc("env steps (log scale)")
                .y_desc("mean return")
                .x_label_formatter(&|x| steps_text(*x))
                .y_label_formatter(&|y| tick_text(*y))
                .label_style((FONT, 12))
                .axis_desc_style((FONT, 14))
                .draw()?;
            for (i, c) in self.curves.iter().enumerate() {
                let line: Vec<(f64, f64)> = c
                    .points
                    .iter()
                    .map(|p| (p.env_steps as f64, p.returns[k]))
                    .collect();
                chart.draw_series(LineSeries::new(line.clone(), color(i).stroke_width(2)))?;
                chart.draw_series(line.iter().map(|&xy| Circle::new(xy, 3, color(i).filled())))?;
            }
        }
        Ok(())
    }
}

/// The curves as a markdown table: one row per point, with near / train.
pub fn table_md(curves: &[Curve]) -> String {
    let mut s = String::from(
        "| run | env steps | training robots | near | far | near / training |\n\
         | --- | --- | --- | --- | --- | --- |\n",
    );
    for c in curves {
        for p in &c.points {
            let [t, n, f] = p.returns;
            let ratio = if t > 0.0 {
                format!("{:.2}", n / t)
            } else {
                "–".into()
            };
            s += &format!(
                "| {} | {:.1}M | {t:.1} | {n:.1} | {f:.1} | {ratio} |\n",
                c.name,
                p.env_steps as f64 / 1e6
            );
        }
    }
    s
}

/// Draws `dir`'s curves into `dir/scaling.{svg,png}` and tables them in
/// `dir/scaling.md`; returns the curves.
pub fn write(dir: &Path) -> Result<Vec<Curve>> {
    let curves = load_dir(dir)?;
    let fig = render(
        "scaling",
        "return against pretraining env steps",
        &Scaling {
            curves: curves.clone(),
        },
    )?;
    write_atomic(&dir.join("scaling.svg"), fig.svg.as_bytes())?;
    write_atomic(&dir.join("scaling.png"), &fig.png)?;
    let md = format!(
        "# Scaling curve\n\nMade by `morphadapt report --scaling {}` from the JSON files beside it \
         (`scripts/scaling_eval.sh RUN NAME`).\n\n{}",
        dir.display(),
        table_md(&curves)
    );
    write_atomic(&dir.join("scaling.md"), md.as_bytes())?;
    Ok(curves)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve_json(name: &str, pts: &[(u64, f64, f64, f64)]) -> String {
        let points: Vec<String> = pts
            .iter()
            .map(|(s, t, n, f)| {
                format!(
                    r#"{{"env_steps": {s}, "train": {{"mean_return": {t}}}, "near": {{"mean_return": {n}}}, "far": {{"mean_return": {f}}}}}"#
                )
            })
            .collect();
        format!(r#"{{"name": "{name}", "points": [{}]}}"#, points.join(","))
    }

    #[test]
    fn curves_load_sorted_and_draw() {
        let d = std::env::temp_dir().join(format!("morphadapt-scaling-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("b.json"),
            curve_json(
                "b",
                &[(4_000_000, 300.0, 90.0, 5.0), (2_000_000, 100.0, 20.0, 1.0)],
            ),
        )
        .unwrap();
        std::fs::write(
            d.join("a.json"),
            curve_json("a", &[(2_000_000, 50.0, -3.0, 2.0)]),
        )
        .unwrap();
        let curves = write(&d).unwrap();
        assert_eq!(
            curves.iter().map(|c| c.name.as_str()).collect::<Vec<_>>(),
            ["a", "b"]
        );
        assert_eq!(curves[1].points[0].env_steps, 2_000_000);
        assert_eq!(curves[1].points[1].returns, [300.0, 90.0, 5.0]);
        let md = std::fs::read_to_string(d.join("scaling.md")).unwrap();
        assert!(
            md.contains("| b | 4.0M | 300.0 | 90.0 | 5.0 | 0.30 |"),
            "{md}"
        );
        assert!(
            md.contains("| a | 2.0M | 50.0 | -3.0 | 2.0 | -0.06 |"),
            "{md}"
        );
        let svg = std::fs::read_to_string(d.join("scaling.svg")).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("near test set"));
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_bad_point_is_refused_naming_the_file() {
        let d = std::env::temp_dir().join(format!("morphadapt-scaling-bad-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("x.json"), curve_json("x", &[(0, 1.0, 1.0, 1.0)])).unwrap();
        let e = format!("{:#}", load_dir(&d).unwrap_err());
        assert!(e.contains("x.json") && e.contains("env_steps"), "{e}");
        std::fs::write(d.join("x.json"), r#"{"name": "x"}"#).unwrap();
        let e = format!("{:#}", load_dir(&d).unwrap_err());
        assert!(e.contains("x.json") && e.contains("points"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }
}
