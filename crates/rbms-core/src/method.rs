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

use std::borrow::Cow;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::dataset::{Dataset, Transition};
use crate::distance::DistanceSpec;
use crate::domains::{Domain, Simulator};
use crate::fit::{FitError, MlFit};
use crate::lack_of_fit::{
    lack_of_fit, FitVerdict, LackOfFit, LackOfFitConfig, OneStepResiduals,
    DEFAULT_LACK_OF_FIT_QUERIES,
};
use crate::mfmc::{
    sparsity, Correction, Exhaustion, MfmcConfig, MfmcError, MfmcEstimate, MfmcEstimator, MfmcIndex,
};
use crate::monitor::{Interrupted, Monitor};
use crate::planner::{Plan, PlanError, ValueIteration};
use crate::rng::{derive_seed, Stream};
use crate::rollout::Evaluation;
use crate::search::{
    Evaluated, EvaluationError, Rbms, RbmsConfig, RbmsObjective, RbmsResult, SearchError,
    SearchKind, SearchSpace,
};
use crate::stats::{quantile, recentred_interval, Interval};
use crate::tabular::{TabularCounter, TabularModel, TabularPolicy, Unvisited};
use crate::task::{
    named, named_in, Bound, BoundPolicy, Dynamics, ModelClass, Named, ParamSpec, Policy,
    PolicyClass, StateSpace, Task,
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
    /// RBMS whose answer must beat ML's with confidence
    /// ([`Acceptance::Confident`], whatever the settings say).
    RbmsSafe,
    /// Policy search: RBMS's search and objective over the domain's
    /// [`PolicyClass`](crate::task::PolicyClass), with no model.
    RbmsPs,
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

const METHODS: [MethodInfo; 7] = [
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
        summary:
            "Reward Based Model Search, started from the ML fit (answer rule: the `accept` setting)",
    },
    MethodInfo {
        method: Method::RbmsSafe,
        name: "rbms-safe",
        aliases: &[],
        summary: "RBMS that keeps ML's parameters unless its answer beats them with confidence",
    },
    MethodInfo {
        method: Method::RbmsPs,
        name: "rbms-ps",
        aliases: &["policy-search"],
        summary: "policy search: RBMS's search and MFMC objective over the domain's policy class (answer rule: `accept`)",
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

/// How RBMS decides that a point beats the incumbent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Acceptance {
    /// Any higher estimate wins: the paper's experiments.
    Always,
    /// The paper's Sec. IV-B rule: a step, and the final answer over ML's
    /// parameters, must gain more than the bias bound `2 C alpha_pT`
    /// (`lipschitz` = `C`; `alpha_pT` estimated from the data).
    Margin,
    /// The search runs as with `always`; its answer replaces ML's
    /// parameters only when the one-sided lower confidence bound of the
    /// improvement, from a paired bootstrap over the logged episodes with
    /// fresh start states, is above zero (above `2 C alpha_pT` when
    /// `lipschitz` is set), and every action's match pool holds the `p T`
    /// transitions of `p` full-horizon episodes (else `alpha_pT` is
    /// infinite and a gain seen early in the horizon may not last). What a
    /// user with a real system should get.
    Confident,
    /// `confident`, guarded against MFMC's bias as well as its noise: the
    /// answer replaces ML's parameters only when (1) ML's one-step
    /// residuals are significantly above the data's noise floor (a class
    /// that fits the data to their noise leaves nothing to win but noise;
    /// see [`crate::lack_of_fit`]), (2) `confident` accepts, and (3)
    /// model-corrected MFMC ([`MfmcEstimator::estimate_corrected`], ML's
    /// model carrying each match to the episode's own state) confirms the
    /// gain with the same confidence. Plain MFMC's bias, which every
    /// bootstrap resample shares, comes from match distances; the
    /// corrected judge does not have it, so a gain only plain MFMC sees is
    /// not trusted. The default.
    #[default]
    Guarded,
}

impl Acceptance {
    /// Every rule.
    pub const ALL: [Acceptance; 4] = [
        Acceptance::Always,
        Acceptance::Margin,
        Acceptance::Confident,
        Acceptance::Guarded,
    ];

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Acceptance::Always => "always",
            Acceptance::Margin => "margin",
            Acceptance::Confident => "confident",
            Acceptance::Guarded => "guarded",
        }
    }

    /// A one-line description.
    pub fn summary(self) -> &'static str {
        match self {
            Acceptance::Always => "any higher MFMC estimate wins (the paper's experiments)",
            Acceptance::Margin => "gains must exceed the bias bound 2 C alpha_pT (the paper's Sec. IV-B; needs lipschitz)",
            Acceptance::Confident => "the answer must beat ML with confidence (paired bootstrap) on data that hold p T transitions per action, else ML",
            Acceptance::Guarded => "confident, and ML's residuals must exceed the data's noise floor and model-corrected MFMC must confirm the gain, else ML (the default)",
        }
    }
}

/// Settings of RBMS's search and of its MFMC objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RbmsSettings {
    /// The search strategy; `None`: [`SearchKind::Gradient`] (the paper's)
    /// for model search, [`SearchKind::Compass`] for policy search (see
    /// [`RbmsSettings::search_for`]).
    pub search: Option<SearchKind>,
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
    /// When a point beats the incumbent (and the answer beats ML).
    pub accept: Acceptance,
    /// Bootstrap resamples of the `confident` rule's final comparison.
    pub bootstrap: usize,
    /// Confidence of that comparison's lower bound, in (0, 1).
    pub confidence: f64,
    /// A Lipschitz constant `C` of the return (the paper's bias bound
    /// `C alpha_pT`); required by `margin`, optional for `confident`.
    pub lipschitz: Option<f64>,
    /// Random probes per action for `alpha_pT` (when `lipschitz` is set).
    pub sparsity_probes: usize,
    /// How many of the search's best distinct points are judged again on
    /// fresh start states before one is the answer (1: the best estimate
    /// wins, the paper's rule); `None`: see [`RbmsSettings::finalists_for`].
    pub finalists: Option<usize>,
    /// Independent estimates per finalist in that second judgement, each
    /// like the search's (`episodes_p` episodes, its own removal state) on
    /// fresh start states; their episodes are pooled.
    pub finalist_replicates: usize,
}

impl Default for RbmsSettings {
    fn default() -> Self {
        let search = RbmsConfig::default();
        Self {
            search: None,
            restarts: search.restarts,
            budget: search.budget,
            episodes_p: MfmcConfig::default().episodes,
            on_exhausted: Exhaustion::Pessimistic,
            mfmc_seed: None,
            accept: Acceptance::default(),
            bootstrap: DEFAULT_BOOTSTRAP,
            confidence: DEFAULT_CONFIDENCE,
            lipschitz: None,
            sparsity_probes: DEFAULT_SPARSITY_PROBES,
            finalists: None,
            finalist_replicates: DEFAULT_FINALIST_REPLICATES,
        }
    }
}

