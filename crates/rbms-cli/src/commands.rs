//! Command-line interface: argument types and one function per command.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use rbms_core::fit::{FitResult, MlFit};
use rbms_core::planner::ValueIteration;
use rbms_core::rollout::{collect, evaluate, Evaluation};
use rbms_core::task::Bound;
use rbms_core::{Dataset, Domain, Dynamics};
use serde::Serialize;

use crate::dataset_file;
use crate::domains::{self, BuiltDomain};
use crate::model_file::{self, DataSource, ModelFile};

#[derive(Parser, Debug)]
#[command(
    name = "rbms",
    version,
    about = "Reward Based Model Search: batch model-based RL with misspecified model classes"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Collect training episodes from the true system with the domain's behaviour policy.
    Collect(CollectArgs),
    /// Fit a model class to a dataset and write a model file.
    Fit(FitArgs),
    /// Plan with a model and measure the policy's return on the true system.
    Evaluate(EvaluateArgs),
    /// Quick demonstration: collect, fit ML, evaluate ML against the true model.
    Demo(DemoArgs),
}

#[derive(Args, Debug, Clone)]
struct DomainArgs {
    /// The domain (true system, task and model class).
    #[arg(long, default_value = "mountain-car")]
    domain: String,
    /// Override a domain config field, e.g. `--set rock=0.005` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

#[derive(Args, Debug, Clone, Copy)]
struct OutputArgs {
    /// Print machine-readable JSON on stdout instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct CollectArgs {
    #[command(flatten)]
    domain: DomainArgs,
    /// Number of episodes.
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// Seed of the data.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output dataset file (CSV).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    output: OutputArgs,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum FitMethod {
    /// Least squares on all transitions.
    Ml,
    /// Least squares on the domain's relevant region only.
    MlTrimmed,
}

impl FitMethod {
    fn name(self) -> &'static str {
        match self {
            FitMethod::Ml => "ml",
            FitMethod::MlTrimmed => "ml-trimmed",
        }
    }
}

#[derive(Args, Debug)]
struct FitArgs {
    #[command(flatten)]
    domain: DomainArgs,
    /// Dataset file (CSV, as written by `rbms collect`).
    #[arg(long)]
    data: PathBuf,
    #[arg(long, value_enum, default_value = "ml")]
    method: FitMethod,
    /// Number of least-squares starts.
    #[arg(long, default_value_t = 6)]
    starts: usize,
    /// Seed of the random starts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output model file (JSON).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    output: OutputArgs,
}

#[derive(Args, Debug)]
struct EvaluateArgs {
    #[command(flatten)]
    domain: DomainArgs,
    /// A model file, or `true` for the planner with the true dynamics.
    #[arg(long)]
    model: String,
    /// Number of true-system rollouts.
    #[arg(long, default_value_t = 100)]
    rollouts: usize,
    /// Seed of the evaluation rollouts (independent of the data's).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    output: OutputArgs,
}

#[derive(Args, Debug)]
struct DemoArgs {
    #[command(flatten)]
    domain: DomainArgs,
    /// Training episodes.
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    /// Seed of the data, the fits and the evaluation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of true-system rollouts per method.
    #[arg(long, default_value_t = 100)]
    rollouts: usize,
    #[command(flatten)]
    output: OutputArgs,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Collect(a) => cmd_collect(a),
        Command::Fit(a) => cmd_fit(a),
        Command::Evaluate(a) => cmd_evaluate(a),
        Command::Demo(a) => cmd_demo(a),
    }
}

fn print_json(value: &impl Serialize) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

fn build(d: &DomainArgs) -> Result<BuiltDomain> {
    domains::build(&d.domain, &d.sets)
}

#[derive(Serialize)]
struct CollectReport<'a> {
    domain: &'a str,
    out: String,
    episodes: usize,
    transitions: usize,
    terminated_episodes: usize,
    seed: u64,
}

fn cmd_collect(a: CollectArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let built = build(&a.domain)?;
    let d = built.domain.as_ref();
    let data = collect(
        d.system(),
        d.training_starts(),
        d.behaviour(),
        a.episodes,
        a.seed,
    );
    dataset_file::write(&a.out, d.task(), &data)?;
    let report = CollectReport {
        domain: d.name(),
        out: a.out.display().to_string(),
        episodes: a.episodes,
        transitions: data.len(),
        terminated_episodes: data.iter().filter(|t| t.terminated).count(),
        seed: a.seed,
    };
    if a.output.json {
        print_json(&report)
    } else {
        println!(
            "wrote {} transitions from {} episodes ({} reached a terminal state) to {}",
            report.transitions, report.episodes, report.terminated_episodes, report.out
        );
        Ok(())
    }
}

/// Fit ML (or trimmed ML) to `data` for `d`.
fn fit_ml(
    d: &dyn Domain,
    data: &Dataset,
    method: FitMethod,
    starts: usize,
    seed: u64,
) -> Result<FitResult> {
    let data = match method {
        FitMethod::Ml => data.clone(),
        FitMethod::MlTrimmed => {
            let Some(region) = d.relevant_region() else {
                bail!(
                    "domain `{}` defines no relevant region for ml-trimmed",
                    d.name()
                );
            };
            region.apply(data)
        }
    };
    if data.is_empty() {
        bail!("no transitions left to fit (the trimmed dataset is empty)");
    }
    let fit = MlFit {
        starts,
        seed,
        ..MlFit::default()
    };
    Ok(fit.fit(d.model_class(), &data)?)
}

