//! A new system plugged into rbms from outside the core crate: a
//! torque-limited pendulum swing-up whose true friction is dry (Coulomb)
//! while the model class assumes viscous friction.
//!
//! Run it with
//!
//! ```sh
//! cargo run --release -p rbms-core --example pendulum
//! ```
//!
//! It collects random-torque data, fits the model class by least squares
//! (ML) and by Reward Based Model Search (RBMS), plans with each (and with
//! the true dynamics, as a reference), and prints the true-system return of
//! every plan. It takes under ten seconds after the build; every seed is
//! fixed, so the table is the same on every run.
//!
//! # The system
//!
//! State `(angle, omega)`: `angle` in radians, 0 = hanging straight down,
//! counter-clockwise positive, wrapped to `(-pi, pi]` (so upright is
//! `+-pi`); `omega` in rad/s, capped at `+-8`. Per unit inertia, with time
//! step `dt = 0.05 s` (semi-implicit Euler: speed first, then angle with the
//! new speed):
//!
//! ```text
//! omega' = omega + dt * (u - g sin(angle)) - dry friction,   g = 10 s^-2
//! angle' = wrap(angle + dt * omega')
//! ```
//!
//! The actions are the torques `u in {-3, 0, +3}`. The motor cannot hold
//! the pendulum beyond `asin(3/10) = 17 deg` from the bottom, so it must
//! pump energy. Every step costs -1 until the pendulum is within 0.3 rad
//! (17 deg) of upright, which is terminal (the mountain-car reward): the
//! return is minus the swing-up time in steps, -300 (the horizon) if it
//! never gets there. Evaluation starts hang at rest, `angle ~ U[-0.2, 0.2]`.
//!
//! **True friction: Coulomb with stiction.** A torque of `c = 2` opposes
//! the direction of motion and can stop the pendulum but never reverse it;
//! a pendulum (nearly) at rest stays put unless the applied and gravity
//! torques together exceed the static friction `c_s = 2.4`. Pumping in the
//! direction of motion gains `3 - 2 = 1` unit of energy per radian
//! travelled, so the true swing-up takes about 200 steps.
//!
//! **Model class: viscous friction.** `omega' = omega + dt * (k u - g
//! sin(angle) - b omega)` with gravity known (measured with a ruler and a
//! stopwatch) and two unknowns: the motor gain `k` (1 in truth) and the
//! viscous coefficient `b`. No `(k, b)` reproduces dry friction.
//!
//! **Data.** 300 episodes of uniformly random torques, each from a random
//! state (`angle ~ U(-pi, pi)`, `omega ~ U[-8, 8]`), about 58,000
//! transitions.
//!
//! # Why ML's model misleads the planner
//!
//! Random torques cannot pump against friction, so the data are mostly
//! slow swings near the bottom (about 80% of the transitions have
//! `|omega| < 1 rad/s`). There the dry friction acts *against whatever the
//! motor does*: a push from rest first has to break the stiction, and once
//! moving the pendulum moves the way it was pushed, so the friction opposes
//! the push. Least squares can only explain that by a weak motor, and fits
//! a gain `k` of about 0.56. What friction is left over it matches with `b`
//! near 0.6: a constant torque of 2 averaged over slow data, but at the
//! 4 rad/s of an average near-upright swing a predicted friction torque of
//! 2.4. In ML's model a full push is only `0.56 * 3 = 1.7`, less than that,
//! so pumping stalls far below upright and the model says no swing-up is
//! possible. Its plan then values every action alike (the whole horizon of
//! -1s), its policy holds the first action (full negative torque), and the
//! real pendulum leans over to 17 degrees and stays there: every rollout
//! scores -300.
//!
//! The policy a model plans is the same for every model in which pumping
//! gets anywhere (push with the motion), so on the real pendulum the return
//! is flat over most of the parameter box and falls off a cliff to -300
//! where the model's friction overwhelms its motor. ML lands just beyond
//! the cliff: at ML's gain the edge lies between `b = 0.52` and 0.55, and
//! ML's `b` is 0.60 to 0.64 for the data seeds 1 to 4 (all fail). RBMS
//! starts from the ML fit, sees its policy fail in the Model-Free Monte
//! Carlo estimate from the same data, and moves to parameters (at the fixed
//! seeds: the same gain, `b` lowered to 0.52) whose policy the estimate
//! scores well. That model is still pessimistic (from rest it predicts no
//! swing-up within the horizon), but it values the higher-energy states the
//! real pendulum reaches, so its policy pumps and nearly matches the
//! true-model planner. It predicts transitions *worse* than ML's: it is the
//! better model for control, not for prediction.

