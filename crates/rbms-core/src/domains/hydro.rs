//! The hydrodynamic cart-pole surrogate (the paper's Sec. V-C).
//!
//! The paper's third system is a real water-channel rig whose data are not
//! public. This module simulates a stand-in with the fluid effects that make
//! the standard cart-pole model class badly misspecified (the project's
//! `domains.md`, sections 3 and 3a, which this module follows literally).
//!
//! A flat plate (chord `c`, span `s`) stands in a flow of speed `U`, pinned
//! at its trailing edge to a cart that moves across the stream. At
//! `psi = 0` the plate points upstream; the flow turns it downstream (the
//! "weather vane" effect), so upright is unstable, as gravity makes it for
//! a pole. The cart's velocity and the plate's pitch rate change the angle
//! of attack, and the fluid has memory:
//!
//! ```text
//! apparent flow at the 3/4-chord point (c/4 from the pivot):
//!   w_n = U sin(psi) - xdot cos(psi) - (c/4) psidot
//!   w_t = U cos(psi) + xdot sin(psi)
//!   alpha = atan2(w_n, w_t),  V^2 = w_n^2 + w_t^2
//! quasi-steady normal-force coefficient:
//!   C_qs = a_L sin(alpha) cos(alpha) + C_D90 sin(alpha) |sin(alpha)|
//! Wagner/Jones-type lag (hidden states w1, w2):
//!   w1' = 0.0455 (2U/c) (0.165 C_qs - w1)
//!   w2' = 0.3    (2U/c) (0.335 C_qs - w2)
//!   C_N = 0.5 C_qs + w1 + w2
//! torques about the pivot:
//!   tau_f  = c (0.75 - 0.25 |sin(alpha)|) * 0.5 rho V^2 c s * C_N
//!   tau_rd = -(rho C_D90 s c^4 / 8) psidot |psidot|
//!   tau_vs = 0.05 (0.5 rho U^2) s c^2 (|sin(alpha)| + 0.1) sin(phi)
//!   phi'   = 2 pi St U / (c (|sin(alpha)| + 0.1)),  phi += N(0, 0.3^2) per step
//! pole:     J psiacc = tau_f + tau_rd + tau_vs - b psidot - K_c cos(psi) xacc
//!                      - m_a xdot^2 sin(psi) cos(psi)
//! actuator: xacc = acc,  acc' = (A_max u_{t-1} - acc) / tau_a
//! ```
//!
//! with `m_a = rho pi (c/2)^2 s` (added mass), `J = m_p c^2 / 3 + I_fw +
//! m_a (c/2)^2 + rho pi s (c/2)^4 / 8` and `K_c = (m_p + m_a) c / 2`.
//!
//! The continuous state `(x, psi, xdot, psidot, w1, w2, phi, acc)` is
//! integrated with RK4, `substeps` per control step. The learner observes
//! `(x, psi, xdot, psidot)` only (with sensor noise on `psi`); the lag
//! states, the shedding phase, the actuator state, the delayed command and
//! the current sensor error are the true system's hidden state.
//!
//! Two readings the spec leaves open, fixed here:
//!
//! * **Hard stop.** After every substep a cart beyond `|x| = track_limit` is
//!   put back on the stop with `xdot = 0`, and while it rests on a stop with
//!   the actuator pushing outward the cart does not accelerate, so the
//!   pole feels `xacc = 0` there, not the actuator's `acc` (the stop holds
//!   the cart). The impulse of the sudden stop on the pole is not modelled.
//! * **Sensor noise** is measurement noise: the observed `psi` is the true
//!   angle plus `N(0, psi_noise^2)`, drawn once per step; the dynamics run
//!   on the true angle, recovered from the hidden sensor error. It is on by
//!   default (0.001 rad, the spec's table); set `psi_noise = 0` to remove it.
//!
//! The model class is the standard cart-pole (Sec. V-B's equations, shared
//! with [`super::cart_pole`]) with the action mapped to a force; the
//! behaviour policy is a family of poor, noisy linear controllers.

use std::f64::consts::PI;

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::config::{check, ConfigError};
use crate::distance::{ActionTerm, DistanceSpec};
use crate::domains::cart_pole::euler;
use crate::domains::{Domain, DomainOptions, Simulator};
use crate::grid::{Axis, GridSpec};
use crate::policies::LinearFeedback;
use crate::rng::SimRng;
use crate::rollout::{BehaviourPolicy, StartDistribution};
use crate::tabular::Unvisited;
use crate::task::{
    ActionSet, ModelClass, ParamSpec, PolicyClass, StateSpace, Task, TrueSystem, ACTION_COUNT_RANGE,
};

/// The paper's action set: 21 commands `u in {-1, -0.9, ..., 1}`.
pub fn default_actions() -> Vec<f64> {
    (0..21).map(|a| (a as f64 - 10.0) / 10.0).collect()
}

