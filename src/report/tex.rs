//! `tables.tex`: the per-task tables and p-value tables with booktabs rules,
//! as in the paper (needs `\usepackage{booktabs}`).

use super::grids::{self, Grid};
use super::table::caption;
use super::Report;

/// LaTeX for text cells: specials escaped, the report's symbols in math mode.
pub fn escape(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        match c {
            '\\' => out += r"\textbackslash{}",
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c)
            }
            '~' => out += r"\textasciitilde{}",
            '^' => out += r"\textasciicircum{}",
            '†' => out += r"$^{\dagger}$",
            '‡' => out += r"$^{\ddagger}$",
            '±' => out += r"$\pm$",
            '×' => out += r"$\times$",
            '<' => out += "$<$",
            '>' => out += "$>$",
            '–' => out += "--",
            '—' => out += "---",
            'τ' => out += r"$\tau$",
            'γ' => out += r"$\gamma$",
            c => out.push(c),
        }
    }
    out
}

fn table(g: &Grid, caption: &str, label: &str) -> String {
    let row = |cells: &[String]| {
        cells
            .iter()
            .map(|c| escape(c))
            .collect::<Vec<_>>()
            .join(" & ")
            + r" \\"
            + "\n"
    };
    let mut s = String::from("\\begin{table}[ht]\n\\centering\n\\small\n");
    s += &format!("\\caption{{{}}}\n\\label{{{label}}}\n", escape(caption));
    s += &format!(
        "\\begin{{tabular}}{{l{}}}\n\\toprule\n",
        "r".repeat(g.header.len() - 1)
    );
    s += &row(&g.header);
    s += "\\midrule\n";
    for r in &g.rows {
        s += &row(r);
    }
    s += "\\bottomrule\n\\end{tabular}\n\\end{table}\n\n";
    s
}

pub fn tables_tex(report: &Report) -> String {
    let mut s = format!(
        "% morphadapt report of {}: {}\n% Needs \\usepackage{{booktabs}}.\n\n",
        report.dir.display(),
        report.run_summary()
    );
    for t in &report.tasks {
        let (task, tab) = (&t.task, &t.table);
        let name = super::figures::file_safe(&task.name);
        s += &table(
            &grids::main_table(task, tab),
            &caption(task, tab),
            &format!("tab:{name}"),
        );
        let p_caption = |against: &str| {
            format!(
                "Task {}: p-values against {against} per robot (T: Welch's t-test, M: \
                 Mann–Whitney U).",
                task.name
            )
        };
        s += &table(
            &grids::p_table(task, tab, |c| c.vs_zero_shot),
            &p_caption("Zero Shot"),
            &format!("tab:{name}-p-zero-shot"),
        );
        s += &table(
            &grids::p_table(task, tab, |c| c.vs_scratch),
            &p_caption("Scratch"),
            &format!("tab:{name}-p-scratch"),
        );
        s += &table(
            &grids::aggregates(&t.aggregates),
            &format!("Task {}: {}", task.name, report.bootstrap_summary()),
            &format!("tab:{name}-aggregates"),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specials_and_symbols() {
        assert_eq!(escape("a_b & 5%"), r"a\_b \& 5\%");
        assert_eq!(escape("1.0†‡ ± 2"), r"1.0$^{\dagger}$$^{\ddagger}$ $\pm$ 2");
        assert_eq!(escape("p < 0.01"), "p $<$ 0.01");
    }
}
