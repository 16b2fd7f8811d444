//! `rbms.Domain`: a built-in domain (optionally with the user's model
//! class), or a custom one from an `rbms.Task` and a model class.

use std::sync::atomic::Ordering;
use std::sync::Arc;

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use pyo3::PyTypeInfo;
use rbms_core::distance::{ActionTerm, DistanceSpec};
use rbms_core::domains::registry::{BuiltDomain, Registry};
use rbms_core::domains::{Domain, DomainOptions, Simulator};
use rbms_core::grid::{Axis, Grid, GridSpec};
use rbms_core::rng::SimRng;
use rbms_core::rollout::{StartDistribution, UniformRandom};
use rbms_core::task::{ModelClass, ParamSpec, PolicyClass, StateSpace, Task};

use crate::callbacks::{PyModelClass, PyPolicyClass, PyTask, PyTrueSystem, TaskParts};
use crate::convert::{integer, kwargs_to_map, rebuilder, to_py, wide_int, wide_ints, Reduced};
use crate::errors::{CallbackError, RaiseAs, SettingsError};
use crate::guard::Guard;

/// A built-in domain whose model class, policy class or both are the
/// user's.
struct WithClasses {
    inner: Box<dyn Domain>,
    class: Option<Arc<PyModelClass>>,
    policies: Option<Arc<PyPolicyClass>>,
}

impl Domain for WithClasses {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn task(&self) -> &dyn Task {
        self.inner.task()
    }
    fn model_class(&self) -> &dyn ModelClass {
        match &self.class {
            Some(c) => c.as_ref(),
            None => self.inner.model_class(),
        }
    }
    fn policy_class(&self) -> Option<&dyn PolicyClass> {
        match &self.policies {
            Some(p) => Some(p.as_ref()),
            None => self.inner.policy_class(),
        }
    }
    fn grid(&self) -> GridSpec {
        self.inner.grid()
    }
    fn distance(&self) -> DistanceSpec {
        self.inner.distance()
    }
    fn simulator(&self) -> Option<Simulator<'_>> {
        self.inner.simulator()
    }
    fn options(&self) -> DomainOptions<'_> {
        self.inner.options()
    }
}

/// The user's policy class for `task`, if one was given.
fn policy_classes(
    object: Option<&Bound<'_, PyAny>>,
    task: &dyn Task,
    guard: &Arc<Guard>,
) -> PyResult<Option<Arc<PyPolicyClass>>> {
    object
        .map(|o| {
            PyPolicyClass::new(o, task.state_dim(), task.actions().len(), guard.clone())
                .map(Arc::new)
        })
        .transpose()
}

/// Training episodes of a custom domain start where evaluations do.
struct TaskStarts(Arc<PyTask>);

impl StartDistribution for TaskStarts {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
        self.0.sample_start(rng, s)
    }
}

/// A domain defined in Python: task, model class, grid, distance and an
/// optional true step (then data can be collected with a uniformly random
/// policy and policies evaluated).
struct CustomDomain {
    name: String,
    task: Arc<PyTask>,
    class: Arc<PyModelClass>,
    policies: Option<Arc<PyPolicyClass>>,
    grid: GridSpec,
    distance: DistanceSpec,
    system: Option<(PyTrueSystem<PyTask>, TaskStarts, UniformRandom)>,
}

impl Domain for CustomDomain {
    fn name(&self) -> &str {
        &self.name
    }
    fn task(&self) -> &dyn Task {
        self.task.as_ref()
    }
    fn model_class(&self) -> &dyn ModelClass {
        self.class.as_ref()
    }
    fn policy_class(&self) -> Option<&dyn PolicyClass> {
        self.policies.as_deref().map(|p| p as &dyn PolicyClass)
    }
    fn grid(&self) -> GridSpec {
        self.grid.clone()
    }
    fn distance(&self) -> DistanceSpec {
        self.distance.clone()
    }
    fn simulator(&self) -> Option<Simulator<'_>> {
        self.system
            .as_ref()
            .map(|(system, starts, behaviour)| Simulator {
                system,
                training_starts: starts,
                behaviour,
                true_dynamics: None,
            })
    }
}