/// Every constant of the surrogate; the defaults are `domains.md` §3a.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HydroConfig {
    // ---- geometry and fluid ----
    /// Plate chord `c` (m): pivot (trailing edge) to leading edge.
    pub chord: f64,
    /// Plate span `s` (m), the submerged height.
    pub span: f64,
    /// Water density `rho` (kg/m^3).
    pub rho: f64,
    /// Free-stream flow speed `U` (m/s); 0.231 is Re 15,000 at 6.5 cm.
    pub flow_speed: f64,
    /// Lift-curve slope `a_L` (1/rad). `None` (the default): from the aspect
    /// ratio `AR = span / chord`, `a_L = 2 pi AR / (AR + 2)` (3.81 here).
    pub lift_slope: Option<f64>,
    /// Normal-force coefficient of the plate broadside to the flow, `C_D90`
    /// (dimensionless); also sets the rotational drag.
    pub drag_coefficient_90: f64,
    /// Centre of pressure at small angles of attack, as a fraction of the
    /// chord from the pivot (the quarter chord: 0.75, dimensionless).
    pub pressure_centre: f64,
    /// How far the centre of pressure moves toward mid-chord at
    /// `|sin(alpha)| = 1`, as a fraction of the chord (0.25, dimensionless).
    pub pressure_centre_shift: f64,
    // ---- Wagner/Jones lag: C_N = direct C_qs + w1 + w2 ----
    /// The immediate share of `C_qs` in `C_N` (0.5, dimensionless).
    pub wagner_direct: f64,
    /// Rate of `w1` in units of `2U/c` (0.0455, dimensionless).
    pub wagner_rate1: f64,
    /// Steady-state gain of `w1` on `C_qs` (0.165, dimensionless).
    pub wagner_gain1: f64,
    /// Rate of `w2` in units of `2U/c` (0.3, dimensionless).
    pub wagner_rate2: f64,
    /// Steady-state gain of `w2` on `C_qs` (0.335, dimensionless).
    pub wagner_gain2: f64,
    // ---- pole ----
    /// Plate mass `m_p` (kg): 3 mm aluminium; its inertia about the pivot
    /// is `m_p c^2 / 3`.
    pub plate_mass: f64,
    /// Flywheel inertia about the pivot `I_fw` (kg m^2).
    pub flywheel_inertia: f64,
    /// Pivot damping `b` (N m s).
    pub pivot_damping: f64,
    // ---- vortex shedding ----
    /// Amplitude of the shedding torque in units of `0.5 rho U^2 s c^2`
    /// times the projected width (0.05, dimensionless).
    pub shedding_amplitude: f64,
    /// Strouhal number `St` of the shedding (dimensionless).
    pub strouhal: f64,
    /// Added to `|sin(alpha)|` as the plate's projected width (in chords)
    /// that sets the shedding torque and frequency (0.1, dimensionless).
    pub shedding_width: f64,
    /// Standard deviation of the shedding phase jitter, drawn once per
    /// control step (rad).
    pub phase_jitter: f64,
    // ---- actuator and track ----
    /// Cart acceleration at full command `A_max` (m/s^2): `acc -> A_max u`.
    pub accel_max: f64,
    /// Time constant of the actuator's first-order lag `tau_a` (s).
    pub actuator_lag: f64,
    /// Hard stops at `|x| = track_limit` (m); also `x_max` of the reward.
    pub track_limit: f64,
    // ---- simulation and task ----
    /// The discrete commands `u` (dimensionless, in `[-1, 1]`, 1 being full
    /// acceleration `accel_max`), strictly increasing, 2 to 21 of them. A
    /// dataset's `action` column indexes this list, so data logged on a rig
    /// with its own command set declares it here (`--set actions=[...]`)
    /// or in the dataset file's `# actions = [...]` line.
    pub actions: Vec<f64>,
    /// Control period (s): 50 Hz.
    pub dt: f64,
    /// RK4 substeps per control step.
    pub substeps: usize,
    /// Standard deviation of the sensor noise on the observed `psi` (rad);
    /// on by default, 0 turns it off.
    pub psi_noise: f64,
    /// `psi_max` (rad): `|psi| > psi_max` is terminal; it also scales the
    /// reward.
    pub psi_max: f64,
    /// Episode length `T` (steps): 500 steps are 10 s.
    pub horizon: usize,
    // ---- planner grid and distance ranges ----
    /// Planner grid points along `x`.
    pub grid_x: usize,
    /// Planner grid points along `psi`.
    pub grid_psi: usize,
    /// Planner grid points along `xdot`.
    pub grid_xdot: usize,
    /// Planner grid points along `psidot`.
    pub grid_psidot: usize,
    /// Grid (and MFMC distance, and state-space) range `[-limit, limit]`
    /// of `x` (m). For this and the three limits below, the spec says
    /// "ranges from the observed data"; the defaults are the bounds the
    /// prototype of this surrogate observed (`|x| <= 0.08` is the track
    /// itself, `|psi| <= pi/15` the terminal angle, `|xdot| <= 0.2`,
    /// `|psidot| <= 3`), fixed here so that the grid does not depend on
    /// which dataset is loaded.
    pub grid_x_limit: f64,
    /// Grid, distance and state-space range `[-limit, limit]` of `psi` (rad).
    pub grid_psi_limit: f64,
    /// Grid, distance and state-space range `[-limit, limit]` of `xdot` (m/s).
    pub grid_xdot_limit: f64,
    /// Grid, distance and state-space range `[-limit, limit]` of `psidot`
    /// (rad/s).
    pub grid_psidot_limit: f64,
    /// Tabular model: what (node, action) pairs without data lead to.
    pub unvisited: Unvisited,
    /// Reward per step for not having fallen, added to the spec's quadratic
    /// cost `-(psi/psi_max)^2 - 0.1 (x/x_max)^2`. An ended episode earns
    /// nothing more, so with a pure cost (0 here) falling at once would be
    /// every planner's best policy; 1 makes every upright step worth more
    /// than falling (the cost is at most 1.1 inside the limits).
    ///
    /// It is the same as a fall penalty of `b` per step left: an episode
    /// that falls after `k` of `T` steps earns `b k + cost` here and
    /// `cost - b (T - k)` with the penalty, which differ by the constant
    /// `b T`. The planner (undiscounted, finite horizon) and MFMC (sums
    /// of rewards) rank every policy the same under both.
    pub survival_reward: f64,
    /// Model class: the force (N) that action `u = 1` applies. Fixed, not
    /// fitted: the cart-pole equations depend on `F / M`, `m_p / M` and `l`
    /// only, so a fitted force scale would be a flat direction.
    pub model_force_scale: f64,
    // ---- behaviour controllers (training data) ----
    /// Per-episode range `[lo, hi]` (drawn uniformly) of `kp`, the gain on
    /// `psi` (1/rad) of the poor linear controllers
    /// `u = kp psi + kd psidot + kx x + kv xdot + noise` that log the
    /// training data.
    pub behaviour_kp: [f64; 2],
    /// Per-episode range of `kd`, the gain on `psidot` (s/rad); the
    /// default keeps it `<= 0.3`, too little derivative action.
    pub behaviour_kd: [f64; 2],
    /// Per-episode range of `kx`, the gain on `x` (1/m).
    pub behaviour_kx: [f64; 2],
    /// Per-episode range of `kv`, the gain on `xdot` (s/m); the default
    /// keeps it `>= 0`, positive cart-velocity feedback.
    pub behaviour_kv: [f64; 2],
    /// Range `[lo, hi]` of the per-episode standard deviation of the
    /// Gaussian noise added to the command `u` (dimensionless).
    pub behaviour_noise: [f64; 2],
}

impl Default for HydroConfig {
    fn default() -> Self {
        Self {
            chord: 0.065,
            span: 0.20,
            rho: 1000.0,
            flow_speed: 0.231,
            lift_slope: None,
            drag_coefficient_90: 2.0,
            pressure_centre: 0.75,
            pressure_centre_shift: 0.25,
            wagner_direct: 0.5,
            wagner_rate1: 0.0455,
            wagner_gain1: 0.165,
            wagner_rate2: 0.3,
            wagner_gain2: 0.335,
            plate_mass: 0.105,
            flywheel_inertia: 1e-3,
            pivot_damping: 2e-4,
            shedding_amplitude: 0.05,
            strouhal: 0.15,
            shedding_width: 0.1,
            phase_jitter: 0.3,
            accel_max: 1.0,
            actuator_lag: 0.03,
            track_limit: 0.08,
            actions: default_actions(),
            dt: 0.02,
            substeps: 10,
            psi_noise: 0.001,
            psi_max: PI / 15.0,
            horizon: 500,
            grid_x: 7,
            grid_psi: 11,
            grid_xdot: 11,
            grid_psidot: 11,
            grid_x_limit: 0.08,
            grid_psi_limit: PI / 15.0,
            grid_xdot_limit: 0.2,
            grid_psidot_limit: 3.0,
            unvisited: Unvisited::Pessimistic,
            survival_reward: 1.0,
            model_force_scale: 1.0,
            behaviour_kp: [-10.0, 60.0],
            behaviour_kd: [-1.0, 0.3],
            behaviour_kx: [-10.0, 10.0],
            behaviour_kv: [0.0, 5.0],
            behaviour_noise: [0.0, 0.3],
        }
    }
}

fn positive(v: f64, field: &str) -> Result<(), ConfigError> {
    check(v.is_finite() && v > 0.0, field, "must be finite and > 0")
}

fn non_negative(v: f64, field: &str) -> Result<(), ConfigError> {
    check(v.is_finite() && v >= 0.0, field, "must be finite and >= 0")
}

fn range(r: [f64; 2], field: &str) -> Result<(), ConfigError> {
    check(
        r[0].is_finite() && r[1].is_finite() && r[0] <= r[1],
        field,
        "must be [lo, hi], finite, with lo <= hi",
    )
}

