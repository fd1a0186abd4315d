//! The report's four kinds of chart.

use super::curves::Band;
use super::render::{color, legend_width, steps_text, tick_text, with_legend, Plot, FONT};
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Extends `[lo, hi]` by 5% each side (and an empty range to a unit one).
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let d = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5 * lo.abs().max(1.0)
    };
    (lo - d, hi + d)
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    })
}

/// Trainable share (log x) against score, one labelled point per
/// configuration, the reference score as a dashed line.
pub struct Trainable {
    pub title: String,
    pub y_desc: String,
    /// `(label, trainable %, score)`, trainable % > 0.
    pub points: Vec<(String, f64, f64)>,
    pub reference: Option<(String, f64)>,
}

impl Plot for Trainable {
    fn size(&self) -> (u32, u32) {
        (900, 600)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let (xlo, xhi) = range(self.points.iter().map(|p| p.1));
        let (xlo, xhi) = if xlo.is_finite() {
            (xlo / 3.0, xhi * 3.0)
        } else {
            (0.01, 100.0)
        };
        let ys = self
            .points
            .iter()
            .map(|p| p.2)
            .chain(self.reference.iter().map(|r| r.1));
        let (ylo, yhi) = padded(range(ys.clone()).0, range(ys).1);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT, 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((xlo..xhi).log_scale(), ylo..yhi)?;
        chart
            .configure_mesh()
            .x_desc("trainable parameters (% of the model, log scale)")
            .y_desc(self.y_desc.as_str())
            .x_label_formatter(&|x| tick_text(*x))
            .y_label_formatter(&|y| tick_text(*y))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()?;
        if let Some((name, y)) = &self.reference {
            chart.draw_series(DashedLineSeries::new(
                vec![(xlo, *y), (xhi, *y)],
                8,
                5,
                BLACK.stroke_width(1),
            ))?;
            chart.draw_series(std::iter::once(Text::new(
                name.clone(),
                (xlo * 1.1, *y),
                (FONT, 14).into_font(),
            )))?;
        }
        for (i, (label, x, y)) in self.points.iter().enumerate() {
            let c = color(i);
            chart.draw_series(std::iter::once(Circle::new((*x, *y), 5, c.filled())))?;
            chart.draw_series(std::iter::once(
                EmptyElement::at((*x, *y))
                    + Text::new(label.clone(), (8, -16), (FONT, 13).into_font().color(&c)),
            ))?;
        }
        Ok(())
    }
}

/// One panel of learning curves.
pub struct Panel {
    pub title: String,
    pub series: Vec<(usize, Band)>,
    pub zero_shot: Option<f64>,
}

/// Learning curves per robot: mean ± std bands, one colour per method
/// (`names[i]` for series index `i`), Zero Shot dashed.
pub struct Curves {
    pub title: String,
    pub names: Vec<String>,
    pub panels: Vec<Panel>,
}

impl Curves {
    fn legend(&self) -> Vec<(String, RGBColor)> {
        let mut entries: Vec<(String, RGBColor)> = self
            .names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), color(i)))
            .collect();
        if self.panels.iter().any(|p| p.zero_shot.is_some()) {
            entries.push(("Zero Shot (dashed)".to_string(), BLACK));
        }
        entries
    }

    fn grid(&self) -> (usize, usize) {
        let cols = self.panels.len().clamp(1, 3);
        (self.panels.len().div_ceil(cols).max(1), cols)
    }
}

/// The legend entries of series named `names`, one colour each.
fn entries<'a>(names: impl Iterator<Item = &'a String>) -> Vec<(String, RGBColor)> {
    names
        .enumerate()
        .map(|(i, n)| (n.clone(), color(i)))
        .collect()
}

fn width(entries: &[(String, RGBColor)]) -> u32 {
    legend_width(entries.iter().map(|e| &e.0))
}

