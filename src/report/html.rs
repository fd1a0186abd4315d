//! `report.html`: one self-contained page, every table and figure inline
//! (the SVGs as inline `<svg>` elements), with no external resource.

use super::grids::{self, Grid};
use super::table::caption;
use super::Report;

pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const STYLE: &str =
    "body{font-family:sans-serif;max-width:1300px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:14px}\
th,td{padding:3px 9px;text-align:right;border-bottom:1px solid #ddd}\
th:first-child,td:first-child{text-align:left}\
thead th{border-bottom:2px solid #333}\
figure{margin:1.5em 0}figure svg{max-width:100%;height:auto}\
figcaption,p.caption{font-size:14px;color:#444;max-width:70em}";

fn grid(g: &Grid) -> String {
    let cells = |tag: &str, cells: &[String]| {
        cells
            .iter()
            .map(|c| format!("<{tag}>{}</{tag}>", escape(c)))
            .collect::<String>()
    };
    let mut s = format!(
        "<table><thead><tr>{}</tr></thead><tbody>\n",
        cells("th", &g.header)
    );
    for r in &g.rows {
        s += &format!("<tr>{}</tr>\n", cells("td", r));
    }
    s + "</tbody></table>\n"
}

/// The SVG as an inline element: HTML needs no XML namespace declaration,
/// and without it the page names no URL at all.
fn inline_svg(svg: &str) -> String {
    let svg = svg.replace(" xmlns=\"http://www.w3.org/2000/svg\"", "");
    match svg.find("<svg") {
        Some(i) => svg[i..].to_string(),
        None => svg,
    }
}

pub fn report_html(report: &Report) -> String {
    let title = format!("Report: {}", report.dir.display());
    let mut s = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{}</h1>\n<p>{}</p>\n",
        escape(&title),
        escape(&title),
        escape(&report.run_summary())
    );
    for t in &report.tasks {
        let task = &t.task;
        s += &format!("<h2>Task {}</h2>\n", escape(&task.name));
        s += &format!(
            "<p class=\"caption\">{}</p>\n",
            escape(&caption(task, &t.table))
        );
        s += &grid(&grids::main_table(task, &t.table));
        s += "<h3>p-values against Zero Shot</h3>\n<p class=\"caption\">T: Welch's t-test, M: Mann–Whitney U.</p>\n";
        s += &grid(&grids::p_table(task, &t.table, |c| c.vs_zero_shot));
        s += "<h3>p-values against Scratch</h3>\n<p class=\"caption\">T: Welch's t-test, M: Mann–Whitney U.</p>\n";
        s += &grid(&grids::p_table(task, &t.table, |c| c.vs_scratch));
        s += &format!(
            "<h3>Configurations</h3>\n<p class=\"caption\">Score: {}.</p>\n",
            escape(&super::table::selection_text(task))
        );
        s += &grid(&grids::configurations(task, &report.sweep.runs));
        s += &format!(
            "<h3>Aggregates</h3>\n<p class=\"caption\">{}</p>\n",
            escape(&report.bootstrap_summary())
        );
        s += &grid(&grids::aggregates(&t.aggregates));
        if !t.aggregates.notes.is_empty() {
            s += "<ul>";
            for n in &t.aggregates.notes {
                s += &format!("<li>{}</li>", escape(n));
            }
            s += "</ul>\n";
        }
        s += "<h3>Figures</h3>\n";
        for f in &t.figures {
            s += &format!(
                "<figure id=\"{}\">\n{}\n<figcaption>{}</figcaption>\n</figure>\n",
                escape(&f.stem),
                inline_svg(&f.svg),
                escape(&f.caption)
            );
        }
    }
    s + "</body>\n</html>\n"
}
