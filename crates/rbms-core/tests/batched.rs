//! Batched model calls (what a class written in Python relies on) give the
//! same numbers as per-state calls, in few calls; a monitor can stop a
//! search.

use std::sync::atomic::{AtomicUsize, Ordering};

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::domains::{Domain, DomainOptions, Simulator};
use rbms_core::grid::GridSpec;
use rbms_core::method::{fit, Method, MethodError, MethodSettings, RbmsSettings};
use rbms_core::monitor::Monitor;
use rbms_core::planner::ValueIteration;
use rbms_core::task::{Bound, ModelClass, ParamSpec, Task};

/// The built-in class behind `predict_batch` only, counting its calls and
/// taking unbounded blocks (a Python class takes 65,536 rows at a time).
struct BatchOnly<'a> {
    inner: &'a dyn ModelClass,
    calls: AtomicUsize,
    rows: AtomicUsize,
}

impl ModelClass for BatchOnly<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn params(&self) -> &[ParamSpec] {
        self.inner.params()
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        self.predict_batch(theta, s, &[a], next)
    }
    fn predict_batch(&self, theta: &[f64], states: &[f64], actions: &[usize], next: &mut [f64]) {
        self.calls.fetch_add(1, Ordering::Relaxed);
        self.rows.fetch_add(actions.len(), Ordering::Relaxed);
        let d = states.len() / actions.len();
        for (i, &a) in actions.iter().enumerate() {
            self.inner.predict(
                theta,
                &states[i * d..(i + 1) * d],
                a,
                &mut next[i * d..(i + 1) * d],
            );
        }
    }
    fn batch_rows(&self) -> usize {
        usize::MAX
    }
}

/// The mountain car with its model class swapped.
struct Swapped<'a> {
    inner: &'a MountainCarDomain,
    class: &'a BatchOnly<'a>,
}

impl Domain for Swapped<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn task(&self) -> &dyn Task {
        self.inner.task()
    }
    fn model_class(&self) -> &dyn ModelClass {
        self.class
    }
    fn grid(&self) -> GridSpec {
        self.inner.grid()
    }
    fn simulator(&self) -> Option<Simulator<'_>> {
        self.inner.simulator()
    }
    fn options(&self) -> DomainOptions<'_> {
        self.inner.options()
    }
}

fn domain() -> MountainCarDomain {
    MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        grid_x: 120,
        grid_v: 60,
        ..Default::default()
    })
    .unwrap()
}

#[test]
fn a_batch_only_class_plans_the_same_values_in_one_call_per_plan() {
    let d = domain();
    let batched = BatchOnly {
        inner: d.model_class(),
        calls: AtomicUsize::new(0),
        rows: AtomicUsize::new(0),
    };
    let task = d.task();
    let planner = ValueIteration::new(d.grid(), task).unwrap();
    let theta = [-0.0025, 3.0];
    let per_state = planner
        .plan(
            task,
            &Bound {
                class: d.model_class(),
                theta: &theta,
            },
        )
        .unwrap();
    let in_batches = planner
        .plan(
            task,
            &Bound {
                class: &batched,
                theta: &theta,
            },
        )
        .unwrap();
    assert_eq!(
        per_state.values(),
        in_batches.values(),
        "bit-identical values"
    );
    assert_eq!(
        batched.calls.load(Ordering::Relaxed),
        1,
        "the whole grid in one call"
    );
    assert_eq!(
        batched.rows.load(Ordering::Relaxed),
        planner.grid().len() * task.actions().len()
    );
}

#[test]
fn a_batch_only_class_fits_the_same_ml_and_rbms_parameters() {
    let d = domain();
    let batched = BatchOnly {
        inner: d.model_class(),
        calls: AtomicUsize::new(0),
        rows: AtomicUsize::new(0),
    };
    let swapped = Swapped {
        inner: &d,
        class: &batched,
    };
    let data = d.simulator().unwrap().collect(200, 3).unwrap();
    let settings = MethodSettings {
        rbms: RbmsSettings {
            restarts: 1,
            budget: 8,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    };
    let ml = fit(&d, Method::Ml, &data, &settings, 1, &|_| {}).unwrap();
    let ml_batched = fit(&swapped, Method::Ml, &data, &settings, 1, &|_| {}).unwrap();
    assert_eq!(ml.model, ml_batched.model, "the same least-squares path");
    // One call per residual evaluation, over the screening subsample or
    // all transitions, never per transition.
    let (calls, rows) = (
        batched.calls.load(Ordering::Relaxed),
        batched.rows.load(Ordering::Relaxed),
    );
    assert!(
        calls < 1000 && rows / calls >= 1000,
        "{calls} calls of {} rows on average",
        rows / calls
    );
    let rbms = fit(&d, Method::Rbms, &data, &settings, 1, &|_| {}).unwrap();
    let rbms_batched = fit(&swapped, Method::Rbms, &data, &settings, 1, &|_| {}).unwrap();
    assert_eq!(rbms.model, rbms_batched.model);
}

/// Stops once the search has used `after` evaluations.
struct StopAfter {
    after: usize,
    seen: AtomicUsize,
}

impl Monitor for StopAfter {
    fn advance(&self, done: usize) {
        self.seen.store(done, Ordering::Relaxed);
    }
    fn should_stop(&self) -> bool {
        self.seen.load(Ordering::Relaxed) >= self.after
    }
}

#[test]
fn a_monitor_stops_an_rbms_search_early_with_an_error() {
    let d = domain();
    let data = d.simulator().unwrap().collect(100, 3).unwrap();
    let settings = MethodSettings {
        rbms: RbmsSettings {
            budget: 200,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    };
    let monitor = StopAfter {
        after: 3,
        seen: AtomicUsize::new(0),
    };
    let out = fit(&d, Method::Rbms, &data, &settings, 1, &monitor);
    assert!(matches!(out, Err(MethodError::Interrupted(_))), "{out:?}");
    // The starts are climbed side by side, so each climb in flight may
    // finish the batch it began: at most one ring of 2n probes per start.
    let used = monitor.seen.load(Ordering::Relaxed);
    let starts = RbmsSettings::default().restarts + 1;
    let in_flight = starts * 2 * d.model_class().params().len();
    assert!(
        (3..=3 + in_flight).contains(&used),
        "stopped soon after asked, at {used} evaluations (at most {in_flight} in flight)"
    );
}