/// Policy search's finalists when a caller does not say.
pub const DEFAULT_POLICY_FINALISTS: usize = 10;
/// Replicate estimates per finalist when a caller does not say.
pub const DEFAULT_FINALIST_REPLICATES: usize = 5;

/// Bootstrap resamples when a caller does not say: enough for a 95 %
/// one-sided bound to rest on 10 replicates in its tail.
pub const DEFAULT_BOOTSTRAP: usize = 200;
/// Confidence of intervals and bounds when a caller does not say.
pub const DEFAULT_CONFIDENCE: f64 = 0.95;
/// Random probes per action for `alpha_pT` when the bias bound is needed.
pub const DEFAULT_SPARSITY_PROBES: usize = 20;

/// Check the settings of a bootstrap interval, naming the field.
fn check_bootstrap(
    resamples: usize,
    confidence: f64,
    lipschitz: Option<f64>,
) -> Result<(), ConfigError> {
    check(resamples >= 1, "bootstrap", "must be >= 1")?;
    check(
        confidence > 0.0 && confidence < 1.0,
        "confidence",
        "must be in (0, 1)",
    )?;
    check(
        lipschitz.is_none_or(|c| c.is_finite() && c >= 0.0),
        "lipschitz",
        "must be finite and >= 0",
    )
}

impl RbmsSettings {
    /// The strategy a search over models (`policies == false`) or policies
    /// runs. Policy search defaults to compass search because it found
    /// better policies: mountain car c = 0.005, 2500 episodes, seeds 1-4,
    /// true returns -118, -118, -209, -115 against gradient ascent's -242,
    /// -149, -125, -238 (the switching line's J has wide flat plateaus,
    /// where central differences see no slope).
    pub fn search_for(&self, policies: bool) -> SearchKind {
        self.search.unwrap_or(if policies {
            SearchKind::Compass
        } else {
            SearchKind::Gradient
        })
    }

    /// How many finalists a search over models or policies judges again.
    /// The search's best estimate is the maximum of ~150 noisy ones on the
    /// same 10 start states, so it is biased up (the winner's curse);
    /// judging the best 10 distinct points again on fresh start states
    /// took policy search on mountain car (c = 0.005, 2500 episodes) from
    /// true returns -180.6 and -235.9 to about -120 on the two seeds where
    /// the curse had struck (5 and 10 of Fig. 3(a)). A finalist costs a
    /// few MFMC estimates for a policy but a plan for a model, and model
    /// search's figures are the paper's rule: 1 there.
    pub fn finalists_for(&self, policies: bool) -> usize {
        self.finalists.unwrap_or(if policies {
            DEFAULT_POLICY_FINALISTS
        } else {
            1
        })
    }

    /// Check the ranges, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.budget >= 1, "budget", "must be >= 1")?;
        check(
            self.finalists.is_none_or(|k| k >= 1),
            "finalists",
            "must be >= 1",
        )?;
        check(
            self.finalist_replicates >= 1,
            "finalist_replicates",
            "must be >= 1",
        )?;
        check(self.episodes_p >= 1, "episodes_p", "must be >= 1")?;
        check_bootstrap(self.bootstrap, self.confidence, self.lipschitz)?;
        check(
            self.accept != Acceptance::Margin || self.lipschitz.is_some(),
            "lipschitz",
            "is required by accept = margin",
        )?;
        check(
            self.lipschitz.is_none() || self.sparsity_probes >= 1,
            "sparsity_probes",
            "must be >= 1 when lipschitz is set",
        )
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
    /// Policy search needs a policy class.
    #[error("domain `{0}` has no policy class, so rbms-ps is not available")]
    NoPolicyClass(String),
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

/// The least-squares fit's numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlReport {
    /// Mean squared scaled residual per state dimension and transition.
    #[serde(with = "crate::float_encoding")]
    pub mse: f64,
    /// Transitions fitted (after trimming).
    pub transitions: usize,
    /// What each dimension's residual was divided by.
    #[serde(with = "crate::float_encoding::vec")]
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
    #[serde(rename = "J", default, with = "crate::float_encoding::option")]
    pub value: Option<f64>,
}

/// RBMS's numbers: the objective at the answer and at ML, the search's
/// settings and cost, and its trace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbmsReport {
    /// `J` at the chosen parameters (on the finalists' fresh start states
    /// when they were judged again, else the search's).
    #[serde(rename = "J", default, with = "crate::float_encoding::option")]
    pub value: Option<f64>,
    /// `J` at ML's fit, by the same judge as `J`.
    #[serde(rename = "J_ml", default, with = "crate::float_encoding::option")]
    pub value_ml: Option<f64>,
    /// The ML fit the search started from.
    pub ml_parameters: Named,
    /// Its residual.
    #[serde(with = "crate::float_encoding")]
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
    #[serde(default, with = "crate::float_encoding::option")]
    pub wall_seconds: Option<f64>,
    /// Every evaluated point, in order.
    pub trace: Vec<SearchPoint>,
    /// How the answer was chosen from the search's best point (absent in
    /// files written before acceptance rules existed: `always`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selection: Option<Selection>,
    /// The finalists judged again on fresh start states, best search
    /// estimate first (absent when only one was: the search's best point
    /// is then the candidate, with its search estimate).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub finalists: Vec<Finalist>,
    /// Whether ML's class fits these data to their noise floor (absent
    /// where the data cannot tell, as with a single logged episode).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lack_of_fit: Option<LackOfFit>,
    /// Model-corrected MFMC's estimate of the chosen policy (ML's model
    /// carrying each match to the episode's own state), from the search's
    /// start states. Far from `J`, plain MFMC's stitched episodes do not
    /// follow this policy where the data are sparse: its `J` is not to be
    /// trusted.
    #[serde(
        rename = "J_corrected",
        default,
        skip_serializing_if = "Option::is_none",
        with = "crate::float_encoding::option"
    )]
    pub value_corrected: Option<f64>,
    /// The same for ML's policy.
    #[serde(
        rename = "J_ml_corrected",
        default,
        skip_serializing_if = "Option::is_none",
        with = "crate::float_encoding::option"
    )]
    pub value_ml_corrected: Option<f64>,
}

