//! One experiment job: a method run on one training dataset and scored on
//! the true system. The experiment runner (at the edge) enumerates
//! conditions x methods x seeds, stores the outcomes and aggregates them;
//! what a job computes is defined here, once, for every figure.

use std::time::Instant;

use crate::dataset::Dataset;
use crate::domains::Domain;
use crate::method::{self, Learner, Method, MethodError, MethodSettings};
use crate::mfmc::MfmcEstimate;
use crate::monitor::{Monitor, StopOnly};
use crate::rollout::Evaluation;
use crate::task::Named;

/// What a job's outcome holds: the fitted parameters (parametric methods),
/// the true-system score, the MFMC estimate of the same policy from the
/// training data, and the search's cost.
#[derive(Clone, Debug, PartialEq)]
pub struct JobOutcome {
    /// The fitted parameters by name: a parametric model's, or a direct
    /// policy's (policy search), named by their class.
    pub theta: Option<Named>,
    /// The policy's true-system rollouts.
    pub evaluation: Evaluation,
    /// MFMC estimate of the policy from the job's training data (pessimistic
    /// on exhaustion); `None` if the data cannot support one.
    pub mfmc: Option<MfmcEstimate>,
    /// Objective evaluations (RBMS only).
    pub evaluations: Option<usize>,
    /// How RBMS chose its answer (RBMS only).
    pub selection: Option<method::Selection>,
    /// Transitions in the training data.
    pub transitions: usize,
    /// Wall time of the whole job.
    pub wall_seconds: f64,
}

/// Settings shared by every job of an experiment.
#[derive(Clone, Debug, PartialEq)]
pub struct JobSettings {
    /// True-system rollouts per policy.
    pub rollouts: usize,
    /// The methods' settings.
    pub methods: MethodSettings,
}

/// The training data of `(domain, episodes, seed)`: every method of one
/// condition and seed sees the same dataset.
pub fn training_data(
    domain: &dyn Domain,
    episodes: usize,
    seed: u64,
) -> Result<Dataset, MethodError> {
    Ok(method::simulator(domain, "collect training data from")?.collect(episodes, seed)?)
}

/// Run `method` on the learner's data (drawn with `seed`) and score it.
/// The fit, the evaluation rollouts and the MFMC start states all derive
/// from `seed`, on their own streams. The methods of one group share one
/// learner, so ML's fit and MFMC's index are computed once for all of them.
pub fn run_job(
    learner: &Learner<'_>,
    method: Method,
    seed: u64,
    settings: &JobSettings,
    monitor: &dyn Monitor,
) -> Result<JobOutcome, MethodError> {
    let started = Instant::now();
    let fitted = learner.fit(method, &settings.methods, seed, monitor)?;
    let (domain, data) = (learner.domain(), learner.data());
    let policy = fitted.model.plan(domain)?;
    let evaluation =
        method::evaluate(domain, &policy, settings.rollouts, seed, &StopOnly(monitor))?;
    let mfmc = if data.is_empty() {
        None
    } else {
        let mfmc = settings.methods.rbms.record_estimate(seed);
        Some(
            learner
                .estimate(&policy, &mfmc, &StopOnly(monitor))?
                .estimate,
        )
    };
    let (evaluations, selection) = match &fitted.report {
        method::FitReport::Rbms(r) => (Some(r.evaluations), r.selection.clone()),
        _ => (None, None),
    };
    Ok(JobOutcome {
        theta: fitted.model.named_theta(domain)?,
        evaluation,
        mfmc,
        evaluations,
        selection,
        transitions: data.len(),
        wall_seconds: started.elapsed().as_secs_f64(),
    })
}
