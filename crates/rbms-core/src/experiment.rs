//! One experiment job: a method run on one training dataset and scored on
//! the true system. The experiment runner (at the edge) enumerates
//! conditions x methods x seeds, stores the outcomes and aggregates them;
//! what a job computes is defined here, once, for every figure.

use std::time::Instant;

use crate::dataset::Dataset;
use crate::domains::Domain;
use crate::mfmc::{Exhaustion, MfmcConfig, MfmcEstimate, MfmcEstimator, MfmcIndex};
use crate::pipeline::{self, MlData, PipelineError, RbmsSettings};
use crate::planner::ValueIteration;
use crate::rollout::{collect, evaluate, Evaluation};
use crate::tabular::TabularPolicy;
use crate::task::{Bound, Policy};

/// The learners an experiment compares (the paper's lines).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    TrueModel,
    Ml,
    MlTrimmed,
    Rbms,
    MlTabular,
}

impl Method {
    pub const ALL: [Method; 5] = [
        Method::TrueModel,
        Method::Ml,
        Method::MlTrimmed,
        Method::Rbms,
        Method::MlTabular,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::TrueModel => "true-model",
            Method::Ml => "ml",
            Method::MlTrimmed => "ml-trimmed",
            Method::Rbms => "rbms",
            Method::MlTabular => "ml-tabular",
        }
    }

    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }
}

/// What a job's outcome holds: the fitted parameters (parametric methods),
/// the true-system score, the MFMC estimate of the same policy from the
/// training data, and the search's cost.
#[derive(Clone, Debug, PartialEq)]
pub struct JobOutcome {
    pub theta: Option<Vec<f64>>,
    pub evaluation: Evaluation,
    /// MFMC estimate of the policy from the job's training data (pessimistic
    /// on exhaustion); `None` if the data cannot support one.
    pub mfmc: Option<MfmcEstimate>,
    /// Objective evaluations (RBMS only).
    pub evaluations: Option<usize>,
    pub transitions: usize,
    pub wall_seconds: f64,
}

/// Settings shared by every job of an experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct JobSettings {
    pub episodes: usize,
    pub rollouts: usize,
    pub rbms: RbmsSettings,
}

/// The training data of `(domain, episodes, seed)`: every method of one
/// condition and seed sees the same dataset.
pub fn training_data(domain: &dyn Domain, episodes: usize, seed: u64) -> Dataset {
    collect(
        domain.system(),
        domain.training_starts(),
        domain.behaviour(),
        episodes,
        seed,
    )
}

/// Run `method` on `data` (drawn with `seed`) and score it. Evaluation
/// rollouts and the MFMC start states derive from `seed` too, on their own
/// streams.
pub fn run_job(
    domain: &dyn Domain,
    method: Method,
    data: &Dataset,
    seed: u64,
    settings: &JobSettings,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<JobOutcome, PipelineError> {
    let started = Instant::now();
    let task = domain.task();
    let planner = ValueIteration::new(domain.grid(), task)?;
    let mfmc_config = MfmcConfig {
        episodes: settings.rbms.mfmc.episodes,
        on_exhausted: Exhaustion::Pessimistic,
        seed,
        trace: false,
    };
    let index = if data.is_empty() {
        None
    } else {
        Some(MfmcIndex::new(data, task, domain.distance())?)
    };
    let estimator = match &index {
        Some(index) => Some(MfmcEstimator::new(task, data, index, mfmc_config)?),
        None => None,
    };
    let score = |policy: &dyn Policy| -> Result<(Evaluation, Option<MfmcEstimate>), PipelineError> {
        let e = evaluate(domain.system(), policy, settings.rollouts, seed);
        let m = match &estimator {
            Some(est) => Some(est.estimate(policy)?),
            None => None,
        };
        Ok((e, m))
    };
    let mut evaluations = None;
    let (theta, (evaluation, mfmc)) = match method {
        Method::TrueModel => {
            let m = pipeline::true_model(domain)?;
            let plan = planner.plan(task, m)?;
            (None, score(&plan.policy(task, m))?)
        }
        Method::Ml | Method::MlTrimmed | Method::Rbms => {
            let theta = match method {
                Method::Ml => pipeline::fit_ml(domain, data, MlData::All, &settings.rbms.ml)?.theta,
                Method::MlTrimmed => {
                    pipeline::fit_ml(domain, data, MlData::Trimmed, &settings.rbms.ml)?.theta
                }
                _ => {
                    let mut rbms = settings.rbms.clone();
                    rbms.mfmc.seed = seed;
                    rbms.search.seed = seed;
                    rbms.ml.seed = seed;
                    let out = pipeline::fit_rbms(domain, data, &rbms, progress)?;
                    evaluations = Some(out.search.evaluations);
                    out.search.best.theta
                }
            };
            let model = Bound {
                class: domain.model_class(),
                theta: &theta,
            };
            let plan = planner.plan(task, &model)?;
            let scored = score(&plan.policy(task, &model))?;
            (Some(theta), scored)
        }
        Method::MlTabular => {
            let model = pipeline::fit_tabular(domain, data)?;
            let plan = model.plan(&planner, task);
            (
                None,
                score(&TabularPolicy {
                    model: &model,
                    plan: &plan,
                })?,
            )
        }
    };
    Ok(JobOutcome {
        theta,
        evaluation,
        mfmc,
        evaluations,
        transitions: data.len(),
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}
