//! Python values ⇄ the core's JSON-like settings.

use std::fmt::Display;

use pyo3::exceptions::{PyOverflowError, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyStringMethods, PyTuple};
use serde_json::Value;

use crate::errors::SettingsError;

/// A keyword argument's value as JSON (bool, int, float, str, and lists,
/// tuples and dicts of those); `key` names it in errors.
pub fn to_json(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if v.is_none() {
        return Ok(Value::Null);
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        // Negative values go on to the setting's own check, which names it.
        let n = wide_int(v)?;
        return match (i64::try_from(n), u64::try_from(n)) {
            (Ok(i), _) => Ok(Value::from(i)),
            (_, Ok(u)) => Ok(Value::from(u)),
            _ => Err(out_of_range(key, n, i64::MIN, u64::MAX)),
        };
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>()
        || v.is_instance_of::<PyTuple>()
        || v.hasattr("tolist")? && !v.is_instance_of::<PyFloat>()
    {
        let items = if v.hasattr("tolist")? {
            v.call_method0("tolist")?
        } else {
            v.clone()
        };
        if !(items.is_instance_of::<PyList>() || items.is_instance_of::<PyTuple>()) {
            return to_json(key, &items);
        }
        return items
            .try_iter()?
            .enumerate()
            .map(|(i, x)| to_json(&format!("{key}[{i}]"), &x?))
            .collect::<PyResult<Vec<_>>>()
            .map(Value::Array);
    }
    if let Ok(d) = v.downcast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, x) in d.iter() {
            let k: String = k.extract()?;
            let value = to_json(&format!("{key}.{k}"), &x)?;
            map.insert(k, value);
        }
        return Ok(Value::Object(map));
    }
    if let Ok(f) = v.extract::<f64>() {
        return finite(key, f);
    }
    Err(SettingsError::new_err(format!(
        "`{key}`: unsupported value of type {}",
        v.get_type().name()?
    )))
}

/// Any Python int as `i128`, those beyond it saturated (still outside
/// every range [`integer`] checks). Integer arguments are read through
/// this (`from_py_with`) and then [`integer`], not as their Rust type:
/// PyO3 names an argument only in a `TypeError`, so its own conversion
/// raises an `OverflowError` naming none for a negative or oversized int.
pub fn wide_int(v: &Bound<'_, PyAny>) -> PyResult<i128> {
    match v.extract::<i128>() {
        Err(e) if e.is_instance_of::<PyOverflowError>(v.py()) => {
            Ok(if v.lt(0)? { i128::MIN } else { i128::MAX })
        }
        n => n,
    }
}

/// [`wide_int`] of an optional argument (`None` stays `None`).
pub fn wide_int_or_none(v: &Bound<'_, PyAny>) -> PyResult<Option<i128>> {
    if v.is_none() {
        Ok(None)
    } else {
        wide_int(v).map(Some)
    }
}

/// [`wide_int`] of each item of a sequence argument.
pub fn wide_ints(v: &Bound<'_, PyAny>) -> PyResult<Vec<i128>> {
    v.extract::<Vec<Bound<'_, PyAny>>>()?
        .iter()
        .map(wide_int)
        .collect()
}

/// The unsigned integer types integer arguments become.
pub trait Unsigned: TryFrom<i128> {
    /// The largest value.
    const MAX: u128;
}

impl Unsigned for u64 {
    const MAX: u128 = u64::MAX as u128;
}

impl Unsigned for usize {
    const MAX: u128 = usize::MAX as u128;
}

/// Integer argument `name` (read by [`wide_int`]) as `T`, at least `min`;
/// a `SettingsError` naming it and the range it must lie in otherwise.
pub fn integer<T: Unsigned>(name: &str, value: i128, min: u64) -> PyResult<T> {
    match T::try_from(value) {
        Ok(n) if value >= i128::from(min) => Ok(n),
        _ => Err(out_of_range(name, value, min, T::MAX)),
    }
}

/// [`integer`] of an optional argument.
pub fn integer_or_none<T: Unsigned>(name: &str, value: Option<i128>) -> PyResult<Option<T>> {
    value.map(|v| integer(name, v, 0)).transpose()
}

