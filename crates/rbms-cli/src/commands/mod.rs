//! One module per command; each turns its arguments into core calls,
//! writes its files, and renders its report (typed `Serialize` structs for
//! `--json`). No command plans, fits or runs MFMC itself: that is
//! `rbms_core::method`'s.

mod collect;
mod demo;
mod evaluate;
mod experiment;
mod fit;
mod mfmc;
mod sensitivity;

use anyhow::Result;
use rbms_core::domains::registry::Registry;

use crate::args::{Cli, Command};

/// Run a parsed command line with the domains of `registry`.
pub fn run(registry: &Registry, cli: Cli) -> Result<()> {
    match cli.command {
        Command::Collect(a) => collect::run(registry, a),
        Command::Fit(a) => fit::run(registry, a),
        Command::Evaluate(a) => evaluate::run(registry, a),
        Command::Mfmc(a) => mfmc::run(registry, a),
        Command::Sensitivity(a) => sensitivity::run(registry, a),
        Command::Demo(a) => demo::run(registry, a),
        Command::Experiment(c) => experiment::run(registry, c),
    }
}
