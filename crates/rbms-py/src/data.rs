//! `rbms.Dataset`: logged transitions, from numpy arrays, CSV files or
//! Minari-style episodes (the last in the Python layer).

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyMapping};
use rbms_core::dataset::{Dataset, Transition};
use rbms_core::task::ACTION_COUNT_RANGE;

use crate::convert::{check_flags, rebuilder, Reduced};
use crate::domain::PyDomain;
use crate::errors::{deprecated, DataError, ModelFileError, RaiseAs};

/// Logged transitions ``(s, a, r, s', terminated, truncated)`` grouped in
/// episodes; ``a`` is an index into the domain's action values.
#[pyclass(name = "Dataset", module = "rbms._native", frozen)]
pub struct PyDataset {
    pub data: Arc<Dataset>,
    /// The CSV file it was read from: a tabular fit is saved against it.
    pub source: Option<SourceFile>,
    /// The domain it was collected from or read for, if any: the default
    /// of `to_csv`.
    domain: Option<Py<PyDomain>>,
}

/// A dataset file as it was when read: a tabular model saved against it
/// is rebuilt from it, so a file that has changed since must not be named.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceFile {
    /// The path as given (what reports show).
    pub path: PathBuf,
    /// The same file from the root, so a later change of working
    /// directory does not lose it.
    pub absolute: PathBuf,
    /// Its length and modification time (nanoseconds since the epoch)
    /// when read.
    stamp: (u64, u128),
}

impl SourceFile {
    /// `path` as it is now.
    pub fn now(path: PathBuf) -> PyResult<Self> {
        let error = |e: std::io::Error| DataError::new_err(format!("{}: {e}", path.display()));
        let absolute = std::fs::canonicalize(&path).map_err(error)?;
        let stamp = Self::stamp_of(&absolute).map_err(error)?;
        Ok(Self {
            path,
            absolute,
            stamp,
        })
    }

    fn stamp_of(path: &std::path::Path) -> std::io::Result<(u64, u128)> {
        let meta = std::fs::metadata(path)?;
        let modified = meta.modified()?;
        let since = modified.duration_since(std::time::UNIX_EPOCH);
        Ok((meta.len(), since.map_or(0, |d| d.as_nanos())))
    }

    /// Whether the file is still as it was (an error if it changed or is
    /// gone), for a model that will be rebuilt from it.
    pub fn unchanged(&self) -> PyResult<()> {
        match Self::stamp_of(&self.absolute) {
            Ok(stamp) if stamp == self.stamp => Ok(()),
            Ok(_) => Err(ModelFileError::new_err(format!(
                "{} was written to since it was read (its size or modification time differ), \
                 so a tabular model rebuilt from it might not be this one: read it again with \
                 Dataset.from_csv and fit again",
                self.absolute.display()
            ))),
            Err(e) => Err(ModelFileError::new_err(format!(
                "{}: {e} (a tabular model is rebuilt from its dataset file)",
                self.absolute.display()
            ))),
        }
    }
}

impl PyDataset {
    pub fn new(data: Dataset, source: Option<SourceFile>, domain: Option<Py<PyDomain>>) -> Self {
        Self {
            data: Arc::new(data),
            source,
            domain,
        }
    }

    /// The transitions checked against `domain`: the state dimension must
    /// match and every action index must exist there; data collected from
    /// or read for a domain must also have `domain`'s state names and
    /// action values, or an index would mean another action (as a CSV
    /// file's header and action declaration are checked).
    pub fn for_domain(&self, domain: &PyDomain) -> PyResult<Arc<Dataset>> {
        let join = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(", ");
        let task = domain.domain().task();
        let (d, actions) = (task.state_dim(), task.actions().len());
        let data = &self.data;
        if data.dim() != d {
            return Err(DataError::new_err(format!(
                "the dataset's states have {} dimensions, domain `{}` has {d}",
                data.dim(),
                domain.built.name
            )));
        }
        if let Some(own) = &self.domain {
            let own = own.get();
            let theirs = own.domain().task();
            let (names, values) = (&task.state_space().names, task.actions().values());
            let (own_names, own_values) = (&theirs.state_space().names, theirs.actions().values());
            let differ = if own_names != names {
                Some(("states", own_names.join(", "), names.join(", ")))
            } else if own_values != values {
                Some(("actions", join(own_values), join(values)))
            } else {
                None
            };
            if let Some((what, own_has, target_has)) = differ {
                return Err(DataError::new_err(format!(
                    "the dataset was collected from or read for domain `{}`, with {what} \
                     [{own_has}]; domain `{}` has {what} [{target_has}], so the data's action \
                     indices or states would mean other ones. Collect or read the data for this \
                     domain, or pass them to `Dataset.from_arrays(..., domain=)` with action values",
                    own.built.name, domain.built.name
                )));
            }
        }
        if data.action_count() == actions {
            return Ok(data.clone());
        }
        let mut out = Dataset::new(d, actions);
        for t in data.iter() {
            out.push(t).map_err(|e| {
                DataError::new_err(format!(
                    "domain `{}` has {actions} actions: {e}",
                    domain.built.name
                ))
            })?;
        }
        Ok(Arc::new(out))
    }
}

