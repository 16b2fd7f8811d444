//! MFMC estimates of given policies from data, with the data's sparsity,
//! bootstrap intervals and paired comparisons.

use crate::dataset::Dataset;
use crate::domains::Domain;
use crate::mfmc::{bias_bound, sparsity, MfmcEstimate, MfmcEstimator};
use crate::monitor::{Monitor, SILENT};
use crate::stats::{recentred_interval, Interval};
use crate::task::Policy;

use super::settings::SEARCH_EXHAUSTION;
use super::{Learner, MethodError, MfmcSettings, Model};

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

/// The MFMC estimate of `policy`'s return from `data` (one estimate:
/// [`Learner::estimate`] for several over one dataset); `monitor` is asked
/// between bootstrap resamples whether to stop.
pub fn estimate(
    domain: &dyn Domain,
    data: &Dataset,
    policy: &dyn Policy,
    settings: &MfmcSettings,
    monitor: &dyn Monitor,
) -> Result<MfmcReport, MethodError> {
    Learner::new(domain, data).estimate(policy, settings, monitor)
}

/// Estimate `first` and `second` on the same start states (and, with
/// `bootstrap`, the same resamples), with their paired difference;
/// `monitor` is asked between resamples whether to stop.
pub fn compare(
    domain: &dyn Domain,
    data: &Dataset,
    first: &dyn Policy,
    second: &dyn Policy,
    settings: &MfmcSettings,
    monitor: &dyn Monitor,
) -> Result<Comparison, MethodError> {
    Learner::new(domain, data).compare(first, second, settings, monitor)
}

impl Comparison {
    /// The two policies' `reports` and their paired difference, with its
    /// interval from the bootstrap `replicates` when there are any.
    pub(super) fn of(
        mut reports: Vec<MfmcReport>,
        replicates: Option<Vec<Vec<f64>>>,
        confidence: f64,
    ) -> Self {
        let second = reports.remove(1);
        let first = reports.remove(0);
        let difference = first.estimate.mean_return - second.estimate.mean_return;
        let difference_interval = replicates.map(|r| {
            let gains: Vec<f64> = r[0].iter().zip(&r[1]).map(|(a, b)| a - b).collect();
            recentred_interval(difference, &gains, confidence)
        });
        Comparison {
            first,
            second,
            difference,
            difference_interval,
        }
    }
}

/// Each policy's report, and the bootstrap replicates when asked for.
#[allow(clippy::type_complexity)]
pub(super) fn estimate_all(
    learner: &Learner<'_>,
    policies: &[&dyn Policy],
    settings: &MfmcSettings,
    monitor: &dyn Monitor,
) -> Result<(Vec<MfmcReport>, Option<Vec<Vec<f64>>>), MethodError> {
    settings.validate()?;
    let (domain, data) = (learner.domain(), learner.data());
    let task = domain.task();
    let index = learner.mfmc_index(task, domain.distance())?;
    let mfmc = MfmcEstimator::new(task, data, &index, settings.config())?;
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
        .map(|(a, c)| bias_bound(c, a));
    let replicates = (settings.bootstrap > 0)
        .then(|| mfmc.bootstrap(policies, settings.bootstrap, settings.seed, monitor))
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
        on_exhausted: SEARCH_EXHAUSTION,
        seed,
        trace: true,
        ..MfmcSettings::default()
    };
    // No bootstrap: nothing to stop between.
    Ok(estimate(domain, data, &policy, &settings, SILENT)?.estimate)
}
