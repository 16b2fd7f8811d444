//! The command line's argument definitions (clap), and nothing else:
//! conversion to core settings is in `settings.rs`, execution in
//! `commands/`, output in `render.rs`. Choices (methods, search strategies,
//! exhaustion rules) come from the core's own name tables, so a new one
//! needs no change here.

use std::path::PathBuf;

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use clap::{Args, CommandFactory, Parser, Subcommand};
use rbms_core::method::{Acceptance, MethodSettings, MfmcSettings, DEFAULT_ROLLOUTS};
use rbms_core::mfmc::Exhaustion;
use rbms_core::search::SearchKind;
use rbms_core::sensitivity::SensitivitySettings;
use rbms_core::Method;

use crate::experiment::runner::Shard;

/// Training episodes of `collect` and `demo` when not given.
const DEFAULT_EPISODES: usize = 500;

/// A clap parser over a core enum's name table (canonical names and
/// aliases).
fn choice<T: Copy + Send + Sync + 'static>(
    all: &'static [T],
    name: fn(T) -> &'static str,
    aliases: fn(T) -> &'static [&'static str],
    help: fn(T) -> &'static str,
) -> impl TypedValueParser<Value = T> {
    let values = all.iter().map(move |&v| {
        PossibleValue::new(name(v))
            .aliases(aliases(v).iter().copied())
            .help(help(v))
    });
    PossibleValuesParser::new(values).map(move |given: String| {
        *all.iter()
            .find(|&&v| name(v) == given || aliases(v).contains(&given.as_str()))
            .expect("clap accepted only listed values")
    })
}

fn method_choice() -> impl TypedValueParser<Value = Method> {
    choice(&Method::ALL, Method::name, Method::aliases, Method::summary)
}

fn search_choice() -> impl TypedValueParser<Value = SearchKind> {
    choice(
        &SearchKind::ALL,
        SearchKind::name,
        |_| &[],
        SearchKind::summary,
    )
}

fn acceptance_choice() -> impl TypedValueParser<Value = Acceptance> {
    choice(
        &Acceptance::ALL,
        Acceptance::name,
        |_| &[],
        Acceptance::summary,
    )
}

/// A finite number: settings carry no NaN or infinity (the core would
/// refuse them anyway; refusing them here names the flag).
fn finite(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err("must be a finite number".into()),
        Err(e) => Err(e.to_string()),
    }
}

fn exhaustion_choice() -> impl TypedValueParser<Value = Exhaustion> {
    choice(
        &Exhaustion::ALL,
        Exhaustion::name,
        |_| &[],
        Exhaustion::summary,
    )
}

/// The command line, with each settings flag's default taken from the
/// core's settings (their `Default`, the one place a default is written)
/// and added to its help: `fit`'s from [`MethodSettings`], `mfmc`'s from
/// [`MfmcSettings`], `sensitivity`'s from [`SensitivitySettings`]. A flag
/// whose default depends on the method or the fit says so in its own help.
pub fn command() -> clap::Command {
    let defaults = [
        ("fit", defaults_of(&MethodSettings::default())),
        ("mfmc", defaults_of(&MfmcSettings::default())),
        ("sensitivity", defaults_of(&SensitivitySettings::default())),
    ];
    defaults
        .into_iter()
        .fold(Cli::command(), |cmd, (name, defaults)| {
            cmd.mut_subcommand(name, |sub| with_defaults(sub, &defaults))
        })
}

/// A settings struct's fields and their defaults, one level of sections
/// (`ml`, `rbms`) flattened; fields whose default is not a plain value
/// (`null`: it depends on the fit) are left out.
fn defaults_of(settings: &impl serde::Serialize) -> Vec<(String, String)> {
    use serde_json::Value;
    let plain = |(k, v): (&String, &Value)| match v {
        Value::String(s) => Some((k.clone(), s.clone())),
        Value::Number(_) | Value::Bool(_) => Some((k.clone(), v.to_string())),
        _ => None,
    };
    let Ok(Value::Object(fields)) = serde_json::to_value(settings) else {
        return Vec::new();
    };
    let mut out: Vec<(String, String)> = fields.iter().filter_map(plain).collect();
    for section in fields.values().filter_map(Value::as_object) {
        out.extend(section.iter().filter_map(plain));
    }
    out
}

