//! Cart-pole with wind and noise (the paper's Sec. V-B).
//!
//! The true system is the Barto-Sutton-Anderson cart-pole (explicit Euler,
//! no friction) with two effects the standard model class lacks: a wind
//! torque on the pole and Gaussian process noise on the pole angle. The
//! model class is the same equations with unknown `(m_c, m_p, l)`, no wind,
//! no noise.
//!
//! The wind has two forms. The default, [`WindForm::Tanh`], is a torque
//! `f * l * tanh(psi / width)` that pushes the pole away from upright and
//! saturates: the class cannot represent it. [`WindForm::Downward`] is the
//! paper's words read literally, a constant downward force `f` at the
//! pole's centre of mass (torque `f * l * sin(psi)`), which is the same as
//! a stronger gravity and so nearly inside the class: a control.
//!
//! Two more ways the true system can leave the class, each a setting for
//! the other readings of the paper (both off by default): the
//! true step can clip `psidot`, `x` and `xdot` after every step (as the
//! RLPy 2013 cart-pole of the authors' group does, at 2 rad/s, 2.4 m and
//! 6 m/s), and it can integrate with `true_substeps` Euler substeps of
//! `dt / n` (closer to continuous time) while the class takes one step.

use std::f64::consts::PI;

use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::distance::{ActionTerm, DistanceSpec};
use crate::domains::{Domain, DomainOptions, Simulator};
use crate::grid::{Axis, GridSpec};
use crate::policies::LinearFeedback;
use crate::rng::SimRng;
use crate::rollout::{StartDistribution, UniformRandom};
use crate::tabular::Unvisited;
use crate::task::{
    ActionSet, Dynamics, ModelClass, ParamSpec, PolicyClass, StateSpace, Task, TrueSystem,
};

/// How the wind acts on the pole.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WindForm {
    /// Torque `f * l * tanh(psi / wind_width)` (outside the model class).
    Tanh,
    /// Downward force `f` at the centre of mass: torque `f * l * sin(psi)`.
    Downward,
}

/// Every constant of the domain; the defaults are the paper's setting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartPoleConfig {
    /// Wind strength `f` (N), the misspecification knob.
    pub wind: f64,
    /// How the wind acts: the saturating torque (default) or the literal
    /// downward force.
    pub wind_form: WindForm,
    /// Angle scale of the tanh wind (rad).
    pub wind_width: f64,
    /// Standard deviation of the noise added to `psi` each step (rad).
    pub noise: f64,
    /// True cart mass `m_c` (kg).
    pub cart_mass: f64,
    /// True pole mass `m_p` (kg).
    pub pole_mass: f64,
    /// True pivot-to-centre-of-mass length `l` of the pole (m), half the
    /// pole's length in the Barto-Sutton-Anderson form.
    pub pole_length: f64,
    /// Gravity (m/s^2).
    pub gravity: f64,
    /// The actions are `-force` and `+force` (N).
    pub force: f64,
    /// Time step (s).
    pub dt: f64,
    /// `|psi| > fail_angle` is terminal (rad).
    pub fail_angle: f64,
    /// Episode length `T`.
    pub horizon: usize,
    /// Planner grid points along `psi` (over `[-fail_angle, fail_angle]`;
    /// `x` is not on the grid, the value does not depend on it).
    pub grid_psi: usize,
    /// Planner grid points along `xdot`.
    pub grid_xdot: usize,
    /// Planner grid points along `psidot`.
    pub grid_psidot: usize,
    /// Planner (and distance) range `[-limit, limit]` of `xdot` (m/s).
    pub xdot_limit: f64,
    /// Planner (and distance) range `[-limit, limit]` of `psidot` (rad/s).
    pub psidot_limit: f64,
    /// Whether `xdot` enters the MFMC distance.
    pub distance_xdot: bool,
    /// Tabular model: what (node, action) pairs without data lead to.
    pub unvisited: Unvisited,
    /// The true step clips `psidot` to `[-v, v]` (rad/s) after every step
    /// (RLPy 2013: 2); `None`: no clip.
    pub true_psidot_clip: Option<f64>,
    /// The true step clips `x` to `[-v, v]` (m; RLPy 2013: 2.4): a wall the
    /// cart stops at without ending the episode. `None`: no clip.
    pub true_x_clip: Option<f64>,
    /// The true step clips `xdot` to `[-v, v]` (m/s; RLPy 2013: 6).
    pub true_xdot_clip: Option<f64>,
    /// Euler substeps of `dt / n` per true step (1: one step, as the class).
    pub true_substeps: usize,
}

