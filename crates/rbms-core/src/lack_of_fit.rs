//! Does a model class fit the data to their noise floor?
//!
//! A regression lack-of-fit test needs replicates: pairs of observations at
//! the same input, whose spread is the noise alone. Logged transitions
//! never repeat a state exactly, so each queried transition is paired with
//! its nearest transition of the same action from *another* episode
//! (under MFMC's distance), and the test compares the model's one-step
//! residuals `e = s' - f_theta(s, a)` in two ways, per state dimension:
//!
//! - `E[e_i^2] = sigma^2 + b(s_i)^2`, where `b` is the model's systematic
//!   error (0 when the class contains the truth at `theta`);
//! - `E[(e_i - e_j)^2] / 2 = sigma^2 + E[(b(s_i) - b(s_j))^2] / 2`: the
//!   residuals' difference over a near pair cancels most of a systematic
//!   error that varies slowly, and carries the noise.
//!
//! Their ratio `F` is about 1 when the class holds the truth, whatever the
//! noise (heteroscedastic included) and however far the pairs are, because
//! residuals are then noise alone; it is above 1 when the residuals hold a
//! systematic part. Its one-sided bound comes from a bootstrap over the
//! logged episodes. A class that fits the data to their noise floor leaves
//! nothing for a reward-based search to win but noise: the guarded
//! acceptance rule then keeps ML's fit.

use rand::seq::index::sample;
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::dataset::Dataset;
use crate::mfmc::MfmcIndex;
use crate::rng::{rng_for, Stream};
use crate::stats::quantile;
use crate::task::{Dynamics, StateSpace, Task};

/// The one-step residuals `s' - f(s, a)` of a model on every transition of
/// a dataset, row-major (`len * dim`); on a periodic dimension of the
/// state space, the signed shorter difference round the circle, with the
/// model asked about logged states wrapped into the box (as the ML fit
/// measures them).
#[derive(Clone, Debug, PartialEq)]
pub struct OneStepResiduals {
    dim: usize,
    values: Vec<f64>,
}

impl OneStepResiduals {
    /// The residuals of `model` on `data`, predicted in blocks of the
    /// model's [`Dynamics::batch_rows`] (large ones for a model that pays
    /// per call, small parallel ones for a native one; the same numbers
    /// either way, since each row is predicted alone).
    pub fn new(model: &dyn Dynamics, data: &Dataset, space: &StateSpace) -> Self {
        let dim = data.dim();
        let mut values = vec![0.0; data.len() * dim];
        let rows = model.batch_rows().max(1);
        let actions: Vec<usize> = (0..data.len()).map(|i| data.action(i)).collect();
        values
            .par_chunks_mut(rows.saturating_mul(dim))
            .enumerate()
            .for_each(|(b, out)| {
                let (start, n) = (b * rows, out.len() / dim);
                let mut states = data.states()[start * dim..(start + n) * dim].to_vec();
                space.wrap_rows(&mut states);
                model.step_batch(&states, &actions[start..start + n], out);
                let next = &data.next_states()[start * dim..(start + n) * dim];
                for (k, (e, &s2)) in out.iter_mut().zip(next).enumerate() {
                    *e = space.signed_difference(k % dim, s2, *e);
                }
            });
        Self { dim, values }
    }

    /// Transition `i`'s residual.
    pub fn of(&self, i: usize) -> &[f64] {
        &self.values[i * self.dim..(i + 1) * self.dim]
    }

    /// Whether every residual is finite (else the model diverged on some
    /// logged state).
    pub fn all_finite(&self) -> bool {
        self.values.iter().all(|v| v.is_finite())
    }
}

/// Settings of the lack-of-fit test.
#[derive(Clone, Debug, PartialEq)]
pub struct LackOfFitConfig {
    /// Transitions queried for a neighbour (all of them when the data hold
    /// fewer): the statistic's precision grows with this, its cost too.
    pub queries: usize,
    /// Bootstrap resamples of the logged episodes.
    pub resamples: usize,
    /// Confidence of the one-sided bound (split over the state dimensions).
    pub confidence: f64,
    /// Seed of the queried subset and the resamples.
    pub seed: u64,
}

/// Transitions queried when a caller does not say: enough for the ratio's
/// bound to be within a few per cent of 1 on in-class data.
pub const DEFAULT_LACK_OF_FIT_QUERIES: usize = 20_000;

