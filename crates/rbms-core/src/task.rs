//! The small traits a user implements to plug in a system and a model class.
//!
//! * [`Task`]: what is being optimised (states, actions, reward, terminal
//!   test, start distribution, horizon). Shared by the true system and every
//!   model of it.
//! * [`TrueSystem`]: the real (here: simulated) stochastic system, which may
//!   carry hidden state the learner never observes.
//! * [`Dynamics`]: a deterministic one-step prediction, what the planner
//!   consumes (a model class at fixed parameters, or the true system's own
//!   noise-free dynamics).
//! * [`ModelClass`]: a parameterised family of [`Dynamics`].
//! * [`Policy`]: maps an observed state to an action index.

use crate::config::{check, ConfigError};
use crate::rng::SimRng;

/// Names and bounds of the observed state. The bounds are the "natural" box
/// used for range normalisation (MFMC distance, sparsity); states may leave it.
///
/// A dimension may be *periodic* (an angle): it is then a circle of
/// circumference `hi - lo` on which `lo` and `hi` are the same point, so
/// `-pi` and `pi` are neighbours. Its values may be logged anywhere on the
/// real line; every comparison (the MFMC distance and kd-trees, the
/// sparsity, the planner's interpolation and nearest node, a lookahead
/// policy's model step) first [wraps](StateSpace::wrap) them into
/// `[lo, hi)`. Nothing is periodic unless declared with
/// [`StateSpace::with_periodic`].
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    /// One name per dimension (`"x"`, `"psi"`, ...); dataset files name
    /// their columns after them.
    pub names: Vec<String>,
    /// Lower end of each dimension's natural range.
    pub lo: Vec<f64>,
    /// Upper end of each dimension's natural range; `hi[d] > lo[d]` is
    /// expected, since distances divide by the width.
    pub hi: Vec<f64>,
    /// Per dimension, whether it is periodic with period `hi - lo` (set
    /// through [`StateSpace::with_periodic`], which checks the box).
    pub periodic: Vec<bool>,
}

impl StateSpace {
    /// A state space from per-dimension names and bounds, with no periodic
    /// dimension. Panics if the three slices differ in length (domain
    /// code, not user data).
    pub fn new(names: &[&str], lo: &[f64], hi: &[f64]) -> Self {
        assert!(names.len() == lo.len() && lo.len() == hi.len());
        Self {
            names: names.iter().map(|s| s.to_string()).collect(),
            lo: lo.to_vec(),
            hi: hi.to_vec(),
            periodic: vec![false; names.len()],
        }
    }

    /// This space with the dimensions `dims` periodic (the others as they
    /// were). Errors, naming the field `periodic`, on a dimension the state
    /// does not have, one listed twice, or one whose box is not finite
    /// with `lo < hi` (the period is the box's width).
    pub fn with_periodic(mut self, dims: &[usize]) -> Result<Self, ConfigError> {
        for (i, &d) in dims.iter().enumerate() {
            check(
                d < self.dim(),
                "periodic",
                "names a dimension the state does not have",
            )?;
            check(
                !dims[..i].contains(&d),
                "periodic",
                "a dimension appears twice",
            )?;
            check(
                self.lo[d].is_finite() && self.hi[d].is_finite() && self.lo[d] < self.hi[d],
                "periodic",
                "a periodic dimension needs a finite box with lo < hi (its period)",
            )?;
            self.periodic[d] = true;
        }
        Ok(self)
    }

    /// The number of observed state dimensions.
    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// Width of dimension `d` (`hi - lo`; a periodic dimension's period).
    pub fn range(&self, d: usize) -> f64 {
        self.hi[d] - self.lo[d]
    }

    /// Whether any dimension is periodic.
    pub fn any_periodic(&self) -> bool {
        self.periodic.iter().any(|&p| p)
    }

    /// Coordinate `x` of dimension `d` as the space compares it: unchanged
    /// on a non-periodic dimension; on a periodic one, the point of
    /// `[lo, hi)` on the same place of the circle (`x` itself when it
    /// already lies there, so in-box data are never perturbed). NaN stays
    /// NaN.
    #[inline]
    pub fn wrap(&self, d: usize, x: f64) -> f64 {
        if self.periodic[d] {
            wrap_into(x, self.lo[d], self.hi[d])
        } else {
            x
        }
    }

    /// `x - y` along dimension `d`; on a circle, moved by whole periods
    /// into `[-P/2, P/2]`: the signed shorter way round (how the ML fit
    /// measures a change or a residual).
    #[inline]
    pub fn signed_difference(&self, d: usize, x: f64, y: f64) -> f64 {
        let diff = x - y;
        if self.periodic[d] {
            let period = self.range(d);
            diff - period * (diff / period).round()
        } else {
            diff
        }
    }

