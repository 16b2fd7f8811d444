//! Fitting, estimating and evaluating: `rbms.fit`, `rbms.mfmc`,
//! `Domain.collect`, `Domain.evaluate`, `rbms.load_fit`, and the stepwise
//! `Simulation` behind the Gymnasium environments.

use numpy::PyArray1;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rbms_core::domains::registry::Registry;
use rbms_core::method::{
    self, Fit, FitReport, Method, MethodSettings, MfmcReport, MfmcSettings, Model, NamedSettings,
    DEFAULT_BOOTSTRAP, DEFAULT_ROLLOUTS,
};
use rbms_core::rng::{rng_for, SimRng, Stream};
use rbms_io::model_file::{DataSource, ModelFile};
use serde_json::Value;
use std::path::PathBuf;

use crate::convert::{
    finite, given, integer, integer_or_none, kwargs_to_map, rebuilder, to_py, wide_int,
    wide_int_or_none, Reduced,
};
use crate::data::{PyDataset, SourceFile};
use crate::domain::PyDomain;
use crate::errors::{
    deprecated, fit_warning, method_error, MethodError, ModelFileError, RaiseAs, SettingsError,
};

/// A fitted model of one domain: the answer of :func:`fit` or
/// :func:`load_fit`, which :meth:`Domain.evaluate`, :func:`mfmc` and
/// :func:`compare` plan.
#[pyclass(name = "Fit", module = "rbms._native", frozen)]
pub struct PyFit {
    fit: Fit,
    domain: Py<PyDomain>,
    data: DataSource,
    /// The dataset file as it was when read, which a tabular model is
    /// saved against (`None` for data not read from a file).
    source: Option<SourceFile>,
}

/// The model a call should plan: a `Fit` of this domain, or `"true"`.
fn model_of(domain: &Bound<'_, PyDomain>, fit: &Bound<'_, PyAny>) -> PyResult<Model> {
    if let Ok(s) = fit.extract::<String>() {
        return match s.as_str() {
            "true" => Ok(Model::TrueModel),
            _ => Err(MethodError::new_err(format!(
                "expected a Fit or \"true\", got {s:?}"
            ))),
        };
    }
    let fit = fit
        .downcast::<PyFit>()
        .map_err(|_| MethodError::new_err("expected a Fit or \"true\""))?
        .get();
    if !fit.domain.bind(domain.py()).is(domain) {
        let theirs = fit.domain.get();
        let ours = domain.get();
        // The class a fit's parameters belong to: the policy class for a
        // policy search's answer, else the model class.
        let class = |d: &PyDomain| match fit.fit.model {
            Model::Policy(_) => (
                "policy class",
                d.domain()
                    .policy_class()
                    .map_or("none".to_string(), |p| p.name().to_string()),
            ),
            _ => ("class", d.domain().model_class().name().to_string()),
        };
        let ((kind, their_class), (_, our_class)) = (class(theirs), class(ours));
        if theirs.built.name != ours.built.name || their_class != our_class {
            return Err(MethodError::new_err(format!(
                "the fit is for domain `{}` ({kind} `{their_class}`), not `{}` ({kind} `{our_class}`)",
                theirs.built.name, ours.built.name
            )));
        }
    }
    Ok(fit.fit.model.clone())
}