/// A residual below this fraction of its dimension's range counts as zero:
/// the class reproduces the data up to rounding.
const EXACT_FIT: f64 = 1e-9;

/// What the test concluded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FitVerdict {
    /// Every residual is zero up to rounding: the class reproduces the data.
    Exact,
    /// No dimension's residuals are significantly above the noise floor.
    NoiseFloor,
    /// Some dimension's residuals hold a systematic part: the class is wrong
    /// on these data (or `theta` is not its best fit).
    Misspecified,
}

impl FitVerdict {
    /// A phrase for reports.
    pub fn describe(self) -> &'static str {
        match self {
            FitVerdict::Exact => "the class reproduces the data exactly",
            FitVerdict::NoiseFloor => "the class fits the data to their noise floor",
            FitVerdict::Misspecified => "the class misses structure in the data",
        }
    }
}

/// The test's numbers, per state dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LackOfFit {
    /// The verdict.
    pub verdict: FitVerdict,
    /// `F`: mean squared residual over the noise floor's estimate.
    #[serde(with = "crate::float_encoding::vec")]
    pub ratio: Vec<f64>,
    /// Its one-sided lower bound at `confidence`; above 1 means the
    /// residuals hold a systematic part.
    #[serde(with = "crate::float_encoding::vec")]
    pub lower_bound: Vec<f64>,
    /// Root mean squared residual.
    #[serde(with = "crate::float_encoding::vec")]
    pub residual_rms: Vec<f64>,
    /// Root of the noise floor's estimate (half the mean squared residual
    /// difference over the near pairs).
    #[serde(with = "crate::float_encoding::vec")]
    pub noise_floor_rms: Vec<f64>,
    /// Near pairs used.
    pub pairs: usize,
    /// Mean distance of a pair, under MFMC's distance.
    #[serde(with = "crate::float_encoding")]
    pub mean_pair_distance: f64,
    /// The bound's confidence (over every dimension at once).
    #[serde(with = "crate::float_encoding")]
    pub confidence: f64,
}

/// Test the residuals of a model on `data`, pairing transitions through
/// `index` (MFMC's, over the same data). `None` when no transition has a
/// neighbour of its action in another episode (a single logged episode,
/// say): the data cannot tell noise from misfit.
pub fn lack_of_fit(
    residuals: &OneStepResiduals,
    data: &Dataset,
    task: &dyn Task,
    index: &MfmcIndex,
    config: &LackOfFitConfig,
) -> Option<LackOfFit> {
    let mut rng = rng_for(config.seed, Stream::LackOfFit, 0);
    let n = data.len();
    let mut queried: Vec<usize> = if n <= config.queries {
        (0..n).collect()
    } else {
        sample(&mut rng, n, config.queries).into_vec()
    };
    queried.sort_unstable();
    let sums = EpisodeSums::new(&queried, residuals, data, task, index)?;
    let all = sums.total(0..sums.groups.len());
    let groups = sums.groups.len();
    let replicates: Vec<Vec<f64>> = (0..config.resamples)
        .map(|_| {
            let picks: Vec<usize> = (0..groups).map(|_| rng.random_range(0..groups)).collect();
            all_ratios(&sums.total(picks.into_iter()))
        })
        .collect();
    // Bonferroni over the dimensions: the verdict is a claim about all.
    let dim = data.dim();
    let tail = (1.0 - config.confidence) / dim as f64;
    let lower_bound: Vec<f64> = (0..dim)
        .map(|k| {
            let column: Vec<f64> = replicates.iter().map(|r| r[k]).collect();
            quantile(&column, tail)
        })
        .collect();
    let per_pair = |s: f64| (s / sums.pairs as f64).sqrt();
    let residual_rms: Vec<f64> = all.squares.iter().map(|&s| per_pair(s)).collect();
    let noise_floor_rms: Vec<f64> = all.halves.iter().map(|&s| per_pair(s)).collect();
    Some(LackOfFit {
        verdict: verdict(&residual_rms, &lower_bound, task.state_space()),
        ratio: all_ratios(&all),
        lower_bound,
        residual_rms,
        noise_floor_rms,
        pairs: sums.pairs,
        mean_pair_distance: sums.distance / sums.pairs as f64,
        confidence: config.confidence,
    })
}

