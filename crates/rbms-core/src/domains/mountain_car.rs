//! Mountain car with two valleys and a rock (the paper's Sec. V-A).
//!
//! The true system is the standard Singh & Sutton car on a track with a
//! second, steeper valley to the left of the usual one and a rock at
//! `x = 0.25` that takes `c` off the car's speed whenever it passes. The
//! model class is the standard car, `g(x) = theta1 cos(theta2 x)` on the
//! whole track and no rock, so it is misspecified in two ways: the left
//! valley's data pull an ML fit away from the right valley that matters, and
//! the rock is not representable at all.

use std::f64::consts::PI;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::dataset::StateAtLeast;
use crate::domains::{Domain, DomainOptions, Simulator};
use crate::grid::{Axis, GridSpec};
use crate::rng::SimRng;
use crate::rollout::{StartDistribution, UniformRandom};
use crate::tabular::Unvisited;
use crate::task::{
    ActionSet, Dynamics, ModelClass, ParamSpec, PolicyClass, StateSpace, Task, TrueSystem,
};

/// Every constant of the domain; the defaults are the paper's setting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MountainCarConfig {
    /// `c`: speed lost when crossing the rock (the misspecification knob).
    pub rock: f64,
    /// Where the rock is.
    pub rock_position: f64,
    /// `theta1` of the right (goal) valley.
    pub gravity_right: f64,
    /// `theta1` of the left valley.
    pub gravity_left: f64,
    /// `theta2` of both valleys.
    pub frequency: f64,
    /// Hill top between the valleys; left-valley dynamics apply below it.
    pub valley_boundary: f64,
    /// The two actions are `-action_magnitude` and `+action_magnitude`.
    pub action_magnitude: f64,
    /// Speed limit `|v| <= max_speed`.
    pub max_speed: f64,
    /// Left wall (inelastic).
    pub x_min: f64,
    /// Right end of the track.
    pub x_max: f64,
    /// `x >= goal` is terminal.
    pub goal: f64,
    /// Episode length `T`.
    pub horizon: usize,
    /// Centre of the evaluation starts in `x`:
    /// `x ~ U[start_center -+ start_half_width]`, `v = 0`.
    pub start_center: f64,
    /// Half-width of the evaluation start interval in `x` (0: a fixed start).
    pub start_half_width: f64,
    /// Planner grid points along `x` (over `[x_min, x_max]`).
    pub grid_x: usize,
    /// Planner grid points along `v` (over `[-max_speed, max_speed]`).
    pub grid_v: usize,
    /// Tabular model: what (node, action) pairs without data lead to.
    pub unvisited: Unvisited,
}

impl Default for MountainCarConfig {
    fn default() -> Self {
        Self {
            rock: 0.0,
            rock_position: 0.25,
            gravity_right: -0.0025,
            gravity_left: -0.01,
            frequency: 3.0,
            valley_boundary: -PI / 2.0,
            action_magnitude: 0.001,
            max_speed: 0.07,
            x_min: -1.2 - 2.0 * PI / 3.0,
            x_max: 0.6,
            goal: 0.5,
            horizon: 500,
            start_center: -PI / 6.0,
            start_half_width: 0.1,
            grid_x: 500,
            grid_v: 250,
            unvisited: Unvisited::Pessimistic,
        }
    }
}