impl HydroConfig {
    /// Check every constant; the error names the first bad field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive(self.chord, "chord")?;
        positive(self.model_force_scale, "model_force_scale")?;
        check(
            self.survival_reward.is_finite(),
            "survival_reward",
            "must be finite",
        )?;
        positive(self.span, "span")?;
        positive(self.rho, "rho")?;
        positive(self.flow_speed, "flow_speed")?;
        if let Some(a) = self.lift_slope {
            positive(a, "lift_slope")?;
        }
        non_negative(self.drag_coefficient_90, "drag_coefficient_90")?;
        check(
            self.pressure_centre.is_finite() && (0.0..=1.0).contains(&self.pressure_centre),
            "pressure_centre",
            "must lie in [0, 1] (a fraction of the chord)",
        )?;
        check(
            self.pressure_centre_shift.is_finite()
                && self.pressure_centre_shift >= 0.0
                && self.pressure_centre_shift <= self.pressure_centre,
            "pressure_centre_shift",
            "must lie in [0, pressure_centre]",
        )?;
        non_negative(self.wagner_direct, "wagner_direct")?;
        positive(self.wagner_rate1, "wagner_rate1")?;
        non_negative(self.wagner_gain1, "wagner_gain1")?;
        positive(self.wagner_rate2, "wagner_rate2")?;
        non_negative(self.wagner_gain2, "wagner_gain2")?;
        positive(self.plate_mass, "plate_mass")?;
        non_negative(self.flywheel_inertia, "flywheel_inertia")?;
        non_negative(self.pivot_damping, "pivot_damping")?;
        non_negative(self.shedding_amplitude, "shedding_amplitude")?;
        non_negative(self.strouhal, "strouhal")?;
        positive(self.shedding_width, "shedding_width")?;
        non_negative(self.phase_jitter, "phase_jitter")?;
        positive(self.accel_max, "accel_max")?;
        positive(self.actuator_lag, "actuator_lag")?;
        positive(self.track_limit, "track_limit")?;
        check(
            ACTION_COUNT_RANGE.contains(&self.actions.len()),
            "actions",
            "must list 2 to 21 commands",
        )?;
        check(
            self.actions
                .iter()
                .all(|u| u.is_finite() && (-1.0..=1.0).contains(u)),
            "actions",
            "every command must lie in [-1, 1]",
        )?;
        check(
            self.actions.windows(2).all(|w| w[0] < w[1]),
            "actions",
            "must be strictly increasing",
        )?;
        positive(self.dt, "dt")?;
        check(
            (1..=1000).contains(&self.substeps),
            "substeps",
            "must lie in 1..=1000",
        )?;
        non_negative(self.psi_noise, "psi_noise")?;
        check(
            self.psi_max.is_finite() && self.psi_max > 0.0 && self.psi_max < PI / 2.0,
            "psi_max",
            "must lie in (0, pi/2)",
        )?;
        check(self.horizon >= 1, "horizon", "must be >= 1")?;
        check(self.grid_x >= 2, "grid_x", "must be >= 2")?;
        check(self.grid_psi >= 2, "grid_psi", "must be >= 2")?;
        check(self.grid_xdot >= 2, "grid_xdot", "must be >= 2")?;
        check(self.grid_psidot >= 2, "grid_psidot", "must be >= 2")?;
        positive(self.grid_x_limit, "grid_x_limit")?;
        positive(self.grid_psi_limit, "grid_psi_limit")?;
        positive(self.grid_xdot_limit, "grid_xdot_limit")?;
        positive(self.grid_psidot_limit, "grid_psidot_limit")?;
        range(self.behaviour_kp, "behaviour_kp")?;
        range(self.behaviour_kd, "behaviour_kd")?;
        range(self.behaviour_kx, "behaviour_kx")?;
        range(self.behaviour_kv, "behaviour_kv")?;
        range(self.behaviour_noise, "behaviour_noise")?;
        check(
            self.behaviour_noise[0] >= 0.0,
            "behaviour_noise",
            "must be >= 0",
        )
    }

    /// `a_L`: the configured value, or `2 pi AR / (AR + 2)`, `AR = s / c`.
    pub fn effective_lift_slope(&self) -> f64 {
        self.lift_slope.unwrap_or_else(|| {
            let ar = self.span / self.chord;
            2.0 * PI * ar / (ar + 2.0)
        })
    }
}

/// Quantities derived from the constants once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Derived {
    /// Lift-curve slope `a_L` (1/rad).
    pub lift_slope: f64,
    /// Added mass `m_a = rho pi (c/2)^2 s` (kg).
    pub added_mass: f64,
    /// Pole inertia about the pivot, added inertia included, `J` (kg m^2).
    pub inertia: f64,
    /// Cart-to-pole coupling `K_c = (m_p + m_a) c / 2` (kg m).
    pub coupling: f64,
    /// Rotational drag coefficient `rho C_D90 s c^4 / 8` (N m s^2).
    pub rotational_drag: f64,
    /// Lag rate unit `2U/c` (1/s).
    pub lag_unit: f64,
}

impl Derived {
    fn new(c: &HydroConfig) -> Self {
        let half = c.chord / 2.0;
        let added_mass = c.rho * PI * half * half * c.span;
        let inertia = c.plate_mass * c.chord * c.chord / 3.0
            + c.flywheel_inertia
            + added_mass * half * half
            + c.rho * PI * c.span * half.powi(4) / 8.0;
        Self {
            lift_slope: c.effective_lift_slope(),
            added_mass,
            inertia,
            coupling: (c.plate_mass + added_mass) * half,
            rotational_drag: c.rho * c.drag_coefficient_90 * c.span * c.chord.powi(4) / 8.0,
            lag_unit: 2.0 * c.flow_speed / c.chord,
        }
    }
}

/// The fluid quantities at one continuous state (for inspection and tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fluid {
    /// Angle of attack `alpha` (rad).
    pub alpha: f64,
    /// Apparent flow speed squared `V^2` (m^2/s^2).
    pub speed_sq: f64,
    /// Quasi-steady normal-force coefficient `C_qs`.
    pub c_qs: f64,
    /// Lagged normal-force coefficient `C_N`.
    pub c_n: f64,
    /// Fluid torque `tau_f` (N m).
    pub tau_f: f64,
    /// Rotational drag torque `tau_rd` (N m).
    pub tau_rd: f64,
    /// Vortex-shedding torque `tau_vs` (N m).
    pub tau_vs: f64,
    /// Shedding phase rate `phi'` (rad/s).
    pub phase_rate: f64,
}

/// Index of each component of the continuous state.
const X: usize = 0;
const PSI: usize = 1;
const XDOT: usize = 2;
const PSIDOT: usize = 3;
const W1: usize = 4;
const W2: usize = 5;
const PHI: usize = 6;
const ACC: usize = 7;

/// Hidden state layout: `w1, w2, phi, acc` (as in the continuous state),
/// then the delayed command `u_prev` and the sensor error of the last
/// observed `psi` (observed minus true).
pub const HIDDEN: [&str; 6] = ["w1", "w2", "phi", "acc", "u_prev", "psi_sensor_error"];

/// The task and the true system.
#[derive(Clone, Debug)]
pub struct HydroCartPole {
    cfg: HydroConfig,
    derived: Derived,
    space: StateSpace,
    actions: ActionSet,
}