/// `cmd` with `[default: value]` appended to the help of each argument
/// named like a field in `defaults` (clap names an argument by its field,
/// also in flattened groups).
fn with_defaults(cmd: clap::Command, defaults: &[(String, String)]) -> clap::Command {
    // Flags and arguments with a default of their own (clap shows it) are
    // left alone.
    let ids: Vec<String> = cmd
        .get_arguments()
        .filter(|a| a.get_action().takes_values() && a.get_default_values().is_empty())
        .map(|a| a.get_id().to_string())
        .collect();
    ids.into_iter()
        .filter_map(|id| {
            let (_, value) = defaults.iter().find(|(k, _)| *k == id)?;
            Some((id, value.clone()))
        })
        .fold(cmd, |cmd, (id, value)| {
            cmd.mut_arg(id, |arg| {
                let help = arg.get_help().map(|h| h.to_string()).unwrap_or_default();
                let long = arg
                    .get_long_help()
                    .map(|h| h.to_string())
                    .unwrap_or_else(|| help.clone());
                let add = |text: &str| {
                    let text = text.trim_end().trim_end_matches('.');
                    format!("{text} [default: {value}]")
                };
                arg.help(add(&help)).long_help(add(&long))
            })
        })
}

#[derive(Parser, Debug)]
#[command(
    name = "rbms",
    version,
    about = "Reward Based Model Search: batch model-based RL with misspecified model classes"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Collect training episodes from the true system with the domain's behaviour policy.
    Collect(CollectArgs),
    /// Fit a model class to a dataset and write a model file.
    Fit(FitArgs),
    /// Plan with a model and measure the policy's return on the true system.
    Evaluate(EvaluateArgs),
    /// Estimate a model's policy return from a dataset by MFMC, with diagnostics.
    Mfmc(MfmcCmdArgs),
    /// Does the choice of parameters matter, and can MFMC judge it? Score
    /// random draws over the class's box (and ML's fit) by MFMC and on the true system.
    Sensitivity(SensitivityArgs),
    /// Quick demonstration: collect, fit ML, evaluate ML against the true model.
    Demo(DemoArgs),
    /// Run the paper's experiments (or your own) into a results store, and report them.
    #[command(subcommand)]
    Experiment(ExperimentCommand),
}

#[derive(Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Run an experiment's jobs that are not in the store yet.
    Run(ExperimentRunArgs),
    /// Aggregate stored results into CSV and plots (and an HTML page).
    Report(ExperimentReportArgs),
    /// Rewrite a results page's generated blocks: the paper's claims
    /// checked against report CSVs, with each figure's points and
    /// provenance.
    Results(ExperimentResultsArgs),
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
pub struct ExperimentRunArgs {
    /// A built-in experiment (fig2, fig3a, ...) or a TOML file.
    pub experiment: String,
    /// Profile: `quick` (minutes) or `paper` (the paper's sizes).
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// The results store (SQLite; created if missing).
    #[arg(long, default_value = "results.db")]
    pub store: PathBuf,
    /// Run only shard K of N (0 <= K < N), e.g. `--shard $SLURM_ARRAY_TASK_ID/8`.
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Do not show a progress bar or the summary table.
    #[arg(long)]
    pub quiet: bool,
    /// After the run, write the report (CSV and plots) to this directory.
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// With `--report`: write the report's HTML page too.
    #[arg(long, requires = "report")]
    pub html: bool,
}

#[derive(Args, Debug)]
pub struct ExperimentReportArgs {
    /// A built-in experiment or a TOML file.
    pub experiment: String,
    #[arg(long, default_value = "quick")]
    pub profile: String,
    #[arg(long, default_value = "results.db")]
    pub store: PathBuf,
    /// Output directory for `<name>.csv`, `<name>.png` and `<name>.svg`.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Instead of a store, the CSVs of earlier reports of this experiment
    /// (repeat the flag): their points are drawn in one figure, e.g. a
    /// method run on its own beside the others. A point in two files must
    /// agree.
    #[arg(long = "from-csv", value_name = "CSV", conflicts_with_all = ["store", "profile"])]
    pub from_csv: Vec<PathBuf>,
    /// Also write `<name>.html`: one self-contained page with the figure,
    /// the tables, the provenance and (from a store) the selection
    /// decisions of the acceptance rule.
    #[arg(long)]
    pub html: bool,
}

