//! Maximum-likelihood fitting of a deterministic model class (the paper's
//! Eq. 6 under Gaussian noise): least squares of predicted against observed
//! next states over every transition of a dataset.
//!
//! Each state dimension's residual is divided by the standard deviation of
//! that dimension's observed change `s'_d - s_d`, so dimensions with very
//! different scales (position and velocity) weigh alike. The problem is
//! solved by Levenberg-Marquardt on the normal equations (our own, see
//! `Residuals::solve`) in an unbounded coordinate `u` with
//! `theta = from_unit((1 + sin u) / 2)`, which keeps every iterate in the
//! parameter box (linear or log scale), from several starts: the box centre
//! and seeded random points. Every sum runs in a fixed block order, so a
//! fit is the same on any number of threads.
//!
//! Fitted in a state space with periodic dimensions ([`MlFit::fit_in`]), a
//! periodic dimension's change and residual are the signed shorter way round
//! its circle ([`StateSpace::signed_difference`]), so a prediction of
//! `pi - 0.01` for a logged `-pi + 0.01` misses by 0.02, not by almost a
//! turn; and the class is asked about logged states wrapped into the box.

use rand::Rng;
use rayon::prelude::*;

use crate::config::{check, ConfigError};
use crate::dataset::Dataset;
use crate::monitor::{Interrupted, Monitor};
use crate::rng::{rng_for, Stream};
use crate::task::{ModelClass, ParamSpec, StateSpace};

/// Why an ML fit has no result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The dataset has no transitions.
    #[error("cannot fit on an empty dataset")]
    Empty,
    /// Every start (or the refinement of the best) predicts a non-finite
    /// state somewhere in the data.
    #[error("no start of the fit reached a finite residual (the model diverges on this data)")]
    Diverged,
    /// The [`MlFit`] settings are invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The caller's [`Monitor`] asked the fit to stop.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
}

/// Settings of the ML fit.
#[derive(Clone, Debug, PartialEq)]
pub struct MlFit {
    /// Number of starts (the box centre first, then random points).
    pub starts: usize,
    /// Seed for the random starts.
    pub seed: u64,
    /// Residual evaluations allowed per start.
    pub max_evaluations: usize,
    /// Starts are screened on an evenly spaced subset of at most this many
    /// transitions; only the best is then refined on all the data. Keeps
    /// multi-start fits on millions of transitions fast.
    pub screening_transitions: usize,
    /// Levenberg-Marquardt stops when the fall of the sum of squares its
    /// next step predicts is at most this fraction of the sum. Near the
    /// optimum of a misspecified class the residuals stay large and the
    /// iterates converge linearly; below about 1e-13 a sum of a million
    /// squares cannot tell a better point from rounding, so tighter
    /// settings spend passes on noise. The default leaves the fitted
    /// parameters within a few 1e-8 (relative) of their limit, where the
    /// data pin them to about 1e-3.
    pub reduction_tolerance: f64,
}

impl Default for MlFit {
    fn default() -> Self {
        Self {
            starts: 6,
            seed: 0,
            max_evaluations: 400,
            screening_transitions: 50_000,
            reduction_tolerance: 1e-13,
        }
    }
}

/// One start of the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct FitStart {
    /// Where the start began (the box centre for the first start).
    pub initial: Vec<f64>,
    /// Where Levenberg-Marquardt ended: the lowest-residual point it
    /// visited (the start itself if its residual is not finite).
    pub theta: Vec<f64>,
    /// Mean squared scaled residual at `theta` (infinite if it diverged).
    pub mse: f64,
    /// Residual evaluations (the passes of the finite-difference
    /// Jacobians are not counted).
    pub evaluations: usize,
    /// The parameters (indices) whose Jacobian column in the solver's
    /// coordinate is exactly zero at `theta`: the fit could not move them
    /// there (no prediction changed, or `theta` is at the box's edge,
    /// where the coordinate's map is flat).
    pub undetermined: Vec<usize>,
}

/// The best start's parameters and the residual they leave.
#[derive(Clone, Debug, PartialEq)]
pub struct FitResult {
    /// The fitted parameters, `theta_ML`, inside the box.
    pub theta: Vec<f64>,
    /// Mean squared scaled residual per state dimension and transition.
    pub mse: f64,
    /// The per-dimension scales the residuals were divided by.
    pub scales: Vec<f64>,
    /// The parameters the data do not determine at `theta`: moving one
    /// there (by a millionth of its box, inward) changes none of the
    /// data's predictions. Those of [`FitStart::undetermined`] that are
    /// not merely at the box's edge.
    pub undetermined: Vec<usize>,
    /// Transitions the refined fit used (all of the dataset).
    pub transitions: usize,
    /// Every start as run on the screening subset (all the data when it is
    /// small); the best was then refined on all the data.
    pub starts: Vec<FitStart>,
}