impl RbmsReport {
    /// How far the data can be trusted, in one line: the lack-of-fit
    /// verdict and each policy's plain against model-corrected estimate.
    pub fn trust_summary(&self) -> String {
        let fit = match &self.lack_of_fit {
            Some(l) => format!(
                "{} (residual / noise floor F = {}, lower bound {})",
                l.verdict.describe(),
                join_numbers(&l.ratio),
                join_numbers(&l.lower_bound)
            ),
            None => "the data cannot tell noise from misfit (no near pairs across episodes)".into(),
        };
        let judged = |plain: Option<f64>, corrected: Option<f64>| match (plain, corrected) {
            (Some(p), Some(c)) => format!("MFMC {p:.4}, model-corrected {c:.4}"),
            (Some(p), None) => format!("MFMC {p:.4}, model-corrected failed"),
            (None, _) => "MFMC failed".into(),
        };
        format!(
            "lack of fit: {fit}; chosen policy: {}; ML's policy: {}",
            judged(self.value, self.value_corrected),
            judged(self.value_ml, self.value_ml_corrected)
        )
    }
}

/// Numbers as `a, b, c` at four significant digits.
fn join_numbers(xs: &[f64]) -> String {
    xs.iter()
        .map(|x| format!("{x:.4}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A point judged again after the search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Finalist {
    /// The parameters by name.
    pub theta: Named,
    /// Its estimate in the search.
    #[serde(rename = "J_search", with = "crate::float_encoding")]
    pub search_value: f64,
    /// Its estimate on the fresh start states (`None`: that failed).
    #[serde(rename = "J_final", default, with = "crate::float_encoding::option")]
    pub final_value: Option<f64>,
}

/// Why RBMS answered what it did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selection {
    /// The rule applied.
    pub rule: Acceptance,
    /// The search's best point by its estimate: the answer unless rejected.
    pub candidate: Named,
    /// Its `J`.
    #[serde(
        rename = "J_candidate",
        default,
        with = "crate::float_encoding::option"
    )]
    pub candidate_value: Option<f64>,
    /// `alpha_pT(D)`, when the bias bound was needed.
    #[serde(default, with = "crate::float_encoding::option")]
    pub alpha_pt: Option<f64>,
    /// The gain required: `2 C alpha_pT` (0 without a Lipschitz constant).
    #[serde(with = "crate::float_encoding::null_is_infinity")]
    pub margin: f64,
    /// `confident`: mean of the paired bootstrap replicates of
    /// `J(candidate) - J(ML)`.
    #[serde(default, with = "crate::float_encoding::option")]
    pub improvement_mean: Option<f64>,
    /// `confident`: their one-sided lower bound at `confidence`.
    #[serde(default, with = "crate::float_encoding::option")]
    pub improvement_lower_bound: Option<f64>,
    /// `confident`: resamples and confidence used.
    pub resamples: Option<usize>,
    /// `confident`: the bound's confidence.
    #[serde(default, with = "crate::float_encoding::option")]
    pub confidence: Option<f64>,
    /// `confident`: the fewest logged transitions any action's matches
    /// can draw on ([`crate::mfmc::MfmcIndex::smallest_pool`]).
    pub smallest_pool: Option<usize>,
    /// `confident`: the `p T` transitions a full-horizon estimate needs in
    /// every pool; with fewer the answer is ML's fit.
    pub full_horizon_need: Option<usize>,
    /// `guarded`: mean of the paired bootstrap replicates of the gain by
    /// model-corrected MFMC (absent when an earlier condition decided).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "crate::float_encoding::option"
    )]
    pub corrected_improvement_mean: Option<f64>,
    /// `guarded`: their one-sided lower bound at `confidence`.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        with = "crate::float_encoding::option"
    )]
    pub corrected_improvement_lower_bound: Option<f64>,
    /// Whether the candidate was accepted (else the answer is ML's fit).
    pub accepted: bool,
    /// One line saying why.
    pub reason: String,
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
    #[serde(default, with = "crate::float_encoding::option")]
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

/// A dataset and the deterministic work several methods on it share: ML's
/// fit, MFMC's index of the data and RBMS's search.
///
/// The methods of one experiment group start from ML's fit of the same
/// data (ML itself, RBMS's start and baseline, the safe rule's, policy
/// search's baseline), every method's MFMC estimates use the same index
/// (built per job, its kd-trees were a tenth of a mountain-car group's
/// work), and `rbms` and `rbms-safe` run the same search (`confident`
/// judges only the search's answer). Each is deterministic in what it is keyed by, so
/// one computation serves them all with the same numbers. A result is
/// kept with its key; a call with another key computes afresh (and keeps
/// the first).
pub struct SharedFits<'a> {
    data: &'a Dataset,
    ml: Kept<(String, MlSettings, u64), (Vec<f64>, MlReport)>,
    index: Kept<IndexKey, MfmcIndex>,
    search: Kept<SearchKey, RbmsResult>,
}

/// What MFMC's index of a dataset depends on besides the data: the
/// distance and the task's action values (one tree per action when
/// actions must match, the values as a coordinate when weighted).
type IndexKey = (DistanceSpec, Vec<f64>);

/// What a search's result depends on: the space searched (the model or
/// policy class's name), the settings with the acceptance rule set aside
/// unless it steers the steps (`margin`), the first point and the seed.
type SearchKey = (String, RbmsSettings, Vec<f64>, u64);

/// One computed value and the key it was computed for.
struct Kept<K, V>(std::sync::OnceLock<(K, V)>);

impl<K: PartialEq, V: Clone> Kept<K, V> {
    fn new() -> Self {
        Self(std::sync::OnceLock::new())
    }

    /// The kept value if it was computed for `key`, else `compute()`'s
    /// (kept when nothing is yet; borrowed then too). Errors are never kept.
    fn get_or_compute<E>(
        &self,
        key: K,
        compute: impl FnOnce() -> Result<V, E>,
    ) -> Result<Cow<'_, V>, E> {
        if let Some((kept, value)) = self.0.get() {
            if *kept == key {
                return Ok(Cow::Borrowed(value));
            }
            return compute().map(Cow::Owned);
        }
        let value = compute()?;
        match self.0.set((key, value)) {
            Ok(()) => Ok(Cow::Borrowed(&self.0.get().expect("just set").1)),
            // Another thread kept its value first: this one is still ours.
            Err((_, value)) => Ok(Cow::Owned(value)),
        }
    }
}

impl<'a> SharedFits<'a> {
    /// `data`, with nothing computed yet.
    pub fn new(data: &'a Dataset) -> Self {
        Self {
            data,
            ml: Kept::new(),
            index: Kept::new(),
            search: Kept::new(),
        }
    }

