//! `rbms.sensitivity`: the core's sensitivity diagnostic, with its draws as
//! numpy arrays for plotting and its summaries as dicts.

use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use rbms_core::method::{NamedSettings, DEFAULT_ROLLOUTS};
use rbms_core::sensitivity::{Judge, SensitivityReport, SensitivitySettings, DEFAULT_DRAWS};

use crate::convert::{finite, given, integer, integer_or_none, to_py, wide_int, wide_int_or_none};
use crate::data::PyDataset;
use crate::domain::PyDomain;
use crate::errors::{method_error, RaiseAs, SettingsError};

/// Random parameter draws over a class's box, scored by MFMC and by
/// model-corrected MFMC on data and on the true system (see
/// :func:`sensitivity`).
#[pyclass(name = "Sensitivity", module = "rbms._native", frozen)]
pub struct PySensitivity {
    report: SensitivityReport,
    domain: Py<PyDomain>,
}

fn judge(name: &str) -> PyResult<Judge> {
    match name {
        "true" => Ok(Judge::TrueSystem),
        "mfmc" => Ok(Judge::Mfmc),
        "corrected" => Ok(Judge::CorrectedMfmc),
        _ => Err(SettingsError::new_err(format!(
            "judge: unknown `{name}` (known: true, mfmc, corrected)"
        ))),
    }
}

#[pymethods]
impl PySensitivity {
    /// The class the draws come from.
    #[getter]
    fn class_name(&self) -> &str {
        &self.report.class
    }

    /// Its parameter names, in the column order of :attr:`thetas`.
    #[getter]
    fn params(&self) -> Vec<String> {
        self.report.params.iter().map(|p| p.name.clone()).collect()
    }

    /// The drawn parameters, one row per draw, columns as :attr:`params`.
    #[getter]
    fn thetas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rows: Vec<Vec<f64>> = self
            .report
            .draws
            .iter()
            .map(|d| d.model.theta().expect("draws have parameters").to_vec())
            .collect();
        PyArray2::from_vec2(py, &rows).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// Each draw's score by ``judge``: ``"true"``, ``"mfmc"`` or
    /// ``"corrected"`` (model-corrected MFMC, ML's model correcting); NaN
    /// where a draw has none.
    fn returns<'py>(&self, py: Python<'py>, judge: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let judge = self::judge(judge)?;
        let v: Vec<f64> = self
            .report
            .draws
            .iter()
            .map(|d| d.score(judge).map_or(f64::NAN, |s| s.mean))
            .collect();
        Ok(PyArray1::from_vec(py, v))
    }

    /// ML's fit: ``parameters``, ``mfmc``, ``corrected``, ``true_return``
    /// and ``error``; ``None`` without data.
    #[getter]
    fn ml<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(ml) = &self.report.ml else {
            return Ok(None);
        };
        let d = self.domain.get();
        let named = ml.model.named_theta(d.domain()).map_err(method_error)?;
        let row = serde_json::json!({
            "parameters": named,
            "mfmc": ml.mfmc,
            "corrected": ml.corrected,
            "true_return": ml.true_return,
            "error": ml.error,
        });
        Ok(Some(to_py(py, &row)?))
    }

    /// Why each draw failed (``None`` where it did not).
    #[getter]
    fn errors(&self) -> Vec<Option<String>> {
        self.report.draws.iter().map(|d| d.error.clone()).collect()
    }

    /// The lack-of-fit test of ML's fit (``verdict``: ``"exact"``,
    /// ``"noise-floor"`` or ``"misspecified"``; per-dimension ``ratio`` and
    /// ``lower_bound``), or ``None`` without data or where the data cannot
    /// tell.
    #[getter]
    fn lack_of_fit<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.report
            .lack_of_fit
            .as_ref()
            .map(|l| to_py(py, l))
            .transpose()
    }

    /// ``(lowest, highest)``, the task's possible returns.
    #[getter]
    fn return_range(&self) -> (f64, f64) {
        self.report.return_range
    }

    /// The distribution of ``judge``'s scores as a dict: quantiles, mean,
    /// ``poor_share``, ML's score, the draws above ML and (with
    /// ``threshold``) the fraction of draws at or above it; ``None`` if no
    /// draw has that score.
    #[pyo3(signature = (judge, threshold=None))]
    fn column<'py>(
        &self,
        py: Python<'py>,
        judge: &str,
        threshold: Option<f64>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        if let Some(t) = threshold {
            finite("threshold", t)?;
        }
        self.report
            .column(self::judge(judge)?, threshold)
            .map(|c| to_py(py, &c))
            .transpose()
    }

    /// Spearman's rank correlation of the MFMC and the true scores.
    #[getter]
    fn rank_correlation(&self) -> Option<f64> {
        self.report.rank_correlation()
    }

    fn __len__(&self) -> usize {
        self.report.draws.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Sensitivity(class={:?}, draws={}, rank_correlation={:?})",
            self.report.class,
            self.report.draws.len(),
            self.report.rank_correlation()
        )
    }
}

/// Does the choice of parameters matter, and can MFMC judge it? Plans (or,
/// with ``policies``, binds) ``draws`` parameter vectors drawn over the
/// class's box, plus ML's fit when ``data`` is given, and scores each by
/// MFMC (``episodes_p`` episodes) on ``data`` and on the true system
/// (``rollouts`` per draw; 0 for a rig without a simulator).
#[pyfunction]
#[allow(clippy::too_many_arguments)] // the Python signature
#[pyo3(signature = (domain, data=None, draws=DEFAULT_DRAWS as i128, policies=false, rollouts=DEFAULT_ROLLOUTS as i128, episodes_p=None, seed=1))]
pub fn sensitivity(
    py: Python<'_>,
    domain: Bound<'_, PyDomain>,
    data: Option<PyRef<'_, PyDataset>>,
    #[pyo3(from_py_with = wide_int)] draws: i128,
    policies: bool,
    #[pyo3(from_py_with = wide_int)] rollouts: i128,
    #[pyo3(from_py_with = wide_int_or_none)] episodes_p: Option<i128>,
    #[pyo3(from_py_with = wide_int)] seed: i128,
) -> PyResult<PySensitivity> {
    let seed = integer("seed", seed, 0)?;
    let settings = SensitivitySettings::from_named(given(vec![
        ("draws", Some(integer::<usize>("draws", draws, 0)?.into())),
        ("policies", Some(policies.into())),
        (
            "rollouts",
            Some(integer::<usize>("rollouts", rollouts, 0)?.into()),
        ),
        (
            "episodes_p",
            integer_or_none::<usize>("episodes_p", episodes_p)?.map(Into::into),
        ),
    ]))
    .raise_as::<SettingsError>()?;
    let d = domain.get();
    let set = data.map(|data| data.for_domain(d)).transpose()?;
    let report = d
        .guard
        .run(py, || {
            rbms_core::sensitivity::sensitivity(
                d.domain(),
                set.as_deref(),
                &settings,
                seed,
                d.guard.as_ref(),
            )
        })?
        .map_err(method_error)?;
    Ok(PySensitivity {
        report,
        domain: domain.unbind(),
    })
}