#[derive(Serialize)]
struct FitReport<'a> {
    method: &'a str,
    parameters: std::collections::BTreeMap<String, f64>,
    mse: f64,
    transitions: usize,
    out: String,
}

fn cmd_fit(a: FitArgs) -> Result<()> {
    let built = build(&a.domain)?;
    let d = built.domain.as_ref();
    let data = dataset_file::read(&a.data, d.task())?;
    let fit = fit_ml(d, &data, a.method, a.starts, a.seed)?;
    let parameters = model_file::named(d, &fit.theta);
    let model = ModelFile {
        format: model_file::FORMAT.into(),
        domain: d.name().into(),
        domain_config: built.config.clone(),
        model_class: d.model_class().name().into(),
        parameters: parameters.clone(),
        method: a.method.name().into(),
        fit: serde_json::json!({
            "mse": fit.mse,
            "transitions": fit.transitions,
            "residual_scales": fit.scales,
            "starts": a.starts,
            "seed": a.seed,
        }),
        data: DataSource {
            path: a.data.display().to_string(),
            transitions: data.len(),
            episodes: data.episode_count(),
        },
    };
    model.write(&a.out)?;
    let report = FitReport {
        method: a.method.name(),
        parameters,
        mse: fit.mse,
        transitions: fit.transitions,
        out: a.out.display().to_string(),
    };
    if a.output.json {
        print_json(&report)
    } else {
        let params: Vec<String> = report
            .parameters
            .iter()
            .map(|(k, v)| format!("{k} = {v:.6}"))
            .collect();
        println!(
            "{}: {}  (mean squared scaled residual {:.4e} over {} transitions) -> {}",
            report.method,
            params.join(", "),
            report.mse,
            report.transitions,
            report.out
        );
        Ok(())
    }
}

/// Plan with `model` on the domain's grid and evaluate the greedy policy.
fn plan_and_evaluate(
    d: &dyn Domain,
    model: &dyn Dynamics,
    rollouts: usize,
    seed: u64,
) -> Result<Evaluation> {
    if rollouts == 0 {
        bail!("--rollouts must be at least 1");
    }
    let vi = ValueIteration::new(d.grid(), d.task())?;
    let plan = vi.plan(d.task(), model);
    Ok(evaluate(
        d.system(),
        &plan.policy(d.task(), model),
        rollouts,
        seed,
    ))
}

#[derive(Serialize)]
struct EvaluateReport {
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

fn true_dynamics(d: &dyn Domain) -> Result<&dyn Dynamics> {
    d.true_dynamics()
        .with_context(|| format!("domain `{}` has no true-model planner", d.name()))
}

fn cmd_evaluate(a: EvaluateArgs) -> Result<()> {
    let built = build(&a.domain)?;
    let d = built.domain.as_ref();
    let eval = if a.model == "true" {
        plan_and_evaluate(d, true_dynamics(d)?, a.rollouts, a.seed)?
    } else {
        let path = Path::new(&a.model);
        let theta = ModelFile::read(path)?.theta(path, d)?;
        let model = Bound {
            class: d.model_class(),
            theta: &theta,
        };
        plan_and_evaluate(d, &model, a.rollouts, a.seed)?
    };
    let report = EvaluateReport::new(a.model.clone(), &eval, a.seed);
    if a.output.json {
        print_json(&report)
    } else {
        println!(
            "{}: mean return {:.2} +- {:.2} (standard error) over {} rollouts; {} reached a terminal state",
            report.model, report.mean_return, report.standard_error, report.rollouts, report.reached_terminal
        );
        Ok(())
    }
}

#[derive(Serialize)]
struct DemoRow {
    method: String,
    parameters: Option<std::collections::BTreeMap<String, f64>>,
    mean_return: f64,
    standard_error: f64,
}

fn cmd_demo(a: DemoArgs) -> Result<()> {
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let built = build(&a.domain)?;
    let d = built.domain.as_ref();
    let data = collect(
        d.system(),
        d.training_starts(),
        d.behaviour(),
        a.episodes,
        a.seed,
    );
    let mut rows = Vec::new();
    let truth = plan_and_evaluate(d, true_dynamics(d)?, a.rollouts, a.seed)?;
    rows.push(DemoRow {
        method: "true-model".into(),
        parameters: None,
        mean_return: truth.mean_return,
        standard_error: truth.standard_error,
    });
    let mut methods = vec![FitMethod::Ml];
    if d.relevant_region().is_some() {
        methods.push(FitMethod::MlTrimmed);
    }
    for m in methods {
        let fit = fit_ml(d, &data, m, MlFit::default().starts, a.seed)?;
        let model = Bound {
            class: d.model_class(),
            theta: &fit.theta,
        };
        let e = plan_and_evaluate(d, &model, a.rollouts, a.seed)?;
        rows.push(DemoRow {
            method: m.name().into(),
            parameters: Some(model_file::named(d, &fit.theta)),
            mean_return: e.mean_return,
            standard_error: e.standard_error,
        });
    }
    if a.output.json {
        return print_json(&rows);
    }
    println!(
        "{} with {}; {} training episodes ({} transitions), {} rollouts per method, seed {}",
        d.name(),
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
            .map(|p| {
                p.iter()
                    .map(|(k, v)| format!("{k}={v:.5}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .unwrap_or_else(|| "(true dynamics)".into());
        println!(
            "{:<12} {:>12.1} {:>8.1}  {}",
            r.method, r.mean_return, r.standard_error, params
        );
    }
    Ok(())
}