use std::error::Error;
use std::f64::consts::PI;

use rand::Rng;
use rbms_core::domains::{Domain, Simulator};
use rbms_core::grid::{Axis, GridSpec};
use rbms_core::method::{self, FitReport, Method, MethodSettings, MfmcSettings};
use rbms_core::mfmc::Exhaustion;
use rbms_core::monitor::SILENT;
use rbms_core::rollout::{StartDistribution, UniformRandom};
use rbms_core::task::{ActionSet, Dynamics, ModelClass, ParamSpec, StateSpace, Task, TrueSystem};
use rbms_core::SimRng;

/// Training episodes of the random-torque logger.
const EPISODES: usize = 300;
/// Seed of the training data, the ML starts, RBMS's restarts and MFMC's
/// start states.
const SEED: u64 = 1;
/// Seed of the true-system rollouts that score each plan (independent of
/// the data).
const EVAL_SEED: u64 = 7;
/// True-system rollouts per plan.
const ROLLOUTS: usize = 100;

/// Every constant of the system and the task.
#[derive(Clone, Debug)]
struct Config {
    /// Time step, seconds.
    dt: f64,
    /// `g / l`, s^-2: the gravity torque per unit inertia is `-g sin(angle)`.
    gravity: f64,
    /// The actions are `-torque`, 0 and `+torque`.
    torque: f64,
    /// Coulomb (kinetic) friction torque.
    coulomb: f64,
    /// Static friction torque: a pendulum at rest stays at rest below it.
    stiction: f64,
    /// Speeds below this count as "at rest" for stiction.
    rest_speed: f64,
    /// Speed cap, rad/s (also the planner grid's and distance's range).
    max_speed: f64,
    /// Within this many radians of upright is the (terminal) goal.
    goal_margin: f64,
    /// Episode length in steps.
    horizon: usize,
    /// Evaluation starts hang at rest within this angle of the bottom.
    start_half_width: f64,
    /// Planner grid points along the angle and the speed.
    grid_angle: usize,
    grid_speed: usize,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            dt: 0.05,
            gravity: 10.0,
            torque: 3.0,
            coulomb: 2.0,
            stiction: 2.4,
            rest_speed: 0.05,
            max_speed: 8.0,
            goal_margin: 0.3,
            horizon: 300,
            start_half_width: 0.2,
            // Coarse (0.08 rad by 0.2 rad/s) to keep RBMS's many plans
            // cheap; fine enough for the true-model planner to swing up.
            grid_angle: 81,
            grid_speed: 81,
        }
    }
}

impl Config {
    /// The second half of a step, shared by the true system and the
    /// model class so that they differ only in the speed update: cap the
    /// new speed, then move the angle with it and wrap.
    fn advance(&self, s: &[f64], omega: f64, next: &mut [f64]) {
        let omega = omega.clamp(-self.max_speed, self.max_speed);
        next[0] = wrap_angle(s[0] + self.dt * omega);
        next[1] = omega;
    }
}

/// `theta` wrapped to `(-pi, pi]`.
fn wrap_angle(theta: f64) -> f64 {
    let t = (theta + PI).rem_euclid(2.0 * PI) - PI;
    // `rem_euclid` gives [-pi, pi); upright from the left is +pi.
    if t <= -PI {
        t + 2.0 * PI
    } else {
        t
    }
}