/// Fit ``method`` on ``data``: a :class:`Fit`.
///
/// ``method`` is ``ml``, ``ml-trimmed``, ``rbms``, ``rbms-safe``,
/// ``rbms-ps`` or ``ml-tabular`` (or an alias); ``seed`` drives ML's
/// starts, RBMS's restarts and the MFMC start states. The keyword settings
/// are the command line's (:func:`fit_settings` lists them; an unknown or
/// bad one is a :class:`rbms.SettingsError` naming it). RBMS's ``accept``
/// is ``"guarded"`` (ML's fit unless the class misses structure in the
/// data, the bootstrap is confident of the gain, and model-corrected MFMC
/// confirms it; ``fit.report["selection"]`` says why and
/// ``fit.report["lack_of_fit"]`` how well the class fits) unless set to
/// ``"confident"`` (the bootstrap alone), ``"always"`` (the paper's rule)
/// or ``"margin"`` (needs ``lipschitz``). ``rbms-ps`` searches the domain's
/// policy class; its answer is the policy (:attr:`Fit.is_policy`) or, when
/// the rule rejects it, ML's model.
#[pyfunction]
#[pyo3(signature = (domain, data, method="ml", seed=0, **settings))]
pub fn fit(
    py: Python<'_>,
    domain: Bound<'_, PyDomain>,
    data: PyRef<'_, PyDataset>,
    method: &str,
    #[pyo3(from_py_with = wide_int)] seed: i128,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyFit> {
    let seed = integer("seed", seed, 0)?;
    let mut fits = fit_each(py, domain, data, &[method], seed, settings)?;
    Ok(fits.remove(0))
}

/// Fit each of ``methods`` on ``data`` with one ``seed`` and one set of
/// keyword settings: a dict from each method, by the name given (an alias
/// too; :attr:`Fit.method` is the canonical name), to its :class:`Fit`,
/// each the one :func:`fit` gives. The work the methods share
/// is done once: ML's fit (ML itself, RBMS's start and baseline, policy
/// search's baseline), MFMC's index of the data, and RBMS's search
/// (``rbms`` and ``rbms-safe`` judge the same one), so
/// ``fit_methods(d, data, ["ml", "rbms", "rbms-safe"])`` costs about one
/// RBMS fit. A method named twice (or by an alias) is a
/// :class:`rbms.SettingsError`.
#[pyfunction]
#[pyo3(signature = (domain, data, methods, seed=0, **settings))]
pub fn fit_methods<'py>(
    py: Python<'py>,
    domain: Bound<'py, PyDomain>,
    data: PyRef<'_, PyDataset>,
    methods: Vec<String>,
    #[pyo3(from_py_with = wide_int)] seed: i128,
    settings: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let seed = integer("seed", seed, 0)?;
    let names: Vec<&str> = methods.iter().map(String::as_str).collect();
    let out = PyDict::new(py);
    let fits = fit_each(py, domain, data, &names, seed, settings)?;
    for (name, fit) in names.iter().zip(fits) {
        out.set_item(name, fit)?;
    }
    Ok(out)
}

