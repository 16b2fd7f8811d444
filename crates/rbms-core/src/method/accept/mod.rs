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

use crate::monitor::Monitor;
use serde::{Deserialize, Serialize};

use crate::lack_of_fit::LackOfFit;
use crate::mfmc::{Correction, MfmcError, MfmcEstimator};
use crate::search::Evaluated;
use crate::stats::{binomial_tails, quantile};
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
    /// Asked by the bootstrap tests, between resamples, whether to stop.
    pub monitor: &'a dyn Monitor,
}

impl<'a> Evidence<'a> {
    /// The two policies a paired test compares, candidate first.
    pub fn policies(&self) -> [&'a dyn Policy; 2] {
        [self.candidate.policy, self.baseline.policy]
    }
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

/// The Monte Carlo error a gain test may add by stopping before its last
/// resample: at an earlier look it stops only when the count of gains at
/// or below the margin would be this unlikely were the answer of
/// infinitely many resamples the other one.
const EARLY_STOP_ERROR: f64 = 0.01;

/// A paired bootstrap test of the gain `J(candidate) - J(ML)` over
/// `margin`: the replicates' mean, their one-sided lower bound at
/// `confidence`, and how many resamples it took.
pub(crate) struct GainTest {
    pub mean: f64,
    pub lower: f64,
    pub resamples: usize,
}

impl GainTest {
    /// Run the test on up to `resamples` resamples, `replicate(range)`
    /// giving the two policies' replicates (candidate first) on a range of
    /// them. The resamples are drawn in rounds (a quarter, a half, then
    /// all), and the test stops after a round when its answer is already
    /// clear: when so few of the gains so far are at or below `margin`
    /// that a bootstrap whose `1 - confidence` quantile is at or below it
    /// would give so few with probability at most [`EARLY_STOP_ERROR`]
    /// (binomially), or so many that one whose quantile is above it would.
    /// A test that does not stop early is the fixed-size test exactly,
    /// since resample `b` is the same whatever the rounds.
    pub(crate) fn run(
        resamples: usize,
        confidence: f64,
        margin: f64,
        mut replicate: impl FnMut(std::ops::Range<usize>) -> Result<Vec<Vec<f64>>, MfmcError>,
    ) -> Result<Self, MfmcError> {
        let tail = 1.0 - confidence;
        let mut gains: Vec<f64> = Vec::with_capacity(resamples);
        let mut draw_to = |gains: &mut Vec<f64>, end: usize| -> Result<Self, MfmcError> {
            let replicates = replicate(gains.len()..end)?;
            gains.extend(replicates[0].iter().zip(&replicates[1]).map(|(c, m)| c - m));
            Ok(Self {
                mean: gains.iter().sum::<f64>() / gains.len() as f64,
                lower: quantile(gains, tail),
                resamples: gains.len(),
            })
        };
        for look in [resamples.div_ceil(4), resamples.div_ceil(2)] {
            if look <= gains.len() || look >= resamples {
                continue;
            }
            let test = draw_to(&mut gains, look)?;
            let at_or_below = gains.iter().filter(|&&g| g <= margin).count();
            // How likely so few (so many) at or below, were the answer the other.
            let (few, many) = binomial_tails(at_or_below, look, tail);
            let other_answer = if test.lower > margin { few } else { many };
            if other_answer <= EARLY_STOP_ERROR {
                return Ok(test);
            }
        }
        draw_to(&mut gains, resamples)
    }

    /// How the bound was reached, for a reason: nothing when every
    /// resample was drawn.
    pub(crate) fn rounds(&self, resamples: usize) -> String {
        if self.resamples < resamples {
            format!(", clear after {} of {resamples} resamples", self.resamples)
        } else {
            String::new()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::rng::{rng_for, Stream};
    use rand_distr::{Distribution, Normal};

    /// Replicates whose gains (candidate minus baseline) are `gain(b)` for
    /// resample `b`, a range at a time, counting the resamples drawn.
    fn replicates_of<'a>(
        gain: impl Fn(usize) -> f64 + 'a,
        drawn: &'a mut usize,
    ) -> impl FnMut(std::ops::Range<usize>) -> Result<Vec<Vec<f64>>, MfmcError> + 'a {
        move |r| {
            *drawn += r.len();
            Ok(vec![r.clone().map(&gain).collect(), vec![0.0; r.len()]])
        }
    }