/// The real pendulum (dry friction) and the task on it.
struct Pendulum {
    cfg: Config,
    space: StateSpace,
    actions: ActionSet,
}

impl Pendulum {
    fn new(cfg: Config) -> Self {
        let space = StateSpace::new(
            &["angle", "omega"],
            &[-PI, -cfg.max_speed],
            &[PI, cfg.max_speed],
        );
        let actions = ActionSet::new(vec![-cfg.torque, 0.0, cfg.torque]);
        Self {
            cfg,
            space,
            actions,
        }
    }
}

impl Task for Pendulum {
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
        // Upright is +-pi, so "near upright" is a large |angle|.
        s[0].abs() >= PI - self.cfg.goal_margin
    }
    fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
        let w = self.cfg.start_half_width;
        s[0] = rng.random_range(-w..=w);
        s[1] = 0.0;
    }
    fn horizon(&self) -> usize {
        self.cfg.horizon
    }
}

/// The true dynamics are deterministic, so the same function is the
/// simulator and the true-model planner's model.
impl Dynamics for Pendulum {
    fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
        let c = &self.cfg;
        let (angle, omega) = (s[0], s[1]);
        let drive = self.actions.value(a) - c.gravity * angle.sin();
        let omega = if omega.abs() < c.rest_speed && drive.abs() <= c.stiction {
            // Stuck: static friction balances the applied torques.
            0.0
        } else {
            // Kinetic friction takes `dt * coulomb` off the speed the other
            // torques would give, but cannot reverse the motion: a pendulum
            // it would reverse stops instead.
            let free = omega + c.dt * drive;
            let loss = c.dt * c.coulomb;
            if free.abs() <= loss {
                0.0
            } else {
                free - loss * free.signum()
            }
        };
        c.advance(s, omega, next);
    }
}

impl TrueSystem for Pendulum {
    fn task(&self) -> &dyn Task {
        self
    }
    fn step(&self, s: &[f64], _hidden: &mut [f64], a: usize, _rng: &mut SimRng, next: &mut [f64]) {
        Dynamics::step(self, s, a, next)
    }
}

/// Where the logger's episodes start: anywhere in the state space, so the
/// data reach every energy (MFMC needs transitions near upright to score a
/// swing-up at all).
struct TrainingStarts {
    max_speed: f64,
}

impl StartDistribution for TrainingStarts {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
        s[0] = rng.random_range(-PI..PI);
        s[1] = rng.random_range(-self.max_speed..=self.max_speed);
    }
}

/// The model class: known gravity, unknown motor gain `k` and viscous
/// friction `b`.
struct ViscousPendulum {
    cfg: Config,
    actions: ActionSet,
    params: Vec<ParamSpec>,
}

impl ViscousPendulum {
    fn new(cfg: Config, actions: ActionSet) -> Self {
        Self {
            cfg,
            actions,
            params: vec![
                // Log scale: both are positive and only their ratios to
                // the other torques matter.
                ParamSpec::new("gain", 0.25, 4.0, true),
                ParamSpec::new("friction", 0.01, 10.0, true),
            ],
        }
    }
}

impl ModelClass for ViscousPendulum {
    fn name(&self) -> &str {
        "viscous-pendulum"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, theta: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        let (gain, friction) = (theta[0], theta[1]);
        let c = &self.cfg;
        let accel = gain * self.actions.value(a) - c.gravity * s[0].sin() - friction * s[1];
        c.advance(s, s[1] + c.dt * accel, next);
    }
}

/// Everything the learners need, bundled as a [`Domain`].
struct PendulumDomain {
    system: Pendulum,
    class: ViscousPendulum,
    training_starts: TrainingStarts,
    behaviour: UniformRandom,
}

