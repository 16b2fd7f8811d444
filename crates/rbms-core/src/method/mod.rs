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

mod accept;
mod estimate;
mod learner;
mod policy;
mod rbms;
pub(crate) mod report;
mod settings;

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::dataset::{Dataset, Transition};
use crate::domains::{Domain, Simulator};
use crate::fit::FitError;
use crate::mfmc::MfmcError;
use crate::monitor::{Interrupted, Monitor};
use crate::planner::{PlanError, ValueIteration};
use crate::rollout::{Evaluation, RolloutError};
use crate::search::SearchError;
use crate::tabular::{TabularCounter, TabularModel, Unvisited};
use crate::task::{Dynamics, ModelClass, Policy, PolicyClass, StateSpace};

pub use accept::{Acceptance, UnknownAcceptance};
pub use estimate::{compare, estimate, mfmc_trace, Comparison, MfmcReport};
pub use learner::Learner;
pub use policy::PlannedPolicy;
pub use report::{
    Finalist, FitReport, MlReport, RbmsReport, SearchPoint, Selection, TabularReport,
};
pub use settings::{
    MethodSettings, MfmcSettings, MlSettings, NamedSettings, RbmsSettings, SettingError,
    DEFAULT_BOOTSTRAP, DEFAULT_CONFIDENCE, DEFAULT_FINALIST_REPLICATES, DEFAULT_POLICY_FINALISTS,
    DEFAULT_SPARSITY_PROBES, SEARCH_EXHAUSTION,
};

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
    /// RBMS under the default acceptance rule ([`Acceptance::DEFAULT`]),
    /// whatever the settings say.
    RbmsSafe,
    /// Policy search: RBMS's search and objective over the domain's
    /// [`PolicyClass`](crate::task::PolicyClass), with no model.
    RbmsPs,
    /// The large tabular Markov model over the planner's grid.
    MlTabular,
}

/// One row of the method table: the canonical name, accepted aliases, a
/// one-line description, and the acceptance rule a method presets.
struct MethodInfo {
    method: Method,
    name: &'static str,
    aliases: &'static [&'static str],
    summary: &'static str,
    /// The rule the method applies whatever the `accept` setting says.
    accept: Option<Acceptance>,
}

const METHODS: [MethodInfo; 7] = [
    MethodInfo {
        method: Method::TrueModel,
        name: "true-model",
        aliases: &["true"],
        summary: "plan with the true system's own dynamics (a reference, not a learner)",
        accept: None,
    },
    MethodInfo {
        method: Method::Ml,
        name: "ml",
        aliases: &[],
        summary: "least squares on all transitions",
        accept: None,
    },
    MethodInfo {
        method: Method::MlTrimmed,
        name: "ml-trimmed",
        aliases: &[],
        summary: "least squares on the domain's relevant region only",
        accept: None,
    },
    MethodInfo {
        method: Method::Rbms,
        name: "rbms",
        aliases: &[],
        summary:
            "Reward Based Model Search, started from the ML fit (answer rule: the `accept` setting)",
        accept: None,
    },
    MethodInfo {
        method: Method::RbmsSafe,
        name: "rbms-safe",
        aliases: &[],
        summary: "RBMS that keeps ML's parameters unless its answer beats them with confidence and the class is shown to be wrong (the default rule, whatever `accept` says)",
        accept: Some(Acceptance::DEFAULT),
    },
    MethodInfo {
        method: Method::RbmsPs,
        name: "rbms-ps",
        aliases: &["policy-search"],
        summary: "policy search: RBMS's search and MFMC objective over the domain's policy class (answer rule: `accept`)",
        accept: None,
    },
    MethodInfo {
        method: Method::MlTabular,
        name: "ml-tabular",
        aliases: &["tabular"],
        summary: "the large tabular Markov model over the planner's grid (ML counts)",
        accept: None,
    },
];

/// A method name that is in no row of the table.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown method `{0}` (known: {known})", known = Method::names().join(", "))]
pub struct UnknownMethod(pub String);

