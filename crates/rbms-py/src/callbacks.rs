//! The core's traits implemented by a user's Python objects.
//!
//! Every callback is vectorised: the core hands over large blocks of states
//! ([`ModelClass::batch_rows`] is [`PYTHON_BATCH_ROWS`] here, so a plan or
//! a residual over a million transitions is a few dozen calls), and results
//! are checked for dtype and shape before they are copied back. A callback
//! that raises, or returns the wrong thing, records a Python exception in
//! the domain's [`Guard`] and writes its input back as a finite placeholder
//! (the core never sees NaN from us); the call in progress then stops and
//! raises that exception.
//!
//! Threading: unless the domain was declared thread-safe, every callback of
//! a domain runs under its guard's callback lock ([`Guard::call_python`]),
//! so no two threads are ever inside the user's code at once, and the true
//! step also tells the core it must not be stepped concurrently
//! ([`TrueSystem::concurrent`]), so rollouts step it in the order of a
//! single thread.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use numpy::{PyArray1, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use rbms_core::rng::SimRng;
use rbms_core::task::{
    ActionSet, ModelClass, ParamSpec, PolicyClass, StateSpace, Task, TrueSystem,
};

use crate::convert::check_flags;
use crate::errors::CallbackError;
use crate::guard::Guard;

/// Calls into Python and rows passed, for the closing measurements and
/// `Domain.callback_stats`.
#[derive(Default)]
pub struct CallCount {
    pub calls: AtomicU64,
    pub rows: AtomicU64,
}

impl CallCount {
    fn add(&self, rows: usize) {
        self.calls.fetch_add(1, Ordering::Relaxed);
        self.rows.fetch_add(rows as u64, Ordering::Relaxed);
    }
}

/// Rows per call of a Python class: enough to amortise a call, few enough
/// that numpy's temporaries stay in cache (the numpy mountain-car class's
/// `predict` costs about 28 ns a row in calls of 16 k to 262 k rows, 42 ns
/// in one call over a million). Above the native block, so the core treats
/// the class as one that pays per call.
const PYTHON_BATCH_ROWS: usize = 1 << 16;

/// `obj` as a float64 array of exactly `shape`, or a `CallbackError`
/// naming `who` and what came back.
fn checked_f64(obj: &Bound<'_, PyAny>, who: &str, shape: &[usize]) -> PyResult<Vec<f64>> {
    let mut values = vec![0.0; shape.iter().product()];
    checked_f64_into(obj, who, shape, &mut values)?;
    Ok(values)
}

/// [`checked_f64`] into `out` (of `shape`'s size), with no copy between.
fn checked_f64_into(
    obj: &Bound<'_, PyAny>,
    who: &str,
    shape: &[usize],
    out: &mut [f64],
) -> PyResult<()> {
    // The common case, checked without building any string.
    if let Ok(typed) = obj.downcast::<numpy::PyArrayDyn<f64>>() {
        if typed.shape() == shape && typed.is_c_contiguous() {
            if let Ok(values) = typed.readonly().as_slice() {
                out.copy_from_slice(values);
                return Ok(());
            }
        }
    }
    let array = obj.downcast::<PyUntypedArray>().map_err(|_| {
        CallbackError::new_err(format!(
            "{who} must return a numpy array of shape {shape:?}, got {}",
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        ))
    })?;
    let dtype = array.dtype().to_string();
    if array.shape() != shape || dtype != "float64" {
        return Err(CallbackError::new_err(format!(
            "{who} returned an array of shape {:?} and dtype {dtype}, expected shape {shape:?} and dtype float64",
            array.shape()
        )));
    }
    // Any layout (Fortran order, a transposed view): read in index order.
    let typed = obj.downcast::<numpy::PyArrayDyn<f64>>()?;
    for (o, v) in out.iter_mut().zip(typed.readonly().as_array().iter()) {
        *o = *v;
    }
    Ok(())
}