    /// How far apart `x` and `y` are along dimension `d`: `|x - y|` on a
    /// line, and on a circle the shorter way round, `min(|x - y|, P - |x -
    /// y|)` for values in one period.
    #[inline]
    pub fn difference(&self, d: usize, x: f64, y: f64) -> f64 {
        self.signed_difference(d, x, y).abs()
    }

    /// [`StateSpace::wrap`] every coordinate of `states` (rows of
    /// [`StateSpace::dim`] values) in place; nothing to do, and no pass
    /// over the rows, when no dimension is periodic.
    pub fn wrap_rows(&self, states: &mut [f64]) {
        if !self.any_periodic() {
            return;
        }
        for row in states.chunks_exact_mut(self.dim()) {
            for (d, x) in row.iter_mut().enumerate() {
                *x = self.wrap(d, *x);
            }
        }
    }
}

/// `x` moved by whole periods `hi - lo` into `[lo, hi)`; `x` itself if it
/// is there already, NaN for a non-finite `x`.
#[inline]
pub(crate) fn wrap_into(x: f64, lo: f64, hi: f64) -> f64 {
    if (lo..hi).contains(&x) {
        return x;
    }
    let y = lo + (x - lo).rem_euclid(hi - lo);
    // A remainder just below the period can round up to `hi`, which is
    // `lo`'s point of the circle.
    if y >= hi {
        lo
    } else {
        y
    }
}

/// A finite action set. Actions are addressed by index; `values` are the
/// physical values (a force, an acceleration command), used by dynamics and
/// by distances that compare actions.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionSet {
    values: Vec<f64>,
}

/// The number of actions an action set may have.
pub const ACTION_COUNT_RANGE: std::ops::RangeInclusive<usize> = 2..=21;

impl ActionSet {
    /// Panics on fewer than 2 or more than 21 actions or non-finite values;
    /// action sets are fixed by domain code, not user data.
    pub fn new(values: Vec<f64>) -> Self {
        assert!(
            ACTION_COUNT_RANGE.contains(&values.len()),
            "an action set has 2 to 21 actions, got {}",
            values.len()
        );
        assert!(values.iter().all(|v| v.is_finite()));
        Self { values }
    }

    /// The number of actions (2 to 21).
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Always `false`: a set has at least 2 actions. Present for clippy's
    /// `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The physical value of action index `a`; panics if `a >= len()`.
    pub fn value(&self, a: usize) -> f64 {
        self.values[a]
    }

    /// Every action's value, in index order.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// `max - min` of the action values (for normalised action distances).
    pub fn span(&self) -> f64 {
        let (lo, hi) = self.bounds();
        hi - lo
    }

    /// The smallest and largest action value.
    fn bounds(&self) -> (f64, f64) {
        self.values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            })
    }

    /// The index of the action whose value is nearest to a continuous
    /// command `u` (ties to the lower index; NaN counts as `u = 0`), for
    /// controllers that compute a command and must pick an action.
    pub fn nearest(&self, u: f64) -> usize {
        // Clamped first: far outside the set every distance rounds alike.
        let (lo, hi) = self.bounds();
        let u = if u.is_nan() { 0.0 } else { u.clamp(lo, hi) };
        let mut best = 0;
        for (a, v) in self.values.iter().enumerate() {
            if (v - u).abs() < (self.values[best] - u).abs() {
                best = a;
            }
        }
        best
    }
}