impl PendulumDomain {
    fn new(cfg: Config) -> Self {
        let system = Pendulum::new(cfg.clone());
        let actions = system.actions.clone();
        Self {
            training_starts: TrainingStarts {
                max_speed: cfg.max_speed,
            },
            behaviour: UniformRandom {
                actions: actions.len(),
            },
            class: ViscousPendulum::new(cfg, actions),
            system,
        }
    }
}

impl Domain for PendulumDomain {
    fn name(&self) -> &str {
        "pendulum"
    }
    fn task(&self) -> &dyn Task {
        &self.system
    }
    fn model_class(&self) -> &dyn ModelClass {
        &self.class
    }
    fn grid(&self) -> GridSpec {
        let c = &self.system.cfg;
        GridSpec::new(
            vec![
                Axis {
                    dim: 0,
                    lo: -PI,
                    hi: PI,
                    points: c.grid_angle,
                },
                Axis {
                    dim: 1,
                    lo: -c.max_speed,
                    hi: c.max_speed,
                    points: c.grid_speed,
                },
            ],
            // Both dimensions are on the grid, so nothing is filled in.
            vec![0.0, 0.0],
        )
    }
    // The default distance (each dimension over its range, actions matched
    // exactly) suits MFMC here. It does not know the angle wraps, but the
    // wrap is inside the terminal goal, where MFMC stops anyway.
    fn simulator(&self) -> Option<Simulator<'_>> {
        Some(Simulator {
            system: &self.system,
            training_starts: &self.training_starts,
            behaviour: &self.behaviour,
            true_dynamics: Some(&self.system),
        })
    }
}

/// One line of the results table.
struct Row {
    method: Method,
    theta: Option<Vec<f64>>,
    /// MFMC's estimate of the plan's return from the data.
    mfmc: f64,
    mean: f64,
    standard_error: f64,
    /// Share of the rollouts that reached upright.
    swung_up: f64,
}