/// `obj` as a bool array of `n` entries (any numpy bool or 0/1 values:
/// anything else, NaN included, is an error rather than `True`).
fn checked_bool(obj: &Bound<'_, PyAny>, who: &str, n: usize) -> PyResult<Vec<bool>> {
    let np = obj.py().import("numpy")?;
    let array = np.call_method1("asarray", (obj,))?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    if shape != [n] {
        return Err(CallbackError::new_err(format!(
            "{who} returned shape {shape:?}, expected ({n},)"
        )));
    }
    if let Err(kind) = check_flags(&np, &array)? {
        return Err(CallbackError::new_err(format!(
            "{who} must return booleans (or 0/1), got dtype kind `{kind}` with other values"
        )));
    }
    array
        .call_method1("astype", ("bool",))?
        .call_method0("tolist")?
        .extract()
}

/// The 2-D numpy array `[rows, d]` holding `values`.
fn matrix<'py>(py: Python<'py>, values: &[f64], d: usize) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_slice(py, values)
        .reshape([values.len() / d.max(1), d])?
        .into_any())
}

/// Parameter boxes read from a Python sequence of `rbms.Param`-like
/// objects (`name`, `lo`, `hi`, `log`), checked before the core sees them:
/// names must be distinct, since fits and model files hold the
/// parameters by name.
pub fn param_specs(owner: &str, params: &Bound<'_, PyAny>) -> PyResult<Vec<ParamSpec>> {
    let mut specs = Vec::new();
    for (i, p) in params.try_iter()?.enumerate() {
        let p = p?;
        let field = |name: &str| {
            p.getattr(name).map_err(|_| {
                CallbackError::new_err(format!("{owner}.params[{i}] has no attribute `{name}`"))
            })
        };
        let name: String = field("name")?.extract()?;
        let lo: f64 = field("lo")?.extract()?;
        let hi: f64 = field("hi")?.extract()?;
        let log: bool = field("log")?.extract()?;
        // The width too must be finite: points are drawn in the box by it.
        if !(lo.is_finite() && hi.is_finite() && lo < hi && (hi - lo).is_finite())
            || (log && lo <= 0.0)
        {
            return Err(CallbackError::new_err(format!(
                "{owner}.params[{i}] `{name}`: need finite lo < hi with a finite width hi - lo (and lo > 0 for log), got lo={lo}, hi={hi}, log={log}"
            )));
        }
        if let Some(j) = specs.iter().position(|s: &ParamSpec| s.name == name) {
            return Err(CallbackError::new_err(format!(
                "{owner}.params: `{name}` names both params[{j}] and params[{i}]; parameter names must be distinct"
            )));
        }
        specs.push(ParamSpec::new(&name, lo, hi, log));
    }
    if specs.is_empty() {
        return Err(CallbackError::new_err(format!("{owner}.params is empty")));
    }
    Ok(specs)
}

/// The `name` and checked `params` of a user's class (`kind`: "model
/// class" or "policy class"), which must have the method `method`.
fn class_header(
    object: &Bound<'_, PyAny>,
    kind: &str,
    method: &str,
) -> PyResult<(String, Vec<ParamSpec>)> {
    if !object.hasattr(method)? {
        return Err(CallbackError::new_err(format!(
            "the {kind} has no `{method}` method"
        )));
    }
    let name = object
        .getattr("name")
        .map_err(|_| CallbackError::new_err(format!("the {kind} has no `name`")))?;
    // Model files record the name, and a loaded fit is checked against it:
    // a class that leaves the base class's empty name is named by its type.
    let name: String = match name.extract::<String>() {
        Ok(n) if !n.trim().is_empty() => n,
        Ok(_) => object.get_type().qualname()?.to_string(),
        Err(_) => {
            return Err(CallbackError::new_err(format!(
                "the {kind}'s `name` must be a string (model files record it), got {}",
                name.repr()?
            )))
        }
    };
    let params = param_specs(&format!("{kind} `{name}`"), &object.getattr("params")?)?;
    Ok((name, params))
}

/// A user's `rbms.ModelClass`: `predict(theta, states, actions)` over
/// action *values*, returning next states.
pub struct PyModelClass {
    object: Py<PyAny>,
    name: String,
    params: Vec<ParamSpec>,
    dim: usize,
    action_values: Vec<f64>,
    guard: Arc<Guard>,
    pub count: CallCount,
}