/// The decision problem: shared by the true system and all its models.
///
/// The return of an episode is the undiscounted sum of `R(s_t)` over the
/// states it leaves, for at most `horizon()` steps; it stops at the first
/// terminal state.
///
/// ```
/// use rbms_core::rng::{rng_for, SimRng, Stream};
/// use rbms_core::task::{ActionSet, StateSpace, Task};
///
/// /// Keep `x` near 0: reward `1 - |x| / 2`, terminal beyond `|x| > 2`.
/// struct Balance { space: StateSpace, actions: ActionSet }
/// impl Task for Balance {
///     fn state_space(&self) -> &StateSpace { &self.space }
///     fn actions(&self) -> &ActionSet { &self.actions }
///     fn reward(&self, s: &[f64]) -> f64 { 1.0 - s[0].abs() / 2.0 }
///     fn reward_bounds(&self) -> (f64, f64) { (0.0, 1.0) }
///     fn is_terminal(&self, s: &[f64]) -> bool { s[0].abs() > 2.0 }
///     fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
///         s[0] = rand::Rng::random_range(rng, -0.5..=0.5);
///     }
///     fn horizon(&self) -> usize { 100 }
/// }
/// let task = Balance {
///     space: StateSpace::new(&["x"], &[-2.0], &[2.0]),
///     actions: ActionSet::new(vec![-1.0, 1.0]),
/// };
/// assert_eq!(task.state_dim(), 1, "the default reads the state space");
/// // Every non-terminal state's reward lies within `reward_bounds`, which
/// // the pessimistic rules (tabular, MFMC) rely on.
/// let (lo, hi) = task.reward_bounds();
/// for x in (-20..=20).map(|i| i as f64 / 10.0) {
///     assert!(!task.is_terminal(&[x]));
///     assert!((lo..=hi).contains(&task.reward(&[x])));
/// }
/// // Starts are drawn from an explicit, seeded generator and are not terminal.
/// let mut s = [0.0];
/// task.sample_start(&mut rng_for(3, Stream::Evaluation, 0), &mut s);
/// assert!(!task.is_terminal(&s) && s[0].abs() <= 0.5);
/// ```
pub trait Task: Send + Sync {
    /// Names and natural ranges of the observed state.
    fn state_space(&self) -> &StateSpace;
    /// The finite action set; a policy returns indices into it.
    fn actions(&self) -> &ActionSet;
    /// `R(s)`, the reward for being in (non-terminal) state `s`.
    fn reward(&self, s: &[f64]) -> f64;
    /// The smallest and largest per-step reward, used by pessimistic
    /// defaults (unvisited tabular pairs, exhausted MFMC data).
    fn reward_bounds(&self) -> (f64, f64);
    /// Whether `s` ends the episode (no reward accrues in or after it).
    fn is_terminal(&self, s: &[f64]) -> bool;
    /// A draw from the evaluation start distribution.
    fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]);
    /// The episode length `T`.
    fn horizon(&self) -> usize;

    /// The observed state's dimension (from [`Task::state_space`]).
    fn state_dim(&self) -> usize {
        self.state_space().dim()
    }

    /// [`Task::reward`] of many states (row-major in `states`), as the
    /// planner reads them over its grid: override it when one call over
    /// many states is cheaper than many calls.
    fn reward_batch(&self, states: &[f64], reward: &mut [f64]) {
        let d = self.state_dim();
        for (s, r) in states.chunks_exact(d).zip(reward) {
            *r = self.reward(s);
        }
    }

    /// [`Task::is_terminal`] of many states, like [`Task::reward_batch`].
    fn terminal_batch(&self, states: &[f64], terminal: &mut [bool]) {
        let d = self.state_dim();
        for (s, t) in states.chunks_exact(d).zip(terminal) {
            *t = self.is_terminal(s);
        }
    }
}

/// The real system: a stochastic simulator, driven by an explicit generator.
///
/// `hidden` is state the learner does not observe (fluid memory, actuator
/// lag); systems without any return `hidden_dim() == 0` and ignore it.
/// All randomness must come from the `rng` passed in, so that an episode is
/// fixed by its seed.
///
/// ```
/// use rand::Rng;
/// use rbms_core::rng::{rng_for, SimRng, Stream};
/// use rbms_core::rollout::run_episode;
/// use rbms_core::task::{ActionSet, StateSpace, Task, TrueSystem};
///
/// /// A walker on a line: reward -1 per step until `x >= 3`.
/// struct Walk { space: StateSpace, actions: ActionSet }
/// impl Task for Walk {
///     fn state_space(&self) -> &StateSpace { &self.space }
///     fn actions(&self) -> &ActionSet { &self.actions }
///     fn reward(&self, _s: &[f64]) -> f64 { -1.0 }
///     fn reward_bounds(&self) -> (f64, f64) { (-1.0, -1.0) }
///     fn is_terminal(&self, s: &[f64]) -> bool { s[0] >= 3.0 }
///     fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) { s[0] = 0.0 }
///     fn horizon(&self) -> usize { 50 }
/// }
/// /// Moves by the action's value plus a slip drawn from `U[-0.5, 0.5]`.
/// impl TrueSystem for Walk {
///     fn task(&self) -> &dyn Task { self }
///     fn step(&self, s: &[f64], _h: &mut [f64], a: usize, rng: &mut SimRng, next: &mut [f64]) {
///         next[0] = s[0] + self.actions.value(a) + rng.random_range(-0.5..=0.5);
///     }
/// }
/// let walk = Walk {
///     space: StateSpace::new(&["x"], &[0.0], &[3.0]),
///     actions: ActionSet::new(vec![-1.0, 1.0]),
/// };
/// let episode = |seed| {
///     let mut rng = rng_for(seed, Stream::Data, 0);
///     let mut last_terminated = false;
///     let summary = run_episode(&walk, 0, &[0.0], &mut rng, |_, _| 1, |_, _, _, _, _, t, _| last_terminated = t).unwrap();
///     (summary, last_terminated)
/// };
/// let (summary, last_terminated) = episode(7);
/// // Always `+1` moves at least 0.5 a step: the goal is reached within 6.
/// assert!(summary.terminated && last_terminated && (2..=6).contains(&summary.steps));
/// assert_eq!(summary.ret, -(summary.steps as f64));
/// assert_eq!(episode(7).0, summary, "the seed fixes the episode");
/// ```
pub trait TrueSystem: Send + Sync {
    /// The decision problem this system poses.
    fn task(&self) -> &dyn Task;