/// The methods named, fitted over one core `Learner` (so their shared
/// work is done once), in order.
fn fit_each(
    py: Python<'_>,
    domain: Bound<'_, PyDomain>,
    data: PyRef<'_, PyDataset>,
    methods: &[&str],
    seed: u64,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<PyFit>> {
    let mut parsed: Vec<Method> = Vec::with_capacity(methods.len());
    for name in methods {
        let method = Method::parse(name).raise_as::<SettingsError>()?;
        if !method.learns() {
            return Err(SettingsError::new_err(
                "method true-model learns nothing; pass \"true\" to evaluate or mfmc instead",
            ));
        }
        if parsed.contains(&method) {
            return Err(SettingsError::new_err(format!(
                "method {} is named twice (as `{name}`)",
                method.name()
            )));
        }
        parsed.push(method);
    }
    let method_settings =
        MethodSettings::from_named(kwargs_to_map(settings)?).raise_as::<SettingsError>()?;
    let d = domain.get();
    let set = data.for_domain(d)?;
    let fitted = d.guard.run(py, || {
        let learner = method::Learner::new(d.domain(), &set);
        parsed
            .iter()
            .map(|&m| learner.fit(m, &method_settings, seed, d.guard.as_ref()))
            .collect::<Result<Vec<Fit>, _>>()
    })?;
    let fitted = fitted.map_err(method_error)?;
    // Methods that share ML's fit share its warning: given once.
    let mut warned: Vec<String> = Vec::new();
    for w in fitted.iter().filter_map(|f| f.report.warning()) {
        if !warned.contains(&w) {
            fit_warning(py, &w)?;
            warned.push(w);
        }
    }
    let described = DataSource {
        path: data
            .source
            .as_ref()
            .map_or_else(|| "<arrays>".into(), |s| s.path.display().to_string()),
        transitions: set.len(),
        episodes: set.episode_count(),
    };
    Ok(fitted
        .into_iter()
        .map(|fit| PyFit {
            data: described.clone(),
            source: data.source.clone(),
            fit,
            domain: domain.clone().unbind(),
        })
        .collect())
}

/// The fit in the model (or policy) file at ``path``, written by
/// :meth:`Fit.save` or ``rbms fit``, checked against ``domain`` (its name,
/// class, action set and parameter box).
#[pyfunction]
pub fn load_fit(py: Python<'_>, path: PathBuf, domain: Bound<'_, PyDomain>) -> PyResult<PyFit> {
    let file = ModelFile::read(&path).raise_as::<ModelFileError>()?;
    PyFit::of_file(py, &file, &path, domain)
}

/// A pickled fit back (see `Fit.__reduce__`): its model file's JSON,
/// checked against `domain` as :func:`load_fit` checks a file.
#[pyfunction]
pub fn _fit_from_model_file(
    py: Python<'_>,
    json: &str,
    domain: Bound<'_, PyDomain>,
) -> PyResult<PyFit> {
    let file: ModelFile = serde_json::from_str(json)
        .map_err(|e| ModelFileError::new_err(format!("a pickled fit: {e}")))?;
    PyFit::of_file(py, &file, std::path::Path::new("<pickled fit>"), domain)
}

impl PyFit {
    /// The fit a model file (read from `path`) describes, checked against
    /// `domain`; a tabular model is rebuilt from its dataset file.
    fn of_file(
        py: Python<'_>,
        file: &ModelFile,
        path: &std::path::Path,
        domain: Bound<'_, PyDomain>,
    ) -> PyResult<Self> {
        let d = domain.get();
        let model = d
            .guard
            .run(py, || file.model(path, &Registry::builtin(), &d.built))?
            .raise_as::<ModelFileError>()?;
        let mut data = file.data.clone();
        // A tabular model was just rebuilt from its dataset, named relative
        // to the model file: kept by the path it was found at, as it is now.
        let source = match model {
            Model::Tabular(_) => {
                let found = SourceFile::now(file.dataset_path(path))?;
                data.path = found.path.display().to_string();
                Some(found)
            }
            _ => None,
        };
        Ok(PyFit {
            fit: Fit {
                method: file.method,
                model,
                report: file.fit.report.clone(),
            },
            data,
            source,
            domain: domain.unbind(),
        })
    }

    /// This fit of `domain` (the same one, or a copy of it).
    fn with_domain(&self, domain: Py<PyDomain>) -> Self {
        PyFit {
            fit: self.fit.clone(),
            domain,
            data: self.data.clone(),
            source: self.source.clone(),
        }
    }

    /// The fit as a model file (what :meth:`Fit.save` writes).
    fn model_file(&self) -> PyResult<ModelFile> {
        let mut data = self.data.clone();
        if matches!(self.fit.model, Model::Tabular(_)) {
            // The file records the dataset's hash as it is now, which must
            // be the data the table was counted from, and where it is.
            let source = self.source.as_ref().ok_or_else(|| {
                ModelFileError::new_err(
                    "a tabular model is saved against its dataset file: read the data with \
                     Dataset.from_csv",
                )
            })?;
            source.unchanged()?;
            data.path = source.absolute.display().to_string();
        }
        ModelFile::of_fit(
            &self.domain.get().built,
            &self.fit,
            self.fit.report.clone(),
            data,
        )
        .raise_as::<ModelFileError>()
    }
}

#[pymethods]
impl PyFit {
    /// The method's canonical name.
    #[getter]
    fn method(&self) -> &'static str {
        self.fit.method.name()
    }

    /// Parameters by name: the model class's, or the policy class's for a
    /// policy-search answer (``None`` for a tabular model).
    #[getter]
    fn theta(&self) -> Option<std::collections::BTreeMap<String, f64>> {
        // A fit always belongs to its domain, which has the class it names.
        self.fit
            .model
            .named_theta(self.domain.get().domain())
            .ok()
            .flatten()
    }

    /// Whether the answer is a directly parameterised policy (``rbms-ps``
    /// whose policy was accepted) rather than a model.
    #[getter]
    fn is_policy(&self) -> bool {
        matches!(self.fit.model, Model::Policy(_))
    }

    /// RBMS's search: one dict per evaluated point (``start``, ``theta``,
    /// ``J``: the MFMC estimate, ``None`` where planning failed); empty for
    /// other methods.
    #[getter]
    fn trace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        match &self.fit.report {
            FitReport::Rbms(r) => to_py(py, &r.trace)?
                .downcast_into::<PyList>()
                .map_err(Into::into),
            _ => Ok(PyList::empty(py)),
        }
    }

    /// The fit's report as a dict (the model file's ``fit`` section).
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.fit.report)
    }

    /// Write the command line's model file (JSON) to ``path``. A tabular
    /// model is rebuilt from its dataset file when loaded, so its data must
    /// come from :meth:`Dataset.from_csv`.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let file = self.model_file()?;
        py.allow_threads(|| file.write(&path).raise_as::<ModelFileError>())
    }

    /// Pickling: the model file :meth:`save` would write, and the domain;
    /// unpickling checks it against the domain as :func:`load_fit` does.
    /// A tabular model is refused: its table is rebuilt from its dataset
    /// file, which the unpickling process may not see as it was fitted.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Reduced<'py, (String, Py<PyDomain>)>> {
        if matches!(self.fit.model, Model::Tabular(_)) {
            return Err(ModelFileError::new_err(
                "a tabular fit cannot be pickled: its table is rebuilt from its dataset file, \
                 which another process may not see as it was fitted; pickle the Dataset and fit \
                 it where it is needed",
            ));
        }
        let json = serde_json::to_string(&self.model_file()?)
            .map_err(|e| PyRuntimeError::new_err(format!("internal error in rbms: {e}")))?;
        Ok((
            rebuilder(py, "_fit_from_model_file")?,
            (json, self.domain.clone_ref(py)),
        ))
    }

    /// A copy sharing the domain.
    fn __copy__(&self, py: Python<'_>) -> Self {
        self.with_domain(self.domain.clone_ref(py))
    }

    /// A copy whose domain is the deep copy's copy of this one's (made
    /// once per deep copy, so a domain and its fits stay together). Unlike
    /// a pickle, it needs no file: a tabular fit copies too.
    fn __deepcopy__(&self, py: Python<'_>, memo: &Bound<'_, PyAny>) -> PyResult<Self> {
        let domain = py
            .import("copy")?
            .call_method1("deepcopy", (self.domain.clone_ref(py), memo))?
            .extract()?;
        Ok(self.with_domain(domain))
    }

    fn __repr__(&self) -> String {
        match self.theta() {
            Some(t) => format!("Fit(method={:?}, theta={t:?})", self.fit.method.name()),
            None => format!("Fit(method={:?})", self.fit.method.name()),
        }
    }
}