impl MountainCarConfig {
    /// Check every constant; the error names the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            self.rock.is_finite() && self.rock >= 0.0,
            "rock",
            "must be >= 0",
        )?;
        check(
            self.rock_position.is_finite(),
            "rock_position",
            "must be finite",
        )?;
        check(
            self.gravity_right.is_finite(),
            "gravity_right",
            "must be finite",
        )?;
        check(
            self.gravity_left.is_finite(),
            "gravity_left",
            "must be finite",
        )?;
        check(self.frequency.is_finite(), "frequency", "must be finite")?;
        check(
            self.valley_boundary.is_finite(),
            "valley_boundary",
            "must be finite",
        )?;
        check(
            self.action_magnitude.is_finite() && self.action_magnitude > 0.0,
            "action_magnitude",
            "must be > 0",
        )?;
        // Training starts draw v from [-max_speed, max_speed]: its width
        // must be finite too.
        check(
            self.max_speed > 0.0 && (2.0 * self.max_speed).is_finite(),
            "max_speed",
            "must be > 0 and finite (with 2 max_speed finite)",
        )?;
        check(
            self.x_min.is_finite()
                && self.x_max.is_finite()
                && self.x_min < self.x_max
                && (self.x_max - self.x_min).is_finite(),
            "x_min",
            "must be finite and below x_max",
        )?;
        check(
            self.goal.is_finite() && self.goal > self.x_min && self.goal <= self.x_max,
            "goal",
            "must lie in (x_min, x_max]",
        )?;
        check(self.horizon >= 1, "horizon", "must be >= 1")?;
        check(
            self.start_half_width.is_finite() && self.start_half_width >= 0.0,
            "start_half_width",
            "must be >= 0",
        )?;
        check(
            self.start_center.is_finite()
                && self.start_center - self.start_half_width >= self.x_min
                && self.start_center + self.start_half_width < self.goal,
            "start_center",
            "the start interval must lie in [x_min, goal)",
        )?;
        check(self.grid_x >= 2, "grid_x", "must be >= 2")?;
        check(self.grid_v >= 2, "grid_v", "must be >= 2")?;
        Ok(())
    }

    /// One step of the car with force law `gravity(x)` and rock strength
    /// `rock` (0 in the model class). Velocity first, then position with the
    /// new velocity; then rock, wall and cap, in that order.
    fn step(&self, s: &[f64], a: usize, gravity: impl Fn(f64) -> f64, rock: f64, next: &mut [f64]) {
        let (x, v) = (s[0], s[1]);
        let push = if a == 0 {
            -self.action_magnitude
        } else {
            self.action_magnitude
        };
        let mut v2 = (v + push + gravity(x)).clamp(-self.max_speed, self.max_speed);
        let mut x2 = x + v2;
        if rock > 0.0 && (x - self.rock_position) * (x2 - self.rock_position) < 0.0 {
            v2 = v2.signum() * (v2.abs() - rock).max(0.0);
        }
        if x2 <= self.x_min {
            x2 = self.x_min;
            v2 = v2.max(0.0);
        }
        // Not `f64::min`, which would turn a diverged (NaN) position into x_max.
        next[0] = if x2 > self.x_max { self.x_max } else { x2 };
        next[1] = v2;
    }
}

/// The task, true system and true dynamics of the two-valley car.
#[derive(Clone, Debug)]
pub struct MountainCar {
    cfg: MountainCarConfig,
    space: StateSpace,
    actions: ActionSet,
}

impl MountainCar {
    /// The car for `cfg`, after [`MountainCarConfig::validate`]. The state
    /// space is `x in [x_min, x_max]`, `v in [-max_speed, max_speed]`.
    pub fn new(cfg: MountainCarConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let space = StateSpace::new(
            &["x", "v"],
            &[cfg.x_min, -cfg.max_speed],
            &[cfg.x_max, cfg.max_speed],
        );
        let actions = ActionSet::new(vec![-cfg.action_magnitude, cfg.action_magnitude]);
        Ok(Self {
            cfg,
            space,
            actions,
        })
    }

    /// The constants it was built from.
    pub fn config(&self) -> &MountainCarConfig {
        &self.cfg
    }

    /// The true force law: a different valley on each side of the boundary.
    fn true_gravity(&self, x: f64) -> f64 {
        let theta1 = if x >= self.cfg.valley_boundary {
            self.cfg.gravity_right
        } else {
            self.cfg.gravity_left
        };
        theta1 * (self.cfg.frequency * x).cos()
    }
}

impl Task for MountainCar {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }
    fn actions(&self) -> &ActionSet {
        &self.actions
    }
    fn reward(&self, _s: &[f64]) -> f64 {
        -1.0
    }
    fn reward_bounds(&self) -> (f64, f64) {
        (-1.0, -1.0)
    }
    fn is_terminal(&self, s: &[f64]) -> bool {
        s[0] >= self.cfg.goal
    }
    fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
        let w = self.cfg.start_half_width;
        s[0] = self.cfg.start_center
            + if w > 0.0 {
                rng.random_range(-w..=w)
            } else {
                0.0
            };
        s[1] = 0.0;
    }
    fn horizon(&self) -> usize {
        self.cfg.horizon
    }
}

impl Dynamics for MountainCar {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
        self.cfg
            .step(s, a, |x| self.true_gravity(x), self.cfg.rock, next)
    }
}

impl TrueSystem for MountainCar {
    fn task(&self) -> &dyn Task {
        self
    }
    fn step(&self, s: &[f64], _hidden: &mut [f64], a: usize, _rng: &mut SimRng, next: &mut [f64]) {
        Dynamics::step(self, s, a, next)
    }
}

