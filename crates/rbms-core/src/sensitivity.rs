//! The sensitivity diagnostic: does the choice of parameters matter for the
//! task, and can MFMC tell the choices apart on these data?
//!
//! [`sensitivity`] draws parameter vectors uniformly over a class's box
//! (the model class, planned into policies, or the policy class), adds ML's
//! fit as the baseline, and scores every policy twice where it can: by MFMC
//! on the data (all a user with a rig has) and on the true system (where
//! the domain has a simulator). [`SensitivityReport::column`] turns one
//! score column into the numbers a user reads:
//!
//! - when a poor draw does nearly as well as the best, no fit can do much
//!   better or worse than another, so the experiment cannot show learning bias
//!   (as on the paper's cart-pole);
//! - a weak rank correlation between MFMC and the true returns means that
//!   MFMC is a poor judge of this class on these data, so RBMS's choice
//!   should not be trusted over ML's;
//! - with data, every draw is also scored by model-corrected MFMC (ML's
//!   model carrying each match to the episode's own state), and the report
//!   holds the lack-of-fit test of ML's fit: where the two MFMC columns
//!   disagree, plain MFMC's stitched episodes cannot be trusted (what the
//!   guarded acceptance rule checks), and even without a simulator.
//!
//! Draw `i` comes from its own stream `(seed, i)`, and every policy meets
//! the same MFMC start states and the same true-system rollouts (common
//! random numbers), so the result is the same for any thread count.

use std::sync::atomic::{AtomicUsize, Ordering};

use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::dataset::Dataset;
use crate::domains::{Domain, Simulator};
use crate::lack_of_fit::{lack_of_fit, LackOfFit, OneStepResiduals};
use crate::method::{self, simulator, Method, MethodError, MethodSettings, Model, NamedSettings};
use crate::mfmc::{Correction, Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
use crate::monitor::{Interrupted, Monitor};
use crate::rng::{rng_for, Stream};
use crate::stats::{mean_and_standard_error, quantile};
use crate::task::{Bound, ParamSpec};

/// Draws of the diagnostic when a caller does not say.
pub const DEFAULT_DRAWS: usize = 100;

/// What the diagnostic draws and how it scores each draw.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensitivitySettings {
    /// Parameter vectors drawn over the box.
    pub draws: usize,
    /// Draw from the domain's policy class instead of its model class.
    pub policies: bool,
    /// True-system rollouts per policy (0: do not use the simulator).
    pub rollouts: usize,
    /// MFMC artificial episodes `p` per estimate.
    pub episodes_p: usize,
    /// What MFMC does when the data run out (pessimistic, as in RBMS).
    pub on_exhausted: Exhaustion,
    /// ML's fit (the baseline) and, through `ml.starts`, its settings.
    pub method: MethodSettings,
}

impl Default for SensitivitySettings {
    fn default() -> Self {
        let rbms = MethodSettings::default().rbms;
        Self {
            draws: DEFAULT_DRAWS,
            policies: false,
            rollouts: method::DEFAULT_ROLLOUTS,
            episodes_p: rbms.episodes_p,
            on_exhausted: rbms.on_exhausted,
            method: MethodSettings::default(),
        }
    }
}

impl NamedSettings for SensitivitySettings {
    fn checked(self) -> Result<Self, ConfigError> {
        self.validate().map(|()| self)
    }
}

impl SensitivitySettings {
    /// Check the ranges, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.draws >= 1, "draws", "must be >= 1")?;
        check(self.episodes_p >= 1, "episodes_p", "must be >= 1")?;
        self.method.validate()
    }
}

/// A score and its standard error (over MFMC's artificial episodes, or
/// over the true-system rollouts).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// The mean return.
    pub mean: f64,
    /// Its standard error.
    pub standard_error: f64,
}

/// One scored policy.
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    /// The model (planned) or policy (bound) at the drawn parameters.
    pub model: Model,
    /// The MFMC estimate from the data (`None` without data, or when the
    /// draw failed).
    pub mfmc: Option<Score>,
    /// The model-corrected MFMC estimate, ML's model correcting (`None`
    /// without data, when the draw failed, or when ML's model diverges on a
    /// logged state).
    pub corrected: Option<Score>,
    /// The true-system return (`None` without a simulator or rollouts, or
    /// when the draw failed).
    pub true_return: Option<Score>,
    /// Why the draw could not be scored (planning or MFMC failed).
    pub error: Option<String>,
}