    /// The fixed-size test's answer: every resample's gain.
    fn full_test(gain: impl Fn(usize) -> f64, resamples: usize, confidence: f64) -> (f64, f64) {
        let gains: Vec<f64> = (0..resamples).map(gain).collect();
        let mean = gains.iter().sum::<f64>() / resamples as f64;
        (mean, quantile(&gains, 1.0 - confidence))
    }

    /// A test whose answer stays open to its last round is the fixed-size
    /// test exactly; a gain far above the margin stops at half the
    /// resamples (at a quarter, none at or below would still happen with
    /// probability 0.95^50 = 0.08 at the boundary), one far below at a
    /// quarter, each drawing only what it used.
    #[test]
    fn a_gain_test_stops_early_only_when_its_answer_is_clear() {
        let (resamples, confidence) = (200, 0.95);
        // One gain in 20 below the margin: the 5 % quantile at it, open
        // to the end.
        let run = |gain: fn(usize) -> f64| {
            let mut drawn = 0;
            let test = GainTest::run(resamples, confidence, 0.0, replicates_of(gain, &mut drawn));
            (test.unwrap(), drawn)
        };
        let borderline: fn(usize) -> f64 = |b| if b.is_multiple_of(20) { -1.0 } else { 1.0 };
        let (test, drawn) = run(borderline);
        let (mean, lower) = full_test(borderline, resamples, confidence);
        assert_eq!(
            (test.mean, test.lower, test.resamples, drawn),
            (mean, lower, 200, 200)
        );
        assert_eq!(test.rounds(resamples), "");

        let (test, drawn) = run(|b| 100.0 + (b % 7) as f64);
        assert_eq!((test.resamples, drawn), (100, 100));
        assert!(test.lower > 0.0);
        assert_eq!(test.rounds(resamples), ", clear after 100 of 200 resamples");
        let (test, drawn) = run(|b| -100.0 - (b % 7) as f64);
        assert_eq!((test.resamples, drawn), (50, 50));
        assert!(test.lower <= 0.0);
    }

    /// Stopping early almost never changes the fixed-size test's answer:
    /// over 3000 simulated tests, bootstrap gains drawn from normal laws
    /// whose `1 - confidence` quantile ranges from well below the margin to
    /// well above it, the answers differ in at most 1 % (the bound the
    /// early stop is built for, per look), while clear cases stop early.
    #[test]
    fn stopping_early_keeps_the_fixed_size_answer() {
        let (resamples, confidence) = (200, 0.95);
        let (mut differ, mut early, mut clear) = (0, 0, 0);
        for t in 0..3000u64 {
            // The law's 5 % quantile is `centre - 1.645`: from -4.6 to +4.4.
            let centre = -3.0 + 6.0 * (t % 61) as f64 / 60.0;
            let normal = Normal::new(centre, 1.0).unwrap();
            let gains: Vec<f64> = (0..resamples)
                .map(|b| normal.sample(&mut rng_for(t, Stream::Bootstrap, b as u64)))
                .collect();
            let gain = |b: usize| gains[b];
            let mut drawn = 0;
            let test =
                GainTest::run(resamples, confidence, 0.0, replicates_of(gain, &mut drawn)).unwrap();
            let (_, lower) = full_test(gain, resamples, confidence);
            differ += ((test.lower > 0.0) != (lower > 0.0)) as usize;
            early += (test.resamples < resamples) as usize;
            clear += ((centre - 1.645).abs() > 1.5) as usize;
        }
        assert!(differ <= 30, "{differ} of 3000 answers changed");
        assert!(
            early >= clear,
            "only {early} early stops for {clear} clear laws"
        );
    }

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