/// Training starts: `x ~ U[x_min, goal)`, `v ~ U[-max_speed, max_speed]`,
/// so random episodes visit both valleys.
impl StartDistribution for MountainCar {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
        s[0] = rng.random_range(self.cfg.x_min..self.cfg.goal);
        s[1] = rng.random_range(-self.cfg.max_speed..=self.cfg.max_speed);
    }
}

/// The standard mountain car: `g(x) = theta1 cos(theta2 x)` everywhere, no rock.
#[derive(Clone, Debug)]
pub struct StandardMountainCar {
    cfg: MountainCarConfig,
    params: Vec<ParamSpec>,
}

impl StandardMountainCar {
    /// The class over `cfg`'s track, actions and speed limit, with
    /// `theta1 in [-0.03, 0]` and `theta2 in [1, 5]` (the paper's box); the
    /// right valley's truth is `(gravity_right, frequency)`.
    pub fn new(cfg: MountainCarConfig) -> Self {
        Self {
            cfg,
            params: vec![
                ParamSpec::new("theta1", -0.03, 0.0, false),
                ParamSpec::new("theta2", 1.0, 5.0, false),
            ],
        }
    }
}

impl ModelClass for StandardMountainCar {
    fn name(&self) -> &str {
        "standard-mountain-car"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        let (t1, t2) = (theta[0], theta[1]);
        self.cfg.step(s, a, |x| t1 * (t2 * x).cos(), 0.0, next)
    }

    /// `predict` row by row, with the gravity term reused while the
    /// position repeats: the planner steps every action of a node, and a
    /// grid row's nodes share one position, so most rows repeat the last.
    fn predict_batch(&self, theta: &[f64], states: &[f64], actions: &[usize], next: &mut [f64]) {
        let (t1, t2) = (theta[0], theta[1]);
        let mut last: Option<(u64, f64)> = None;
        let dim = states.len() / actions.len().max(1);
        let rows = states.chunks_exact(dim).zip(next.chunks_exact_mut(dim));
        for ((s, n), &a) in rows.zip(actions) {
            let gravity = match last {
                Some((x, g)) if x == s[0].to_bits() => g,
                _ => t1 * (t2 * s[0]).cos(),
            };
            last = Some((s[0].to_bits(), gravity));
            self.cfg.step(s, a, |_| gravity, 0.0, n);
        }
    }
}

/// The energy-pumping policy class of policy search: push right
/// (action 1) when `v > slope * (x - offset)`, else left. At `slope = 0`
/// it pushes with the velocity's sign, which pumps energy into the swing;
/// the switching line through `(offset, 0)` lets the car push against its
/// motion near a hill (to turn early, or to keep off the left valley's
/// hill). A state on the line (`v` exactly `slope * (x - offset)`, e.g.
/// the resting start at `slope = 0`) pushes left.
#[derive(Clone, Debug)]
pub struct SwitchingLine {
    params: Vec<ParamSpec>,
    max_speed: f64,
}

impl SwitchingLine {
    /// The class for `cfg`'s track: `offset` over the track
    /// `[x_min, x_max]` and `slope` in `[-s, s]` with `s = 2 max_speed /
    /// (x_max - x_min)` times 4, so the line can cross the whole velocity
    /// range within a quarter of the track; the box centre (`slope = 0`)
    /// is plain energy pumping.
    pub fn new(cfg: &MountainCarConfig) -> Self {
        let slope = 8.0 * cfg.max_speed / (cfg.x_max - cfg.x_min);
        Self {
            params: vec![
                ParamSpec::new("offset", cfg.x_min, cfg.x_max, false),
                ParamSpec::new("slope", -slope, slope, false),
            ],
            max_speed: cfg.max_speed,
        }
    }
}