/// The diagnostic's result: every draw, and ML's fit when data were given.
#[derive(Clone, Debug, PartialEq)]
pub struct SensitivityReport {
    /// The class the draws come from (the model or the policy class).
    pub class: String,
    /// Its parameters, with their boxes.
    pub params: Vec<ParamSpec>,
    /// The draws, in draw order.
    pub draws: Vec<Draw>,
    /// ML's fit, planned (with data only).
    pub ml: Option<Draw>,
    /// The lack-of-fit test of ML's fit (with data, where they can tell).
    pub lack_of_fit: Option<LackOfFit>,
    /// The returns an episode can have (`horizon` times the reward bounds,
    /// widened to 0 for an episode that ends at once).
    pub return_range: (f64, f64),
}

/// Which score a [`Column`] reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Judge {
    /// MFMC on the data.
    Mfmc,
    /// Model-corrected MFMC on the data.
    CorrectedMfmc,
    /// The true system.
    TrueSystem,
}

impl Draw {
    /// The score `judge` gave this draw.
    pub fn score(&self, judge: Judge) -> Option<Score> {
        match judge {
            Judge::Mfmc => self.mfmc,
            Judge::CorrectedMfmc => self.corrected,
            Judge::TrueSystem => self.true_return,
        }
    }
}

/// The distribution of one score over the draws.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Column {
    /// Which score.
    pub judge: Judge,
    /// Draws scored.
    pub scored: usize,
    /// Mean over the draws.
    pub mean: f64,
    /// Minimum, 10 %, 25 %, 50 %, 75 %, 90 % quantiles and maximum.
    pub quantiles: [f64; 7],
    /// What a poor draw (the 10 % quantile) achieves as a share of the best
    /// of the draws and ML's fit, both measured from the lowest possible
    /// return: `(q10 - lo) / (best - lo)` (1 when even the best is at
    /// `lo`). Near 1,
    /// even a badly chosen parameter vector does about as well as the best,
    /// so the choice hardly matters; near 0, it matters a great deal.
    pub poor_share: f64,
    /// ML's score, when ML was fitted and scored.
    pub ml: Option<f64>,
    /// Draws scoring strictly above ML.
    pub above_ml: Option<usize>,
    /// With a threshold: the fraction of draws scoring at least that.
    pub at_least: Option<(f64, f64)>,
}

/// The probabilities of [`Column::quantiles`].
pub const QUANTILES: [f64; 7] = [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0];

impl SensitivityReport {
    /// One score's distribution (`None` if no draw has it), with the
    /// fraction of draws at or above `threshold` when given.
    pub fn column(&self, judge: Judge, threshold: Option<f64>) -> Option<Column> {
        let scores: Vec<f64> = self
            .draws
            .iter()
            .filter_map(|d| d.score(judge).map(|s| s.mean))
            .collect();
        if scores.is_empty() {
            return None;
        }
        let n = scores.len();
        let quantiles = QUANTILES.map(|q| quantile(&scores, q));
        let lo = self.return_range.0;
        let ml = self
            .ml
            .as_ref()
            .and_then(|d| d.score(judge))
            .map(|s| s.mean);
        Some(Column {
            judge,
            scored: n,
            mean: mean_and_standard_error(&scores).0,
            quantiles,
            // The best includes ML's fit, a point of the box too: draws
            // that all fail where ML succeeds show that the choice matters.
            poor_share: match ml.map_or(quantiles[6], |m| m.max(quantiles[6])) {
                best if best > lo => (quantiles[1] - lo) / (best - lo),
                _ => 1.0,
            },
            ml,
            above_ml: ml.map(|m| scores.iter().filter(|&&s| s > m).count()),
            at_least: threshold.map(|t| {
                (
                    t,
                    scores.iter().filter(|&&s| s >= t).count() as f64 / n as f64,
                )
            }),
        })
    }

    /// Spearman's rank correlation between the MFMC and the true scores
    /// over the draws that have both (`None` for fewer than 3, or when
    /// either column is constant): near 1, MFMC ranks these parameters as
    /// the true system does.
    pub fn rank_correlation(&self) -> Option<f64> {
        let (a, b): (Vec<f64>, Vec<f64>) = self
            .draws
            .iter()
            .filter_map(|d| Some((d.mfmc?.mean, d.true_return?.mean)))
            .unzip();
        spearman(&a, &b)
    }
}

