//! Maximum-likelihood fitting of a deterministic model class (the paper's
//! Eq. 6 under Gaussian noise): least squares of predicted against observed
//! next states over every transition of a dataset.
//!
//! Each state dimension's residual is divided by the standard deviation of
//! that dimension's observed change `s'_d - s_d`, so dimensions with very
//! different scales (position and velocity) weigh alike. The problem is
//! solved by Levenberg-Marquardt (the `levenberg-marquardt` crate) in an
//! unbounded coordinate `u` with `theta = from_unit((1 + sin u) / 2)`, which
//! keeps every iterate in the parameter box (linear or log scale), from
//! several starts: the box centre and seeded random points.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use rand::Rng;
use rayon::prelude::*;

use crate::config::{check, ConfigError};
use crate::dataset::Dataset;
use crate::rng::{rng_for, Stream};
use crate::task::{ModelClass, ParamSpec};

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
    /// Levenberg-Marquardt stops when a step is at most this fraction of
    /// the parameters' norm (in the solver's unbounded coordinates), or
    /// when the residual stops falling (at machine precision). The
    /// solver's own default, 30 machine epsilons, spent a third to a half
    /// of a paper-scale fit's residual passes on the last 1e-10 of theta;
    /// this one moves the fitted parameters by about 1e-10 (relative).
    pub step_tolerance: f64,
}

impl Default for MlFit {
    fn default() -> Self {
        Self {
            starts: 6,
            seed: 0,
            max_evaluations: 400,
            screening_transitions: 50_000,
            step_tolerance: 1e-10,
        }
    }
}

/// One start of the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct FitStart {
    /// Where the start began (the box centre for the first start).
    pub initial: Vec<f64>,
    /// Where Levenberg-Marquardt ended: the lowest-residual finite point
    /// it visited (its last point if none was finite).
    pub theta: Vec<f64>,
    /// Mean squared scaled residual at `theta` (infinite if it diverged).
    pub mse: f64,
    /// Residual evaluations the solver reported (its finite-difference
    /// Jacobians are not counted).
    pub evaluations: usize,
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
            self.step_tolerance.is_finite() && self.step_tolerance >= 0.0,
            "step_tolerance",
            "must be finite and >= 0",
        )
    }

    /// Fit `class` to `data`: screen every start (in parallel), refine the
    /// best on all the data. Deterministic for a given seed and dataset.
    pub fn fit(&self, class: &dyn ModelClass, data: &Dataset) -> Result<FitResult, FitError> {
        self.validate()?;
        if data.is_empty() {
            return Err(FitError::Empty);
        }
        let specs = class.params();
        let scales = delta_scales(data);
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
        };
        let subset;
        let screening = if data.len() > self.screening_transitions {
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
            .map(|initial| screening.solve(initial, self))
            .collect();
        let best = starts
            .iter()
            .enumerate()
            .filter(|(_, s)| s.mse.is_finite())
            .min_by(|a, b| a.1.mse.total_cmp(&b.1.mse).then(a.0.cmp(&b.0)))
            .map(|(i, _)| i)
            .ok_or(FitError::Diverged)?;
        let refined = problem.solve(starts[best].theta.clone(), self);
        if !refined.mse.is_finite() {
            return Err(FitError::Diverged);
        }
        Ok(FitResult {
            theta: refined.theta,
            mse: refined.mse,
            scales,
            transitions: data.len(),
            starts,
        })
    }
}

