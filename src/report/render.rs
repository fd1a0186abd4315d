//! Drawing one figure twice, as SVG text and as a PNG, with plotters.
//!
//! Text is laid out with DejaVu Sans, embedded in the binary (the `dejavu`
//! crate) and registered with plotters' ab_glyph font table, so the PNGs
//! carry their labels on machines without system fonts. The SVGs name the
//! generic "sans-serif" family, which every viewer has.

use anyhow::{anyhow, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::sync::OnceLock;

/// Font family name every chart asks for.
pub const FONT: &str = "sans-serif";

/// Matplotlib's tab10 colours, cycled.
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

pub fn color(i: usize) -> RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    RGBColor(r, g, b)
}

/// A chart that can draw itself on any plotters backend.
pub trait Plot {
    /// Pixels (PNG) and user units (SVG).
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static;
}

/// A rendered figure: `stem.svg` and `stem.png` in the report's figures/.
#[derive(Clone, Debug)]
pub struct Figure {
    pub stem: String,
    pub caption: String,
    pub svg: String,
    pub png: Vec<u8>,
}

pub fn render(stem: &str, caption: &str, plot: &impl Plot) -> Result<Figure> {
    register_font()?;
    let (w, h) = plot.size();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        plot.draw(&root)
            .with_context(|| format!("drawing {stem}.svg"))?;
        root.present()?;
    }
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        plot.draw(&root)
            .with_context(|| format!("drawing {stem}.png"))?;
        root.present()?;
    }
    Ok(Figure {
        stem: stem.to_string(),
        caption: caption.to_string(),
        svg,
        png: encode_png(&rgb, w, h)?,
    })
}

fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    });
    ok.then_some(())
        .ok_or_else(|| anyhow!("the embedded DejaVu Sans font did not load"))
}

/// 8-bit RGB rows to a PNG file's bytes.
fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(out)
}

const LEGEND_FONT: u32 = 14;

/// Splits a strip of `width` off the right of `root` and draws there one
/// coloured line and name per entry; returns the rest.
pub fn with_legend<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    width: u32,
    entries: &[(String, RGBColor)],
) -> Result<DrawingArea<DB, Shift>>
where
    DB::ErrorType: 'static,
{
    let (w, _) = root.dim_in_pixel();
    let (plot, legend) = root.split_horizontally(w.saturating_sub(width));
    let font = (FONT, LEGEND_FONT).into_font();
    for (i, (name, c)) in entries.iter().enumerate() {
        let y = 40 + 22 * i as i32;
        legend.draw(&PathElement::new(vec![(6, y), (30, y)], c.stroke_width(3)))?;
        legend.draw(&Text::new(name.clone(), (36, y - 7), font.clone()))?;
    }
    Ok(plot)
}

/// Width of the legend strip [`with_legend`] draws for `names`.
pub fn legend_width<'a>(names: impl Iterator<Item = &'a String>) -> u32 {
    let font = (FONT, LEGEND_FONT).into_font();
    let widest = names
        .map(|n| {
            font.box_size(n)
                .map_or(8 * n.chars().count() as u32, |b| b.0)
        })
        .max()
        .unwrap_or(0);
    (widest + 50).clamp(120, 560)
}

/// `3500`, `1.25`, `0.004`: value tick labels without trailing zeros.
pub fn tick_text(x: f64) -> String {
    if x.abs() >= 1000.0 {
        format!("{x:.0}")
    } else {
        let s = format!("{x:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// `1.5M`, `20k`, `300`: env-step tick labels.
pub fn steps_text(x: f64) -> String {
    let a = x.abs();
    if a >= 1e6 {
        format!("{}M", trim(x / 1e6))
    } else if a >= 1e3 {
        format!("{}k", trim(x / 1e3))
    } else {
        trim(x)
    }
}

fn trim(x: f64) -> String {
    let s = format!("{x:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels() {
        assert_eq!(tick_text(3500.0), "3500");
        assert_eq!(tick_text(1.25), "1.25");
        assert_eq!(tick_text(2.0), "2");
        assert_eq!(steps_text(2_000_000.0), "2M");
        assert_eq!(steps_text(1_500.0), "1.5k");
        assert_eq!(steps_text(0.0), "0");
    }

    #[test]
    fn png_of_a_chart_has_its_size() {
        struct Blank;
        impl Plot for Blank {
            fn size(&self) -> (u32, u32) {
                (40, 30)
            }
            fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
            where
                DB::ErrorType: 'static,
            {
                root.draw(&Text::new("x", (5, 5), (FONT, 12).into_font()))?;
                Ok(())
            }
        }
        let f = render("blank", "", &Blank).unwrap();
        assert!(
            f.svg.starts_with("<svg") && f.svg.contains("\nx\n</text>"),
            "{}",
            f.svg
        );
        // PNG signature, then IHDR with width 40 and height 30.
        assert_eq!(&f.png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&f.png[16..24], &[0, 0, 0, 40, 0, 0, 0, 30]);
    }
}
