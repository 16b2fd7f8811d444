//! Running episodes on a true system: collecting batch data from a behaviour
//! policy, and the true-system evaluation of a policy (mean return and its
//! standard error over independent rollouts).
//!
//! Every episode `i` draws from its own generator derived from `(seed, i)`,
//! so episodes can run in parallel and the result is the same for any
//! number of threads.

use rayon::prelude::*;

use crate::dataset::{Dataset, Transition};
use crate::rng::{rng_for, SimRng, Stream};
use crate::stats::mean_and_standard_error;
use crate::task::{Policy, TrueSystem};

/// A start-state distribution (the task's evaluation start, or a domain's
/// training start).
pub trait StartDistribution: Send + Sync {
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]);
}

/// A stochastic controller that generates training data. `begin_episode`
/// draws per-episode settings (gains, say), passed back to every `act`.
pub trait BehaviourPolicy: Send + Sync {
    fn begin_episode(&self, _rng: &mut SimRng) -> Vec<f64> {
        Vec::new()
    }
    fn act(&self, episode: &[f64], s: &[f64], rng: &mut SimRng) -> usize;
}

/// Picks every action with equal probability.
#[derive(Clone, Copy, Debug)]
pub struct UniformRandom {
    pub actions: usize,
}

impl BehaviourPolicy for UniformRandom {
    fn act(&self, _episode: &[f64], _s: &[f64], rng: &mut SimRng) -> usize {
        rand::Rng::random_range(rng, 0..self.actions)
    }
}

/// The outcome of one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeSummary {
    pub ret: f64,
    pub steps: usize,
    pub terminated: bool,
}

/// Run one episode from `start` for at most the task's horizon, calling
/// `record` for every step. The reward of a step is `R(s)` of the state the
/// step leaves; an episode stops at a terminal state.
pub fn run_episode(
    system: &dyn TrueSystem,
    start: &[f64],
    rng: &mut SimRng,
    mut act: impl FnMut(&[f64], &mut SimRng) -> usize,
    mut record: impl FnMut(usize, &[f64], usize, f64, &[f64], bool, bool),
) -> EpisodeSummary {
    let task = system.task();
    let horizon = task.horizon();
    let mut s = start.to_vec();
    let mut next = vec![0.0; s.len()];
    let mut hidden = vec![0.0; system.hidden_dim()];
    system.reset_hidden(&s, &mut hidden, rng);
    let mut ret = 0.0;
    for t in 0..horizon {
        if task.is_terminal(&s) {
            return EpisodeSummary {
                ret,
                steps: t,
                terminated: true,
            };
        }
        let a = act(&s, rng);
        let r = task.reward(&s);
        system.step(&s, &mut hidden, a, rng, &mut next);
        ret += r;
        let terminated = task.is_terminal(&next);
        record(
            t,
            &s,
            a,
            r,
            &next,
            terminated,
            !terminated && t + 1 == horizon,
        );
        std::mem::swap(&mut s, &mut next);
        if terminated {
            return EpisodeSummary {
                ret,
                steps: t + 1,
                terminated: true,
            };
        }
    }
    EpisodeSummary {
        ret,
        steps: horizon,
        terminated: false,
    }
}

/// Collect `episodes` episodes of `behaviour` on `system`, from `starts`.
pub fn collect(
    system: &dyn TrueSystem,
    starts: &dyn StartDistribution,
    behaviour: &dyn BehaviourPolicy,
    episodes: usize,
    seed: u64,
) -> Dataset {
    let task = system.task();
    let (dim, actions) = (task.state_dim(), task.actions().len());
    let parts: Vec<Dataset> = (0..episodes)
        .into_par_iter()
        .map(|e| {
            let mut rng = rng_for(seed, Stream::Data, e as u64);
            let mut s0 = vec![0.0; dim];
            starts.sample(&mut rng, &mut s0);
            let settings = behaviour.begin_episode(&mut rng);
            let mut part = Dataset::new(dim, actions);
            run_episode(
                system,
                &s0,
                &mut rng,
                |s, rng| behaviour.act(&settings, s, rng),
                |step, s, a, r, s2, terminated, truncated| {
                    part.push(Transition {
                        episode: e as u32,
                        step: step as u32,
                        state: s,
                        action: a,
                        reward: r,
                        next_state: s2,
                        terminated,
                        truncated,
                    })
                    .expect("simulators produce finite states");
                },
            );
            part
        })
        .collect();
    let mut data = Dataset::new(dim, actions);
    for p in &parts {
        data.extend(p);
    }
    data
}

/// True-system performance of a policy.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    pub mean_return: f64,
    pub standard_error: f64,
    /// Per rollout, in rollout order.
    pub episodes: Vec<EpisodeSummary>,
}

impl Evaluation {
    /// Mean number of steps before termination or the horizon.
    pub fn mean_steps(&self) -> f64 {
        self.episodes.iter().map(|e| e.steps as f64).sum::<f64>()
            / self.episodes.len().max(1) as f64
    }
}

/// Mean return and standard error of `rollouts` episodes of `policy`, from the
/// task's evaluation start distribution, seeded by `seed` alone.
pub fn evaluate(
    system: &dyn TrueSystem,
    policy: &dyn Policy,
    rollouts: usize,
    seed: u64,
) -> Evaluation {
    let task = system.task();
    let dim = task.state_dim();
    let episodes: Vec<EpisodeSummary> = (0..rollouts)
        .into_par_iter()
        .map(|i| {
            let mut rng = rng_for(seed, Stream::Evaluation, i as u64);
            let mut s0 = vec![0.0; dim];
            task.sample_start(&mut rng, &mut s0);
            run_episode(
                system,
                &s0,
                &mut rng,
                |s, _| policy.act(s),
                |_, _, _, _, _, _, _| {},
            )
        })
        .collect();
    let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
    let (mean_return, standard_error) = mean_and_standard_error(&returns);
    Evaluation {
        mean_return,
        standard_error,
        episodes,
    }
}