    /// Length of the hidden state `step` carries (0: none).
    fn hidden_dim(&self) -> usize {
        0
    }

    /// Initialise the hidden state for an episode starting at `s`.
    fn reset_hidden(&self, _s: &[f64], _hidden: &mut [f64], _rng: &mut SimRng) {}

    /// One step: from observed `s` (and `hidden`, updated in place) under
    /// action index `a`, write the next observed state to `next`.
    fn step(&self, s: &[f64], hidden: &mut [f64], a: usize, rng: &mut SimRng, next: &mut [f64]);

    /// Whether `step` may run on several threads at once. A system that
    /// answers `false` (one wrapping a simulator with state of its own, say)
    /// is stepped by one thread at a time, in rollout order (every step of
    /// episode 0, then of episode 1, ...: the order of a single thread), so
    /// even a simulator that carries state between calls gives the same
    /// numbers on any thread count; the rest of the work around it (the
    /// planning of the policies it scores) stays parallel.
    fn concurrent(&self) -> bool {
        true
    }
}

/// Deterministic one-step dynamics `s' = f(s, a)` over the observed state.
///
/// Same input, same output: the planner discretises a model once, so a
/// `Dynamics` must not hide randomness or state.
///
/// ```
/// use rbms_core::task::Dynamics;
///
/// /// A double integrator with step `dt`: velocity first, then position.
/// struct Integrator { dt: f64, accel: [f64; 2] }
/// impl Dynamics for Integrator {
///     fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
///         next[1] = s[1] + self.accel[a] * self.dt;
///         next[0] = s[0] + next[1] * self.dt;
///     }
/// }
/// fn rollout(f: &dyn Dynamics, a: usize, steps: usize) -> Vec<f64> {
///     let (mut s, mut next) = (vec![0.0, 0.0], vec![0.0; 2]);
///     for _ in 0..steps {
///         f.step(&s, a, &mut next);
///         std::mem::swap(&mut s, &mut next);
///     }
///     s
/// }
/// let f = Integrator { dt: 0.5, accel: [-1.0, 1.0] };
/// let s = rollout(&f, 1, 4);
/// // v_k = k a dt, x_n = a dt^2 n (n + 1) / 2 = 0.25 * 10.
/// assert_eq!(s, [2.5, 2.0]);
/// assert_eq!(rollout(&f, 1, 4), s, "deterministic");
/// assert_eq!(rollout(&f, 0, 4), [-2.5, -2.0]);
/// ```
pub trait Dynamics: Send + Sync {
    /// Write `f(s, a)` to `next` (same length as `s`).
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]);

    /// [`Dynamics::step`] for many pairs at once (rows as in
    /// [`ModelClass::predict_batch`]).
    fn step_batch(&self, states: &[f64], actions: &[usize], next: &mut [f64]) {
        for_each_row(states, actions, next, |s, a, n| self.step(s, a, n));
    }

    /// The largest block [`Dynamics::step_batch`] should get.
    fn batch_rows(&self) -> usize {
        DEFAULT_BATCH_ROWS
    }
}

/// One model parameter: its name and search box. `log_scale` parameters are
/// searched (and fitted) in `ln` space, which suits masses and lengths.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    /// Stable name, written to model files and reports (`"theta1"`, `"m_c"`).
    pub name: String,
    /// Smallest value in the box (`> 0` when `log_scale`).
    pub lo: f64,
    /// Largest value in the box (`> lo`).
    pub hi: f64,
    /// Whether the unit-cube coordinate is linear in `ln v` rather than `v`.
    pub log_scale: bool,
}

impl ParamSpec {
    /// A parameter with box `[lo, hi]`. Panics unless `lo < hi` and, on a
    /// log scale, `lo > 0` (domain code, not user data).
    pub fn new(name: &str, lo: f64, hi: f64, log_scale: bool) -> Self {
        assert!(lo < hi && (hi - lo).is_finite() && (!log_scale || lo > 0.0));
        Self {
            name: name.to_string(),
            lo,
            hi,
            log_scale,
        }
    }

    /// Map a parameter value to `[0, 1]` (linear or logarithmic in the box).
    pub fn to_unit(&self, v: f64) -> f64 {
        if self.log_scale {
            (v.ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        }
    }

    /// Inverse of [`ParamSpec::to_unit`]; `u` is clamped to `[0, 1]` so the
    /// result is always inside the box.
    pub fn from_unit(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        let v = if self.log_scale {
            (self.lo.ln() + u * (self.hi.ln() - self.lo.ln())).exp()
        } else {
            self.lo + u * (self.hi - self.lo)
        };
        v.clamp(self.lo, self.hi)
    }

    /// Whether `v` is finite and inside the box (ends included).
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && v >= self.lo && v <= self.hi
    }
}