/// A policy's mean return on the true system (:meth:`Domain.evaluate`).
#[pyclass(name = "Evaluation", module = "rbms._native", frozen)]
pub struct PyEvaluation {
    /// The mean return over the rollouts.
    #[pyo3(get)]
    mean: f64,
    /// Its standard error.
    #[pyo3(get)]
    stderr: f64,
    /// The number of rollouts.
    #[pyo3(get)]
    rollouts: usize,
    returns: Vec<f64>,
    /// The mean number of steps per rollout.
    #[pyo3(get)]
    mean_steps: f64,
}

#[pymethods]
impl PyEvaluation {
    /// Each rollout's return, in rollout order (float64).
    #[getter]
    fn returns<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.returns)
    }

    fn __repr__(&self) -> String {
        format!(
            "Evaluation(mean={:.3}, stderr={:.3}, rollouts={})",
            self.mean, self.stderr, self.rollouts
        )
    }
}

/// An MFMC estimate of a policy's return from logged data (:func:`mfmc`).
#[pyclass(name = "MfmcEstimate", module = "rbms._native", frozen)]
pub struct PyMfmc {
    /// The mean of the artificial episodes' returns.
    #[pyo3(get)]
    mean: f64,
    /// Its standard error over the artificial episodes.
    #[pyo3(get)]
    stderr: f64,
    returns: Vec<f64>,
    /// The mean distance of a matched step.
    #[pyo3(get)]
    mean_match_distance: f64,
    /// The largest distance of a matched step.
    #[pyo3(get)]
    max_match_distance: f64,
    /// The logged transitions the artificial episodes consumed.
    #[pyo3(get)]
    transitions_used: usize,
    /// The artificial episodes filled pessimistically when the data ran out.
    #[pyo3(get)]
    exhausted_episodes: usize,
    /// The data's sparsity ``alpha_pT`` (with ``sparsity_probes > 0``).
    #[pyo3(get)]
    alpha_pt: Option<f64>,
    /// ``(lo, hi)``, the bootstrap interval (with ``bootstrap > 0``).
    #[pyo3(get)]
    interval: Option<(f64, f64)>,
    /// ``C * alpha_pT`` (with ``lipschitz``).
    #[pyo3(get)]
    bias_bound: Option<f64>,
    /// The fewest logged transitions any action can be matched to.
    #[pyo3(get)]
    smallest_pool: usize,
    /// ``p * T``: what ``p`` full-horizon episodes need in every pool; with
    /// fewer the estimate cannot show whether a policy lasts the horizon.
    #[pyo3(get)]
    full_horizon_need: usize,
}

