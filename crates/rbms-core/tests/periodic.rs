//! Periodic state dimensions end to end, on a pendulum whose angle is a
//! circle: the plan does not depend on where the circle is cut, the model
//! is only asked about states in the box, and MFMC and the sparsity
//! measure the angle round the circle.

use std::f64::consts::{PI, TAU};
use std::sync::atomic::{AtomicUsize, Ordering};

use rand::{Rng, SeedableRng};
use rbms_core::dataset::{Dataset, Transition};
use rbms_core::distance::DistanceSpec;
use rbms_core::fit::MlFit;
use rbms_core::grid::{Axis, GridSpec};
use rbms_core::mfmc::{sparsity, Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
use rbms_core::monitor::SILENT;
use rbms_core::planner::{Plan, ValueIteration};
use rbms_core::rng::SimRng;
use rbms_core::task::{ActionSet, Dynamics, ModelClass, ParamSpec, Policy, StateSpace, Task};

const DT: f64 = 0.05;
const MAX_SPEED: f64 = 8.0;
/// Angle nodes per turn (the axis has one more: its last is its first).
const TURN: usize = 60;
const SPEED_POINTS: usize = 33;

/// Gym's pendulum (angle 0 upright, gravity term `15 sin(theta)`, torque
/// gain 3, speed clipped at 8) with the angle's box `[lo, lo + 2 pi)`; the
/// reward `cos(theta) - 0.01 omega^2` is a function on the circle.
struct Pendulum {
    space: StateSpace,
    actions: ActionSet,
    horizon: usize,
    /// Every MFMC episode starts here.
    start: [f64; 2],
    /// Calls of `reward` or `is_terminal` with an angle outside the box.
    outside: AtomicUsize,
}

impl Pendulum {
    fn new(lo: f64, periodic: bool, horizon: usize) -> Self {
        let space = StateSpace::new(
            &["theta", "omega"],
            &[lo, -MAX_SPEED],
            &[lo + TAU, MAX_SPEED],
        );
        Self {
            space: if periodic {
                space.with_periodic(&[0]).unwrap()
            } else {
                space
            },
            actions: ActionSet::new(vec![-2.0, 0.0, 2.0]),
            horizon,
            start: [lo, 0.0],
            outside: AtomicUsize::new(0),
        }
    }

    /// Count `s` if its angle lies outside the box.
    fn watch(&self, s: &[f64]) {
        if !(self.space.lo[0]..self.space.hi[0]).contains(&s[0]) {
            self.outside.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn grid(&self) -> GridSpec {
        let axis = |dim, points| Axis {
            dim,
            lo: self.space.lo[dim],
            hi: self.space.hi[dim],
            points,
        };
        GridSpec::new(vec![axis(0, TURN + 1), axis(1, SPEED_POINTS)], vec![0.0; 2])
    }

    fn plan(&self) -> Plan {
        ValueIteration::new(self.grid(), self)
            .unwrap()
            .plan(self, self)
            .unwrap()
    }
}

impl Task for Pendulum {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }
    fn actions(&self) -> &ActionSet {
        &self.actions
    }
    fn reward(&self, s: &[f64]) -> f64 {
        self.watch(s);
        s[0].cos() - 0.01 * s[1] * s[1]
    }
    fn reward_bounds(&self) -> (f64, f64) {
        (-1.0 - 0.01 * MAX_SPEED * MAX_SPEED, 1.0)
    }
    fn is_terminal(&self, s: &[f64]) -> bool {
        self.watch(s);
        false
    }
    fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) {
        s.copy_from_slice(&self.start);
    }
    fn horizon(&self) -> usize {
        self.horizon
    }
}

/// The angle is left unwrapped: the planner and the policy wrap it.
impl Dynamics for Pendulum {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
        let u = self.actions.value(a);
        let omega = (s[1] + DT * (15.0 * s[0].sin() + 3.0 * u)).clamp(-MAX_SPEED, MAX_SPEED);
        next[0] = s[0] + DT * omega;
        next[1] = omega;
    }
}

