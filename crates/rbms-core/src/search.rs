//! Reward Based Model Search (the paper's Eq. 7 and Algorithm 2, as
//! reconstructed in the project's spec): choose model parameters `theta`
//! by the estimated return of the policy they induce,
//!
//! ```text
//! J(theta) = MFMC estimate of the return of plan(model(theta)),
//! ```
//!
//! instead of by prediction error. The pieces follow argmin's split:
//! [`RbmsObjective`] is the problem (plan + MFMC, memoised, evaluated in
//! parallel batches), a [`SearchStrategy`] proposes points, and
//! [`Rbms::run`] is the executor (starts, budget, trace, best point).
//!
//! The same machinery searches a directly parameterised policy class
//! (policy search, the paper's future work): over
//! [`SearchSpace::Policies`], `J(theta)` is the MFMC estimate of the
//! policy at `theta` itself, with no model and no planning.
//!
//! Strategies work in the unit cube: coordinate `u_j in [0, 1]` maps to
//! parameter `j` linearly or logarithmically in its box.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rand::Rng;
use rayon::prelude::*;

use crate::config::{check, ConfigError};
use crate::mfmc::{MfmcError, MfmcEstimate, MfmcEstimator};
use crate::monitor::{Interrupted, Monitor};
use crate::planner::{PlanError, ValueIteration};
use crate::rng::{rng_for, Stream};
use crate::task::{Bound, BoundPolicy, ModelClass, ParamSpec, PolicyClass, Task};

/// Why an objective evaluation has no value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EvaluationError {
    /// The model could not be planned with (it diverges on the grid).
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The plan's value function is not finite.
    #[error("the plan's value function is not finite")]
    NonFiniteValues,
    /// MFMC could not serve the policy (e.g. out of data under the fail rule).
    #[error(transparent)]
    Mfmc(#[from] MfmcError),
    /// The MFMC estimate is not finite.
    #[error("the MFMC estimate is not finite")]
    NonFiniteEstimate,
}

/// One evaluation of the objective: the point and its MFMC estimate, or why
/// there is none.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    /// The parameters evaluated.
    pub theta: Vec<f64>,
    /// The estimate of the planned policy's return, whose mean is `J(theta)`.
    pub outcome: Result<MfmcEstimate, EvaluationError>,
}

impl Evaluated {
    /// `J(theta)`, or `None` if the evaluation failed.
    pub fn value(&self) -> Option<f64> {
        self.outcome.as_ref().ok().map(|e| e.mean_return)
    }

    /// The value used for comparisons: failures rank below everything.
    pub fn score(&self) -> f64 {
        self.value().unwrap_or(f64::NEG_INFINITY)
    }
}

/// What a point `theta` of the search names: the parameters of a model
/// (planned into a policy) or of a policy (acting directly).
#[derive(Clone, Copy)]
pub enum SearchSpace<'a> {
    /// Model search (RBMS): plan with the class at `theta` on `task`.
    Models {
        /// The task planned for.
        task: &'a dyn Task,
        /// The model class searched over.
        class: &'a dyn ModelClass,
        /// The planner.
        planner: &'a ValueIteration,
    },
    /// Policy search (`rbms-ps`): the class at `theta` is the policy; no
    /// model, no planning.
    Policies(&'a dyn PolicyClass),
}

impl SearchSpace<'_> {
    /// The parameters searched over, with their boxes.
    pub fn params(&self) -> &[ParamSpec] {
        match self {
            SearchSpace::Models { class, .. } => class.params(),
            SearchSpace::Policies(class) => class.params(),
        }
    }
}

/// `J(theta)`: the MFMC estimate of the return of the policy `theta` names
/// (planned from the model at `theta`, or the policy class at `theta`).
/// Memoised by the exact bits of `theta`.
///
/// A point is *charged* the first time a search asks for it through
/// [`evaluate_batch`](Self::evaluate_batch): that is what a budget counts.
/// A point computed ahead ([`evaluate_ahead`](Self::evaluate_ahead)) is
/// kept uncharged until then, so computing ahead changes when a value is
/// computed, never what a search charges or returns.
pub struct RbmsObjective<'a> {
    space: SearchSpace<'a>,
    mfmc: &'a MfmcEstimator<'a>,
    memo: Mutex<HashMap<Vec<u64>, Memoised>>,
    /// Objective evaluations computed so far, charged or ahead.
    computed: AtomicUsize,
}

struct Memoised {
    evaluated: Evaluated,
    charged: bool,
}