impl From<MfmcReport> for PyMfmc {
    fn from(report: MfmcReport) -> Self {
        let e = report.estimate;
        Self {
            mean: e.mean_return,
            stderr: e.standard_error,
            returns: e.returns,
            mean_match_distance: e.mean_match_distance,
            max_match_distance: e.max_match_distance,
            transitions_used: e.transitions_used,
            exhausted_episodes: e.exhausted_episodes,
            alpha_pt: report.sparsity_alpha_pt,
            interval: report.interval.map(|i| (i.lo, i.hi)),
            bias_bound: report.bias_bound,
            smallest_pool: report.smallest_pool,
            full_horizon_need: report.full_horizon_need,
        }
    }
}

#[pymethods]
impl PyMfmc {
    /// Each artificial episode's return, in episode order (float64).
    #[getter]
    fn returns<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.returns)
    }

    fn __repr__(&self) -> String {
        format!(
            "MfmcEstimate(mean={:.3}, stderr={:.3}, interval={:?})",
            self.mean, self.stderr, self.interval
        )
    }
}

/// Two policies estimated on the same data, start states and resamples
/// (:func:`compare`).
#[pyclass(name = "Comparison", module = "rbms._native", frozen, get_all)]
pub struct PyComparison {
    /// The first policy's estimate.
    first: Py<PyMfmc>,
    /// The second policy's estimate.
    second: Py<PyMfmc>,
    /// ``J(first) - J(second)`` on the same start states.
    difference: f64,
    /// ``(lo, hi)``, its paired bootstrap interval (with ``bootstrap > 0``).
    difference_interval: Option<(f64, f64)>,
}

#[pymethods]
impl PyComparison {
    fn __repr__(&self) -> String {
        format!(
            "Comparison(difference={:.3}, interval={:?})",
            self.difference, self.difference_interval
        )
    }
}

/// The number of MFMC episodes ``p``, given as ``episodes_p`` or by its
/// deprecated name ``episodes`` (with a `DeprecationWarning`).
fn episodes_p(
    py: Python<'_>,
    episodes_p: Option<i128>,
    episodes: Option<i128>,
) -> PyResult<Option<usize>> {
    let episodes_p = integer_or_none("episodes_p", episodes_p)?;
    let episodes = integer_or_none("episodes", episodes)?;
    match (episodes_p, episodes) {
        (Some(_), Some(_)) => Err(SettingsError::new_err(
            "give episodes_p only: episodes is its deprecated name",
        )),
        (None, Some(p)) => {
            deprecated(
                py,
                "episodes= is deprecated: the number of MFMC episodes is episodes_p=, as in fit and sensitivity",
            )?;
            Ok(Some(p))
        }
        (p, None) => Ok(p),
    }
}