impl MlFit {
    /// Check the settings; the error names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(self.starts >= 1, "starts", "must be >= 1")?;
        check(self.max_evaluations >= 2, "max_evaluations", "must be >= 2")?;
        check(
            self.screening_transitions >= 1,
            "screening_transitions",
            "must be >= 1",
        )?;
        check(
            self.reduction_tolerance.is_finite() && self.reduction_tolerance >= 0.0,
            "reduction_tolerance",
            "must be finite and >= 0",
        )
    }

    /// Fit `class` to `data`: screen every start (in parallel), refine the
    /// best on all the data. Deterministic for a given seed and dataset.
    /// Every state dimension is on a line; see [`MlFit::fit_in`].
    /// `monitor` is asked before each Levenberg-Marquardt step whether to
    /// stop ([`FitError::Interrupted`]).
    pub fn fit(
        &self,
        class: &dyn ModelClass,
        data: &Dataset,
        monitor: &dyn Monitor,
    ) -> Result<FitResult, FitError> {
        self.fit_wrapping(class, data, None, monitor)
    }

    /// [`MlFit::fit`] in the state space `space` (the task's): residuals
    /// and changes along its periodic dimensions go the shorter way round,
    /// and the class predicts from logged states wrapped into the box.
    /// Without periodic dimensions it is [`MlFit::fit`], bit for bit.
    pub fn fit_in(
        &self,
        space: &StateSpace,
        class: &dyn ModelClass,
        data: &Dataset,
        monitor: &dyn Monitor,
    ) -> Result<FitResult, FitError> {
        self.fit_wrapping(
            class,
            data,
            Some(space).filter(|s| s.any_periodic()),
            monitor,
        )
    }

    /// The fit, with `periodic` the state space when it has a periodic
    /// dimension (`None` keeps the plain loops).
    fn fit_wrapping(
        &self,
        class: &dyn ModelClass,
        data: &Dataset,
        periodic: Option<&StateSpace>,
        monitor: &dyn Monitor,
    ) -> Result<FitResult, FitError> {
        self.validate()?;
        if data.is_empty() {
            return Err(FitError::Empty);
        }
        let specs = class.params();
        let scales = delta_scales(data, periodic);
        let mut rng = rng_for(self.seed, Stream::Fit, 0);
        let initials: Vec<Vec<f64>> = (0..self.starts)
            .map(|i| {
                specs
                    .iter()
                    .map(|p| p.from_unit(if i == 0 { 0.5 } else { rng.random::<f64>() }))
                    .collect()
            })
            .collect();
        let problem = Residuals {
            class,
            data,
            scales: &scales,
            periodic,
        };
        let subset;
        let screened_on_subset = data.len() > self.screening_transitions;
        let screening = if screened_on_subset {
            let stride = data.len().div_ceil(self.screening_transitions);
            let mut i = 0usize;
            subset = data.filter(|_| {
                i += 1;
                (i - 1).is_multiple_of(stride)
            });
            Residuals {
                data: &subset,
                ..problem
            }
        } else {
            problem
        };
        let starts: Vec<FitStart> = initials
            .into_par_iter()
            .map(|initial| screening.solve(initial, self, monitor))
            .collect::<Result<_, _>>()?;
        let best = starts
            .iter()
            .enumerate()
            .filter(|(_, s)| s.mse.is_finite())
            .min_by(|a, b| a.1.mse.total_cmp(&b.1.mse).then(a.0.cmp(&b.0)))
            .map(|(i, _)| i)
            .ok_or(FitError::Diverged)?;
        // A start screened on all the data has already converged there.
        let refined = if screened_on_subset {
            problem.solve(starts[best].theta.clone(), self, monitor)?
        } else {
            starts[best].clone()
        };
        if !refined.mse.is_finite() {
            return Err(FitError::Diverged);
        }
        Ok(FitResult {
            undetermined: problem.without_effect(&refined.theta, &refined.undetermined),
            theta: refined.theta,
            mse: refined.mse,
            scales,
            transitions: data.len(),
            starts,
        })
    }
}

