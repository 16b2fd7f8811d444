//! The learners behind one abstraction: a [`Method`] (one table of names),
//! its [`MethodSettings`] (every default in one place, deserialisable so
//! that experiment files, the CLI and bindings read the same struct),
//! [`fit`] (data → a [`Fit`]: the fitted [`Model`] and a typed
//! [`FitReport`]), and the planned policy of any fitted model
//! ([`Model::plan`]). Scoring a policy on the true system
//! ([`evaluate`]) and estimating it from data ([`estimate`],
//! [`mfmc_trace`]) complete what every caller needs, so no caller plans,
//! fits or runs MFMC by hand.
//!
//! A new learner is one more [`Method`] variant: its row in `METHODS`, its
//! arm in [`fit`], and its [`Model`] and [`FitReport`] variants if it needs
//! new ones.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::dataset::Dataset;
use crate::domains::{Domain, Simulator};
use crate::fit::{FitError, MlFit};
use crate::mfmc::{
    sparsity, Exhaustion, MfmcConfig, MfmcError, MfmcEstimate, MfmcEstimator, MfmcIndex,
};
use crate::monitor::{Interrupted, Monitor};
use crate::planner::{Plan, PlanError, ValueIteration};
use crate::rollout::Evaluation;
use crate::search::{Rbms, RbmsConfig, RbmsObjective, SearchError, SearchKind};
use crate::tabular::{TabularModel, TabularPolicy, Unvisited};
use crate::task::{named, Bound, Dynamics, Named, Policy};

/// The learners the paper compares, and the true-model reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Plan with the simulator's own noise-free dynamics (no learning).
    TrueModel,
    /// Least squares on all data.
    Ml,
    /// Least squares on the domain's relevant region only.
    MlTrimmed,
    /// Reward Based Model Search, started from the ML fit.
    Rbms,
    /// The large tabular Markov model over the planner's grid.
    MlTabular,
}

/// One row of the method table: the canonical name, accepted aliases and
/// a one-line description.
struct MethodInfo {
    method: Method,
    name: &'static str,
    aliases: &'static [&'static str],
    summary: &'static str,
}

const METHODS: [MethodInfo; 5] = [
    MethodInfo {
        method: Method::TrueModel,
        name: "true-model",
        aliases: &["true"],
        summary: "plan with the true system's own dynamics (a reference, not a learner)",
    },
    MethodInfo {
        method: Method::Ml,
        name: "ml",
        aliases: &[],
        summary: "least squares on all transitions",
    },
    MethodInfo {
        method: Method::MlTrimmed,
        name: "ml-trimmed",
        aliases: &[],
        summary: "least squares on the domain's relevant region only",
    },
    MethodInfo {
        method: Method::Rbms,
        name: "rbms",
        aliases: &[],
        summary: "Reward Based Model Search, started from the ML fit",
    },
    MethodInfo {
        method: Method::MlTabular,
        name: "ml-tabular",
        aliases: &["tabular"],
        summary: "the large tabular Markov model over the planner's grid (ML counts)",
    },
];

/// A method name that is in no row of the table.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown method `{0}` (known: {known})", known = Method::names().join(", "))]
pub struct UnknownMethod(pub String);

impl Method {
    /// Every method, in the table's order.
    pub const ALL: [Method; 5] = [
        Method::TrueModel,
        Method::Ml,
        Method::MlTrimmed,
        Method::Rbms,
        Method::MlTabular,
    ];

    fn info(self) -> &'static MethodInfo {
        METHODS
            .iter()
            .find(|m| m.method == self)
            .expect("every method has a row")
    }

    /// The canonical name (experiment files, stores, model files).
    pub fn name(self) -> &'static str {
        self.info().name
    }

    /// A one-line description.
    pub fn summary(self) -> &'static str {
        self.info().summary
    }

    /// The canonical names, in order.
    pub fn names() -> Vec<&'static str> {
        METHODS.iter().map(|m| m.name).collect()
    }

    /// A method by canonical name or alias.
    pub fn parse(name: &str) -> Result<Method, UnknownMethod> {
        METHODS
            .iter()
            .find(|m| m.name == name || m.aliases.contains(&name))
            .map(|m| m.method)
            .ok_or_else(|| UnknownMethod(name.to_string()))
    }

    /// Other names accepted for it.
    pub fn aliases(self) -> &'static [&'static str] {
        self.info().aliases
    }

    /// Whether the method learns from data (all but the true model).
    pub fn learns(self) -> bool {
        self != Method::TrueModel
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = UnknownMethod;
    fn from_str(s: &str) -> Result<Self, UnknownMethod> {
        Method::parse(s)
    }
}