impl PolicyClass for SwitchingLine {
    fn name(&self) -> &str {
        "switching-line"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn act(&self, theta: &[f64], s: &[f64]) -> usize {
        let (offset, slope) = (theta[0], theta[1]);
        // Speeds saturate at the limit, so the line is clamped there too.
        let line = (slope * (s[0] - offset)).clamp(-self.max_speed, self.max_speed);
        usize::from(s[1] > line)
    }
}

/// Mountain car bundled for the experiments and the CLI.
pub struct MountainCarDomain {
    /// The true system (two valleys and the rock).
    pub system: MountainCar,
    /// The paper's single-valley model class.
    pub class: StandardMountainCar,
    /// The policy class of policy search.
    pub policies: SwitchingLine,
    behaviour: UniformRandom,
    /// The right valley, `x >= valley_boundary`.
    relevant: StateAtLeast,
}

impl MountainCarDomain {
    /// The domain for `cfg` (validated), with uniform random behaviour.
    pub fn new(cfg: MountainCarConfig) -> Result<Self, ConfigError> {
        let system = MountainCar::new(cfg.clone())?;
        Ok(Self {
            system,
            relevant: StateAtLeast {
                dim: 0,
                min: cfg.valley_boundary,
            },
            policies: SwitchingLine::new(&cfg),
            class: StandardMountainCar::new(cfg),
            behaviour: UniformRandom { actions: 2 },
        })
    }
}

impl Domain for MountainCarDomain {
    fn name(&self) -> &str {
        "mountain-car"
    }
    fn task(&self) -> &dyn Task {
        &self.system
    }
    fn model_class(&self) -> &dyn ModelClass {
        &self.class
    }
    fn policy_class(&self) -> Option<&dyn PolicyClass> {
        Some(&self.policies)
    }
    fn grid(&self) -> GridSpec {
        let c = &self.system.cfg;
        GridSpec::new(
            vec![
                Axis {
                    dim: 0,
                    lo: c.x_min,
                    hi: c.x_max,
                    points: c.grid_x,
                },
                Axis {
                    dim: 1,
                    lo: -c.max_speed,
                    hi: c.max_speed,
                    points: c.grid_v,
                },
            ],
            vec![0.0, 0.0],
        )
    }
    fn simulator(&self) -> Option<Simulator<'_>> {
        Some(Simulator {
            system: &self.system,
            training_starts: &self.system,
            behaviour: &self.behaviour,
            true_dynamics: Some(&self.system),
        })
    }
    fn options(&self) -> DomainOptions<'_> {
        DomainOptions {
            relevant_region: Some(&self.relevant),
            unvisited: self.system.cfg.unvisited,
            seconds_per_step: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::SILENT;
    use crate::rollout::evaluate;
    use crate::task::BoundPolicy;

    proptest::proptest! {
        /// The batched prediction, which reuses the gravity term while the
        /// position repeats, is `predict` row by row, bit for bit: on rows
        /// whose positions repeat in runs (as a grid's do) and change.
        #[test]
        fn batched_prediction_is_predict_row_by_row(
            rows in proptest::collection::vec((0usize..4, -0.07f64..0.07, 0usize..2), 1..60),
            theta in (-0.03f64..0.0, 1.0f64..5.0),
        ) {
            let class = StandardMountainCar::new(MountainCarConfig::default());
            let theta = [theta.0, theta.1];
            let positions = [-1.1, -0.5, 0.2, 0.45];
            let states: Vec<f64> = rows.iter().flat_map(|&(x, v, _)| [positions[x], v]).collect();
            let actions: Vec<usize> = rows.iter().map(|r| r.2).collect();
            let mut batched = vec![0.0; states.len()];
            class.predict_batch(&theta, &states, &actions, &mut batched);
            for (i, (s, &a)) in states.chunks(2).zip(&actions).enumerate() {
                let mut one = [0.0; 2];
                class.predict(&theta, s, a, &mut one);
                proptest::prop_assert_eq!(one[0].to_bits(), batched[2 * i].to_bits());
                proptest::prop_assert_eq!(one[1].to_bits(), batched[2 * i + 1].to_bits());
            }
        }
    }

    /// The best switching line on a 21 x 21 grid over the box, by the true
    /// return over 20 rollouts, with that return.
    fn best_switching_line(rock: f64) -> (Vec<f64>, f64) {
        let d = MountainCarDomain::new(MountainCarConfig {
            rock,
            ..Default::default()
        })
        .unwrap();
        let specs = d.policies.params();
        let mut best = (vec![], f64::NEG_INFINITY);
        for i in 0..=20 {
            for j in 0..=20 {
                let theta = [
                    specs[0].from_unit(i as f64 / 20.0),
                    specs[1].from_unit(j as f64 / 20.0),
                ];
                let policy = BoundPolicy {
                    class: &d.policies,
                    theta: &theta,
                };
                let r = evaluate(&d.system, &policy, 20, 3, SILENT)
                    .unwrap()
                    .mean_return;
                if r > best.1 {
                    best = (theta.to_vec(), r);
                }
            }
        }
        best
    }

    #[test]
    fn the_switching_line_class_contains_a_policy_that_reaches_the_goal() {
        for rock in [0.0, 0.005] {
            let (theta, r) = best_switching_line(rock);
            eprintln!("rock {rock}: best {theta:?} returns {r}");
            assert!(r >= -150.0, "rock {rock}: best {theta:?} returns {r}");
        }
    }

    fn car(rock: f64) -> MountainCar {
        MountainCar::new(MountainCarConfig {
            rock,
            ..Default::default()
        })
        .unwrap()
    }

    fn step(m: &MountainCar, x: f64, v: f64, a: usize) -> (f64, f64) {
        let mut n = [0.0; 2];
        Dynamics::step(m, &[x, v], a, &mut n);
        (n[0], n[1])
    }

    #[test]
    fn standard_step_matches_hand_computation() {
        let m = car(0.0);
        let (x, v) = (-0.5, 0.01);
        let v2 = v + 0.001 - 0.0025 * (3.0f64 * x).cos();
        assert_eq!(step(&m, x, v, 1), (x + v2, v2));
    }

    #[test]
    fn rock_slows_the_car_in_both_directions() {
        let c = 0.005;
        let m = car(c);
        let free = car(0.0);
        // Rightward across x = 0.25.
        let (x0, v0) = (0.24, 0.03);
        let (fx, fv) = step(&free, x0, v0, 1);
        assert!(fx > 0.25);
        let (rx, rv) = step(&m, x0, v0, 1);
        assert!((rv - (fv - c)).abs() < 1e-15);
        assert_eq!(rx, fx, "the rock changes speed, not this step's position");
        // Leftward across x = 0.25.
        let (x0, v0) = (0.26, -0.03);
        let (fx, fv) = step(&free, x0, v0, 0);
        assert!(fx < 0.25 && fv < 0.0);
        let (_, rv) = step(&m, x0, v0, 0);
        assert!((rv - (fv + c)).abs() < 1e-15);
        // A slow car is stopped, not reversed.
        let (_, rv) = step(&car(0.05), 0.24, 0.02, 1);
        assert_eq!(rv, 0.0);
        // Not crossing: no effect.
        assert_eq!(step(&m, 0.1, 0.01, 1), step(&free, 0.1, 0.01, 1));
    }

    #[test]
    fn left_wall_is_inelastic() {
        let m = car(0.0);
        let x_min = m.config().x_min;
        let (x, v) = step(&m, x_min + 0.01, -0.05, 0);
        assert_eq!(x, x_min);
        assert_eq!(v, 0.0);
        // Moving away from the wall keeps its speed.
        let (x, v) = step(&m, x_min, 0.02, 1);
        assert!(x > x_min && v > 0.0);
    }

    #[test]
    fn force_is_continuous_at_the_valley_boundary() {
        let m = car(0.0);
        let b = -PI / 2.0;
        let eps = 1e-9;
        let (_, vl) = step(&m, b - eps, 0.0, 1);
        let (_, vr) = step(&m, b + eps, 0.0, 1);
        assert!((vl - vr).abs() < 1e-10, "{vl} vs {vr}");
        // Away from the boundary the left valley is four times steeper.
        let g_left = m.true_gravity(-2.5);
        let g_as_right = -0.0025 * (3.0f64 * -2.5).cos();
        assert!((g_left / g_as_right - 4.0).abs() < 1e-12);
    }

    #[test]
    fn goal_is_terminal_and_capped() {
        let m = car(0.0);
        assert!(m.is_terminal(&[0.5, 0.0]));
        assert!(!m.is_terminal(&[0.499, 0.07]));
        let (x, _) = step(&m, 0.59, 0.07, 1);
        assert_eq!(x, 0.6);
        assert_eq!(m.reward(&[0.0, 0.0]), -1.0);
    }

    #[test]
    fn model_class_at_truth_equals_true_right_valley_without_rock() {
        let m = car(0.0);
        let class = StandardMountainCar::new(MountainCarConfig::default());
        let mut a = [0.0; 2];
        for &(x, v) in &[(-0.5, 0.0), (0.3, -0.02), (-1.0, 0.05), (0.45, 0.06)] {
            for act in 0..2 {
                class.predict(&[-0.0025, 3.0], &[x, v], act, &mut a);
                assert_eq!((a[0], a[1]), step(&m, x, v, act));
            }
        }
    }

    #[test]
    fn invalid_config_names_the_field() {
        let err = MountainCar::new(MountainCarConfig {
            rock: -1.0,
            ..Default::default()
        })
        .unwrap_err();
        assert!(err.to_string().contains("rock"), "{err}");
        // Finite, but its training starts' speed range [-v, v] is not.
        let err = MountainCar::new(MountainCarConfig {
            max_speed: 1e308,
            ..Default::default()
        })
        .unwrap_err();
        assert!(err.to_string().contains("max_speed"), "{err}");
    }
}