impl Method {
    /// Every method, in the table's order.
    pub const ALL: [Method; 7] = [
        Method::TrueModel,
        Method::Ml,
        Method::MlTrimmed,
        Method::Rbms,
        Method::RbmsSafe,
        Method::RbmsPs,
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

    /// Whether it runs an RBMS search (whose progress is evaluations).
    pub fn searches(self) -> bool {
        matches!(self, Method::Rbms | Method::RbmsSafe | Method::RbmsPs)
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
    /// Policy search needs a policy class.
    #[error("domain `{0}` has no policy class, so rbms-ps is not available")]
    NoPolicyClass(String),
    /// Collecting data or scoring a policy needs a simulator.
    #[error("domain `{0}` has no simulator (true system) to {1}")]
    NoSimulator(String, &'static str),
    /// The least-squares fit failed.
    #[error(transparent)]
    Fit(FitError),
    /// MFMC failed.
    #[error(transparent)]
    Mfmc(MfmcError),
    /// Planning failed.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// A setting is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The monitor asked the fit to stop.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
    /// An episode on the true system could not be run.
    #[error(transparent)]
    Rollout(RolloutError),
}

// A stop asked for in any part of a method is the method's
// `Interrupted`, so callers test for one variant.
impl From<FitError> for MethodError {
    fn from(e: FitError) -> Self {
        match e {
            FitError::Interrupted(e) => Self::Interrupted(e),
            e => Self::Fit(e),
        }
    }
}

impl From<MfmcError> for MethodError {
    fn from(e: MfmcError) -> Self {
        match e {
            MfmcError::Interrupted(e) => Self::Interrupted(e),
            e => Self::Mfmc(e),
        }
    }
}

impl From<RolloutError> for MethodError {
    fn from(e: RolloutError) -> Self {
        match e {
            RolloutError::Interrupted(e) => Self::Interrupted(e),
            e => Self::Rollout(e),
        }
    }
}

impl From<SearchError> for MethodError {
    fn from(e: SearchError) -> Self {
        match e {
            SearchError::Config(e) => Self::Config(e),
            SearchError::Interrupted(e) => Self::Interrupted(e),
        }
    }
}

/// What a method returns: a model the planner turns into a policy, or
/// (policy search) the policy itself.
#[derive(Clone, Debug, PartialEq)]
pub enum Model {
    /// The simulator's own dynamics.
    TrueModel,
    /// The domain's model class at these parameters (in the class's order).
    Parametric(Vec<f64>),
    /// The tabular Markov model.
    Tabular(TabularModel),
    /// The domain's policy class at these parameters: no model, and
    /// "planning" only binds them.
    Policy(Vec<f64>),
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

/// ML's least-squares fit of `class` to `data` in the task's state
/// `space` (periodic dimensions round their circle), with its report.
fn ml_fit(
    space: &StateSpace,
    class: &dyn ModelClass,
    data: &Dataset,
    settings: &MlSettings,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<(Vec<f64>, MlReport), MethodError> {
    let fit = settings.fit(seed).fit_in(space, class, data, monitor)?;
    let params = class.params();
    let report = MlReport {
        mse: fit.mse,
        transitions: fit.transitions,
        residual_scales: fit.scales.clone(),
        starts: settings.starts,
        seed,
        undetermined: fit
            .undetermined
            .iter()
            .map(|&j| (params[j].name.clone(), fit.theta[j]))
            .collect(),
    };
    Ok((fit.theta, report))
}

/// Run `method` on `data` (one fit: [`Learner::fit`] for several on one
/// dataset). `seed` drives the least-squares starts, RBMS's restarts and
/// (unless set) its MFMC start states; `monitor` hears the evaluations
/// used as RBMS searches and can stop it.
pub fn fit(
    domain: &dyn Domain,
    method: Method,
    data: &Dataset,
    settings: &MethodSettings,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<Fit, MethodError> {
    Learner::new(domain, data).fit(method, settings, seed, monitor)
}

/// The domain's policy class, or an error.
fn policy_class(domain: &dyn Domain) -> Result<&dyn PolicyClass, MethodError> {
    domain
        .policy_class()
        .ok_or_else(|| MethodError::NoPolicyClass(domain.name().into()))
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
    tabular_model_streamed(domain, unvisited, |add| {
        for t in data.iter() {
            add(&t);
        }
        Ok::<(), MethodError>(())
    })
}

/// [`tabular_model`] of transitions that `feed` hands to `add` one at a
/// time (a file being read), without a [`Dataset`] in memory. Each must
/// already be checked for the domain (as [`Dataset::push`] checks).
pub fn tabular_model_streamed<E: From<MethodError>>(
    domain: &dyn Domain,
    unvisited: Unvisited,
    feed: impl FnOnce(&mut dyn FnMut(&Transition<'_>)) -> Result<(), E>,
) -> Result<TabularModel, E> {
    let planner = ValueIteration::new(domain.grid(), domain.task()).map_err(MethodError::from)?;
    let mut counter = TabularCounter::new(planner.grid(), domain.task());
    feed(&mut |t| counter.add(t))?;
    Ok(counter.finish(domain.task(), unvisited))
}

/// The `ml-tabular` fit of `model`, timed from `started`.
pub fn tabular_fit(model: TabularModel, started: Instant) -> Fit {
    let report = TabularReport {
        unvisited: model.unvisited(),
        visited_pairs: model.visited_pairs(),
        entries: model.entries(),
        memory_bytes: model.memory_bytes(),
        fit_seconds: Some(started.elapsed().as_secs_f64()),
    };
    Fit {
        method: Method::MlTabular,
        model: Model::Tabular(model),
        report: FitReport::Tabular(report),
    }
}

/// The simulator's noise-free dynamics, or an error.
fn true_dynamics(domain: &dyn Domain) -> Result<&dyn Dynamics, MethodError> {
    domain
        .simulator()
        .and_then(|s| s.true_dynamics)
        .ok_or_else(|| MethodError::NoTrueModel(domain.name().into()))
}

/// True-system rollouts per policy when a caller does not say.
pub const DEFAULT_ROLLOUTS: usize = 100;

/// Mean return of `rollouts` episodes of `policy` on the domain's true
/// system, seeded by `seed` alone; `monitor` hears the rollouts done and
/// may stop them.
pub fn evaluate(
    domain: &dyn Domain,
    policy: &dyn Policy,
    rollouts: usize,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<Evaluation, MethodError> {
    check(rollouts >= 1, "rollouts", "must be >= 1")?;
    Ok(simulator(domain, "evaluate a policy on")?
        .evaluate_monitored(policy, rollouts, seed, monitor)?)
}
