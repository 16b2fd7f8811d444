//! Domains by name: a [`Registry`] maps a name to a constructor that
//! builds the domain from settings (the fields of its config struct, with
//! defaults for those not given). The CLI, experiment files and bindings
//! all build domains through one registry; a program adds its own domains
//! with [`Registry::register`].
//!
//! Settings are a JSON-like map so that every front end can produce them
//! (`--set` and experiment files from TOML, model files from JSON, Python
//! keyword arguments); unknown keys and wrong types are errors naming the
//! key, and each domain's `validate` names the field it rejects.

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::config::ConfigError;
use crate::domains::cart_pole::CartPoleDomain;
use crate::domains::hydro::HydroDomain;
use crate::domains::mountain_car::MountainCarDomain;
use crate::domains::Domain;

/// Settings by key: the fields of a domain's config struct.
pub type Settings = serde_json::Map<String, serde_json::Value>;

/// A domain and the effective settings it was built from (defaults
/// included), which model files and results record.
pub struct BuiltDomain {
    /// The name it was registered under: its identity in files and stores
    /// (a registered variant of a built-in keeps the built-in's
    /// `Domain::name`, so that is not enough).
    pub name: String,
    /// The domain.
    pub domain: Box<dyn Domain>,
    /// Every setting's value.
    pub settings: Settings,
}

/// Why a domain could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DomainError {
    /// No domain of that name is registered.
    #[error("unknown domain `{name}` (known: {known})")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The registered names, comma-separated.
        known: String,
    },
    /// A key is unknown or a value has the wrong type.
    #[error("bad setting for domain `{domain}`: {message}")]
    Settings {
        /// The domain.
        domain: String,
        /// What the deserialiser said (it names the key).
        message: String,
    },
    /// A value is out of range. (The field is not the error's `source()`,
    /// which would print the reason twice in an error chain.)
    #[error("bad setting for domain `{domain}`: {reason}")]
    Invalid {
        /// The domain.
        domain: String,
        /// The field and the reason.
        reason: ConfigError,
    },
}

type Constructor = Box<dyn Fn(Settings) -> Result<BuiltDomain, DomainError> + Send + Sync>;

struct Entry {
    name: String,
    summary: String,
    build: Constructor,
}

/// Named domain constructors.
///
/// ```
/// use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
/// use rbms_core::domains::registry::{Registry, Settings};
///
/// let mut registry = Registry::builtin();
/// // A variant of a built-in domain under a name of its own.
/// registry.register::<MountainCarConfig, _>(
///     "rocky-car",
///     "mountain car with a strong rock",
///     |mut cfg| {
///         cfg.rock = cfg.rock.max(0.02);
///         MountainCarDomain::new(cfg)
///     },
/// );
/// let mut settings = Settings::new();
/// settings.insert("horizon".into(), 300.into());
/// let built = registry.build("rocky-car", settings).unwrap();
/// assert_eq!(built.domain.task().horizon(), 300);
/// assert_eq!(built.settings["rock"], 0.0, "the settings given, with defaults");
/// assert!(registry.build("rocky-car", [("rok".to_string(), 1.into())].into_iter().collect()).is_err());
/// ```
#[derive(Default)]
pub struct Registry {
    entries: Vec<Entry>,
}

impl Registry {
    /// A registry with no domains.
    pub fn empty() -> Self {
        Self::default()
    }

    /// The built-in domains: `mountain-car`, `cart-pole`, `hydro-cart-pole`.
    pub fn builtin() -> Self {
        let mut r = Self::empty();
        r.register(
            "mountain-car",
            "mountain car with two valleys and a rock (the paper's Sec. V-A)",
            MountainCarDomain::new,
        );
        r.register(
            "cart-pole",
            "cart-pole with wind and noise (Sec. V-B)",
            CartPoleDomain::new,
        );
        r.register(
            "hydro-cart-pole",
            "the hydrodynamic cart-pole surrogate (Sec. V-C)",
            HydroDomain::new,
        );
        r
    }