/// Standard deviation of `s'_d - s_d` per dimension (1 where it is 0).
fn delta_scales(data: &Dataset) -> Vec<f64> {
    let (n, d) = (data.len() as f64, data.dim());
    let mut sum = vec![0.0; d];
    let mut sq = vec![0.0; d];
    for i in 0..data.len() {
        for k in 0..d {
            let delta = data.next_state(i)[k] - data.state(i)[k];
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
}

impl Residuals<'_> {
    /// Scaled residuals at `theta`, in transition-major order; `None` if any
    /// prediction is not finite.
    fn at(&self, theta: &[f64]) -> Option<Vec<f64>> {
        let d = self.data.dim();
        let mut r = vec![0.0; self.data.len() * d];
        let block = self.class.batch_rows().min(self.data.len()).max(1);
        let states = self.data.states();
        // The scales laid out like a chunk, so that scaling is one flat
        // (vectorised) loop: the same divisions, so the same bits.
        let scales: Vec<f64> = self
            .scales
            .iter()
            .copied()
            .cycle()
            .take(d * block)
            .collect();
        let ok = r.par_chunks_mut(d * block).enumerate().all(|(c, chunk)| {
            let rows = c * block..c * block + chunk.len() / d;
            let actions: Vec<usize> = rows.clone().map(|i| self.data.action(i)).collect();
            self.class.predict_batch(
                theta,
                &states[rows.start * d..rows.end * d],
                &actions,
                chunk,
            );
            let observed = &self.data.next_states()[rows.start * d..rows.end * d];
            for ((r, o), s) in chunk.iter_mut().zip(observed).zip(&scales) {
                *r = (*r - o) / s;
            }
            chunk.iter().all(|v| v.is_finite())
        });
        ok.then_some(r)
    }

    fn solve(&self, initial: Vec<f64>, settings: &MlFit) -> FitStart {
        let specs = self.class.params();
        let problem = LmProblem {
            residuals: *self,
            u: DVector::from_vec(u_of(specs, &initial)),
            best: std::cell::RefCell::new((f64::INFINITY, Vec::new())),
        };
        let (problem, report) = LevenbergMarquardt::new()
            .with_xtol(settings.step_tolerance)
            .with_patience(settings.max_evaluations.div_ceil(specs.len() + 1).max(1))
            .minimize(problem);
        let (best_norm, best_u) = problem.best.into_inner();
        let u = if best_norm.is_finite() {
            best_u
        } else {
            problem.u.as_slice().to_vec()
        };
        let theta = theta_of(specs, &u);
        let mse = match self.at(&theta) {
            Some(r) => r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64,
            None => f64::INFINITY,
        };
        FitStart {
            initial,
            theta,
            mse,
            evaluations: report.number_of_evaluations,
        }
    }
}

struct LmProblem<'a> {
    residuals: Residuals<'a>,
    u: DVector<f64>,
    /// The finite point with the smallest residual norm seen so far. The
    /// solver stops at a trial point whose residuals are not finite without
    /// stepping back, so the result is taken from here.
    best: std::cell::RefCell<(f64, Vec<f64>)>,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for LmProblem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, u: &DVector<f64>) {
        self.u.copy_from(u);
    }

    fn params(&self) -> DVector<f64> {
        self.u.clone()
    }

    /// Non-finite predictions give a huge finite residual instead of a
    /// failure: the solver then rejects the step and shrinks its trust
    /// region, rather than stopping at the first diverging trial point.
    fn residuals(&self) -> Option<DVector<f64>> {
        let theta = theta_of(self.residuals.class.params(), self.u.as_slice());
        let m = self.residuals.data.len() * self.residuals.data.dim();
        let Some(r) = self.residuals.at(&theta) else {
            return Some(DVector::from_element(
                m,
                DIVERGED_RESIDUAL / (m as f64).sqrt(),
            ));
        };
        let norm = r.iter().map(|v| v * v).sum::<f64>();
        let mut best = self.best.borrow_mut();
        if norm < best.0 {
            *best = (norm, self.u.as_slice().to_vec());
        }
        Some(DVector::from_vec(r))
    }

    /// Central differences in `u` (model classes are black boxes, and
    /// clip); one-sided next to a region where the model diverges.
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let specs = self.residuals.class.params();
        let n = specs.len();
        let h = 1e-6;
        // Needed only for a one-sided difference: computed at most once,
        // and not at all when every probe is finite (the usual case).
        let center = std::cell::OnceCell::new();
        let center = || {
            center
                .get_or_init(|| self.residuals.at(&theta_of(specs, self.u.as_slice())))
                .as_ref()
        };
        let mut cols = Vec::with_capacity(n);
        for j in 0..n {
            let mut up = self.u.as_slice().to_vec();
            let mut dn = up.clone();
            up[j] += h;
            dn[j] -= h;
            let ru = self.residuals.at(&theta_of(specs, &up));
            let rd = self.residuals.at(&theta_of(specs, &dn));
            let col: Vec<f64> = match (&ru, &rd) {
                (Some(a), Some(b)) => a.iter().zip(b).map(|(a, b)| (a - b) / (2.0 * h)).collect(),
                (Some(a), None) => {
                    let c = center()?;
                    a.iter().zip(c).map(|(a, c)| (a - c) / h).collect()
                }
                (None, Some(b)) => {
                    let c = center()?;
                    c.iter().zip(b).map(|(c, b)| (c - b) / h).collect()
                }
                (None, None) => return None,
            };
            cols.push(col);
        }
        // Column-major storage: the columns one after another.
        let m = cols[0].len();
        Some(DMatrix::from_vec(m, n, cols.concat()))
    }
}