impl<'a> RbmsObjective<'a> {
    /// The model-search objective for `class` on `task`: plans with
    /// `planner`, scores with `mfmc` (whose data and start states fix what
    /// `J` means).
    pub fn new(
        task: &'a dyn Task,
        class: &'a dyn ModelClass,
        planner: &'a ValueIteration,
        mfmc: &'a MfmcEstimator<'a>,
    ) -> Self {
        Self::over(
            SearchSpace::Models {
                task,
                class,
                planner,
            },
            mfmc,
        )
    }

    /// The objective over any search space.
    pub fn over(space: SearchSpace<'a>, mfmc: &'a MfmcEstimator<'a>) -> Self {
        Self {
            space,
            mfmc,
            memo: Mutex::new(HashMap::new()),
            computed: AtomicUsize::new(0),
        }
    }

    /// What the search's points name.
    pub fn space(&self) -> SearchSpace<'a> {
        self.space
    }

    fn key(theta: &[f64]) -> Vec<u64> {
        theta.iter().map(|v| v.to_bits()).collect()
    }

    /// Evaluate without the memo.
    pub fn evaluate_uncached(&self, theta: &[f64]) -> Evaluated {
        Evaluated {
            theta: theta.to_vec(),
            outcome: self.estimate(theta),
        }
    }

    fn estimate(&self, theta: &[f64]) -> Result<MfmcEstimate, EvaluationError> {
        let estimate = match self.space {
            SearchSpace::Models {
                task,
                class,
                planner,
            } => {
                let model = Bound { class, theta };
                let plan = planner.plan(task, &model)?;
                if !plan.values().iter().all(|v| v.is_finite()) {
                    return Err(EvaluationError::NonFiniteValues);
                }
                self.mfmc.estimate(&plan.policy(task, &model))?
            }
            SearchSpace::Policies(class) => self.mfmc.estimate(&BoundPolicy { class, theta })?,
        };
        if !estimate.mean_return.is_finite() {
            return Err(EvaluationError::NonFiniteEstimate);
        }
        Ok(estimate)
    }

    /// Whether `theta` has been charged already (asked for through
    /// [`evaluate_batch`](Self::evaluate_batch)).
    pub fn is_charged(&self, theta: &[f64]) -> bool {
        self.memo
            .lock()
            .expect("memo lock")
            .get(&Self::key(theta))
            .is_some_and(|m| m.charged)
    }

    /// Objective evaluations computed so far, charged or ahead.
    pub fn computed(&self) -> usize {
        self.computed.load(Ordering::Relaxed)
    }

    /// Evaluate a batch and charge it: points charged before are returned
    /// from the memo, new ones are taken from the points computed ahead or
    /// computed in parallel. The second value is how many were newly
    /// charged.
    pub fn evaluate_batch(&self, thetas: &[Vec<f64>]) -> (Vec<Evaluated>, usize) {
        self.evaluate(thetas, true)
    }

    /// Evaluate a batch without charging it: what is not memoised yet is
    /// computed in parallel and kept for a later
    /// [`evaluate_batch`](Self::evaluate_batch). The second value is how
    /// many points this call computed.
    pub fn evaluate_ahead(&self, thetas: &[Vec<f64>]) -> (Vec<Evaluated>, usize) {
        self.evaluate(thetas, false)
    }

    fn evaluate(&self, thetas: &[Vec<f64>], charge: bool) -> (Vec<Evaluated>, usize) {
        let keys: Vec<Vec<u64>> = thetas.iter().map(|t| Self::key(t)).collect();
        let (mut newly_charged, mut missing) = (Vec::new(), Vec::new());
        {
            let memo = self.memo.lock().expect("memo lock");
            for (t, k) in thetas.iter().zip(&keys) {
                match memo.get(k) {
                    Some(m) if m.charged || !charge => {}
                    Some(_) => {
                        if !newly_charged.contains(k) {
                            newly_charged.push(k.clone());
                        }
                    }
                    None => {
                        if !missing.iter().any(|(mk, _)| mk == k) {
                            missing.push((k.clone(), t.clone()));
                        }
                    }
                }
            }
        }
        let computed: Vec<Evaluated> = missing
            .par_iter()
            .map(|(_, t)| self.evaluate_uncached(t))
            .collect();
        let computed_here = computed.len();
        self.computed.fetch_add(computed_here, Ordering::Relaxed);
        let mut memo = self.memo.lock().expect("memo lock");
        let mut charged = 0;
        for e in computed {
            // Another thread may have computed the same point meanwhile:
            // the value is the same, and a charge it made stays.
            let m = memo.entry(Self::key(&e.theta)).or_insert(Memoised {
                evaluated: e,
                charged: false,
            });
            if charge && !m.charged {
                m.charged = true;
                charged += 1;
            }
        }
        for k in &newly_charged {
            let m = memo.get_mut(k).expect("memoised above");
            if !m.charged {
                m.charged = true;
                charged += 1;
            }
        }
        (
            keys.iter().map(|k| memo[k].evaluated.clone()).collect(),
            if charge { charged } else { computed_here },
        )
    }
}

