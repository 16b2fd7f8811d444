//! The guarded rule where MFMC is biased: Gymnasium's `Pendulum-v1`
//! (its equations, written here so the test needs no Python) with a model
//! class that holds the truth. ML recovers the true constants, yet random
//! torques rarely log the upright, so plain MFMC's stitched episodes cannot
//! hold the unstable top and rate ML's swing-up far below its true return;
//! the bootstrap shares that bias, and `confident` trades ML's exact fit
//! for a worse model. The guarded rule sees that the class fits the data
//! exactly and keeps ML's fit; model-corrected MFMC rates ML's policy
//! near its true return.

use std::f64::consts::PI;

use rand::Rng;
use rbms_core::domains::{Domain, Simulator};
use rbms_core::grid::{Axis, GridSpec};
use rbms_core::lack_of_fit::FitVerdict;
use rbms_core::method::{
    evaluate, Acceptance, Fit, FitReport, Learner, Method, MethodSettings, RbmsReport, RbmsSettings,
};
use rbms_core::monitor::SILENT;
use rbms_core::rng::SimRng;
use rbms_core::rollout::{StartDistribution, UniformRandom};
use rbms_core::task::{ActionSet, ModelClass, ParamSpec, StateSpace, Task, TrueSystem};

const DT: f64 = 0.05;
const MAX_SPEED: f64 = 8.0;
const HORIZON: usize = 200;

/// `theta` wrapped to `[-pi, pi)`.
fn wrap(theta: f64) -> f64 {
    (theta + PI).rem_euclid(2.0 * PI) - PI
}

/// Gymnasium's pendulum (g = 10, m = l = 1; theta = 0 upright), five
/// torques, the reward `-(theta^2 + 0.1 thetadot^2)` every step.
struct GymPendulum {
    space: StateSpace,
    actions: ActionSet,
}

impl GymPendulum {
    fn new() -> Self {
        Self {
            space: StateSpace::new(&["theta", "thetadot"], &[-PI, -MAX_SPEED], &[PI, MAX_SPEED]),
            actions: ActionSet::new(vec![-2.0, -1.0, 0.0, 1.0, 2.0]),
        }
    }
}

impl Task for GymPendulum {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }
    fn actions(&self) -> &ActionSet {
        &self.actions
    }
    fn reward(&self, s: &[f64]) -> f64 {
        -(s[0] * s[0] + 0.1 * s[1] * s[1])
    }
    fn reward_bounds(&self) -> (f64, f64) {
        (-(PI * PI + 0.1 * MAX_SPEED * MAX_SPEED), 0.0)
    }
    fn is_terminal(&self, _s: &[f64]) -> bool {
        false
    }
    fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
        s[0] = rng.random_range(-PI..PI);
        s[1] = rng.random_range(-1.0..=1.0);
    }
    fn horizon(&self) -> usize {
        HORIZON
    }
}

impl TrueSystem for GymPendulum {
    fn task(&self) -> &dyn Task {
        self
    }
    fn step(&self, s: &[f64], _h: &mut [f64], a: usize, _rng: &mut SimRng, next: &mut [f64]) {
        // Gymnasium's update, term for term.
        let (g, m, l, u) = (10.0, 1.0, 1.0, self.actions.value(a));
        let speed = s[1] + (3.0 * g / (2.0 * l) * s[0].sin() + 3.0 / (m * l * l) * u) * DT;
        let speed = speed.clamp(-MAX_SPEED, MAX_SPEED);
        next[0] = wrap(s[0] + speed * DT);
        next[1] = speed;
    }
}

impl StartDistribution for GymPendulum {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
        self.sample_start(rng, s);
    }
}

/// Gymnasium's form with unknown gravity and motor terms:
/// `thetadot' = clip(thetadot + a sin(theta) + b u)`; truth a = 0.75,
/// b = 0.15.
struct GymForm {
    actions: ActionSet,
    params: Vec<ParamSpec>,
}

impl ModelClass for GymForm {
    fn name(&self) -> &str {
        "gym-form-pendulum"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        let speed = s[1] + theta[0] * s[0].sin() + theta[1] * self.actions.value(a);
        let speed = speed.clamp(-MAX_SPEED, MAX_SPEED);
        next[0] = wrap(s[0] + DT * speed);
        next[1] = speed;
    }
}

/// The small-angle class an engineer linearises to:
/// `thetadot' = clip(thetadot + a theta + b u - c thetadot)`. Wrong far
/// from the bottom, where gravity's torque is `sin(theta)`, not `theta`.
struct SmallAngle {
    actions: ActionSet,
    params: Vec<ParamSpec>,
}