/// The error of integer `name` = `value` outside `min..=max`; a value
/// [`wide_int`] saturated is shown as the bound it is beyond.
fn out_of_range(name: &str, value: i128, min: impl Display, max: impl Display) -> PyErr {
    let shown = match value {
        i128::MIN => format!("{value} or less"),
        i128::MAX => format!("{value} or more"),
        _ => value.to_string(),
    };
    SettingsError::new_err(format!(
        "`{name}` must be an integer from {min} to {max}, got {shown}"
    ))
}

/// A finite number as JSON; NaN and the infinities (which JSON cannot hold)
/// are a `SettingsError` naming `key`.
pub fn finite(key: &str, f: f64) -> PyResult<Value> {
    serde_json::Number::from_f64(f)
        .map(Value::Number)
        .ok_or_else(|| SettingsError::new_err(format!("`{key}`: {f} is not a finite number")))
}

/// The options given (those not `None`), by name, as settings values.
pub fn given(options: Vec<(&str, Option<Value>)>) -> Vec<(String, Value)> {
    options
        .into_iter()
        .filter_map(|(key, value)| Some((key.to_string(), value?)))
        .collect()
}

/// Keyword arguments as a settings map.
pub fn kwargs_to_map(
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<serde_json::Map<String, Value>> {
    let mut map = serde_json::Map::new();
    if let Some(kwargs) = kwargs {
        for (k, v) in kwargs.iter() {
            let k: String = k.extract()?;
            let value = to_json(&k, &v)?;
            map.insert(k, value);
        }
    }
    Ok(map)
}

/// A serialisable value as a Python object (through `json`). Reports write
/// non-finite numbers as the strings of [`rbms_core::float_encoding`];
/// here they become Python's `inf`, `-inf` and `nan` floats again.
pub fn to_py<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let loaded = py.import("json")?.call_method1("loads", (text,))?;
    decode_non_finite(py, &loaded)
}

/// `value` (parsed JSON) with the non-finite encodings as floats. Strings
/// equal to one of them are numbers: no report has a text field that could
/// hold exactly "Infinity", "-Infinity" or "NaN" (parameter names are keys,
/// which stay strings).
fn decode_non_finite<'py>(
    py: Python<'py>,
    value: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    use rbms_core::float_encoding::{INFINITY, NAN, NEG_INFINITY};
    if let Ok(s) = value.downcast::<PyString>() {
        let number = match s.to_cow()?.as_ref() {
            INFINITY => f64::INFINITY,
            NEG_INFINITY => f64::NEG_INFINITY,
            NAN => f64::NAN,
            _ => return Ok(value.clone()),
        };
        return Ok(PyFloat::new(py, number).into_any());
    }
    if let Ok(list) = value.downcast::<PyList>() {
        for i in 0..list.len() {
            let item = list.get_item(i)?;
            list.set_item(i, decode_non_finite(py, &item)?)?;
        }
        return Ok(value.clone());
    }
    if let Ok(dict) = value.downcast::<PyDict>() {
        for (k, v) in dict.iter() {
            dict.set_item(k, decode_non_finite(py, &v)?)?;
        }
    }
    Ok(value.clone())
}

/// Whether a numpy `array` holds flags: booleans, or numbers that are all 0
/// or 1 (a string, an object or NaN would otherwise cast to `True`).
/// `Err(kind)` names the dtype kind it holds instead.
pub fn check_flags(
    np: &Bound<'_, PyAny>,
    array: &Bound<'_, PyAny>,
) -> PyResult<Result<(), String>> {
    let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
    let zero_or_one = || -> PyResult<bool> {
        np.call_method1("isin", (array, (0, 1)))?
            .call_method0("all")?
            .extract()
    };
    Ok(
        if kind == "b" || (matches!(kind.as_str(), "i" | "u" | "f") && zero_or_one()?) {
            Ok(())
        } else {
            Err(kind)
        },
    )
}

/// What a `__reduce__` returns: the module function that rebuilds the
/// object (looked up by [`rebuilder`]) and its arguments.
pub type Reduced<'py, A> = (Bound<'py, PyAny>, A);

/// The `rbms._native` function `name`, which unpickling calls.
pub fn rebuilder<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("rbms._native")?.getattr(name)
}