/// The point a strategy proposes, in unit coordinates, and what it scored.
#[derive(Clone, Debug, PartialEq)]
pub struct Probe {
    /// The point, one coordinate in `[0, 1]` per parameter.
    pub unit: Vec<f64>,
    /// Its objective value (`-inf` if the evaluation failed).
    pub score: f64,
}

/// What a strategy may ask of the executor.
///
/// A strategy gets a score for every point of a batch, or `None`: the
/// budget ended (the executor may have evaluated part of the batch, which
/// still counts toward the best point) and the strategy should return. A
/// toy context with a budget of 30 points on `-|u - 0.7|`, climbed by the
/// built-in compass search:
///
/// ```
/// use rbms_core::search::{CompassSearch, Probe, SearchContext, SearchStrategy};
///
/// struct Budgeted { left: usize, best: (f64, f64) }
/// impl SearchContext for Budgeted {
///     fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
///         if units.len() > self.left {
///             return None;
///         }
///         self.left -= units.len();
///         let scores: Vec<f64> = units.iter().map(|u| -(u[0] - 0.7).abs()).collect();
///         for (u, &s) in units.iter().zip(&scores) {
///             assert!((0.0..=1.0).contains(&u[0]), "strategies stay in the unit cube");
///             if s > self.best.1 {
///                 self.best = (u[0], s);
///             }
///         }
///         Some(scores)
///     }
/// }
/// let mut ctx = Budgeted { left: 30, best: (0.5, -0.2) };
/// let start = Probe { unit: vec![0.5], score: -0.2 };
/// CompassSearch::default().climb(start, &mut ctx);
/// assert!((ctx.best.0 - 0.7).abs() < 0.02, "{:?}", ctx.best);
/// // With no budget the strategy gets `None` at once and leaves the start.
/// let mut empty = Budgeted { left: 0, best: (0.5, -0.2) };
/// CompassSearch::default().climb(Probe { unit: vec![0.5], score: -0.2 }, &mut empty);
/// assert_eq!(empty.best, (0.5, -0.2));
/// ```
pub trait SearchContext {
    /// Scores of unit-cube points (failures are `-inf`), or `None` once the
    /// start's evaluation budget is spent.
    fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>>;

    /// Whether this climb begins at a random restart rather than at the
    /// first start (ML), which the method trusts. A strategy may explore
    /// less from a restart. A context that does not say is a first start.
    fn climbs_a_restart(&self) -> bool {
        false
    }
}

/// A local search over the unit cube from one start.
///
/// A strategy only proposes points; the context scores them, counts the
/// budget and remembers the best point, so a strategy keeps no result. A
/// minimal pattern search on a toy objective peaked at `u = 0.3`:
///
/// ```
/// use rbms_core::search::{Probe, SearchContext, SearchStrategy};
///
/// /// Tries `u +- step` on every coordinate, moves on improvement,
/// /// otherwise halves the step; stops below `1e-3`.
/// struct Halving;
/// impl SearchStrategy for Halving {
///     fn name(&self) -> &str { "halving" }
///     fn climb(&self, start: Probe, ctx: &mut dyn SearchContext) {
///         let (mut u, mut best, mut step) = (start.unit, start.score, 0.25);
///         while step >= 1e-3 {
///             let mut probes = Vec::new();
///             for k in 0..u.len() {
///                 for d in [step, -step] {
///                     let mut p = u.clone();
///                     p[k] = (p[k] + d).clamp(0.0, 1.0);
///                     probes.push(p);
///                 }
///             }
///             let Some(scores) = ctx.evaluate(&probes) else { return };
///             let (i, &s) = scores.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap();
///             if s > best { (u, best) = (probes[i].clone(), s) } else { step /= 2.0 }
///         }
///     }
/// }
/// /// Scores `-(u - 0.3)^2` and records the best point it was asked for.
/// struct Peak { best: Vec<f64>, calls: usize }
/// impl SearchContext for Peak {
///     fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
///         self.calls += 1;
///         let f = |u: &Vec<f64>| -(u[0] - 0.3).powi(2);
///         for u in units { if f(u) > f(&self.best) { self.best = u.clone() } }
///         Some(units.iter().map(f).collect())
///     }
/// }
/// let mut ctx = Peak { best: vec![0.9], calls: 0 };
/// Halving.climb(Probe { unit: vec![0.9], score: -0.36 }, &mut ctx);
/// assert!((ctx.best[0] - 0.3).abs() < 2e-3, "{:?}", ctx.best);
/// assert!(ctx.calls < 100, "it converges on its own without a budget");
/// ```
pub trait SearchStrategy: Send + Sync {
    /// The name used on the command line and in traces.
    fn name(&self) -> &str;
    /// Climb from `start` (already evaluated: `start.score`) until the
    /// strategy converges or the context's budget runs out.
    fn climb(&self, start: Probe, ctx: &mut dyn SearchContext);
}

