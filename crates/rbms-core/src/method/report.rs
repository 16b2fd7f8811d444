//! What a fit reports, by method: typed, serialisable (a model file's
//! `fit` section), and stable across runs once timings are dropped.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::lack_of_fit::LackOfFit;
use crate::mfmc::MfmcEstimate;
use crate::search::SearchKind;
use crate::tabular::Unvisited;
use crate::task::Named;

use super::Acceptance;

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
    /// The parameters the data do not determine, by name, at their
    /// fitted values: changing one there changes none of the data's
    /// predictions, so the fit never moved it (a box far wider than the
    /// data can tell, or a parameter of an action never logged). Left out
    /// when empty.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub undetermined: BTreeMap<String, f64>,
}

/// What to warn of when ML's fit leaves some parameters `undetermined`
/// (by name, at their fitted values), else `None`.
fn undetermined_warning(undetermined: &BTreeMap<String, f64>) -> Option<String> {
    if undetermined.is_empty() {
        return None;
    }
    let at: Vec<String> = undetermined
        .iter()
        .map(|(name, value)| format!("`{name}` (at {value:.4e})"))
        .collect();
    Some(format!(
        "ML's fit does not determine {}: changing it there changes none of the data's \
         predictions, so the fit never moved it; narrow its box (a log-scale box over many \
         decades is flat almost everywhere), or log data where it matters",
        at.join(", ")
    ))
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
    /// The parameters ML's fit leaves undetermined (see
    /// [`MlReport::undetermined`]); left out when empty.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub ml_undetermined: BTreeMap<String, f64>,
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
pub(crate) fn join_numbers(xs: &[f64]) -> String {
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
    /// `confident`: the resamples its test took (at most the `bootstrap`
    /// setting; fewer when the answer was clear sooner).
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
    /// `guarded`: the resamples its model-corrected test took.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corrected_resamples: Option<usize>,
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
    /// A warning the fit's numbers call for (ML's fit, alone or as RBMS's
    /// start, left parameters undetermined), else `None`.
    pub fn warning(&self) -> Option<String> {
        match self {
            FitReport::Ml(r) => undetermined_warning(&r.undetermined),
            FitReport::Rbms(r) => undetermined_warning(&r.ml_undetermined),
            FitReport::Tabular(_) | FitReport::TrueModel => None,
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    /// ML's report warns of exactly the parameters its fit left
    /// undetermined, by name and value, in name order; a determined fit,
    /// and a method that fits no parameters, warn of nothing. (RBMS's
    /// report, which carries its start's, is held end to end in
    /// `python/tests/test_fit.py`.)
    #[test]
    fn a_fit_warns_of_the_parameters_it_left_undetermined() {
        let ml = |undetermined: &[(&str, f64)]| MlReport {
            mse: 0.5,
            transitions: 10,
            residual_scales: vec![1.0],
            starts: 1,
            seed: 0,
            undetermined: undetermined
                .iter()
                .map(|&(name, value)| (name.to_string(), value))
                .collect(),
        };
        let warning = FitReport::Ml(ml(&[("gain", 1.7320508e-50)]))
            .warning()
            .unwrap();
        assert!(
            warning.starts_with("ML's fit does not determine `gain` (at 1.7321e-50):"),
            "{warning}"
        );
        assert_eq!(FitReport::Ml(ml(&[])).warning(), None);
        assert_eq!(FitReport::TrueModel.warning(), None);
        let two = FitReport::Ml(ml(&[("b", 2.0), ("a", 1.0)]))
            .warning()
            .unwrap();
        assert!(
            two.contains("`a` (at 1.0000e0), `b` (at 2.0000e0)"),
            "{two}"
        );
    }
}
