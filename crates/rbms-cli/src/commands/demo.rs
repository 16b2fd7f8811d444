//! `rbms demo`: collect, fit ML (and trimmed ML), and score each against
//! the true-model planner.

use anyhow::{bail, Result};
use rbms_core::domains::registry::Registry;
use rbms_core::experiment::training_data;
use rbms_core::method::{self, Method, MethodSettings};
use rbms_core::monitor::SILENT;
use rbms_core::task::Named;
use serde::Serialize;

use crate::args::DemoArgs;
use crate::render::{self, print_json};
use crate::settings;

#[derive(Serialize)]
struct DemoRow {
    method: Method,
    parameters: Option<Named>,
    mean_return: f64,
    standard_error: f64,
}

pub fn run(registry: &Registry, a: DemoArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let built = settings::build(registry, &a.domain)?;
    let d = built.domain.as_ref();
    let data = training_data(d, a.episodes, a.seed)?;
    // The true-model row needs the simulator's own dynamics over the
    // observed state (the hydrodynamic cart-pole's hidden fluid state has
    // none); the demo then compares the fits alone.
    let has_true_model = d.simulator().is_some_and(|s| s.true_dynamics.is_some());
    let mut methods = if has_true_model {
        vec![Method::TrueModel, Method::Ml]
    } else {
        vec![Method::Ml]
    };
    if d.options().relevant_region.is_some() {
        methods.push(Method::MlTrimmed);
    }
    let mut rows = Vec::new();
    for m in methods {
        let fit = method::fit(d, m, &data, &MethodSettings::default(), a.seed, SILENT)?;
        let e = method::evaluate(d, &fit.model.plan(d)?, a.rollouts, a.seed, SILENT)?;
        rows.push(DemoRow {
            method: m,
            parameters: fit.model.named_theta(d)?,
            mean_return: e.mean_return,
            standard_error: e.standard_error,
        });
    }
    if a.output.json {
        return print_json(&rows);
    }
    println!(
        "{} with {}; {} training episodes ({} transitions), {} rollouts per method, seed {}",
        built.name,
        if a.domain.sets.is_empty() {
            "default settings".to_string()
        } else {
            a.domain.sets.join(" ")
        },
        a.episodes,
        data.len(),
        a.rollouts,
        a.seed
    );
    println!(
        "{:<12} {:>12} {:>8}  parameters",
        "method", "true return", "+- se"
    );
    for r in &rows {
        let params = r
            .parameters
            .as_ref()
            .map(|p| render::parameters(p, "=", 5))
            .unwrap_or_else(|| "(true dynamics)".into());
        println!(
            "{:<12} {:>12.1} {:>8.1}  {}",
            r.method.name(),
            r.mean_return,
            r.standard_error,
            params
        );
    }
    Ok(())
}