fn column<'py, T: numpy::Element + Copy>(
    name: &str,
    a: &Bound<'py, PyAny>,
    n: usize,
) -> PyResult<Vec<T>> {
    let a: PyReadonlyArray1<T> = a.extract().map_err(|_| {
        DataError::new_err(format!(
            "`{name}` must be a 1-D numpy array of {}",
            std::any::type_name::<T>()
        ))
    })?;
    if a.len()? != n {
        return Err(DataError::new_err(format!(
            "`{name}` has {} entries, observations have {n}",
            a.len()?
        )));
    }
    Ok(a.as_array().iter().copied().collect())
}

/// A flag column: booleans, or numbers that are all 0 or 1 (anything
/// else, strings and NaN included, would otherwise cast to `True`).
fn flags(name: &str, x: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<bool>> {
    let np = x.py().import("numpy")?;
    let array = np.call_method1("asarray", (x,))?;
    if let Err(kind) = check_flags(&np, &array)? {
        return Err(DataError::new_err(format!(
            "`{name}` must hold booleans (or 0/1), got dtype kind `{kind}` with other values"
        )));
    }
    column(name, &as_array(&array, "bool")?, n)
}

/// An integer column read as numbers first, so a fractional or non-finite
/// value is an error rather than truncated.
fn integers(name: &str, x: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<f64>> {
    let values: Vec<f64> = column(name, &as_floats(name, x)?, n)?;
    if let Some(i) = values
        .iter()
        .position(|v| !v.is_finite() || v.fract() != 0.0)
    {
        return Err(DataError::new_err(format!(
            "{name}[{i}] = {} is not an integer",
            values[i]
        )));
    }
    Ok(values)
}

fn matrix_rows(name: &str, a: &Bound<'_, PyAny>) -> PyResult<(usize, usize, Vec<f64>)> {
    let a: PyReadonlyArray2<f64> = a.extract().map_err(|_| {
        DataError::new_err(format!("`{name}` must be a 2-D float64 numpy array [N, d]"))
    })?;
    let shape = a.as_array().shape().to_vec();
    Ok((shape[0], shape[1], a.as_array().iter().copied().collect()))
}

/// `x` as a numpy array of `dtype`, so lists and other dtypes are accepted.
fn as_array<'py>(x: &Bound<'py, PyAny>, dtype: &str) -> PyResult<Bound<'py, PyAny>> {
    x.py()
        .import("numpy")?
        .call_method1("ascontiguousarray", (x, dtype))
}

/// `x` as a contiguous float64 array, if it holds real numbers (booleans,
/// integers or floats): a complex array would lose its imaginary part and
/// strings would be parsed, so both are errors naming the column.
fn as_floats<'py>(name: &str, x: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let array = x.py().import("numpy")?.call_method1("asarray", (x,))?;
    let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        return Err(DataError::new_err(format!(
            "`{name}` must hold real numbers, got dtype `{}`",
            array.getattr("dtype")?.str()?
        )));
    }
    as_array(&array, "float64")
}

/// How far a logged action may lie from an action value and still be it,
/// relative to the largest action magnitude: float32 logs of the values
/// (and six significant digits of text) match.
const ACTION_TOLERANCE: f64 = 1e-6;

/// The `actions` column read as indices into the action values: each an
/// integer below the most actions a task may have (a fractional index is
/// an error, never truncated).
fn action_indices(actions: &[f64]) -> PyResult<Vec<usize>> {
    let most = *ACTION_COUNT_RANGE.end();
    match actions
        .iter()
        .position(|&a| !(a.fract() == 0.0 && (0.0..most as f64).contains(&a)))
    {
        Some(i) => Err(DataError::new_err(format!(
            "actions[{i}] = {} is not an index into action_values (an integer from 0 to {}); \
             to pass the logged action values, give domain=",
            actions[i],
            most - 1
        ))),
        None => Ok(actions.iter().map(|&a| a as usize).collect()),
    }
}

