//! The `rbms._native` extension module: the Rust core behind the `rbms`
//! Python package (see `python/rbms/__init__.py` for the public surface).
//!
//! Module map: `guard` (running core work off the GIL, Ctrl-C, callback
//! errors), `callbacks` (a user's Python model class, task and true step
//! as the core's traits), `domain` (`Domain`), `data` (`Dataset`), `learn`
//! (`fit`, `mfmc`, `load_fit`, `Fit`, evaluation, `Simulation`),
//! `sensitivity` (the diagnostic, `Sensitivity`), `convert` (Python values
//! as settings), `errors` (core errors as `rbms.Error`'s subclasses, and
//! deprecation warnings).
//!
//! The `///` docs of every Python-facing item are its docstring (what
//! `help()` shows), written in reStructuredText; the stub
//! `python/rbms/_native.pyi` repeats them, and `python/tests/test_stub.py`
//! fails when the two differ.

mod callbacks;
mod convert;
mod data;
mod domain;
mod errors;
mod guard;
mod learn;
mod sensitivity;

use pyo3::prelude::*;

/// The built-in domains' names.
#[pyfunction]
fn domains() -> Vec<String> {
    rbms_core::domains::registry::Registry::builtin()
        .names()
        .into_iter()
        .map(String::from)
        .collect()
}

/// The learners' canonical names.
#[pyfunction]
fn methods() -> Vec<&'static str> {
    rbms_core::Method::names()
}

/// The rules that decide whether RBMS's answer replaces ML's fit (its
/// ``accept`` setting).
#[pyfunction]
fn accept_rules() -> Vec<&'static str> {
    rbms_core::method::Acceptance::ALL
        .map(rbms_core::method::Acceptance::name)
        .to_vec()
}

/// The keyword settings :func:`fit` accepts, by the core's names.
#[pyfunction]
fn fit_settings() -> Vec<String> {
    learn::fit_keys()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<domain::PyDomain>()?;
    m.add_class::<data::PyDataset>()?;
    m.add_class::<learn::PyFit>()?;
    m.add_class::<learn::PyEvaluation>()?;
    m.add_class::<learn::PyMfmc>()?;
    m.add_class::<learn::PyComparison>()?;
    m.add_class::<learn::Simulation>()?;
    m.add_class::<sensitivity::PySensitivity>()?;
    m.add_function(wrap_pyfunction!(domains, m)?)?;
    m.add_function(wrap_pyfunction!(methods, m)?)?;
    m.add_function(wrap_pyfunction!(fit_settings, m)?)?;
    m.add_function(wrap_pyfunction!(accept_rules, m)?)?;
    m.add_function(wrap_pyfunction!(learn::fit, m)?)?;
    m.add_function(wrap_pyfunction!(learn::fit_methods, m)?)?;
    m.add_function(wrap_pyfunction!(learn::load_fit, m)?)?;
    m.add_function(wrap_pyfunction!(learn::mfmc, m)?)?;
    m.add_function(wrap_pyfunction!(learn::compare, m)?)?;
    m.add_function(wrap_pyfunction!(sensitivity::sensitivity, m)?)?;
    m.add_function(wrap_pyfunction!(data::_dataset_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(domain::_domain_from_recipe, m)?)?;
    m.add_function(wrap_pyfunction!(learn::_fit_from_model_file, m)?)?;
    Ok(())
}
