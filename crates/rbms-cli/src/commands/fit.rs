//! `rbms fit`: a method on a dataset file, to a model file.

use std::collections::HashSet;
use std::time::Instant;

use anyhow::{bail, Result};
use rbms_core::domains::registry::Registry;
use rbms_core::method::{self, FitReport};
use rbms_core::task::Named;
use rbms_core::Method;
use rbms_io::dataset_file;
use rbms_io::model_file::{DataSource, FitSection, ModelFile};
use serde::Serialize;

use crate::args::FitArgs;
use crate::render::{self, print_json, progress_bar, value_or_failed};
use crate::settings;

#[derive(Serialize)]
struct FitOutput<'a> {
    method: &'static str,
    parameters: &'a Named,
    /// Method-specific numbers (the model file's `fit` section).
    fit: &'a FitSection,
    out: String,
}

pub fn run(registry: &Registry, a: FitArgs) -> Result<()> {
    if !a.method.learns() {
        bail!("--method true-model learns nothing; use `rbms evaluate --model true`");
    }
    let method_settings = a.method_settings()?;
    let built = settings::build_for_data(registry, &a.domain, &a.data)?;
    let d = built.domain.as_ref();
    let path = a.data.display().to_string();
    let (fit, source) = if a.method == Method::MlTabular {
        // The tabular model needs only counts: it is fitted while the file
        // is read, without the dataset in memory.
        let started = Instant::now();
        let (mut transitions, mut episodes) = (0, HashSet::new());
        let model = method::tabular_model_streamed(d, d.options().unvisited, |add| {
            transitions = dataset_file::read_each(&a.data, d.task(), |t| {
                episodes.insert(t.episode);
                add(&t)
            })?;
            Ok::<(), anyhow::Error>(())
        })?;
        let source = DataSource {
            path,
            transitions,
            episodes: episodes.len(),
        };
        (method::tabular_fit(model, started), source)
    } else {
        let data = dataset_file::read(&a.data, d.task())?;
        let bar = progress_bar(
            method_settings.rbms.budget,
            a.quiet || a.output.json || !a.method.searches(),
            "evaluations",
            "RBMS search",
        );
        let fit = method::fit(d, a.method, &data, &method_settings, a.seed, &|used| {
            bar.set_position(used as u64)
        })?;
        bar.finish_and_clear();
        let source = DataSource {
            path,
            transitions: data.len(),
            episodes: data.episode_count(),
        };
        (fit, source)
    };
    // `--json` output is the same on every run: no wall times.
    let report = if a.output.json {
        fit.report.clone().without_timings()
    } else {
        fit.report.clone()
    };
    let model = ModelFile::of_fit(&built, &fit, report, source)?;
    model.write(&a.out)?;
    let out = FitOutput {
        method: a.method.name(),
        parameters: &model.parameters,
        fit: &model.fit,
        out: a.out.display().to_string(),
    };
    if a.output.json {
        return print_json(&out);
    }
    let params = render::parameters(&model.parameters, " = ", 6);
    match &model.fit.report {
        FitReport::Tabular(t) => println!(
            "tabular: {} visited (node, action) pairs, {} successor entries, {:.1} MiB -> {}",
            t.visited_pairs,
            t.entries,
            t.memory_bytes as f64 / (1024.0 * 1024.0),
            out.out
        ),
        FitReport::Rbms(r) => {
            println!(
                "{}: {params}  (J = {}, J at the ML start = {}, {} evaluations, {} failed) -> {}",
                out.method,
                value_or_failed(r.value),
                value_or_failed(r.value_ml),
                r.evaluations,
                r.failed_evaluations,
                out.out
            );
            if let Some(s) = &r.selection {
                println!("  {}", s.reason);
            }
            println!("  {}", r.trust_summary());
        }
        FitReport::Ml(m) => println!(
            "{}: {params}  (mean squared scaled residual {:.4e} over {} transitions) -> {}",
            out.method, m.mse, m.transitions, out.out
        ),
        FitReport::TrueModel => unreachable!("rejected above"),
    }
    Ok(())
}