impl ModelClass for SmallAngle {
    fn name(&self) -> &str {
        "small-angle-pendulum"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        let speed = s[1] + theta[0] * s[0] + theta[1] * self.actions.value(a) - theta[2] * s[1];
        let speed = speed.clamp(-MAX_SPEED, MAX_SPEED);
        next[0] = wrap(s[0] + DT * speed);
        next[1] = speed;
    }
}

struct PendulumDomain {
    system: GymPendulum,
    class: Box<dyn ModelClass>,
    behaviour: UniformRandom,
}

impl PendulumDomain {
    fn new() -> Self {
        let system = GymPendulum::new();
        Self {
            class: Box::new(GymForm {
                actions: system.actions.clone(),
                params: vec![
                    ParamSpec::new("a", 0.0, 2.0, false),
                    ParamSpec::new("b", 0.0, 0.5, false),
                ],
            }),
            behaviour: UniformRandom { actions: 5 },
            system,
        }
    }

    fn small_angle() -> Self {
        let system = GymPendulum::new();
        Self {
            class: Box::new(SmallAngle {
                actions: system.actions.clone(),
                params: vec![
                    ParamSpec::new("a", 0.0, 2.0, false),
                    ParamSpec::new("b", 0.0, 0.5, false),
                    ParamSpec::new("c", 0.0, 0.5, false),
                ],
            }),
            behaviour: UniformRandom { actions: 5 },
            system,
        }
    }
}