impl Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Method {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Method::parse(&name).map_err(serde::de::Error::custom)
    }
}

/// Settings of the least-squares fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MlSettings {
    /// Levenberg-Marquardt starts (the box centre, then seeded random points).
    pub starts: usize,
}

impl Default for MlSettings {
    fn default() -> Self {
        Self {
            starts: MlFit::default().starts,
        }
    }
}

impl MlSettings {
    fn fit(&self, seed: u64) -> MlFit {
        MlFit {
            starts: self.starts,
            seed,
            ..MlFit::default()
        }
    }
}

/// Settings of RBMS's search and of its MFMC objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RbmsSettings {
    /// The search strategy.
    pub search: SearchKind,
    /// Random restarts in addition to the ML start.
    pub restarts: usize,
    /// Objective evaluations for the whole search.
    pub budget: usize,
    /// MFMC artificial episodes `p` per objective evaluation.
    pub episodes_p: usize,
    /// What MFMC does when the data run out during the search.
    pub on_exhausted: Exhaustion,
    /// Seed of the MFMC start states; the fit's seed when `None`.
    pub mfmc_seed: Option<u64>,
}

impl Default for RbmsSettings {
    fn default() -> Self {
        let search = RbmsConfig::default();
        Self {
            search: SearchKind::default(),
            restarts: search.restarts,
            budget: search.budget,
            episodes_p: MfmcConfig::default().episodes,
            on_exhausted: Exhaustion::Pessimistic,
            mfmc_seed: None,
        }
    }
}

impl RbmsSettings {
    /// Check the ranges, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.budget >= 1, "budget", "must be >= 1")?;
        check(self.episodes_p >= 1, "episodes_p", "must be >= 1")
    }
}

/// Settings of every method; each method reads the part it needs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MethodSettings {
    /// The least-squares fit (ML, trimmed ML, and RBMS's ML start).
    pub ml: MlSettings,
    /// RBMS.
    pub rbms: RbmsSettings,
}

impl MethodSettings {
    /// Check the ranges, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.ml.starts >= 1, "starts", "must be >= 1")?;
        self.rbms.validate()
    }
}

/// Why a method could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MethodError {
    /// `ml-trimmed` on a domain without a relevant region.
    #[error("domain `{0}` defines no relevant region, so ml-trimmed is not available")]
    NoRelevantRegion(String),
    /// Trimming removed every transition.
    #[error("no transitions are left after trimming to the relevant region")]
    EmptyAfterTrim,
    /// The true-model reference needs the simulator's dynamics.
    #[error("domain `{0}` has no true-model dynamics")]
    NoTrueModel(String),
    /// Collecting data or scoring a policy needs a simulator.
    #[error("domain `{0}` has no simulator (true system) to {1}")]
    NoSimulator(String, &'static str),
    /// The least-squares fit failed.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// MFMC failed.
    #[error(transparent)]
    Mfmc(#[from] MfmcError),
    /// Planning failed.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// A setting is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The monitor asked the fit to stop.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
}

impl From<SearchError> for MethodError {
    fn from(e: SearchError) -> Self {
        match e {
            SearchError::Config(e) => Self::Config(e),
            SearchError::Interrupted(e) => Self::Interrupted(e),
        }
    }
}

/// A fitted model: what a method returns and a planner consumes.
#[derive(Clone, Debug, PartialEq)]
pub enum Model {
    /// The simulator's own dynamics.
    TrueModel,
    /// The domain's model class at these parameters (in the class's order).
    Parametric(Vec<f64>),
    /// The tabular Markov model.
    Tabular(TabularModel),
}

/// The least-squares fit's numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlReport {
    /// Mean squared scaled residual per state dimension and transition.
    pub mse: f64,
    /// Transitions fitted (after trimming).
    pub transitions: usize,
    /// What each dimension's residual was divided by.
    pub residual_scales: Vec<f64>,
    /// Levenberg-Marquardt starts.
    pub starts: usize,
    /// Seed of the random starts.
    pub seed: u64,
}

/// One evaluated point of an RBMS search, with its parameters by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchPoint {
    /// Which start it belongs to (0 = the ML fit).
    pub start: usize,
    /// The parameters by name.
    pub theta: Named,
    /// `J(theta)`, or `None` where the evaluation failed.
    #[serde(rename = "J")]
    pub value: Option<f64>,
}