#[derive(Args, Debug)]
pub struct ExperimentResultsArgs {
    /// The claims file: per figure, its CSVs and the paper's claims with
    /// their checks.
    #[arg(long, default_value = "docs/results/claims.toml")]
    pub claims: PathBuf,
    /// The page whose `<!-- generated:ID -->` ... `<!-- /generated -->`
    /// blocks are rewritten.
    #[arg(long, default_value = "docs/results.md")]
    pub page: PathBuf,
    /// Write nothing: fail when the page differs from its regeneration.
    #[arg(long)]
    pub check: bool,
}

#[derive(Args, Debug)]
pub struct ExperimentMergeArgs {
    /// Shard stores to merge.
    #[arg(required = true)]
    pub stores: Vec<PathBuf>,
    /// The merged store (created if missing).
    #[arg(long)]
    pub into: PathBuf,
}

#[derive(Args, Debug, Clone)]
pub struct DomainArgs {
    /// The domain (true system, task and model class).
    #[arg(long, default_value = "mountain-car")]
    pub domain: String,
    /// Override a domain config field, e.g. `--set rock=0.005` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

#[derive(Args, Debug, Clone, Copy)]
pub struct OutputArgs {
    /// Print machine-readable JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct CollectArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Number of episodes.
    #[arg(long, default_value_t = DEFAULT_EPISODES)]
    pub episodes: usize,
    /// Seed of the data.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output dataset file (CSV).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// MFMC settings shared by `fit --method rbms` and `mfmc`.
#[derive(Args, Debug, Clone, serde::Serialize)]
pub struct MfmcArgs {
    /// Number of MFMC artificial episodes `p`.
    #[arg(long = "episodes-p")]
    pub episodes_p: Option<usize>,
    /// Seed of the MFMC start states [default: `fit`: the fit's `--seed`; `mfmc`: 0].
    #[arg(long = "mfmc-seed")]
    pub mfmc_seed: Option<u64>,
}

/// RBMS search settings; unset flags take the core's defaults. Each field
/// is named for its setting (`RbmsSettings`), which is how `fit` passes
/// them on.
#[derive(Args, Debug, Clone, serde::Serialize)]
pub struct SearchArgs {
    /// Search strategy [default: gradient; compass for rbms-ps].
    #[arg(long, value_parser = search_choice())]
    pub search: Option<SearchKind>,
    /// Random restarts in addition to the ML start.
    #[arg(long)]
    pub restarts: Option<usize>,
    /// Objective evaluations for the whole search.
    #[arg(long)]
    pub budget: Option<usize>,
    /// What MFMC does when the data run out during the search.
    #[arg(long = "on-exhausted", value_parser = exhaustion_choice())]
    pub on_exhausted: Option<Exhaustion>,
    /// When the search's answer replaces ML's fit (`always` is the paper's
    /// experiments' rule).
    #[arg(long, value_parser = acceptance_choice())]
    pub accept: Option<Acceptance>,
    /// Judge the search's best K distinct points again on fresh MFMC start
    /// states and answer the best of them [default: 10 for rbms-ps; 1, no
    /// second judgement, for rbms].
    #[arg(long)]
    pub finalists: Option<usize>,
    /// Independent estimates per finalist, each like the search's on fresh
    /// start states, pooled.
    #[arg(long = "finalist-replicates")]
    pub finalist_replicates: Option<usize>,
    /// Search on a planning grid with this many times fewer cells per axis
    /// (1: the domain's grid, the paper's search; no axis goes below 16
    /// points), then refine the answer on the domain's grid (model search
    /// only).
    #[arg(long)]
    pub coarsen: Option<usize>,
    /// Evaluations on the domain's grid after a coarsened search: ML's fit,
    /// then a climb from the coarse answer.
    #[arg(long = "refine-budget")]
    pub refine_budget: Option<usize>,
    #[command(flatten)]
    #[serde(flatten)]
    pub mfmc: MfmcArgs,
    #[command(flatten)]
    #[serde(flatten)]
    pub bootstrap: BootstrapArgs,
}

/// The bootstrap interval and the bias bound.
#[derive(Args, Debug, Clone, serde::Serialize)]
pub struct BootstrapArgs {
    /// Bootstrap resamples of the logged episodes, at least 1 / (1 -
    /// confidence) for the safe rules and 2 / (1 - confidence) for an
    /// interval (`mfmc`: 0 is no interval; the safe rules' tests stop
    /// sooner when their answer is clear).
    #[arg(long)]
    pub bootstrap: Option<usize>,
    /// Confidence of the interval or bound, in (0, 1).
    #[arg(long, value_parser = finite)]
    pub confidence: Option<f64>,
    /// A Lipschitz constant C of the return: report (and require gains
    /// above) the bias bound 2 C alpha_pT.
    #[arg(long, value_parser = finite)]
    pub lipschitz: Option<f64>,
    /// Random probes per action that estimate the data's k-sparsity
    /// alpha_pT (`mfmc`: 0 skips it, and --lipschitz asks for 20).
    #[arg(long = "sparsity-probes")]
    pub sparsity_probes: Option<usize>,
}

#[derive(Args, Debug)]
pub struct FitArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Dataset file (CSV, as written by `rbms collect`).
    #[arg(long)]
    pub data: PathBuf,
    /// The learner; several (comma-separated or repeated) are fitted over
    /// one read of the data, sharing ML's fit and RBMS's search, and `--out`
    /// is then a directory that gets a `<method>.json` each.
    #[arg(long = "method", value_name = "METHOD", default_value = "ml", value_parser = method_choice(), value_delimiter = ',')]
    pub methods: Vec<Method>,
    /// Number of least-squares starts.
    #[arg(long)]
    pub starts: Option<usize>,
    /// Seed of the random least-squares starts, RBMS restarts and (unless
    /// `--mfmc-seed`) MFMC start states.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[command(flatten)]
    pub rbms: SearchArgs,
    /// Do not show a progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Output model file (JSON); with several methods, the directory for
    /// their files (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub output: OutputArgs,
}

#[derive(Args, Debug)]
pub struct EvaluateArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// A model file, or `true` for the planner with the true dynamics.
    #[arg(long)]
    pub model: String,
    /// Number of true-system rollouts.
    #[arg(long, default_value_t = DEFAULT_ROLLOUTS)]
    pub rollouts: usize,
    /// Seed of the evaluation rollouts (independent of the data's).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub output: OutputArgs,
}