impl Default for CartPoleConfig {
    fn default() -> Self {
        Self {
            wind: 0.0,
            wind_form: WindForm::Tanh,
            wind_width: 0.05,
            noise: 0.01,
            cart_mass: 1.0,
            pole_mass: 1.0,
            pole_length: 1.0,
            gravity: 9.8,
            force: 5.0,
            dt: 0.02,
            fail_angle: PI / 15.0,
            horizon: 500,
            grid_psi: 50,
            grid_xdot: 30,
            grid_psidot: 30,
            xdot_limit: 2.0,
            psidot_limit: 2.0,
            distance_xdot: true,
            unvisited: Unvisited::Pessimistic,
            true_psidot_clip: None,
            true_x_clip: None,
            true_xdot_clip: None,
            true_substeps: 1,
        }
    }
}

fn positive(v: f64, field: &str) -> Result<(), ConfigError> {
    check(v.is_finite() && v > 0.0, field, "must be finite and > 0")
}

impl CartPoleConfig {
    /// Check every constant; the error names the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            self.wind.is_finite() && self.wind >= 0.0,
            "wind",
            "must be finite and >= 0",
        )?;
        positive(self.wind_width, "wind_width")?;
        check(
            self.noise.is_finite() && self.noise >= 0.0,
            "noise",
            "must be finite and >= 0",
        )?;
        positive(self.cart_mass, "cart_mass")?;
        positive(self.pole_mass, "pole_mass")?;
        positive(self.pole_length, "pole_length")?;
        check(self.gravity.is_finite(), "gravity", "must be finite")?;
        positive(self.force, "force")?;
        positive(self.dt, "dt")?;
        check(
            self.fail_angle.is_finite() && self.fail_angle > 0.0 && self.fail_angle < PI / 2.0,
            "fail_angle",
            "must lie in (0, pi/2)",
        )?;
        check(self.horizon >= 1, "horizon", "must be >= 1")?;
        check(self.grid_psi >= 2, "grid_psi", "must be >= 2")?;
        check(self.grid_xdot >= 2, "grid_xdot", "must be >= 2")?;
        check(self.grid_psidot >= 2, "grid_psidot", "must be >= 2")?;
        positive(self.xdot_limit, "xdot_limit")?;
        positive(self.psidot_limit, "psidot_limit")?;
        for (clip, field) in [
            (self.true_psidot_clip, "true_psidot_clip"),
            (self.true_x_clip, "true_x_clip"),
            (self.true_xdot_clip, "true_xdot_clip"),
        ] {
            if let Some(v) = clip {
                positive(v, field)?;
            }
        }
        check(self.true_substeps >= 1, "true_substeps", "must be >= 1")
    }
}

/// One Euler step of the cart-pole with masses `mc`, `mp`, length `l`,
/// applied force `f` and an extra torque `tau` on the pole.
#[allow(clippy::too_many_arguments)]
pub(crate) fn euler(
    gravity: f64,
    dt: f64,
    mc: f64,
    mp: f64,
    l: f64,
    f: f64,
    tau: f64,
    s: &[f64],
    next: &mut [f64],
) {
    let (x, psi, xdot, psidot) = (s[0], s[1], s[2], s[3]);
    let (sin, cos) = psi.sin_cos();
    let total = mc + mp;
    let temp = (f + mp * l * psidot * psidot * sin) / total;
    let psiacc =
        (gravity * sin + tau / (mp * l) - cos * temp) / (l * (4.0 / 3.0 - mp * cos * cos / total));
    let xacc = temp - mp * l * psiacc * cos / total;
    next[0] = x + dt * xdot;
    next[1] = psi + dt * psidot;
    next[2] = xdot + dt * xacc;
    next[3] = psidot + dt * psiacc;
}

/// The task and true system.
#[derive(Clone, Debug)]
pub struct CartPole {
    cfg: CartPoleConfig,
    space: StateSpace,
    actions: ActionSet,
    noise: Normal<f64>,
}