impl HydroCartPole {
    /// The surrogate for `cfg`, after [`HydroConfig::validate`]; derives
    /// the physical constants once ([`Derived`]).
    pub fn new(cfg: HydroConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let space = StateSpace::new(
            &["x", "psi", "xdot", "psidot"],
            &[
                -cfg.grid_x_limit,
                -cfg.grid_psi_limit,
                -cfg.grid_xdot_limit,
                -cfg.grid_psidot_limit,
            ],
            &[
                cfg.grid_x_limit,
                cfg.grid_psi_limit,
                cfg.grid_xdot_limit,
                cfg.grid_psidot_limit,
            ],
        );
        let actions = ActionSet::new(cfg.actions.clone());
        Ok(Self {
            derived: Derived::new(&cfg),
            cfg,
            space,
            actions,
        })
    }

    /// The constants it was built from.
    pub fn config(&self) -> &HydroConfig {
        &self.cfg
    }

    /// The physical constants derived from the config (added mass,
    /// inertia, coupling, ...).
    pub fn derived(&self) -> &Derived {
        &self.derived
    }

    /// Seconds stabilised for an episode of `steps` steps.
    pub fn time_stabilised(&self, steps: usize) -> f64 {
        steps as f64 * self.cfg.dt
    }

    /// The fluid forces at continuous state `y`
    /// (`x, psi, xdot, psidot, w1, w2, phi, acc`).
    pub fn fluid(&self, y: &[f64; 8]) -> Fluid {
        let (c, d) = (&self.cfg, &self.derived);
        let (u, chord) = (c.flow_speed, c.chord);
        let (sin_psi, cos_psi) = y[PSI].sin_cos();
        let w_n = u * sin_psi - y[XDOT] * cos_psi - 0.25 * chord * y[PSIDOT];
        let w_t = u * cos_psi + y[XDOT] * sin_psi;
        let speed_sq = w_n * w_n + w_t * w_t;
        let alpha = w_n.atan2(w_t);
        let (sin_a, cos_a) = alpha.sin_cos();
        let c_qs = d.lift_slope * sin_a * cos_a + c.drag_coefficient_90 * sin_a * sin_a.abs();
        let c_n = c.wagner_direct * c_qs + y[W1] + y[W2];
        let arm = chord * (c.pressure_centre - c.pressure_centre_shift * sin_a.abs());
        let tau_f = arm * 0.5 * c.rho * speed_sq * chord * c.span * c_n;
        let tau_rd = -d.rotational_drag * y[PSIDOT] * y[PSIDOT].abs();
        let width = sin_a.abs() + c.shedding_width;
        let tau_vs = c.shedding_amplitude
            * (0.5 * c.rho * u * u)
            * c.span
            * chord
            * chord
            * width
            * y[PHI].sin();
        let phase_rate = 2.0 * PI * c.strouhal * u / (chord * width);
        Fluid {
            alpha,
            speed_sq,
            c_qs,
            c_n,
            tau_f,
            tau_rd,
            tau_vs,
            phase_rate,
        }
    }

    /// The cart's acceleration: the actuator's, except while the cart rests
    /// on a stop with the actuator pushing outward (the stop holds it).
    fn cart_acceleration(&self, y: &[f64; 8]) -> f64 {
        let lim = self.cfg.track_limit;
        let acc = y[ACC];
        if (y[X] >= lim && acc > 0.0) || (y[X] <= -lim && acc < 0.0) {
            0.0
        } else {
            acc
        }
    }

    /// Time derivative of the continuous state under actuator target
    /// `target = A_max u_prev` (m/s^2).
    pub fn derivative(&self, y: &[f64; 8], target: f64) -> [f64; 8] {
        let (c, d) = (&self.cfg, &self.derived);
        let f = self.fluid(y);
        let xacc = self.cart_acceleration(y);
        let (sin_psi, cos_psi) = y[PSI].sin_cos();
        let psiacc = (f.tau_f + f.tau_rd + f.tau_vs
            - c.pivot_damping * y[PSIDOT]
            - d.coupling * cos_psi * xacc
            - d.added_mass * y[XDOT] * y[XDOT] * sin_psi * cos_psi)
            / d.inertia;
        [
            y[XDOT],
            y[PSIDOT],
            xacc,
            psiacc,
            c.wagner_rate1 * d.lag_unit * (c.wagner_gain1 * f.c_qs - y[W1]),
            c.wagner_rate2 * d.lag_unit * (c.wagner_gain2 * f.c_qs - y[W2]),
            f.phase_rate,
            (target - y[ACC]) / c.actuator_lag,
        ]
    }

    /// Integrate `y` over one control step (RK4, `substeps` substeps, the
    /// hard stop applied after each), without the per-step noise.
    pub fn integrate(&self, y: &mut [f64; 8], target: f64) {
        let h = self.cfg.dt / self.cfg.substeps as f64;
        let lim = self.cfg.track_limit;
        let add = |y: &[f64; 8], k: &[f64; 8], s: f64| -> [f64; 8] {
            std::array::from_fn(|i| y[i] + s * k[i])
        };
        for _ in 0..self.cfg.substeps {
            let k1 = self.derivative(y, target);
            let k2 = self.derivative(&add(y, &k1, h / 2.0), target);
            let k3 = self.derivative(&add(y, &k2, h / 2.0), target);
            let k4 = self.derivative(&add(y, &k3, h), target);
            for i in 0..8 {
                y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            if y[X].abs() >= lim {
                y[X] = lim.copysign(y[X]);
                y[XDOT] = 0.0;
            }
        }
    }
}

impl Task for HydroCartPole {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }
    fn actions(&self) -> &ActionSet {
        &self.actions
    }
    /// `-(psi/psi_max)^2 - 0.1 (x/x_max)^2`, `x_max` the track limit.
    fn reward(&self, s: &[f64]) -> f64 {
        let p = s[PSI] / self.cfg.psi_max;
        let x = s[X] / self.cfg.track_limit;
        self.cfg.survival_reward - p * p - 0.1 * x * x
    }
    fn reward_bounds(&self) -> (f64, f64) {
        (self.cfg.survival_reward - 1.1, self.cfg.survival_reward)
    }
    fn is_terminal(&self, s: &[f64]) -> bool {
        // NaN (a diverged model) is terminal too.
        s[PSI].is_nan() || s[PSI].abs() > self.cfg.psi_max
    }
    fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) {
        s.fill(0.0);
    }
    fn horizon(&self) -> usize {
        self.cfg.horizon
    }
}

impl TrueSystem for HydroCartPole {
    fn task(&self) -> &dyn Task {
        self
    }

    fn hidden_dim(&self) -> usize {
        HIDDEN.len()
    }

    /// Zero lag states, actuator, delayed command and sensor error; a
    /// shedding phase uniform in `[0, 2 pi)`.
    fn reset_hidden(&self, _s: &[f64], hidden: &mut [f64], rng: &mut SimRng) {
        hidden.fill(0.0);
        hidden[2] = rng.random_range(0.0..2.0 * PI);
    }