fn clamp_unit(u: &mut [f64]) {
    for x in u {
        *x = x.clamp(0.0, 1.0);
    }
}

/// The search strategies by name, each with its default settings: what
/// `--search` and an experiment's `rbms.search` choose from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SearchKind {
    /// [`GradientAscent`], the paper's.
    #[default]
    Gradient,
    /// [`CompassSearch`].
    Compass,
}

impl SearchKind {
    /// Every strategy, in the order of their documentation.
    pub const ALL: [SearchKind; 2] = [SearchKind::Gradient, SearchKind::Compass];

    /// The strategy with its default settings.
    pub fn strategy(self) -> Box<dyn SearchStrategy> {
        self.strategy_with_margin(0.0)
    }

    /// The strategy, stepping only on gains above `margin` (the paper's
    /// Sec. IV-B acceptance rule).
    pub fn strategy_with_margin(self, margin: f64) -> Box<dyn SearchStrategy> {
        match self {
            SearchKind::Gradient => Box::new(GradientAscent {
                margin,
                ..GradientAscent::default()
            }),
            SearchKind::Compass => Box::new(CompassSearch {
                margin,
                ..CompassSearch::default()
            }),
        }
    }

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            SearchKind::Gradient => "gradient",
            SearchKind::Compass => "compass",
        }
    }

    /// A one-line description.
    pub fn summary(self) -> &'static str {
        match self {
            SearchKind::Gradient => "finite-difference gradient ascent (the paper's)",
            SearchKind::Compass => "compass (pattern) search",
        }
    }
}

/// Finite-difference gradient ascent (the paper's Eq. 7): central
/// differences with perturbation `h` per coordinate, a step of length
/// `step` along the normalised gradient, accepted if it improves `J` by more
/// than `margin`; otherwise step and perturbation shrink. Because `J` is
/// piecewise constant, a zero gradient first widens `h` (up to `max_h`
/// from the first start, `restart_max_h` from a random restart) to find
/// the edge of the plateau.
#[derive(Clone, Debug, PartialEq)]
pub struct GradientAscent {
    /// Initial step length in the unit cube (halved on every rejection).
    pub step: f64,
    /// Initial finite-difference perturbation per coordinate.
    pub h: f64,
    /// Largest perturbation tried from the first start when the gradient
    /// is zero (plateau).
    pub max_h: f64,
    /// Largest perturbation tried from a random restart when the gradient
    /// is zero. By default `h`: a restart that lands on a plateau is given
    /// up after one ring of probes. Widening cost such a restart 16 of its
    /// 21 evaluations on mountain car, where most restarts land on the
    /// plateau of models whose car never reaches the goal, and in the
    /// measured fits a restart that began on a plateau never supplied the
    /// answer (README, Performance).
    pub restart_max_h: f64,
    /// The search stops once the step falls below this.
    pub tolerance: f64,
    /// A step must improve `J` by more than this to be accepted.
    pub margin: f64,
}

impl Default for GradientAscent {
    fn default() -> Self {
        let h = 0.02;
        Self {
            step: 0.1,
            h,
            max_h: 0.2,
            restart_max_h: h,
            tolerance: 0.005,
            margin: 0.0,
        }
    }
}

impl SearchStrategy for GradientAscent {
    fn name(&self) -> &str {
        SearchKind::Gradient.name()
    }