/// `Exact` when every dimension's residuals vanish at the state space's
/// scale, `Misspecified` when some dimension's lower bound exceeds 1,
/// `NoiseFloor` otherwise.
fn verdict(residual_rms: &[f64], lower_bound: &[f64], space: &StateSpace) -> FitVerdict {
    if residual_rms
        .iter()
        .enumerate()
        .all(|(k, &r)| r <= EXACT_FIT * space.range(k))
    {
        FitVerdict::Exact
    } else if lower_bound.iter().any(|&b| b > 1.0) {
        FitVerdict::Misspecified
    } else {
        FitVerdict::NoiseFloor
    }
}

/// Per dimension, squared residuals and half squared residual
/// differences of a pair, summed.
#[derive(Clone)]
struct SquareSums {
    squares: Vec<f64>,
    halves: Vec<f64>,
}

impl SquareSums {
    fn zeros(dim: usize) -> Self {
        SquareSums {
            squares: vec![0.0; dim],
            halves: vec![0.0; dim],
        }
    }

    fn add(&mut self, other: &SquareSums) {
        for (t, v) in self.squares.iter_mut().zip(&other.squares) {
            *t += v;
        }
        for (t, v) in self.halves.iter_mut().zip(&other.halves) {
            *t += v;
        }
    }
}

/// Each dimension's statistic: mean squared residual over half the mean
/// squared difference (1 where both vanish).
fn all_ratios(t: &SquareSums) -> Vec<f64> {
    t.squares
        .iter()
        .zip(&t.halves)
        .map(|(&num, &den)| match (num, den) {
            (0.0, 0.0) => 1.0,
            (num, den) => num / den,
        })
        .collect()
}

/// The queried transitions' pair sums grouped by logged episode: the
/// units the bootstrap resamples.
struct EpisodeSums {
    groups: Vec<SquareSums>,
    /// Queries that found a pair, and the sum of their pair distances.
    pairs: usize,
    distance: f64,
}

impl EpisodeSums {
    /// Pair each of `queried` (in dataset order) with its nearest
    /// transition of the same action from another logged episode; `None`
    /// when no query finds one.
    fn new(
        queried: &[usize],
        residuals: &OneStepResiduals,
        data: &Dataset,
        task: &dyn Task,
        index: &MfmcIndex,
    ) -> Option<Self> {
        let values = task.actions().values();
        let fresh = index.fresh_removals();
        let found: Vec<Option<(usize, f64)>> = queried
            .par_iter()
            .map(|&i| {
                let episode = data.get(i).episode;
                index.nearest_among(
                    data.state(i),
                    data.action(i),
                    values[data.action(i)],
                    &fresh,
                    |j| data.get(j).episode == episode,
                )
            })
            .collect();
        let mut episode_of: Vec<u32> = Vec::new();
        let mut sums = EpisodeSums {
            groups: Vec::new(),
            pairs: 0,
            distance: 0.0,
        };
        for (&i, pair) in queried.iter().zip(&found) {
            let Some((j, d)) = *pair else { continue };
            let episode = data.get(i).episode;
            if episode_of.last() != Some(&episode) {
                // Queries are in dataset order, so an episode's run is
                // contiguous unless its ids interleave; a repeated id then
                // starts a second group, which resamples as its own unit.
                episode_of.push(episode);
                sums.groups.push(SquareSums::zeros(data.dim()));
            }
            let group = sums.groups.last_mut().expect("just pushed");
            for (k, (&ei, &ej)) in residuals.of(i).iter().zip(residuals.of(j)).enumerate() {
                group.squares[k] += ei * ei;
                group.halves[k] += 0.5 * (ei - ej) * (ei - ej);
            }
            sums.pairs += 1;
            sums.distance += d;
        }
        (sums.pairs > 0).then_some(sums)
    }

