//! From arguments to core settings: `--set key=value` and experiment-file
//! tables to domain [`Settings`], building domains through the registry,
//! and the flag overrides of [`MethodSettings`] and [`MfmcSettings`]
//! (unset flags keep the core's defaults, which live only there).

use std::path::Path;

use anyhow::{anyhow, bail, Result};
use rbms_core::domains::registry::{BuiltDomain, Registry, Settings};
use rbms_core::method::{MethodSettings, MfmcSettings, NamedSettings};
use rbms_io::{dataset_file, ACTIONS_KEY};

use crate::args::{DomainArgs, FitArgs, MfmcCmdArgs};

/// Parse `key=value` pairs; values are TOML literals (numbers, booleans,
/// quoted strings, arrays) or, failing that, bare strings.
pub fn parse_sets(sets: &[String]) -> Result<Settings> {
    let mut table = toml::Table::new();
    for s in sets {
        let Some((key, value)) = s.split_once('=') else {
            bail!("--set `{s}`: expected key=value");
        };
        let key = key.trim();
        if key.is_empty() {
            bail!("--set `{s}`: the key is empty");
        }
        let value = value.trim();
        let parsed = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        if let Some(v) = non_finite(&parsed) {
            bail!("--set `{key}`: `{value}` holds {v}, not a finite number");
        }
        if table.insert(key.to_string(), parsed).is_some() {
            bail!("--set `{key}` is given twice");
        }
    }
    from_toml(table)
}

/// The first NaN or infinity in `value`, in arrays and tables too: JSON-like
/// settings have none (serialised, they would become `null`).
fn non_finite(value: &toml::Value) -> Option<f64> {
    match value {
        toml::Value::Float(v) if !v.is_finite() => Some(*v),
        toml::Value::Array(items) => items.iter().find_map(non_finite),
        toml::Value::Table(t) => t.values().find_map(non_finite),
        _ => None,
    }
}

/// Domain settings from a TOML table (an experiment file's).
pub fn from_toml(table: toml::Table) -> Result<Settings> {
    if let Some((key, v)) = table.iter().find_map(|(k, v)| Some((k, non_finite(v)?))) {
        bail!("setting `{key}` holds {v}, not a finite number");
    }
    match serde_json::to_value(table)? {
        serde_json::Value::Object(map) => Ok(map),
        _ => unreachable!("a TOML table serialises as a map"),
    }
}

/// Build the domain named by `--domain` with its `--set` overrides.
pub fn build(registry: &Registry, d: &DomainArgs) -> Result<BuiltDomain> {
    Ok(registry.build(&d.domain, parse_sets(&d.sets)?)?)
}

/// Build the domain for a dataset file: an action set the file declares
/// configures a domain whose action set is a setting (unless `--set
/// actions=...` is given); reading the file then checks that the sets agree.
pub fn build_for_data(registry: &Registry, d: &DomainArgs, data: &Path) -> Result<BuiltDomain> {
    // `--set` is checked first, before the file is opened.
    let built = build(registry, d)?;
    let mut settings = parse_sets(&d.sets)?;
    let configurable =
        built.settings.contains_key(ACTIONS_KEY) && !settings.contains_key(ACTIONS_KEY);
    let declared = dataset_file::declared_actions(data)?;
    let Some(actions) = declared.filter(|_| configurable) else {
        return Ok(built);
    };
    let shown = format!("{actions:?}");
    settings.insert(ACTIONS_KEY.into(), actions.into());
    // The file, not `--set`, is at fault if the domain refuses them.
    registry.build(&d.domain, settings).map_err(|e| {
        anyhow!(
            "{}: line 1: the declared actions {shown} are not valid for domain `{}`: {e}",
            data.display(),
            d.domain,
        )
    })
}

impl FitArgs {
    /// The methods' settings: the core's defaults under the given flags,
    /// checked. Each settings flag is named for its setting, so the flags
    /// pass through by name ([`MethodSettings::from_named`]).
    pub fn method_settings(&self) -> Result<MethodSettings> {
        let mut given = given_flags(&self.rbms);
        given.extend(self.starts.map(|v| ("starts".to_string(), v.into())));
        Ok(MethodSettings::from_named(given)?)
    }
}