/// A decision problem, a model class and a planner grid: what every other
/// call of the package takes.
///
/// ``Domain(name, **settings)`` is a built-in domain (:func:`domains` lists
/// them) with the command line's ``--set`` settings; a bad key or value is
/// a :class:`rbms.SettingsError` naming the key. ``model_class`` (an
/// :class:`rbms.ModelClass`) and ``policy_class`` (an
/// :class:`rbms.PolicyClass`) replace the built-in classes;
/// ``thread_safe`` is as for :meth:`custom` (it concerns the user's classes
/// only). :meth:`custom` builds a domain from a task written in Python.
#[pyclass(name = "Domain", module = "rbms._native", frozen)]
pub struct PyDomain {
    pub built: BuiltDomain,
    pub guard: Arc<Guard>,
    class: Option<Arc<PyModelClass>>,
    policies: Option<Arc<PyPolicyClass>>,
    task: Option<Arc<PyTask>>,
    /// How to make it again, for pickling.
    recipe: Recipe,
}

/// The call that makes a domain again, from what it was built from (not
/// from the user's arguments, which may have changed since): the
/// arguments are the user's classes and callables, and otherwise values
/// the domain parsed.
enum Recipe {
    /// `Domain(name, model_class=, policy_class=, thread_safe=,
    /// **settings)`, with the domain's effective settings and the classes
    /// it holds.
    Builtin,
    /// `Domain.custom(**kwargs)`, the task an `rbms.Task` of the values
    /// read from the user's.
    Custom(Py<PyDict>),
}

impl PyDomain {
    pub fn domain(&self) -> &dyn Domain {
        self.built.domain.as_ref()
    }
}

/// `obj` as finite float64 numbers, flattened; an `X` naming `what`
/// otherwise.
fn floats<X: PyTypeInfo>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = obj
        .py()
        .import("numpy")?
        .call_method1("asarray", (obj, "float64"))?
        .call_method1("reshape", (-1,))?
        .call_method0("tolist")?
        .extract()
        .map_err(|_| PyErr::new::<X, _>(format!("{what} must be numbers")))?;
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(PyErr::new::<X, _>(format!(
            "{what} holds a non-finite value {x}"
        )));
    }
    Ok(v)
}

/// Parameter boxes as `rbms.Param` objects.
fn py_params<'py>(py: Python<'py>, specs: &[ParamSpec]) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let param = py.import("rbms")?.getattr("Param")?;
    specs
        .iter()
        .map(|p| param.call1((p.name.as_str(), p.lo, p.hi, p.log_scale)))
        .collect()
}

/// The state dimensions an `rbms.Task` declares periodic: `task.periodic`,
/// a sequence of distinct state names (absent or `None`: none).
fn periodic_dims(task: &Bound<'_, PyAny>, names: &[String]) -> PyResult<Vec<usize>> {
    let declared = match task.getattr("periodic") {
        Ok(p) if !p.is_none() => p,
        _ => return Ok(Vec::new()),
    };
    if declared.is_instance_of::<PyString>() {
        return Err(CallbackError::new_err(
            "task.periodic must be a sequence of state names, not one string",
        ));
    }
    let declared: Vec<String> = declared
        .extract()
        .map_err(|_| CallbackError::new_err("task.periodic must be a sequence of state names"))?;
    let mut dims = Vec::with_capacity(declared.len());
    for name in &declared {
        let d = names.iter().position(|n| n == name).ok_or_else(|| {
            CallbackError::new_err(format!(
                "task.periodic: `{name}` is not a state name (state_names are {names:?})"
            ))
        })?;
        if dims.contains(&d) {
            return Err(CallbackError::new_err(format!(
                "task.periodic: `{name}` appears twice"
            )));
        }
        dims.push(d);
    }
    Ok(dims)
}

/// Attribute `name` of an `rbms.Task`; a `CallbackError` if it has none.
fn task_field<'py>(task: &Bound<'py, PyAny>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    task.getattr(name)
        .map_err(|_| CallbackError::new_err(format!("task has no attribute `{name}`")))
}

/// The characters a state name cannot hold: it names columns of the
/// dataset file (`x` and `next_x`), whose header is split at commas and
/// lines, and quotes would be read as CSV quoting.
const NAME_BREAKERS: [char; 4] = [',', '"', '\n', '\r'];