    /// The dataset.
    pub fn data(&self) -> &'a Dataset {
        self.data
    }

    /// ML's fit of `class` to the whole dataset: the kept one when it was
    /// computed for the same class, settings and seed.
    fn ml_fit(
        &self,
        space: &StateSpace,
        class: &dyn ModelClass,
        settings: &MlSettings,
        seed: u64,
    ) -> Result<(Vec<f64>, MlReport), MethodError> {
        let key = (class.name().to_string(), settings.clone(), seed);
        self.ml
            .get_or_compute(key, || ml_fit(space, class, self.data, settings, seed))
            .map(Cow::into_owned)
    }

    /// MFMC's index of the dataset for `task` under `distance`: the kept
    /// one when it was built for the same distance and action values.
    fn mfmc_index(
        &self,
        task: &dyn Task,
        distance: DistanceSpec,
    ) -> Result<Cow<'_, MfmcIndex>, MfmcError> {
        let key = (distance.clone(), task.actions().values().to_vec());
        self.index
            .get_or_compute(key, || MfmcIndex::new(self.data, task, distance))
    }
}

/// ML's least-squares fit of `class` to `data` in the task's state
/// `space` (periodic dimensions round their circle), with its report.
fn ml_fit(
    space: &StateSpace,
    class: &dyn ModelClass,
    data: &Dataset,
    settings: &MlSettings,
    seed: u64,
) -> Result<(Vec<f64>, MlReport), MethodError> {
    let fit = settings.fit(seed).fit_in(space, class, data)?;
    let report = MlReport {
        mse: fit.mse,
        transitions: fit.transitions,
        residual_scales: fit.scales.clone(),
        starts: settings.starts,
        seed,
    };
    Ok((fit.theta, report))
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
    fit_shared(
        domain,
        method,
        &SharedFits::new(data),
        settings,
        seed,
        monitor,
    )
}