    fn step(&self, s: &[f64], hidden: &mut [f64], a: usize, rng: &mut SimRng, next: &mut [f64]) {
        let mut y = [
            s[X],
            s[PSI] - hidden[5],
            s[XDOT],
            s[PSIDOT],
            hidden[0],
            hidden[1],
            hidden[2],
            hidden[3],
        ];
        // One step of command delay: this step tracks the previous command.
        let target = self.cfg.accel_max * hidden[4];
        self.integrate(&mut y, target);
        if self.cfg.phase_jitter > 0.0 {
            let z: f64 = StandardNormal.sample(rng);
            y[PHI] += self.cfg.phase_jitter * z;
        }
        let noise = if self.cfg.psi_noise > 0.0 {
            let z: f64 = StandardNormal.sample(rng);
            self.cfg.psi_noise * z
        } else {
            0.0
        };
        next[X] = y[X];
        next[PSI] = y[PSI] + noise;
        next[XDOT] = y[XDOT];
        next[PSIDOT] = y[PSIDOT];
        hidden[0] = y[W1];
        hidden[1] = y[W2];
        hidden[2] = y[PHI].rem_euclid(2.0 * PI);
        hidden[3] = y[ACC];
        hidden[4] = self.actions.value(a);
        hidden[5] = noise;
    }
}

/// Training episodes start upright and at rest, like evaluation.
impl StartDistribution for HydroCartPole {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
        self.sample_start(rng, s)
    }
}

/// Search boxes of the model class, `[lo, hi]` (all log scale, so every
/// decade counts the same). An acceleration-commanded actuator behaves like
/// a heavy cart (`m_p / M` small) pushed with `F / M` near `A_max`
/// (1 m/s^2), so `m_c` reaches 100 kg and `F_scale` 100 N; the "pole" is
/// the plate plus its added mass (about 0.77 kg); `l` spans the chord's
/// scale (the cart-to-pole coupling `J / K_c` is about 0.08 m) up to the
/// length that makes gravity match the flow's divergence (about 0.3 m),
/// with a decade of margin either side where it is cheap. The force scale
/// is fixed (`model_force_scale`, 1 N by default): the cart-pole's dynamics
/// depend only on `F / M`, `m_p / M` and `l`, so with `F` fixed the three
/// parameters are identifiable.
pub const MODEL_BOXES: [(&str, f64, f64); 3] =
    [("m_c", 0.1, 100.0), ("m_p", 0.01, 10.0), ("l", 0.01, 2.0)];

/// The standard cart-pole as a model of the surrogate: Sec. V-B's Euler
/// step (no wind, no noise) with force `F = u * model_force_scale`,
/// parameters `(m_c, m_p, l)`. Gravity stays 9.8: the flow plays its role.
#[derive(Clone, Debug)]
pub struct StandardCartPoleForHydro {
    gravity: f64,
    dt: f64,
    /// The force of each action: `u * model_force_scale`.
    forces: Vec<f64>,
    params: Vec<ParamSpec>,
}

/// Gravity of the model class (m/s^2).
pub const MODEL_GRAVITY: f64 = 9.8;

impl StandardCartPoleForHydro {
    /// The class for `cfg`'s control period and action set, with
    /// [`MODEL_BOXES`] on a log scale.
    pub fn new(cfg: &HydroConfig) -> Self {
        Self {
            gravity: MODEL_GRAVITY,
            dt: cfg.dt,
            forces: cfg
                .actions
                .iter()
                .map(|u| u * cfg.model_force_scale)
                .collect(),
            params: MODEL_BOXES
                .iter()
                .map(|&(name, lo, hi)| ParamSpec::new(name, lo, hi, true))
                .collect(),
        }
    }
}

impl ModelClass for StandardCartPoleForHydro {
    fn name(&self) -> &str {
        "standard-cart-pole-hydro"
    }
    fn params(&self) -> &[ParamSpec] {
        &self.params
    }
    fn predict(&self, t: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
        euler(
            self.gravity,
            self.dt,
            t[0],
            t[1],
            t[2],
            self.forces[a],
            0.0,
            s,
            next,
        );
    }
}

/// The training-data controllers: per episode, gains `(kp, kd, kx, kv)` and
/// a noise level `sigma` drawn uniformly from the config's ranges; each
/// step `u = kp psi + kd psidot + kx x + kv xdot + sigma N(0, 1)`, clamped
/// to `[-1, 1]` and rounded to the nearest action.
///
/// The default ranges are poor by construction. On this surrogate almost
/// any PD law with `kd >= 1 s/rad` and a moderate positive `kp` stabilises
/// (the cart velocity it integrates tilts the apparent flow back), so the
/// family keeps `kd <= 0.3` (too little derivative action), `kv >= 0`
/// (positive cart-velocity feedback), and `kp` from the wrong sign to too
/// high. Measured over 20,000 episodes: median 0.66 s, 95th percentile
/// 1.1 s, longest 3.9 s.
#[derive(Clone, Debug)]
pub struct HydroBehaviour {
    actions: ActionSet,
    kp: [f64; 2],
    kd: [f64; 2],
    kx: [f64; 2],
    kv: [f64; 2],
    noise: [f64; 2],
}

impl HydroBehaviour {
    /// The controller family with `cfg`'s gain and noise ranges, acting on
    /// `cfg.actions`.
    pub fn new(cfg: &HydroConfig) -> Self {
        Self {
            actions: ActionSet::new(cfg.actions.clone()),
            kp: cfg.behaviour_kp,
            kd: cfg.behaviour_kd,
            kx: cfg.behaviour_kx,
            kv: cfg.behaviour_kv,
            noise: cfg.behaviour_noise,
        }
    }
}

fn uniform(rng: &mut SimRng, r: [f64; 2]) -> f64 {
    r[0] + (r[1] - r[0]) * rng.random::<f64>()
}

impl BehaviourPolicy for HydroBehaviour {
    /// `[kp, kd, kx, kv, sigma]`.
    fn begin_episode(&self, rng: &mut SimRng) -> Vec<f64> {
        vec![
            uniform(rng, self.kp),
            uniform(rng, self.kd),
            uniform(rng, self.kx),
            uniform(rng, self.kv),
            uniform(rng, self.noise),
        ]
    }

    fn act(&self, g: &[f64], s: &[f64], rng: &mut SimRng) -> usize {
        let z: f64 = StandardNormal.sample(rng);
        let u = g[0] * s[PSI] + g[1] * s[PSIDOT] + g[2] * s[X] + g[3] * s[XDOT] + g[4] * z;
        self.actions.nearest(u)
    }
}

/// The hydrodynamic cart-pole bundled for the experiments and the CLI.
pub struct HydroDomain {
    /// The surrogate true system (hidden fluid and actuator states).
    pub system: HydroCartPole,
    /// The standard cart-pole class with a fixed force per unit action.
    pub class: StandardCartPoleForHydro,
    /// The policy class of policy search: linear feedback on the command.
    pub policies: LinearFeedback,
    behaviour: HydroBehaviour,
}

/// Gain limits of the surrogate's linear feedback on the command (in
/// action units per unit state), per `(x, psi, xdot, psidot)`: wide enough
/// for the spec's stabilising law (`k_x = -35.9`, `k_psi = 37.6`,
/// `k_xdot = -50.7`, `k_psidot = 7.8`) and the behaviour family's poor ones.
const FEEDBACK_GAIN_LIMITS: [f64; 4] = [60.0, 100.0, 100.0, 20.0];

/// MFMC's distance: range-normalised over the four observed dimensions,
/// with the commands compared over the action set's span.
fn distance(system: &HydroCartPole) -> DistanceSpec {
    DistanceSpec {
        weights: (0..4).map(|d| 1.0 / system.space.range(d)).collect(),
        action: ActionTerm::Weighted(1.0 / system.actions.span()),
    }
}

