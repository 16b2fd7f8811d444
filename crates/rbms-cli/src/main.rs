//! `rbms`: collect data, fit models (ML, trimmed ML), plan, and evaluate on
//! the simulated true systems. All numeric work lives in `rbms-core`; this
//! crate parses arguments, reads and writes files, and prints.

mod atomic;
mod commands;
mod dataset_file;
mod domains;
mod model_file;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = commands::Cli::parse();
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
