//! Domains: what the learners need to know about one system, and the
//! built-in ones.
//!
//! A [`Domain`] has a required part that every use needs (the task, the
//! model class, the planner grid, the MFMC distance) and two optional
//! parts: a [`Simulator`] (a true system to collect data from and evaluate
//! policies on; a physical rig has none) and [`DomainOptions`] (the
//! relevant region for trimmed ML, the tabular model's rule for unvisited
//! pairs, the step length for time-based metrics).
//!
//! The built-in domains are in [`mountain_car`], [`cart_pole`] and
//! [`hydro`]; [`registry`] builds any registered domain from a name and
//! settings, and a program can register its own.

pub mod cart_pole;
pub mod hydro;
pub mod mountain_car;
pub mod registry;

use crate::dataset::StateFilter;
use crate::distance::DistanceSpec;
use crate::grid::GridSpec;
use crate::monitor::{Monitor, SILENT};
use crate::rollout::{BehaviourPolicy, StartDistribution};
use crate::tabular::Unvisited;
use crate::task::{Dynamics, ModelClass, PolicyClass, Task, TrueSystem};

/// One system as the learners see it.
///
/// Implement the four required methods for a system you only have logged
/// data of; add [`Domain::simulator`] where a true system can be run.
///
/// ```
/// use rbms_core::distance::DistanceSpec;
/// use rbms_core::domains::Domain;
/// use rbms_core::grid::{Axis, GridSpec};
/// use rbms_core::rng::SimRng;
/// use rbms_core::task::{ActionSet, ModelClass, ParamSpec, StateSpace, Task};
///
/// /// A point on a line pushed left or right, to reach `x >= 1`.
/// struct Line { space: StateSpace, actions: ActionSet }
/// impl Task for Line {
///     fn state_space(&self) -> &StateSpace { &self.space }
///     fn actions(&self) -> &ActionSet { &self.actions }
///     fn reward(&self, _s: &[f64]) -> f64 { -1.0 }
///     fn reward_bounds(&self) -> (f64, f64) { (-1.0, -1.0) }
///     fn is_terminal(&self, s: &[f64]) -> bool { s[0] >= 1.0 }
///     fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) { s.fill(0.0) }
///     fn horizon(&self) -> usize { 50 }
/// }
/// /// `x' = x + gain * u`, `v' = u`, with the gain unknown.
/// struct Gain { params: Vec<ParamSpec> }
/// impl ModelClass for Gain {
///     fn name(&self) -> &str { "gain" }
///     fn params(&self) -> &[ParamSpec] { &self.params }
///     fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
///         let u = if a == 0 { -1.0 } else { 1.0 };
///         next[0] = s[0] + theta[0] * u;
///         next[1] = u;
///     }
/// }
/// struct LineDomain { task: Line, class: Gain }
/// impl Domain for LineDomain {
///     fn name(&self) -> &str { "line" }
///     fn task(&self) -> &dyn Task { &self.task }
///     fn model_class(&self) -> &dyn ModelClass { &self.class }
///     fn grid(&self) -> GridSpec {
///         let axis = |dim, lo, hi| Axis { dim, lo, hi, points: 21 };
///         GridSpec::new(vec![axis(0, -1.0, 1.0), axis(1, -1.0, 1.0)], vec![])
///     }
/// }
///
/// let d = LineDomain {
///     task: Line {
///         space: StateSpace::new(&["x", "v"], &[-1.0, -1.0], &[1.0, 1.0]),
///         actions: ActionSet::new(vec![-1.0, 1.0]),
///     },
///     class: Gain { params: vec![ParamSpec::new("gain", 0.01, 0.5, true)] },
/// };
/// assert!(d.simulator().is_none(), "logged data only");
/// assert_eq!(d.distance(), DistanceSpec::range_normalised(d.task().state_space()));
/// ```
pub trait Domain: Send + Sync {
    /// The identifier used on the command line and in files.
    fn name(&self) -> &str;
    /// The decision problem (states, actions, reward, horizon).
    fn task(&self) -> &dyn Task;
    /// The model class ML and RBMS choose parameters of.
    fn model_class(&self) -> &dyn ModelClass;
    /// The policy class policy search (`rbms-ps`) chooses parameters of;
    /// `None` (the default) where the domain has none.
    fn policy_class(&self) -> Option<&dyn PolicyClass> {
        None
    }
    /// The planner's grid over the task's state.
    fn grid(&self) -> GridSpec;
    /// The MFMC distance between (state, action) pairs; by default every
    /// state dimension normalised by its range and actions matched exactly.
    fn distance(&self) -> DistanceSpec {
        DistanceSpec::range_normalised(self.task().state_space())
    }
    /// The simulated true system, where there is one (there is none for a
    /// physical rig known only through its logs).
    fn simulator(&self) -> Option<Simulator<'_>> {
        None
    }
    /// The optional parts some methods and metrics use.
    fn options(&self) -> DomainOptions<'_> {
        DomainOptions::default()
    }
}