/// The index of the action value within `tolerance` of `a`, the nearest.
fn value_index(values: &[f64], tolerance: f64, a: f64) -> Option<usize> {
    values
        .iter()
        .enumerate()
        .map(|(j, v)| (j, (a - v).abs()))
        .filter(|&(_, gap)| gap <= tolerance)
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .map(|(j, _)| j)
}

/// The `actions` column given with `domain=`: action values of the
/// domain's action set, as indices. For one release, `domain=` with
/// indices (what it meant before) still reads them, with a
/// `DeprecationWarning`: where some action is no action value but all are
/// indices, and where every action is both (then they are read as values,
/// which the warning says). `caller` names the constructor called.
fn action_values_as_indices(
    py: Python<'_>,
    actions: &[f64],
    domain: &PyDomain,
    caller: &str,
) -> PyResult<Vec<usize>> {
    let values = domain.domain().task().actions().values();
    let name = &domain.built.name;
    let indices = action_indices(actions)
        .ok()
        .filter(|i| i.iter().all(|&a| a < values.len()));
    let scale = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let tolerance = ACTION_TOLERANCE * scale.max(f64::MIN_POSITIVE);
    let matched: Vec<Option<usize>> = actions
        .iter()
        .map(|&a| value_index(values, tolerance, a))
        .collect();
    let Some(i) = matched.iter().position(Option::is_none) else {
        let matched: Vec<usize> = matched.into_iter().flatten().collect();
        if indices.as_ref().is_some_and(|i| *i != matched) {
            deprecated(
                py,
                &format!(
                    "{caller}: every action is both one of domain `{name}`'s action values {values:?} \
                     and an index into them; they are read as action values, as domain= means now \
                     (pass indices without domain=)"
                ),
            )?;
        }
        return Ok(matched);
    };
    if let Some(indices) = indices {
        deprecated(
            py,
            &format!(
                "{caller}: actions[{i}] = {} is not one of domain `{name}`'s action values {values:?}; \
                 with domain=, actions are action values: read as indices into action_values for now, \
                 an error in the next release (pass indices without domain=)",
                actions[i]
            ),
        )?;
        return Ok(indices);
    }
    Err(DataError::new_err(format!(
        "actions[{i}] = {} is not one of domain `{name}`'s action values {values:?} \
         (with domain=, actions are action values; without it, indices into action_values)",
        actions[i]
    )))
}

/// The columns `Dataset.from_arrays` takes, as given.
struct Columns<'a, 'py> {
    observations: &'a Bound<'py, PyAny>,
    actions: &'a Bound<'py, PyAny>,
    rewards: &'a Bound<'py, PyAny>,
    next_observations: &'a Bound<'py, PyAny>,
    terminated: &'a Bound<'py, PyAny>,
    truncated: &'a Bound<'py, PyAny>,
    episode_ids: Option<&'a Bound<'py, PyAny>>,
    /// Each transition's step; by default each episode's rows are
    /// numbered from 0.
    steps: Option<&'a Bound<'py, PyAny>>,
    /// Without a domain, the number of actions; by default one more than
    /// the largest index (at least 2).
    action_count: Option<usize>,
}