fn main() -> Result<(), Box<dyn Error>> {
    let domain = PendulumDomain::new(Config::default());
    let simulator = domain
        .simulator()
        .expect("the pendulum domain always has a simulator");
    let data = simulator.collect(EPISODES, SEED)?;
    let slow = (0..data.len())
        .filter(|&i| data.state(i)[1].abs() < 1.0)
        .count();
    println!(
        "data: {EPISODES} random-torque episodes, {} transitions ({:.0}% with |omega| < 1 rad/s)",
        data.len(),
        100.0 * slow as f64 / data.len() as f64
    );

    // A small RBMS budget keeps the example quick: 4 random restarts
    // besides the ML start, 60 plans in all, 10 MFMC episodes per plan.
    let mut settings = MethodSettings::default();
    settings.rbms.budget = 60;
    settings.rbms.restarts = 4;
    settings.rbms.episodes_p = 10;
    // Score every plan with the same MFMC estimator RBMS maximises, so the
    // column shows what RBMS saw (for RBMS's row it is its objective).
    let mfmc = MfmcSettings {
        episodes_p: settings.rbms.episodes_p,
        on_exhausted: Exhaustion::Pessimistic,
        seed: settings.rbms.mfmc_seed.unwrap_or(SEED),
        ..MfmcSettings::default()
    };

    let mut rows = Vec::new();
    for m in [Method::TrueModel, Method::Ml, Method::Rbms] {
        let fit = method::fit(&domain, m, &data, &settings, SEED, &|_| {})?;
        if let FitReport::Rbms(report) = &fit.report {
            println!(
                "rbms: {} of {} evaluations, MFMC return of the ML start {:.1}, of the best {:.1}",
                report.evaluations,
                report.budget,
                report.value_ml.unwrap_or(f64::NAN),
                report.value.unwrap_or(f64::NAN),
            );
        }
        let policy = fit.model.plan(&domain)?;
        let scored = method::evaluate(&domain, &policy, ROLLOUTS, EVAL_SEED, SILENT)?;
        let swung_up = scored.episodes.iter().filter(|e| e.terminated).count();
        rows.push(Row {
            method: m,
            theta: fit.model.theta().map(<[f64]>::to_vec),
            mfmc: method::estimate(&domain, &data, &policy, &mfmc, SILENT)?
                .estimate
                .mean_return,
            mean: scored.mean_return,
            standard_error: scored.standard_error,
            swung_up: swung_up as f64 / scored.episodes.len() as f64,
        });
    }

    println!();
    println!(
        "{:<11} {:>6} {:>9} {:>9} {:>18} {:>9}",
        "method", "gain", "friction", "MFMC", "true return", "swung up"
    );
    for r in &rows {
        let (gain, friction) = match &r.theta {
            Some(t) => (format!("{:.3}", t[0]), format!("{:.3}", t[1])),
            None => ("-".into(), "-".into()),
        };
        println!(
            "{:<11} {:>6} {:>9} {:>9.1} {:>10.1} +- {:>4.1} {:>8.0}%",
            r.method.name(),
            gain,
            friction,
            r.mfmc,
            r.mean,
            r.standard_error,
            100.0 * r.swung_up
        );
    }
    println!(
        "(true return: mean +- standard error over {ROLLOUTS} rollouts on the dry-friction \
         pendulum; MFMC: the same policy's return estimated from the data, as RBMS sees it)"
    );

    let row = |m: Method| {
        rows.iter()
            .find(|r| r.method == m)
            .expect("every method has a row")
    };
    let (truth, ml, rbms) = (row(Method::TrueModel), row(Method::Ml), row(Method::Rbms));
    // Computed from the numbers above, never assumed: say what they show.
    let gap = rbms.mean - ml.mean;
    let noise = 2.0 * (rbms.standard_error.powi(2) + ml.standard_error.powi(2)).sqrt();
    println!();
    if gap > noise {
        println!(
            "On the real pendulum RBMS's plan earns {gap:.0} more return than ML's \
             ({:.0}% vs {:.0}% of rollouts reach upright; the true-model planner: {:.1}): \
             the model with the better return, not the better fit, is the one to plan with.",
            100.0 * rbms.swung_up,
            100.0 * ml.swung_up,
            truth.mean
        );
    } else {
        println!(
            "RBMS does not beat ML here (difference {gap:.1}, noise +-{noise:.1}); \
             the true-model planner: {:.1}.",
            truth.mean
        );
    }

    // For CI: the README's table, within stated tolerances. The numbers
    // are deterministic (seeded, the same on any thread count), so the
    // tolerances only leave room for a deliberate change to the search or
    // the acceptance rule that moves RBMS's pick a little; a change that
    // loses the swing-up, or makes ML's plan pump, fails here.
    //   true model  -209.0 +- 1.1, 100 % swung up
    //   ML          -300.0 +- 0.0,   0 %
    //   RBMS        -215.5 +- 2.0,  96 %
    for r in &rows {
        assert!(
            r.mean.is_finite() && r.standard_error.is_finite() && r.mfmc.is_finite(),
            "{} produced a non-finite return",
            r.method
        );
    }
    let within = |r: &Row, expected: f64, tolerance: f64, min_up: f64, max_up: f64| {
        assert!(
            (r.mean - expected).abs() <= tolerance && (min_up..=max_up).contains(&r.swung_up),
            "{}: true return {:.1} (expected {expected} +- {tolerance}), {:.0}% swung up \
             (expected {:.0}% to {:.0}%)",
            r.method,
            r.mean,
            100.0 * r.swung_up,
            100.0 * min_up,
            100.0 * max_up
        );
    };
    within(truth, -209.0, 5.0, 0.98, 1.0);
    within(ml, -300.0, 5.0, 0.0, 0.05);
    within(rbms, -215.5, 10.0, 0.90, 1.0);
    assert!(
        gap > noise,
        "RBMS's lead over ML ({gap:.1}) is within the noise ({noise:.1})"
    );
    Ok(())
}
