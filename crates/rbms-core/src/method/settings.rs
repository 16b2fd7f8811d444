//! Every method's settings, with their defaults and range checks: what
//! experiment files, the command line and the bindings deserialise.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::fit::MlFit;
use crate::lack_of_fit::{LackOfFitConfig, DEFAULT_LACK_OF_FIT_QUERIES};
use crate::mfmc::{Exhaustion, MfmcConfig};
use crate::search::{RbmsConfig, SearchKind};

use super::Acceptance;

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
    pub(super) fn fit(&self, seed: u64) -> MlFit {
        MlFit {
            starts: self.starts,
            seed,
            ..MlFit::default()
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
    /// Bootstrap resamples of the `confident` rule's final comparison (and
    /// of `guarded`'s corrected one): at most, since a test stops after a
    /// round once its answer is clear (see `accept::GainTest`).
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
    /// Plan the search's models on a grid with this many times fewer cells
    /// along each planning axis (1: the domain's own grid, the paper's);
    /// the search's answer is then refined on the domain's grid.
    pub coarsen: usize,
    /// Objective evaluations on the domain's grid after a coarsened
    /// search: ML's fit judged there, then a climb from the coarse answer.
    pub refine_budget: usize,
}

impl Default for RbmsSettings {
    fn default() -> Self {
        let search = RbmsConfig::default();
        Self {
            search: None,
            restarts: search.restarts,
            budget: search.budget,
            episodes_p: MfmcConfig::default().episodes,
            on_exhausted: SEARCH_EXHAUSTION,
            mfmc_seed: None,
            accept: Acceptance::default(),
            bootstrap: DEFAULT_BOOTSTRAP,
            confidence: DEFAULT_CONFIDENCE,
            lipschitz: None,
            sparsity_probes: DEFAULT_SPARSITY_PROBES,
            finalists: None,
            finalist_replicates: DEFAULT_FINALIST_REPLICATES,
            coarsen: DEFAULT_COARSEN,
            refine_budget: DEFAULT_REFINE_BUDGET,
        }
    }
}

/// What an estimate that must always give a number does when the data run
/// out: the search's objective by default, an experiment job's record of
/// its policy, Fig. 2's trace. (An estimate asked for on its own fails
/// instead: [`MfmcConfig::default`].)
pub const SEARCH_EXHAUSTION: Exhaustion = Exhaustion::Pessimistic;

/// Policy search's finalists when a caller does not say.
pub const DEFAULT_POLICY_FINALISTS: usize = 10;
/// Replicate estimates per finalist when a caller does not say.
pub const DEFAULT_FINALIST_REPLICATES: usize = 5;

/// How many times fewer cells per axis the search's plans have when a
/// caller does not say: 1, the paper's search on the domain's grid.
/// Coarsening changes answers, so it is asked for, not assumed (what 2
/// and 4 change at paper scale is in the coarsened results).
pub const DEFAULT_COARSEN: usize = 1;

/// Evaluations on the domain's grid after a coarsened search when a
/// caller does not say: ML's fit and a climb of a few steps (a 2-parameter
/// gradient step costs 4 probes and a line search of about 3).
pub const DEFAULT_REFINE_BUDGET: usize = 12;

/// Bootstrap resamples when a caller does not say: enough for a 95 %
/// one-sided bound to rest on 10 replicates in its tail.
pub const DEFAULT_BOOTSTRAP: usize = 200;
/// Confidence of intervals and bounds when a caller does not say.
pub const DEFAULT_CONFIDENCE: f64 = 0.95;
/// Random probes per action for `alpha_pT` when the bias bound is needed.
pub const DEFAULT_SPARSITY_PROBES: usize = 20;

/// Check the settings of a bootstrap bound with `tails` tails (1: the
/// safe rules' one-sided bound, 2: an interval), naming the field. A
/// percentile bound needs at least one resample beyond it in each tail,
/// else it is the extreme replicate whatever the confidence says.
fn check_bootstrap(
    resamples: usize,
    confidence: f64,
    tails: usize,
    lipschitz: Option<f64>,
) -> Result<(), ConfigError> {
    check(
        confidence > 0.0 && confidence < 1.0,
        "confidence",
        "must be in (0, 1)",
    )?;
    // 1 - 0.9 is 0.0999...98 in floating point, so 1 / (1 - 0.9) is
    // 10.000...2: round off such dust before the ceiling.
    let fewest = ((tails as f64 / (1.0 - confidence) * 1e6).round() / 1e6).ceil() as usize;
    check(
        resamples >= fewest,
        "bootstrap",
        &format!(
            "must be >= {fewest} at confidence {confidence} (at least one resample in {} tail)",
            if tails == 1 { "the" } else { "each" }
        ),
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

    /// The MFMC estimator of the search's objective, its start states
    /// drawn from `seed`.
    pub fn mfmc_config(&self, seed: u64) -> MfmcConfig {
        MfmcConfig {
            episodes: self.episodes_p,
            on_exhausted: self.on_exhausted,
            seed,
            trace: false,
        }
    }

    /// The estimate an experiment records of a fitted policy: the search's
    /// `episodes_p` episodes from start states drawn by `seed`, never
    /// failing for want of data ([`SEARCH_EXHAUSTION`]).
    pub fn record_estimate(&self, seed: u64) -> MfmcSettings {
        MfmcSettings {
            episodes_p: self.episodes_p,
            on_exhausted: SEARCH_EXHAUSTION,
            seed,
            ..MfmcSettings::default()
        }
    }

    /// The lack-of-fit test of ML's residuals, with the bootstrap and
    /// confidence of the safe rules, its queries and resamples drawn from
    /// `seed`.
    pub fn lack_of_fit_config(&self, seed: u64) -> LackOfFitConfig {
        LackOfFitConfig {
            queries: DEFAULT_LACK_OF_FIT_QUERIES,
            resamples: self.bootstrap,
            confidence: self.confidence,
            seed,
        }
    }

    /// The most objective evaluations a search over models (`policies ==
    /// false`) or policies charges: the budget, and the refinement's when a
    /// model search is coarsened (what a progress bar counts to).
    pub fn evaluations_at_most(&self, policies: bool) -> usize {
        let refined = !policies && self.coarsen > 1;
        self.budget + if refined { self.refine_budget } else { 0 }
    }

    /// These settings with the acceptance rule set aside (as `always`):
    /// what a search depends on besides the rule's step margin.
    pub(super) fn without_rule(&self) -> Self {
        Self {
            accept: Acceptance::Always,
            ..self.clone()
        }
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
        check(self.coarsen >= 1, "coarsen", "must be >= 1")?;
        check(
            self.coarsen == 1 || self.refine_budget >= 2,
            "refine_budget",
            "must be >= 2 when coarsen > 1 (ML's fit and the coarse answer are judged on the domain's grid)",
        )?;
        check_bootstrap(self.bootstrap, self.confidence, 1, self.lipschitz)?;
        check(
            !self.accept.rule().needs_lipschitz() || self.lipschitz.is_some(),
            "lipschitz",
            &format!("is required by accept = {}", self.accept),
        )?;
        check(
            self.lipschitz.is_none() || self.sparsity_probes >= 1,
            "sparsity_probes",
            "must be >= 1 when lipschitz is set",
        )
    }
}

/// A named setting that is no setting, a value of the wrong type, or one
/// out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingError {
    /// No setting has this name.
    #[error("unknown setting `{name}` (known: {known})")]
    Unknown {
        /// The name given.
        name: String,
        /// Every setting's name.
        known: String,
    },
    /// The value does not read as the setting's type or choices.
    #[error("bad setting `{path}`: {message}")]
    Bad {
        /// Where: `section.name`.
        path: String,
        /// What is wrong with the value.
        message: String,
    },
    /// The value is out of the setting's range.
    #[error(transparent)]
    Range(#[from] ConfigError),
}

impl SettingError {
    /// `name` is none of the `known` settings.
    fn unknown<'k>(name: String, known: impl Iterator<Item = &'k String>) -> Self {
        let names: Vec<&str> = known.map(String::as_str).collect();
        SettingError::Unknown {
            name,
            known: names.join(", "),
        }
    }
}

/// Settings read from their serialised form, the error naming the field.
fn read_named<T: DeserializeOwned>(value: serde_json::Value) -> Result<T, SettingError> {
    serde_path_to_error::deserialize(value).map_err(|e| SettingError::Bad {
        path: e.path().to_string(),
        message: e.inner().to_string(),
    })
}

/// A one-section settings struct set by name: its fields are the names,
/// its `Default` the defaults, so a command's flags or a binding's keyword
/// arguments pass through without a copy of the list.
/// [`MethodSettings`] is the same over its two sections.
///
/// ```
/// use rbms_core::method::{MfmcSettings, NamedSettings};
///
/// let s = MfmcSettings::from_named([("episodes_p".to_string(), 50.into())]).unwrap();
/// assert_eq!(s.episodes_p, 50);
/// assert!(MfmcSettings::from_named([("episodes".to_string(), 50.into())]).is_err());
/// assert!(MfmcSettings::from_named([("episodes_p".to_string(), 0.into())]).is_err());
/// ```
pub trait NamedSettings: Default + Serialize + DeserializeOwned {
    /// The settings checked (their ranges, naming the field).
    fn checked(self) -> Result<Self, ConfigError>;

    /// Every setting's name and default, in declaration order.
    fn defaults() -> Vec<(String, serde_json::Value)> {
        fields_in_order(&Self::default())
    }

    /// The defaults under the named `settings` (each value in its
    /// serialised form), checked.
    fn from_named(
        settings: impl IntoIterator<Item = (String, serde_json::Value)>,
    ) -> Result<Self, SettingError> {
        let known = Self::defaults();
        let mut fields = serde_json::Map::new();
        for (name, value) in settings {
            if !known.iter().any(|(k, _)| *k == name) {
                return Err(SettingError::unknown(name, known.iter().map(|(k, _)| k)));
            }
            fields.insert(name, value);
        }
        Ok(read_named::<Self>(serde_json::Value::Object(fields))?.checked()?)
    }
}

impl NamedSettings for MfmcSettings {
    fn checked(self) -> Result<Self, ConfigError> {
        self.validate().map(|()| self)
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
    /// Every setting's section (`ml`, `rbms`), name and default, read from
    /// the defaults' own serialisation so that the list cannot drift from
    /// the structs: what the command line's help and the bindings' keyword
    /// arguments are built from. `null`: the default depends on the method
    /// or the fit (see the field's documentation).
    pub fn defaults() -> Vec<(&'static str, String, serde_json::Value)> {
        let ml = fields_in_order(&MlSettings::default());
        let rbms = fields_in_order(&RbmsSettings::default());
        let tag = |section: &'static str| move |(k, v)| (section, k, v);
        ml.into_iter()
            .map(tag("ml"))
            .chain(rbms.into_iter().map(tag("rbms")))
            .collect()
    }

    /// The defaults under the named `settings` (names as in
    /// [`MethodSettings::defaults`], each value in its serialised form),
    /// checked: what the command line's flags and the bindings' keyword
    /// arguments become.
    pub fn from_named(
        settings: impl IntoIterator<Item = (String, serde_json::Value)>,
    ) -> Result<Self, SettingError> {
        let known = Self::defaults();
        let mut sections = serde_json::json!({"ml": {}, "rbms": {}});
        for (name, value) in settings {
            let Some((section, _, _)) = known.iter().find(|(_, k, _)| *k == name) else {
                return Err(SettingError::unknown(name, known.iter().map(|(_, k, _)| k)));
            };
            sections[section][&name] = value;
        }
        let settings: Self = read_named(sections)?;
        settings.validate()?;
        Ok(settings)
    }

    /// Check the ranges, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.ml.starts >= 1, "starts", "must be >= 1")?;
        self.rbms.validate()
    }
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
    /// The estimator's configuration.
    pub fn config(&self) -> MfmcConfig {
        MfmcConfig {
            episodes: self.episodes_p,
            on_exhausted: self.on_exhausted,
            seed: self.seed,
            trace: self.trace,
        }
    }

    /// Check the ranges, naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.episodes_p >= 1, "episodes_p", "must be >= 1")?;
        // Without resamples (0) there is no interval to check `bootstrap`
        // against; the other settings are checked all the same.
        let resamples = if self.bootstrap == 0 {
            usize::MAX
        } else {
            self.bootstrap
        };
        check_bootstrap(resamples, self.confidence, 2, self.lipschitz)
    }

    /// Probes for `alpha_pT`: as set, or the default when only the bias
    /// bound asks for it.
    pub(super) fn probes(&self) -> usize {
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

/// A struct's fields and their values in declaration order (a JSON object
/// read back into a map would sort them).
fn fields_in_order(settings: &impl Serialize) -> Vec<(String, serde_json::Value)> {
    struct Ordered(Vec<(String, serde_json::Value)>);
    impl<'de> Deserialize<'de> for Ordered {
        fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct Fields;
            impl<'de> serde::de::Visitor<'de> for Fields {
                type Value = Ordered;
                fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                    f.write_str("a settings object")
                }
                fn visit_map<A: serde::de::MapAccess<'de>>(
                    self,
                    mut map: A,
                ) -> Result<Ordered, A::Error> {
                    let mut fields = Vec::new();
                    while let Some(entry) = map.next_entry()? {
                        fields.push(entry);
                    }
                    Ok(Ordered(fields))
                }
            }
            d.deserialize_map(Fields)
        }
    }
    let text = serde_json::to_string(settings).expect("settings serialise");
    serde_json::from_str::<Ordered>(&text)
        .expect("settings serialise to an object")
        .0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The settings list the command line and the bindings are built from
    /// is every field, in declaration order, with its default; and each
    /// name set to its listed default reads back as the defaults.
    #[test]
    fn the_settings_list_is_every_field_with_its_default() {
        let listed = MethodSettings::defaults();
        let names: Vec<&str> = listed.iter().map(|(_, k, _)| k.as_str()).collect();
        assert_eq!(names[..2], ["starts", "search"]);
        assert_eq!(names.last(), Some(&"refine_budget"));
        assert_eq!(listed.len(), 1 + 15);
        let mut sections = serde_json::json!({"ml": {}, "rbms": {}});
        for (section, key, value) in &listed {
            sections[section][key] = value.clone();
        }
        let read: MethodSettings = serde_json::from_value(sections).unwrap();
        assert_eq!(read, MethodSettings::default());
        let budget = listed.iter().find(|(_, k, _)| k == "budget").unwrap();
        assert_eq!(budget.2, serde_json::json!(RbmsSettings::default().budget));
    }

    /// A coarsened search needs room on the domain's grid for ML's fit and
    /// its answer; the error names the setting.
    #[test]
    fn a_coarsened_search_needs_a_refine_budget_of_two() {
        let named = |pairs: &[(&str, u64)]| {
            MethodSettings::from_named(pairs.iter().map(|(k, v)| (k.to_string(), (*v).into())))
        };
        assert!(named(&[("coarsen", 4), ("refine_budget", 2)]).is_ok());
        assert!(named(&[("coarsen", 1), ("refine_budget", 0)]).is_ok());
        let err = named(&[("coarsen", 4), ("refine_budget", 1)]).unwrap_err();
        assert!(err.to_string().contains("refine_budget"), "{err}");
        let err = named(&[("coarsen", 0)]).unwrap_err();
        assert!(err.to_string().contains("coarsen"), "{err}");
    }

    /// A bootstrap bound needs a resample beyond it in each tail: at 95 %,
    /// 20 for the safe rules' one-sided bound and 40 for MFMC's interval
    /// (0 there: no interval); a Lipschitz constant must be finite and
    /// not negative.
    #[test]
    fn a_bootstrap_bound_needs_a_resample_in_each_tail() {
        let rbms = |bootstrap, confidence| {
            RbmsSettings {
                bootstrap,
                confidence,
                ..RbmsSettings::default()
            }
            .validate()
        };
        assert!(rbms(20, 0.95).is_ok());
        let err = rbms(19, 0.95).unwrap_err().to_string();
        assert!(err.contains("bootstrap") && err.contains(">= 20"), "{err}");
        assert!(rbms(100, 0.99).is_ok() && rbms(99, 0.99).is_err());
        // 1 / (1 - 0.9) is a hair above 10 in floating point: still 10.
        assert!(rbms(10, 0.9).is_ok() && rbms(9, 0.9).is_err());
        assert!(rbms(1, 0.0).unwrap_err().to_string().contains("confidence"));
        let mfmc = |bootstrap, lipschitz| {
            MfmcSettings {
                bootstrap,
                lipschitz,
                ..MfmcSettings::default()
            }
            .validate()
        };
        assert!(mfmc(0, None).is_ok() && mfmc(40, None).is_ok());
        let err = mfmc(39, None).unwrap_err().to_string();
        assert!(err.contains(">= 40") && err.contains("each tail"), "{err}");
        let err = mfmc(0, Some(-1.0)).unwrap_err().to_string();
        assert!(err.contains("lipschitz"), "{err}");
        assert!(mfmc(0, Some(0.0)).is_ok() && mfmc(0, Some(2.0)).is_ok());
    }
}