/// A runnable true system: what collecting data and scoring a policy
/// need.
#[derive(Clone, Copy)]
pub struct Simulator<'a> {
    /// The stochastic system itself.
    pub system: &'a dyn TrueSystem,
    /// Where training episodes start (may differ from the task's
    /// evaluation start).
    pub training_starts: &'a dyn StartDistribution,
    /// The controller that generates training data.
    pub behaviour: &'a dyn BehaviourPolicy,
    /// The system's deterministic part over the observed state, for the
    /// true-model planner; `None` where hidden state makes that impossible.
    pub true_dynamics: Option<&'a dyn Dynamics>,
}

/// The parts of a domain only some methods use.
#[derive(Clone, Copy, Default)]
pub struct DomainOptions<'a> {
    /// The states a domain expert would keep for "ML with irrelevant data
    /// removed" (the `ml-trimmed` method); `None` disables that method.
    pub relevant_region: Option<&'a dyn StateFilter>,
    /// What the tabular model assumes for (node, action) pairs without data.
    pub unvisited: Unvisited,
    /// Seconds per step, for domains scored by the time survived ("time
    /// stabilised"); `None` where the return is the metric.
    pub seconds_per_step: Option<f64>,
}

impl Simulator<'_> {
    /// `episodes` training episodes of the behaviour policy from the
    /// training starts; episode `i` draws from stream `(seed, i)`.
    pub fn collect(
        &self,
        episodes: usize,
        seed: u64,
    ) -> Result<crate::Dataset, crate::rollout::RolloutError> {
        self.collect_monitored(episodes, seed, SILENT)
    }

    /// [`Simulator::collect`], telling `monitor` the episodes collected
    /// and stopping when it asks.
    pub fn collect_monitored(
        &self,
        episodes: usize,
        seed: u64,
        monitor: &dyn Monitor,
    ) -> Result<crate::Dataset, crate::rollout::RolloutError> {
        crate::rollout::collect(
            self.system,
            self.training_starts,
            self.behaviour,
            episodes,
            seed,
            monitor,
        )
    }

    /// Mean return (and standard error) of `rollouts` episodes of `policy`
    /// from the task's evaluation starts.
    pub fn evaluate(
        &self,
        policy: &dyn crate::task::Policy,
        rollouts: usize,
        seed: u64,
    ) -> Result<crate::rollout::Evaluation, crate::rollout::RolloutError> {
        self.evaluate_monitored(policy, rollouts, seed, SILENT)
    }

    /// [`Simulator::evaluate`], telling `monitor` the rollouts done and
    /// stopping when it asks.
    pub fn evaluate_monitored(
        &self,
        policy: &dyn crate::task::Policy,
        rollouts: usize,
        seed: u64,
        monitor: &dyn Monitor,
    ) -> Result<crate::rollout::Evaluation, crate::rollout::RolloutError> {
        crate::rollout::evaluate(self.system, policy, rollouts, seed, monitor)
    }
}