    /// Register `name`, built by `make` from config `C` (deserialised from
    /// the settings over `C`'s defaults). A later registration of the same
    /// name replaces the earlier one.
    pub fn register<C, D>(
        &mut self,
        name: &str,
        summary: &str,
        make: impl Fn(C) -> Result<D, ConfigError> + Send + Sync + 'static,
    ) where
        C: DeserializeOwned + Serialize,
        D: Domain + 'static,
    {
        let domain = name.to_string();
        let build = move |settings: Settings| {
            let bad = |message: String| DomainError::Settings {
                domain: domain.clone(),
                message,
            };
            // The path names the key a type error is about.
            let cfg: C = serde_path_to_error::deserialize(serde_json::Value::Object(settings))
                .map_err(|e| bad(e.to_string()))?;
            let effective = match serde_json::to_value(&cfg) {
                Ok(serde_json::Value::Object(map)) => map,
                Ok(_) => return Err(bad("the config is not a struct".into())),
                Err(e) => return Err(bad(e.to_string())),
            };
            let built = make(cfg).map_err(|reason| DomainError::Invalid {
                domain: domain.clone(),
                reason,
            })?;
            Ok(BuiltDomain {
                name: domain.clone(),
                domain: Box::new(built),
                settings: effective,
            })
        };
        self.entries.retain(|e| e.name != name);
        self.entries.push(Entry {
            name: name.to_string(),
            summary: summary.to_string(),
            build: Box::new(build),
        });
    }

    /// The registered names, in registration order.
    pub fn names(&self) -> Vec<&str> {
        self.entries.iter().map(|e| e.name.as_str()).collect()
    }

    /// A registered domain's one-line description.
    pub fn summary(&self, name: &str) -> Option<&str> {
        self.entry(name).ok().map(|e| e.summary.as_str())
    }

    fn entry(&self, name: &str) -> Result<&Entry, DomainError> {
        self.entries
            .iter()
            .find(|e| e.name == name)
            .ok_or_else(|| DomainError::Unknown {
                name: name.to_string(),
                known: self.names().join(", "),
            })
    }

    /// Build `name` from `settings` (missing keys take their defaults).
    pub fn build(&self, name: &str, settings: Settings) -> Result<BuiltDomain, DomainError> {
        (self.entry(name)?.build)(settings)
    }

    /// The default value of setting `key` of domain `name`; `None` if the
    /// domain has no such setting.
    pub fn default_setting<T: DeserializeOwned>(
        &self,
        name: &str,
        key: &str,
    ) -> Result<Option<T>, DomainError> {
        let Some(value) = self.build(name, Settings::new())?.settings.remove(key) else {
            return Ok(None);
        };
        serde_json::from_value(value)
            .map(Some)
            .map_err(|e| DomainError::Settings {
                domain: name.to_string(),
                message: format!("`{key}`: {e}"),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(key: &str, value: serde_json::Value) -> Settings {
        [(key.to_string(), value)].into_iter().collect()
    }

    #[test]
    fn every_builtin_builds_with_defaults_and_errors_name_the_key() {
        let r = Registry::builtin();
        for name in r.names() {
            let built = r.build(name, Settings::new()).unwrap();
            assert_eq!(built.domain.name(), name);
            assert!(!built.settings.is_empty());
        }
        let e = r.build("mountain-car", one("rok", 1.into())).err().unwrap();
        assert!(e.to_string().contains("rok"), "{e}");
        let e = r
            .build("mountain-car", one("rock", "abc".into()))
            .err()
            .unwrap();
        assert!(
            e.to_string().contains("abc") || e.to_string().contains("rock"),
            "{e}"
        );
        let e = r
            .build("mountain-car", one("rock", (-1.0).into()))
            .err()
            .unwrap();
        assert!(
            matches!(e, DomainError::Invalid { .. }) && e.to_string().contains("rock"),
            "{e}"
        );
        let e = r.build("pendulum", Settings::new()).err().unwrap();
        assert!(
            e.to_string()
                .contains("mountain-car, cart-pole, hydro-cart-pole"),
            "{e}"
        );
    }

    #[test]
    fn defaults_are_read_from_the_config() {
        let r = Registry::builtin();
        let rock: Option<f64> = r.default_setting("mountain-car", "rock").unwrap();
        assert_eq!(rock, Some(0.0));
        let none: Option<Vec<f64>> = r.default_setting("mountain-car", "actions").unwrap();
        assert_eq!(none, None);
        let hydro: Vec<f64> = r
            .default_setting("hydro-cart-pole", "actions")
            .unwrap()
            .unwrap();
        assert_eq!(hydro.len(), 21);
    }
}