    fn climb(&self, start: Probe, ctx: &mut dyn SearchContext) {
        let n = start.unit.len();
        let (mut u, mut j) = (start.unit, start.score);
        let (mut step, mut h) = (self.step, self.h);
        let max_h = if ctx.climbs_a_restart() {
            self.restart_max_h
        } else {
            self.max_h
        };
        while step >= self.tolerance {
            let mut probes = Vec::with_capacity(2 * n);
            for k in 0..n {
                for sign in [1.0, -1.0] {
                    let mut p = u.clone();
                    p[k] += sign * h;
                    clamp_unit(&mut p);
                    probes.push(p);
                }
            }
            let Some(scores) = ctx.evaluate(&probes) else {
                return;
            };
            let g: Vec<f64> = (0..n)
                .map(|k| {
                    let (up, dn) = (&probes[2 * k], &probes[2 * k + 1]);
                    let width = up[k] - dn[k];
                    let (su, sd) = (scores[2 * k], scores[2 * k + 1]);
                    if width <= 0.0 || !su.is_finite() || !sd.is_finite() {
                        // A failed probe says "away from here": point away from it.
                        match (su.is_finite(), sd.is_finite()) {
                            (false, true) => -1.0,
                            (true, false) => 1.0,
                            _ => 0.0,
                        }
                    } else {
                        (su - sd) / width
                    }
                })
                .collect();
            let norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm == 0.0 {
                if h >= max_h {
                    return;
                }
                h = (h * 2.0).min(max_h);
                continue;
            }
            let mut next: Vec<f64> = u
                .iter()
                .zip(&g)
                .map(|(x, gk)| x + step * gk / norm)
                .collect();
            clamp_unit(&mut next);
            let Some(s) = ctx.evaluate(std::slice::from_ref(&next)) else {
                return;
            };
            // Strictly better only: on a plateau of equal scores an
            // accepted "move" could cycle between memoised points forever.
            if s[0].is_finite() && s[0] > j + self.margin {
                u = next;
                j = s[0];
            } else {
                step /= 2.0;
                h = (h / 2.0).max(self.tolerance / 2.0);
            }
        }
    }
}

/// Compass (pattern) search: evaluate `u +- step * e_k` for every
/// coordinate, move to the best if it beats the current point by more than
/// `margin`, otherwise halve the step; stop below `tolerance`.
#[derive(Clone, Debug, PartialEq)]
pub struct CompassSearch {
    /// Initial step along each coordinate of the unit cube.
    pub step: f64,
    /// The search stops once the step falls below this.
    pub tolerance: f64,
    /// A move must improve `J` by more than this to be taken.
    pub margin: f64,
}

impl Default for CompassSearch {
    fn default() -> Self {
        Self {
            step: 0.25,
            tolerance: 0.01,
            margin: 0.0,
        }
    }
}

impl SearchStrategy for CompassSearch {
    fn name(&self) -> &str {
        SearchKind::Compass.name()
    }

    fn climb(&self, start: Probe, ctx: &mut dyn SearchContext) {
        let n = start.unit.len();
        let (mut u, mut j) = (start.unit, start.score);
        let mut step = self.step;
        while step >= self.tolerance {
            let mut probes = Vec::with_capacity(2 * n);
            for k in 0..n {
                for sign in [1.0, -1.0] {
                    let mut p = u.clone();
                    p[k] += sign * step;
                    clamp_unit(&mut p);
                    if p != u {
                        probes.push(p);
                    }
                }
            }
            let Some(scores) = ctx.evaluate(&probes) else {
                return;
            };
            // First best wins ties: deterministic.
            let best = scores
                .iter()
                .enumerate()
                .fold(None, |b: Option<(usize, f64)>, (i, &s)| match b {
                    Some((_, bs)) if bs >= s => b,
                    _ => Some((i, s)),
                });
            match best {
                Some((i, s)) if s > j + self.margin => {
                    u = probes[i].clone();
                    j = s;
                }
                _ => step /= 2.0,
            }
        }
    }
}

/// Settings of one RBMS run.
#[derive(Clone, Debug, PartialEq)]
pub struct RbmsConfig {
    /// Random restarts in addition to the ML start.
    pub restarts: usize,
    /// Objective evaluations (fresh, not memo hits) for the whole search.
    pub budget: usize,
    /// Seed of the restart points.
    pub seed: u64,
}

impl Default for RbmsConfig {
    fn default() -> Self {
        Self {
            restarts: 4,
            budget: 200,
            seed: 0,
        }
    }
}

impl RbmsConfig {
    /// Check the settings; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.budget >= 1, "budget", "must be >= 1")
    }
}

/// One evaluated point of the search, in order.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceEntry {
    /// Which start (0 = the first given start, e.g. ML) it belongs to.
    pub start: usize,
    /// The parameters evaluated.
    pub theta: Vec<f64>,
    /// `J(theta)`, or `None` if the evaluation failed.
    pub value: Option<f64>,
}

/// The outcome of a search.
#[derive(Clone, Debug, PartialEq)]
pub struct RbmsResult {
    /// The best point seen; the earliest wins ties, so the first start
    /// (ML) is kept unless something strictly beats it.
    pub best: Evaluated,
    /// The objective at the first start (ML), for comparison.
    pub first_start: Evaluated,
    /// Every point evaluated (start points and memo hits included), in
    /// order.
    pub trace: Vec<TraceEntry>,
    /// Fresh objective evaluations used (at most the budget).
    pub evaluations: usize,
    /// Distinct points of the trace whose evaluation failed.
    pub failed_evaluations: usize,
}