impl PyDataset {
    /// A dataset from `columns`, for `domain` if given (`caller`, the
    /// constructor called, is named in its warnings).
    fn from_columns(
        columns: Columns<'_, '_>,
        domain: Option<Bound<'_, PyDomain>>,
        caller: &str,
    ) -> PyResult<Self> {
        let Columns {
            observations,
            actions,
            rewards,
            next_observations,
            terminated,
            truncated,
            episode_ids,
            steps,
            action_count,
        } = columns;
        let (n, d, states) =
            matrix_rows("observations", &as_floats("observations", observations)?)?;
        let (n2, d2, next) = matrix_rows(
            "next_observations",
            &as_floats("next_observations", next_observations)?,
        )?;
        if (n2, d2) != (n, d) {
            return Err(DataError::new_err(format!(
                "`next_observations` has shape ({n2}, {d2}), observations ({n}, {d})"
            )));
        }
        let actions: Vec<f64> = column("actions", &as_floats("actions", actions)?, n)?;
        let (actions, count) = match &domain {
            Some(dom) => (
                action_values_as_indices(dom.py(), &actions, dom.get(), caller)?,
                dom.get().domain().task().actions().len(),
            ),
            None => {
                let indices = action_indices(&actions)?;
                let count = action_count
                    .unwrap_or_else(|| (indices.iter().copied().max().unwrap_or(0) + 1).max(2));
                (indices, count)
            }
        };
        let rewards: Vec<f64> = column("rewards", &as_floats("rewards", rewards)?, n)?;
        let terminated = flags("terminated", terminated, n)?;
        let truncated = flags("truncated", truncated, n)?;
        let episodes: Option<Vec<i64>> = episode_ids
            .map(|e| integers("episode_ids", e, n).map(|v| v.iter().map(|&x| x as i64).collect()))
            .transpose()?;
        let steps: Option<Vec<u32>> = steps
            .map(|s| {
                integers("steps", s, n)?
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| {
                        u32::try_from(x as i64).map_err(|_| {
                            DataError::new_err(format!("steps[{i}] = {x} is out of range"))
                        })
                    })
                    .collect()
            })
            .transpose()?;
        let mut data = Dataset::new(d, count);
        // Without ids, a new episode starts after each end flag.
        let mut episode = 0i64;
        // Each id's next step, so interleaved episodes count their own
        // steps; the id of the row before (and its next step) needs no lookup.
        let mut next_step: HashMap<u32, u32> = HashMap::new();
        let mut current: Option<(u32, u32)> = None;
        for i in 0..n {
            let id = match &episodes {
                Some(ids) => ids[i],
                None => episode,
            };
            let id = u32::try_from(id).map_err(|_| {
                DataError::new_err(format!("episode_ids[{i}] = {id} is out of range"))
            })?;
            let counted = match current {
                Some((c, s)) if c == id => s,
                _ => {
                    if let Some((c, s)) = current {
                        next_step.insert(c, s);
                    }
                    next_step.get(&id).copied().unwrap_or(0)
                }
            };
            let step = steps.as_ref().map_or(counted, |s| s[i]);
            data.push(Transition {
                episode: id,
                step,
                state: &states[i * d..(i + 1) * d],
                action: actions[i],
                reward: rewards[i],
                next_state: &next[i * d..(i + 1) * d],
                terminated: terminated[i],
                truncated: truncated[i],
            })
            .raise_as::<DataError>()?;
            current = Some((id, counted + 1));
            if episodes.is_none() && (terminated[i] || truncated[i]) {
                episode += 1;
            }
        }
        Ok(Self::new(data, None, domain.map(Bound::unbind)))
    }
}

