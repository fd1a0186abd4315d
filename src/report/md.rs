//! `report.md`: the tables in Markdown, the figures as links to
//! figures/*.svg and *.png.

use super::grids::{self, Grid};
use super::table::caption;
use super::Report;

fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

pub fn grid(g: &Grid) -> String {
    let line = |cells: &[String]| {
        format!(
            "| {} |\n",
            cells
                .iter()
                .map(|c| cell(c))
                .collect::<Vec<_>>()
                .join(" | ")
        )
    };
    let mut s = line(&g.header);
    s += &format!("|{}\n", "---|".repeat(g.header.len()));
    for r in &g.rows {
        s += &line(r);
    }
    s
}

pub fn report_md(report: &Report) -> String {
    let mut s = format!(
        "# Report: {}\n\n{}\n\n",
        report.dir.display(),
        report.run_summary()
    );
    for t in &report.tasks {
        let task = &t.task;
        s += &format!("## Task {}\n\n", task.name);
        s += &format!("{}\n\n", caption(task, &t.table));
        s += &grid(&grids::main_table(task, &t.table));
        s += "\n### p-values against Zero Shot\n\nT: Welch's t-test, M: Mann–Whitney U.\n\n";
        s += &grid(&grids::p_table(task, &t.table, |c| c.vs_zero_shot));
        s += "\n### p-values against Scratch\n\nT: Welch's t-test, M: Mann–Whitney U.\n\n";
        s += &grid(&grids::p_table(task, &t.table, |c| c.vs_scratch));
        s += &format!(
            "\n### Configurations\n\nScore: {}.\n\n",
            super::table::selection_text(task)
        );
        s += &grid(&grids::configurations(task, &report.sweep.runs));
        s += &format!("\n### Aggregates\n\n{}\n\n", report.bootstrap_summary());
        s += &grid(&grids::aggregates(&t.aggregates));
        for n in &t.aggregates.notes {
            s += &format!("\n- {n}");
        }
        s += "\n\n### Figures\n\n";
        for f in &t.figures {
            s += &format!(
                "![{stem}](figures/{stem}.svg)\n\n{} ([PNG](figures/{stem}.png))\n\n",
                f.caption,
                stem = f.stem
            );
        }
    }
    s
}