/// How many points (memo hits included) a start may request per fresh
/// evaluation of its budget share.
const REQUESTS_PER_EVALUATION: usize = 20;

/// Why a search returned no result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SearchError {
    /// A setting is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The monitor asked the search to stop.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
}

/// The executor: runs a strategy from every start under a shared budget.
pub struct Rbms<'a> {
    /// `J(theta)`, shared by every start (so its memo is too).
    pub objective: &'a RbmsObjective<'a>,
    /// The local search run from each start.
    pub strategy: &'a dyn SearchStrategy,
    /// Restarts, budget and seed.
    pub config: RbmsConfig,
}

struct Context<'o, 'p> {
    objective: &'o RbmsObjective<'o>,
    start: usize,
    /// Fresh evaluations left for this start.
    remaining: usize,
    /// Points (fresh or memoised) this start may still request.
    requests_left: usize,
    monitor: &'p dyn Monitor,
    /// Where a charged climb records what it used; `None` while climbing
    /// ahead, which charges nothing and records nothing.
    ledger: Option<Ledger<'p>>,
}

/// The search's accounts, shared by its charged climbs in start order.
struct Ledger<'p> {
    used: &'p mut usize,
    trace: &'p mut Vec<TraceEntry>,
    best: &'p mut Option<Evaluated>,
    /// Set when the monitor asked to stop: the search then fails.
    stopped: &'p mut bool,
}

impl<'o, 'p> Context<'o, 'p> {
    fn new(
        objective: &'o RbmsObjective<'o>,
        start: usize,
        share: usize,
        monitor: &'p dyn Monitor,
        ledger: Option<Ledger<'p>>,
    ) -> Self {
        Self {
            objective,
            start,
            remaining: share,
            requests_left: REQUESTS_PER_EVALUATION * share,
            monitor,
            ledger,
        }
    }

    fn run(&mut self, thetas: Vec<Vec<f64>>) -> Vec<Evaluated> {
        let Some(ledger) = &mut self.ledger else {
            let (evals, computed) = self.objective.evaluate_ahead(&thetas);
            self.remaining = self.remaining.saturating_sub(computed);
            self.monitor.advance(self.objective.computed());
            return evals;
        };
        let (evals, fresh) = self.objective.evaluate_batch(&thetas);
        *ledger.used += fresh;
        self.remaining = self.remaining.saturating_sub(fresh);
        for e in &evals {
            ledger.trace.push(TraceEntry {
                start: self.start,
                theta: e.theta.clone(),
                value: e.value(),
            });
            // Strictly better only: the earliest best point is kept, so the
            // first start (ML) wins ties.
            if ledger.best.as_ref().is_none_or(|b| e.score() > b.score()) {
                *ledger.best = Some(e.clone());
            }
        }
        self.monitor.advance(self.objective.computed());
        evals
    }

    /// Evaluate the start point, then climb from it.
    fn climb(&mut self, strategy: &dyn SearchStrategy, theta: &[f64]) -> Evaluated {
        let at_start = self.run(vec![theta.to_vec()]).remove(0);
        let unit = self
            .objective
            .space()
            .params()
            .iter()
            .zip(theta)
            .map(|(p, &t)| p.to_unit(t).clamp(0.0, 1.0))
            .collect();
        strategy.climb(
            Probe {
                unit,
                score: at_start.score(),
            },
            self,
        );
        at_start
    }
}

impl SearchContext for Context<'_, '_> {
    fn climbs_a_restart(&self) -> bool {
        self.start > 0
    }

    fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
        if units.is_empty() {
            return Some(Vec::new());
        }
        // Memo hits cost no budget, so a strategy revisiting points could
        // run forever; requests are capped too.
        if self.remaining == 0 || self.requests_left < units.len() {
            return None;
        }
        if self.monitor.should_stop() {
            if let Some(ledger) = &mut self.ledger {
                *ledger.stopped = true;
            }
            return None;
        }
        self.requests_left -= units.len();
        let space = self.objective.space();
        let specs = space.params();
        let thetas: Vec<Vec<f64>> = units
            .iter()
            .map(|u| specs.iter().zip(u).map(|(p, &x)| p.from_unit(x)).collect())
            .collect();
        if self.ledger.is_none() {
            let evals = self.run(thetas);
            return Some(evals.iter().map(Evaluated::score).collect());
        }
        // Cut the batch where its fresh points would exceed the budget left.
        let mut take = 0;
        let mut fresh: Vec<&Vec<f64>> = Vec::new();
        for t in &thetas {
            let new = !self.objective.is_charged(t) && !fresh.contains(&t);
            if new && fresh.len() == self.remaining {
                break;
            }
            if new {
                fresh.push(t);
            }
            take += 1;
        }
        let complete = take == thetas.len();
        let evals = self.run(thetas.into_iter().take(take).collect());
        complete.then(|| evals.iter().map(Evaluated::score).collect())
    }
}