/// Mid-ranks (ties share the mean of their ranks).
fn ranks(xs: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..xs.len()).collect();
    order.sort_by(|&i, &j| xs[i].total_cmp(&xs[j]));
    let mut r = vec![0.0; xs.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && xs[order[j + 1]] == xs[order[i]] {
            j += 1;
        }
        let mid = (i + j) as f64 / 2.0;
        for &k in &order[i..=j] {
            r[k] = mid;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rho: Pearson's correlation of the mid-ranks.
fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() < 3 {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let mean = (a.len() - 1) as f64 / 2.0;
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        ab += (x - mean) * (y - mean);
        aa += (x - mean) * (x - mean);
        bb += (y - mean) * (y - mean);
    }
    (aa > 0.0 && bb > 0.0).then(|| ab / (aa * bb).sqrt())
}

/// Run the diagnostic on `domain`, with `data` (for MFMC and ML's fit)
/// or without (true system only). `seed` drives the draws, ML's fit, the
/// MFMC start states and the rollouts; `monitor` hears each scored draw
/// (the running count, ML's first) and can stop the run.
pub fn sensitivity(
    domain: &dyn Domain,
    data: Option<&Dataset>,
    settings: &SensitivitySettings,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<SensitivityReport, MethodError> {
    settings.validate()?;
    let task = domain.task();
    let (class, params) = drawn_class(domain, settings.policies)?;
    let simulator = match settings.rollouts {
        0 => None,
        _ => Some(simulator(domain, "score the draws on")?),
    };
    if data.is_none() && simulator.is_none() {
        return Err(ConfigError::new(
            "rollouts",
            "must be >= 1 without data: nothing else can score the draws",
        )
        .into());
    }
    let index = data
        .map(|d| MfmcIndex::new(d, task, domain.distance()))
        .transpose()?;
    let mfmc_config = MfmcConfig {
        episodes: settings.episodes_p,
        on_exhausted: settings.on_exhausted,
        seed,
        trace: false,
    };
    let mfmc = match (data, &index) {
        (Some(d), Some(i)) => Some(MfmcEstimator::new(task, d, i, mfmc_config)?),
        _ => None,
    };
    // ML's fit is the baseline, and its model corrects MFMC's matches.
    let ml_fit = data
        .map(|d| method::fit(domain, Method::Ml, d, &settings.method, seed, monitor))
        .transpose()?;
    let ml_theta = ml_fit
        .as_ref()
        .and_then(|f| f.model.theta().map(<[f64]>::to_vec));
    let ml_model = ml_theta.as_deref().map(|theta| Bound {
        class: domain.model_class(),
        theta,
    });
    let residuals = match (data, &ml_model) {
        (Some(d), Some(m)) => {
            Some(OneStepResiduals::new(m, d, task.state_space())).filter(|r| r.all_finite())
        }
        _ => None,
    };
    let lack = match (data, &index, &residuals) {
        (Some(d), Some(i), Some(r)) => {
            let config = settings.method.rbms.lack_of_fit_config(seed);
            lack_of_fit(r, d, task, i, &config)
        }
        _ => None,
    };
    let scorer = Scorer {
        domain,
        mfmc: mfmc.as_ref(),
        correction: match (&ml_model, &residuals) {
            (Some(model), Some(residuals)) => Some(Correction { model, residuals }),
            _ => None,
        },
        simulator: simulator.as_ref(),
        rollouts: settings.rollouts,
        seed,
        monitor,
        scored: AtomicUsize::new(0),
    };
    let ml = ml_fit.map(|fit| scorer.score(fit.model)).transpose()?;
    let draws = scorer.draws(&params, settings)?;
    let (r_lo, r_hi) = task.reward_bounds();
    let horizon = task.horizon() as f64;
    Ok(SensitivityReport {
        class,
        params,
        draws,
        ml,
        lack_of_fit: lack,
        // An episode may end at once (return 0) or run the whole horizon.
        return_range: ((horizon * r_lo).min(0.0), (horizon * r_hi).max(0.0)),
    })
}

/// The name and parameters of the class the draws come from: the
/// domain's policy class (`policies`) or its model class.
fn drawn_class(
    domain: &dyn Domain,
    policies: bool,
) -> Result<(String, Vec<ParamSpec>), MethodError> {
    if policies {
        let policies = domain
            .policy_class()
            .ok_or_else(|| MethodError::NoPolicyClass(domain.name().into()))?;
        Ok((policies.name().to_string(), policies.params().to_vec()))
    } else {
        let models = domain.model_class();
        Ok((models.name().to_string(), models.params().to_vec()))
    }
}

/// What scores a draw: MFMC and model-corrected MFMC on the data (when
/// given), the true system (when rolled out).
struct Scorer<'a> {
    domain: &'a dyn Domain,
    mfmc: Option<&'a MfmcEstimator<'a>>,
    correction: Option<Correction<'a>>,
    simulator: Option<&'a Simulator<'a>>,
    rollouts: usize,
    seed: u64,
    monitor: &'a dyn Monitor,
    /// Draws scored so far: monitors hear a running total.
    scored: AtomicUsize,
}

impl Scorer<'_> {
    /// `settings.draws` draws over the box of `params`, scored. A system
    /// that must not be stepped concurrently scores them in draw order
    /// (each still plans in parallel), so it is stepped in the order of a
    /// single thread.
    fn draws(
        &self,
        params: &[ParamSpec],
        settings: &SensitivitySettings,
    ) -> Result<Vec<Draw>, Interrupted> {
        let draw = |i: usize| {
            let mut rng = rng_for(self.seed, Stream::Sensitivity, i as u64);
            let theta: Vec<f64> = params
                .iter()
                .map(|p| p.from_unit(rng.random::<f64>()))
                .collect();
            self.score(if settings.policies {
                Model::Policy(theta)
            } else {
                Model::Parametric(theta)
            })
        };
        match self.simulator {
            Some(s) if !s.system.concurrent() => (0..settings.draws).map(draw).collect(),
            _ => (0..settings.draws).into_par_iter().map(draw).collect(),
        }
    }

    /// `model` planned (or bound) and scored by every judge; a failure is
    /// the draw's error, not the diagnostic's.
    fn score(&self, model: Model) -> Result<Draw, Interrupted> {
        if self.monitor.should_stop() {
            return Err(Interrupted);
        }
        let scored = self.scores(&model);
        self.monitor
            .advance(self.scored.fetch_add(1, Ordering::Relaxed) + 1);
        Ok(match scored {
            Ok([mfmc, corrected, true_return]) => Draw {
                model,
                mfmc,
                corrected,
                true_return,
                error: None,
            },
            Err(e) => Draw {
                model,
                mfmc: None,
                corrected: None,
                true_return: None,
                error: Some(e.to_string()),
            },
        })
    }

    /// The (MFMC, corrected MFMC, true) scores of `model`'s policy.
    fn scores(&self, model: &Model) -> Result<[Option<Score>; 3], MethodError> {
        let as_score = |e: crate::mfmc::MfmcEstimate| Score {
            mean: e.mean_return,
            standard_error: e.standard_error,
        };
        let policy = model.plan(self.domain)?;
        let by_mfmc = self
            .mfmc
            .map(|m| m.estimate(&policy))
            .transpose()?
            .map(as_score);
        // A corrected estimate that fails (its model diverges from an
        // episode's state) leaves the column empty for this draw only.
        let by_corrected = match (self.mfmc, &self.correction) {
            (Some(m), Some(c)) => m.estimate_corrected(&policy, c).ok().map(as_score),
            _ => None,
        };
        let by_truth = self
            .simulator
            .map(|s| s.evaluate(&policy, self.rollouts, self.seed))
            .transpose()?
            .map(|e| Score {
                mean: e.mean_return,
                standard_error: e.standard_error,
            });
        Ok([by_mfmc, by_corrected, by_truth])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A poor draw's share is of the best of the draws and ML's fit: draws
    /// that all fail where ML succeeds mean the parameters matter (share
    /// 0), not that they hardly do; with ML failing too it is 1.
    #[test]
    fn a_poor_draws_share_counts_mls_fit_among_the_best() {
        let scored = |mean: f64| Draw {
            model: Model::Parametric(vec![0.0]),
            mfmc: None,
            corrected: None,
            true_return: Some(Score {
                mean,
                standard_error: 0.0,
            }),
            error: None,
        };
        let report = |ml: f64| SensitivityReport {
            class: "c".into(),
            params: vec![ParamSpec::new("p", 0.0, 1.0, false)],
            draws: vec![scored(-500.0); 4],
            ml: Some(scored(ml)),
            lack_of_fit: None,
            return_range: (-500.0, 0.0),
        };
        let share = |ml| {
            report(ml)
                .column(Judge::TrueSystem, None)
                .unwrap()
                .poor_share
        };
        assert_eq!(share(-160.0), 0.0);
        assert_eq!(share(-500.0), 1.0);
    }

    #[test]
    fn mid_ranks_share_ties() {
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![2.5, 0.0, 2.5, 1.0]);
    }

    #[test]
    fn spearman_is_one_for_any_increasing_map_and_minus_one_reversed() {
        let a = [0.1, 0.5, 0.2, 0.9, 0.3];
        let b: Vec<f64> = a.iter().map(|x: &f64| x.exp() * 10.0).collect();
        let c: Vec<f64> = a.iter().map(|x| -x * x).collect();
        assert!((spearman(&a, &b).unwrap() - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &c).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&a, &[1.0; 5]), None, "constant column");
        assert_eq!(spearman(&a[..2], &b[..2]), None, "too few");
    }

    #[test]
    fn spearman_matches_the_textbook_formula_without_ties() {
        // 1 - 6 sum d^2 / (n (n^2 - 1)) for distinct values.
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = [2.0, 1.0, 4.0, 3.0, 6.0, 5.0];
        let d2 = 6.0 * 1.0;
        let expected = 1.0 - 6.0 * d2 / (6.0 * 35.0);
        assert!((spearman(&a, &b).unwrap() - expected).abs() < 1e-12);
    }
}
