//! Acceptance rules: how RBMS chooses between its search's best point and
//! ML's fit, and what else a rule steers (whether the bias bound is
//! estimated, the gain a search step must make).
//!
//! A rule is one [`AcceptanceRule`] in its own file here, registered by
//! one [`Acceptance`] variant and its arm in [`Acceptance::rule`]. Its
//! name (on the command line, in settings and in reports) is the rule's
//! own, so nothing else needs to change. Rules compose: `guarded` runs
//! `confident`'s test between its own two.

mod always;
mod confident;
mod guarded;
mod margin;

use serde::{Deserialize, Serialize};

use crate::lack_of_fit::LackOfFit;
use crate::mfmc::{Correction, MfmcEstimator};
use crate::search::Evaluated;
use crate::stats::quantile;
use crate::task::Policy;

use super::{MethodError, RbmsSettings, Selection};

/// The acceptance rule's name: which [`AcceptanceRule`] a fit applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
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
    /// infinite and a gain seen early in the horizon may not last).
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
    /// not trusted. The default ([`Acceptance::DEFAULT`]): what a user
    /// with a real system should get.
    Guarded,
}

impl Default for Acceptance {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A rule name that is no rule's.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown acceptance rule `{0}` (known: {known})", known = Acceptance::ALL.map(Acceptance::name).join(", "))]
pub struct UnknownAcceptance(pub String);

impl Acceptance {
    /// The rule RBMS applies unless told otherwise, and `rbms-safe`'s.
    pub const DEFAULT: Acceptance = Acceptance::Guarded;

    /// Every rule.
    pub const ALL: [Acceptance; 4] = [
        Acceptance::Always,
        Acceptance::Margin,
        Acceptance::Confident,
        Acceptance::Guarded,
    ];

    /// The rule itself.
    pub(crate) fn rule(self) -> &'static dyn AcceptanceRule {
        match self {
            Acceptance::Always => &always::Always,
            Acceptance::Margin => &margin::Margin,
            Acceptance::Confident => &confident::Confident,
            Acceptance::Guarded => &guarded::Guarded,
        }
    }

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        self.rule().name()
    }

    /// A one-line description.
    pub fn summary(self) -> &'static str {
        self.rule().summary()
    }

    /// The rule named `name`.
    pub fn parse(name: &str) -> Result<Self, UnknownAcceptance> {
        Self::ALL
            .into_iter()
            .find(|a| a.name() == name)
            .ok_or_else(|| UnknownAcceptance(name.into()))
    }
}

impl std::fmt::Display for Acceptance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Serialize for Acceptance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Acceptance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Acceptance::parse(&name).map_err(serde::de::Error::custom)
    }
}

/// One side of the final comparison: a point's search (or finalists')
/// evaluation and its planned policy.
pub(crate) struct Contender<'a> {
    pub evaluated: &'a Evaluated,
    pub policy: &'a dyn Policy,
}

/// What a rule decides from: the two contenders, the estimators, ML's
/// lack of fit, the bias bound and the settings.
pub(crate) struct Evidence<'a> {
    /// The search's best point (distinct from ML's fit).
    pub candidate: Contender<'a>,
    /// ML's fit.
    pub baseline: Contender<'a>,
    /// Plain MFMC: the search's estimator.
    pub mfmc: &'a MfmcEstimator<'a>,
    /// The model correction; absent when ML's model diverged on a logged
    /// state.
    pub correction: Option<&'a Correction<'a>>,
    /// The lack-of-fit test; absent when the data cannot tell.
    pub lack_of_fit: Option<&'a LackOfFit>,
    /// The bias bound `2 C alpha_pT` a gain must exceed (0 without a
    /// Lipschitz constant).
    pub margin: f64,
    /// Resamples and confidence of the bootstrap tests.
    pub settings: &'a RbmsSettings,
    /// Seed of the resamples' start states.
    pub mfmc_seed: u64,
}

/// How RBMS decides whether its search's best point replaces ML's fit.
pub(crate) trait AcceptanceRule: Sync {
    /// The name on the command line, in settings and in reports.
    fn name(&self) -> &'static str;

    /// A one-line description.
    fn summary(&self) -> &'static str;

    /// Whether the rule cannot run without a Lipschitz constant.
    fn needs_lipschitz(&self) -> bool {
        false
    }

    /// Whether the bias bound `2 C alpha_pT` is estimated for the rule
    /// when a Lipschitz constant is given.
    fn uses_bias_bound(&self) -> bool {
        true
    }

    /// The gain a search step must make, given the bias bound `margin`.
    /// Rules that search alike (0, the default) share one search.
    fn step_margin(&self, _margin: f64) -> f64 {
        0.0
    }

    /// Decide on `evidence`, recording the numbers consulted, whether the
    /// candidate is `accepted` (it starts accepted) and one line saying
    /// why in `selection`.
    fn decide(&self, evidence: &Evidence<'_>, selection: &mut Selection)
        -> Result<(), MethodError>;
}

/// What a rejection's reason ends with.
const KEEPING: &str = "keeping ML's fit";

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

#[cfg(test)]
mod tests {
    use super::*;

    /// A rule's name is its only spelling: settings, files and the command
    /// line read back the rule they wrote, and an unknown name lists the
    /// known ones.
    #[test]
    fn every_rule_reads_back_by_its_name() {
        for a in Acceptance::ALL {
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
            assert_eq!(serde_json::from_str::<Acceptance>(&json).unwrap(), a);
            assert_eq!(Acceptance::parse(a.name()), Ok(a));
        }
        let err = serde_json::from_str::<Acceptance>("\"sometimes\"").unwrap_err();
        assert!(
            err.to_string().contains(
                "unknown acceptance rule `sometimes` (known: always, margin, confident, guarded)"
            ),
            "{err}"
        );
    }
}
