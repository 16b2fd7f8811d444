//! The built-in domains. A [`Domain`] bundles what an experiment needs about
//! one system: the true system, its model class, the true dynamics for the
//! "true model" reference, the planner grid, the MFMC distance, and how
//! training data is collected.

pub mod cart_pole;
pub mod hydro;
pub mod mountain_car;

use crate::dataset::StateAtLeast;
use crate::distance::DistanceSpec;
use crate::grid::GridSpec;
use crate::rollout::{BehaviourPolicy, StartDistribution};
use crate::tabular::Unvisited;
use crate::task::{Dynamics, ModelClass, Task, TrueSystem};

pub trait Domain: Send + Sync {
    /// The identifier used on the command line and in files.
    fn name(&self) -> &str;
    fn system(&self) -> &dyn TrueSystem;
    fn task(&self) -> &dyn Task {
        self.system().task()
    }
    fn model_class(&self) -> &dyn ModelClass;
    /// The true system's deterministic part, for the true-model planner;
    /// `None` where the true system cannot be written over the observed state.
    fn true_dynamics(&self) -> Option<&dyn Dynamics>;
    fn grid(&self) -> GridSpec;
    fn distance(&self) -> DistanceSpec;
    fn training_starts(&self) -> &dyn StartDistribution;
    fn behaviour(&self) -> &dyn BehaviourPolicy;
    /// The region a domain expert would keep for "ML with irrelevant data
    /// removed", if the domain has one.
    fn relevant_region(&self) -> Option<StateAtLeast> {
        None
    }
    /// What unvisited (node, action) pairs of the tabular model lead to.
    fn unvisited(&self) -> Unvisited;
    /// Seconds per step, for domains scored by time survived ("time
    /// stabilised"); `None` where the return is the metric.
    fn seconds_per_step(&self) -> Option<f64> {
        None
    }
}