/// `task.state_names`, checked: at least one, each a distinct, non-empty
/// name the dataset file can hold as a column name, so that
/// `Dataset.to_csv` writes a file `Dataset.from_csv` reads back.
fn state_names(task: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    let names: Vec<String> = task_field(task, "state_names")?.extract()?;
    if names.is_empty() {
        return Err(CallbackError::new_err("task.state_names is empty"));
    }
    for (i, name) in names.iter().enumerate() {
        let what = format!("task.state_names[{i}] = {name:?}");
        if name.is_empty() {
            return Err(CallbackError::new_err(format!("{what} is empty")));
        }
        if let Some(c) = name.chars().find(|c| NAME_BREAKERS.contains(c)) {
            return Err(CallbackError::new_err(format!(
                "{what} holds {c:?}: a state name is a column name of the dataset file, \
                 which cannot hold a comma, a double quote or a line break"
            )));
        }
        if name.trim() != name {
            return Err(CallbackError::new_err(format!(
                "{what} starts or ends with whitespace, which the dataset file's reader trims"
            )));
        }
        if let Some(j) = names[..i].iter().position(|n| n == name) {
            return Err(CallbackError::new_err(format!(
                "task.state_names: `{name}` names both dimension {j} and dimension {i}"
            )));
        }
    }
    Ok(names)
}

/// The state space an `rbms.Task` declares: its checked state names, a
/// box `low < high` of one bound per name, and its periodic dimensions.
fn state_space(task: &Bound<'_, PyAny>) -> PyResult<StateSpace> {
    let names = state_names(task)?;
    let d = names.len();
    let bound = |field: &str| {
        let what = format!("task.{field}");
        let values = floats::<CallbackError>(&task_field(task, field)?, &what)?;
        if values.len() != d {
            return Err(CallbackError::new_err(format!(
                "{what} has {} entries, one per state name ({d}) expected",
                values.len()
            )));
        }
        Ok(values)
    };
    let (low, high) = (bound("low")?, bound("high")?);
    if let Some(i) = (0..d).find(|&i| low[i] >= high[i]) {
        return Err(CallbackError::new_err(format!(
            "task: low[{i}] = {} must be below high[{i}] = {}",
            low[i], high[i]
        )));
    }
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    StateSpace::new(&name_refs, &low, &high)
        .with_periodic(&periodic_dims(task, &names)?)
        .map_err(|e| CallbackError::new_err(format!("task.{}: {}", e.field, e.reason)))
}

/// Read and check the rest of an `rbms.Task` over its checked state
/// `space`, and the planner grid `spec` over that space.
fn task_parts(task: &Bound<'_, PyAny>, space: StateSpace, spec: &GridSpec) -> PyResult<TaskParts> {
    let get = |name: &str| task_field(task, name);
    let d = space.dim();
    let grid = Grid::new(spec.clone(), &space)
        .map_err(|e| SettingsError::new_err(format!("grid: {e}")))?;
    let action_values = floats::<CallbackError>(&get("action_values")?, "task.action_values")?;
    if !rbms_core::task::ACTION_COUNT_RANGE.contains(&action_values.len()) {
        return Err(CallbackError::new_err(format!(
            "task.action_values: need 2 to 21 actions, got {}",
            action_values.len()
        )));
    }
    // Ordered like every built-in action set, and distinct: data given by
    // action value (`domain=`, a CSV file's declaration) find an index by it.
    if !action_values.windows(2).all(|w| w[0] < w[1]) {
        return Err(CallbackError::new_err(format!(
            "task.action_values must be strictly increasing, got {action_values:?}"
        )));
    }
    // A bad task field is the task's error, this one too.
    let horizon = integer("task.horizon", wide_int(&get("horizon")?)?, 1)
        .map_err(|e| CallbackError::new_err(e.value(task.py()).to_string()))?;
    let start_states = get("start_states")?;
    let shape: Vec<usize> = task
        .py()
        .import("numpy")?
        .call_method1("shape", (&start_states,))?
        .extract()?;
    if shape.len() != 2 || shape[1] != d || shape[0] == 0 {
        return Err(CallbackError::new_err(format!(
            "task.start_states must have shape (M, {d}) with M >= 1, got {shape:?}"
        )));
    }
    let starts = floats::<CallbackError>(&start_states, "task.start_states")?;
    let reward = get("reward")?.unbind();
    let is_terminal = get("is_terminal")?.unbind();
    let range = get("reward_range")?;
    let reward_bounds = if range.is_none() {
        // The planner grid covers the states that matter: the rewards there.
        let py = task.py();
        let mut nodes = vec![0.0; grid.len() * d];
        for (n, s) in nodes.chunks_exact_mut(d).enumerate() {
            grid.node_state(n, s);
        }
        let states = PyArray1::from_vec(py, nodes).reshape([grid.len(), d])?;
        let r = floats::<CallbackError>(
            &reward.bind(py).call1((states,))?,
            "task.reward(grid nodes)",
        )?;
        r.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            })
    } else {
        let r: (f64, f64) = range.extract()?;
        if !(r.0.is_finite() && r.1.is_finite() && r.0 <= r.1) {
            return Err(CallbackError::new_err(
                "task.reward_range must be finite (lo, hi), lo <= hi",
            ));
        }
        r
    };
    Ok(TaskParts {
        space,
        action_values,
        horizon,
        reward,
        is_terminal,
        starts,
        reward_bounds,
    })
}