impl Plot for Curves {
    fn size(&self) -> (u32, u32) {
        let (rows, cols) = self.grid();
        (
            cols as u32 * 420 + width(&self.legend()),
            rows as u32 * 340 + 40,
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let root = root.titled(&self.title, (FONT, 20))?;
        let entries = self.legend();
        let area = with_legend(&root, width(&entries), &entries)?;
        let cells = area.split_evenly(self.grid());
        for (panel, cell) in self.panels.iter().zip(cells.iter()) {
            draw_panel(panel, cell)?;
        }
        Ok(())
    }
}

fn draw_panel<DB: DrawingBackend>(p: &Panel, area: &DrawingArea<DB, Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (xlo, xhi) = range(p.series.iter().flat_map(|(_, b)| b.steps.iter().copied()));
    let (xlo, xhi) = if xlo < xhi {
        (xlo, xhi)
    } else {
        padded(xlo, xhi)
    };
    let ys = p
        .series
        .iter()
        .flat_map(|(_, b)| b.mean.iter().zip(&b.std).flat_map(|(m, s)| [m - s, m + s]))
        .chain(p.zero_shot);
    let (ylo, yhi) = range(ys);
    let (ylo, yhi) = padded(ylo, yhi);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FONT, 16))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xlo..xhi, ylo..yhi)?;
    chart
        .configure_mesh()
        .x_desc("env steps")
        .y_desc("return")
        .x_labels(5)
        .x_label_formatter(&|x| steps_text(*x))
        .y_label_formatter(&|y| tick_text(*y))
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 14))
        .draw()?;
    for (i, band) in &p.series {
        let c = color(*i);
        let upper = band
            .steps
            .iter()
            .zip(&band.mean)
            .zip(&band.std)
            .map(|((x, m), s)| (*x, m + s));
        let lower = band
            .steps
            .iter()
            .zip(&band.mean)
            .zip(&band.std)
            .map(|((x, m), s)| (*x, m - s));
        let outline: Vec<(f64, f64)> = upper.chain(lower.rev()).collect();
        chart.draw_series(std::iter::once(Polygon::new(outline, c.mix(0.2).filled())))?;
        chart.draw_series(LineSeries::new(
            band.steps.iter().copied().zip(band.mean.iter().copied()),
            c.stroke_width(2),
        ))?;
    }
    if let Some(z) = p.zero_shot {
        chart.draw_series(DashedLineSeries::new(
            vec![(xlo, z), (xhi, z)],
            8,
            5,
            BLACK.stroke_width(2),
        ))?;
    }
    Ok(())
}

/// Score against one option's values (categorical x), one line per
/// combination of the other options.
pub struct Ablation {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub x_values: Vec<String>,
    /// `(series name, score at each x value)`.
    pub series: Vec<(String, Vec<Option<f64>>)>,
}

impl Plot for Ablation {
    fn size(&self) -> (u32, u32) {
        (800 + width(&entries(self.series.iter().map(|s| &s.0))), 500)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let entries = entries(self.series.iter().map(|s| &s.0));
        let area = with_legend(root, width(&entries), &entries)?;
        let k = self.x_values.len();
        let (ylo, yhi) = range(
            self.series
                .iter()
                .flat_map(|s| s.1.iter().flatten().copied()),
        );
        let (ylo, yhi) = padded(ylo, yhi);
        let mut chart = ChartBuilder::on(&area)
            .caption(&self.title, (FONT, 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(-0.5..(k as f64 - 0.5), ylo..yhi)?;
        let names = &self.x_values;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(k.max(2) * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                    names[i as usize].clone()
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|y| tick_text(*y))
            .x_desc(self.x_desc.as_str())
            .y_desc(self.y_desc.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()?;
        // Lines only join ordered values (numbers); categories get points.
        let ordered = names.iter().all(|v| v.parse::<f64>().is_ok());
        for (i, (_, ys)) in self.series.iter().enumerate() {
            let c = color(i);
            let pts: Vec<(f64, f64)> = ys
                .iter()
                .enumerate()
                .filter_map(|(x, y)| y.map(|y| (x as f64, y)))
                .collect();
            if ordered {
                chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?;
            }
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 6, c.filled())))?;
        }
        Ok(())
    }
}

/// rliable performance profiles: fraction of runs with score above tau.
pub struct Profiles {
    pub title: String,
    pub x_desc: String,
    pub taus: Vec<f64>,
    pub series: Vec<(String, Vec<f64>)>,
}

impl Plot for Profiles {
    fn size(&self) -> (u32, u32) {
        (800 + width(&entries(self.series.iter().map(|s| &s.0))), 500)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let entries = entries(self.series.iter().map(|s| &s.0));
        let area = with_legend(root, width(&entries), &entries)?;
        let (xlo, xhi) = range(self.taus.iter().copied());
        let (xlo, xhi) = if xlo < xhi {
            (xlo, xhi)
        } else {
            padded(xlo, xhi)
        };
        let mut chart = ChartBuilder::on(&area)
            .caption(&self.title, (FONT, 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(xlo..xhi, 0.0..1.02)?;
        chart
            .configure_mesh()
            .x_desc(self.x_desc.as_str())
            .y_desc("fraction of runs with score > τ")
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()?;
        for (i, (_, ys)) in self.series.iter().enumerate() {
            chart.draw_series(LineSeries::new(
                self.taus.iter().copied().zip(ys.iter().copied()),
                color(i).stroke_width(2),
            ))?;
        }
        Ok(())
    }
}