/// RBMS's numbers: the objective at the answer and at ML, the search's
/// settings and cost, and its trace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbmsReport {
    /// `J` at the chosen parameters.
    #[serde(rename = "J")]
    pub value: Option<f64>,
    /// `J` at the ML start.
    #[serde(rename = "J_ml")]
    pub value_ml: Option<f64>,
    /// The ML fit the search started from.
    pub ml_parameters: Named,
    /// Its residual.
    pub ml_mse: f64,
    /// The search strategy.
    pub search: SearchKind,
    /// Random restarts.
    pub restarts: usize,
    /// The evaluation budget.
    pub budget: usize,
    /// Fresh objective evaluations used.
    pub evaluations: usize,
    /// Of those, how many failed (their model diverged, say).
    pub failed_evaluations: usize,
    /// MFMC episodes per evaluation.
    pub episodes_p: usize,
    /// Seed of the MFMC start states.
    pub mfmc_seed: u64,
    /// The MFMC estimate at the chosen parameters.
    pub mfmc: Option<MfmcEstimate>,
    /// Seed of the ML starts and the restarts.
    pub seed: u64,
    /// Wall time of the fit (omitted where output must be reproducible).
    pub wall_seconds: Option<f64>,
    /// Every evaluated point, in order.
    pub trace: Vec<SearchPoint>,
}

/// The tabular model's size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TabularReport {
    /// The rule for (node, action) pairs without data.
    pub unvisited: Unvisited,
    /// (node, action) pairs with data.
    pub visited_pairs: usize,
    /// Successor entries stored.
    pub entries: usize,
    /// Memory of the table.
    pub memory_bytes: usize,
    /// Wall time of the fit (omitted where output must be reproducible).
    pub fit_seconds: Option<f64>,
}

/// What a fit reports, by method (the model file's `fit` section).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum FitReport {
    /// RBMS.
    Rbms(Box<RbmsReport>),
    /// ML and trimmed ML.
    Ml(MlReport),
    /// The tabular model.
    Tabular(TabularReport),
    /// The true model (nothing was fitted).
    TrueModel,
}

impl FitReport {
    /// Drop wall times, so that output is the same on every run.
    pub fn without_timings(mut self) -> Self {
        match &mut self {
            FitReport::Rbms(r) => r.wall_seconds = None,
            FitReport::Tabular(r) => r.fit_seconds = None,
            FitReport::Ml(_) | FitReport::TrueModel => {}
        }
        self
    }
}

/// A method's result on one dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// The method that produced it.
    pub method: Method,
    /// The fitted model.
    pub model: Model,
    /// Its numbers.
    pub report: FitReport,
}

/// The simulator of a domain, or an error saying what it was needed for.
pub fn simulator<'d>(
    domain: &'d dyn Domain,
    purpose: &'static str,
) -> Result<Simulator<'d>, MethodError> {
    domain
        .simulator()
        .ok_or_else(|| MethodError::NoSimulator(domain.name().into(), purpose))
}