impl PyModelClass {
    /// The user's object (what a pickled domain is rebuilt with).
    pub fn object(&self) -> &Py<PyAny> {
        &self.object
    }

    /// Read `name` and `params` from `object` for a task of state
    /// dimension `dim` and these action values.
    pub fn new(
        object: &Bound<'_, PyAny>,
        dim: usize,
        action_values: Vec<f64>,
        guard: Arc<Guard>,
    ) -> PyResult<Self> {
        let (name, params) = class_header(object, "model class", "predict")?;
        Ok(Self {
            object: object.clone().unbind(),
            name,
            params,
            dim,
            action_values,
            guard,
            count: CallCount::default(),
        })
    }

    fn call(
        &self,
        theta: &[f64],
        states: &[f64],
        actions: &[usize],
        next: &mut [f64],
    ) -> PyResult<()> {
        self.guard.call_python(|py| {
            let values: Vec<f64> = actions.iter().map(|&a| self.action_values[a]).collect();
            let out = self.object.bind(py).call_method1(
                "predict",
                (
                    PyArray1::from_slice(py, theta),
                    matrix(py, states, self.dim)?,
                    PyArray1::from_vec(py, values),
                ),
            )?;
            let who = format!("model class `{}`.predict", self.name);
            checked_f64_into(&out, &who, &[actions.len(), self.dim], next)
        })
    }
}

impl ModelClass for PyModelClass {
    fn name(&self) -> &str {
        &self.name
    }

    fn params(&self) -> &[ParamSpec] {
        &self.params
    }

    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        self.predict_batch(theta, s, &[a], next)
    }

    fn predict_batch(&self, theta: &[f64], states: &[f64], actions: &[usize], next: &mut [f64]) {
        if actions.is_empty() {
            return;
        }
        if !self.guard.stopped() {
            self.count.add(actions.len());
            match self.call(theta, states, actions, next) {
                Ok(()) => return,
                Err(e) => self.guard.fail(e),
            }
        }
        next.copy_from_slice(states);
    }

    fn batch_rows(&self) -> usize {
        PYTHON_BATCH_ROWS
    }
}

/// A user's `rbms.PolicyClass`: `act(theta, states) -> action indices`.
/// An MFMC estimate asks for the actions at every logged next state in one
/// call (its episodes only ever act there, and at their start states, one
/// at a time).
pub struct PyPolicyClass {
    object: Py<PyAny>,
    name: String,
    params: Vec<ParamSpec>,
    dim: usize,
    actions: usize,
    guard: Arc<Guard>,
    pub count: CallCount,
}

impl PyPolicyClass {
    /// The user's object (what a pickled domain is rebuilt with).
    pub fn object(&self) -> &Py<PyAny> {
        &self.object
    }

    /// Read `name` and `params` from `object` for a task of state
    /// dimension `dim` with `actions` actions.
    pub fn new(
        object: &Bound<'_, PyAny>,
        dim: usize,
        actions: usize,
        guard: Arc<Guard>,
    ) -> PyResult<Self> {
        let (name, params) = class_header(object, "policy class", "act")?;
        Ok(Self {
            object: object.clone().unbind(),
            name,
            params,
            dim,
            actions,
            guard,
            count: CallCount::default(),
        })
    }

    /// `act(theta, states)` for `out.len()` states: one Python call, its
    /// result checked (an integer array of shape `(N,)` with indices
    /// below the action count).
    fn call(&self, theta: &[f64], states: &[f64], out: &mut [usize]) -> PyResult<()> {
        self.guard.call_python(|py| {
            let result = self.object.bind(py).call_method1(
                "act",
                (
                    PyArray1::from_slice(py, theta),
                    matrix(py, states, self.dim)?,
                ),
            )?;
            let who = format!("policy class `{}`.act", self.name);
            let np = py.import("numpy")?;
            let array = np.call_method1("asarray", (&result,))?;
            let shape: Vec<usize> = array.getattr("shape")?.extract()?;
            let kind: String = array.getattr("dtype")?.getattr("kind")?.extract()?;
            if shape != [out.len()] || !matches!(kind.as_str(), "i" | "u") {
                return Err(CallbackError::new_err(format!(
                    "{who} must return an integer array of shape ({},), got shape {shape:?} of dtype kind `{kind}`",
                    out.len()
                )));
            }
            // Read in the returned signedness, so every value is shown as returned.
            if kind == "u" {
                action_indices::<u64>(&array, "uint64", self.actions, &who, out)
            } else {
                action_indices::<i64>(&array, "int64", self.actions, &who, out)
            }
        })
    }
}