impl CartPole {
    /// The cart-pole for `cfg`, after [`CartPoleConfig::validate`]. The
    /// state is `(x, psi, xdot, psidot)` (m, rad, m/s, rad/s); `x` has a
    /// nominal range of `[-5, 5]` m but no walls.
    pub fn new(cfg: CartPoleConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let a = cfg.fail_angle;
        let space = StateSpace::new(
            &["x", "psi", "xdot", "psidot"],
            &[-5.0, -a, -cfg.xdot_limit, -cfg.psidot_limit],
            &[5.0, a, cfg.xdot_limit, cfg.psidot_limit],
        );
        let actions = ActionSet::new(vec![-cfg.force, cfg.force]);
        let noise = Normal::new(0.0, cfg.noise)
            .map_err(|_| ConfigError::new("noise", "must be finite and >= 0"))?;
        Ok(Self {
            cfg,
            space,
            actions,
            noise,
        })
    }

    /// The constants it was built from.
    pub fn config(&self) -> &CartPoleConfig {
        &self.cfg
    }

    /// The wind torque at angle `psi`.
    pub fn wind_torque(&self, psi: f64) -> f64 {
        let c = &self.cfg;
        let shape = match c.wind_form {
            WindForm::Tanh => (psi / c.wind_width).tanh(),
            WindForm::Downward => psi.sin(),
        };
        c.wind * c.pole_length * shape
    }
}

impl Task for CartPole {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }
    fn actions(&self) -> &ActionSet {
        &self.actions
    }
    fn reward(&self, s: &[f64]) -> f64 {
        1.0 - s[1].abs() / self.cfg.fail_angle
    }
    fn reward_bounds(&self) -> (f64, f64) {
        (0.0, 1.0)
    }
    fn is_terminal(&self, s: &[f64]) -> bool {
        // NaN (a diverged model) is terminal too.
        s[1].is_nan() || s[1].abs() > self.cfg.fail_angle
    }
    fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) {
        s.fill(0.0);
    }
    fn horizon(&self) -> usize {
        self.cfg.horizon
    }
}

/// The true dynamics without the noise: the true-model planner's model.
impl Dynamics for CartPole {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
        let c = &self.cfg;
        let h = c.dt / c.true_substeps as f64;
        let mut at = [s[0], s[1], s[2], s[3]];
        for _ in 0..c.true_substeps {
            let tau = self.wind_torque(at[1]);
            euler(
                c.gravity,
                h,
                c.cart_mass,
                c.pole_mass,
                c.pole_length,
                self.actions.value(a),
                tau,
                &at,
                next,
            );
            at.copy_from_slice(&next[..4]);
        }
        for (dim, clip) in [
            (3, c.true_psidot_clip),
            (0, c.true_x_clip),
            (2, c.true_xdot_clip),
        ] {
            if let Some(v) = clip {
                next[dim] = next[dim].clamp(-v, v);
            }
        }
    }
}

impl TrueSystem for CartPole {
    fn task(&self) -> &dyn Task {
        self
    }
    fn step(&self, s: &[f64], _hidden: &mut [f64], a: usize, rng: &mut SimRng, next: &mut [f64]) {
        Dynamics::step(self, s, a, next);
        if self.cfg.noise > 0.0 {
            next[1] += self.noise.sample(rng);
        }
    }
}

/// Training episodes start upright and at rest, like evaluation.
impl StartDistribution for CartPole {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
        self.sample_start(rng, s)
    }
}

/// The standard cart-pole: `(m_c, m_p, l)` in `[0.05, 20]`, log scale.
#[derive(Clone, Debug)]
pub struct StandardCartPole {
    gravity: f64,
    dt: f64,
    force: f64,
    params: Vec<ParamSpec>,
}

impl StandardCartPole {
    /// The class with `cfg`'s gravity, time step and force; the true
    /// masses and length are what it does not know.
    pub fn new(cfg: &CartPoleConfig) -> Self {
        Self {
            gravity: cfg.gravity,
            dt: cfg.dt,
            force: cfg.force,
            params: vec![
                ParamSpec::new("m_c", 0.05, 20.0, true),
                ParamSpec::new("m_p", 0.05, 20.0, true),
                ParamSpec::new("l", 0.05, 20.0, true),
            ],
        }
    }
}

impl ModelClass for StandardCartPole {
    fn name(&self) -> &str {
        "standard-cart-pole"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, t: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        let f = if a == 0 { -self.force } else { self.force };
        euler(self.gravity, self.dt, t[0], t[1], t[2], f, 0.0, s, next);
    }
}