/// The task of a custom domain as the domain read it: an `rbms.Task` of
/// the parsed values (the reward range too, so the rebuilt domain need not
/// compute it again) and the user's callables.
fn task_as_read<'py>(py: Python<'py>, parts: &TaskParts) -> PyResult<Bound<'py, PyAny>> {
    let space = &parts.space;
    let d = space.dim();
    let periodic: Vec<&String> = space
        .names
        .iter()
        .zip(&space.periodic)
        .filter(|(_, &p)| p)
        .map(|(n, _)| n)
        .collect();
    let kwargs = PyDict::new(py);
    kwargs.set_item("state_names", &space.names)?;
    kwargs.set_item("low", &space.lo)?;
    kwargs.set_item("high", &space.hi)?;
    kwargs.set_item("action_values", &parts.action_values)?;
    kwargs.set_item("horizon", parts.horizon)?;
    kwargs.set_item("reward", &parts.reward)?;
    kwargs.set_item("is_terminal", &parts.is_terminal)?;
    kwargs.set_item(
        "start_states",
        PyArray1::from_slice(py, &parts.starts).reshape([parts.starts.len() / d, d])?,
    )?;
    kwargs.set_item("reward_range", parts.reward_bounds)?;
    kwargs.set_item("periodic", periodic)?;
    py.import("rbms")?.getattr("Task")?.call((), Some(&kwargs))
}

#[pymethods]
impl PyDomain {
    /// A built-in domain, optionally with the user's classes (the class
    /// docs say how).
    #[new]
    #[pyo3(signature = (name, model_class=None, policy_class=None, thread_safe=false, **settings))]
    fn new(
        name: &str,
        model_class: Option<&Bound<'_, PyAny>>,
        policy_class: Option<&Bound<'_, PyAny>>,
        thread_safe: bool,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let built = Registry::builtin()
            .build(name, kwargs_to_map(settings)?)
            .raise_as::<SettingsError>()?;
        let recipe = Recipe::Builtin;
        let guard = Arc::new(Guard::new(thread_safe));
        if model_class.is_none() && policy_class.is_none() {
            return Ok(Self {
                built,
                guard,
                class: None,
                policies: None,
                task: None,
                recipe,
            });
        }
        let task = built.domain.task();
        let class = model_class
            .map(|object| {
                PyModelClass::new(
                    object,
                    task.state_dim(),
                    task.actions().values().to_vec(),
                    guard.clone(),
                )
                .map(Arc::new)
            })
            .transpose()?;
        let policies = policy_classes(policy_class, task, &guard)?;
        let BuiltDomain {
            name,
            domain,
            settings,
        } = built;
        Ok(Self {
            built: BuiltDomain {
                name,
                domain: Box::new(WithClasses {
                    inner: domain,
                    class: class.clone(),
                    policies: policies.clone(),
                }),
                settings,
            },
            guard,
            class,
            policies,
            task: None,
            recipe,
        })
    }