#[pymethods]
impl PyDataset {
    /// From arrays: ``observations[N, d]``, ``actions[N]``, ``rewards[N]``,
    /// ``next_observations[N, d]``, ``terminated[N]``, ``truncated[N]``, and
    /// ``episode_ids[N]`` (default: a new episode after every terminated or
    /// truncated transition). Episodes' rows may interleave, but a row of
    /// an episode after its terminated or truncated one is refused (two
    /// logs numbered from 0, concatenated: renumber one).
    ///
    /// With ``domain``, ``actions`` are the logged action *values*, each one
    /// of the domain's :attr:`Domain.action_values` (to within a millionth
    /// of the largest action magnitude, so float32 logs match); without it,
    /// they are indices into the action values. Bad columns are
    /// :class:`rbms.DataError` naming the column and the row.
    #[staticmethod]
    #[pyo3(signature = (observations, actions, rewards, next_observations, terminated, truncated, episode_ids=None, domain=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        observations: &Bound<'_, PyAny>,
        actions: &Bound<'_, PyAny>,
        rewards: &Bound<'_, PyAny>,
        next_observations: &Bound<'_, PyAny>,
        terminated: &Bound<'_, PyAny>,
        truncated: &Bound<'_, PyAny>,
        episode_ids: Option<&Bound<'_, PyAny>>,
        domain: Option<Bound<'_, PyDomain>>,
    ) -> PyResult<Self> {
        let columns = Columns {
            observations,
            actions,
            rewards,
            next_observations,
            terminated,
            truncated,
            episode_ids,
            steps: None,
            action_count: None,
        };
        Self::from_columns(columns, domain, "Dataset.from_arrays")
    }

    /// From Minari-style episodes: an iterable of mappings with
    /// ``observations[T+1, d]``, ``actions[T]``, ``rewards[T]``,
    /// ``terminations[T]`` and ``truncations[T]`` (duck-typed: any object
    /// indexable by those keys whose values numpy can read). ``actions`` and
    /// ``domain`` are as for :meth:`from_arrays`.
    #[staticmethod]
    #[pyo3(signature = (episodes, domain=None))]
    fn from_episodes(
        py: Python<'_>,
        episodes: &Bound<'_, PyAny>,
        domain: Option<Bound<'_, PyDomain>>,
    ) -> PyResult<Self> {
        let np = py.import("numpy")?;
        let columns = [
            "observations",
            "next_observations",
            "actions",
            "rewards",
            "terminated",
            "truncated",
            "episode_ids",
        ];
        // Iterating one episode would go over its keys.
        if episodes.downcast::<PyMapping>().is_ok() || episodes.get_item("observations").is_ok() {
            return Err(DataError::new_err(
                "episodes: expected an iterable of episodes (a list, say), got one mapping; \
                 to read a single episode, pass [episode]",
            ));
        }
        let mut parts: Vec<Vec<Bound<'_, PyAny>>> = vec![Vec::new(); columns.len()];
        for (i, ep) in episodes.try_iter()?.enumerate() {
            let ep = ep?;
            let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
                let v = ep
                    .get_item(key)
                    .map_err(|_| DataError::new_err(format!("episode {i} has no `{key}`")))?;
                np.call_method1("asarray", (v,))
            };
            let obs = get("observations")?;
            let actions = get("actions")?;
            let t: usize = actions.len()?;
            let shape: Vec<usize> = obs.getattr("shape")?.extract()?;
            if shape.len() != 2 || shape[0] != t + 1 {
                return Err(DataError::new_err(format!(
                    "episode {i}: observations have shape {shape:?}, expected ({}, d) for {t} actions",
                    t + 1
                )));
            }
            let slice = |a: Option<usize>, b: Option<usize>| {
                pyo3::types::PySlice::new(
                    py,
                    a.unwrap_or(0) as isize,
                    b.map_or(isize::MAX, |b| b as isize),
                    1,
                )
            };
            parts[0].push(obs.get_item(slice(None, Some(t)))?);
            parts[1].push(obs.get_item(slice(Some(1), None))?);
            parts[2].push(actions);
            for (k, key) in [(3, "rewards"), (4, "terminations"), (5, "truncations")] {
                let v = get(key)?;
                if v.len()? != t {
                    return Err(DataError::new_err(format!(
                        "episode {i}: `{key}` has {} entries, actions have {t}",
                        v.len()?
                    )));
                }
                parts[k].push(v);
            }
            parts[6].push(np.call_method1("full", (t, i))?);
        }
        if parts[0].is_empty() {
            return Err(DataError::new_err("no episodes"));
        }
        let cat = |k: usize| np.call_method1("concatenate", (parts[k].clone(),));
        let columns = Columns {
            observations: &cat(0)?,
            next_observations: &cat(1)?,
            actions: &cat(2)?,
            rewards: &cat(3)?,
            terminated: &cat(4)?,
            truncated: &cat(5)?,
            episode_ids: Some(&cat(6)?),
            steps: None,
            action_count: None,
        };
        Self::from_columns(columns, domain, "Dataset.from_episodes")
    }

    /// Read the command line's CSV format for ``domain`` (errors name the
    /// file, the line and the field).
    #[staticmethod]
    fn from_csv(py: Python<'_>, path: PathBuf, domain: Bound<'_, PyDomain>) -> PyResult<Self> {
        let task = domain.get().domain().task();
        // Stamped before reading: a change during the read shows later.
        let source = SourceFile::now(path)?;
        let data = py
            .allow_threads(|| rbms_io::dataset_file::read(&source.path, task))
            .raise_as::<DataError>()?;
        Ok(Self::new(data, Some(source), Some(domain.unbind())))
    }

    /// Write the command line's CSV format to ``path``, with the column
    /// names of ``domain`` (by default the domain the data were collected
    /// from or read for).
    #[pyo3(signature = (path, domain=None))]
    fn to_csv(
        &self,
        py: Python<'_>,
        path: PathBuf,
        domain: Option<Bound<'_, PyDomain>>,
    ) -> PyResult<()> {
        let domain =
            match (domain, &self.domain) {
                (Some(d), _) => d,
                (None, Some(d)) => d.bind(py).clone(),
                (None, None) => return Err(DataError::new_err(
                    "to_csv needs domain=: these data were not collected from or read for a domain",
                )),
            };
        let domain = domain.get();
        let data = self.for_domain(domain)?;
        let task = domain.domain().task();
        py.allow_threads(|| rbms_io::dataset_file::write(&path, task, &data))
            .raise_as::<DataError>()
    }

    /// The columns as numpy arrays: ``observations``, ``actions`` (indices),
    /// ``rewards``, ``next_observations``, ``terminated``, ``truncated``,
    /// ``episode_ids`` and ``steps``.
    fn to_arrays<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let data = &self.data;
        let (n, d) = (data.len(), data.dim());
        let out = PyDict::new(py);
        let ints = |f: &dyn Fn(Transition<'_>) -> i64| -> Vec<i64> { data.iter().map(f).collect() };
        let bools =
            |f: &dyn Fn(Transition<'_>) -> bool| -> Vec<bool> { data.iter().map(f).collect() };
        out.set_item(
            "observations",
            PyArray1::from_slice(py, data.states()).reshape([n, d])?,
        )?;
        out.set_item(
            "actions",
            PyArray1::from_vec(py, ints(&|t| t.action as i64)),
        )?;
        out.set_item(
            "rewards",
            PyArray1::from_vec(py, data.iter().map(|t| t.reward).collect()),
        )?;
        out.set_item(
            "next_observations",
            PyArray1::from_slice(py, data.next_states()).reshape([n, d])?,
        )?;
        out.set_item(
            "terminated",
            PyArray1::from_vec(py, bools(&|t| t.terminated)),
        )?;
        out.set_item("truncated", PyArray1::from_vec(py, bools(&|t| t.truncated)))?;
        out.set_item(
            "episode_ids",
            PyArray1::from_vec(py, ints(&|t| t.episode as i64)),
        )?;
        out.set_item("steps", PyArray1::from_vec(py, ints(&|t| t.step as i64)))?;
        Ok(out)
    }

    /// Pickling: the columns (steps and the number of actions included),
    /// the file read and the domain, checked again when unpickled.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Reduced<'py, (Bound<'py, PyDict>,)>> {
        let state = self.to_arrays(py)?;
        state.set_item("action_count", self.data.action_count())?;
        let source = self
            .source
            .as_ref()
            .map(|s| (&s.path, &s.absolute, s.stamp.0, s.stamp.1));
        state.set_item("source", source)?;
        state.set_item("domain", self.domain.as_ref().map(|d| d.clone_ref(py)))?;
        Ok((rebuilder(py, "_dataset_from_state")?, (state,)))
    }

    /// Transitions.
    fn __len__(&self) -> usize {
        self.data.len()
    }

    /// The number of episodes (distinct episode ids).
    #[getter]
    fn episodes(&self) -> usize {
        self.data.episode_count()
    }

    /// The state dimension.
    #[getter]
    fn dim(&self) -> usize {
        self.data.dim()
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset({} transitions, {} episodes, dim {})",
            self.data.len(),
            self.data.episode_count(),
            self.data.dim()
        )
    }
}

/// A pickled dataset back (see `Dataset.__reduce__`), validated as
/// `Dataset.from_arrays` validates its arrays.
#[pyfunction]
pub fn _dataset_from_state(state: &Bound<'_, PyDict>) -> PyResult<PyDataset> {
    let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
        state
            .get_item(key)?
            .ok_or_else(|| DataError::new_err(format!("a pickled dataset without `{key}`")))
    };
    let columns = Columns {
        observations: &get("observations")?,
        actions: &get("actions")?,
        rewards: &get("rewards")?,
        next_observations: &get("next_observations")?,
        terminated: &get("terminated")?,
        truncated: &get("truncated")?,
        episode_ids: Some(&get("episode_ids")?),
        steps: Some(&get("steps")?),
        action_count: Some(get("action_count")?.extract()?),
    };
    let mut data = PyDataset::from_columns(columns, None, "pickle")?;
    let source: Option<(PathBuf, PathBuf, u64, u128)> = get("source")?.extract()?;
    data.source = source.map(|(path, absolute, len, modified)| SourceFile {
        path,
        absolute,
        stamp: (len, modified),
    });
    data.domain = get("domain")?.extract()?;
    Ok(data)
}