/// MFMC settings: the core's defaults under the options given, by the
/// core's names (`MfmcSettings`'s fields), checked.
fn mfmc_settings(options: Vec<(&str, Option<Value>)>) -> PyResult<MfmcSettings> {
    MfmcSettings::from_named(given(options)).raise_as::<SettingsError>()
}

/// The MFMC estimate, from ``data``, of the return of the policy planned
/// from ``fit`` (a :class:`Fit`, or ``"true"`` for the true-model
/// planner): ``episodes_p`` artificial episodes from start states drawn
/// with ``seed``, and ``on_exhausted`` for when the data run out. With
/// ``sparsity_probes`` it reports the data's sparsity ``alpha_pT``, with
/// ``bootstrap`` resamples of the logged episodes (at least
/// ``2 / (1 - confidence)``) the interval at ``confidence``, and with
/// ``lipschitz`` the bias bound. An option left
/// ``None`` takes the core's default (``rbms mfmc --help`` shows them);
/// ``episodes`` is the deprecated name of ``episodes_p``.
#[pyfunction]
#[allow(clippy::too_many_arguments)] // the Python signature
#[pyo3(signature = (domain, data, fit, episodes_p=None, on_exhausted=None, seed=None, sparsity_probes=None, bootstrap=0, confidence=None, lipschitz=None, *, episodes=None))]
pub fn mfmc(
    py: Python<'_>,
    domain: Bound<'_, PyDomain>,
    data: PyRef<'_, PyDataset>,
    fit: &Bound<'_, PyAny>,
    #[pyo3(from_py_with = wide_int_or_none)] episodes_p: Option<i128>,
    on_exhausted: Option<&str>,
    #[pyo3(from_py_with = wide_int_or_none)] seed: Option<i128>,
    #[pyo3(from_py_with = wide_int_or_none)] sparsity_probes: Option<i128>,
    #[pyo3(from_py_with = wide_int)] bootstrap: i128,
    confidence: Option<f64>,
    lipschitz: Option<f64>,
    #[pyo3(from_py_with = wide_int_or_none)] episodes: Option<i128>,
) -> PyResult<PyMfmc> {
    let settings = mfmc_settings(vec![
        (
            "episodes_p",
            self::episodes_p(py, episodes_p, episodes)?.map(Value::from),
        ),
        ("on_exhausted", on_exhausted.map(Value::from)),
        (
            "seed",
            integer_or_none::<u64>("seed", seed)?.map(Value::from),
        ),
        (
            "sparsity_probes",
            integer_or_none::<usize>("sparsity_probes", sparsity_probes)?.map(Value::from),
        ),
        (
            "bootstrap",
            Some(integer::<usize>("bootstrap", bootstrap, 0)?.into()),
        ),
        (
            "confidence",
            confidence.map(|c| finite("confidence", c)).transpose()?,
        ),
        (
            "lipschitz",
            lipschitz.map(|c| finite("lipschitz", c)).transpose()?,
        ),
    ])?;
    let model = model_of(&domain, fit)?;
    let d = domain.get();
    let set = data.for_domain(d)?;
    let report = d
        .guard
        .run(py, || {
            let policy = model.plan(d.domain())?;
            method::estimate(d.domain(), &set, &policy, &settings, d.guard.as_ref())
        })?
        .map_err(method_error)?;
    Ok(report.into())
}