/// [`fit`] on `data`'s dataset, reusing (or keeping) its ML fit and RBMS
/// search: what runs several methods on one dataset (an experiment group)
/// calls.
pub fn fit_shared(
    domain: &dyn Domain,
    method: Method,
    data: &SharedFits<'_>,
    settings: &MethodSettings,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<Fit, MethodError> {
    settings.validate()?;
    let started = Instant::now();
    let class = domain.model_class();
    let space = domain.task().state_space();
    let shared = data;
    let data = shared.data();
    let (model, report) = match method {
        Method::TrueModel => {
            true_dynamics(domain)?;
            (Model::TrueModel, FitReport::TrueModel)
        }
        Method::Ml => {
            let (theta, report) = shared.ml_fit(space, class, &settings.ml, seed)?;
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
            let (theta, report) = ml_fit(space, class, &kept, &settings.ml, seed)?;
            (Model::Parametric(theta), FitReport::Ml(report))
        }
        Method::Rbms | Method::RbmsSafe | Method::RbmsPs => {
            let accept = match method {
                Method::RbmsSafe => Acceptance::default(),
                _ => settings.rbms.accept,
            };
            let policies = if method == Method::RbmsPs {
                Some(policy_class(domain)?)
            } else {
                None
            };
            let (start, ml_report) = shared.ml_fit(space, class, &settings.ml, seed)?;
            let (model, report) = fit_rbms(
                domain,
                shared,
                &settings.rbms,
                accept,
                policies,
                start,
                ml_report,
                seed,
                monitor,
            )?;
            (model, FitReport::Rbms(Box::new(report)))
        }
        Method::MlTabular => {
            let model = tabular_model(domain, data, domain.options().unvisited)?;
            return Ok(tabular_fit(model, started));
        }
    };
    Ok(Fit {
        method,
        model,
        report,
    })
}

/// The domain's policy class, or an error.
fn policy_class(domain: &dyn Domain) -> Result<&dyn PolicyClass, MethodError> {
    domain
        .policy_class()
        .ok_or_else(|| MethodError::NoPolicyClass(domain.name().into()))
}

/// RBMS with the ML fit `start` as the baseline: the search over the
/// domain's model class, or over `policies` when given (model search starts
/// from `start`, policy search from the policy box's centre), then the acceptance rule's choice between its best point and
/// ML's model.
#[allow(clippy::too_many_arguments)]
fn fit_rbms(
    domain: &dyn Domain,
    shared: &SharedFits<'_>,
    rbms: &RbmsSettings,
    accept: Acceptance,
    policies: Option<&dyn PolicyClass>,
    start: Vec<f64>,
    ml_report: MlReport,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<(Model, RbmsReport), MethodError> {
    let started = Instant::now();
    let data = shared.data();
    let class = domain.model_class();
    let task = domain.task();
    let index = shared.mfmc_index(task, domain.distance())?;
    let mfmc_seed = rbms.mfmc_seed.unwrap_or(seed);
    let mfmc_config = MfmcConfig {
        episodes: rbms.episodes_p,
        on_exhausted: rbms.on_exhausted,
        seed: mfmc_seed,
        trace: false,
    };
    let mfmc = MfmcEstimator::new(task, data, &index, mfmc_config.clone())?;
    // The bias bound 2 C alpha_pT, where a rule uses it.
    let alpha_pt = match (accept, rbms.lipschitz) {
        (Acceptance::Always, _) | (_, None) => None,
        (_, Some(_)) => Some(sparsity(
            data,
            task,
            &domain.distance(),
            mfmc.full_horizon_need(),
            rbms.sparsity_probes,
            mfmc_seed,
        )?),
    };
    let margin = match (alpha_pt, rbms.lipschitz) {
        (Some(alpha), Some(c)) => 2.0 * c * alpha,
        _ => 0.0,
    };
    // Policy search plans nothing (ML's baseline plans with its own planner).
    let planner;
    let search_space = match policies {
        None => {
            planner = ValueIteration::new(domain.grid(), task)?;
            SearchSpace::Models {
                task,
                class,
                planner: &planner,
            }
        }
        Some(policies) => SearchSpace::Policies(policies),
    };
    let objective = RbmsObjective::over(search_space, &mfmc);
    let step_margin = if accept == Acceptance::Margin {
        margin
    } else {
        0.0
    };
    let search_kind = rbms.search_for(policies.is_some());
    let strategy = search_kind.strategy_with_margin(step_margin);
    let first: Vec<f64> = match search_space {
        SearchSpace::Models { .. } => start.clone(),
        SearchSpace::Policies(policies) => {
            policies.params().iter().map(|p| p.from_unit(0.5)).collect()
        }
    };
    // Every rule but `margin` (which steers steps) searches alike.
    let space_name = match policies {
        None => format!("models {}", class.name()),
        Some(policies) => format!("policies {}", policies.name()),
    };
    let key_settings = RbmsSettings {
        accept: match accept {
            Acceptance::Margin => Acceptance::Margin,
            Acceptance::Always | Acceptance::Confident | Acceptance::Guarded => Acceptance::Always,
        },
        ..rbms.clone()
    };
    let key = (space_name, key_settings, first.clone(), seed);
    let search = shared.search.get_or_compute(key, || {
        Rbms {
            objective: &objective,
            strategy: strategy.as_ref(),
            config: RbmsConfig {
                restarts: rbms.restarts,
                budget: rbms.budget,
                seed,
            },
        }
        .run(&first, monitor)
    })?;
    let specs = search_space.params();
    // The finalists, when more than one, are judged again by replicates
    // of the search's estimator on fresh start states; they then judge
    // ML's model too. (With a fixed start state, as cart-pole's, every
    // replicate is the search's own estimate, and the search's best stays.)
    let finalists_wanted = rbms.finalists_for(policies.is_some());
    let judges: Vec<MfmcEstimator<'_>> = if finalists_wanted > 1 {
        (0..rbms.finalist_replicates)
            .map(|r| {
                MfmcEstimator::new(
                    task,
                    data,
                    &index,
                    MfmcConfig {
                        seed: derive_seed(mfmc_seed, Stream::Finalists, r as u64),
                        ..mfmc_config.clone()
                    },
                )
            })
            .collect::<Result<_, _>>()?
    } else {
        Vec::new()
    };
    let objectives: Vec<RbmsObjective<'_>> = judges
        .iter()
        .map(|j| RbmsObjective::over(search_space, j))
        .collect();
    let (best, finalists) = if objectives.is_empty() {
        (search.best.clone(), Vec::new())
    } else {
        judge_finalists(&search, finalists_wanted, &objectives, specs)
    };
    // ML's model is the baseline: the search's first start in model
    // search, an extra estimate in policy search; the finalists' judges'
    // when there are any.
    let baseline = Model::Parametric(start.clone());
    let ml = match search_space {
        SearchSpace::Models { .. } if objectives.is_empty() => search.first_start.clone(),
        SearchSpace::Models { .. } => pooled(
            &start,
            objectives
                .iter()
                .map(|o| o.evaluate_uncached(&start))
                .collect(),
        ),
        SearchSpace::Policies(_) => {
            let policy = baseline.plan(domain)?;
            let estimate = |m: &MfmcEstimator<'_>| Evaluated {
                theta: start.clone(),
                outcome: m.estimate(&policy).map_err(EvaluationError::from),
            };
            if judges.is_empty() {
                estimate(&mfmc)
            } else {
                pooled(&start, judges.iter().map(estimate).collect())
            }
        }
    };
    let candidate = match search_space {
        SearchSpace::Models { .. } => Model::Parametric(best.theta.clone()),
        SearchSpace::Policies(_) => Model::Policy(best.theta.clone()),
    };
    // ML's model judges the data (its residuals against their noise
    // floor) and corrects MFMC's matches, for every rule's report and the
    // guarded rule's decision.
    let ml_model = Bound {
        class,
        theta: &start,
    };
    let residuals = OneStepResiduals::new(&ml_model, data, task.state_space());
    let lack = residuals
        .all_finite()
        .then(|| {
            lack_of_fit(
                &residuals,
                data,
                task,
                &index,
                &LackOfFitConfig {
                    queries: DEFAULT_LACK_OF_FIT_QUERIES,
                    resamples: rbms.bootstrap,
                    confidence: rbms.confidence,
                    seed: mfmc_seed,
                },
            )
        })
        .flatten();
    let correction = Correction {
        model: &ml_model,
        residuals: &residuals,
    };
    let (candidate_policy, baseline_policy) = (candidate.plan(domain)?, baseline.plan(domain)?);
    let corrected = |policy: &dyn Policy| {
        residuals
            .all_finite()
            .then(|| mfmc.estimate_corrected(policy, &correction).ok())
            .flatten()
            .map(|e| e.mean_return)
    };
    let (candidate_corrected, ml_corrected) =
        (corrected(&candidate_policy), corrected(&baseline_policy));
    let selection = select(
        &Judges {
            mfmc: &mfmc,
            correction: residuals.all_finite().then_some(&correction),
            lack_of_fit: lack.as_ref(),
        },
        rbms,
        accept,
        Bias { margin, alpha_pt },
        (&candidate, &best, &candidate_policy),
        (&baseline, &ml, &baseline_policy),
        specs,
        mfmc_seed,
    )?;
    let (model, chosen, chosen_corrected) = if selection.accepted {
        (candidate, &best, candidate_corrected)
    } else {
        (baseline, &ml, ml_corrected)
    };
    let report = RbmsReport {
        value: chosen.value(),
        value_ml: ml.value(),
        ml_parameters: named(class, &start),
        ml_mse: ml_report.mse,
        search: search_kind,
        restarts: rbms.restarts,
        budget: rbms.budget,
        evaluations: search.evaluations,
        failed_evaluations: search.failed_evaluations,
        episodes_p: rbms.episodes_p,
        mfmc_seed,
        mfmc: chosen.outcome.clone().ok(),
        seed,
        wall_seconds: Some(started.elapsed().as_secs_f64()),
        trace: search
            .trace
            .iter()
            .map(|t| SearchPoint {
                start: t.start,
                theta: named_in(specs, &t.theta),
                value: t.value,
            })
            .collect(),
        selection: Some(selection),
        finalists,
        lack_of_fit: lack,
        value_corrected: chosen_corrected,
        value_ml_corrected: ml_corrected,
    };
    Ok((model, report))
}

/// One point's independent estimates as one (the first failure, if any).
fn pooled(theta: &[f64], replicates: Vec<Evaluated>) -> Evaluated {
    let outcome = replicates
        .into_iter()
        .map(|e| e.outcome)
        .collect::<Result<Vec<_>, _>>()
        .map(|parts| MfmcEstimate::pooled(&parts).expect("at least one replicate"));
    Evaluated {
        theta: theta.to_vec(),
        outcome,
    }
}