/// Standard deviation of `s'_d - s_d` per dimension (1 where it is 0);
/// the shorter way round on a dimension `periodic` declares so.
fn delta_scales(data: &Dataset, periodic: Option<&StateSpace>) -> Vec<f64> {
    let (n, d) = (data.len() as f64, data.dim());
    let mut sum = vec![0.0; d];
    let mut sq = vec![0.0; d];
    for i in 0..data.len() {
        for k in 0..d {
            let (to, from) = (data.next_state(i)[k], data.state(i)[k]);
            let delta = match periodic {
                Some(space) => space.signed_difference(k, to, from),
                None => to - from,
            };
            sum[k] += delta;
            sq[k] += delta * delta;
        }
    }
    (0..d)
        .map(|k| {
            let mean = sum[k] / n;
            let sd = (sq[k] / n - mean * mean).max(0.0).sqrt();
            if sd > 0.0 && sd.is_finite() {
                sd
            } else {
                1.0
            }
        })
        .collect()
}

/// `u -> theta`: the sine transform into the box.
fn theta_of(specs: &[ParamSpec], u: &[f64]) -> Vec<f64> {
    specs
        .iter()
        .zip(u)
        .map(|(p, &u)| p.from_unit(0.5 * (1.0 + u.sin())))
        .collect()
}

/// `theta -> u` (the principal branch).
fn u_of(specs: &[ParamSpec], theta: &[f64]) -> Vec<f64> {
    specs
        .iter()
        .zip(theta)
        .map(|(p, &t)| (2.0 * p.to_unit(t).clamp(0.0, 1.0) - 1.0).asin())
        .collect()
}

#[derive(Clone, Copy)]
struct Residuals<'a> {
    class: &'a dyn ModelClass,
    data: &'a Dataset,
    scales: &'a [f64],
    /// The state space, when it has a periodic dimension.
    periodic: Option<&'a StateSpace>,
}

/// Central-difference step in the unbounded coordinate `u`.
const JACOBIAN_STEP: f64 = 1e-6;
/// Transitions per partial sum of the normal equations: the default
/// prediction block, so a native class's blocks hold whole runs.
const SUM_ROWS: usize = crate::task::DEFAULT_BATCH_ROWS;
/// Marquardt's damping at the first step, relative to `J^T J`'s diagonal.
const INITIAL_DAMPING: f64 = 1e-3;

