//! `rbms`: collect data, fit models (ML, trimmed ML), plan, and evaluate on
//! the simulated true systems. All numeric work lives in `rbms-core`; this
//! crate parses arguments, reads and writes files, and prints.

mod atomic;
mod commands;
mod dataset_file;
mod domains;
mod experiment;
mod model_file;
mod plot;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = commands::Cli::parse();
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&format!("{e:#}")));
            ExitCode::FAILURE
        }
    }
}

/// Error chains from parsers (TOML, JSON) may span lines; the CLI reports
/// every error on one line.
fn one_line(message: &str) -> String {
    message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}
