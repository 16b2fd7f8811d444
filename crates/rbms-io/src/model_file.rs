//! The model file: JSON naming the domain, the model class, the parameters
//! by name, how they were fitted (the core's typed [`FitReport`]) and from
//! which data. Reading checks every field against the domain and turns the
//! file back into a core [`Model`].
//!
//! A policy file (what policy search writes when its policy is the answer)
//! is the same document under its own format tag, [`POLICY_FORMAT`]: its
//! `model_class` names the domain's policy class, and reading it gives a
//! [`Model::Policy`].

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rbms_core::domains::registry::{BuiltDomain, Registry, Settings};
use rbms_core::method::{self, Fit, FitReport, Method, MethodError, Model};
use rbms_core::task::{check_params_in, ParamSpec};
use rbms_core::Domain;
use serde::{Deserialize, Serialize};

use crate::atomic::{write_atomically, WriteError};
use crate::dataset_file::DatasetFileError;
use crate::ACTIONS_KEY;

/// The format tag every model file carries: its kind and schema version.
/// Version 2 writes non-finite report numbers as strings
/// ([`rbms_core::float_encoding`]; version 1 wrote them as `null`, which
/// did not read back).
pub const FORMAT: &str = "rbms-model/2";

/// The format tag of a policy file.
pub const POLICY_FORMAT: &str = "rbms-policy/2";

/// The newest schema version this build reads (it reads every older one).
pub const SCHEMA_VERSION: u32 = 2;

/// A format tag's kind (`rbms-model` or `rbms-policy`) and version, if it
/// is one of ours.
fn parse_format(format: &str) -> Option<(&str, u32)> {
    let (kind, version) = format.split_once('/')?;
    let version = version.parse().ok().filter(|&v| v >= 1)?;
    matches!(kind, "rbms-model" | "rbms-policy").then_some((kind, version))
}

/// Just the format tag, read before the rest so that a newer file is named
/// as such rather than failing on a field this build does not know.
#[derive(Deserialize)]
struct Header {
    format: Option<String>,
}

/// Any JSON document with no object holding one key twice (deserialising
/// it checks that and keeps nothing).
struct NoDuplicateKeys;

impl<'de> Deserialize<'de> for NoDuplicateKeys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(NoDuplicateKeysVisitor)
            .map(|()| NoDuplicateKeys)
    }
}

struct NoDuplicateKeysVisitor;

impl<'de> serde::de::Visitor<'de> for NoDuplicateKeysVisitor {
    type Value = ();

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element::<NoDuplicateKeys>()?.is_some() {}
        Ok(())
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let mut keys = std::collections::HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            if !keys.insert(key.clone()) {
                return Err(serde::de::Error::custom(format!("duplicate key `{key}`")));
            }
            map.next_value::<NoDuplicateKeys>()?;
        }
        Ok(())
    }
}

/// The `model_class` of tabular model files.
pub const TABULAR_CLASS: &str = "tabular";