/// A parameterised family of deterministic dynamics over a task's state.
///
/// The fit and the search only call `predict` with `theta` inside the box
/// of [`ModelClass::params`] (through the sine transform and
/// [`ParamSpec::from_unit`]); [`check_params`] guards parameters from
/// elsewhere, such as a model file's. Inside the box a class may still
/// predict non-finite states: the fit and the planner treat those as a
/// diverged model, not a bug.
///
/// ```
/// use rbms_core::task::{check_params, named, Bound, Dynamics, ModelClass, ParamError, ParamSpec};
///
/// /// `x' = x + gain * u` with an unknown `gain` in `[0.1, 10]`, log scale.
/// struct Gain { params: Vec<ParamSpec> }
/// impl ModelClass for Gain {
///     fn name(&self) -> &str { "gain" }
///     fn params(&self) -> &[ParamSpec] { &self.params }
///     fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
///         next[0] = s[0] + theta[0] * [-1.0, 1.0][a];
///     }
/// }
/// let class = Gain { params: vec![ParamSpec::new("gain", 0.1, 10.0, true)] };
/// assert!(check_params(&class, &[2.0]).is_ok());
/// assert!(matches!(
///     check_params(&class, &[20.0]),
///     Err(ParamError::OutOfBox { value, .. }) if value == 20.0
/// ));
/// assert!(matches!(check_params(&class, &[1.0, 1.0]), Err(ParamError::Count { expected: 1, got: 2, .. })));
/// // Bound at fixed parameters, the class is a `Dynamics`.
/// let model = Bound { class: &class, theta: &[2.0] };
/// let mut next = [0.0];
/// model.step(&[1.0], 1, &mut next);
/// assert_eq!(next, [3.0]);
/// assert_eq!(named(&class, &[2.0])["gain"], 2.0);
/// // The log-scale box centre is the geometric mean of its ends.
/// assert!((class.params()[0].from_unit(0.5) - 1.0).abs() < 1e-12);
/// ```
pub trait ModelClass: Send + Sync {
    /// A stable identifier, written to model files.
    fn name(&self) -> &str;
    /// The parameters, in the order of `theta`, with their search boxes.
    fn params(&self) -> &[ParamSpec];
    /// `next = f_theta(s, a)`.
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]);

    /// [`ModelClass::predict`] for many pairs at once: `states` holds
    /// `actions.len()` states row-major, `next` receives as many. The
    /// planner and the least-squares fit call this over blocks of at most
    /// [`ModelClass::batch_rows`] rows; override it when one call over
    /// many states is cheaper than many calls (a class written in Python).
    fn predict_batch(&self, theta: &[f64], states: &[f64], actions: &[usize], next: &mut [f64]) {
        for_each_row(states, actions, next, |s, a, n| {
            self.predict(theta, s, a, n)
        });
    }

    /// The largest block [`ModelClass::predict_batch`] should get: small
    /// for a native class, so parallel work stays balanced; large (tens of
    /// thousands of rows or more) for a class that pays per call.
    fn batch_rows(&self) -> usize {
        DEFAULT_BATCH_ROWS
    }
}

/// Rows per batch of a native model: a few thousand states amortise the
/// call and still split evenly over a few dozen cores.
pub const DEFAULT_BATCH_ROWS: usize = 4096;

/// `actions[i] = act(state i)` over the rows of a batch (the default
/// `act_batch` of policies and policy classes).
fn act_each_row(states: &[f64], actions: &mut [usize], act: impl Fn(&[f64]) -> usize) {
    if actions.is_empty() {
        return;
    }
    let d = states.len() / actions.len();
    for (a, s) in actions.iter_mut().zip(states.chunks_exact(d)) {
        *a = act(s);
    }
}

/// Run `f(state, action, next)` over the rows of a batch.
fn for_each_row(
    states: &[f64],
    actions: &[usize],
    next: &mut [f64],
    mut f: impl FnMut(&[f64], usize, &mut [f64]),
) {
    if actions.is_empty() {
        return;
    }
    let d = states.len() / actions.len();
    for ((s, &a), n) in states
        .chunks_exact(d)
        .zip(actions)
        .zip(next.chunks_exact_mut(d))
    {
        f(s, a, n);
    }
}

/// Parameter values by name.
pub type Named = std::collections::BTreeMap<String, f64>;

/// A model class's parameter vector by name.
pub fn named(class: &dyn ModelClass, theta: &[f64]) -> Named {
    named_in(class.params(), theta)
}

/// A parameter vector by the names of `specs` (a model or a policy class's).
pub fn named_in(specs: &[ParamSpec], theta: &[f64]) -> Named {
    specs
        .iter()
        .map(|s| s.name.clone())
        .zip(theta.iter().copied())
        .collect()
}

