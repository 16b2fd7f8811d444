//! The domains the CLI knows, built from a name and `--set key=value`
//! overrides of the domain's config struct.

use anyhow::{bail, Context, Result};
use rbms_core::domains::cart_pole::CartPoleDomain;
use rbms_core::domains::hydro::HydroDomain;
use rbms_core::domains::mountain_car::MountainCarDomain;
use rbms_core::{ConfigError, Domain};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// Domain names accepted by `--domain`.
pub const DOMAINS: &[&str] = &["mountain-car", "cart-pole", "hydro-cart-pole"];

/// A domain together with the effective configuration it was built from.
pub struct BuiltDomain {
    pub domain: Box<dyn Domain>,
    /// The full effective config (defaults plus overrides), for model files.
    pub config: serde_json::Value,
}

/// Parse `key=value` pairs into a TOML table; values are TOML literals
/// (numbers, booleans, quoted strings) or, failing that, bare strings.
pub fn parse_sets(sets: &[String]) -> Result<toml::Table> {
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
        if table.insert(key.to_string(), parsed).is_some() {
            bail!("--set `{key}` is given twice");
        }
    }
    Ok(table)
}

/// The setting that holds a domain's action values, where it is
/// configurable (a rig's own command set).
pub const ACTIONS_KEY: &str = "actions";

/// The default value of domain `name`'s setting `key`; `None` if the
/// domain has no such setting.
pub fn default_setting(name: &str, key: &str) -> Result<Option<serde_json::Value>> {
    Ok(build_table(name, toml::Table::new())?
        .config
        .get(key)
        .cloned())
}

/// Deserialise a config struct from overrides: unknown keys and wrong types
/// are errors naming the key.
pub fn config_from<T: DeserializeOwned + Serialize>(
    domain: &str,
    table: toml::Table,
) -> Result<(T, serde_json::Value)> {
    let cfg: T = T::deserialize(toml::Value::Table(table))
        .with_context(|| format!("bad --set for domain `{domain}`"))?;
    let json = serde_json::to_value(&cfg)?;
    Ok((cfg, json))
}

pub fn build(name: &str, sets: &[String]) -> Result<BuiltDomain> {
    build_table(name, parse_sets(sets)?)
}

/// Build a domain from settings given as a TOML table (from `--set` or an
/// experiment file).
pub fn build_table(name: &str, table: toml::Table) -> Result<BuiltDomain> {
    match name {
        "mountain-car" => built(name, table, MountainCarDomain::new),
        "cart-pole" => built(name, table, CartPoleDomain::new),
        "hydro-cart-pole" => built(name, table, HydroDomain::new),
        other => bail!("unknown domain `{other}` (known: {})", DOMAINS.join(", ")),
    }
}

/// Config from overrides, validated by the domain's constructor.
fn built<C, D>(
    name: &str,
    table: toml::Table,
    make: impl FnOnce(C) -> Result<D, ConfigError>,
) -> Result<BuiltDomain>
where
    C: DeserializeOwned + Serialize,
    D: Domain + 'static,
{
    let (cfg, config) = config_from::<C>(name, table)?;
    let domain = make(cfg).with_context(|| format!("bad --set for domain `{name}`"))?;
    Ok(BuiltDomain {
        domain: Box::new(domain),
        config,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_parse_and_errors_name_the_key() {
        let d = build("mountain-car", &["rock=0.005".into(), "horizon=200".into()]).unwrap();
        assert_eq!(d.domain.task().horizon(), 200);
        assert_eq!(d.config["rock"], 0.005);
        let e = format!(
            "{:#}",
            build("mountain-car", &["rok=1".into()]).err().unwrap()
        );
        assert!(e.contains("rok"), "{e}");
        let e = format!(
            "{:#}",
            build("mountain-car", &["rock=abc".into()]).err().unwrap()
        );
        assert!(e.contains("rock") || e.contains("abc"), "{e}");
        let e = format!(
            "{:#}",
            build("mountain-car", &["rock=-1".into()]).err().unwrap()
        );
        assert!(e.contains("rock"), "{e}");
        assert!(build("pendulum", &[]).is_err());
        assert!(parse_sets(&["novalue".into()]).is_err());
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
            let _ = build(domain, &sets);
        }

        /// Known keys with arbitrary numbers: valid or an error naming the key.
        #[test]
        fn extreme_values_are_validated(
            key in prop::sample::select(vec!["rock", "max_speed", "horizon", "grid_x", "x_min", "goal", "start_half_width"]),
            value in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1e308), Just(1e308), Just(0.0), -10.0f64..10.0],
        ) {
            let v = if key == "horizon" || key == "grid_x" { format!("{}", value as i64) } else { format!("{value:?}") };
            if let Err(e) = build("mountain-car", &[format!("{key}={v}")]) {
                let msg = format!("{e:#}");
                prop_assert!(msg.contains(key) || msg.contains("invalid"), "{}", msg);
            }
        }
    }
}