/// The integer `array` (of `out`'s length), widened to `dtype` (`T`), as
/// indices below `actions` into `out`; a `CallbackError` naming `who` and
/// the first value that is not one.
fn action_indices<T>(
    array: &Bound<'_, PyAny>,
    dtype: &str,
    actions: usize,
    who: &str,
    out: &mut [usize],
) -> PyResult<()>
where
    T: numpy::Element + Copy + std::fmt::Display + TryInto<usize>,
{
    let wide = array.call_method1("astype", (dtype,))?;
    let wide = wide.downcast::<PyArray1<T>>()?.readonly();
    for (o, &a) in out.iter_mut().zip(wide.as_array().iter()) {
        *o = a.try_into().ok().filter(|&i| i < actions).ok_or_else(|| {
            CallbackError::new_err(format!(
                "{who} returned {a}, not an action index 0 to {}",
                actions - 1
            ))
        })?;
    }
    Ok(())
}

impl PolicyClass for PyPolicyClass {
    fn name(&self) -> &str {
        &self.name
    }

    fn params(&self) -> &[ParamSpec] {
        &self.params
    }

    fn act(&self, theta: &[f64], s: &[f64]) -> usize {
        let mut a = [0];
        self.act_batch(theta, s, &mut a);
        a[0]
    }

    fn act_batch(&self, theta: &[f64], states: &[f64], actions: &mut [usize]) {
        if actions.is_empty() {
            return;
        }
        if !self.guard.stopped() {
            self.count.add(actions.len());
            match self.call(theta, states, actions) {
                Ok(()) => return,
                Err(e) => self.guard.fail(e),
            }
        }
        // A placeholder the core can use; the call raises the error.
        actions.fill(0);
    }

    fn batch_rows(&self) -> usize {
        PYTHON_BATCH_ROWS
    }
}

/// A task defined in Python (`rbms.Task`): vectorised `reward(states)` and
/// `is_terminal(states)`, evaluation starts drawn uniformly from a list.
pub struct PyTask {
    space: StateSpace,
    actions: ActionSet,
    horizon: usize,
    reward: Py<PyAny>,
    is_terminal: Py<PyAny>,
    starts: Vec<f64>,
    reward_bounds: (f64, f64),
    guard: Arc<Guard>,
    pub count: CallCount,
}

/// What [`PyTask::new`] reads from an `rbms.Task`.
pub struct TaskParts {
    /// Names, box and periodic dimensions, checked.
    pub space: StateSpace,
    pub action_values: Vec<f64>,
    pub horizon: usize,
    pub reward: Py<PyAny>,
    pub is_terminal: Py<PyAny>,
    pub starts: Vec<f64>,
    pub reward_bounds: (f64, f64),
}

impl PyTask {
    pub fn new(parts: TaskParts, guard: Arc<Guard>) -> Self {
        Self {
            space: parts.space,
            actions: ActionSet::new(parts.action_values),
            horizon: parts.horizon,
            reward: parts.reward,
            is_terminal: parts.is_terminal,
            starts: parts.starts,
            reward_bounds: parts.reward_bounds,
            guard,
            count: CallCount::default(),
        }
    }