/// FNV-1a (64-bit) of a file's bytes, as 16 hex digits: identifies the
/// dataset a tabular model must be rebuilt from. An error names the file
/// ([`ModelFileError::Io`]).
pub fn file_hash(path: &Path) -> Result<String, ModelFileError> {
    use std::io::BufRead;
    let io = |source| ModelFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut r = std::io::BufReader::new(std::fs::File::open(path).map_err(io)?);
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    loop {
        let buf = r.fill_buf().map_err(io)?;
        if buf.is_empty() {
            break;
        }
        for &b in buf {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        let n = buf.len();
        r.consume(n);
    }
    Ok(format!("{h:016x}"))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    pub format: String,
    pub domain: String,
    /// The effective domain settings the model was fitted under.
    pub domain_config: Settings,
    /// The class the parameters belong to: the domain's model class,
    /// `tabular`, or (in a policy file) the domain's policy class.
    pub model_class: String,
    /// Parameter values by name.
    pub parameters: BTreeMap<String, f64>,
    /// The method's canonical name (older files: `tabular` for `ml-tabular`).
    pub method: Method,
    /// The method's numbers, plus the dataset's hash for tabular models.
    pub fit: FitSection,
    pub data: DataSource,
}

/// The `fit` section: the core's report, and what only a file needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitSection {
    #[serde(flatten)]
    pub report: FitReport,
    /// FNV-1a of the dataset a tabular model is rebuilt from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_hash: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSource {
    pub path: String,
    pub transitions: usize,
    pub episodes: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    #[error("{path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a valid model file")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: unsupported format `{found}` (expected `{FORMAT}` or `{POLICY_FORMAT}`)")]
    Format { path: PathBuf, found: String },
    #[error("{path}: format `{found}` is schema version {version}, written by a newer rbms; this one reads versions 1 to {SCHEMA_VERSION}")]
    Newer {
        path: PathBuf,
        found: String,
        version: u32,
    },
    #[error("{path}: the model is for domain `{found}`, not `{expected}`")]
    Domain {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("{path}: the class is `{found}`, domain `{domain}` uses `{expected}`")]
    Class {
        path: PathBuf,
        domain: String,
        expected: String,
        found: String,
    },
    #[error("{path}: the model was fitted with actions {fitted:?}, the domain now has {domain:?} (pass --set actions=[...] as when fitting)")]
    Actions {
        path: PathBuf,
        fitted: Vec<f64>,
        domain: Vec<f64>,
    },
    #[error("{path}: parameter `{name}` is missing")]
    Missing { path: PathBuf, name: String },
    #[error("{path}: unknown parameter `{name}` for class `{class}`")]
    Extra {
        path: PathBuf,
        name: String,
        class: String,
    },
    #[error("{path}")]
    Param {
        path: PathBuf,
        source: rbms_core::task::ParamError,
    },
    #[error("{path}: method `{method}` does not write model files")]
    Method { path: PathBuf, method: Method },
    #[error("{path}: the `fit` section does not belong to method `{method}`")]
    Report { path: PathBuf, method: Method },
    #[error("{path}: a policy file comes from rbms-ps, not `{method}`")]
    PolicyMethod { path: PathBuf, method: Method },
    #[error("{path}: domain `{domain}` has no policy class to read a policy file with")]
    NoPolicyClass { path: PathBuf, domain: String },
    /// The dataset a tabular model is rebuilt from could not be read for
    /// its hash (the source names it).
    #[error("{path}: the tabular model is rebuilt from its dataset")]
    Rebuild {
        path: PathBuf,
        source: Box<ModelFileError>,
    },
    #[error("{path}: the dataset {data} has changed since the tabular model was fitted (hash {hash} != {recorded})")]
    DataChanged {
        path: PathBuf,
        data: PathBuf,
        hash: String,
        recorded: String,
    },
    /// Reading the dataset a tabular model is rebuilt from.
    #[error(transparent)]
    Dataset(#[from] DatasetFileError),
    /// The core's error: a fit's parameters by name, or rebuilding a
    /// tabular model.
    #[error(transparent)]
    Core(#[from] MethodError),
}

impl ModelFile {
    /// The file recording `fit` on `built`, trained on the dataset `data`
    /// (a file, for a tabular model: it is rebuilt from there, so its hash
    /// is recorded). `report` is the fit's report as it should be written
    /// (with or without timings).
    pub fn of_fit(
        built: &BuiltDomain,
        fit: &Fit,
        report: FitReport,
        data: DataSource,
    ) -> Result<Self, ModelFileError> {
        let domain = built.domain.as_ref();
        let class = domain.model_class();
        let data_hash = match fit.model {
            Model::Tabular(_) => Some(file_hash(Path::new(&data.path))?),
            _ => None,
        };
        let (format, model_class) = match &fit.model {
            Model::Tabular(_) => (FORMAT, TABULAR_CLASS),
            Model::Policy(_) => (
                POLICY_FORMAT,
                domain.policy_class().map_or("", |p| p.name()),
            ),
            _ => (FORMAT, class.name()),
        };
        let parameters = fit.model.named_theta(domain)?.unwrap_or_default();
        Ok(Self {
            format: format.into(),
            domain: built.name.clone(),
            domain_config: built.settings.clone(),
            model_class: model_class.into(),
            parameters,
            method: fit.method,
            fit: FitSection { report, data_hash },
            data,
        })
    }

    /// The file is of our format and was fitted for `domain` with the same
    /// action set (where the action set is a setting).
    fn check_domain(
        &self,
        path: &Path,
        registry: &Registry,
        built: &BuiltDomain,
    ) -> Result<(), ModelFileError> {
        let domain = built.domain.as_ref();
        let p = || path.to_path_buf();
        if self.domain != built.name {
            return Err(ModelFileError::Domain {
                path: p(),
                expected: built.name.clone(),
                found: self.domain.clone(),
            });
        }
        // A file without the setting was fitted under the default set.
        let fitted: Option<Vec<f64>> = match self.domain_config.get(ACTIONS_KEY) {
            Some(v) => Some(
                serde_json::from_value(v.clone())
                    .map_err(|source| ModelFileError::Json { path: p(), source })?,
            ),
            None => registry
                .default_setting(&self.domain, ACTIONS_KEY)
                .unwrap_or(None),
        };
        if let Some(fitted) = fitted {
            let now = domain.task().actions().values();
            if fitted != now {
                return Err(ModelFileError::Actions {
                    path: p(),
                    fitted,
                    domain: now.to_vec(),
                });
            }
        }
        Ok(())
    }

    /// The parameter vector in the order of the class `class` with
    /// parameters `specs` (the domain's model or policy class), checked.
    fn theta(
        &self,
        path: &Path,
        domain: &dyn Domain,
        class: &str,
        specs: &[ParamSpec],
    ) -> Result<Vec<f64>, ModelFileError> {
        let p = || path.to_path_buf();
        if self.model_class != class {
            return Err(ModelFileError::Class {
                path: p(),
                domain: domain.name().into(),
                expected: class.into(),
                found: self.model_class.clone(),
            });
        }
        if let Some(name) = self
            .parameters
            .keys()
            .find(|k| !specs.iter().any(|s| &s.name == *k))
        {
            return Err(ModelFileError::Extra {
                path: p(),
                name: name.clone(),
                class: class.into(),
            });
        }
        let theta = specs
            .iter()
            .map(|s| {
                self.parameters
                    .get(&s.name)
                    .copied()
                    .ok_or_else(|| ModelFileError::Missing {
                        path: p(),
                        name: s.name.clone(),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        check_params_in(class, specs, &theta)
            .map_err(|source| ModelFileError::Param { path: p(), source })?;
        Ok(theta)
    }

    /// The model, checked against `domain`. A tabular model is rebuilt from
    /// the dataset it was fitted on (its table is a deterministic function
    /// of the data), which must not have changed since.
    pub fn model(
        &self,
        path: &Path,
        registry: &Registry,
        built: &BuiltDomain,
    ) -> Result<Model, ModelFileError> {
        self.check_domain(path, registry, built)?;
        let domain = built.domain.as_ref();
        let p = || path.to_path_buf();
        if self.is_policy() {
            if self.method != Method::RbmsPs {
                return Err(ModelFileError::PolicyMethod {
                    path: p(),
                    method: self.method,
                });
            }
            let policies = domain
                .policy_class()
                .ok_or_else(|| ModelFileError::NoPolicyClass {
                    path: p(),
                    domain: domain.name().into(),
                })?;
            let theta = self.theta(path, domain, policies.name(), policies.params())?;
            return Ok(Model::Policy(theta));
        }
        match (self.method, &self.fit.report) {
            (Method::MlTabular, FitReport::Tabular(report)) => {
                let data_path = &self.dataset_path(path);
                let hash = file_hash(data_path).map_err(|e| ModelFileError::Rebuild {
                    path: p(),
                    source: Box::new(e),
                })?;
                let recorded = self.fit.data_hash.as_deref().unwrap_or("none");
                if recorded != hash {
                    return Err(ModelFileError::DataChanged {
                        path: p(),
                        data: data_path.to_path_buf(),
                        hash,
                        recorded: recorded.into(),
                    });
                }
                // Counted while the file is read, as `fit` does.
                let model = method::tabular_model_streamed(domain, report.unvisited, |add| {
                    crate::dataset_file::read_each(data_path, domain.task(), |t| add(&t))?;
                    Ok::<(), ModelFileError>(())
                })?;
                Ok(Model::Tabular(model))
            }
            (Method::MlTabular, _) => Err(ModelFileError::Report {
                path: p(),
                method: self.method,
            }),
            (Method::TrueModel, _) => Err(ModelFileError::Method {
                path: p(),
                method: self.method,
            }),
            _ => {
                let class = domain.model_class();
                let theta = self.theta(path, domain, class.name(), class.params())?;
                Ok(Model::Parametric(theta))
            }
        }
    }

    /// Where the dataset this file records is, for the file read from
    /// `path` (see [`ModelFile::write`]).
    pub fn dataset_path(&self, path: &Path) -> PathBuf {
        dataset_beside(path, &self.data.path)
    }

    pub fn read(path: &Path) -> Result<Self, ModelFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let json = |source| ModelFileError::Json {
            path: path.to_path_buf(),
            source,
        };
        // serde_json keeps the last of duplicate keys; a hand-edited file
        // with two values for one key is ambiguous, so it is refused.
        serde_json::from_str::<NoDuplicateKeys>(&text).map_err(json)?;
        let header: Header = serde_json::from_str(&text).map_err(json)?;
        let found = header.format.unwrap_or_default();
        match parse_format(&found) {
            Some((_, version)) if version > SCHEMA_VERSION => {
                return Err(ModelFileError::Newer {
                    path: path.to_path_buf(),
                    found,
                    version,
                })
            }
            Some(_) => {}
            None => {
                return Err(ModelFileError::Format {
                    path: path.to_path_buf(),
                    found,
                })
            }
        }
        serde_json::from_str(&text).map_err(json)
    }

    /// Whether this is a policy file (of any schema version).
    fn is_policy(&self) -> bool {
        parse_format(&self.format).is_some_and(|(kind, _)| kind == "rbms-policy")
    }

    /// Write the file (atomically). A tabular model's dataset path is
    /// written relative to the file's folder when the dataset lies under
    /// it (else absolute), so the model still finds its data when read
    /// from another working directory or moved with its data.
    pub fn write(&self, path: &Path) -> Result<(), WriteError> {
        let mut file = Cow::Borrowed(self);
        if self.fit.data_hash.is_some() {
            if let Some(data) = path_from(path, Path::new(&self.data.path)) {
                file.to_mut().data.path = data;
            }
        }
        write_atomically(
            path,
            |w| -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
                serde_json::to_writer_pretty(&mut *w, &*file)?;
                writeln!(w)?;
                Ok(())
            },
        )
    }
}

/// Where the dataset recorded as `recorded` in the model file `model` is:
/// a relative path is relative to the model file's folder (as
/// [`ModelFile::write`] writes it), or, for a file written with a path
/// relative to the working directory, there.
fn dataset_beside(model: &Path, recorded: &str) -> PathBuf {
    let recorded = Path::new(recorded);
    let beside = model.parent().map(|dir| dir.join(recorded));
    match beside {
        Some(beside) if recorded.is_relative() && beside.exists() => beside,
        _ => recorded.to_path_buf(),
    }
}

/// `data` (a path from the working directory) as the model file `model`
/// should record it: relative to the file's folder if it lies under it,
/// else absolute. `None` if either cannot be resolved (the path is kept).
fn path_from(model: &Path, data: &Path) -> Option<String> {
    let data = data.canonicalize().ok()?;
    let dir = match model.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.canonicalize().ok()?,
        _ => std::env::current_dir().ok()?.canonicalize().ok()?,
    };
    let shown = data.strip_prefix(&dir).unwrap_or(&data);
    Some(shown.to_str()?.to_string())
}

/// The model named on the command line: `true` for the true-model
/// planner, or a model file.
pub fn load(spec: &str, registry: &Registry, built: &BuiltDomain) -> Result<Model, ModelFileError> {
    if spec == "true" {
        return Ok(Model::TrueModel);
    }
    let path = Path::new(spec);
    ModelFile::read(path)?.model(path, registry, built)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rbms_core::method::TabularReport;
    use rbms_core::tabular::Unvisited;

    #[test]
    fn a_tabular_model_names_its_dataset_when_it_is_gone_or_changed() {
        let dir = tempfile::tempdir().unwrap();
        let (data, path) = (dir.path().join("d.csv"), dir.path().join("m.json"));
        let registry = Registry::builtin();
        let built = registry.build("mountain-car", Settings::new()).unwrap();
        let file = ModelFile {
            format: FORMAT.into(),
            domain: built.name.clone(),
            domain_config: built.settings.clone(),
            model_class: TABULAR_CLASS.into(),
            parameters: BTreeMap::new(),
            method: Method::MlTabular,
            fit: FitSection {
                report: FitReport::Tabular(TabularReport {
                    unvisited: Unvisited::Pessimistic,
                    visited_pairs: 1,
                    entries: 1,
                    memory_bytes: 1,
                    fit_seconds: None,
                }),
                data_hash: Some("0123456789abcdef".into()),
            },
            data: DataSource {
                path: data.display().to_string(),
                transitions: 1,
                episodes: 1,
            },
        };
        let e = crate::error_chain(&file.model(&path, &registry, &built).unwrap_err());
        let gone = format!(
            "{}: the tabular model is rebuilt from its dataset: {}: ",
            path.display(),
            data.display()
        );
        assert!(e.starts_with(&gone), "{e}");
        std::fs::write(&data, "other data\n").unwrap();
        let e = crate::error_chain(&file.model(&path, &registry, &built).unwrap_err());
        let changed = format!(
            "{}: the dataset {} has changed since the tabular model was fitted (hash {} != 0123456789abcdef)",
            path.display(),
            data.display(),
            file_hash(&data).unwrap()
        );
        assert_eq!(e, changed);
        // The recorded hash right, the data bad: the dataset's own error.
        let file = ModelFile {
            fit: FitSection {
                data_hash: Some(file_hash(&data).unwrap()),
                ..file.fit.clone()
            },
            ..file
        };
        let e = crate::error_chain(&file.model(&path, &registry, &built).unwrap_err());
        assert!(
            e.starts_with(&format!("{}: line 1: ", data.display())),
            "{e}"
        );
    }
}