/// Node `(k, j)` of a plan: angle node `k` (of `TURN + 1`), speed node `j`.
fn value(plan: &Plan, k: usize, j: usize) -> f32 {
    plan.values()[k * SPEED_POINTS + j]
}

/// The largest difference between two plans' values at the same physical
/// states: the plan cut at `-pi` and the one cut at `0`, whose angle node
/// `k` is the first's node `k + TURN / 2` round the circle.
fn largest_difference(cut_at_minus_pi: &Plan, cut_at_zero: &Plan) -> f32 {
    let mut worst = 0f32;
    for k in 0..TURN {
        for j in 0..SPEED_POINTS {
            let a = value(cut_at_minus_pi, k, j);
            let b = value(cut_at_zero, (k + TURN / 2) % TURN, j);
            worst = worst.max((a - b).abs());
        }
    }
    worst
}

/// Cutting the circle at the bottom (`[-pi, pi)`) or at the top (`[0, 2 pi)`)
/// plans the same values at the same states, up to the rounding of the
/// nodes' coordinates, and each axis's last node (the first's state again)
/// has its first node's values bit for bit. The swing crosses both cuts,
/// so clamping at either (no wrap, or a wrap that is lost before the
/// cells are located) moves values by far more: the same boxes declared
/// non-periodic differ by over 1 somewhere, against a tolerance of 1e-4.
#[test]
fn plans_agree_under_a_rotation_of_the_wrap_point() {
    let horizon = 60;
    let bottom = Pendulum::new(-PI, true, horizon).plan();
    let top = Pendulum::new(0.0, true, horizon).plan();
    let spread = bottom.values().iter().fold(0f32, |m, v| m.max(v.abs()));
    assert!(spread > 10.0, "an informative plan: |V| up to {spread}");
    let difference = largest_difference(&bottom, &top);
    assert!(difference <= 1e-4, "values differ by {difference}");
    for plan in [&bottom, &top] {
        for j in 0..SPEED_POINTS {
            assert_eq!(value(plan, TURN, j).to_bits(), value(plan, 0, j).to_bits());
        }
    }
    // On a line the cut matters: the claim above is not vacuous.
    let clamped = largest_difference(
        &Pendulum::new(-PI, false, horizon).plan(),
        &Pendulum::new(0.0, false, horizon).plan(),
    );
    assert!(
        clamped > 1.0,
        "without wrapping the plans differ by only {clamped}"
    );
}

/// Interpolated values are continuous across the cut and the same a whole
/// turn away: just below `hi` reads (almost) the value at `lo`. Breaks if
/// `value_at` clamps instead of wrapping.
#[test]
fn values_are_continuous_round_the_circle() {
    let pendulum = Pendulum::new(-PI, true, 30);
    let plan = pendulum.plan();
    for omega in [-5.0, 0.0, 2.5] {
        let at_cut = plan.value_at(&[-PI, omega]);
        let below_cut = plan.value_at(&[PI - 1e-9, omega]);
        assert!((at_cut - below_cut).abs() < 1e-4, "{at_cut} vs {below_cut}");
        for theta in [-3.0, -0.4, 1.7] {
            let turns = plan.value_at(&[theta + 3.0 * TAU, omega]);
            assert!((plan.value_at(&[theta, omega]) - turns).abs() < 1e-4);
        }
    }
}

/// The pendulum's dynamics, counting calls with an angle outside the box
/// (in the pendulum's own counter).
struct Watched<'a>(&'a Pendulum);

impl Dynamics for Watched<'_> {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
        self.0.watch(s);
        self.0.step(s, a, next);
    }
}