impl Residuals<'_> {
    /// Transitions per prediction call: the unit of parallel work.
    fn block(&self) -> usize {
        self.class.batch_rows().min(self.data.len()).max(1)
    }

    /// The per-dimension scales repeated over one block, so that scaling is
    /// one flat (vectorised) loop.
    fn block_scales(&self) -> Vec<f64> {
        let d = self.data.dim();
        self.scales
            .iter()
            .copied()
            .cycle()
            .take(d * self.block())
            .collect()
    }

    /// Scaled residuals at `theta` of block `b` into `out` (its length
    /// says how many rows); false if any is not finite.
    fn block_at(&self, theta: &[f64], b: usize, scales: &[f64], out: &mut [f64]) -> bool {
        let d = self.data.dim();
        let rows = b * self.block()..b * self.block() + out.len() / d;
        let actions: Vec<usize> = rows.clone().map(|i| self.data.action(i)).collect();
        let range = rows.start * d..rows.end * d;
        let states = &self.data.states()[range.clone()];
        let observed = &self.data.next_states()[range];
        match self.periodic {
            None => {
                self.class.predict_batch(theta, states, &actions, out);
                for ((r, o), s) in out.iter_mut().zip(observed).zip(scales) {
                    *r = (*r - o) / s;
                }
            }
            Some(space) => {
                let mut wrapped = states.to_vec();
                space.wrap_rows(&mut wrapped);
                self.class.predict_batch(theta, &wrapped, &actions, out);
                for (j, ((r, o), s)) in out.iter_mut().zip(observed).zip(scales).enumerate() {
                    *r = space.signed_difference(j % d, *r, *o) / s;
                }
            }
        }
        out.iter().all(|v| v.is_finite())
    }

    /// Scaled residuals at `theta`, in transition-major order; `None` if any
    /// prediction is not finite.
    fn at(&self, theta: &[f64]) -> Option<Vec<f64>> {
        let d = self.data.dim();
        let mut r = vec![0.0; self.data.len() * d];
        let scales = self.block_scales();
        let ok = r
            .par_chunks_mut(d * self.block())
            .enumerate()
            .all(|(b, chunk)| self.block_at(theta, b, &scales, chunk));
        ok.then_some(r)
    }

    /// Of the `candidates` (parameters whose Jacobian column in `u` is
    /// zero at `theta`), those that still change no prediction when moved
    /// by [`JACOBIAN_STEP`] of their box's unit coordinate, inward: at the
    /// box's edge the sine map's derivative vanishes, so a zero column
    /// there says nothing of the data. A move that makes a prediction
    /// non-finite is an effect.
    fn without_effect(&self, theta: &[f64], candidates: &[usize]) -> Vec<usize> {
        if candidates.is_empty() {
            return Vec::new();
        }
        let Some(center) = self.at(theta) else {
            return Vec::new();
        };
        let specs = self.class.params();
        candidates
            .iter()
            .copied()
            .filter(|&j| {
                let unit = specs[j].to_unit(theta[j]);
                let moved = if unit + JACOBIAN_STEP <= 1.0 {
                    unit + JACOBIAN_STEP
                } else {
                    unit - JACOBIAN_STEP
                };
                let mut probe = theta.to_vec();
                probe[j] = specs[j].from_unit(moved);
                self.at(&probe).is_some_and(|r| r == center)
            })
            .collect()
    }

    /// `J^T J` (row-major, n x n) and `J^T r` at `u`, where `r` are the
    /// residuals there and `J` their derivatives in `u` by central
    /// differences (model classes are black boxes, and clip); one-sided in
    /// a block where one probe is not finite. Accumulated block by block
    /// without storing `J`, in sums over runs of [`SUM_ROWS`] transitions
    /// added in order: the same bits on any thread count, and for any
    /// prediction block that is a multiple of the run or holds all the
    /// data. `None` if both
    /// probes of a parameter fail in some block.
    fn normal_equations(&self, u: &[f64], r: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
        let specs = self.class.params();
        let (n, d) = (specs.len(), self.data.dim());
        let probes: Vec<[Vec<f64>; 2]> = (0..n)
            .map(|j| {
                [1.0, -1.0].map(|side| {
                    let mut p = u.to_vec();
                    p[j] += side * JACOBIAN_STEP;
                    theta_of(specs, &p)
                })
            })
            .collect();
        let scales = self.block_scales();
        let partial = r
            .par_chunks(d * self.block())
            .enumerate()
            .map(|(b, center)| {
                let mut cols = vec![vec![0.0; center.len()]; n];
                let mut down = vec![0.0; center.len()];
                for (col, [up_theta, down_theta]) in cols.iter_mut().zip(&probes) {
                    let up = self.block_at(up_theta, b, &scales, col);
                    let dn = self.block_at(down_theta, b, &scales, &mut down);
                    match (up, dn) {
                        (true, true) => col
                            .iter_mut()
                            .zip(&down)
                            .for_each(|(a, b)| *a = (*a - b) / (2.0 * JACOBIAN_STEP)),
                        (true, false) => col
                            .iter_mut()
                            .zip(center)
                            .for_each(|(a, c)| *a = (*a - c) / JACOBIAN_STEP),
                        (false, true) => col
                            .iter_mut()
                            .zip(center.iter().zip(&down))
                            .for_each(|(a, (c, b))| *a = (c - b) / JACOBIAN_STEP),
                        (false, false) => return None,
                    }
                }
                let sums = (0..center.len())
                    .step_by(d * SUM_ROWS)
                    .map(|start| {
                        let part = start..(start + d * SUM_ROWS).min(center.len());
                        let mut jtj = vec![0.0; n * n];
                        let mut jtr = vec![0.0; n];
                        for j in 0..n {
                            let col = &cols[j][part.clone()];
                            jtr[j] = dot(col, &center[part.clone()]);
                            for k in 0..=j {
                                jtj[j * n + k] = dot(col, &cols[k][part.clone()]);
                            }
                        }
                        (jtj, jtr)
                    })
                    .collect::<Vec<_>>();
                Some(sums)
            })
            .collect::<Vec<_>>();
        let mut jtj = vec![0.0; n * n];
        let mut jtr = vec![0.0; n];
        for block in partial {
            for (a, g) in block? {
                jtj.iter_mut().zip(a).for_each(|(s, v)| *s += v);
                jtr.iter_mut().zip(g).for_each(|(s, v)| *s += v);
            }
        }
        for j in 0..n {
            for k in 0..j {
                jtj[k * n + j] = jtj[j * n + k];
            }
        }
        Some((jtj, jtr))
    }

    /// Levenberg-Marquardt in `u` from `initial` (Marquardt's scaled
    /// damping, Nielsen's damping update), on the normal equations: with a
    /// handful of parameters and millions of residuals, forming `J^T J` in
    /// parallel costs a fraction of a residual pass, where a QR of `J` is
    /// a serial pass over an m x n matrix per step. Stops when a step's
    /// predicted fall is at most `reduction_tolerance` of the sum of
    /// squares, or after `max_evaluations` residual passes (Jacobians not
    /// counted). Only steps that lower the residual are taken, so a
    /// non-finite trial point just shrinks the step and the result is the
    /// best point seen. `monitor` is asked before each step (a Jacobian
    /// and at least one trial pass) whether to stop.
    fn solve(
        &self,
        initial: Vec<f64>,
        settings: &MlFit,
        monitor: &dyn Monitor,
    ) -> Result<FitStart, Interrupted> {
        let specs = self.class.params();
        let n = specs.len();
        let mut u = u_of(specs, &initial);
        let mut evaluations = 1;
        let mut current = self
            .at(&theta_of(specs, &u))
            .map(|r| (sum_of_squares(&r), r));
        let mut damping = INITIAL_DAMPING;
        let mut growth = 2.0;
        // Marquardt's scale: the largest diagonal of `J^T J` seen so far.
        let mut scale = vec![0.0f64; n];
        // The parameters with no effect at the current point: the loop
        // below ends at a point whose `J^T J` it has just formed.
        let mut undetermined = Vec::new();
        'steps: while let Some((cost, r)) = &current {
            if monitor.should_stop() {
                return Err(Interrupted);
            }
            let Some((jtj, jtr)) = self.normal_equations(&u, r) else {
                undetermined.clear();
                break;
            };
            undetermined = (0..n).filter(|&j| jtj[j * n + j] == 0.0).collect();
            for (j, s) in scale.iter_mut().enumerate() {
                *s = s.max(jtj[j * n + j]);
            }
            let cost = *cost;
            loop {
                if evaluations >= settings.max_evaluations || !damping.is_finite() {
                    break 'steps;
                }
                // damping D, with D = 1 where a parameter has no effect.
                let damped_scale: Vec<f64> = scale
                    .iter()
                    .map(|&s| damping * if s > 0.0 { s } else { 1.0 })
                    .collect();
                let mut damped = jtj.clone();
                for (j, d) in damped_scale.iter().enumerate() {
                    damped[j * n + j] += d;
                }
                // The step h solves (J^T J + damping D) h = -J^T r.
                let Some(step) = cholesky_solve(damped, &jtr) else {
                    damping *= growth;
                    growth *= 2.0;
                    continue;
                };
                // Predicted fall of |r|^2 under the linear model:
                // h^T (damping D h + J^T r), with h the step taken (-step).
                let predicted: f64 = (0..n)
                    .map(|j| step[j] * (damped_scale[j] * step[j] + jtr[j]))
                    .sum();
                if predicted.is_nan() || predicted <= settings.reduction_tolerance * cost {
                    break 'steps;
                }
                let trial: Vec<f64> = u.iter().zip(&step).map(|(u, h)| u - h).collect();
                evaluations += 1;
                let trial_residuals = self.at(&theta_of(specs, &trial));
                let trial_cost = trial_residuals
                    .as_deref()
                    .map_or(f64::INFINITY, sum_of_squares);
                let gain = (cost - trial_cost) / predicted;
                if trial_cost < cost && gain > 0.0 {
                    u = trial;
                    damping *= (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0);
                    growth = 2.0;
                    current = trial_residuals.map(|r| (trial_cost, r));
                    continue 'steps;
                }
                damping *= growth;
                growth *= 2.0;
            }
        }
        let theta = theta_of(specs, &u);
        let mse = current.map_or(f64::INFINITY, |(cost, r)| cost / r.len() as f64);
        Ok(FitStart {
            initial,
            theta,
            mse,
            evaluations,
            undetermined,
        })
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

