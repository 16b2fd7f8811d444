//! The `rbms` command line as a library: a program that links it can run
//! the whole CLI over its own domains by registering them first.
//!
//! ```no_run
//! use rbms_core::domains::registry::Registry;
//!
//! let mut registry = Registry::builtin();
//! // registry.register::<MyConfig, _>("my-rig", "my rig", MyDomain::new);
//! std::process::exit(rbms::main_with(&registry));
//! ```
//!
//! All numeric work lives in `rbms-core` and the file formats (datasets,
//! model files, atomic writes) in `rbms-io`; this crate parses arguments
//! (`args`), converts them to core settings (`settings`), runs one module
//! per command (`commands`), stores experiments (`experiment::store`), and
//! prints (`render`, `plot`).

mod args;
mod commands;
mod experiment;
mod plot;
mod render;
mod settings;

use std::ffi::OsString;

use rbms_core::domains::registry::Registry;

pub use args::Cli;

/// Run the CLI on the process's arguments; returns the exit code. Errors
/// are printed on one line to stderr.
pub fn main_with(registry: &Registry) -> i32 {
    run_from(registry, std::env::args_os())
}

/// Run the CLI on `args` (the first is the program name).
pub fn run_from<I, T>(registry: &Registry, args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let parsed = args::command()
        .try_get_matches_from(args)
        .and_then(|matches| <Cli as clap::FromArgMatches>::from_arg_matches(&matches));
    let cli = match parsed {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return e.exit_code();
        }
    };
    match commands::run(registry, cli) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {}", one_line(&format!("{e:#}")));
            1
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
