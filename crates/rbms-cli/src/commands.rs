//! Command-line interface: argument types and one function per command.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use rbms_core::fit::MlFit;
use rbms_core::mfmc::{sparsity, Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
use rbms_core::pipeline::{self, MlData, RbmsSettings, Strategy};
use rbms_core::planner::ValueIteration;
use rbms_core::rollout::{collect, evaluate, Evaluation};
use rbms_core::search::{CompassSearch, GradientAscent, RbmsConfig};
use rbms_core::tabular::TabularPolicy;
use rbms_core::task::Bound;
use rbms_core::{Domain, Policy};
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
    /// Estimate a model's policy return from a dataset by MFMC, with diagnostics.
    Mfmc(MfmcCmdArgs),
    /// Quick demonstration: collect, fit ML, evaluate ML against the true model.
    Demo(DemoArgs),
    /// Run the paper's experiments (or your own) into a results store, and report them.
    #[command(subcommand)]
    Experiment(ExperimentCommand),
}

#[derive(Subcommand, Debug)]
enum ExperimentCommand {
    /// Run an experiment's jobs that are not in the store yet.
    Run(ExperimentRunArgs),
    /// Aggregate stored results into CSV and plots.
    Report(ExperimentReportArgs),
    /// Merge shard stores into one.
    Merge(ExperimentMergeArgs),
    /// List the built-in experiments.
    List,
    /// Print a built-in experiment's TOML (copy it to make your own).
    Show {
        /// Built-in experiment name.
        name: String,
    },
}

#[derive(Args, Debug)]
struct ExperimentRunArgs {
    /// A built-in experiment (fig2, fig3a, ...) or a TOML file.
    experiment: String,
    /// Profile: `quick` (minutes) or `paper` (the paper's sizes).
    #[arg(long, default_value = "quick")]
    profile: String,
    /// The results store (SQLite; created if missing).
    #[arg(long, default_value = "results.db")]
    store: PathBuf,
    /// Run only shard K of N (0 <= K < N), e.g. `--shard $SLURM_ARRAY_TASK_ID/8`.
    #[arg(long)]
    shard: Option<crate::experiment::runner::Shard>,
    /// Do not show a progress bar or the summary table.
    #[arg(long)]
    quiet: bool,
    /// After the run, write the report (CSV and plots) to this directory.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct ExperimentReportArgs {
    /// A built-in experiment or a TOML file.
    experiment: String,
    #[arg(long, default_value = "quick")]
    profile: String,
    #[arg(long, default_value = "results.db")]
    store: PathBuf,
    /// Output directory for `<name>.csv`, `<name>.png` and `<name>.svg`.
    #[arg(long, default_value = "results")]
    out: PathBuf,
}

#[derive(Args, Debug)]
struct ExperimentMergeArgs {
    /// Shard stores to merge.
    #[arg(required = true)]
    stores: Vec<PathBuf>,
    /// The merged store (created if missing).
    #[arg(long)]
    into: PathBuf,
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
    /// Reward Based Model Search, started from the ML fit.
    Rbms,
    /// The large tabular Markov model over the planner's grid (ML counts).
    Tabular,
}

impl FitMethod {
    fn name(self) -> &'static str {
        match self {
            FitMethod::Ml => "ml",
            FitMethod::MlTrimmed => "ml-trimmed",
            FitMethod::Rbms => "rbms",
            FitMethod::Tabular => "tabular",
        }
    }
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum SearchKind {
    /// Finite-difference gradient ascent (the paper's).
    Gradient,
    /// Compass (pattern) search.
    Compass,
}

#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum OnExhausted {
    /// Fail with an error.
    Fail,
    /// End the episode at the worst reward for the remaining steps (reported).
    Pessimistic,
}

/// MFMC settings shared by `fit --method rbms` and `mfmc`.
#[derive(Args, Debug, Clone)]
struct MfmcArgs {
    /// Number of MFMC artificial episodes `p`.
    #[arg(long = "episodes-p", default_value_t = 10)]
    episodes_p: usize,
    /// Seed of the MFMC start states.
    #[arg(long = "mfmc-seed", default_value_t = 0)]
    mfmc_seed: u64,
}