/// A model class at fixed parameters, usable wherever [`Dynamics`] is.
pub struct Bound<'a> {
    /// The model class.
    pub class: &'a dyn ModelClass,
    /// Its parameters, one per [`ModelClass::params`] entry (not checked
    /// here: see [`check_params`]).
    pub theta: &'a [f64],
}

impl Dynamics for Bound<'_> {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
        self.class.predict(self.theta, s, a, next)
    }

    fn step_batch(&self, states: &[f64], actions: &[usize], next: &mut [f64]) {
        self.class.predict_batch(self.theta, states, actions, next)
    }

    fn batch_rows(&self) -> usize {
        self.class.batch_rows()
    }
}

/// Check a parameter vector against a model class: count, finiteness and
/// box.
pub fn check_params(class: &dyn ModelClass, theta: &[f64]) -> Result<(), ParamError> {
    check_params_in(class.name(), class.params(), theta)
}

/// Check a parameter vector against the parameters `specs` of the class
/// named `class` (a model or a policy class).
pub fn check_params_in(class: &str, specs: &[ParamSpec], theta: &[f64]) -> Result<(), ParamError> {
    if theta.len() != specs.len() {
        return Err(ParamError::Count {
            class: class.to_string(),
            expected: specs.len(),
            got: theta.len(),
        });
    }
    for (spec, &v) in specs.iter().zip(theta) {
        if !spec.contains(v) {
            return Err(ParamError::OutOfBox {
                name: spec.name.clone(),
                value: v,
                lo: spec.lo,
                hi: spec.hi,
            });
        }
    }
    Ok(())
}

/// Why a parameter vector does not fit a model class (from
/// [`check_params`], e.g. on a model file's parameters).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// The vector's length is not the class's parameter count.
    #[error("class `{class}` has {expected} parameters, got {got}")]
    Count {
        /// The class's name ([`ModelClass::name`] or [`PolicyClass::name`]).
        class: String,
        /// The class's parameter count.
        expected: usize,
        /// The vector's length.
        got: usize,
    },
    /// A value is non-finite or outside its parameter's box.
    #[error("parameter `{name}` = {value} is outside its box [{lo}, {hi}]")]
    OutOfBox {
        /// The parameter's name.
        name: String,
        /// The offending value.
        value: f64,
        /// The box's lower end.
        lo: f64,
        /// The box's upper end.
        hi: f64,
    },
}

/// A deterministic policy on observed states.
///
/// ```
/// use rbms_core::rng::SimRng;
/// use rbms_core::monitor::SILENT;
/// use rbms_core::rollout::evaluate;
/// use rbms_core::task::{ActionSet, Policy, StateSpace, Task, TrueSystem};
///
/// /// Deterministic walker: `x' = x + u`, reward -1 a step until `x >= 3`.
/// struct Walk { space: StateSpace, actions: ActionSet }
/// impl Task for Walk {
///     fn state_space(&self) -> &StateSpace { &self.space }
///     fn actions(&self) -> &ActionSet { &self.actions }
///     fn reward(&self, _s: &[f64]) -> f64 { -1.0 }
///     fn reward_bounds(&self) -> (f64, f64) { (-1.0, -1.0) }
///     fn is_terminal(&self, s: &[f64]) -> bool { s[0] >= 3.0 }
///     fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) { s[0] = 0.0 }
///     fn horizon(&self) -> usize { 20 }
/// }
/// impl TrueSystem for Walk {
///     fn task(&self) -> &dyn Task { self }
///     fn step(&self, s: &[f64], _h: &mut [f64], a: usize, _r: &mut SimRng, next: &mut [f64]) {
///         next[0] = s[0] + self.actions.value(a);
///     }
/// }
/// /// Pushes toward `target` (action 1 is `+1`).
/// struct Toward(f64);
/// impl Policy for Toward {
///     fn act(&self, s: &[f64]) -> usize { usize::from(s[0] < self.0) }
/// }
/// let walk = Walk {
///     space: StateSpace::new(&["x"], &[0.0], &[3.0]),
///     actions: ActionSet::new(vec![-1.0, 1.0]),
/// };
/// let goal = evaluate(&walk, &Toward(10.0), 5, 0, SILENT).unwrap();
/// assert_eq!((goal.mean_return, goal.standard_error), (-3.0, 0.0));
/// // Hovering around 0 never reaches the goal: the full horizon's cost.
/// assert_eq!(evaluate(&walk, &Toward(0.0), 5, 0, SILENT).unwrap().mean_return, -20.0);
/// ```
pub trait Policy: Send + Sync {
    /// The action index (below the task's action count) to take in `s`.
    fn act(&self, s: &[f64]) -> usize;

    /// [`Policy::act`] at many states at once: `states` holds
    /// `actions.len()` states row-major. Each row's action must be the one
    /// `act` gives it.
    fn act_batch(&self, states: &[f64], actions: &mut [usize]) {
        act_each_row(states, actions, |s| self.act(s))
    }