/// The best `k` distinct points of the search by their estimate, judged
/// again by the replicate `objectives` (fresh start states, pooled): the
/// best of them (the first on ties, so the search's order decides) and
/// every finalist's numbers. If every finalist's new estimate fails, the
/// search's best point stays.
fn judge_finalists(
    search: &RbmsResult,
    k: usize,
    objectives: &[RbmsObjective<'_>],
    specs: &[ParamSpec],
) -> (Evaluated, Vec<Finalist>) {
    let mut points: Vec<(&[f64], f64)> = Vec::new();
    for t in &search.trace {
        if let Some(v) = t.value {
            if !points.iter().any(|(theta, _)| *theta == t.theta.as_slice()) {
                points.push((&t.theta, v));
            }
        }
    }
    // Stable: equal estimates keep the search's order.
    points.sort_by(|a, b| b.1.total_cmp(&a.1));
    points.truncate(k);
    let thetas: Vec<Vec<f64>> = points.iter().map(|(theta, _)| theta.to_vec()).collect();
    let replicates: Vec<Vec<Evaluated>> = objectives
        .iter()
        .map(|o| o.evaluate_batch(&thetas).0)
        .collect();
    let judged: Vec<Evaluated> = thetas
        .iter()
        .enumerate()
        .map(|(i, theta)| pooled(theta, replicates.iter().map(|r| r[i].clone()).collect()))
        .collect();
    let finalists = points
        .iter()
        .zip(&judged)
        .map(|((theta, v), e)| Finalist {
            theta: named_in(specs, theta),
            search_value: *v,
            final_value: e.value(),
        })
        .collect();
    let winner =
        judged
            .iter()
            .filter(|e| e.value().is_some())
            .fold(None, |best: Option<&Evaluated>, e| {
                if best.is_none_or(|b| e.score() > b.score()) {
                    Some(e)
                } else {
                    best
                }
            });
    (winner.unwrap_or(&search.best).clone(), finalists)
}

/// The bias bound an acceptance rule adds to the required gain.
struct Bias {
    /// `2 C alpha_pT`, or 0 without a Lipschitz constant.
    margin: f64,
    alpha_pt: Option<f64>,
}

/// What an acceptance rule may consult besides the two estimates: plain
/// MFMC (the search's estimator), the model correction (absent when ML's
/// model diverged on a logged state) and the lack-of-fit test (absent when
/// the data cannot tell).
struct Judges<'a> {
    mfmc: &'a MfmcEstimator<'a>,
    correction: Option<&'a Correction<'a>>,
    lack_of_fit: Option<&'a LackOfFit>,
}

/// A paired bootstrap of the gain `J(candidate) - J(ML)`: the replicates'
/// mean and one-sided lower bound.
fn bootstrap_gain(replicates: &[Vec<f64>], confidence: f64) -> (f64, f64) {
    let gains: Vec<f64> = replicates[0]
        .iter()
        .zip(&replicates[1])
        .map(|(c, m)| c - m)
        .collect();
    let mean = gains.iter().sum::<f64>() / gains.len() as f64;
    (mean, quantile(&gains, 1.0 - confidence))
}

/// Apply the acceptance rule to the search's best point (`candidate`: its
/// model or policy, its evaluation and its planned policy) against ML's
/// (`baseline`); `specs` name the candidate's parameters.
#[allow(clippy::too_many_arguments)]
fn select(
    judges: &Judges<'_>,
    rbms: &RbmsSettings,
    accept: Acceptance,
    bias: Bias,
    candidate: (&Model, &Evaluated, &dyn Policy),
    baseline: (&Model, &Evaluated, &dyn Policy),
    specs: &[ParamSpec],
    mfmc_seed: u64,
) -> Result<Selection, MethodError> {
    let ((candidate, best, candidate_policy), (baseline, ml, baseline_policy)) =
        (candidate, baseline);
    let margin = bias.margin;
    let mut selection = Selection {
        rule: accept,
        candidate: named_in(specs, &best.theta),
        candidate_value: best.value(),
        alpha_pt: bias.alpha_pt,
        margin,
        improvement_mean: None,
        improvement_lower_bound: None,
        resamples: None,
        confidence: None,
        smallest_pool: None,
        full_horizon_need: None,
        corrected_improvement_mean: None,
        corrected_improvement_lower_bound: None,
        accepted: true,
        reason: String::new(),
    };
    if candidate == baseline {
        selection.reason = "the search's best point is ML's fit".into();
        return Ok(selection);
    }
    let name = accept.name();
    let keeping = "keeping ML's fit";
    if accept == Acceptance::Guarded {
        // The cheap test first: a class at its noise floor has nothing to win.
        let fits = match judges.lack_of_fit {
            None => Some(
                "the data cannot tell noise from misfit (no transition has a near neighbour \
                 of its action in another episode)"
                    .to_string(),
            ),
            Some(l) if l.verdict != FitVerdict::Misspecified => Some(format!(
                "{} (residual / noise floor F = {}, its lower bound {} is not above 1), so a \
                 better model in the class could only be noise",
                l.verdict.describe(),
                join_numbers(&l.ratio),
                join_numbers(&l.lower_bound)
            )),
            Some(_) => None,
        };
        if let Some(why) = fits {
            selection.accepted = false;
            selection.reason = format!("{name}: {why}; {keeping}");
            return Ok(selection);
        }
    }
    match accept {
        Acceptance::Always => selection.reason = "always: the highest estimate wins".into(),
        Acceptance::Margin => {
            let gain = best.score() - ml.score();
            selection.accepted = gain > margin;
            selection.reason = format!(
                "margin: its estimate beats ML's by {gain:.4}, {} the bias bound {margin:.4}",
                if selection.accepted {
                    "above"
                } else {
                    "not above"
                }
            );
        }
        Acceptance::Confident | Acceptance::Guarded => {
            let mfmc = judges.mfmc;
            let policies = [candidate_policy, baseline_policy];
            let replicates = mfmc.bootstrap(&policies, rbms.bootstrap, mfmc_seed)?;
            let (mean, lower) = bootstrap_gain(&replicates, rbms.confidence);
            selection.improvement_mean = Some(mean);
            selection.improvement_lower_bound = Some(lower);
            selection.resamples = Some(rbms.bootstrap);
            selection.confidence = Some(rbms.confidence);
            let (pool, need) = (mfmc.index().smallest_pool(), mfmc.full_horizon_need());
            selection.smallest_pool = Some(pool);
            selection.full_horizon_need = Some(need);
            // Both conditions: a confident gain, on data that can show
            // the whole horizon (else the gain may hold only early on).
            let confident = lower > margin;
            selection.accepted = confident && pool >= need;
            let percent = 100.0 * rbms.confidence;
            let bound = format!(
                "the {percent:.0} % lower bound of its gain over ML is {lower:.4} ({} {margin:.4})",
                if confident { "above" } else { "not above" },
            );
            selection.reason = if pool < need {
                format!(
                    "{name}: {bound}, but some action can be matched to only {pool} logged \
                     transitions, fewer than the p T = {need} that p episodes of the whole \
                     horizon need (alpha_pT is infinite), so the data cannot show whether the \
                     gain lasts; {keeping}"
                )
            } else if !confident {
                format!("{name}: {bound}; {keeping}")
            } else {
                format!("{name}: {bound}")
            };
            if accept == Acceptance::Guarded && selection.accepted {
                // The second judge, on the same resamples and start states.
                let Some(correction) = judges.correction else {
                    selection.accepted = false;
                    selection.reason = format!(
                        "{name}: {bound}, but ML's model diverges on a logged state, so \
                         model-corrected MFMC cannot confirm it; {keeping}"
                    );
                    return Ok(selection);
                };
                let replicates =
                    mfmc.bootstrap_corrected(&policies, correction, rbms.bootstrap, mfmc_seed)?;
                let (mean, lower) = bootstrap_gain(&replicates, rbms.confidence);
                selection.corrected_improvement_mean = Some(mean);
                selection.corrected_improvement_lower_bound = Some(lower);
                selection.accepted = lower > margin;
                selection.reason = format!(
                    "{name}: {bound}; by model-corrected MFMC it is {lower:.4} ({})",
                    if selection.accepted {
                        "confirmed".to_string()
                    } else {
                        format!(
                            "not above {margin:.4}: the gain plain MFMC sees may be its bias \
                             where the data are sparse; {keeping}"
                        )
                    }
                );
            }
        }
    }
    Ok(selection)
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

/// How a fitted model's policy acts, with the plan it acts on.
enum Acting<'a> {
    /// One-step lookahead through these dynamics on the plan.
    Lookahead(Plan, Lookahead<'a>),
    /// The greedy action of the state's nearest node.
    Tabular(Plan, &'a TabularModel),
    /// A policy class at fixed parameters (nothing was planned).
    Direct(BoundPolicy<'a>),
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

/// The policy a fitted model gives: planned on the domain's grid, or (for
/// [`Model::Policy`]) the policy class at the fitted parameters.
pub struct PlannedPolicy<'a> {
    domain: &'a dyn Domain,
    acting: Acting<'a>,
}

impl PlannedPolicy<'_> {
    /// The value function the policy acts on (`None` for a direct policy).
    pub fn plan(&self) -> Option<&Plan> {
        match &self.acting {
            Acting::Lookahead(plan, _) | Acting::Tabular(plan, _) => Some(plan),
            Acting::Direct(_) => None,
        }
    }
}

impl PlannedPolicy<'_> {
    /// `f` applied to the policy this one acts as.
    fn with<R>(&self, f: impl FnOnce(&dyn Policy) -> R) -> R {
        match &self.acting {
            Acting::Lookahead(plan, m) => f(&plan.policy(self.domain.task(), m.dynamics())),
            Acting::Tabular(plan, model) => f(&TabularPolicy { model, plan }),
            Acting::Direct(policy) => f(policy),
        }
    }
}

impl Policy for PlannedPolicy<'_> {
    fn act(&self, s: &[f64]) -> usize {
        self.with(|p| p.act(s))
    }

    fn act_batch(&self, states: &[f64], actions: &mut [usize]) {
        self.with(|p| p.act_batch(states, actions))
    }

    fn batch_rows(&self) -> usize {
        self.with(|p| p.batch_rows())
    }
}

