//! `rbms collect`: training episodes of the behaviour policy to a CSV.

use anyhow::{bail, Result};
use rbms_core::domains::registry::Registry;
use rbms_core::experiment::training_data;
use rbms_io::dataset_file;
use serde::Serialize;

use crate::args::CollectArgs;
use crate::render::print_json;
use crate::settings;

#[derive(Serialize)]
struct CollectReport<'a> {
    domain: &'a str,
    out: String,
    episodes: usize,
    transitions: usize,
    terminated_episodes: usize,
    seed: u64,
}

pub fn run(registry: &Registry, a: CollectArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    super::check_outputs(&[], &[("--out", &a.out)])?;
    let built = settings::build(registry, &a.domain)?;
    let d = built.domain.as_ref();
    let data = training_data(d, a.episodes, a.seed)?;
    dataset_file::write(&a.out, d.task(), &data)?;
    let report = CollectReport {
        domain: &built.name,
        out: a.out.display().to_string(),
        episodes: a.episodes,
        transitions: data.len(),
        terminated_episodes: data.iter().filter(|t| t.terminated).count(),
        seed: a.seed,
    };
    if a.output.json {
        return print_json(&report);
    }
    println!(
        "wrote {} transitions from {} episodes ({} reached a terminal state) to {}",
        report.transitions, report.episodes, report.terminated_episodes, report.out
    );
    Ok(())
}
