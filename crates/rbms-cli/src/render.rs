//! Output: JSON on stdout, the progress bar, and number formatting shared
//! by the commands' text reports.

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use rbms_core::task::Named;

/// Pretty JSON on stdout (the `--json` output of every command).
pub fn print_json(value: &impl Serialize) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

/// A progress bar over `len` units, hidden when `quiet`.
pub fn progress_bar(len: usize, quiet: bool, what: &str, message: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{msg:30}} [{{bar:30}}] {{pos}}/{{len}} {what}, {{elapsed}} elapsed, ETA {{eta}}"
        ))
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_message(message.to_string());
    bar
}

/// A value, or `failed` where there is none.
pub fn value_or_failed(v: Option<f64>) -> String {
    v.map_or_else(|| "failed".to_string(), |v| format!("{v:.2}"))
}

/// `name = value` pairs, comma-separated.
pub fn parameters(p: &Named, separator: &str, precision: usize) -> String {
    p.iter()
        .map(|(k, v)| format!("{k}{separator}{v:.precision$}"))
        .collect::<Vec<_>>()
        .join(if separator == "=" { " " } else { ", " })
}