impl Model {
    /// Plan with this model on the domain's grid (a [`Model::Policy`] is
    /// only bound to its parameters).
    pub fn plan<'a>(&'a self, domain: &'a dyn Domain) -> Result<PlannedPolicy<'a>, MethodError> {
        let task = domain.task();
        let planner = || ValueIteration::new(domain.grid(), task);
        let acting = match self {
            Model::TrueModel => {
                let m = true_dynamics(domain)?;
                Acting::Lookahead(planner()?.plan(task, m)?, Lookahead::True(m))
            }
            Model::Parametric(theta) => {
                let m = Bound {
                    class: domain.model_class(),
                    theta,
                };
                Acting::Lookahead(planner()?.plan(task, &m)?, Lookahead::Class(m))
            }
            Model::Tabular(model) => Acting::Tabular(model.plan(&planner()?, task), model),
            Model::Policy(theta) => Acting::Direct(BoundPolicy {
                class: policy_class(domain)?,
                theta,
            }),
        };
        Ok(PlannedPolicy { domain, acting })
    }

    /// The fitted parameters: a parametric model's, or a direct policy's.
    pub fn theta(&self) -> Option<&[f64]> {
        match self {
            Model::Parametric(theta) | Model::Policy(theta) => Some(theta),
            Model::TrueModel | Model::Tabular(_) => None,
        }
    }

    /// The fitted parameters by the names of the class they belong to (the
    /// domain's model class, or its policy class for a direct policy).
    pub fn named_theta(&self, domain: &dyn Domain) -> Result<Option<Named>, MethodError> {
        Ok(match self {
            Model::Parametric(theta) => Some(named(domain.model_class(), theta)),
            Model::Policy(theta) => Some(named_in(policy_class(domain)?.params(), theta)),
            Model::TrueModel | Model::Tabular(_) => None,
        })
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
    /// (0: not estimated, unless `lipschitz` asks for the bias bound:
    /// then [`DEFAULT_SPARSITY_PROBES`]).
    pub sparsity_probes: usize,
    /// Keep every match (for plots).
    pub trace: bool,
    /// Bootstrap resamples of the logged episodes for a confidence
    /// interval (0: none).
    pub bootstrap: usize,
    /// The interval's confidence, in (0, 1).
    pub confidence: f64,
    /// A Lipschitz constant `C` of the return: with `alpha_pT`, the bias
    /// bound `C alpha_pT` is reported.
    pub lipschitz: Option<f64>,
}

impl MfmcSettings {
    /// Check the ranges, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.episodes_p >= 1, "episodes_p", "must be >= 1")?;
        // Without resamples the interval settings are unused; `bootstrap`
        // itself is then checked as if it were 1.
        check_bootstrap(self.bootstrap.max(1), self.confidence, self.lipschitz)
    }

    /// Probes for `alpha_pT`: as set, or the default when only the bias
    /// bound asks for it.
    fn probes(&self) -> usize {
        match (self.sparsity_probes, self.lipschitz) {
            (0, Some(_)) => DEFAULT_SPARSITY_PROBES,
            (n, _) => n,
        }
    }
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
            bootstrap: 0,
            confidence: DEFAULT_CONFIDENCE,
            lipschitz: None,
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
    /// The bootstrap interval of the return, when resamples were asked for.
    pub interval: Option<Interval>,
    /// The bias bound `C alpha_pT`, when both are known.
    pub bias_bound: Option<f64>,
    /// The fewest logged transitions any action can be matched to.
    pub smallest_pool: usize,
    /// `p T`: what `p` full-horizon episodes need in every pool; with
    /// fewer, `alpha_pT` is infinite and the estimate cannot show whether
    /// a policy lasts the horizon (`confident` then keeps ML's fit).
    pub full_horizon_need: usize,
}