/// Run `method` on `data`. `seed` drives the least-squares starts, RBMS's
/// restarts and (unless set) its MFMC start states; `monitor` hears the
/// evaluations used as RBMS searches and can stop it.
pub fn fit(
    domain: &dyn Domain,
    method: Method,
    data: &Dataset,
    settings: &MethodSettings,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<Fit, MethodError> {
    settings.validate()?;
    let started = Instant::now();
    let class = domain.model_class();
    let ml = |data: &Dataset| -> Result<_, MethodError> {
        let fit = settings.ml.fit(seed).fit(class, data)?;
        let report = MlReport {
            mse: fit.mse,
            transitions: fit.transitions,
            residual_scales: fit.scales.clone(),
            starts: settings.ml.starts,
            seed,
        };
        Ok((fit.theta, report))
    };
    let (model, report) = match method {
        Method::TrueModel => {
            true_dynamics(domain)?;
            (Model::TrueModel, FitReport::TrueModel)
        }
        Method::Ml => {
            let (theta, report) = ml(data)?;
            (Model::Parametric(theta), FitReport::Ml(report))
        }
        Method::MlTrimmed => {
            let region = domain
                .options()
                .relevant_region
                .ok_or_else(|| MethodError::NoRelevantRegion(domain.name().into()))?;
            let kept = region.apply(data);
            if kept.is_empty() && !data.is_empty() {
                return Err(MethodError::EmptyAfterTrim);
            }
            let (theta, report) = ml(&kept)?;
            (Model::Parametric(theta), FitReport::Ml(report))
        }
        Method::Rbms => {
            let rbms = &settings.rbms;
            let (start, ml_report) = ml(data)?;
            let task = domain.task();
            let planner = ValueIteration::new(domain.grid(), task)?;
            let index = MfmcIndex::new(data, task, domain.distance())?;
            let mfmc_seed = rbms.mfmc_seed.unwrap_or(seed);
            let mfmc_config = MfmcConfig {
                episodes: rbms.episodes_p,
                on_exhausted: rbms.on_exhausted,
                seed: mfmc_seed,
                trace: false,
            };
            let mfmc = MfmcEstimator::new(task, data, &index, mfmc_config)?;
            let objective = RbmsObjective::new(task, class, &planner, &mfmc);
            let strategy = rbms.search.strategy();
            let search = Rbms {
                objective: &objective,
                strategy: strategy.as_ref(),
                config: RbmsConfig {
                    restarts: rbms.restarts,
                    budget: rbms.budget,
                    seed,
                },
            }
            .run(&start, monitor)?;
            let report = RbmsReport {
                value: search.best.value(),
                value_ml: search.first_start.value(),
                ml_parameters: named(class, &start),
                ml_mse: ml_report.mse,
                search: rbms.search,
                restarts: rbms.restarts,
                budget: rbms.budget,
                evaluations: search.evaluations,
                failed_evaluations: search.failed_evaluations,
                episodes_p: rbms.episodes_p,
                mfmc_seed,
                mfmc: search.best.outcome.clone().ok(),
                seed,
                wall_seconds: Some(started.elapsed().as_secs_f64()),
                trace: search
                    .trace
                    .iter()
                    .map(|t| SearchPoint {
                        start: t.start,
                        theta: named(class, &t.theta),
                        value: t.value,
                    })
                    .collect(),
            };
            (
                Model::Parametric(search.best.theta),
                FitReport::Rbms(Box::new(report)),
            )
        }
        Method::MlTabular => {
            let unvisited = domain.options().unvisited;
            let model = tabular_model(domain, data, unvisited)?;
            let report = TabularReport {
                unvisited,
                visited_pairs: model.visited_pairs(),
                entries: model.entries(),
                memory_bytes: model.memory_bytes(),
                fit_seconds: Some(started.elapsed().as_secs_f64()),
            };
            (Model::Tabular(model), FitReport::Tabular(report))
        }
    };
    Ok(Fit {
        method,
        model,
        report,
    })
}

/// The tabular model of `data` on the domain's planner grid, with the rule
/// `unvisited` for pairs without data (what `ml-tabular` fits, and how a
/// saved tabular model is rebuilt: it is a deterministic function of the
/// data, so its table need not be stored).
pub fn tabular_model(
    domain: &dyn Domain,
    data: &Dataset,
    unvisited: Unvisited,
) -> Result<TabularModel, MethodError> {
    let planner = ValueIteration::new(domain.grid(), domain.task())?;
    Ok(TabularModel::fit(
        planner.grid(),
        domain.task(),
        data,
        unvisited,
    ))
}

/// The simulator's noise-free dynamics, or an error.
fn true_dynamics(domain: &dyn Domain) -> Result<&dyn Dynamics, MethodError> {
    domain
        .simulator()
        .and_then(|s| s.true_dynamics)
        .ok_or_else(|| MethodError::NoTrueModel(domain.name().into()))
}

/// How a planned policy acts.
enum Acting<'a> {
    /// One-step lookahead through these dynamics.
    Lookahead(Lookahead<'a>),
    /// The greedy action of the state's nearest node.
    Tabular(&'a TabularModel),
}

enum Lookahead<'a> {
    True(&'a dyn Dynamics),
    Class(Bound<'a>),
}

impl Lookahead<'_> {
    fn dynamics(&self) -> &dyn Dynamics {
        match self {
            Lookahead::True(d) => *d,
            Lookahead::Class(b) => b,
        }
    }
}

/// A fitted model's plan and the policy it gives.
pub struct PlannedPolicy<'a> {
    domain: &'a dyn Domain,
    plan: Plan,
    acting: Acting<'a>,
}

impl PlannedPolicy<'_> {
    /// The value function the policy acts on.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }
}

impl Policy for PlannedPolicy<'_> {
    fn act(&self, s: &[f64]) -> usize {
        match &self.acting {
            Acting::Lookahead(m) => self.plan.policy(self.domain.task(), m.dynamics()).act(s),
            Acting::Tabular(model) => TabularPolicy {
                model,
                plan: &self.plan,
            }
            .act(s),
        }
    }
}