#[derive(Args, Debug)]
pub struct MfmcCmdArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Dataset file (CSV).
    #[arg(long)]
    pub data: PathBuf,
    /// A model file, or `true` for the true-model planner's policy.
    #[arg(long)]
    pub model: String,
    #[command(flatten)]
    pub mfmc: MfmcArgs,
    /// What MFMC does when the data run out.
    #[arg(long = "on-exhausted", value_parser = exhaustion_choice())]
    pub on_exhausted: Option<Exhaustion>,
    #[command(flatten)]
    pub bootstrap: BootstrapArgs,
    /// A second model (file or `true`): also estimate it on the same
    /// resamples and report the paired difference (model minus this).
    #[arg(long)]
    pub against: Option<String>,
    #[command(flatten)]
    pub output: OutputArgs,
}

/// `rbms sensitivity`'s settings flags, each named for its field of
/// [`SensitivitySettings`] (they pass through by name; defaults come from
/// there).
#[derive(Args, Debug, Clone, serde::Serialize)]
pub struct SensitivityFlags {
    /// Parameter vectors drawn uniformly over the class's box.
    #[arg(long)]
    pub draws: Option<usize>,
    /// Draw from the domain's policy class (as `rbms-ps` searches) instead
    /// of its model class.
    #[arg(long)]
    pub policies: bool,
    /// True-system rollouts per draw (0: never use the simulator, as on a rig).
    #[arg(long)]
    pub rollouts: Option<usize>,
    /// Number of MFMC artificial episodes `p`.
    #[arg(long = "episodes-p")]
    pub episodes_p: Option<usize>,
}

