//! `rbms evaluate`: plan with a model, score its policy on the true system.

use anyhow::Result;
use rbms_core::domains::registry::Registry;
use rbms_core::method;
use rbms_core::monitor::SILENT;
use rbms_core::rollout::Evaluation;
use rbms_io::model_file;
use serde::Serialize;

use crate::args::EvaluateArgs;
use crate::render::print_json;
use crate::settings;

#[derive(Serialize)]
pub struct EvaluateReport {
    model: String,
    mean_return: f64,
    standard_error: f64,
    rollouts: usize,
    reached_terminal: usize,
    mean_steps: f64,
    seed: u64,
}

impl EvaluateReport {
    fn new(model: String, e: &Evaluation, seed: u64) -> Self {
        Self {
            model,
            mean_return: e.mean_return,
            standard_error: e.standard_error,
            rollouts: e.episodes.len(),
            reached_terminal: e.episodes.iter().filter(|e| e.terminated).count(),
            mean_steps: e.mean_steps(),
            seed,
        }
    }
}

pub fn run(registry: &Registry, a: EvaluateArgs) -> Result<()> {
    let built = settings::build(registry, &a.domain)?;
    let d = built.domain.as_ref();
    if a.rollouts == 0 {
        anyhow::bail!("--rollouts must be at least 1");
    }
    let model = model_file::load(&a.model, registry, &built)?;
    let policy = model.plan(d)?;
    let eval = method::evaluate(d, &policy, a.rollouts, a.seed, SILENT)?;
    let report = EvaluateReport::new(a.model.clone(), &eval, a.seed);
    if a.output.json {
        return print_json(&report);
    }
    println!(
        "{}: mean return {:.2} +- {:.2} (standard error) over {} rollouts; {} reached a terminal state",
        report.model, report.mean_return, report.standard_error, report.rollouts, report.reached_terminal
    );
    Ok(())
}