/// Residual norm reported for parameters where the model diverges.
const DIVERGED_RESIDUAL: f64 = 1e100;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Transition;
    use crate::task::ParamSpec;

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

    #[test]
    fn recovers_the_parameters_of_a_well_specified_class() {
        let class = Quadratic(vec![
            ParamSpec::new("gain", 0.01, 10.0, true),
            ParamSpec::new("curv", -1.0, 1.0, false),
        ]);
        let truth = [0.3, -0.2];
        let mut data = Dataset::new(1, 2);
        let mut next = [0.0];
        for i in 0..200 {
            let s = [-1.0 + i as f64 / 100.0];
            class.predict(&truth, &s, i % 2, &mut next);
            data.push(Transition {
                episode: 0,
                step: i as u32,
                state: &s,
                action: i % 2,
                reward: 0.0,
                next_state: &next,
                terminated: false,
                truncated: false,
            })
            .unwrap();
        }
        let fit = MlFit::default().fit(&class, &data).unwrap();
        assert!(
            (fit.theta[0] - 0.3).abs() < 1e-6 && (fit.theta[1] + 0.2).abs() < 1e-6,
            "{:?}",
            fit.theta
        );
        assert!(fit.mse < 1e-12);
        assert_eq!(fit.starts.len(), 6);
        assert!(matches!(
            MlFit::default().fit(&class, &Dataset::new(1, 2)),
            Err(FitError::Empty)
        ));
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
        .fit(&class, &data)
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

    /// The default step tolerance stops Levenberg-Marquardt well before
    /// machine precision on a misspecified class (mountain car with a
    /// rock, so the residuals stay large), yet every start ends within
    /// 1e-8 (relative) of where a tolerance of zero takes it, with a
    /// residual as small to 1e-12; and a bad tolerance is rejected by name.
    #[test]
    fn the_step_tolerance_saves_evaluations_without_moving_the_fit() {
        use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
        use crate::Domain;
        let d = MountainCarDomain::new(MountainCarConfig {
            rock: 0.01,
            ..Default::default()
        })
        .unwrap();
        let data = d.simulator().unwrap().collect(150, 1);
        // Every start sees all the data.
        let default = MlFit {
            screening_transitions: usize::MAX,
            ..MlFit::default()
        };
        let loose = default.fit(d.model_class(), &data).unwrap();
        let tight = MlFit {
            step_tolerance: 0.0,
            ..default.clone()
        }
        .fit(d.model_class(), &data)
        .unwrap();
        let used = |f: &FitResult| f.starts.iter().map(|s| s.evaluations).sum::<usize>();
        assert!(
            used(&loose) < used(&tight),
            "{} vs {}",
            used(&loose),
            used(&tight)
        );
        for (l, t) in loose.starts.iter().zip(&tight.starts) {
            for (a, b) in l.theta.iter().zip(&t.theta) {
                assert!(
                    (a - b).abs() <= 1e-8 * b.abs(),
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
                step_tolerance: bad,
                ..MlFit::default()
            }
            .validate()
            .unwrap_err();
            assert!(err.to_string().contains("step_tolerance"), "{err}");
        }
    }
}