impl Rbms<'_> {
    /// The start points: `first` (normally `theta_ML`), then
    /// `config.restarts` uniform points of the unit cube from the seed.
    pub fn starts(&self, first: &[f64]) -> Vec<Vec<f64>> {
        let space = self.objective.space();
        let specs = space.params();
        let mut rng = rng_for(self.config.seed, Stream::Search, 0);
        let mut starts = vec![first.to_vec()];
        for _ in 0..self.config.restarts {
            starts.push(
                specs
                    .iter()
                    .map(|p| p.from_unit(rng.random::<f64>()))
                    .collect(),
            );
        }
        starts
    }

    /// Run the search from `first` and the random restarts; `monitor`
    /// hears the number of objective evaluations computed after every
    /// batch and is asked before each whether to stop.
    ///
    /// The climbs are charged one after another, in start order, each to
    /// an even share of the budget left; but every start is first climbed
    /// ahead, all at once, so that both cores compute the points the
    /// charged climbs will ask for. The objective is a pure function of
    /// `theta`, so the result, trace and evaluation count are those of the
    /// climbs charged alone, for any thread count; climbing ahead only
    /// moves when values are computed (and computes a few that the budget
    /// then cuts).
    pub fn run(&self, first: &[f64], monitor: &dyn Monitor) -> Result<RbmsResult, SearchError> {
        self.config.validate()?;
        let starts = self.starts(first);
        // Ahead, each start gets the share the first start is charged.
        let ahead_share = self.config.budget.div_ceil(starts.len());
        starts.par_iter().enumerate().for_each(|(i, theta)| {
            // A stop request also cancels the climbs not yet begun.
            if !monitor.should_stop() {
                Context::new(self.objective, i, ahead_share, monitor, None)
                    .climb(self.strategy, theta);
            }
        });
        let mut used = 0usize;
        let mut trace = Vec::new();
        let mut best = None;
        let mut first_start = None;
        let mut stopped = false;
        for (i, theta) in starts.iter().enumerate() {
            let left = self.config.budget.saturating_sub(used);
            // A stop request ends the whole search, not just this climb.
            stopped = stopped || monitor.should_stop();
            if left == 0 || stopped {
                break;
            }
            // An even share of what is left, so later restarts always run.
            let share = left.div_ceil(self.config.restarts + 1 - i);
            let ledger = Ledger {
                used: &mut used,
                trace: &mut trace,
                best: &mut best,
                stopped: &mut stopped,
            };
            let at_start = Context::new(self.objective, i, share, monitor, Some(ledger))
                .climb(self.strategy, theta);
            if i == 0 {
                first_start = Some(at_start);
            }
        }
        if stopped {
            return Err(SearchError::Interrupted(Interrupted));
        }
        let failed_evaluations = {
            let mut seen = std::collections::HashSet::new();
            trace
                .iter()
                .filter(|t| t.value.is_none() && seen.insert(RbmsObjective::key(&t.theta)))
                .count()
        };
        Ok(RbmsResult {
            best: best.expect("the budget is >= 1, so the first start is evaluated"),
            first_start: first_start.expect("the first start is always evaluated"),
            trace,
            evaluations: used,
            failed_evaluations,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A piecewise-constant objective with a memo and a budget, like the
    /// executor's context, counting every request.
    struct Plateau {
        memo: Vec<(Vec<f64>, f64)>,
        budget: usize,
        requests: usize,
    }

    impl SearchContext for Plateau {
        fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
            self.requests += 1;
            assert!(self.requests < 10_000, "the strategy does not terminate");
            let mut out = Vec::new();
            for u in units {
                if let Some((_, v)) = self.memo.iter().find(|(p, _)| p == u) {
                    out.push(*v);
                    continue;
                }
                if self.budget == 0 {
                    return None;
                }
                self.budget -= 1;
                let v = if u[0] > 0.51 && u[0] < 0.59 { 1.0 } else { 0.0 };
                self.memo.push((u.clone(), v));
                out.push(v);
            }
            Some(out)
        }
    }

    #[test]
    fn strategies_terminate_on_plateaus() {
        let strategies: [&dyn SearchStrategy; 2] =
            [&GradientAscent::default(), &CompassSearch::default()];
        for s in strategies {
            let mut ctx = Plateau {
                memo: Vec::new(),
                budget: 40,
                requests: 0,
            };
            s.climb(
                Probe {
                    unit: vec![0.5, 0.5],
                    score: 0.0,
                },
                &mut ctx,
            );
            assert!(
                ctx.requests < 200,
                "{}: {} requests",
                s.name(),
                ctx.requests
            );
        }
    }

    /// A plateau at 0 with a step up to 1 at `u[0] > 0.55`: its edge is
    /// 0.05 from the start at 0.5, beyond the first ring of probes
    /// (`h = 0.02`) but within the widest (`max_h = 0.2`).
    struct Ledge {
        restart: bool,
        evaluations: usize,
        best: f64,
    }

    impl SearchContext for Ledge {
        fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
            self.evaluations += units.len();
            let scores: Vec<f64> = units
                .iter()
                .map(|u| if u[0] > 0.55 { 1.0 } else { 0.0 })
                .collect();
            self.best = scores.iter().copied().fold(self.best, f64::max);
            Some(scores)
        }

        fn climbs_a_restart(&self) -> bool {
            self.restart
        }
    }

    #[test]
    fn only_the_first_start_widens_its_probes_to_leave_a_plateau() {
        let climb = |restart| {
            let mut ctx = Ledge {
                restart,
                evaluations: 0,
                best: 0.0,
            };
            GradientAscent::default().climb(
                Probe {
                    unit: vec![0.5, 0.5],
                    score: 0.0,
                },
                &mut ctx,
            );
            ctx
        };
        let first = climb(false);
        assert_eq!(first.best, 1.0, "the first start finds the plateau's edge");
        let restart = climb(true);
        assert_eq!(restart.best, 0.0);
        assert_eq!(
            restart.evaluations, 4,
            "a restart on a plateau stops after one ring of 2n probes"
        );
    }

    /// A smooth concave objective with a memo-free, budgeted context that
    /// remembers the best point it served.
    struct Bowl {
        calls: usize,
        best: (Vec<f64>, f64),
    }

    impl SearchContext for Bowl {
        fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
            self.calls += units.len();
            if self.calls > 400 {
                return None;
            }
            let scores: Vec<f64> = units
                .iter()
                .map(|u| -(u[0] - 0.8).powi(2) - (u[1] - 0.3).powi(2))
                .collect();
            for (u, &s) in units.iter().zip(&scores) {
                if s > self.best.1 {
                    self.best = (u.clone(), s);
                }
            }
            Some(scores)
        }
    }

    #[test]
    fn gradient_ascent_climbs_to_the_optimum() {
        let mut bowl = Bowl {
            calls: 0,
            best: (vec![], f64::NEG_INFINITY),
        };
        let start = vec![0.2, 0.9];
        let score = -(0.6f64.powi(2)) - 0.6f64.powi(2);
        GradientAscent::default().climb(Probe { unit: start, score }, &mut bowl);
        let (u, _) = &bowl.best;
        assert!(
            (u[0] - 0.8).abs() < 0.03 && (u[1] - 0.3).abs() < 0.03,
            "ended at {u:?} after {} evaluations",
            bowl.calls
        );
    }

    #[test]
    fn compass_climbs_a_slope() {
        struct Slope(usize);
        impl SearchContext for Slope {
            fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
                self.0 += units.len();
                (self.0 < 500).then(|| {
                    units
                        .iter()
                        .map(|u| -(u[0] - 0.8).abs() - (u[1] - 0.3).abs())
                        .collect()
                })
            }
        }
        // Record the best point seen through a wrapper.
        struct Best<'a>(&'a mut Slope, Vec<f64>, f64);
        impl SearchContext for Best<'_> {
            fn evaluate(&mut self, units: &[Vec<f64>]) -> Option<Vec<f64>> {
                let r = self.0.evaluate(units)?;
                for (u, &v) in units.iter().zip(&r) {
                    if v > self.2 {
                        self.1 = u.clone();
                        self.2 = v;
                    }
                }
                Some(r)
            }
        }
        let mut slope = Slope(0);
        let mut best = Best(&mut slope, vec![], f64::NEG_INFINITY);
        CompassSearch::default().climb(
            Probe {
                unit: vec![0.5, 0.5],
                score: -0.5,
            },
            &mut best,
        );
        assert!(
            (best.1[0] - 0.8).abs() < 0.02 && (best.1[1] - 0.3).abs() < 0.02,
            "{:?}",
            best.1
        );
    }
}