fn sum_of_squares(r: &[f64]) -> f64 {
    dot(r, r)
}

/// Solve `a x = b` for a symmetric positive definite `a` (row-major,
/// overwritten by its Cholesky factor); `None` if `a` is not positive
/// definite (to working precision) or the solution is not finite.
fn cholesky_solve(mut a: Vec<f64>, b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    for j in 0..n {
        let pivot = a[j * n + j] - dot(&a[j * n..j * n + j], &a[j * n..j * n + j]);
        if !(pivot.is_finite() && pivot > 0.0) {
            return None;
        }
        let pivot = pivot.sqrt();
        a[j * n + j] = pivot;
        for i in j + 1..n {
            let v = (a[i * n + j] - dot(&a[i * n..i * n + j], &a[j * n..j * n + j])) / pivot;
            a[i * n + j] = v;
        }
    }
    // L y = b, then L^T x = y.
    let mut x = b.to_vec();
    for i in 0..n {
        x[i] = (x[i] - dot(&a[i * n..i * n + i], &x[..i])) / a[i * n + i];
    }
    for i in (0..n).rev() {
        let tail: f64 = (i + 1..n).map(|k| a[k * n + i] * x[k]).sum();
        x[i] = (x[i] - tail) / a[i * n + i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Transition;
    use crate::monitor::SILENT;
    use crate::task::ParamSpec;
    use crate::Domain;

    /// `s' = s + theta0 * a + theta1 * s^2`, a toy class with a known optimum.
    struct Quadratic(Vec<ParamSpec>);

    impl ModelClass for Quadratic {
        fn name(&self) -> &str {
            "quadratic"
        }
        fn params(&self) -> &[ParamSpec] {
            &self.0
        }
        fn predict(&self, t: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
            next[0] = s[0] + t[0] * (a as f64 - 0.5) + t[1] * s[0] * s[0];
        }
    }

    /// One episode of `points` transitions from states evenly spaced over
    /// `[-1, 1)`, actions alternating 0, 1, next states `next(s, a)`.
    fn line_data(points: usize, next: impl Fn(f64, usize) -> f64) -> Dataset {
        let mut data = Dataset::new(1, 2);
        for i in 0..points {
            let s = [-1.0 + 2.0 * i as f64 / points as f64];
            data.push(Transition {
                episode: 0,
                step: i as u32,
                state: &s,
                action: i % 2,
                reward: 0.0,
                next_state: &[next(s[0], i % 2)],
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
        data
    }

    /// `class`'s prediction at `theta` from the one-dimensional state `s`.
    fn predicted(class: &dyn ModelClass, theta: &[f64], s: f64, a: usize) -> f64 {
        let mut next = [0.0];
        class.predict(theta, &[s], a, &mut next);
        next[0]
    }

    #[test]
    fn recovers_the_parameters_of_a_well_specified_class() {
        let class = Quadratic(vec![
            ParamSpec::new("gain", 0.01, 10.0, true),
            ParamSpec::new("curv", -1.0, 1.0, false),
        ]);
        let data = line_data(200, |s, a| predicted(&class, &[0.3, -0.2], s, a));
        let fit = MlFit::default().fit(&class, &data, SILENT).unwrap();
        assert!(
            (fit.theta[0] - 0.3).abs() < 1e-6 && (fit.theta[1] + 0.2).abs() < 1e-6,
            "{:?}",
            fit.theta
        );
        assert!(fit.mse < 1e-12);
        assert_eq!(fit.starts.len(), 6);
        assert!(matches!(
            MlFit::default().fit(&class, &Dataset::new(1, 2), SILENT),
            Err(FitError::Empty)
        ));
    }

    /// Answers "stop" from its `after`-th question on, counting them.
    struct StopAt {
        after: usize,
        asked: std::sync::atomic::AtomicUsize,
    }

    impl Monitor for StopAt {
        fn should_stop(&self) -> bool {
            self.asked
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
                + 1
                >= self.after
        }
    }

    /// [`Quadratic`], counting its predictions.
    struct Counting(Quadratic, std::sync::atomic::AtomicUsize);

    impl ModelClass for Counting {
        fn name(&self) -> &str {
            "counting"
        }
        fn params(&self) -> &[ParamSpec] {
            self.0.params()
        }
        fn predict(&self, t: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
            self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            self.0.predict(t, s, a, next)
        }
    }

    /// A stop request ends the fit at its next Levenberg-Marquardt step:
    /// asked at once, it makes no step; asked at its second question, it
    /// has predicted a small part of what the whole fit predicts.
    #[test]
    fn a_stop_request_ends_the_fit_at_its_next_step() {
        let class = Counting(
            Quadratic(vec![
                ParamSpec::new("gain", 0.01, 10.0, true),
                ParamSpec::new("curv", -1.0, 1.0, false),
            ]),
            Default::default(),
        );
        let data = line_data(200, |s, a| s + 0.3 * a as f64 + 0.1 * s.powi(3));
        let fit = MlFit {
            starts: 1,
            ..MlFit::default()
        };
        let predictions = || class.1.swap(0, std::sync::atomic::Ordering::Relaxed);
        fit.fit(&class, &data, SILENT).unwrap();
        let whole = predictions();
        for after in [1, 2] {
            let monitor = StopAt {
                after,
                asked: Default::default(),
            };
            let out = fit.fit(&class, &data, &monitor);
            assert!(matches!(out, Err(FitError::Interrupted(_))), "{out:?}");
            let made = predictions();
            assert!(
                made * 3 < whole,
                "stopped at question {after}: {made} of {whole} predictions"
            );
        }
    }

    /// [`Quadratic`] with a third parameter its predictions never read.
    struct Unused(Quadratic);

    impl ModelClass for Unused {
        fn name(&self) -> &str {
            "unused"
        }
        fn params(&self) -> &[ParamSpec] {
            self.0.params()
        }
        fn predict(&self, t: &[f64], s: &[f64], a: usize, next: &mut [f64]) {
            self.0.predict(&t[..2], s, a, next)
        }
    }

    /// A parameter no prediction depends on is reported undetermined (the
    /// fit cannot move it), and those the data determine are not.
    #[test]
    fn a_parameter_the_data_cannot_see_is_reported_undetermined() {
        let class = Unused(Quadratic(vec![
            ParamSpec::new("gain", 0.01, 10.0, true),
            ParamSpec::new("curv", -1.0, 1.0, false),
            ParamSpec::new("idle", -1.0, 1.0, false),
        ]));
        let data = line_data(100, |s, a| s + 0.3 * a as f64 - 0.15 - 0.2 * s * s);
        let fit = MlFit::default().fit(&class, &data, SILENT).unwrap();
        assert_eq!(fit.undetermined, [2]);
        assert!((fit.theta[0] - 0.3).abs() < 1e-6, "{:?}", fit.theta);
        // The centre start never moved the unused parameter.
        assert_eq!(fit.theta[2], 0.0);
    }

    /// A parameter the data push against its box's edge is determined:
    /// the solver's coordinate is flat there (its Jacobian column is zero),
    /// but moving it inward changes the predictions, and the fit does not
    /// call it undetermined.
    #[test]
    fn a_parameter_at_its_box_edge_is_not_reported_undetermined() {
        let class = Quadratic(vec![
            ParamSpec::new("gain", 0.5, 10.0, false),
            ParamSpec::new("curv", -1.0, 1.0, false),
        ]);
        // The truth's gain, 0.3, lies below the box.
        let data = line_data(200, |s, a| predicted(&class, &[0.3, -0.2], s, a));
        // Screened on a subset, the best start ends on the edge itself,
        // and its refinement starts there, where the coordinate is flat.
        let fit = MlFit {
            screening_transitions: 50,
            ..MlFit::default()
        };
        let fit = fit.fit(&class, &data, SILENT).unwrap();
        assert_eq!(fit.theta[0], 0.5, "{:?}", fit.theta);
        assert!(fit.undetermined.is_empty(), "{:?}", fit.undetermined);
    }

    /// `s' = s + theta`, undefined (NaN) above 7: the fit must return the
    /// best finite point even though the optimum (9) lies in the NaN region.
    struct Cliff(Vec<ParamSpec>);

    impl ModelClass for Cliff {
        fn name(&self) -> &str {
            "cliff"
        }
        fn params(&self) -> &[ParamSpec] {
            &self.0
        }
        fn predict(&self, t: &[f64], s: &[f64], _a: usize, next: &mut [f64]) {
            next[0] = if t[0] <= 7.0 { s[0] + t[0] } else { f64::NAN };
        }
    }

    #[test]
    fn a_non_finite_trial_step_does_not_lose_the_best_finite_point() {
        let class = Cliff(vec![ParamSpec::new("shift", 0.0, 10.0, false)]);
        let mut data = Dataset::new(1, 2);
        for i in 0..50 {
            let s = [i as f64 * 0.1];
            data.push(Transition {
                episode: 0,
                step: i,
                state: &s,
                action: 0,
                reward: 0.0,
                next_state: &[s[0] + 9.0],
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
        let fit = MlFit {
            starts: 1,
            ..MlFit::default()
        }
        .fit(&class, &data, SILENT)
        .unwrap();
        assert!(fit.theta[0] <= 7.0 && fit.theta[0] > 6.0, "{:?}", fit.theta);
        assert!(fit.mse.is_finite());
    }

    #[test]
    fn transforms_stay_in_the_box() {
        let specs = [ParamSpec::new("m", 0.05, 20.0, true)];
        for &u in &[-100.0, -1.0, 0.0, 2.0, 1e6] {
            let t = theta_of(&specs, &[u])[0];
            assert!((0.05..=20.0).contains(&t));
        }
        let u = u_of(&specs, &[3.0]);
        assert!((theta_of(&specs, &u)[0] - 3.0).abs() < 1e-9);
    }

    /// Mountain car with a rock (`c = 0.01`, so a misspecified class and
    /// large residuals) and `episodes` random episodes.
    fn mountain_car_with_rock(
        episodes: usize,
        seed: u64,
    ) -> (crate::domains::mountain_car::MountainCarDomain, Dataset) {
        use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
        let d = MountainCarDomain::new(MountainCarConfig {
            rock: 0.01,
            ..Default::default()
        })
        .unwrap();
        let data = d.simulator().unwrap().collect(episodes, seed).unwrap();
        (d, data)
    }

    /// The default reduction tolerance stops Levenberg-Marquardt well
    /// before machine precision on a misspecified class (mountain car with
    /// a rock, so the residuals stay large: a quarter of the passes), yet
    /// every start ends within 2e-8 of the box's width of where a
    /// tolerance of zero takes it, with a residual as small to 1e-12; and a bad
    /// tolerance is rejected by name.
    #[test]
    fn the_reduction_tolerance_saves_evaluations_without_moving_the_fit() {
        let (d, data) = mountain_car_with_rock(150, 1);
        // Every start sees all the data.
        let default = MlFit {
            screening_transitions: usize::MAX,
            ..MlFit::default()
        };
        let loose = default.fit(d.model_class(), &data, SILENT).unwrap();
        let tight = MlFit {
            reduction_tolerance: 0.0,
            ..default.clone()
        }
        .fit(d.model_class(), &data, SILENT)
        .unwrap();
        let used = |f: &FitResult| f.starts.iter().map(|s| s.evaluations).sum::<usize>();
        assert!(
            4 * used(&loose) < used(&tight),
            "{} vs {}",
            used(&loose),
            used(&tight)
        );
        let specs = d.model_class().params();
        for (l, t) in loose.starts.iter().zip(&tight.starts) {
            for ((a, b), p) in l.theta.iter().zip(&t.theta).zip(specs) {
                assert!(
                    (p.to_unit(*a) - p.to_unit(*b)).abs() <= 2e-8,
                    "{:?} vs {:?}",
                    l.theta,
                    t.theta
                );
            }
            assert!(
                (l.mse - t.mse).abs() <= 1e-12 * t.mse,
                "{} vs {}",
                l.mse,
                t.mse
            );
        }
        for bad in [-1e-3, f64::NAN, f64::INFINITY] {
            let err = MlFit {
                reduction_tolerance: bad,
                ..MlFit::default()
            }
            .validate()
            .unwrap_err();
            assert!(err.to_string().contains("reduction_tolerance"), "{err}");
        }
    }

    /// The block-wise normal equations equal `J^T J` and `J^T r` formed
    /// from a stored central-difference Jacobian (the brute-force oracle),
    /// and are bit-identical on one thread and on four.
    #[test]
    fn normal_equations_match_a_stored_jacobian_on_any_thread_count() {
        let (d, data) = mountain_car_with_rock(30, 2);
        let class = d.model_class();
        let specs = class.params();
        let scales = delta_scales(&data, None);
        let problem = Residuals {
            class,
            data: &data,
            scales: &scales,
            periodic: None,
        };
        let u = u_of(specs, &[-0.006, 2.7]);
        let r = problem.at(&theta_of(specs, &u)).unwrap();
        let cols: Vec<Vec<f64>> = (0..specs.len())
            .map(|j| {
                let probe = |side: f64| {
                    let mut p = u.clone();
                    p[j] += side * JACOBIAN_STEP;
                    problem.at(&theta_of(specs, &p)).unwrap()
                };
                let (up, dn) = (probe(1.0), probe(-1.0));
                up.iter()
                    .zip(&dn)
                    .map(|(a, b)| (a - b) / (2.0 * JACOBIAN_STEP))
                    .collect()
            })
            .collect();
        let on = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| problem.normal_equations(&u, &r).unwrap())
        };
        let (jtj, jtr) = on(1);
        assert_eq!((jtj.clone(), jtr.clone()), on(4));
        let n = specs.len();
        for j in 0..n {
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-300);
            assert!(close(jtr[j], dot(&cols[j], &r)), "J^T r [{j}]");
            for k in 0..n {
                assert!(
                    close(jtj[j * n + k], dot(&cols[j], &cols[k])),
                    "J^T J [{j}, {k}]"
                );
            }
        }
    }

    /// The Cholesky solve returns `x` with `a x = b` on positive definite
    /// systems and refuses indefinite ones.
    #[test]
    fn cholesky_solves_positive_definite_systems_and_refuses_others() {
        use proptest::prelude::*;
        proptest!(|(m in proptest::collection::vec(-2.0f64..2.0, 16), b in proptest::collection::vec(-5.0f64..5.0, 4))| {
            // a = m m^T + I is positive definite.
            let n = 4;
            let a: Vec<f64> = (0..n * n)
                .map(|ij| {
                    let (i, j) = (ij / n, ij % n);
                    dot(&m[i * n..i * n + n], &m[j * n..j * n + n]) + if i == j { 1.0 } else { 0.0 }
                })
                .collect();
            let x = cholesky_solve(a.clone(), &b).unwrap();
            for i in 0..n {
                prop_assert!((dot(&a[i * n..i * n + n], &x) - b[i]).abs() <= 1e-9 * (1.0 + b[i].abs()));
            }
        });
        assert_eq!(cholesky_solve(vec![1.0, 2.0, 2.0, 1.0], &[1.0, 1.0]), None);
        assert_eq!(cholesky_solve(vec![0.0], &[1.0]), None);
    }
}