/// The planner steps the model from and rewards nodes inside the box (the
/// axis's last node is its first), and tests successors for termination
/// wrapped; a lookahead policy asked about an angle whole turns away wraps
/// it, and its successors, first: it acts as at the wrapped angle, and
/// neither the model nor the task ever sees an unwrapped angle, though the
/// model's successors leave the box. Breaks if the last node is stepped at
/// `hi`, or if successors (planning or acting) or the acting state are
/// passed on unwrapped.
#[test]
fn the_model_and_task_are_only_asked_about_states_in_the_box() {
    let pendulum = Pendulum::new(-PI, true, 30);
    let model = Watched(&pendulum);
    let plan = ValueIteration::new(pendulum.grid(), &pendulum)
        .unwrap()
        .plan(&pendulum, &model)
        .unwrap();
    assert_eq!(pendulum.outside.load(Ordering::Relaxed), 0, "planning");
    let policy = plan.policy(&pendulum, &model);
    let states = [[-3.0, 1.0], [0.3, -6.0], [2.9, 4.0], [PI - 1e-9, 0.5]];
    let turned: Vec<f64> = states
        .iter()
        .zip([-2.0, 5.0, 1.0, -1.0])
        .flat_map(|(s, turns)| [s[0] + turns * TAU, s[1]])
        .collect();
    let mut batch = vec![0; states.len()];
    policy.act_batch(&turned, &mut batch);
    for (i, s) in states.iter().enumerate() {
        assert_eq!(
            policy.act(&turned[2 * i..2 * i + 2]),
            policy.act(s),
            "{s:?}"
        );
        assert_eq!(batch[i], policy.act(s), "{s:?} in a batch");
    }
    assert_eq!(pendulum.outside.load(Ordering::Relaxed), 0, "acting");
}

/// A policy that always takes action 0.
struct First;
impl Policy for First {
    fn act(&self, _s: &[f64]) -> usize {
        0
    }
}

/// Two logged transitions seen from a start at `theta = -3.1`: one at 2.0
/// (reward 0.25; 1.18 away round the circle, 5.1 on the line) and one
/// logged at `3.1 + 2 pi` (reward 0.5), which wraps to 3.1, only
/// `2 pi - 6.2` away across the cut. MFMC on the circle matches the
/// second, at that distance in range-normalised units; on the line it
/// matches the first. Breaks if the index ignores the task's periodic
/// dimensions, or indexes logged values unwrapped.
#[test]
fn mfmc_matches_the_neighbour_across_the_wrap() {
    let mut data = Dataset::new(2, 3);
    for (episode, (theta, reward)) in [(2.0, 0.25), (3.1 + TAU, 0.5)].into_iter().enumerate() {
        data.push(Transition {
            episode: episode as u32,
            step: 0,
            state: &[theta, 0.0],
            action: 0,
            reward,
            next_state: &[theta, 0.0],
            terminated: false,
            truncated: true,
        })
        .unwrap();
    }
    let config = MfmcConfig {
        episodes: 1,
        on_exhausted: Exhaustion::Fail,
        seed: 0,
        trace: true,
    };
    for (periodic, matched, reward) in [(true, 1, 0.5), (false, 0, 0.25)] {
        let mut task = Pendulum::new(-PI, periodic, 1);
        task.start = [-3.1, 0.0];
        let distance = DistanceSpec::range_normalised(&task.space);
        let index = MfmcIndex::new(&data, &task, distance).unwrap();
        let estimate = MfmcEstimator::new(&task, &data, &index, config.clone())
            .unwrap()
            .estimate(&First)
            .unwrap();
        assert_eq!(
            estimate.trace[0].transition, matched,
            "periodic: {periodic}"
        );
        assert_eq!(estimate.mean_return, reward);
        if periodic {
            let want = (TAU - 6.2) / TAU;
            assert!((estimate.trace[0].distance - want).abs() < 1e-12);
        }
    }
}

/// The sparsity of data logged at one angle just above the cut: round the
/// circle no probe is more than half a turn (0.5 normalised) plus half the
/// speed range (0.5) from it; on the line a probe near `hi` is almost a
/// whole turn away. Breaks if the sparsity measures a periodic dimension on
/// the line.
#[test]
fn sparsity_measures_the_angle_round_the_circle() {
    let mut data = Dataset::new(2, 3);
    for a in 0..3 {
        data.push(Transition {
            episode: a as u32,
            step: 0,
            state: &[-PI + 0.01, 0.0],
            action: a,
            reward: 0.0,
            next_state: &[-PI + 0.01, 0.0],
            terminated: false,
            truncated: true,
        })
        .unwrap();
    }
    let alpha = |periodic| {
        let task = Pendulum::new(-PI, periodic, 1);
        let distance = DistanceSpec::range_normalised(&task.space);
        sparsity(&data, &task, &distance, 1, 200, 9).unwrap()
    };
    let (circle, line) = (alpha(true), alpha(false));
    assert!(circle <= 1.0 + 1e-12, "{circle}");
    assert!(line > 1.2, "{line}");
}