    /// A domain from an :class:`rbms.Task`, a model class and grid point
    /// counts per state dimension (a periodic dimension of the task, see
    /// :class:`rbms.Task`, wraps: its last grid point is its first). The
    /// planner's grid has 2 to 4 axes, so the task's state 2 to 4
    /// dimensions.
    /// ``distance_weights`` weigh the state dimensions in the MFMC distance
    /// (default: each by the inverse of its range).
    /// ``true_step(state, action_value, rng)`` makes :meth:`collect` and
    /// :meth:`evaluate` available; ``policy_class`` makes
    /// ``method="rbms-ps"`` available.
    ///
    /// Threading. By default rbms never runs two of the domain's callbacks
    /// (``true_step``, the model class's ``predict``, the policy class's
    /// ``act``, the task's ``reward`` and ``is_terminal``) at the same time,
    /// even where a callback releases the GIL (numpy on large arrays, a
    /// MuJoCo step), so a simulator with state of its own needs no lock.
    /// ``true_step`` is moreover called in the order of a single thread
    /// (every step of rollout 0, then of rollout 1, ...), so
    /// :meth:`collect`, :meth:`evaluate` and :func:`rbms.sensitivity` give
    /// the same numbers for any thread count (``RAYON_NUM_THREADS``) even if
    /// it carries state between calls. The other callbacks are called in an
    /// order that depends on the thread count, so they must be functions of
    /// their arguments; they are (the core's work around them stays
    /// parallel). ``thread_safe=True`` declares every callback safe to run
    /// on several threads at once: the lock is dropped and rollouts run in
    /// parallel; results stay the same only if ``true_step`` depends on its
    /// arguments alone (its ``rng`` is seeded from the rollout's own
    /// stream).
    #[staticmethod]
    #[pyo3(signature = (task, model_class, grid, distance_weights=None, true_step=None, name="custom", policy_class=None, thread_safe=false))]
    #[allow(clippy::too_many_arguments)]
    fn custom(
        task: &Bound<'_, PyAny>,
        model_class: &Bound<'_, PyAny>,
        #[pyo3(from_py_with = wide_ints)] grid: Vec<i128>,
        distance_weights: Option<&Bound<'_, PyAny>>,
        true_step: Option<&Bound<'_, PyAny>>,
        name: &str,
        policy_class: Option<&Bound<'_, PyAny>>,
        thread_safe: bool,
    ) -> PyResult<Self> {
        let py = task.py();
        let space = state_space(task)?;
        if grid.len() != space.dim() {
            return Err(SettingsError::new_err(format!(
                "grid: one point count per state dimension ({}), got {}",
                space.dim(),
                grid.len()
            )));
        }
        let axes = grid
            .iter()
            .enumerate()
            .map(|(dim, &points)| {
                Ok(Axis {
                    dim,
                    lo: space.lo[dim],
                    hi: space.hi[dim],
                    points: integer(&format!("grid[{dim}]"), points, 0)?,
                })
            })
            .collect::<PyResult<_>>()?;
        let spec = GridSpec::new(axes, space.lo.clone());
        let guard = Arc::new(Guard::new(thread_safe));
        let parts = task_parts(task, space, &spec)?;
        let recipe = PyDict::new(py);
        recipe.set_item("task", task_as_read(py, &parts)?)?;
        recipe.set_item("model_class", model_class)?;
        recipe.set_item("grid", grid.clone())?;
        recipe.set_item("true_step", true_step)?;
        recipe.set_item("name", name)?;
        recipe.set_item("policy_class", policy_class)?;
        recipe.set_item("thread_safe", thread_safe)?;
        let task = Arc::new(PyTask::new(parts, guard.clone()));
        let class = Arc::new(PyModelClass::new(
            model_class,
            task.state_dim(),
            task.actions().values().to_vec(),
            guard.clone(),
        )?);
        let policies = policy_classes(policy_class, task.as_ref(), &guard)?;
        let distance = match distance_weights {
            None => DistanceSpec::range_normalised(task.state_space()),
            Some(w) => {
                let weights = floats::<SettingsError>(w, "distance_weights")?;
                if weights.len() != task.state_dim() || weights.iter().any(|&x| x < 0.0) {
                    return Err(SettingsError::new_err(format!(
                        "distance_weights: {} non-negative weights, one per state dimension",
                        task.state_dim()
                    )));
                }
                recipe.set_item("distance_weights", weights.clone())?;
                DistanceSpec {
                    weights,
                    action: ActionTerm::Exact,
                }
            }
        };
        let system = true_step.map(|step| {
            (
                PyTrueSystem::new(task.clone(), step.clone().unbind(), guard.clone()),
                TaskStarts(task.clone()),
                UniformRandom {
                    actions: task.actions().len(),
                },
            )
        });
        Ok(Self {
            built: BuiltDomain {
                name: name.to_string(),
                domain: Box::new(CustomDomain {
                    name: name.to_string(),
                    task: task.clone(),
                    class: class.clone(),
                    policies: policies.clone(),
                    grid: spec,
                    distance,
                    system,
                }),
                settings: Default::default(),
            },
            guard,
            class: Some(class),
            policies,
            task: Some(task),
            recipe: Recipe::Custom(recipe.unbind()),
        })
    }

