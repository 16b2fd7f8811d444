//! The exceptions the extension raises: `rbms.Error`'s subclasses, defined
//! in Python (`python/rbms/_errors.py`, each also a `ValueError`), the
//! core's typed errors as them, and the warnings (a deprecated use, a fit
//! the data support only in part).

use std::ffi::CString;

use pyo3::exceptions::{PyDeprecationWarning, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::PyTypeInfo;
use rbms_core::fit::FitError;
use rbms_core::method::MethodError as CoreMethodError;
use rbms_core::mfmc::MfmcError;

pyo3::import_exception!(rbms._errors, SettingsError);
pyo3::import_exception!(rbms._errors, DataError);
pyo3::import_exception!(rbms._errors, ModelFileError);
pyo3::import_exception!(rbms._errors, CallbackError);
pyo3::import_exception!(rbms._errors, MethodError);
pyo3::import_exception!(rbms._errors, FitWarning);

/// `e`'s message with its whole cause chain on one line (each cause once).
pub fn message(e: &dyn std::error::Error) -> String {
    let mut message = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let more = s.to_string();
        if !message.contains(&more) {
            message = format!("{message}: {more}");
        }
        source = s.source();
    }
    message
}

/// A typed error raised as the Python exception `X`, with its cause chain.
pub trait RaiseAs<T> {
    /// `Err(e)` as an `X` whose message is [`message`]`(e)`.
    fn raise_as<X: PyTypeInfo>(self) -> PyResult<T>;
}

impl<T, E: std::error::Error> RaiseAs<T> for Result<T, E> {
    fn raise_as<X: PyTypeInfo>(self) -> PyResult<T> {
        self.map_err(|e| PyErr::new::<X, _>(message(&e)))
    }
}

/// A method's error as the exception it is: bad settings are
/// `SettingsError`s, too few data `DataError`s, an interruption a
/// `RuntimeError` (Ctrl-C itself arrives as `KeyboardInterrupt`), and the
/// rest `MethodError`s.
pub fn method_error(e: CoreMethodError) -> PyErr {
    let text = message(&e);
    match e {
        CoreMethodError::Interrupted(_) => PyRuntimeError::new_err("interrupted"),
        CoreMethodError::Config(_)
        | CoreMethodError::Fit(FitError::Config(_))
        | CoreMethodError::Mfmc(MfmcError::Config(_)) => SettingsError::new_err(text),
        CoreMethodError::EmptyAfterTrim
        | CoreMethodError::Fit(FitError::Empty)
        | CoreMethodError::Mfmc(
            MfmcError::Empty | MfmcError::OutOfData { .. } | MfmcError::Dimension { .. },
        ) => DataError::new_err(text),
        _ => MethodError::new_err(text),
    }
}

/// Warn the caller that what it did is deprecated (`message` says what to
/// do instead); an error if warnings are errors.
pub fn deprecated(py: Python<'_>, message: &str) -> PyResult<()> {
    warn::<PyDeprecationWarning>(py, message)
}

/// Warn the caller of a fit the data support only in part
/// (`rbms.FitWarning`); an error if warnings are errors.
pub fn fit_warning(py: Python<'_>, message: &str) -> PyResult<()> {
    warn::<FitWarning>(py, message)
}

fn warn<W: PyTypeInfo>(py: Python<'_>, message: &str) -> PyResult<()> {
    // Without NUL bytes (a message has none) the conversion cannot fail.
    let text = CString::new(message.replace('\0', "")).unwrap_or_default();
    PyErr::warn(py, &py.get_type::<W>(), &text, 1)
}