    /// The largest block [`Policy::act_batch`] should get. Above
    /// [`DEFAULT_BATCH_ROWS`] the policy pays per call (it is written in
    /// Python), so MFMC asks for its action at every logged next state in
    /// one call before an estimate rather than once per step.
    fn batch_rows(&self) -> usize {
        DEFAULT_BATCH_ROWS
    }
}

/// A directly parameterised family of deterministic policies: what policy
/// search (`rbms-ps`) chooses parameters of, with no model and no planning.
///
/// `act` must be a pure function of `(theta, s)` returning an index below
/// the task's action count; the search only calls it with `theta` inside
/// the box of [`PolicyClass::params`]. A class that thresholds a score
/// documents which action a tie (a score exactly on the switching
/// surface) takes.
///
/// A policy should read only the state dimensions that the domain's MFMC
/// distance weighs. MFMC estimates a policy by acting at logged states
/// matched on those dimensions alone, so a dimension the distance ignores
/// holds some unrelated logged value there, and the estimate says little
/// about the policy's return on the system. On cart-pole, feedback on the
/// cart position `x` made chosen laws return 283 to 370 that MFMC rated
/// at 454 to 458.
///
/// ```
/// use rbms_core::task::{check_policy_params, BoundPolicy, ParamSpec, Policy, PolicyClass};
///
/// /// Push right (action 1) once `x` is below a learned `threshold`.
/// struct Threshold { params: Vec<ParamSpec> }
/// impl PolicyClass for Threshold {
///     fn name(&self) -> &str { "threshold" }
///     fn params(&self) -> &[ParamSpec] { &self.params }
///     /// Ties (`x == threshold`) push left.
///     fn act(&self, theta: &[f64], s: &[f64]) -> usize { usize::from(s[0] < theta[0]) }
/// }
/// let class = Threshold { params: vec![ParamSpec::new("threshold", -1.0, 1.0, false)] };
/// let policy = BoundPolicy { class: &class, theta: &[0.5] };
/// assert_eq!((policy.act(&[0.0]), policy.act(&[0.5])), (1, 0));
/// assert!(check_policy_params(&class, &[2.0]).is_err(), "outside the box");
/// ```
pub trait PolicyClass: Send + Sync {
    /// A stable identifier, written to policy files.
    fn name(&self) -> &str;
    /// The parameters, in the order of `theta`, with their search boxes.
    fn params(&self) -> &[ParamSpec];
    /// The action index the policy at `theta` takes in the observed state `s`.
    fn act(&self, theta: &[f64], s: &[f64]) -> usize;

    /// [`PolicyClass::act`] at many states (row-major, `actions.len()`
    /// rows); override it when one call over many states is cheaper than
    /// many calls (a class written in Python).
    fn act_batch(&self, theta: &[f64], states: &[f64], actions: &mut [usize]) {
        act_each_row(states, actions, |s| self.act(theta, s))
    }

    /// The largest block [`PolicyClass::act_batch`] should get, as for
    /// [`ModelClass::batch_rows`]: large for a class that pays per call.
    fn batch_rows(&self) -> usize {
        DEFAULT_BATCH_ROWS
    }
}

/// Check a parameter vector against a policy class: count, finiteness and
/// box.
pub fn check_policy_params(class: &dyn PolicyClass, theta: &[f64]) -> Result<(), ParamError> {
    check_params_in(class.name(), class.params(), theta)
}

/// A policy class at fixed parameters, usable wherever [`Policy`] is.
pub struct BoundPolicy<'a> {
    /// The policy class.
    pub class: &'a dyn PolicyClass,
    /// Its parameters (not checked here: see [`check_policy_params`]).
    pub theta: &'a [f64],
}

