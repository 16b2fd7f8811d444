//! The inert plane shared by the safe-selection and policy-search tests:
//! a system where no choice of parameters is truly better than another.

#![allow(dead_code)] // Each test file uses part of it.

use std::sync::atomic::{AtomicUsize, Ordering};

use rand::Rng;
use rbms_core::domains::{Domain, Simulator};
use rbms_core::grid::{Axis, GridSpec};
use rbms_core::rng::SimRng;
use rbms_core::rollout::{StartDistribution, UniformRandom};
use rbms_core::task::{
    ActionSet, ModelClass, ParamSpec, PolicyClass, StateSpace, Task, TrueSystem,
};

/// A plane where the reward favours `x` near 0.5, but actions do nothing:
/// the true system drifts `y` at random and leaves `x` alone. Every policy
/// has the same true return, so no model beats ML's in truth.
struct Inert {
    space: StateSpace,
    actions: ActionSet,
}

impl Task for Inert {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }
    fn actions(&self) -> &ActionSet {
        &self.actions
    }
    fn reward(&self, s: &[f64]) -> f64 {
        -(s[0] - 0.5).abs() - s[1].abs()
    }
    fn reward_bounds(&self) -> (f64, f64) {
        (-3.0, 0.0)
    }
    fn is_terminal(&self, _s: &[f64]) -> bool {
        false
    }
    fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
        s[0] = rng.random_range(-1.0..1.0);
        s[1] = rng.random_range(-1.0..1.0);
    }
    fn horizon(&self) -> usize {
        20
    }
}

impl TrueSystem for Inert {
    fn task(&self) -> &dyn Task {
        self
    }
    fn step(&self, s: &[f64], _h: &mut [f64], _a: usize, rng: &mut SimRng, next: &mut [f64]) {
        next[0] = s[0];
        next[1] = (s[1] + rng.random_range(-0.2..0.2)).clamp(-1.0, 1.0);
    }
}

impl StartDistribution for Inert {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
        self.sample_start(rng, s)
    }
}

/// The (wrong) belief that actions move `x` with an unknown gain (of
/// unknown sign: the policies of positive and negative gains are opposite).
struct Pushed {
    params: Vec<ParamSpec>,
    /// Calls of `predict`: how tests see whether a fit ran.
    predictions: AtomicUsize,
}

impl ModelClass for Pushed {
    fn name(&self) -> &str {
        "pushed"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        self.predictions.fetch_add(1, Ordering::Relaxed);
        next[0] = (s[0] + theta[0] * [-1.0, 1.0][a]).clamp(-1.0, 1.0);
        next[1] = s[1];
    }
}

/// Push right while `x` is below a threshold (ties push left): a policy
/// class whose members all earn the same true return on the plane.
pub struct Threshold {
    params: Vec<ParamSpec>,
}

impl PolicyClass for Threshold {
    fn name(&self) -> &str {
        "threshold"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn act(&self, theta: &[f64], s: &[f64]) -> usize {
        usize::from(s[0] < theta[0])
    }
}

pub struct InertDomain {
    system: Inert,
    class: Pushed,
    /// `None`: a domain without a policy class.
    pub policies: Option<Threshold>,
    behaviour: UniformRandom,
}

impl InertDomain {
    /// Predictions its model class has made so far.
    pub fn predictions(&self) -> usize {
        self.class.predictions.load(Ordering::Relaxed)
    }
}

impl Domain for InertDomain {
    fn name(&self) -> &str {
        "inert"
    }
    fn task(&self) -> &dyn Task {
        &self.system
    }
    fn model_class(&self) -> &dyn ModelClass {
        &self.class
    }
    fn policy_class(&self) -> Option<&dyn PolicyClass> {
        self.policies.as_ref().map(|p| p as &dyn PolicyClass)
    }
    fn grid(&self) -> GridSpec {
        let axis = |dim| Axis {
            dim,
            lo: -1.0,
            hi: 1.0,
            points: 21,
        };
        GridSpec::new(vec![axis(0), axis(1)], vec![0.0, 0.0])
    }
    fn simulator(&self) -> Option<Simulator<'_>> {
        Some(Simulator {
            system: &self.system,
            training_starts: &self.system,
            behaviour: &self.behaviour,
            true_dynamics: None,
        })
    }
}

pub fn domain() -> InertDomain {
    InertDomain {
        system: Inert {
            space: StateSpace::new(&["x", "y"], &[-1.0, -1.0], &[1.0, 1.0]),
            actions: ActionSet::new(vec![-1.0, 1.0]),
        },
        class: Pushed {
            params: vec![ParamSpec::new("gain", -0.3, 0.3, false)],
            predictions: AtomicUsize::new(0),
        },
        policies: Some(Threshold {
            params: vec![ParamSpec::new("threshold", -1.0, 1.0, false)],
        }),
        behaviour: UniformRandom { actions: 2 },
    }
}
