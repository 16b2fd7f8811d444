//! Experiments as data: a TOML file names the domain, the swept quantity,
//! the methods and, per profile, the values, seeds and sizes. The built-in
//! figures are such files, shipped inside the binary.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use rbms_core::method::RbmsSettings;
use rbms_core::Method;
use serde::{Deserialize, Serialize};

/// The built-in experiments: `(name, TOML text)`.
pub const BUILT_IN: &[(&str, &str)] = &[
    ("fig2", include_str!("../../experiments/fig2.toml")),
    ("fig3a", include_str!("../../experiments/fig3a.toml")),
    ("fig3b", include_str!("../../experiments/fig3b.toml")),
    ("fig4a", include_str!("../../experiments/fig4a.toml")),
    ("fig4b", include_str!("../../experiments/fig4b.toml")),
    ("fig5", include_str!("../../experiments/fig5.toml")),
];

/// The figure's y value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Metric {
    /// Mean true-system return.
    #[default]
    Return,
    /// Mean seconds before the episode ended (the domain's step length
    /// times the steps survived), as the paper's Fig. 5.
    TimeStabilised,
}

/// What an experiment measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// True-system return of each method against `x`.
    #[default]
    Sweep,
    /// MFMC artificial episodes of the true-model policy, for a phase plot.
    MfmcTrace,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    pub name: String,
    #[serde(default)]
    pub title: String,
    #[serde(default)]
    pub kind: Kind,
    pub domain: String,
    /// The swept quantity: `episodes` or a domain setting key.
    pub x: String,
    #[serde(default)]
    pub x_label: String,
    #[serde(default = "default_y_label")]
    pub y_label: String,
    #[serde(default)]
    pub metric: Metric,
    #[serde(default)]
    pub log_x: bool,
    #[serde(default)]
    pub y_range: Option<[f64; 2]>,
    #[serde(default)]
    pub methods: Vec<String>,
    /// Domain settings common to every condition.
    #[serde(default)]
    pub settings: toml::Table,
    pub profiles: BTreeMap<String, Profile>,
}

fn default_y_label() -> String {
    "return".into()
}

/// The sizes of one run of an experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Values of `x`.
    pub values: Vec<f64>,
    /// Training episodes (unless `x` is `episodes`).
    #[serde(default)]
    pub episodes: Option<usize>,
    pub seeds: Vec<u64>,
    #[serde(default = "default_rollouts")]
    pub rollouts: usize,
    #[serde(default)]
    /// RBMS settings (the core's struct and defaults, as `rbms fit`).
    pub rbms: RbmsSettings,
    /// Domain settings for this profile only (e.g. a coarser grid).
    #[serde(default)]
    pub settings: toml::Table,
    /// The methods this profile runs (a subset of the experiment's, in its
    /// order); `None`: all of them.
    #[serde(default)]
    pub methods: Option<Vec<String>>,
}

/// The first item that `items` holds more than once (lists here are
/// short: a pairwise scan).
fn first_repeat<T: PartialEq>(items: &[T]) -> Option<&T> {
    items
        .iter()
        .enumerate()
        .find(|(i, a)| items[..*i].contains(a))
        .map(|(_, a)| a)
}

fn default_rollouts() -> usize {
    rbms_core::method::DEFAULT_ROLLOUTS
}