/// The flags of `group` that were given, by their fields' names, in their
/// settings' serialised form.
pub fn given_flags(group: &impl serde::Serialize) -> Vec<(String, serde_json::Value)> {
    match serde_json::to_value(group) {
        Ok(serde_json::Value::Object(flags)) => {
            flags.into_iter().filter(|(_, v)| !v.is_null()).collect()
        }
        _ => Vec::new(),
    }
}

impl MfmcCmdArgs {
    /// The estimate's settings: the core's defaults under the given flags,
    /// checked, passed by name like `fit`'s. `--mfmc-seed` is the
    /// estimate's own seed (its setting `seed`); in `fit` it seeds the
    /// search's objective.
    pub fn mfmc_settings(&self) -> Result<MfmcSettings> {
        let mut given = given_flags(&self.mfmc);
        for (name, _) in &mut given {
            if name == "mfmc_seed" {
                *name = "seed".into();
            }
        }
        given.extend(given_flags(&self.bootstrap));
        given.extend(
            self.on_exhausted
                .map(|v| ("on_exhausted".to_string(), serde_json::json!(v))),
        );
        Ok(MfmcSettings::from_named(given)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn build_sets(name: &str, sets: &[&str]) -> Result<BuiltDomain> {
        let d = DomainArgs {
            domain: name.into(),
            sets: sets.iter().map(|s| s.to_string()).collect(),
        };
        build(&Registry::builtin(), &d)
    }

    #[test]
    fn sets_parse_and_errors_name_the_key() {
        let d = build_sets("mountain-car", &["rock=0.005", "horizon=200"]).unwrap();
        assert_eq!(d.domain.task().horizon(), 200);
        assert_eq!(d.settings["rock"], 0.005);
        for (set, needle) in [("rok=1", "rok"), ("rock=abc", "abc"), ("rock=-1", "rock")] {
            let e = format!("{:#}", build_sets("mountain-car", &[set]).err().unwrap());
            assert!(e.contains(needle), "{set}: {e}");
        }
        assert!(build_sets("pendulum", &[]).is_err());
        assert!(parse_sets(&["novalue".into()]).is_err());
        assert!(parse_sets(&["a=1".into(), "a=2".into()]).is_err());
        // NaN inside an array is named too (it would reach the domain as
        // `null`), and so is one in an experiment file's table.
        let e = format!(
            "{:#}",
            build_sets("hydro-cart-pole", &["actions=[nan, 1]"])
                .err()
                .unwrap()
        );
        assert!(
            e.contains("`actions`") && e.contains("NaN, not a finite number"),
            "{e}"
        );
        let table: toml::Table = "actions = [1.0, inf]".parse().unwrap();
        let e = from_toml(table).unwrap_err().to_string();
        assert!(e.contains("`actions` holds inf"), "{e}");
    }
}

#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Any `--set` text gives a domain or an error, never a panic.
        #[test]
        fn arbitrary_sets_never_panic(
            sets in prop::collection::vec("[ -~]{0,24}", 0..4),
            domain in prop::sample::select(vec!["mountain-car", "cart-pole", "hydro-cart-pole", "x"]),
        ) {
            let d = DomainArgs { domain: domain.into(), sets };
            let _ = build(&Registry::builtin(), &d);
        }

        /// Known keys with arbitrary numbers: valid or an error naming the key.
        #[test]
        fn extreme_values_are_validated(
            key in prop::sample::select(vec!["rock", "max_speed", "horizon", "grid_x", "x_min", "goal", "start_half_width"]),
            value in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1e308), Just(1e308), Just(0.0), -10.0f64..10.0],
        ) {
            let v = if key == "horizon" || key == "grid_x" { format!("{}", value as i64) } else { format!("{value:?}") };
            let d = DomainArgs { domain: "mountain-car".into(), sets: vec![format!("{key}={v}")] };
            if let Err(e) = build(&Registry::builtin(), &d) {
                let msg = format!("{e:#}");
                prop_assert!(msg.contains(key) || msg.contains("invalid"), "{}", msg);
            }
        }
    }
}