    /// Pickling: the constructor call that makes the domain again, from
    /// the values it was built from and the user's classes (and task
    /// callables and ``true_step``), which must pickle too; unpickling
    /// builds the domain afresh.
    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Reduced<'py, (bool, Bound<'py, PyDict>)>> {
        let (custom, kwargs) = match &self.recipe {
            Recipe::Builtin => {
                let kwargs = to_py(py, &self.built.settings)?.downcast_into::<PyDict>()?;
                kwargs.set_item("name", &self.built.name)?;
                kwargs.set_item("model_class", self.class.as_ref().map(|c| c.object()))?;
                kwargs.set_item("policy_class", self.policies.as_ref().map(|p| p.object()))?;
                kwargs.set_item("thread_safe", self.guard.thread_safe())?;
                (false, kwargs)
            }
            Recipe::Custom(kwargs) => (true, kwargs.bind(py).clone()),
        };
        Ok((rebuilder(py, "_domain_from_recipe")?, (custom, kwargs)))
    }

    /// The registered name (or the custom domain's).
    #[getter]
    fn name(&self) -> String {
        self.built.name.clone()
    }

    /// Every setting's effective value (defaults included); empty for a
    /// custom domain.
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.built.settings)
    }

    /// The names of the observed state's dimensions.
    #[getter]
    fn state_names(&self) -> Vec<String> {
        self.domain().task().state_space().names.clone()
    }

    /// The names of the periodic (angle) state dimensions, in state order.
    #[getter]
    fn periodic(&self) -> Vec<String> {
        let space = self.domain().task().state_space();
        space
            .names
            .iter()
            .zip(&space.periodic)
            .filter(|(_, &p)| p)
            .map(|(n, _)| n.clone())
            .collect()
    }

    /// The state space's lower corner.
    #[getter]
    fn low<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.domain().task().state_space().lo)
    }

    /// The state space's upper corner.
    #[getter]
    fn high<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.domain().task().state_space().hi)
    }

    /// The action values; datasets and policies use indices into them.
    #[getter]
    fn action_values(&self) -> Vec<f64> {
        self.domain().task().actions().values().to_vec()
    }

    /// The episode length ``T``.
    #[getter]
    fn horizon(&self) -> usize {
        self.domain().task().horizon()
    }

    /// The model class's name.
    #[getter]
    fn model_class(&self) -> String {
        self.domain().model_class().name().to_string()
    }

    /// The model class's parameters, each an :class:`rbms.Param`.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        py_params(py, self.domain().model_class().params())
    }

    /// The policy class's name (``None`` where the domain has none).
    #[getter]
    fn policy_class(&self) -> Option<String> {
        self.domain().policy_class().map(|p| p.name().to_string())
    }

    /// The policy class's parameters, each an :class:`rbms.Param` (empty
    /// where the domain has none).
    #[getter]
    fn policy_params<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyAny>>> {
        py_params(py, self.domain().policy_class().map_or(&[], |c| c.params()))
    }

    /// Whether the domain has a true system (to collect data from and
    /// evaluate on).
    #[getter]
    fn has_true_system(&self) -> bool {
        self.domain().simulator().is_some()
    }

    /// The calls into Python so far: ``predict_calls``, ``predict_rows``,
    /// ``task_calls``, ``task_rows`` and ``act_calls`` (zeros for built-in
    /// classes).
    fn callback_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let get = |c: Option<&crate::callbacks::CallCount>| {
            c.map_or((0, 0), |c| {
                (
                    c.calls.load(Ordering::Relaxed),
                    c.rows.load(Ordering::Relaxed),
                )
            })
        };
        let (pc, pr) = get(self.class.as_deref().map(|c| &c.count));
        let (tc, tr) = get(self.task.as_deref().map(|t| &t.count));
        d.set_item("predict_calls", pc)?;
        d.set_item("predict_rows", pr)?;
        d.set_item("task_calls", tc)?;
        d.set_item("task_rows", tr)?;
        let (ac, _) = get(self.policies.as_deref().map(|p| &p.count));
        d.set_item("act_calls", ac)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Domain({:?}, model_class={:?})",
            self.built.name,
            self.domain().model_class().name()
        )
    }
}

/// A pickled domain back (see `Domain.__reduce__`): `Domain.custom(**kwargs)`
/// when `custom`, else `Domain(**kwargs)`.
#[pyfunction]
pub fn _domain_from_recipe<'py>(
    py: Python<'py>,
    custom: bool,
    kwargs: &Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyAny>> {
    let domain = py.get_type::<PyDomain>();
    if custom {
        domain.getattr("custom")?.call((), Some(kwargs))
    } else {
        domain.call((), Some(kwargs))
    }
}