/// The pendulum's form with unknown gravity and torque gain; with
/// `small_angle`, gravity pulls by `theta` instead of `sin(theta)` (a
/// class that is only right near the top, and not periodic).
struct PendulumClass {
    params: Vec<ParamSpec>,
    small_angle: bool,
}

impl PendulumClass {
    fn new(small_angle: bool) -> Self {
        Self {
            params: vec![
                ParamSpec::new("gravity", 5.0, 25.0, false),
                ParamSpec::new("gain", 1.0, 5.0, false),
            ],
            small_angle,
        }
    }
}

impl ModelClass for PendulumClass {
    fn name(&self) -> &str {
        "pendulum"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        let u = [-2.0, 0.0, 2.0][a];
        let pull = if self.small_angle { s[0] } else { s[0].sin() };
        let omega = (s[1] + DT * (theta[0] * pull + theta[1] * u)).clamp(-MAX_SPEED, MAX_SPEED);
        next[0] = s[0] + DT * omega;
        next[1] = omega;
    }
}

/// Noise-free transitions from random states of the box, logged as a
/// system that wraps its angle does; in `turned`, each state is logged
/// whole turns away as well. ML in the periodic space recovers the
/// constants (gravity 15, gain 3) from `turned`, since each residual goes
/// the short way round (on the line, the transitions that cross the cut
/// miss by a turn and pull the fit off by 1e-4); and a class that is not
/// periodic (small angles) fits `turned` as it fits the wrapped log, since
/// it is only asked about wrapped states. Breaks if the residual, or the
/// class's input, is left unwrapped.
#[test]
fn ml_measures_residuals_round_the_circle() {
    let truth = Pendulum::new(-PI, true, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let (mut wrapped, mut turned) = (Dataset::new(2, 3), Dataset::new(2, 3));
    let mut crossings = 0;
    for i in 0..600u32 {
        let s = [
            rng.random_range(-PI..PI),
            rng.random_range(-MAX_SPEED..MAX_SPEED),
        ];
        let a = rng.random_range(0..3);
        let mut next = [0.0; 2];
        truth.step(&s, a, &mut next);
        crossings += usize::from(next[0].abs() >= PI);
        next[0] = truth.space.wrap(0, next[0]);
        let away = [s[0] + TAU * f64::from(rng.random_range(-2i32..=2)), s[1]];
        for (data, state) in [(&mut wrapped, &s), (&mut turned, &away)] {
            data.push(Transition {
                episode: i,
                step: 0,
                state,
                action: a,
                reward: 0.0,
                next_state: &next,
                terminated: false,
                truncated: true,
            })
            .unwrap();
        }
    }
    assert!(crossings >= 5, "only {crossings} transitions cross the cut");
    let fit = MlFit::default();
    let exact = PendulumClass::new(false);
    let circle = fit.fit_in(&truth.space, &exact, &turned, SILENT).unwrap();
    assert!((circle.theta[0] - 15.0).abs() < 1e-6, "{:?}", circle.theta);
    assert!((circle.theta[1] - 3.0).abs() < 1e-6, "{:?}", circle.theta);
    let line = fit.fit(&exact, &turned, SILENT).unwrap();
    assert!((line.theta[0] - 15.0).abs() > 1e-5, "{:?}", line.theta);
    let small_angle = PendulumClass::new(true);
    let on_turned = fit
        .fit_in(&truth.space, &small_angle, &turned, SILENT)
        .unwrap();
    let on_wrapped = fit
        .fit_in(&truth.space, &small_angle, &wrapped, SILENT)
        .unwrap();
    for (a, b) in on_turned.theta.iter().zip(&on_wrapped.theta) {
        assert!(
            (a - b).abs() < 1e-9,
            "{:?} vs {:?}",
            on_turned.theta,
            on_wrapped.theta
        );
    }
}