impl Policy for BoundPolicy<'_> {
    fn act(&self, s: &[f64]) -> usize {
        self.class.act(self.theta, s)
    }

    fn act_batch(&self, states: &[f64], actions: &mut [usize]) {
        self.class.act_batch(self.theta, states, actions)
    }

    fn batch_rows(&self) -> usize {
        self.class.batch_rows()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pendulum_space() -> StateSpace {
        StateSpace::new(
            &["theta", "omega"],
            &[-std::f64::consts::PI, -8.0],
            &[std::f64::consts::PI, 8.0],
        )
    }

    /// Wrapping leaves in-box values and every non-periodic value alone
    /// bit for bit, moves others by whole periods into `[lo, hi)`, sends a
    /// value that rounds onto `hi` to `lo` (never to `hi`), and keeps NaN.
    /// Breaks if the in-box shortcut is lost (values would move by an ulp)
    /// or `hi` is let through.
    #[test]
    fn wrap_moves_by_whole_periods_into_the_box() {
        use std::f64::consts::{PI, TAU};
        let space = pendulum_space().with_periodic(&[0]).unwrap();
        for x in [-PI, -1.0, 0.3, PI.next_down()] {
            assert_eq!(space.wrap(0, x).to_bits(), x.to_bits());
        }
        assert_eq!(space.wrap(1, 100.0), 100.0, "omega is a line");
        for (x, want) in [(PI, -PI), (0.5 + TAU, 0.5), (0.5 - 3.0 * TAU, 0.5)] {
            assert!((space.wrap(0, x) - want).abs() < 1e-14, "{x}");
        }
        for x in [
            PI + 1e-300,
            -PI - 1e-17,
            1e6 * TAU + PI,
            -PI.next_down() - TAU,
        ] {
            let y = space.wrap(0, x);
            assert!((-PI..PI).contains(&y), "{x} wraps to {y}");
        }
        assert!(space.wrap(0, f64::NAN).is_nan());
        assert!(space.wrap(0, f64::INFINITY).is_nan());
        let mut rows = [PI + 1.0, 9.0, -PI, -9.0];
        space.wrap_rows(&mut rows);
        assert!((rows[0] - (1.0 - PI)).abs() < 1e-14);
        assert_eq!(&rows[1..], &[9.0, -PI, -9.0]);
    }

    /// The difference along a periodic dimension is the shorter way round;
    /// along a line it is `|x - y|` exactly.
    #[test]
    fn difference_goes_the_shorter_way_round() {
        use std::f64::consts::{PI, TAU};
        let space = pendulum_space().with_periodic(&[0]).unwrap();
        assert!((space.difference(0, 3.1, -3.1) - (TAU - 6.2)).abs() < 1e-12);
        assert!((space.difference(0, 3.1 + 2.0 * TAU, -3.1) - (TAU - 6.2)).abs() < 1e-12);
        assert_eq!(space.difference(0, -0.25, 0.5), 0.75);
        assert!(
            (space.difference(0, -PI, PI)).abs() < 1e-12,
            "the same point"
        );
        assert_eq!(space.difference(1, 7.5, -7.5), 15.0);
        assert_eq!(pendulum_space().difference(0, 3.1, -3.1), 6.2);
        assert!((space.signed_difference(0, 3.1, -3.1) + (TAU - 6.2)).abs() < 1e-12);
        assert!((space.signed_difference(0, -3.1, 3.1) - (TAU - 6.2)).abs() < 1e-12);
        assert_eq!(space.signed_difference(0, -0.25, 0.5), -0.75);
    }

    /// `with_periodic` names the field on a dimension the state lacks, a
    /// repeated one, or an unbounded box; nothing is periodic by default.
    #[test]
    fn with_periodic_checks_its_dimensions() {
        assert!(!pendulum_space().any_periodic());
        let err = |dims: &[usize], space: StateSpace| space.with_periodic(dims).unwrap_err();
        assert_eq!(err(&[2], pendulum_space()).field, "periodic");
        assert!(err(&[0, 0], pendulum_space()).reason.contains("twice"));
        let open = StateSpace::new(&["x"], &[f64::NEG_INFINITY], &[0.0]);
        assert!(err(&[0], open).reason.contains("finite"));
        let space = pendulum_space().with_periodic(&[0]).unwrap();
        assert_eq!(space.periodic, [true, false]);
        assert!(space.any_periodic());
    }

    #[test]
    fn unit_mapping_round_trips() {
        let lin = ParamSpec::new("a", -0.03, 0.0, false);
        let log = ParamSpec::new("m", 0.05, 20.0, true);
        for &u in &[0.0, 0.25, 0.5, 1.0] {
            assert!((lin.to_unit(lin.from_unit(u)) - u).abs() < 1e-12);
            assert!((log.to_unit(log.from_unit(u)) - u).abs() < 1e-12);
        }
        assert!((log.from_unit(0.5) - 1.0).abs() < 1e-12);
        assert_eq!(lin.from_unit(2.0), 0.0);
    }

    #[test]
    fn action_span() {
        assert_eq!(ActionSet::new(vec![-5.0, 5.0]).span(), 10.0);
    }

    #[test]
    fn nearest_action() {
        let set = ActionSet::new(vec![-1.0, -0.2, 0.5, 1.0]);
        assert_eq!(set.nearest(-7.0), 0);
        assert_eq!(set.nearest(-0.3), 1);
        assert_eq!(set.nearest(0.2), 2);
        assert_eq!(set.nearest(0.76), 3);
        assert_eq!(set.nearest(f64::INFINITY), 3);
        assert_eq!(set.nearest(1e300), 3);
        assert_eq!(set.nearest(f64::NEG_INFINITY), 0);
        assert_eq!(set.nearest(f64::NAN), 1, "NaN acts as 0, nearest -0.2");
        // Equidistant: the lower index.
        assert_eq!(ActionSet::new(vec![-1.0, 1.0]).nearest(0.0), 0);
    }
}
