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

use crate::rng::SimRng;

/// Names and bounds of the observed state. The bounds are the "natural" box
/// used for range normalisation (MFMC distance, sparsity); states may leave it.
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    pub names: Vec<String>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

impl StateSpace {
    pub fn new(names: &[&str], lo: &[f64], hi: &[f64]) -> Self {
        assert!(names.len() == lo.len() && lo.len() == hi.len());
        Self {
            names: names.iter().map(|s| s.to_string()).collect(),
            lo: lo.to_vec(),
            hi: hi.to_vec(),
        }
    }

    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// Width of dimension `d` (`hi - lo`).
    pub fn range(&self, d: usize) -> f64 {
        self.hi[d] - self.lo[d]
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

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn value(&self, a: usize) -> f64 {
        self.values[a]
    }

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
pub trait Task: Send + Sync {
    fn state_space(&self) -> &StateSpace;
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

    fn state_dim(&self) -> usize {
        self.state_space().dim()
    }
}

/// The real system: a stochastic simulator, driven by an explicit generator.
///
/// `hidden` is state the learner does not observe (fluid memory, actuator
/// lag); systems without any return `hidden_dim() == 0` and ignore it.
pub trait TrueSystem: Send + Sync {
    fn task(&self) -> &dyn Task;

    fn hidden_dim(&self) -> usize {
        0
    }

    /// Initialise the hidden state for an episode starting at `s`.
    fn reset_hidden(&self, _s: &[f64], _hidden: &mut [f64], _rng: &mut SimRng) {}

    /// One step: from observed `s` (and `hidden`, updated in place) under
    /// action index `a`, write the next observed state to `next`.
    fn step(&self, s: &[f64], hidden: &mut [f64], a: usize, rng: &mut SimRng, next: &mut [f64]);
}

/// Deterministic one-step dynamics `s' = f(s, a)` over the observed state.
pub trait Dynamics: Send + Sync {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]);
}

/// One model parameter: its name and search box. `log_scale` parameters are
/// searched (and fitted) in `ln` space, which suits masses and lengths.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    pub lo: f64,
    pub hi: f64,
    pub log_scale: bool,
}

impl ParamSpec {
    pub fn new(name: &str, lo: f64, hi: f64, log_scale: bool) -> Self {
        assert!(lo < hi && (!log_scale || lo > 0.0));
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

    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && v >= self.lo && v <= self.hi
    }
}

/// A parameterised family of deterministic dynamics over a task's state.
pub trait ModelClass: Send + Sync {
    /// A stable identifier, written to model files.
    fn name(&self) -> &str;
    fn params(&self) -> &[ParamSpec];
    /// `next = f_theta(s, a)`.
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]);
}

/// Parameter values by name.
pub type Named = std::collections::BTreeMap<String, f64>;

/// A class's parameter vector by name.
pub fn named(class: &dyn ModelClass, theta: &[f64]) -> Named {
    class
        .params()
        .iter()
        .map(|s| s.name.clone())
        .zip(theta.iter().copied())
        .collect()
}

/// A model class at fixed parameters, usable wherever [`Dynamics`] is.
pub struct Bound<'a> {
    pub class: &'a dyn ModelClass,
    pub theta: &'a [f64],
}

impl Dynamics for Bound<'_> {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
        self.class.predict(self.theta, s, a, next)
    }
}

/// Check a parameter vector against a class: count, finiteness and box.
pub fn check_params(class: &dyn ModelClass, theta: &[f64]) -> Result<(), ParamError> {
    let specs = class.params();
    if theta.len() != specs.len() {
        return Err(ParamError::Count {
            class: class.name().to_string(),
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

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("model class `{class}` has {expected} parameters, got {got}")]
    Count {
        class: String,
        expected: usize,
        got: usize,
    },
    #[error("parameter `{name}` = {value} is outside its box [{lo}, {hi}]")]
    OutOfBox {
        name: String,
        value: f64,
        lo: f64,
        hi: f64,
    },
}

/// A deterministic policy on observed states.
pub trait Policy: Send + Sync {
    fn act(&self, s: &[f64]) -> usize;
}

#[cfg(test)]
mod tests {
    use super::*;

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