/// RBMS search settings.
#[derive(Args, Debug, Clone)]
struct SearchArgs {
    /// Search strategy.
    #[arg(long, value_enum, default_value = "gradient")]
    search: SearchKind,
    /// Random restarts in addition to the ML start.
    #[arg(long, default_value_t = 4)]
    restarts: usize,
    /// Objective evaluations for the whole search.
    #[arg(long, default_value_t = 200)]
    budget: usize,
    /// What MFMC does when the data run out during the search.
    #[arg(long = "on-exhausted", value_enum, default_value = "pessimistic")]
    on_exhausted: OnExhausted,
    #[command(flatten)]
    mfmc: MfmcArgs,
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
    /// Seed of the random least-squares starts and RBMS restarts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    rbms: SearchArgs,
    /// Do not show a progress bar.
    #[arg(long)]
    quiet: bool,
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
struct MfmcCmdArgs {
    #[command(flatten)]
    domain: DomainArgs,
    /// Dataset file (CSV).
    #[arg(long)]
    data: PathBuf,
    /// A model file, or `true` for the true-model planner's policy.
    #[arg(long)]
    model: String,
    #[command(flatten)]
    mfmc: MfmcArgs,
    /// What MFMC does when the data run out.
    #[arg(long = "on-exhausted", value_enum, default_value = "fail")]
    on_exhausted: OnExhausted,
    /// Also estimate the data's k-sparsity alpha_{pT} from this many random probes per action (0: skip).
    #[arg(long = "sparsity-probes", default_value_t = 0)]
    sparsity_probes: usize,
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
        Command::Mfmc(a) => cmd_mfmc(a),
        Command::Demo(a) => cmd_demo(a),
        Command::Experiment(c) => cmd_experiment(c),
    }
}

fn print_json(value: &impl Serialize) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

fn build(d: &DomainArgs) -> Result<BuiltDomain> {
    domains::build(&d.domain, &d.sets)
}