impl Model {
    /// Plan with this model on the domain's grid.
    pub fn plan<'a>(&'a self, domain: &'a dyn Domain) -> Result<PlannedPolicy<'a>, MethodError> {
        let task = domain.task();
        let planner = ValueIteration::new(domain.grid(), task)?;
        let (plan, acting) = match self {
            Model::TrueModel => {
                let m = true_dynamics(domain)?;
                (
                    planner.plan(task, m)?,
                    Acting::Lookahead(Lookahead::True(m)),
                )
            }
            Model::Parametric(theta) => {
                let m = Bound {
                    class: domain.model_class(),
                    theta,
                };
                (
                    planner.plan(task, &m)?,
                    Acting::Lookahead(Lookahead::Class(m)),
                )
            }
            Model::Tabular(model) => (model.plan(&planner, task), Acting::Tabular(model)),
        };
        Ok(PlannedPolicy {
            domain,
            plan,
            acting,
        })
    }

    /// The parameters, for a parametric model.
    pub fn theta(&self) -> Option<&[f64]> {
        match self {
            Model::Parametric(theta) => Some(theta),
            _ => None,
        }
    }
}

/// True-system rollouts per policy when a caller does not say.
pub const DEFAULT_ROLLOUTS: usize = 100;

/// Mean return of `rollouts` episodes of `policy` on the domain's true
/// system, seeded by `seed` alone.
pub fn evaluate(
    domain: &dyn Domain,
    policy: &dyn Policy,
    rollouts: usize,
    seed: u64,
) -> Result<Evaluation, MethodError> {
    check(rollouts >= 1, "rollouts", "must be >= 1")?;
    Ok(simulator(domain, "evaluate a policy on")?.evaluate(policy, rollouts, seed))
}

/// Settings of an MFMC estimate of one policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MfmcSettings {
    /// Artificial episodes `p`.
    pub episodes_p: usize,
    /// What happens when the data run out.
    pub on_exhausted: Exhaustion,
    /// Seed of the start states.
    pub seed: u64,
    /// Random probes per action for the data's `k`-sparsity `alpha_{pT}`
    /// (0: not estimated).
    pub sparsity_probes: usize,
    /// Keep every match (for plots).
    pub trace: bool,
}

impl Default for MfmcSettings {
    fn default() -> Self {
        let config = MfmcConfig::default();
        Self {
            episodes_p: config.episodes,
            on_exhausted: config.on_exhausted,
            seed: config.seed,
            sparsity_probes: 0,
            trace: config.trace,
        }
    }
}

/// An MFMC estimate and the data's sparsity.
#[derive(Clone, Debug, PartialEq)]
pub struct MfmcReport {
    /// The estimate and its diagnostics.
    pub estimate: MfmcEstimate,
    /// `alpha_{pT}(D)`, when probes were asked for.
    pub sparsity_alpha_pt: Option<f64>,
}

/// The MFMC estimate of `policy`'s return from `data`.
pub fn estimate(
    domain: &dyn Domain,
    data: &Dataset,
    policy: &dyn Policy,
    settings: &MfmcSettings,
) -> Result<MfmcReport, MethodError> {
    let task = domain.task();
    let index = MfmcIndex::new(data, task, domain.distance())?;
    let config = MfmcConfig {
        episodes: settings.episodes_p,
        on_exhausted: settings.on_exhausted,
        seed: settings.seed,
        trace: settings.trace,
    };
    let estimate = MfmcEstimator::new(task, data, &index, config)?.estimate(policy)?;
    let sparsity_alpha_pt = if settings.sparsity_probes > 0 {
        let k = settings.episodes_p * task.horizon();
        Some(sparsity(
            data,
            task,
            &domain.distance(),
            k,
            settings.sparsity_probes,
            settings.seed,
        )?)
    } else {
        None
    };
    Ok(MfmcReport {
        estimate,
        sparsity_alpha_pt,
    })
}

/// The paper's Fig. 2: the true-model policy's `episodes_p` MFMC episodes
/// on `data` (pessimistic on exhaustion), with every match kept.
pub fn mfmc_trace(
    domain: &dyn Domain,
    data: &Dataset,
    episodes_p: usize,
    seed: u64,
) -> Result<MfmcEstimate, MethodError> {
    let truth = Model::TrueModel;
    let policy = truth.plan(domain)?;
    let settings = MfmcSettings {
        episodes_p,
        on_exhausted: Exhaustion::Pessimistic,
        seed,
        trace: true,
        ..MfmcSettings::default()
    };
    Ok(estimate(domain, data, &policy, &settings)?.estimate)
}
