//! `rbms fit`: methods on a dataset file, each to a model file.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rbms_core::domains::registry::Registry;
use rbms_core::method::{self, Fit, FitReport, Learner};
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
    let methods = distinct_learners(&a.methods)?;
    let outs = out_paths(&a.out, &methods)?;
    let outputs: Vec<_> = outs.iter().map(|o| ("--out", o.as_path())).collect();
    super::check_outputs(&[("--data", &a.data)], &outputs)?;
    let method_settings = a.method_settings()?;
    let built = settings::build_for_data(registry, &a.domain, &a.data)?;
    let d = built.domain.as_ref();
    let path = a.data.display().to_string();
    let fits: Vec<(Fit, DataSource)> = if methods == [Method::MlTabular] {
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
        vec![(method::tabular_fit(model, started), source)]
    } else {
        let data = dataset_file::read(&a.data, d.task())?;
        let source = DataSource {
            path,
            transitions: data.len(),
            episodes: data.episode_count(),
        };
        // One learner: the methods share ML's fit, the index and the search.
        let learner = Learner::new(d, &data);
        let mut fits = Vec::with_capacity(methods.len());
        for &m in &methods {
            let bar = progress_bar(
                method_settings
                    .rbms
                    .evaluations_at_most(m == Method::RbmsPs),
                a.quiet || a.output.json || !m.searches(),
                "evaluations",
                &format!("{} search", m.name()),
            );
            let fit = learner.fit(m, &method_settings, a.seed, &|used| {
                bar.set_position(used as u64)
            })?;
            bar.finish_and_clear();
            fits.push((fit, source.clone()));
        }
        fits
    };
    // Methods that share ML's fit share its warning: said once.
    let mut warned: Vec<String> = Vec::new();
    for w in fits.iter().filter_map(|(fit, _)| fit.report.warning()) {
        if !warned.contains(&w) {
            eprintln!("warning: {w}");
            warned.push(w);
        }
    }
    let mut outputs = Vec::with_capacity(fits.len());
    for ((fit, source), out) in fits.into_iter().zip(&outs) {
        // `--json` output is the same on every run: no wall times.
        let report = if a.output.json {
            fit.report.clone().without_timings()
        } else {
            fit.report.clone()
        };
        let model = ModelFile::of_fit(&built, &fit, report, source)?;
        model.write(out)?;
        if !a.output.json {
            print_fit(fit.method.name(), &model, out);
        }
        outputs.push((fit.method.name(), model, out.display().to_string()));
    }
    if a.output.json {
        let json: Vec<FitOutput<'_>> = outputs
            .iter()
            .map(|(method, model, out)| FitOutput {
                method,
                parameters: &model.parameters,
                fit: &model.fit,
                out: out.clone(),
            })
            .collect();
        return match json.as_slice() {
            [one] => print_json(one),
            several => print_json(&several),
        };
    }
    Ok(())
}

/// The methods asked for, each a learner and named once.
fn distinct_learners(methods: &[Method]) -> Result<Vec<Method>> {
    let mut seen: Vec<Method> = Vec::with_capacity(methods.len());
    for &m in methods {
        if !m.learns() {
            bail!("--method true-model learns nothing; use `rbms evaluate --model true`");
        }
        if seen.contains(&m) {
            bail!("--method {} is given twice", m.name());
        }
        seen.push(m);
    }
    Ok(seen)
}

/// Where each method's model file goes: `out` itself for one method, else
/// `out/<method>.json` (the directory created if missing).
fn out_paths(out: &Path, methods: &[Method]) -> Result<Vec<PathBuf>> {
    if let [_] = methods {
        return Ok(vec![out.to_path_buf()]);
    }
    if out.exists() && !out.is_dir() {
        bail!(
            "--out {} is a file, but {} methods need a directory for their model files",
            out.display(),
            methods.len()
        );
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating the output directory {}", out.display()))?;
    Ok(methods
        .iter()
        .map(|m| out.join(format!("{}.json", m.name())))
        .collect())
}

/// The one-paragraph text summary of a written model file.
fn print_fit(method: &str, model: &ModelFile, out: &Path) {
    let out = out.display();
    let params = render::parameters(&model.parameters, " = ", 6);
    match &model.fit.report {
        FitReport::Tabular(t) => println!(
            "tabular: {} visited (node, action) pairs, {} successor entries, {:.1} MiB -> {out}",
            t.visited_pairs,
            t.entries,
            t.memory_bytes as f64 / (1024.0 * 1024.0),
        ),
        FitReport::Rbms(r) => {
            println!(
                "{method}: {params}  (J = {}, J at the ML start = {}, {} evaluations, {} failed) -> {out}",
                value_or_failed(r.value),
                value_or_failed(r.value_ml),
                r.evaluations,
                r.failed_evaluations,
            );
            if let Some(s) = &r.selection {
                println!("  {}", s.reason);
            }
            println!("  {}", r.trust_summary());
        }
        FitReport::Ml(m) => println!(
            "{method}: {params}  (mean squared scaled residual {:.4e} over {} transitions) -> {out}",
            m.mse, m.transitions
        ),
        FitReport::TrueModel => unreachable!("true-model learns nothing: refused above"),
    }
}