impl Domain for PendulumDomain {
    fn name(&self) -> &str {
        "gym-pendulum"
    }
    fn task(&self) -> &dyn Task {
        &self.system
    }
    fn model_class(&self) -> &dyn ModelClass {
        self.class.as_ref()
    }
    fn grid(&self) -> GridSpec {
        let axis = |dim, lo, hi| Axis {
            dim,
            lo,
            hi,
            points: 81,
        };
        GridSpec::new(
            vec![axis(0, -PI, PI), axis(1, -MAX_SPEED, MAX_SPEED)],
            vec![0.0, 0.0],
        )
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

fn rbms_report(f: &Fit) -> &RbmsReport {
    match &f.report {
        FitReport::Rbms(r) => r,
        other => panic!("an RBMS report, got {other:?}"),
    }
}

#[test]
fn guarded_keeps_mls_exact_fit_where_mfmc_is_biased_and_confident_does_not() {
    let d = PendulumDomain::new();
    let settings = |accept| MethodSettings {
        rbms: RbmsSettings {
            accept,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    };
    let (low, high) = d.task().reward_bounds();
    // The battery's tolerance: 1 % of the task's return range.
    let tolerance = 0.01 * (high - low) * HORIZON as f64;
    let mut confident_lost = 0;
    for seed in [1u64, 2, 3] {
        let data = d.simulator().unwrap().collect(100, seed).unwrap();
        let shared = Learner::new(&d, &data);
        let run = |method, accept| {
            let f = shared
                .fit(method, &settings(accept), seed, &|_| {})
                .unwrap();
            let true_return = evaluate(&d, &f.model.plan(&d).unwrap(), 64, seed, SILENT).unwrap();
            (f, true_return)
        };
        let (ml, ml_true) = run(Method::Ml, Acceptance::default());
        let theta = ml.model.theta().unwrap().to_vec();
        assert!(
            (theta[0] - 0.75).abs() < 1e-9 && (theta[1] - 0.15).abs() < 1e-9,
            "seed {seed}: ML recovers the true constants, got {theta:?}"
        );
        let (guarded, guarded_true) = run(Method::Rbms, Acceptance::Guarded);
        let (confident, confident_true) = run(Method::Rbms, Acceptance::Confident);
        let report = rbms_report(&guarded);
        let lack = report.lack_of_fit.as_ref().unwrap();
        assert_eq!(lack.verdict, FitVerdict::Exact, "seed {seed}: {lack:?}");
        let floor = ml_true.mean_return
            - tolerance.max(2.0 * ml_true.standard_error + 2.0 * guarded_true.standard_error);
        assert!(
            guarded_true.mean_return >= floor,
            "seed {seed}: guarded {} against ML {}; {}",
            guarded_true.mean_return,
            ml_true.mean_return,
            report.selection.as_ref().unwrap().reason
        );
        // The bias: plain MFMC rates ML's policy far below its true return,
        // model-corrected MFMC close to it.
        let (plain, corrected) = (report.value_ml.unwrap(), report.value_ml_corrected.unwrap());
        eprintln!(
            "seed {seed}: ML true {:.1}, MFMC {plain:.1}, corrected {corrected:.1}; guarded {:.1}; confident {:.1} ({})",
            ml_true.mean_return,
            guarded_true.mean_return,
            confident_true.mean_return,
            rbms_report(&confident).selection.as_ref().unwrap().reason
        );
        assert!(
            (corrected - ml_true.mean_return).abs() < (plain - ml_true.mean_return).abs(),
            "seed {seed}: corrected {corrected} is no nearer ML's true return {} than MFMC's {plain}",
            ml_true.mean_return
        );
        confident_lost += usize::from(confident_true.mean_return < ml_true.mean_return - tolerance);
    }
    assert!(
        confident_lost >= 1,
        "the case no longer fools the unguarded bootstrap: it protects nothing"
    );
}

/// A wrong class on the same pendulum: the small-angle class cannot
/// swing up, and plain MFMC is as biased as above. Whatever the rules
/// answer, the guarded one must not trade ML's fit for a truly worse
/// model.
#[test]
fn guarded_is_never_worse_than_ml_with_the_small_angle_class() {
    let d = PendulumDomain::small_angle();
    let (low, high) = d.task().reward_bounds();
    let tolerance = 0.01 * (high - low) * HORIZON as f64;
    for seed in [1u64, 2, 3] {
        let data = d.simulator().unwrap().collect(100, seed).unwrap();
        let shared = Learner::new(&d, &data);
        let run = |method, accept| {
            let settings = MethodSettings {
                rbms: RbmsSettings {
                    accept,
                    ..RbmsSettings::default()
                },
                ..MethodSettings::default()
            };
            let f = shared.fit(method, &settings, seed, &|_| {}).unwrap();
            let true_return = evaluate(&d, &f.model.plan(&d).unwrap(), 64, seed, SILENT).unwrap();
            (f, true_return)
        };
        let (_, ml_true) = run(Method::Ml, Acceptance::default());
        let (guarded, guarded_true) = run(Method::Rbms, Acceptance::Guarded);
        let (_, always_true) = run(Method::Rbms, Acceptance::Always);
        let (_, confident_true) = run(Method::Rbms, Acceptance::Confident);
        let report = rbms_report(&guarded);
        eprintln!(
            "seed {seed}: ML {:.1}, always {:.1}, confident {:.1}, guarded {:.1}; {}; {}",
            ml_true.mean_return,
            always_true.mean_return,
            confident_true.mean_return,
            guarded_true.mean_return,
            report.selection.as_ref().unwrap().reason,
            report.trust_summary()
        );
        let floor = ml_true.mean_return
            - tolerance.max(2.0 * ml_true.standard_error + 2.0 * guarded_true.standard_error);
        assert!(
            guarded_true.mean_return >= floor,
            "seed {seed}: guarded {} against ML {}",
            guarded_true.mean_return,
            ml_true.mean_return
        );
    }
}

/// The sensitivity diagnostic says the same to a user with a rig: the
/// class fits these data exactly, and plain MFMC rates ML's policy far
/// from the model-corrected judge, which is near the true return.
#[test]
fn the_sensitivity_diagnostic_reports_the_fit_and_the_corrected_judge() {
    use rbms_core::sensitivity::{sensitivity, Judge, SensitivitySettings};
    let d = PendulumDomain::new();
    let data = d.simulator().unwrap().collect(100, 1).unwrap();
    let settings = SensitivitySettings {
        draws: 12,
        rollouts: 16,
        ..SensitivitySettings::default()
    };
    let report = sensitivity(&d, Some(&data), &settings, 1, &|_| {}).unwrap();
    assert_eq!(
        report.lack_of_fit.as_ref().unwrap().verdict,
        FitVerdict::Exact
    );
    let ml = report.ml.as_ref().unwrap();
    let (plain, corrected, truth) = (
        ml.mfmc.unwrap().mean,
        ml.corrected.unwrap().mean,
        ml.true_return.unwrap().mean,
    );
    assert!(
        (corrected - truth).abs() < (plain - truth).abs(),
        "corrected {corrected}, plain {plain}, true {truth}"
    );
    let column = report.column(Judge::CorrectedMfmc, None).unwrap();
    assert_eq!(
        column.scored,
        report.column(Judge::Mfmc, None).unwrap().scored
    );
}