/// Cart-pole bundled for the experiments and the CLI.
pub struct CartPoleDomain {
    /// The true system (wind and noise).
    pub system: CartPole,
    /// The standard cart-pole model class `(m_c, m_p, l)`.
    pub class: StandardCartPole,
    /// The policy class of policy search: bang-bang linear feedback.
    pub policies: LinearFeedback,
    behaviour: UniformRandom,
}

/// Gain limits of the cart-pole's linear feedback, per `(x, psi, xdot,
/// psidot)`: with two actions only the sign of `k . s` matters, so the
/// limits fix the ratios the box can express (angle gain up to 5x the
/// cart-velocity gain, the angle-rate gain up to 2x). The law reads only
/// what the MFMC distance weighs, so `x`'s limit is never used here.
const FEEDBACK_GAIN_LIMITS: [f64; 4] = [5.0, 50.0, 10.0, 20.0];

/// MFMC's distance: range-normalised over `(psi, xdot, psidot)` (`xdot`
/// optionally), exact actions. `x` is ignored: nothing the task rewards or
/// ends on depends on it, and the planned policies do not read it.
fn distance(c: &CartPoleConfig) -> DistanceSpec {
    let xdot = if c.distance_xdot {
        1.0 / (2.0 * c.xdot_limit)
    } else {
        0.0
    };
    DistanceSpec {
        weights: vec![
            0.0,
            1.0 / (2.0 * c.fail_angle),
            xdot,
            1.0 / (2.0 * c.psidot_limit),
        ],
        action: ActionTerm::Exact,
    }
}

impl CartPoleDomain {
    /// The domain for `cfg` (validated), with uniform random behaviour.
    pub fn new(cfg: CartPoleConfig) -> Result<Self, ConfigError> {
        let class = StandardCartPole::new(&cfg);
        let system = CartPole::new(cfg)?;
        Ok(Self {
            policies: LinearFeedback::new(
                "cart-pole-feedback",
                &system.space,
                system.actions.clone(),
                &FEEDBACK_GAIN_LIMITS,
                &distance(&system.cfg),
            ),
            system,
            class,
            behaviour: UniformRandom { actions: 2 },
        })
    }
}