    /// The sums over the groups `picks` (with repeats, in order).
    fn total(&self, picks: impl Iterator<Item = usize>) -> SquareSums {
        let mut t = SquareSums::zeros(self.groups[0].squares.len());
        for g in picks {
            t.add(&self.groups[g]);
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    use super::*;
    use crate::dataset::Transition;
    use crate::distance::DistanceSpec;
    use crate::rng::SimRng;
    use crate::task::ActionSet;

    /// `x' = x + 0.05 u + wiggle sin(3 x)`: with `wiggle` 0.1 the truth's
    /// form, with 0 a class that misses the term.
    struct Drift {
        wiggle: f64,
    }

    impl Dynamics for Drift {
        fn step(&self, s: &[f64], a: usize, next: &mut [f64]) {
            next[0] = s[0] + 0.05 * [-1.0, 1.0][a] + self.wiggle * (3.0 * s[0]).sin();
        }
    }

    struct Line {
        space: StateSpace,
        actions: ActionSet,
    }

    impl Task for Line {
        fn state_space(&self) -> &StateSpace {
            &self.space
        }
        fn actions(&self) -> &ActionSet {
            &self.actions
        }
        fn reward(&self, s: &[f64]) -> f64 {
            -s[0].abs()
        }
        fn reward_bounds(&self) -> (f64, f64) {
            (-2.0, 0.0)
        }
        fn is_terminal(&self, _s: &[f64]) -> bool {
            false
        }
        fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
            s[0] = rng.random_range(-1.0..1.0);
        }
        fn horizon(&self) -> usize {
            40
        }
    }

    /// Random-action episodes of the true drift with noise of standard
    /// deviation `noise(x)`.
    fn logged(episodes: u32, noise: impl Fn(f64) -> f64) -> Dataset {
        let truth = Drift { wiggle: 0.1 };
        let mut rng = SimRng::seed_from_u64(11);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let mut data = Dataset::new(1, 2);
        for episode in 0..episodes {
            let mut s = [rng.random_range(-1.0..1.0)];
            for step in 0..40 {
                let a = rng.random_range(0..2);
                let mut next = [0.0];
                truth.step(&s, a, &mut next);
                next[0] += noise(s[0]) * unit.sample(&mut rng);
                data.push(Transition {
                    episode,
                    step,
                    state: &s,
                    action: a,
                    reward: -s[0].abs(),
                    next_state: &next,
                    terminated: false,
                    truncated: false,
                })
                .unwrap();
                s = next;
            }
        }
        data
    }

    fn test(data: &Dataset, model: &Drift) -> Option<LackOfFit> {
        let task = Line {
            space: StateSpace::new(&["x"], &[-2.0], &[2.0]),
            actions: ActionSet::new(vec![-1.0, 1.0]),
        };
        let index =
            MfmcIndex::new(data, &task, DistanceSpec::range_normalised(&task.space)).unwrap();
        let residuals = OneStepResiduals::new(model, data, &task.space);
        let config = LackOfFitConfig {
            queries: DEFAULT_LACK_OF_FIT_QUERIES,
            resamples: 200,
            confidence: 0.95,
            seed: 3,
        };
        lack_of_fit(&residuals, data, &task, &index, &config)
    }

    /// The claim the guarded rule rests on: residuals of the truth's form
    /// sit at the noise floor (ratio near 1, whatever the noise's size or
    /// shape), a class that misses a term does not, and noiseless data of
    /// the truth's form are an exact fit.
    #[test]
    fn in_class_residuals_sit_at_the_noise_floor_and_a_missing_term_does_not() {
        let truth = Drift { wiggle: 0.1 };
        let homoscedastic = logged(200, |_| 0.01);
        let at_floor = test(&homoscedastic, &truth).unwrap();
        assert_eq!(at_floor.verdict, FitVerdict::NoiseFloor, "{at_floor:?}");
        assert!((at_floor.ratio[0] - 1.0).abs() < 0.1, "{at_floor:?}");
        assert!((at_floor.residual_rms[0] - 0.01).abs() < 0.001);

        let heteroscedastic = logged(200, |x| 0.002 + 0.02 * x.abs());
        let at_floor = test(&heteroscedastic, &truth).unwrap();
        assert_eq!(at_floor.verdict, FitVerdict::NoiseFloor, "{at_floor:?}");

        let missing = test(&homoscedastic, &Drift { wiggle: 0.0 }).unwrap();
        assert_eq!(missing.verdict, FitVerdict::Misspecified, "{missing:?}");
        assert!(missing.lower_bound[0] > 2.0, "{missing:?}");

        let exact = test(&logged(50, |_| 0.0), &truth).unwrap();
        assert_eq!(exact.verdict, FitVerdict::Exact, "{exact:?}");
    }

    #[test]
    fn one_logged_episode_cannot_tell_noise_from_misfit() {
        assert_eq!(test(&logged(1, |_| 0.01), &Drift { wiggle: 0.1 }), None);
    }
}
