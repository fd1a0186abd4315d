//! Progress bars for long commands (indicatif), hidden when stderr is not
//! a terminal (indicatif's own check), so logs and pipes stay clean.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps counting `what`, with elapsed time and ETA, drawn
/// at once (a slow first step shows it at 0, not blank).
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "{{bar:30}} {{pos}}/{{len}} {what} {{msg}} [{{elapsed_precise}}, ETA {{eta}}]"
        ))
        .expect("valid template"),
    );
    b.tick();
    b
}