/// Both policies (each a :class:`Fit` or ``"true"``) estimated by MFMC on
/// the same start states and ``bootstrap`` resamples, with the paired
/// interval of ``J(first) - J(second)`` at ``confidence``. ``episodes_p``,
/// ``on_exhausted`` and ``seed`` are as for :func:`mfmc`; ``episodes`` is
/// the deprecated name of ``episodes_p``.
#[pyfunction]
#[allow(clippy::too_many_arguments)] // the Python signature
#[pyo3(signature = (domain, data, first, second, bootstrap=DEFAULT_BOOTSTRAP as i128, confidence=None, episodes_p=None, on_exhausted=None, seed=None, *, episodes=None))]
pub fn compare(
    py: Python<'_>,
    domain: Bound<'_, PyDomain>,
    data: PyRef<'_, PyDataset>,
    first: &Bound<'_, PyAny>,
    second: &Bound<'_, PyAny>,
    #[pyo3(from_py_with = wide_int)] bootstrap: i128,
    confidence: Option<f64>,
    #[pyo3(from_py_with = wide_int_or_none)] episodes_p: Option<i128>,
    on_exhausted: Option<&str>,
    #[pyo3(from_py_with = wide_int_or_none)] seed: Option<i128>,
    #[pyo3(from_py_with = wide_int_or_none)] episodes: Option<i128>,
) -> PyResult<PyComparison> {
    let settings = mfmc_settings(vec![
        (
            "episodes_p",
            self::episodes_p(py, episodes_p, episodes)?.map(Value::from),
        ),
        ("on_exhausted", on_exhausted.map(Value::from)),
        (
            "seed",
            integer_or_none::<u64>("seed", seed)?.map(Value::from),
        ),
        (
            "bootstrap",
            Some(integer::<usize>("bootstrap", bootstrap, 0)?.into()),
        ),
        (
            "confidence",
            confidence.map(|c| finite("confidence", c)).transpose()?,
        ),
    ])?;
    let (a, b) = (model_of(&domain, first)?, model_of(&domain, second)?);
    let d = domain.get();
    let set = data.for_domain(d)?;
    let c = d
        .guard
        .run(py, || {
            let (pa, pb) = (a.plan(d.domain())?, b.plan(d.domain())?);
            method::compare(d.domain(), &set, &pa, &pb, &settings, d.guard.as_ref())
        })?
        .map_err(method_error)?;
    Ok(PyComparison {
        first: Py::new(py, PyMfmc::from(c.first))?,
        second: Py::new(py, PyMfmc::from(c.second))?,
        difference: c.difference,
        difference_interval: c.difference_interval.map(|i| (i.lo, i.hi)),
    })
}

/// A true system stepped one action at a time (what the Gymnasium
/// environments of :func:`rbms.make_env` wrap); from
/// :meth:`Domain.simulation`.
#[pyclass(name = "Simulation", module = "rbms._native")]
pub struct Simulation {
    domain: Py<PyDomain>,
    state: Vec<f64>,
    hidden: Vec<f64>,
    rng: SimRng,
    t: usize,
    /// The episode reached a terminal state or the horizon: no more steps
    /// until the next reset.
    ended: bool,
}

#[pymethods]
impl Simulation {
    /// Start an episode from the task's evaluation start distribution
    /// (stream ``seed``); the first observation.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        #[pyo3(from_py_with = wide_int)] seed: i128,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let seed = integer("seed", seed, 0)?;
        let d = self.domain.get();
        let sim = d.domain().simulator().expect("checked when created");
        let task = d.domain().task();
        self.rng = rng_for(seed, Stream::Evaluation, 0);
        self.state = vec![0.0; task.state_dim()];
        task.sample_start(&mut self.rng, &mut self.state);
        self.hidden = vec![0.0; sim.system.hidden_dim()];
        sim.system
            .reset_hidden(&self.state, &mut self.hidden, &mut self.rng);
        self.t = 0;
        self.ended = false;
        Ok(PyArray1::from_slice(py, &self.state))
    }

    /// Take the action of index ``action``: ``(observation, reward,
    /// terminated, truncated)``. The reward is ``R(s)`` of the state left,
    /// and the episode is truncated at the horizon.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        #[pyo3(from_py_with = wide_int)] action: i128,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, bool)> {
        let d = self.domain.get();
        let task = d.domain().task();
        if self.state.is_empty() {
            return Err(PyRuntimeError::new_err("call reset() before step()"));
        }
        if self.ended {
            return Err(PyRuntimeError::new_err(
                "the episode has ended (terminated or truncated): call reset() before step()",
            ));
        }
        let last = task.actions().len() - 1;
        let action: usize = integer("action", action, 0)
            .ok()
            .filter(|&a| a <= last)
            .ok_or_else(|| {
                SettingsError::new_err(format!(
                    "action {action} is not an action index 0 to {last}"
                ))
            })?;
        let sim = d.domain().simulator().expect("checked when created");
        let reward = task.reward(&self.state);
        let mut next = vec![0.0; self.state.len()];
        sim.system.step(
            &self.state,
            &mut self.hidden,
            action,
            &mut self.rng,
            &mut next,
        );
        self.state = next;
        self.t += 1;
        let terminated = task.is_terminal(&self.state);
        let truncated = !terminated && self.t >= task.horizon();
        self.ended = terminated || truncated;
        Ok((
            PyArray1::from_slice(py, &self.state),
            reward,
            terminated,
            truncated,
        ))
    }
}