impl HydroDomain {
    /// The domain for `cfg` (validated), with the poor-controller
    /// behaviour family.
    pub fn new(cfg: HydroConfig) -> Result<Self, ConfigError> {
        // The system validates the config; the others assume a valid one.
        let system = HydroCartPole::new(cfg)?;
        Ok(Self {
            policies: LinearFeedback::new(
                "hydro-feedback",
                &system.space,
                system.actions.clone(),
                &FEEDBACK_GAIN_LIMITS,
                &distance(&system),
            ),
            class: StandardCartPoleForHydro::new(&system.cfg),
            behaviour: HydroBehaviour::new(&system.cfg),
            system,
        })
    }

    /// Seconds stabilised for an episode of `steps` steps (the paper's
    /// Figure 5 metric, 0 to 10 s).
    pub fn time_stabilised(&self, steps: usize) -> f64 {
        self.system.time_stabilised(steps)
    }
}

impl Domain for HydroDomain {
    fn name(&self) -> &str {
        "hydro-cart-pole"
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
        let axis = |dim, limit: f64, points| Axis {
            dim,
            lo: -limit,
            hi: limit,
            points,
        };
        GridSpec::new(
            vec![
                axis(X, c.grid_x_limit, c.grid_x),
                axis(PSI, c.grid_psi_limit, c.grid_psi),
                axis(XDOT, c.grid_xdot_limit, c.grid_xdot),
                axis(PSIDOT, c.grid_psidot_limit, c.grid_psidot),
            ],
            vec![0.0; 4],
        )
    }
    /// Range-normalised L1 over all four state dimensions (the grid's
    /// ranges) plus `|a - a'| / (a_max - a_min)`, the paper's Sec. V-C.
    fn distance(&self) -> DistanceSpec {
        distance(&self.system)
    }
    /// The true system has hidden state (fluid lag, actuator, delay): it
    /// cannot be written as dynamics over the observed state, so there is
    /// no true-model planner.
    fn simulator(&self) -> Option<Simulator<'_>> {
        Some(Simulator {
            system: &self.system,
            training_starts: &self.system,
            behaviour: &self.behaviour,
            true_dynamics: None,
        })
    }
    fn options(&self) -> DomainOptions<'_> {
        DomainOptions {
            unvisited: self.system.cfg.unvisited,
            seconds_per_step: Some(self.system.time_stabilised(1)),
            ..DomainOptions::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::SILENT;
    use crate::rng::{rng_for, Stream};
    use crate::rollout::{evaluate, run_episode};
    use crate::task::Policy;
    use rand::SeedableRng;

    fn system(cfg: HydroConfig) -> HydroCartPole {
        HydroCartPole::new(cfg).unwrap()
    }

    /// Steps of one episode from `s0` under a state feedback `act`.
    fn episode(
        h: &HydroCartPole,
        s0: &[f64],
        seed: u64,
        mut act: impl FnMut(&[f64], &mut SimRng) -> usize,
    ) -> usize {
        let mut rng = rng_for(seed, Stream::Evaluation, 0);
        run_episode(
            h,
            0,
            s0,
            &mut rng,
            |s, r| act(s, r),
            |_, _, _, _, _, _, _| {},
        )
        .unwrap()
        .steps
    }

    /// The domain's linear-feedback policy class at gains `k = (k_psi,
    /// k_psidot, k_x, k_xdot)` (the spec's order).
    struct Linear {
        class: LinearFeedback,
        theta: [f64; 4],
    }

    fn linear(k: [f64; 4]) -> Linear {
        let d = HydroDomain::new(HydroConfig::default()).unwrap();
        let theta = [k[2], k[0], k[3], k[1]];
        crate::task::check_policy_params(&d.policies, &theta).expect("inside the class's box");
        Linear {
            class: d.policies,
            theta,
        }
    }

    impl Policy for Linear {
        fn act(&self, s: &[f64]) -> usize {
            self.class.act(&self.theta, s)
        }
    }

    #[test]
    fn derived_constants_match_the_table() {
        let h = system(HydroConfig::default());
        let d = h.derived();
        assert!((d.added_mass - 0.664).abs() < 1e-3, "{}", d.added_mass);
        assert!((d.inertia - 1.94e-3).abs() < 1e-5, "{}", d.inertia);
        assert!((d.coupling - 0.025).abs() < 1e-4, "{}", d.coupling);
        assert!((d.lift_slope - 3.81).abs() < 5e-3, "{}", d.lift_slope);
        let fixed = system(HydroConfig {
            lift_slope: Some(5.0),
            ..Default::default()
        });
        assert_eq!(fixed.derived().lift_slope, 5.0);
    }

    #[test]
    fn torques_match_hand_computation() {
        let h = system(HydroConfig::default());
        let y = [0.01, 0.1, 0.02, 0.5, 0.01, -0.005, 1.0, 0.3];
        let f = h.fluid(&y);
        // Apparent flow at the 3/4 chord, c/4 = 0.01625 m from the pivot.
        let w_n = 0.231 * 0.1f64.sin() - 0.02 * 0.1f64.cos() - 0.01625 * 0.5;
        let w_t = 0.231 * 0.1f64.cos() + 0.02 * 0.1f64.sin();
        let alpha = w_n.atan2(w_t);
        let v2 = w_n * w_n + w_t * w_t;
        let ar = 0.2 / 0.065;
        let a_l = 2.0 * PI * ar / (ar + 2.0);
        let c_qs = a_l * alpha.sin() * alpha.cos() + 2.0 * alpha.sin() * alpha.sin().abs();
        let c_n = 0.5 * c_qs + 0.01 - 0.005;
        let tau_f =
            0.065 * (0.75 - 0.25 * alpha.sin().abs()) * 0.5 * 1000.0 * v2 * 0.065 * 0.2 * c_n;
        let tau_rd = -(1000.0 * 2.0 * 0.2 * 0.065f64.powi(4) / 8.0) * 0.25;
        let width = alpha.sin().abs() + 0.1;
        let tau_vs =
            0.05 * (0.5 * 1000.0 * 0.231 * 0.231) * 0.2 * 0.065 * 0.065 * width * 1.0f64.sin();
        for (got, want, what) in [
            (f.alpha, alpha, "alpha"),
            (f.c_qs, c_qs, "C_qs"),
            (f.c_n, c_n, "C_N"),
            (f.tau_f, tau_f, "tau_f"),
            (f.tau_rd, tau_rd, "tau_rd"),
            (f.tau_vs, tau_vs, "tau_vs"),
        ] {
            assert!(
                (got - want).abs() <= 1e-12 * want.abs().max(1e-6),
                "{what}: {got} vs {want}"
            );
        }
        // Here the cart's and the plate's motion outweigh the lean ...
        assert!(alpha < 0.0 && f.tau_f < 0.0);
        // ... while leaning at rest, the flow pushes the plate further over.
        let rest = h.fluid(&[0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((rest.alpha - 0.1).abs() < 1e-15 && rest.tau_f > 0.0);
        // The pole equation and the actuator, with J and K_c from the table.
        let half: f64 = 0.0325;
        let m_a = 1000.0 * PI * half * half * 0.2;
        let j = 0.105 * 0.065 * 0.065 / 3.0
            + 1e-3
            + m_a * half * half
            + 1000.0 * PI * 0.2 * half.powi(4) / 8.0;
        let k_c = (0.105 + m_a) * half;
        let psiacc = (tau_f + tau_rd + tau_vs
            - 2e-4 * 0.5
            - k_c * 0.1f64.cos() * 0.3
            - m_a * 0.02 * 0.02 * 0.1f64.sin() * 0.1f64.cos())
            / j;
        let dy = h.derivative(&y, 1.0);
        assert!(
            (dy[PSIDOT] - psiacc).abs() < 1e-9 * psiacc.abs(),
            "{} vs {psiacc}",
            dy[PSIDOT]
        );
        assert_eq!((dy[X], dy[PSI], dy[XDOT]), (0.02, 0.5, 0.3));
        let lag = 2.0 * 0.231 / 0.065;
        assert!((dy[W1] - 0.0455 * lag * (0.165 * c_qs - 0.01)).abs() < 1e-12);
        assert!((dy[W2] - 0.3 * lag * (0.335 * c_qs + 0.005)).abs() < 1e-12);
        assert!((dy[PHI] - 2.0 * PI * 0.15 * 0.231 / (0.065 * width)).abs() < 1e-9);
        assert!((dy[ACC] - (1.0 - 0.3) / 0.03).abs() < 1e-12);
    }

    #[test]
    fn command_is_delayed_one_step_and_the_track_stops_the_cart() {
        let h = system(HydroConfig {
            psi_noise: 0.0,
            phase_jitter: 0.0,
            shedding_amplitude: 0.0,
            ..Default::default()
        });
        let mut rng = SimRng::seed_from_u64(3);
        let mut hidden = [0.0; 6];
        let (s, mut next) = ([0.0; 4], [0.0; 4]);
        TrueSystem::step(&h, &s, &mut hidden, 20, &mut rng, &mut next);
        assert_eq!(next, [0.0; 4], "the first command acts one step later");
        assert_eq!((hidden[3], hidden[4]), (0.0, 1.0));
        let s = next;
        TrueSystem::step(&h, &s, &mut hidden, 20, &mut rng, &mut next);
        let want = 1.0 - (-0.02f64 / 0.03).exp();
        assert!((hidden[3] - want).abs() < 1e-6, "{} vs {want}", hidden[3]);
        assert!(next[XDOT] > 0.0 && next[PSIDOT] < 0.0);
        // A cart running into the stop rests there, and the stop holds it.
        let mut y = [0.079, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 1.0];
        h.integrate(&mut y, 1.0);
        assert_eq!((y[X], y[XDOT]), (0.08, 0.0));
        let at_stop = h.derivative(&[0.08, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], 1.0);
        let free = h.derivative(&[0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 0.0);
        assert_eq!((at_stop[XDOT], at_stop[PSIDOT]), (0.0, free[PSIDOT]));
    }

    #[test]
    fn reward_terminal_and_actions() {
        let h = system(HydroConfig::default());
        let m = PI / 15.0;
        assert_eq!(h.reward(&[0.0; 4]), 1.0);
        assert!((h.reward(&[0.08, m, 0.0, 0.0]) - (1.0 - 1.1)).abs() < 1e-12);
        assert!((h.reward(&[0.04, -m / 2.0, 0.0, 0.0]) - (1.0 - 0.25 - 0.025)).abs() < 1e-12);
        // Staying up is worth more than falling (which earns nothing more):
        // a planner must not prefer to end the episode.
        assert!(h.reward(&[0.0, m * 0.9, 0.0, 0.0]) > 0.0);
        assert!(!h.is_terminal(&[0.0, m, 0.0, 0.0]));
        assert!(h.is_terminal(&[0.0, -m - 1e-9, 0.0, 0.0]));
        assert!(h.is_terminal(&[0.0, f64::NAN, 0.0, 0.0]));
        assert_eq!(h.actions().len(), 21);
        assert_eq!(h.actions().value(0), -1.0);
        assert_eq!(h.actions().value(10), 0.0);
        assert_eq!(h.actions().value(13), 0.3);
        assert_eq!(h.actions().nearest(0.26), 13);
        assert_eq!(h.actions().nearest(-7.0), 0);
        assert_eq!(h.actions().nearest(f64::NAN), 10);
        assert_eq!(h.time_stabilised(500), 10.0);
    }

    #[test]
    fn falls_open_loop() {
        let h = system(HydroConfig::default());
        let falls: Vec<f64> = (0..5)
            .map(|seed| h.time_stabilised(episode(&h, &[0.0, 0.01, 0.0, 0.0], seed, |_, _| 10)))
            .collect();
        println!("zero action from psi = 0.01 falls after {falls:?} s");
        assert!(falls.iter().all(|&t| (0.7..=1.5).contains(&t)), "{falls:?}");
        let random = (0..20)
            .map(|seed| episode(&h, &[0.0; 4], seed, |_, r| r.random_range(0..21)))
            .sum::<usize>() as f64
            * h.config().dt
            / 20.0;
        println!("random actions fall after {random:.2} s on average");
        assert!((0.2..=1.0).contains(&random), "{random}");
        // The asymptotic divergence rate (noise and shedding off).
        let quiet = system(HydroConfig {
            shedding_amplitude: 0.0,
            ..Default::default()
        });
        let mut y = [0.0, 1e-6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for _ in 0..50 {
            quiet.integrate(&mut y, 0.0);
        }
        let before = y[PSI];
        for _ in 0..25 {
            quiet.integrate(&mut y, 0.0);
        }
        let rate = (y[PSI] / before).ln() / 0.5;
        // The surrogate's own rate (README): 3.9 1/s. The spec's 5.8 is the
        // quasi-steady stiffness alone, without the Wagner lag and the
        // pitch-rate terms, so the full model must be well below it.
        println!("open-loop divergence rate {rate:.2} 1/s");
        assert!((3.7..4.1).contains(&rate), "{rate}");
    }

    /// Also: the policy class of `rbms-ps` contains a stabilising law.
    #[test]
    fn linear_feedback_stabilises() {
        let h = system(HydroConfig::default());
        // The spec's gains; in this module's conventions as well, u > 0
        // accelerates the cart toward +x, which turns psi > 0 back.
        let good = linear([37.6, 7.8, -35.9, -50.7]);
        let eval = evaluate(&h, &good, 50, 11, SILENT).unwrap();
        let full = eval.episodes.iter().filter(|e| e.steps == 500).count();
        println!("linear feedback: {full} / 50 runs stabilised for 10 s");
        assert!(full >= 45, "{full} / 50");
        // The same gains with the signs flipped fall at once.
        let bad = evaluate(&h, &linear([-37.6, -7.8, 35.9, 50.7]), 10, 11, SILENT).unwrap();
        assert!(h.time_stabilised(bad.mean_steps() as usize) < 1.0);
    }

    #[test]
    fn behaviour_controllers_are_poor() {
        let d = HydroDomain::new(HydroConfig::default()).unwrap();
        let data = d.simulator().unwrap().collect(316, 2013).unwrap();
        let mut steps = vec![0usize; 316];
        for t in data.iter() {
            steps[t.episode as usize] += 1;
        }
        steps.sort_unstable();
        let secs = |i: usize| d.time_stabilised(steps[i]);
        let total = steps.iter().sum::<usize>();
        println!(
            "behaviour, 316 episodes: min {:.2} s, median {:.2} s, 95% {:.2} s, max {:.2} s, \
             {total} transitions ({:.1} min)",
            secs(0),
            secs(158),
            secs(300),
            secs(315),
            d.time_stabilised(total) / 60.0
        );
        assert!(secs(315) < 5.0, "longest {} s", secs(315));
        assert!(secs(0) > 0.1 && secs(158) < 2.0);
        // The data uses the whole action set.
        let used = (0..21)
            .filter(|&a| data.iter().any(|t| t.action == a))
            .count();
        assert_eq!(used, 21);
    }

    #[test]
    fn same_seed_same_episodes() {
        let d = HydroDomain::new(HydroConfig::default()).unwrap();
        let a = d.simulator().unwrap().collect(8, 5).unwrap();
        let b = d.simulator().unwrap().collect(8, 5).unwrap();
        let c = d.simulator().unwrap().collect(8, 6).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn invalid_settings_name_the_field() {
        let cases: Vec<(HydroConfig, &str)> = vec![
            (
                HydroConfig {
                    plate_mass: -0.1,
                    ..Default::default()
                },
                "plate_mass",
            ),
            (
                HydroConfig {
                    substeps: 0,
                    ..Default::default()
                },
                "substeps",
            ),
            (
                HydroConfig {
                    chord: f64::NAN,
                    ..Default::default()
                },
                "chord",
            ),
            (
                HydroConfig {
                    flow_speed: f64::INFINITY,
                    ..Default::default()
                },
                "flow_speed",
            ),
            (
                HydroConfig {
                    lift_slope: Some(-1.0),
                    ..Default::default()
                },
                "lift_slope",
            ),
            (
                HydroConfig {
                    psi_noise: -1e-3,
                    ..Default::default()
                },
                "psi_noise",
            ),
            (
                HydroConfig {
                    actuator_lag: 0.0,
                    ..Default::default()
                },
                "actuator_lag",
            ),
            (
                HydroConfig {
                    grid_x: 1,
                    ..Default::default()
                },
                "grid_x",
            ),
            (
                HydroConfig {
                    grid_psidot_limit: 0.0,
                    ..Default::default()
                },
                "grid_psidot_limit",
            ),
            (
                HydroConfig {
                    behaviour_kp: [1.0, 0.0],
                    ..Default::default()
                },
                "behaviour_kp",
            ),
            (
                HydroConfig {
                    behaviour_noise: [-1.0, 0.0],
                    ..Default::default()
                },
                "behaviour_noise",
            ),
        ];
        for (cfg, field) in cases {
            let e = HydroDomain::new(cfg).err().expect(field);
            assert_eq!(e.field, field, "{e}");
        }
        assert!(HydroConfig::default().validate().is_ok());
    }

    #[test]
    fn model_class_is_the_standard_cart_pole() {
        use crate::domains::cart_pole::{CartPoleConfig, StandardCartPole};
        let d = HydroDomain::new(HydroConfig::default()).unwrap();
        let class = d.model_class();
        assert_eq!(class.name(), "standard-cart-pole-hydro");
        assert_eq!(class.params().len(), 3);
        assert!(class.params().iter().all(|p| p.log_scale));
        // u = +-1 with a 5 N force scale is the two-action cart-pole's +-5 N.
        let five = HydroDomain::new(HydroConfig {
            model_force_scale: 5.0,
            ..Default::default()
        })
        .unwrap();
        let reference = StandardCartPole::new(&CartPoleConfig::default());
        let s = [0.01, 0.1, -0.05, 0.4];
        let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
        for (ours, theirs) in [(20, 1), (0, 0)] {
            five.model_class()
                .predict(&[0.8, 0.3, 0.2], &s, ours, &mut a);
            reference.predict(&[0.8, 0.3, 0.2], &s, theirs, &mut b);
            assert_eq!(a, b);
        }
        // The middle action applies no force.
        class.predict(&[0.8, 0.3, 0.2], &s, 10, &mut a);
        reference.predict(&[0.8, 0.3, 0.2], &s, 0, &mut b);
        assert_ne!(a, b);
    }

    /// A rig's own command set flows into the task, the model class, the
    /// behaviour controllers and the MFMC distance; bad sets name the field.
    #[test]
    fn custom_action_set() {
        let cfg = HydroConfig {
            actions: vec![-0.5, 0.0, 0.2, 0.5],
            model_force_scale: 2.0,
            ..Default::default()
        };
        let d = HydroDomain::new(cfg).unwrap();
        assert_eq!(d.task().actions().values(), &[-0.5, 0.0, 0.2, 0.5]);
        assert_eq!(d.distance().action, ActionTerm::Weighted(1.0));
        let reference = HydroDomain::new(HydroConfig {
            model_force_scale: 2.0,
            ..Default::default()
        })
        .unwrap();
        let s = [0.01, 0.1, -0.05, 0.4];
        let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
        // Action 2 (u = 0.2) of the custom set is action 12 of the default.
        d.model_class().predict(&[0.8, 0.3, 0.2], &s, 2, &mut a);
        reference
            .model_class()
            .predict(&[0.8, 0.3, 0.2], &s, 12, &mut b);
        assert_eq!(a, b);
        let data = d.simulator().unwrap().collect(20, 5).unwrap();
        assert!(data.iter().all(|t| t.action < 4));
        assert!(data.iter().any(|t| t.action == 0) && data.iter().any(|t| t.action == 3));
        for bad in [
            vec![0.5],
            vec![0.0, 0.5, 0.5],
            vec![0.5, 0.0],
            vec![-1.5, 1.0],
            vec![0.0, f64::NAN],
            vec![0.0; 0],
            (0..22).map(|i| i as f64 / 22.0).collect(),
        ] {
            let e = HydroDomain::new(HydroConfig {
                actions: bad.clone(),
                ..Default::default()
            })
            .err()
            .unwrap_or_else(|| panic!("{bad:?} accepted"));
            assert!(e.to_string().contains("actions"), "{e}");
        }
    }

    #[test]
    fn domain_grid_and_distance() {
        let d = HydroDomain::new(HydroConfig::default()).unwrap();
        assert_eq!(d.name(), "hydro-cart-pole");
        let sim = d.simulator().unwrap();
        assert!(sim.true_dynamics.is_none());
        assert_eq!(sim.system.hidden_dim(), 6);
        let g = d.grid();
        g.validate(4).unwrap();
        let points: Vec<usize> = g.axes.iter().map(|a| a.points).collect();
        assert_eq!(points, [7, 11, 11, 11]);
        assert_eq!((g.axes[3].lo, g.axes[3].hi), (-3.0, 3.0));
        let dist = d.distance();
        dist.validate(4).unwrap();
        let w = [1.0 / 0.16, 15.0 / (2.0 * PI), 1.0 / 0.4, 1.0 / 6.0];
        for (got, want) in dist.weights.iter().zip(w) {
            assert!((got - want).abs() < 1e-12 * want, "{got} vs {want}");
        }
        assert_eq!(dist.action, ActionTerm::Weighted(0.5));
        assert_eq!(d.options().unvisited, Unvisited::Pessimistic);
        let mut s = [1.0; 4];
        sim.training_starts
            .sample(&mut SimRng::seed_from_u64(1), &mut s);
        assert_eq!(s, [0.0; 4]);
    }
}