    /// Call `f` (the task's `which`) on `states`, read by `read` into `out`.
    fn call<T: Default + Clone>(
        &self,
        f: &Py<PyAny>,
        which: &str,
        states: &[f64],
        out: &mut [T],
        read: impl Fn(&Bound<'_, PyAny>, &str, usize) -> PyResult<Vec<T>>,
    ) {
        if !self.guard.stopped() {
            self.count.add(out.len());
            let result = self.guard.call_python(|py| {
                let got = f.bind(py).call1((matrix(py, states, self.space.dim())?,))?;
                read(&got, &format!("task.{which}"), out.len())
            });
            match result {
                Ok(values) => return out.clone_from_slice(&values),
                Err(e) => self.guard.fail(e),
            }
        }
        out.fill(T::default());
    }
}

impl Task for PyTask {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }

    fn actions(&self) -> &ActionSet {
        &self.actions
    }

    fn reward(&self, s: &[f64]) -> f64 {
        let mut r = [0.0];
        self.reward_batch(s, &mut r);
        r[0]
    }

    fn reward_bounds(&self) -> (f64, f64) {
        self.reward_bounds
    }

    fn is_terminal(&self, s: &[f64]) -> bool {
        let mut t = [false];
        self.terminal_batch(s, &mut t);
        t[0]
    }

    fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
        let d = self.space.dim();
        let i = rand::Rng::random_range(rng, 0..self.starts.len() / d);
        s.copy_from_slice(&self.starts[i * d..(i + 1) * d]);
    }

    fn horizon(&self) -> usize {
        self.horizon
    }

    fn reward_batch(&self, states: &[f64], reward: &mut [f64]) {
        self.call(&self.reward, "reward", states, reward, |got, who, n| {
            let v = checked_f64(
                &got.py()
                    .import("numpy")?
                    .call_method1("asarray", (got, "float64"))?,
                who,
                &[n],
            )?;
            match v.iter().find(|r| !r.is_finite()) {
                Some(r) => Err(CallbackError::new_err(format!(
                    "{who} returned a non-finite reward {r}"
                ))),
                None => Ok(v),
            }
        })
    }

    fn terminal_batch(&self, states: &[f64], terminal: &mut [bool]) {
        self.call(
            &self.is_terminal,
            "is_terminal",
            states,
            terminal,
            checked_bool,
        )
    }
}

/// A true system given as `true_step(state, action_value, rng)` (a numpy
/// `Generator` seeded from the rollout's own stream at every step, so
/// results do not depend on threads).
pub struct PyTrueSystem<T: Task> {
    pub task: Arc<T>,
    step: Py<PyAny>,
    guard: Arc<Guard>,
}

impl<T: Task> PyTrueSystem<T> {
    pub fn new(task: Arc<T>, step: Py<PyAny>, guard: Arc<Guard>) -> Self {
        Self { task, step, guard }
    }
}

impl<T: Task> TrueSystem for PyTrueSystem<T> {
    fn task(&self) -> &dyn Task {
        self.task.as_ref()
    }

    /// Only when the user declared the domain thread-safe: a Python
    /// simulator (MuJoCo's, say) usually keeps state of its own.
    fn concurrent(&self) -> bool {
        self.guard.thread_safe()
    }

    fn step(&self, s: &[f64], _hidden: &mut [f64], a: usize, rng: &mut SimRng, next: &mut [f64]) {
        let seed: u64 = rand::Rng::random(rng);
        if !self.guard.stopped() {
            let result = self.guard.call_python(|py| -> PyResult<Vec<f64>> {
                let generator = py
                    .import("numpy.random")?
                    .call_method1("default_rng", (seed,))?;
                let value = self.task.actions().value(a);
                let out =
                    self.step
                        .bind(py)
                        .call1((PyArray1::from_slice(py, s), value, generator))?;
                let out = py
                    .import("numpy")?
                    .call_method1("asarray", (out, "float64"))?;
                let v = checked_f64(&out, "true_step", &[s.len()])?;
                if v.iter().any(|x| !x.is_finite()) {
                    return Err(CallbackError::new_err(format!(
                        "true_step returned a non-finite state {v:?}"
                    )));
                }
                Ok(v)
            });
            match result {
                Ok(v) => return next.copy_from_slice(&v),
                Err(e) => self.guard.fail(e),
            }
        }
        next.copy_from_slice(s);
    }
}