#[pymethods]
impl PyDomain {
    /// ``episodes`` episodes of the domain's behaviour policy on its true
    /// system; episode ``i`` draws from stream ``(seed, i)``.
    #[pyo3(signature = (episodes, seed=0))]
    fn collect(
        slf: Bound<'_, Self>,
        py: Python<'_>,
        #[pyo3(from_py_with = wide_int)] episodes: i128,
        #[pyo3(from_py_with = wide_int)] seed: i128,
    ) -> PyResult<PyDataset> {
        let episodes = integer("episodes", episodes, 1)?;
        let seed = integer("seed", seed, 0)?;
        let d = slf.get();
        let sim = d.domain().simulator().ok_or_else(|| {
            MethodError::new_err(format!(
                "domain `{}` has no true system to collect data from",
                d.built.name
            ))
        })?;
        let data = d
            .guard
            .run(py, || {
                sim.collect_monitored(episodes, seed, d.guard.as_ref())
            })?
            .map_err(|e| method_error(e.into()))?;
        Ok(PyDataset::new(data, None, Some(slf.clone().unbind())))
    }

    /// The mean return of ``rollouts`` true-system episodes of the policy
    /// planned from ``fit`` (a :class:`Fit`, or ``"true"`` for the
    /// true-model planner), seeded by ``seed`` alone.
    #[pyo3(signature = (fit, rollouts=DEFAULT_ROLLOUTS as i128, seed=1))]
    fn evaluate(
        slf: Bound<'_, Self>,
        py: Python<'_>,
        fit: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = wide_int)] rollouts: i128,
        #[pyo3(from_py_with = wide_int)] seed: i128,
    ) -> PyResult<PyEvaluation> {
        let rollouts = integer("rollouts", rollouts, 0)?;
        let seed = integer("seed", seed, 0)?;
        let model = model_of(&slf, fit)?;
        let d = slf.get();
        let e = d
            .guard
            .run(py, || {
                let policy = model.plan(d.domain())?;
                method::evaluate(d.domain(), &policy, rollouts, seed, d.guard.as_ref())
            })?
            .map_err(method_error)?;
        Ok(PyEvaluation {
            mean: e.mean_return,
            stderr: e.standard_error,
            rollouts: e.episodes.len(),
            mean_steps: e.mean_steps(),
            returns: e.episodes.iter().map(|x| x.ret).collect(),
        })
    }

    /// The true system stepped one action at a time (what
    /// :func:`rbms.make_env` wraps).
    fn simulation(slf: Bound<'_, Self>) -> PyResult<Simulation> {
        let d = slf.get();
        if d.domain().simulator().is_none() {
            return Err(MethodError::new_err(format!(
                "domain `{}` has no true system to simulate",
                d.built.name
            )));
        }
        Ok(Simulation {
            domain: slf.unbind(),
            state: Vec::new(),
            hidden: Vec::new(),
            rng: rng_for(0, Stream::Evaluation, 0),
            t: 0,
            ended: false,
        })
    }
}

/// The keyword settings `rbms.fit` accepts: every ML and RBMS setting,
/// by the core's own names.
pub fn fit_keys() -> Vec<String> {
    MethodSettings::defaults()
        .into_iter()
        .map(|(_, key, _)| key)
        .collect()
}
