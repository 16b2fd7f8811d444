//! `rbms-core`: the numeric core of rbms (Reward Based Model Search).
//!
//! Everything here is pure computation over in-memory data: no files, no
//! printing, no global state. See `ARCHITECTURE.md` at the repository root
//! for the map of modules and their invariants.

#![deny(missing_docs)]

pub mod config;
pub mod dataset;
pub mod distance;
pub mod domains;
pub mod experiment;
pub mod fit;
pub mod float_encoding;
pub mod grid;
pub mod kdtree;
pub mod lack_of_fit;
pub mod method;
pub mod mfmc;
pub mod monitor;
pub mod planner;
pub mod policies;
pub mod rng;
pub mod rollout;
pub mod search;
pub mod sensitivity;
pub mod stats;
pub mod tabular;
pub mod task;

pub use config::ConfigError;
pub use dataset::{Dataset, DatasetError, Transition};
pub use domains::Domain;
pub use method::{fit, Fit, FitReport, Method, MethodError, MethodSettings, Model};
pub use rng::SimRng;
pub use task::{
    ActionSet, Dynamics, ModelClass, ParamSpec, Policy, PolicyClass, StateSpace, Task, TrueSystem,
};