impl Domain for CartPoleDomain {
    fn name(&self) -> &str {
        "cart-pole"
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
    /// `(psi, xdot, psidot)`: `x` enters neither the reward nor the pole's
    /// dynamics, so the value function ignores it.
    fn grid(&self) -> GridSpec {
        let c = &self.system.cfg;
        GridSpec::new(
            vec![
                Axis {
                    dim: 1,
                    lo: -c.fail_angle,
                    hi: c.fail_angle,
                    points: c.grid_psi,
                },
                Axis {
                    dim: 2,
                    lo: -c.xdot_limit,
                    hi: c.xdot_limit,
                    points: c.grid_xdot,
                },
                Axis {
                    dim: 3,
                    lo: -c.psidot_limit,
                    hi: c.psidot_limit,
                    points: c.grid_psidot,
                },
            ],
            vec![0.0; 4],
        )
    }
    fn distance(&self) -> DistanceSpec {
        distance(&self.system.cfg)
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
            unvisited: self.system.cfg.unvisited,
            ..DomainOptions::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_feedback_class_contains_a_policy_that_balances_the_pole() {
        use crate::monitor::SILENT;
        use crate::rollout::evaluate;
        use crate::task::BoundPolicy;
        use rand::Rng;
        let d = CartPoleDomain::new(CartPoleConfig {
            wind: 0.2,
            ..Default::default()
        })
        .unwrap();
        let specs = d.policies.params();
        let mut rng = SimRng::seed_from_u64(5);
        let (mut best, mut good) = (f64::NEG_INFINITY, 0);
        for _ in 0..200 {
            let theta: Vec<f64> = specs.iter().map(|p| p.from_unit(rng.random())).collect();
            let policy = BoundPolicy {
                class: &d.policies,
                theta: &theta,
            };
            let r = evaluate(&d.system, &policy, 10, 1, SILENT)
                .unwrap()
                .mean_return;
            best = best.max(r);
            good += usize::from(r >= 400.0);
        }
        eprintln!("{good} of 200 random feedback laws return >= 400; best {best}");
        assert!(best >= 400.0, "best of 200 random laws: {best}");
    }

    fn pole(cfg: CartPoleConfig) -> CartPole {
        CartPole::new(cfg).unwrap()
    }

    #[test]
    fn euler_step_matches_hand_computation() {
        // psi = 0.1, psidot = 0.5, F = +5, unit masses and length, no wind.
        let p = pole(CartPoleConfig::default());
        let s = [0.3, 0.1, -0.2, 0.5];
        let mut n = [0.0; 4];
        Dynamics::step(&p, &s, 1, &mut n);
        let (sin, cos) = (0.1f64.sin(), 0.1f64.cos());
        let temp = (5.0 + 0.25 * sin) / 2.0;
        let psiacc = (9.8 * sin - cos * temp) / (4.0 / 3.0 - cos * cos / 2.0);
        let xacc = temp - psiacc * cos / 2.0;
        let want = [
            0.3 + 0.02 * -0.2,
            0.1 + 0.02 * 0.5,
            -0.2 + 0.02 * xacc,
            0.5 + 0.02 * psiacc,
        ];
        for k in 0..4 {
            assert!(
                (n[k] - want[k]).abs() < 1e-15,
                "{k}: {} vs {}",
                n[k],
                want[k]
            );
        }
    }

    #[test]
    fn wind_term_enters_the_pole_acceleration() {
        let s = [0.0, 0.04, 0.0, 0.0];
        let calm = pole(CartPoleConfig::default());
        let windy = pole(CartPoleConfig {
            wind: 0.5,
            ..Default::default()
        });
        let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
        Dynamics::step(&calm, &s, 0, &mut a);
        Dynamics::step(&windy, &s, 0, &mut b);
        let tau = 0.5 * (0.04f64 / 0.05).tanh();
        assert!((windy.wind_torque(0.04) - tau).abs() < 1e-15);
        let cos = 0.04f64.cos();
        let extra = 0.02 * (tau / 1.0) / (4.0 / 3.0 - cos * cos / 2.0);
        assert!(
            (b[3] - a[3] - extra).abs() < 1e-14,
            "{} vs {extra}",
            b[3] - a[3]
        );
        // The literal downward form is a stronger gravity.
        let down = pole(CartPoleConfig {
            wind: 0.5,
            wind_form: WindForm::Downward,
            ..Default::default()
        });
        let heavier = pole(CartPoleConfig {
            gravity: 9.8 + 0.5,
            ..Default::default()
        });
        let (mut c, mut d) = ([0.0; 4], [0.0; 4]);
        Dynamics::step(&down, &s, 1, &mut c);
        Dynamics::step(&heavier, &s, 1, &mut d);
        assert!((c[3] - d[3]).abs() < 1e-14);
    }

    #[test]
    fn zero_wind_and_noise_is_the_standard_model_at_truth() {
        let p = pole(CartPoleConfig {
            noise: 0.0,
            ..Default::default()
        });
        let class = StandardCartPole::new(p.config());
        let mut rng = SimRng::seed_from_u64(1);
        let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
        for s in [
            [0.0, 0.0, 0.0, 0.0],
            [1.0, -0.15, 0.7, -1.2],
            [-0.4, 0.2, -1.5, 1.9],
        ] {
            for act in 0..2 {
                TrueSystem::step(&p, &s, &mut [], act, &mut rng, &mut a);
                class.predict(&[1.0, 1.0, 1.0], &s, act, &mut b);
                assert_eq!(a, b);
            }
        }
    }

    #[test]
    fn one_substep_and_no_clips_is_the_spec_step_and_clips_bound_the_state() {
        // Pole leaning left and falling, pushed right: every bound below is crossed.
        let s: [f64; 4] = [2.39, -0.1, 5.99, -1.99];
        // The spec's step, written out: one Euler step of dt = 0.02 of the
        // Barto-Sutton-Anderson equations with unit masses and length,
        // g = 9.8, F = +5 N and no wind.
        let (g, dt, m, l, f) = (9.8f64, 0.02, 1.0, 1.0, 5.0);
        let (sin, cos) = s[1].sin_cos();
        let temp = (f + m * l * s[3] * s[3] * sin) / (2.0 * m);
        let psiacc = (g * sin - cos * temp) / (l * (4.0 / 3.0 - m * cos * cos / (2.0 * m)));
        let xacc = temp - m * l * psiacc * cos / (2.0 * m);
        let written_out = [
            s[0] + dt * s[2],
            s[1] + dt * s[3],
            s[2] + dt * xacc,
            s[3] + dt * psiacc,
        ];
        let spec = pole(CartPoleConfig::default());
        let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
        Dynamics::step(&spec, &s, 1, &mut a);
        for (got, want) in a.iter().zip(&written_out) {
            assert!((got - want).abs() < 1e-12, "{a:?} vs {written_out:?}");
        }
        // Substeps are read: two half steps differ from the spec's step.
        let halves = pole(CartPoleConfig {
            true_substeps: 2,
            ..Default::default()
        });
        Dynamics::step(&halves, &s, 1, &mut b);
        assert!((b[3] - a[3]).abs() > 1e-6, "{b:?} vs {a:?}");
        // Unclipped, the step leaves every bound; clipped, it stays.
        assert!(a[0] > 2.4 && a[2] > 6.0 && a[3] < -2.0, "{a:?}");
        let rlpy = pole(CartPoleConfig {
            true_psidot_clip: Some(2.0),
            true_x_clip: Some(2.4),
            true_xdot_clip: Some(6.0),
            ..Default::default()
        });
        Dynamics::step(&rlpy, &s, 1, &mut b);
        assert_eq!((b[0], b[2], b[3]), (2.4, 6.0, -2.0));
        assert_eq!(b[1], a[1], "psi is never clipped: it decides termination");
    }

    #[test]
    fn substeps_converge_to_the_continuous_system() {
        // Halving the substep length should shrink the gap to a fine
        // reference about twofold (Euler is first order).
        let s = [0.0, 0.15, 0.5, -1.0];
        let at = |n| {
            let p = pole(CartPoleConfig {
                true_substeps: n,
                ..Default::default()
            });
            let mut out = [0.0; 4];
            Dynamics::step(&p, &s, 0, &mut out);
            out
        };
        let fine = at(4096);
        let gap = |n| (at(n)[3] - fine[3]).abs();
        let (g8, g16) = (gap(8), gap(16));
        assert!(g8 > 0.0 && (1.7..2.3).contains(&(g8 / g16)), "{g8} {g16}");
        assert!(gap(1) > 10.0 * g16, "one step is the coarsest");
    }

    #[test]
    fn terminal_and_reward() {
        let p = pole(CartPoleConfig::default());
        let a = PI / 15.0;
        assert!(!p.is_terminal(&[0.0, a, 0.0, 0.0]));
        assert!(p.is_terminal(&[0.0, -a - 1e-9, 0.0, 0.0]));
        assert!(p.is_terminal(&[0.0, f64::NAN, 0.0, 0.0]));
        assert_eq!(p.reward(&[0.0, 0.0, 0.0, 0.0]), 1.0);
        assert!((p.reward(&[0.0, a / 2.0, 0.0, 0.0]) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn noise_is_seeded_and_only_on_psi() {
        let p = pole(CartPoleConfig::default());
        let s = [0.0, 0.01, 0.1, 0.2];
        let (mut a, mut b, mut det) = ([0.0; 4], [0.0; 4], [0.0; 4]);
        TrueSystem::step(&p, &s, &mut [], 0, &mut SimRng::seed_from_u64(5), &mut a);
        TrueSystem::step(&p, &s, &mut [], 0, &mut SimRng::seed_from_u64(5), &mut b);
        Dynamics::step(&p, &s, 0, &mut det);
        assert_eq!(a, b);
        assert_ne!(a[1], det[1]);
        assert_eq!((a[0], a[2], a[3]), (det[0], det[2], det[3]));
    }

    #[test]
    fn invalid_settings_name_the_field() {
        let e = CartPole::new(CartPoleConfig {
            noise: -1.0,
            ..Default::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("noise"));
        assert!(CartPole::new(CartPoleConfig {
            wind: f64::NAN,
            ..Default::default()
        })
        .is_err());
        for (cfg, field) in [
            (
                CartPoleConfig {
                    true_substeps: 0,
                    ..Default::default()
                },
                "true_substeps",
            ),
            (
                CartPoleConfig {
                    true_psidot_clip: Some(0.0),
                    ..Default::default()
                },
                "true_psidot_clip",
            ),
        ] {
            assert!(CartPole::new(cfg).unwrap_err().to_string().contains(field));
        }
    }
}