/// Two policies estimated on the same data, start states and resamples.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    /// The first policy's estimate.
    pub first: MfmcReport,
    /// The second's.
    pub second: MfmcReport,
    /// `J(first) - J(second)` on the estimator's start states.
    pub difference: f64,
    /// Its paired bootstrap interval, when resamples were asked for.
    pub difference_interval: Option<Interval>,
}

/// The MFMC estimate of `policy`'s return from `data`.
pub fn estimate(
    domain: &dyn Domain,
    data: &Dataset,
    policy: &dyn Policy,
    settings: &MfmcSettings,
) -> Result<MfmcReport, MethodError> {
    estimate_shared(domain, &SharedFits::new(data), policy, settings)
}

/// [`estimate`] over `shared`'s dataset with its kept MFMC index (what an
/// experiment group's jobs call: one index serves every method's estimate).
pub fn estimate_shared(
    domain: &dyn Domain,
    shared: &SharedFits<'_>,
    policy: &dyn Policy,
    settings: &MfmcSettings,
) -> Result<MfmcReport, MethodError> {
    let (mut reports, _) = estimate_all(domain, shared, &[policy], settings)?;
    Ok(reports.remove(0))
}

/// Estimate `first` and `second` on the same start states (and, with
/// `bootstrap`, the same resamples), with their paired difference.
pub fn compare(
    domain: &dyn Domain,
    data: &Dataset,
    first: &dyn Policy,
    second: &dyn Policy,
    settings: &MfmcSettings,
) -> Result<Comparison, MethodError> {
    let (mut reports, replicates) =
        estimate_all(domain, &SharedFits::new(data), &[first, second], settings)?;
    let second = reports.remove(1);
    let first = reports.remove(0);
    let difference = first.estimate.mean_return - second.estimate.mean_return;
    let difference_interval = replicates.map(|r| {
        let gains: Vec<f64> = r[0].iter().zip(&r[1]).map(|(a, b)| a - b).collect();
        recentred_interval(difference, &gains, settings.confidence)
    });
    Ok(Comparison {
        first,
        second,
        difference,
        difference_interval,
    })
}

/// Each policy's report, and the bootstrap replicates when asked for.
#[allow(clippy::type_complexity)]
fn estimate_all(
    domain: &dyn Domain,
    shared: &SharedFits<'_>,
    policies: &[&dyn Policy],
    settings: &MfmcSettings,
) -> Result<(Vec<MfmcReport>, Option<Vec<Vec<f64>>>), MethodError> {
    settings.validate()?;
    let task = domain.task();
    let data = shared.data();
    let index = shared.mfmc_index(task, domain.distance())?;
    let config = MfmcConfig {
        episodes: settings.episodes_p,
        on_exhausted: settings.on_exhausted,
        seed: settings.seed,
        trace: settings.trace,
    };
    let mfmc = MfmcEstimator::new(task, data, &index, config)?;
    let probes = settings.probes();
    let sparsity_alpha_pt = if probes > 0 {
        Some(sparsity(
            data,
            task,
            &domain.distance(),
            mfmc.full_horizon_need(),
            probes,
            settings.seed,
        )?)
    } else {
        None
    };
    let bias_bound = sparsity_alpha_pt
        .zip(settings.lipschitz)
        .map(|(a, c)| a * c);
    let replicates = (settings.bootstrap > 0)
        .then(|| mfmc.bootstrap(policies, settings.bootstrap, settings.seed))
        .transpose()?;
    let reports = policies
        .iter()
        .enumerate()
        .map(|(k, policy)| {
            let estimate = mfmc.estimate(*policy)?;
            let interval = replicates
                .as_ref()
                .map(|r| recentred_interval(estimate.mean_return, &r[k], settings.confidence));
            Ok(MfmcReport {
                estimate,
                sparsity_alpha_pt,
                interval,
                bias_bound,
                smallest_pool: index.smallest_pool(),
                full_horizon_need: mfmc.full_horizon_need(),
            })
        })
        .collect::<Result<Vec<_>, MethodError>>()?;
    Ok((reports, replicates))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};

    /// The methods of one group estimate over one index of their data
    /// (the RBMS lines' searches and every job's record): asking again with the same distance and actions returns the
    /// kept index itself (nothing is rebuilt), another distance gets its
    /// own and the kept one stays, and fits and estimates through the
    /// shared index are those of fresh ones (the sharing is exact).
    #[test]
    fn the_methods_of_a_group_share_one_mfmc_index() {
        let d = MountainCarDomain::new(MountainCarConfig {
            grid_x: 40,
            grid_v: 30,
            ..Default::default()
        })
        .unwrap();
        let data = d.simulator().unwrap().collect(20, 1);
        let shared = SharedFits::new(&data);
        let task = d.task();
        let first = shared.mfmc_index(task, d.distance()).unwrap();
        let again = shared.mfmc_index(task, d.distance()).unwrap();
        let (Cow::Borrowed(a), Cow::Borrowed(b)) = (&first, &again) else {
            panic!("the kept index was not lent")
        };
        assert!(std::ptr::eq(*a, *b), "the index was built twice");
        let mut other = d.distance();
        other.weights[0] *= 2.0;
        assert!(matches!(
            shared.mfmc_index(task, other).unwrap(),
            Cow::Owned(_)
        ));
        let kept = shared.mfmc_index(task, d.distance()).unwrap();
        assert!(matches!(kept, Cow::Borrowed(k) if std::ptr::eq(k, *a)));

        let settings = MethodSettings {
            rbms: RbmsSettings {
                budget: 10,
                restarts: 1,
                accept: Acceptance::Always,
                ..Default::default()
            },
            ..Default::default()
        };
        for method in [Method::Rbms, Method::RbmsSafe, Method::RbmsPs] {
            let through = fit_shared(&d, method, &shared, &settings, 2, &|_| {}).unwrap();
            let fresh = fit(&d, method, &data, &settings, 2, &|_| {}).unwrap();
            assert_eq!(through.model, fresh.model, "{method:?}");
            let (FitReport::Rbms(a), FitReport::Rbms(b)) = (&through.report, &fresh.report) else {
                panic!("RBMS reports")
            };
            assert_eq!((&a.trace, &a.mfmc), (&b.trace, &b.mfmc), "{method:?}");
            let policy = through.model.plan(&d).unwrap();
            let mfmc = MfmcSettings {
                seed: 3,
                ..MfmcSettings::default()
            };
            assert_eq!(
                estimate_shared(&d, &shared, &policy, &mfmc).unwrap(),
                estimate(&d, &data, &policy, &mfmc).unwrap(),
                "{method:?}"
            );
        }
    }
}