#[derive(Args, Debug)]
pub struct SensitivityArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Dataset file (CSV): score the draws by MFMC and add ML's fit. Without
    /// it only the true system scores them.
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[command(flatten)]
    pub settings: SensitivityFlags,
    /// Also report the fraction of draws whose return is at least this
    /// (e.g. 400 for a cart-pole that stays up; returns may be negative).
    #[arg(long, allow_negative_numbers = true, value_parser = finite)]
    pub threshold: Option<f64>,
    /// Seed of the draws, ML's fit, the MFMC start states and the rollouts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write a histogram of the scores to `<STEM>.png` and `<STEM>.svg`.
    #[arg(long, value_name = "STEM")]
    pub plot: Option<PathBuf>,
    /// Write every draw's parameters and scores to this CSV file.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Do not show a progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub output: OutputArgs,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    #[command(flatten)]
    pub domain: DomainArgs,
    /// Training episodes.
    #[arg(long, default_value_t = DEFAULT_EPISODES)]
    pub episodes: usize,
    /// Seed of the data, the fits and the evaluation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of true-system rollouts per method.
    #[arg(long, default_value_t = DEFAULT_ROLLOUTS)]
    pub rollouts: usize,
    #[command(flatten)]
    pub output: OutputArgs,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The settings table of the guide: every ML and RBMS setting, its
    /// `rbms fit` flag, its default and its help, all read from the code.
    fn settings_table() -> String {
        let fit = command()
            .find_subcommand("fit")
            .expect("fit is a subcommand")
            .clone();
        let mut table = String::from(
            "<!-- Generated from the code by `cargo test -p rbms settings_table`; \
             RBMS_BLESS=1 rewrites it. -->\n\n\
             # Settings\n\n\
             Every setting of ML and RBMS: its name (a keyword of Python's `rbms.fit`, \
             and a key of a profile's `ml` or `rbms` table in an experiment file), its \
             `rbms fit` flag and its default.\n\n\
             | setting | section | `rbms fit` flag | default | meaning |\n|---|---|---|---|---|\n",
        );
        for (section, key, default) in MethodSettings::defaults() {
            let arg = fit
                .get_arguments()
                .find(|a| a.get_id() == key.as_str())
                .unwrap_or_else(|| panic!("setting `{key}` has no `rbms fit` flag"));
            let help = arg.get_help().map(|h| h.to_string()).unwrap_or_default();
            let (help, stated) = match help.split_once(" [default: ") {
                Some((text, stated)) => (text.to_string(), stated.trim_end_matches(']')),
                None => (help.clone(), ""),
            };
            // A default that depends on the method or the fit is the one
            // its help states.
            let default = match default {
                serde_json::Value::Null if stated.is_empty() => "none".to_string(),
                serde_json::Value::Null => stated.to_string(),
                serde_json::Value::String(s) => format!("`{s}`"),
                v => format!("`{v}`"),
            };
            let flag = arg.get_long().expect("settings flags are long");
            table.push_str(&format!(
                "| `{key}` | {section} | `--{flag}` | {default} | {help} |\n"
            ));
        }
        table
    }

    /// The guide's settings table is the code's: a setting added, removed
    /// or given another default fails this until the page is regenerated.
    #[test]
    fn the_guides_settings_table_is_current() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/settings.md");
        let table = settings_table();
        if std::env::var_os("RBMS_BLESS").is_some() {
            std::fs::write(path, &table).unwrap();
        }
        let committed = std::fs::read_to_string(path).unwrap_or_default();
        assert!(
            committed == table,
            "docs/settings.md is stale: run RBMS_BLESS=1 cargo test -p rbms settings_table\n{table}"
        );
    }
}
