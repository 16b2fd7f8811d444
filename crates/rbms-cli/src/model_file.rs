//! The model file: JSON naming the domain, the model class, the parameters
//! by name, how they were fitted and from which data.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rbms_core::grid::Grid;
use rbms_core::tabular::{TabularModel, Unvisited};
use rbms_core::task::check_params;
use rbms_core::Domain;
use serde::{Deserialize, Serialize};

use crate::atomic::write_atomically;

pub const FORMAT: &str = "rbms-model/1";

/// The `model_class` of tabular model files.
pub const TABULAR_CLASS: &str = "tabular";

/// FNV-1a (64-bit) of a file's bytes, as 16 hex digits: identifies the
/// dataset a tabular model must be rebuilt from.
pub fn file_hash(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in &bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    Ok(format!("{h:016x}"))
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    pub format: String,
    pub domain: String,
    /// The effective domain config the model was fitted under.
    pub domain_config: serde_json::Value,
    pub model_class: String,
    /// Parameter values by name.
    pub parameters: BTreeMap<String, f64>,
    /// `ml`, `ml-trimmed`, `rbms`, ...
    pub method: String,
    /// Method-specific numbers (residual, evaluations, ...).
    pub fit: serde_json::Value,
    pub data: DataSource,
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
    #[error("{path}: unsupported format `{found}` (expected `{FORMAT}`)")]
    Format { path: PathBuf, found: String },
    #[error("{path}: the model is for domain `{found}`, not `{expected}`")]
    Domain {
        path: PathBuf,
        expected: String,
        found: String,
    },
    #[error("{path}: the model class is `{found}`, domain `{domain}` uses `{expected}`")]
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
    #[error("{path}: unknown parameter `{name}` for model class `{class}`")]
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
}

impl ModelFile {
    /// The file is of our format and was fitted for `domain` with the same
    /// action set (where the action set is a setting).
    fn check_domain(&self, path: &Path, domain: &dyn Domain) -> Result<(), ModelFileError> {
        let p = || path.to_path_buf();
        if self.format != FORMAT {
            return Err(ModelFileError::Format {
                path: p(),
                found: self.format.clone(),
            });
        }
        if self.domain != domain.name() {
            return Err(ModelFileError::Domain {
                path: p(),
                expected: domain.name().into(),
                found: self.domain.clone(),
            });
        }
        // A file without the setting was fitted under the default set.
        let key = crate::domains::ACTIONS_KEY;
        let fitted = match self.domain_config.get(key) {
            Some(v) => Some(v.clone()),
            None => crate::domains::default_setting(&self.domain, key).unwrap_or(None),
        };
        if let Some(fitted) = fitted {
            let fitted: Vec<f64> = serde_json::from_value(fitted)
                .map_err(|source| ModelFileError::Json { path: p(), source })?;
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

    /// The parameter vector in the class's order, checked against `domain`.
    pub fn theta(&self, path: &Path, domain: &dyn Domain) -> Result<Vec<f64>, ModelFileError> {
        let p = || path.to_path_buf();
        self.check_domain(path, domain)?;
        let class = domain.model_class();
        if self.model_class != class.name() {
            return Err(ModelFileError::Class {
                path: p(),
                domain: domain.name().into(),
                expected: class.name().into(),
                found: self.model_class.clone(),
            });
        }
        if let Some(name) = self
            .parameters
            .keys()
            .find(|k| !class.params().iter().any(|s| &s.name == *k))
        {
            return Err(ModelFileError::Extra {
                path: p(),
                name: name.clone(),
                class: class.name().into(),
            });
        }
        let theta = class
            .params()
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
        check_params(class, &theta)
            .map_err(|source| ModelFileError::Param { path: p(), source })?;
        Ok(theta)
    }

    /// Rebuild a tabular model from the dataset it was fitted on (the table
    /// itself is not stored: it is a deterministic function of the data).
    pub fn tabular(&self, path: &Path, domain: &dyn Domain, grid: &Grid) -> Result<TabularModel> {
        let p = || path.to_path_buf();
        self.check_domain(path, domain)?;
        let unvisited: Unvisited = serde_json::from_value(self.fit["unvisited"].clone())
            .map_err(|source| ModelFileError::Json { path: p(), source })?;
        let data_path = Path::new(&self.data.path);
        let hash = file_hash(data_path).with_context(|| {
            format!(
                "{}: the tabular model is rebuilt from its dataset",
                path.display()
            )
        })?;
        if self.fit["data_hash"].as_str() != Some(hash.as_str()) {
            anyhow::bail!(
                "{}: the dataset {} has changed since the tabular model was fitted (hash {} != {})",
                path.display(),
                data_path.display(),
                hash,
                self.fit["data_hash"]
            );
        }
        let data = crate::dataset_file::read(data_path, domain.task())?;
        Ok(TabularModel::fit(grid, domain.task(), &data, unvisited))
    }

    pub fn read(path: &Path) -> Result<Self, ModelFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|source| ModelFileError::Json {
            path: path.to_path_buf(),
            source,
        })
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomically(path, |w| {
            serde_json::to_writer_pretty(&mut *w, self)?;
            writeln!(w)?;
            Ok(())
        })
    }
}

/// Parameters by name, from a class's vector.
pub fn named(domain: &dyn Domain, theta: &[f64]) -> BTreeMap<String, f64> {
    domain
        .model_class()
        .params()
        .iter()
        .map(|s| s.name.clone())
        .zip(theta.iter().copied())
        .collect()
}