impl ExperimentSpec {
    /// A built-in name, or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        if let Some((_, text)) = BUILT_IN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(text, &format!("built-in experiment `{name_or_path}`"));
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            let names: Vec<&str> = BUILT_IN.iter().map(|(n, _)| *n).collect();
            bail!(
                "no experiment `{name_or_path}`: not a built-in ({}) and no such file",
                names.join(", ")
            );
        }
        let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
        Self::parse(&text, &path.display().to_string())
    }

    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let spec: Self =
            toml::from_str(text).with_context(|| format!("{origin}: invalid experiment"))?;
        spec.validate()
            .with_context(|| format!("{origin}: invalid experiment"))?;
        Ok(spec)
    }

    fn validate(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains('/') {
            bail!("`name` must be non-empty and contain no `/`");
        }
        let methods = self
            .methods
            .iter()
            .map(|m| Method::parse(m).context("`methods`"))
            .collect::<Result<Vec<_>>>()?;
        if let Some(m) = first_repeat(&methods) {
            bail!("`methods` lists `{}` twice", m.name());
        }
        // A trace's panels and CSV rows are per data size.
        if self.kind == Kind::MfmcTrace && self.x != "episodes" {
            bail!(
                "`kind = \"mfmc-trace\"` traces MFMC per data size: its `x` must be `episodes`, not `{}`",
                self.x
            );
        }
        if self.settings.contains_key(&self.x) {
            bail!(
                "`settings.{x}` is the swept `x`: its values are each profile's `values`",
                x = self.x
            );
        }
        if self.kind == Kind::Sweep && self.methods.is_empty() {
            bail!("`methods` must list at least one method");
        }
        if self.profiles.is_empty() {
            bail!("`profiles` must define at least one profile");
        }
        for (name, p) in &self.profiles {
            let field = |f: &str| format!("`profiles.{name}.{f}`");
            if p.values.is_empty() || p.values.iter().any(|v| !v.is_finite()) {
                bail!(
                    "{} must be a non-empty list of finite numbers",
                    field("values")
                );
            }
            if self.x == "episodes" {
                // A dataset numbers its episodes with 32-bit ids.
                let most = f64::from(u32::MAX) + 1.0;
                if p.values
                    .iter()
                    .any(|v| *v < 1.0 || v.fract() != 0.0 || *v > most)
                {
                    bail!(
                        "{}: episode counts must be integers from 1 to {most}",
                        field("values")
                    );
                }
            } else if p.episodes.is_none_or(|e| e == 0) {
                bail!(
                    "{} must be a positive integer when `x` is not `episodes`",
                    field("episodes")
                );
            }
            if p.seeds.is_empty() {
                bail!("{} must list at least one seed", field("seeds"));
            }
            if let Some(seed) = first_repeat(&p.seeds) {
                bail!("{} lists seed {seed} twice", field("seeds"));
            }
            if self.log_x && p.values.iter().any(|v| *v <= 0.0) {
                bail!(
                    "{}: a log-scale x (`log_x = true`) needs every value > 0",
                    field("values")
                );
            }
            // By value: 0 and -0 are one condition (one point of the figure).
            if let Some(&v) = first_repeat(&p.values) {
                bail!("{} lists {} twice", field("values"), v + 0.0);
            }
            if p.settings.contains_key(&self.x) {
                bail!(
                    "{} sets `{x}`, the swept `x`: its values are `values`",
                    field("settings"),
                    x = self.x
                );
            }
            if p.rollouts == 0 {
                bail!("{} must be >= 1", field("rollouts"));
            }
            p.rbms.validate().with_context(|| field("rbms"))?;
            for m in p.methods.iter().flatten() {
                if !self.methods.contains(m) {
                    bail!(
                        "{}: `{m}` is not one of the experiment's `methods` ({})",
                        field("methods"),
                        self.methods.join(", ")
                    );
                }
            }
            if p.methods.as_ref().is_some_and(Vec::is_empty) {
                bail!("{} must list at least one method", field("methods"));
            }
            if let Some(m) = first_repeat(p.methods.as_deref().unwrap_or_default()) {
                bail!("{} lists `{m}` twice", field("methods"));
            }
        }
        Ok(())
    }

    pub fn profile(&self, name: &str) -> Result<&Profile> {
        self.profiles.get(name).with_context(|| {
            format!(
                "experiment `{}` has no profile `{name}` (it has: {})",
                self.name,
                self.profiles.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })
    }

    /// The methods `profile` runs, in the experiment's order.
    pub fn methods(&self, profile: &Profile) -> Vec<Method> {
        self.methods
            .iter()
            .filter(|m| profile.methods.as_ref().is_none_or(|only| only.contains(m)))
            .filter_map(|m| Method::parse(m).ok())
            .collect()
    }

    /// The domain settings of one condition: the spec's, the profile's,
    /// then `x` (unless it is the episode count).
    pub fn condition_settings(&self, profile: &Profile, x: f64) -> toml::Table {
        let mut t = self.settings.clone();
        for (k, v) in &profile.settings {
            t.insert(k.clone(), v.clone());
        }
        if self.x != "episodes" {
            // An integral x goes in as an integer, so that integer settings
            // (a grid size, the horizon) can be swept; float settings read
            // integers as well.
            let value = if x.fract() == 0.0 && x.abs() <= 2f64.powi(53) {
                toml::Value::Integer(x as i64)
            } else {
                toml::Value::Float(x)
            };
            t.insert(self.x.clone(), value);
        }
        t
    }

    pub fn episodes(&self, profile: &Profile, x: f64) -> usize {
        if self.x == "episodes" {
            x as usize
        } else {
            profile.episodes.unwrap_or(0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_ins_parse() {
        for (name, text) in BUILT_IN {
            let spec = ExperimentSpec::parse(text, name).unwrap();
            assert_eq!(&spec.name, name);
            assert!(
                spec.profiles.contains_key("quick") && spec.profiles.contains_key("paper"),
                "{name}"
            );
            if spec.kind == Kind::Sweep {
                assert!(
                    spec.profile("paper").unwrap().seeds.len() >= 10,
                    "{name}: paper needs >= 10 seeds"
                );
            }
        }
    }

    #[test]
    fn errors_name_the_key() {
        let (_, text) = BUILT_IN[1];
        let bad = text.replacen("domain =", "domian = \"x\"\ndomain =", 1);
        let e = format!("{:#}", ExperimentSpec::parse(&bad, "f.toml").unwrap_err());
        assert!(e.contains("domian"), "{e}");
        let bad = text.replacen("rollouts = ", "rollouts = \"many\" #", 1);
        let e = format!("{:#}", ExperimentSpec::parse(&bad, "f.toml").unwrap_err());
        assert!(e.contains("rollouts"), "{e}");
        let bad = text.replacen("\"rbms\"", "\"rmbs\"", 1);
        let e = format!("{:#}", ExperimentSpec::parse(&bad, "f.toml").unwrap_err());
        assert!(e.contains("rmbs"), "{e}");
    }

    /// Episode counts are whole numbers a dataset can number (32-bit
    /// ids): 1e19 is refused when the file is read, not by a worker's
    /// allocation mid-run.
    #[test]
    fn episode_counts_are_refused_outside_the_ids() {
        let text = |values: &str| {
            format!(
                "name = \"e\"\ndomain = \"mountain-car\"\nx = \"episodes\"\ntitle = \"t\"\n\
                 x_label = \"n\"\nmethods = [\"ml\"]\n\
                 [profiles.quick]\nvalues = {values}\nseeds = [1]\n"
            )
        };
        assert!(ExperimentSpec::parse(&text("[10, 4294967296]"), "e.toml").is_ok());
        for bad in ["[1e19]", "[4294967297]", "[0]", "[2.5]"] {
            let e = format!(
                "{:#}",
                ExperimentSpec::parse(&text(bad), "e.toml").unwrap_err()
            );
            assert!(
                e.contains("episode counts must be integers from 1 to 4294967296"),
                "{bad}: {e}"
            );
        }
    }

    /// An MFMC trace is drawn per data size: another `x` (whose values
    /// its CSV would label as episode counts) is refused.
    #[test]
    fn a_trace_sweeps_the_data_size_only() {
        let text = |x: &str| {
            format!(
                "name = \"t\"\nkind = \"mfmc-trace\"\ndomain = \"mountain-car\"\nx = \"{x}\"\n\
                 title = \"t\"\nx_label = \"n\"\n\
                 [profiles.quick]\nvalues = [10]\nepisodes = 10\nseeds = [1]\n"
            )
        };
        assert!(ExperimentSpec::parse(&text("episodes"), "t.toml").is_ok());
        let e = format!(
            "{:#}",
            ExperimentSpec::parse(&text("rock"), "t.toml").unwrap_err()
        );
        assert!(e.contains("its `x` must be `episodes`, not `rock`"), "{e}");
    }

    /// An integral `x` goes to the domain as an integer, so integer
    /// settings (here the planner grid's size) can be swept, and a float
    /// setting takes it as well; any other `x` is a float.
    #[test]
    fn integral_values_of_x_are_integer_settings() {
        let text = "name = \"g\"\ndomain = \"mountain-car\"\nx = \"grid_x\"\ntitle = \"t\"\n\
                    x_label = \"n\"\nmethods = [\"ml\"]\n\
                    [profiles.quick]\nvalues = [40, 60]\nepisodes = 10\nseeds = [1]\n";
        let spec = ExperimentSpec::parse(text, "g.toml").unwrap();
        let profile = &spec.profiles["quick"];
        let registry = rbms_core::domains::registry::Registry::builtin();
        let build = |x: &str, v: f64| {
            let mut spec = spec.clone();
            spec.x = x.into();
            let table = spec.condition_settings(profile, v);
            let value = table[x].clone();
            let built = registry.build("mountain-car", crate::settings::from_toml(table).unwrap());
            (value, built.map(|b| b.settings[x].to_string()))
        };
        let (value, built) = build("grid_x", 40.0);
        assert_eq!(value, toml::Value::Integer(40));
        assert_eq!(built.unwrap(), "40");
        let (value, built) = build("rock", 0.0);
        assert_eq!(value, toml::Value::Integer(0));
        assert_eq!(built.unwrap(), "0.0");
        assert_eq!(build("rock", 0.005).0, toml::Value::Float(0.005));
    }

    /// A list that names one thing twice, and a setting of the swept `x`
    /// (which its `values` would silently override), are errors naming
    /// them.
    #[test]
    fn repeats_and_settings_of_x_are_errors() {
        let base = "name = \"t\"\ndomain = \"mountain-car\"\nx = \"rock\"\ntitle = \"t\"\n\
                    x_label = \"c\"\nmethods = [\"ml\", \"rbms\"]\n";
        let profile = "[profiles.quick]\nvalues = [0.0, 0.01]\nepisodes = 10\nseeds = [1, 2]\n";
        let parse =
            |text: String| ExperimentSpec::parse(&text, "f.toml").map_err(|e| format!("{e:#}"));
        assert!(parse(format!("{base}{profile}")).is_ok());
        for (from, to, says) in [
            (
                "[0.0, 0.01]",
                "[0.0, 0.01, 0.0]",
                "`profiles.quick.values` lists 0 twice",
            ),
            // 0 and -0 are one value: two of its conditions would be one
            // point, its seeds counted twice.
            (
                "[0.0, 0.01]",
                "[0.0, 0.01, -0.0]",
                "`profiles.quick.values` lists 0 twice",
            ),
            (
                "[1, 2]",
                "[1, 2, 1]",
                "`profiles.quick.seeds` lists seed 1 twice",
            ),
            (
                "seeds = [1, 2]",
                "seeds = [1, 2]\nmethods = [\"ml\", \"ml\"]",
                "lists `ml` twice",
            ),
            (
                "seeds = [1, 2]",
                "seeds = [1, 2]\nsettings = { rock = 0.3 }",
                "sets `rock`, the swept `x`",
            ),
        ] {
            let e = parse(format!("{base}{}", profile.replacen(from, to, 1))).unwrap_err();
            assert!(e.contains(says), "{to}: {e}");
        }
        let e = parse(format!(
            "{}{profile}",
            base.replace("\"rbms\"]", "\"rbms\", \"ml\"]")
        ))
        .unwrap_err();
        assert!(e.contains("`methods` lists `ml` twice"), "{e}");
        let e = parse(format!("{base}settings = {{ rock = 0.3 }}\n{profile}")).unwrap_err();
        assert!(e.contains("`settings.rock` is the swept `x`"), "{e}");
    }
}

#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Arbitrary text, and built-in files with a random line removed or
        /// duplicated, parse or fail cleanly.
        #[test]
        fn mangled_experiment_files_never_panic(
            which in 0..BUILT_IN.len(),
            line in 0usize..60,
            op in 0u8..3,
            junk in "[ -~]{0,30}",
        ) {
            let text = BUILT_IN[which].1;
            let mut lines: Vec<&str> = text.lines().collect();
            let i = line % lines.len();
            match op {
                0 => { lines.remove(i); }
                1 => { let l = lines[i]; lines.insert(i, l); }
                _ => { lines.insert(i, &junk); }
            }
            let _ = ExperimentSpec::parse(&lines.join("\n"), "f.toml");
            let _ = ExperimentSpec::parse(&junk, "f.toml");
        }
    }
}
