//! Safe selection: where no parameter is truly better than ML's, the
//! `confident` rule keeps ML's fit although the search's noisy best
//! estimate beats it; its settings are checked.

use rand::Rng;
use rbms_core::config::ConfigError;
use rbms_core::dataset::Dataset;
use rbms_core::domains::{Domain, Simulator};
use rbms_core::grid::{Axis, GridSpec};
use rbms_core::method::{
    fit, Acceptance, FitReport, Method, MethodError, MethodSettings, RbmsSettings,
};
use rbms_core::rng::SimRng;
use rbms_core::rollout::{StartDistribution, UniformRandom};
use rbms_core::task::{ActionSet, ModelClass, ParamSpec, StateSpace, Task, TrueSystem};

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
}

impl ModelClass for Pushed {
    fn name(&self) -> &str {
        "pushed"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        next[0] = (s[0] + theta[0] * [-1.0, 1.0][a]).clamp(-1.0, 1.0);
        next[1] = s[1];
    }
}

struct InertDomain {
    system: Inert,
    class: Pushed,
    behaviour: UniformRandom,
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

fn domain() -> InertDomain {
    InertDomain {
        system: Inert {
            space: StateSpace::new(&["x", "y"], &[-1.0, -1.0], &[1.0, 1.0]),
            actions: ActionSet::new(vec![-1.0, 1.0]),
        },
        class: Pushed {
            params: vec![ParamSpec::new("gain", -0.3, 0.3, false)],
        },
        behaviour: UniformRandom { actions: 2 },
    }
}

fn settings(accept: Acceptance) -> MethodSettings {
    MethodSettings {
        rbms: RbmsSettings {
            accept,
            restarts: 2,
            budget: 16,
            episodes_p: 5,
            bootstrap: 100,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    }
}

/// Whether RBMS's answer differs from its ML start.
fn moved(d: &InertDomain, data: &Dataset, accept: Acceptance, seed: u64) -> bool {
    let f = fit(d, Method::Rbms, data, &settings(accept), seed, &|_| {}).unwrap();
    let FitReport::Rbms(r) = &f.report else {
        unreachable!()
    };
    let selection = r.selection.as_ref().unwrap();
    assert_eq!(selection.rule, accept);
    f.model.theta().unwrap()
        != r.ml_parameters
            .values()
            .copied()
            .collect::<Vec<_>>()
            .as_slice()
}

#[test]
fn confident_keeps_ml_where_every_improvement_is_noise_and_always_does_not() {
    let d = domain();
    let (mut always, mut confident) = (0, 0);
    let trials: usize = 12;
    for seed in 0..trials {
        let data = d.simulator().unwrap().collect(60, seed as u64);
        always += usize::from(moved(&d, &data, Acceptance::Always, seed as u64));
        confident += usize::from(moved(&d, &data, Acceptance::Confident, seed as u64));
    }
    eprintln!("left ML: always {always}, confident {confident} of {trials}");
    // Nominal 5 % false acceptances: at most 2 of 12 leaves room for noise;
    // the unguarded rule takes its winner's-curse pick most of the time.
    assert!(
        confident <= 2,
        "confident left ML in {confident} of {trials} trials"
    );
    assert!(
        always >= trials / 2,
        "always left ML in only {always} of {trials}"
    );
}

#[test]
fn bad_safe_selection_settings_are_errors_naming_the_field() {
    let d = domain();
    let data = d.simulator().unwrap().collect(10, 1);
    let field = |rbms: RbmsSettings| match fit(
        &d,
        Method::Rbms,
        &data,
        &MethodSettings {
            rbms,
            ..MethodSettings::default()
        },
        1,
        &|_| {},
    ) {
        Err(MethodError::Config(ConfigError { field, .. })) => field,
        other => panic!("expected a settings error, got {other:?}"),
    };
    let base = RbmsSettings::default();
    assert_eq!(
        field(RbmsSettings {
            bootstrap: 0,
            ..base.clone()
        }),
        "bootstrap"
    );
    assert_eq!(
        field(RbmsSettings {
            confidence: 1.0,
            ..base.clone()
        }),
        "confidence"
    );
    assert_eq!(
        field(RbmsSettings {
            confidence: 0.0,
            ..base.clone()
        }),
        "confidence"
    );
    assert_eq!(
        field(RbmsSettings {
            lipschitz: Some(-1.0),
            ..base.clone()
        }),
        "lipschitz"
    );
    assert_eq!(
        field(RbmsSettings {
            accept: Acceptance::Margin,
            ..base.clone()
        }),
        "lipschitz",
        "margin needs C"
    );
}
