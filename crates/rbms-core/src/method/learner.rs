//! [`Learner`]: every method and estimate over one domain and dataset,
//! with the deterministic work they share kept with the key it was
//! computed for.

use std::borrow::Cow;
use std::time::Instant;

use crate::dataset::Dataset;
use crate::distance::DistanceSpec;
use crate::domains::Domain;
use crate::mfmc::{MfmcError, MfmcIndex};
use crate::monitor::Monitor;
use crate::search::RbmsResult;
use crate::task::{ModelClass, Policy, StateSpace, Task};

use super::estimate::estimate_all;
use super::{
    ml_fit, policy_class, rbms, tabular_fit, tabular_model, true_dynamics, Comparison, Fit,
    FitReport, Method, MethodError, MethodSettings, MfmcReport, MfmcSettings, MlReport, MlSettings,
    Model, RbmsSettings,
};

/// The methods over one domain and dataset ([`Learner::fit`]) and MFMC
/// estimates of policies from the data ([`Learner::estimate`],
/// [`Learner::compare`]), sharing the deterministic work: ML's fit,
/// MFMC's index of the data and RBMS's search.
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
pub struct Learner<'a> {
    domain: &'a dyn Domain,
    data: &'a Dataset,
    ml: Kept<(String, MlSettings, u64), (Vec<f64>, MlReport)>,
    index: Kept<IndexKey, MfmcIndex>,
    pub(super) search: Kept<SearchKey, RbmsResult>,
}

/// What MFMC's index of a dataset depends on besides the data: the
/// distance and the task's action values (one tree per action when
/// actions must match, the values as a coordinate when weighted).
type IndexKey = (DistanceSpec, Vec<f64>);

/// What a search's result depends on: the space searched (the model or
/// policy class's name), the settings with the acceptance rule set aside
/// ([`RbmsSettings::without_rule`]), the gain a step must make (the rule's
/// step margin, as bits), the first point and the seed.
type SearchKey = (String, RbmsSettings, u64, Vec<f64>, u64);

/// One computed value and the key it was computed for.
pub(super) struct Kept<K, V>(std::sync::OnceLock<(K, V)>);

impl<K: PartialEq, V: Clone> Kept<K, V> {
    fn new() -> Self {
        Self(std::sync::OnceLock::new())
    }

    /// The kept value if it was computed for `key`, else `compute()`'s
    /// (kept when nothing is yet; borrowed then too). Errors are never kept.
    pub(super) fn get_or_compute<E>(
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

impl<'a> Learner<'a> {
    /// Methods on `domain` over `data`, with nothing computed yet.
    pub fn new(domain: &'a dyn Domain, data: &'a Dataset) -> Self {
        Self {
            domain,
            data,
            ml: Kept::new(),
            index: Kept::new(),
            search: Kept::new(),
        }
    }

    /// The domain.
    pub fn domain(&self) -> &'a dyn Domain {
        self.domain
    }

    /// The dataset.
    pub fn data(&self) -> &'a Dataset {
        self.data
    }

    /// Run `method` (see [`super::fit`]), reusing the kept ML fit, index
    /// and search where they were computed for the same settings.
    pub fn fit(
        &self,
        method: Method,
        settings: &MethodSettings,
        seed: u64,
        monitor: &dyn Monitor,
    ) -> Result<Fit, MethodError> {
        settings.validate()?;
        let started = Instant::now();
        let (domain, data) = (self.domain, self.data);
        let class = domain.model_class();
        let space = domain.task().state_space();
        let (model, report) = match method {
            Method::TrueModel => {
                true_dynamics(domain)?;
                (Model::TrueModel, FitReport::TrueModel)
            }
            Method::Ml => {
                let (theta, report) = self.ml_fit(space, class, &settings.ml, seed, monitor)?;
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
                let (theta, report) = ml_fit(space, class, &kept, &settings.ml, seed, monitor)?;
                (Model::Parametric(theta), FitReport::Ml(report))
            }
            Method::Rbms | Method::RbmsSafe | Method::RbmsPs => {
                let request = rbms::RbmsRequest {
                    learner: self,
                    settings: &settings.rbms,
                    accept: method.info().accept.unwrap_or(settings.rbms.accept),
                    policies: match method {
                        Method::RbmsPs => Some(policy_class(domain)?),
                        _ => None,
                    },
                    seed,
                };
                let (start, ml_report) = self.ml_fit(space, class, &settings.ml, seed, monitor)?;
                let (model, report) = rbms::run(&request, start, ml_report, monitor)?;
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

    /// The MFMC estimate of `policy`'s return from the data, over the kept
    /// index; `monitor` is asked between bootstrap resamples whether to
    /// stop.
    pub fn estimate(
        &self,
        policy: &dyn Policy,
        settings: &MfmcSettings,
        monitor: &dyn Monitor,
    ) -> Result<MfmcReport, MethodError> {
        let (mut reports, _) = estimate_all(self, &[policy], settings, monitor)?;
        Ok(reports.remove(0))
    }

    /// `first` and `second` estimated on the same start states (and, with
    /// `bootstrap`, the same resamples), with their paired difference;
    /// `monitor` as for [`Learner::estimate`].
    pub fn compare(
        &self,
        first: &dyn Policy,
        second: &dyn Policy,
        settings: &MfmcSettings,
        monitor: &dyn Monitor,
    ) -> Result<Comparison, MethodError> {
        let (reports, replicates) = estimate_all(self, &[first, second], settings, monitor)?;
        Ok(Comparison::of(reports, replicates, settings.confidence))
    }

    /// ML's fit of `class` to the whole dataset: the kept one when it was
    /// computed for the same class, settings and seed (a fit `monitor`
    /// stopped is not kept).
    pub(super) fn ml_fit(
        &self,
        space: &StateSpace,
        class: &dyn ModelClass,
        settings: &MlSettings,
        seed: u64,
        monitor: &dyn Monitor,
    ) -> Result<(Vec<f64>, MlReport), MethodError> {
        let key = (class.name().to_string(), settings.clone(), seed);
        self.ml
            .get_or_compute(key, || {
                ml_fit(space, class, self.data, settings, seed, monitor)
            })
            .map(Cow::into_owned)
    }

    /// MFMC's index of the dataset for `task` under `distance`: the kept
    /// one when it was built for the same distance and action values.
    pub(super) fn mfmc_index(
        &self,
        task: &dyn Task,
        distance: DistanceSpec,
    ) -> Result<Cow<'_, MfmcIndex>, MfmcError> {
        let key = (distance.clone(), task.actions().values().to_vec());
        self.index
            .get_or_compute(key, || MfmcIndex::new(self.data, task, distance))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
    use crate::method::{estimate, fit, Acceptance};
    use crate::monitor::SILENT;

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
        let data = d.simulator().unwrap().collect(20, 1).unwrap();
        let shared = Learner::new(&d, &data);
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
            let through = shared.fit(method, &settings, 2, &|_| {}).unwrap();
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
                shared.estimate(&policy, &mfmc, SILENT).unwrap(),
                estimate(&d, &data, &policy, &mfmc, SILENT).unwrap(),
                "{method:?}"
            );
        }
    }
}
