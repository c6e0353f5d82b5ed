//! The progress bar of the long-running examples (rollouts, the policy study): `indicatif`
//! on stderr, drawn only when stderr is a terminal (logs and CI stay clean).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar counting `total` units named `unit` (e.g. `episodes`), with elapsed time and ETA.
pub fn bar(total: u64, unit: &str) -> ProgressBar {
    let template = format!("[{{bar:30}}] {{pos}}/{{len}} {unit}, {{elapsed}} elapsed, ~{{eta}} left");
    let style = ProgressStyle::with_template(&template).expect("a valid template").progress_chars("#>.");
    ProgressBar::new(total).with_style(style)
}