/// Build the domain for a dataset file: an action set the file declares
/// configures a domain whose action set is a setting (unless `--set
/// actions=...` is given); reading the file then checks that the sets agree.
fn build_for_data(d: &DomainArgs, data: &Path) -> Result<BuiltDomain> {
    // `--set` is checked first, before the file is opened.
    let built = build(d)?;
    let mut table = domains::parse_sets(&d.sets)?;
    let configurable = built.config.get(domains::ACTIONS_KEY).is_some()
        && !table.contains_key(domains::ACTIONS_KEY);
    let declared = dataset_file::declared_actions(data)?;
    let Some(actions) = declared.filter(|_| configurable) else {
        return Ok(built);
    };
    let shown = format!("{actions:?}");
    let values = actions.into_iter().map(toml::Value::Float).collect();
    table.insert(domains::ACTIONS_KEY.into(), toml::Value::Array(values));
    // The file, not `--set`, is at fault if the domain refuses them.
    domains::build_table(&d.domain, table).map_err(|e| {
        anyhow::anyhow!(
            "{}: line 1: the declared actions {shown} are not valid for domain `{}`: {}",
            data.display(),
            d.domain,
            e.root_cause()
        )
    })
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

impl OnExhausted {
    fn rule(self) -> Exhaustion {
        match self {
            OnExhausted::Fail => Exhaustion::Fail,
            OnExhausted::Pessimistic => Exhaustion::Pessimistic,
        }
    }
}

impl SearchArgs {
    fn settings(&self, starts: usize, seed: u64) -> RbmsSettings {
        RbmsSettings {
            strategy: match self.search {
                SearchKind::Gradient => Strategy::Gradient(GradientAscent::default()),
                SearchKind::Compass => Strategy::Compass(CompassSearch::default()),
            },
            search: RbmsConfig {
                restarts: self.restarts,
                budget: self.budget,
                seed,
            },
            mfmc: MfmcConfig {
                episodes: self.mfmc.episodes_p,
                on_exhausted: self.on_exhausted.rule(),
                seed: self.mfmc.mfmc_seed,
                trace: false,
            },
            ml: MlFit {
                starts,
                seed,
                ..MlFit::default()
            },
        }
    }
}

fn ml_data(method: FitMethod) -> MlData {
    if method == FitMethod::MlTrimmed {
        MlData::Trimmed
    } else {
        MlData::All
    }
}

#[derive(Serialize)]
struct FitReport {
    method: &'static str,
    parameters: BTreeMap<String, f64>,
    /// Method-specific details (residual; for RBMS the search and its trace).
    fit: serde_json::Value,
    out: String,
}

fn progress_bar(budget: usize, quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(budget as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:30}] {pos}/{len} evaluations, {elapsed} elapsed, ETA {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_message("RBMS search");
    bar
}

fn cmd_fit(a: FitArgs) -> Result<()> {
    let built = build_for_data(&a.domain, &a.data)?;
    let d = built.domain.as_ref();
    let data = dataset_file::read(&a.data, d.task())?;
    let (theta, fit) = match a.method {
        FitMethod::Tabular => {
            let started = std::time::Instant::now();
            let model = pipeline::fit_tabular(d, &data)?;
            let info = serde_json::json!({
                "unvisited": d.unvisited(),
                "visited_pairs": model.visited_pairs(),
                "entries": model.entries(),
                "memory_bytes": model.memory_bytes(),
                "data_hash": model_file::file_hash(&a.data)?,
                "fit_seconds": if a.output.json { None } else { Some(started.elapsed().as_secs_f64()) },
            });
            (Vec::new(), info)
        }
        FitMethod::Ml | FitMethod::MlTrimmed => {
            let ml = MlFit {
                starts: a.starts,
                seed: a.seed,
                ..MlFit::default()
            };
            let fit = pipeline::fit_ml(d, &data, ml_data(a.method), &ml)?;
            let info = serde_json::json!({
                "mse": fit.mse,
                "transitions": fit.transitions,
                "residual_scales": fit.scales,
                "starts": a.starts,
                "seed": a.seed,
            });
            (fit.theta, info)
        }
        FitMethod::Rbms => {
            let settings = a.rbms.settings(a.starts, a.seed);
            let bar = progress_bar(settings.search.budget, a.quiet || a.output.json);
            let started = std::time::Instant::now();
            let out =
                pipeline::fit_rbms(d, &data, &settings, &|used| bar.set_position(used as u64))?;
            bar.finish_and_clear();
            let s = &out.search;
            let trace: Vec<serde_json::Value> = s
                .trace
                .iter()
                .map(|t| serde_json::json!({"start": t.start, "theta": model_file::named(d, &t.theta), "J": t.value}))
                .collect();
            let info = serde_json::json!({
                "J": s.best.value,
                "J_ml": s.first_start.value,
                "ml_parameters": model_file::named(d, &out.ml.theta),
                "ml_mse": out.ml.mse,
                "search": match a.rbms.search { SearchKind::Gradient => "gradient", SearchKind::Compass => "compass" },
                "restarts": a.rbms.restarts,
                "budget": a.rbms.budget,
                "evaluations": s.evaluations,
                "failed_evaluations": s.failed_evaluations,
                "episodes_p": a.rbms.mfmc.episodes_p,
                "mfmc_seed": a.rbms.mfmc.mfmc_seed,
                "mfmc": s.best.estimate.as_ref().map(mfmc_json),
                "seed": a.seed,
                "wall_seconds": if a.output.json { None } else { Some(started.elapsed().as_secs_f64()) },
                "trace": trace,
            });
            (s.best.theta.clone(), info)
        }
    };
    let parameters = model_file::named(d, &theta);
    let model = ModelFile {
        format: model_file::FORMAT.into(),
        domain: d.name().into(),
        domain_config: built.config.clone(),
        model_class: if a.method == FitMethod::Tabular {
            model_file::TABULAR_CLASS.into()
        } else {
            d.model_class().name().into()
        },
        parameters: parameters.clone(),
        method: a.method.name().into(),
        fit: fit.clone(),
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
        fit,
        out: a.out.display().to_string(),
    };
    if a.output.json {
        return print_json(&report);
    }
    let params: Vec<String> = report
        .parameters
        .iter()
        .map(|(k, v)| format!("{k} = {v:.6}"))
        .collect();
    match a.method {
        FitMethod::Tabular => println!(
            "tabular: {} visited (node, action) pairs, {} successor entries, {:.1} MiB -> {}",
            report.fit["visited_pairs"],
            report.fit["entries"],
            report.fit["memory_bytes"].as_f64().unwrap_or(0.0) / (1024.0 * 1024.0),
            report.out
        ),
        FitMethod::Rbms => println!(
            "rbms: {}  (J = {}, J at the ML start = {}, {} evaluations, {} failed) -> {}",
            params.join(", "),
            fmt_opt(report.fit["J"].as_f64()),
            fmt_opt(report.fit["J_ml"].as_f64()),
            report.fit["evaluations"],
            report.fit["failed_evaluations"],
            report.out
        ),
        _ => println!(
            "{}: {}  (mean squared scaled residual {:.4e} over {} transitions) -> {}",
            report.method,
            params.join(", "),
            report.fit["mse"].as_f64().unwrap_or(f64::NAN),
            report.fit["transitions"],
            report.out
        ),
    }
    Ok(())
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "failed".to_string(), |v| format!("{v:.2}"))
}

