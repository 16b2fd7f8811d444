//! The learners end to end, over a [`Domain`]: ML (optionally on the
//! domain's relevant region), RBMS started from ML, and planning plus
//! true-system evaluation. The CLI and the experiment runner both call
//! these, so every method is defined once.

use crate::config::ConfigError;
use crate::dataset::Dataset;
use crate::domains::Domain;
use crate::fit::{FitError, FitResult, MlFit};
use crate::mfmc::{MfmcConfig, MfmcError, MfmcEstimator, MfmcIndex};
use crate::planner::ValueIteration;
use crate::rollout::{evaluate, Evaluation};
use crate::search::{
    CompassSearch, GradientAscent, Rbms, RbmsConfig, RbmsObjective, RbmsResult, SearchStrategy,
};
use crate::tabular::{TabularModel, TabularPolicy};
use crate::task::Dynamics;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    #[error("domain `{0}` defines no relevant region, so ml-trimmed is not available")]
    NoRelevantRegion(String),
    #[error("no transitions are left after trimming to the relevant region")]
    EmptyAfterTrim,
    #[error("domain `{0}` has no true-model dynamics")]
    NoTrueModel(String),
    #[error(transparent)]
    Fit(#[from] FitError),
    #[error(transparent)]
    Mfmc(#[from] MfmcError),
    #[error(transparent)]
    Plan(#[from] crate::planner::PlanError),
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// Which data ML is fitted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MlData {
    All,
    /// Only the domain's relevant region (the paper's "irrelevant data removed").
    Trimmed,
}

pub fn fit_ml(
    domain: &dyn Domain,
    data: &Dataset,
    which: MlData,
    ml: &MlFit,
) -> Result<FitResult, PipelineError> {
    let data = match which {
        MlData::All => std::borrow::Cow::Borrowed(data),
        MlData::Trimmed => {
            let region = domain
                .relevant_region()
                .ok_or_else(|| PipelineError::NoRelevantRegion(domain.name().into()))?;
            let kept = region.apply(data);
            if kept.is_empty() && !data.is_empty() {
                return Err(PipelineError::EmptyAfterTrim);
            }
            std::borrow::Cow::Owned(kept)
        }
    };
    Ok(ml.fit(domain.model_class(), &data)?)
}

/// A search strategy by name, with its default settings.
#[derive(Clone, Debug, PartialEq)]
pub enum Strategy {
    Gradient(GradientAscent),
    Compass(CompassSearch),
}

impl Strategy {
    pub fn as_dyn(&self) -> &dyn SearchStrategy {
        match self {
            Strategy::Gradient(s) => s,
            Strategy::Compass(s) => s,
        }
    }
}

/// Everything RBMS needs besides the domain and data.
#[derive(Clone, Debug, PartialEq)]
pub struct RbmsSettings {
    pub strategy: Strategy,
    pub search: RbmsConfig,
    pub mfmc: MfmcConfig,
    pub ml: MlFit,
}

impl Default for RbmsSettings {
    fn default() -> Self {
        Self {
            strategy: Strategy::Gradient(GradientAscent::default()),
            search: RbmsConfig::default(),
            mfmc: MfmcConfig {
                on_exhausted: crate::mfmc::Exhaustion::Pessimistic,
                ..MfmcConfig::default()
            },
            ml: MlFit::default(),
        }
    }
}

/// The ML fit RBMS starts from, and the search's result.
pub struct RbmsOutcome {
    pub ml: FitResult,
    pub search: RbmsResult,
}

/// RBMS on `data`: fit ML, then search from it and the random restarts.
pub fn fit_rbms(
    domain: &dyn Domain,
    data: &Dataset,
    settings: &RbmsSettings,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<RbmsOutcome, PipelineError> {
    let ml = fit_ml(domain, data, MlData::All, &settings.ml)?;
    let task = domain.task();
    let planner = ValueIteration::new(domain.grid(), task)?;
    let index = MfmcIndex::new(data, task, domain.distance())?;
    let mfmc = MfmcEstimator::new(task, data, &index, settings.mfmc.clone())?;
    let objective = RbmsObjective::new(task, domain.model_class(), &planner, &mfmc);
    let rbms = Rbms {
        objective: &objective,
        strategy: settings.strategy.as_dyn(),
        config: settings.search.clone(),
    };
    let search = rbms.run(&ml.theta, progress)?;
    Ok(RbmsOutcome { ml, search })
}

/// Plan with `model` on the domain's grid and evaluate the greedy policy on
/// the true system.
pub fn plan_and_evaluate(
    domain: &dyn Domain,
    model: &dyn Dynamics,
    rollouts: usize,
    seed: u64,
) -> Result<Evaluation, PipelineError> {
    crate::config::check(rollouts >= 1, "rollouts", "must be >= 1")?;
    let planner = ValueIteration::new(domain.grid(), domain.task())?;
    let plan = planner.plan(domain.task(), model)?;
    Ok(evaluate(
        domain.system(),
        &plan.policy(domain.task(), model),
        rollouts,
        seed,
    ))
}

/// The large tabular model (ML over grid nodes) fitted to `data`, with the
/// domain's rule for unvisited pairs.
pub fn fit_tabular(domain: &dyn Domain, data: &Dataset) -> Result<TabularModel, PipelineError> {
    let planner = ValueIteration::new(domain.grid(), domain.task())?;
    Ok(TabularModel::fit(
        planner.grid(),
        domain.task(),
        data,
        domain.unvisited(),
    ))
}

/// Plan with a tabular model and evaluate its policy on the true system.
pub fn evaluate_tabular(
    domain: &dyn Domain,
    model: &TabularModel,
    rollouts: usize,
    seed: u64,
) -> Result<Evaluation, PipelineError> {
    crate::config::check(rollouts >= 1, "rollouts", "must be >= 1")?;
    let planner = ValueIteration::new(domain.grid(), domain.task())?;
    let plan = model.plan(&planner, domain.task());
    Ok(evaluate(
        domain.system(),
        &TabularPolicy { model, plan: &plan },
        rollouts,
        seed,
    ))
}

/// The true-model reference: plan with the true system's own dynamics.
pub fn true_model(domain: &dyn Domain) -> Result<&dyn Dynamics, PipelineError> {
    domain
        .true_dynamics()
        .ok_or_else(|| PipelineError::NoTrueModel(domain.name().into()))
}