fn mfmc_json(e: &rbms_core::mfmc::MfmcEstimate) -> serde_json::Value {
    serde_json::json!({
        "mean_return": e.mean_return,
        "standard_error": e.standard_error,
        "returns": e.returns,
        "mean_match_distance": e.mean_match_distance,
        "max_match_distance": e.max_match_distance,
        "transitions_used": e.transitions_used,
        "exhausted_episodes": e.exhausted_episodes,
    })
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

/// Plan with the model named by `--model` (`true`, a parametric model
/// file, or a tabular one) and hand its policy to `f`.
fn with_policy<T>(
    d: &dyn Domain,
    model: &str,
    f: impl FnOnce(&dyn Policy) -> Result<T>,
) -> Result<T> {
    let task = d.task();
    let planner = ValueIteration::new(d.grid(), task)?;
    if model == "true" {
        let m = pipeline::true_model(d)?;
        let plan = planner.plan(task, m)?;
        return f(&plan.policy(task, m));
    }
    let path = Path::new(model);
    let file = ModelFile::read(path)?;
    if file.method == FitMethod::Tabular.name() {
        let tabular = file.tabular(path, d, planner.grid())?;
        let plan = tabular.plan(&planner, task);
        return f(&TabularPolicy {
            model: &tabular,
            plan: &plan,
        });
    }
    let theta = file.theta(path, d)?;
    let m = Bound {
        class: d.model_class(),
        theta: &theta,
    };
    let plan = planner.plan(task, &m)?;
    f(&plan.policy(task, &m))
}

fn cmd_evaluate(a: EvaluateArgs) -> Result<()> {
    let built = build(&a.domain)?;
    let d = built.domain.as_ref();
    if a.rollouts == 0 {
        bail!("--rollouts must be at least 1");
    }
    let eval = with_policy(d, &a.model, |p| {
        Ok(evaluate(d.system(), p, a.rollouts, a.seed))
    })?;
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

fn cmd_mfmc(a: MfmcCmdArgs) -> Result<()> {
    let built = build_for_data(&a.domain, &a.data)?;
    let d = built.domain.as_ref();
    let data = dataset_file::read(&a.data, d.task())?;
    let task = d.task();
    let config = MfmcConfig {
        episodes: a.mfmc.episodes_p,
        on_exhausted: a.on_exhausted.rule(),
        seed: a.mfmc.mfmc_seed,
        trace: false,
    };
    let index = MfmcIndex::new(&data, task, d.distance())?;
    let estimator = MfmcEstimator::new(task, &data, &index, config)?;
    let estimate = with_policy(d, &a.model, |p| Ok(estimator.estimate(p)?))?;
    let alpha = if a.sparsity_probes > 0 {
        let k = a.mfmc.episodes_p * task.horizon();
        Some(sparsity(
            &data,
            task,
            &d.distance(),
            k,
            a.sparsity_probes,
            a.mfmc.mfmc_seed,
        )?)
    } else {
        None
    };
    let mut report = mfmc_json(&estimate);
    report["model"] = serde_json::json!(a.model);
    report["episodes_p"] = serde_json::json!(a.mfmc.episodes_p);
    report["dataset_transitions"] = serde_json::json!(data.len());
    report["sparsity_alpha_pT"] = serde_json::json!(alpha);
    if a.output.json {
        return print_json(&report);
    }
    println!(
        "{}: MFMC estimate {:.2} +- {:.2} over p = {} episodes; {} transitions used of {}; match distance mean {:.4}, max {:.4}{}{}",
        a.model,
        estimate.mean_return,
        estimate.standard_error,
        a.mfmc.episodes_p,
        estimate.transitions_used,
        data.len(),
        estimate.mean_match_distance,
        estimate.max_match_distance,
        if estimate.exhausted_episodes > 0 {
            format!("; {} episodes ran out of data (pessimistic fill)", estimate.exhausted_episodes)
        } else {
            String::new()
        },
        alpha.map_or_else(String::new, |v| format!("; sparsity alpha_pT ~ {v:.4}"))
    );
    Ok(())
}

#[derive(Serialize)]
struct DemoRow {
    method: String,
    parameters: Option<BTreeMap<String, f64>>,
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
    let truth = pipeline::plan_and_evaluate(d, pipeline::true_model(d)?, a.rollouts, a.seed)?;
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
        let ml = MlFit {
            seed: a.seed,
            ..MlFit::default()
        };
        let fit = pipeline::fit_ml(d, &data, ml_data(m), &ml)?;
        let model = Bound {
            class: d.model_class(),
            theta: &fit.theta,
        };
        let e = pipeline::plan_and_evaluate(d, &model, a.rollouts, a.seed)?;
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

fn cmd_experiment(c: ExperimentCommand) -> Result<()> {
    use crate::experiment::{report, runner, spec, store::Store};
    match c {
        ExperimentCommand::Run(a) => {
            let spec = spec::ExperimentSpec::load(&a.experiment)?;
            let summary = runner::run(&spec, &a.profile, &a.store, a.shard, a.quiet)?;
            let records = Store::open(&a.store)?.records(Some(&spec.name), Some(&a.profile))?;
            if !a.quiet {
                if spec.kind == spec::Kind::Sweep {
                    print!("{}", report::summary_table(&spec, &records));
                }
                println!(
                    "{}: {} jobs run, {} already in {}, {} failed",
                    spec.name,
                    summary.ran,
                    summary.skipped,
                    a.store.display(),
                    summary.failed
                );
            }
            if let Some(out) = &a.report {
                for path in report::write_report(&spec, &records, out)? {
                    println!("wrote {}", path.display());
                }
            }
            Ok(())
        }
        ExperimentCommand::Report(a) => {
            let spec = spec::ExperimentSpec::load(&a.experiment)?;
            spec.profile(&a.profile)?;
            if !a.store.exists() {
                bail!(
                    "{}: no such results store (run the experiment first)",
                    a.store.display()
                );
            }
            let records = Store::open(&a.store)?.records(Some(&spec.name), Some(&a.profile))?;
            for path in report::write_report(&spec, &records, &a.out)? {
                println!("wrote {}", path.display());
            }
            Ok(())
        }
        ExperimentCommand::Merge(a) => {
            let mut into = Store::open(&a.into)?;
            for path in &a.stores {
                if !path.exists() {
                    bail!("{}: no such results store", path.display());
                }
                let (added, same) = into.merge_from(&Store::open(path)?, path)?;
                println!(
                    "{}: {added} records added, {same} already present",
                    path.display()
                );
            }
            Ok(())
        }
        ExperimentCommand::List => {
            for (name, text) in spec::BUILT_IN {
                let s = spec::ExperimentSpec::parse(text, name)?;
                println!(
                    "{name:<8} {} (profiles: {})",
                    s.title,
                    s.profiles.keys().cloned().collect::<Vec<_>>().join(", ")
                );
            }
            Ok(())
        }
        ExperimentCommand::Show { name } => match spec::BUILT_IN.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => {
                print!("{text}");
                Ok(())
            }
            None => bail!("no built-in experiment `{name}`"),
        },
    }
}
