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
///
/// ```
/// use rand::Rng;
/// use rbms_core::rng::{rng_for, SimRng, Stream};
/// use rbms_core::rollout::StartDistribution;
///
/// /// `x ~ U[-1, 1]`, `v = 0`.
/// struct AtRest;
/// impl StartDistribution for AtRest {
///     fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
///         s[0] = rng.random_range(-1.0..=1.0);
///         s[1] = 0.0;
///     }
/// }
/// let draw = |i| {
///     let mut s = [f64::NAN; 2];
///     AtRest.sample(&mut rng_for(42, Stream::Data, i), &mut s);
///     s
/// };
/// let starts: Vec<[f64; 2]> = (0..100).map(draw).collect();
/// // Every component is written, inside the support.
/// assert!(starts.iter().all(|s| s[0].abs() <= 1.0 && s[1] == 0.0));
/// // Episode `i`'s start depends on its stream alone, not on draw order.
/// assert_eq!(draw(17), starts[17]);
/// assert_ne!(draw(17), starts[18]);
/// ```
pub trait StartDistribution: Send + Sync {
    /// Write one draw to `s` (every component, length the state dimension).
    fn sample(&self, rng: &mut SimRng, s: &mut [f64]);
}

/// A stochastic controller that generates training data. `begin_episode`
/// draws per-episode settings (gains, say), passed back to every `act`.
///
/// ```
/// use rand::Rng;
/// use rbms_core::rng::SimRng;
/// use rbms_core::rollout::{collect, BehaviourPolicy, StartDistribution};
/// use rbms_core::task::{ActionSet, StateSpace, Task, TrueSystem};
///
/// /// `x' = x + u` from `x = 0`, 10 steps, never terminal.
/// struct Line { space: StateSpace, actions: ActionSet }
/// impl Task for Line {
///     fn state_space(&self) -> &StateSpace { &self.space }
///     fn actions(&self) -> &ActionSet { &self.actions }
///     fn reward(&self, _s: &[f64]) -> f64 { 0.0 }
///     fn reward_bounds(&self) -> (f64, f64) { (0.0, 0.0) }
///     fn is_terminal(&self, _s: &[f64]) -> bool { false }
///     fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) { s[0] = 0.0 }
///     fn horizon(&self) -> usize { 10 }
/// }
/// impl TrueSystem for Line {
///     fn task(&self) -> &dyn Task { self }
///     fn step(&self, s: &[f64], _h: &mut [f64], a: usize, _r: &mut SimRng, next: &mut [f64]) {
///         next[0] = s[0] + self.actions.value(a);
///     }
/// }
/// impl StartDistribution for Line {
///     fn sample(&self, rng: &mut SimRng, s: &mut [f64]) { self.sample_start(rng, s) }
/// }
/// /// Draws one action per episode and keeps to it.
/// struct Committed;
/// impl BehaviourPolicy for Committed {
///     fn begin_episode(&self, rng: &mut SimRng) -> Vec<f64> { vec![rng.random_range(0..2) as f64] }
///     fn act(&self, episode: &[f64], _s: &[f64], _rng: &mut SimRng) -> usize { episode[0] as usize }
/// }
/// let line = Line { space: StateSpace::new(&["x"], &[-10.0], &[10.0]), actions: ActionSet::new(vec![-1.0, 1.0]) };
/// let data = collect(&line, &line, &Committed, 20, 5);
/// assert_eq!((data.len(), data.episode_count()), (200, 20));
/// // The settings reach every `act` of their episode: one action per episode.
/// let first: Vec<usize> = data.iter().filter(|t| t.step == 0).map(|t| t.action).collect();
/// assert!(data.iter().all(|t| t.action == first[t.episode as usize]));
/// assert!(first.contains(&0) && first.contains(&1), "and they vary across episodes");
/// ```
pub trait BehaviourPolicy: Send + Sync {
    /// Draw the settings of one episode (none by default), called once
    /// before its first step with the episode's own generator.
    fn begin_episode(&self, _rng: &mut SimRng) -> Vec<f64> {
        Vec::new()
    }
    /// The action index to take in `s`, given the episode's settings.
    fn act(&self, episode: &[f64], s: &[f64], rng: &mut SimRng) -> usize;
}

/// Picks every action with equal probability.
#[derive(Clone, Copy, Debug)]
pub struct UniformRandom {
    /// The number of actions to choose among (the task's action count).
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
    /// The return: the sum of `R(s)` over the states the episode left.
    pub ret: f64,
    /// Steps taken (the horizon if it never terminated; 0 if it started in
    /// a terminal state).
    pub steps: usize,
    /// Whether it ended at a terminal state rather than at the horizon.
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

/// `episode(i)` for `i` in `0..n`, in index order: in parallel when the
/// system may be stepped concurrently ([`TrueSystem::concurrent`]), else one
/// after another on this thread.
pub fn in_rollout_order<T: Send>(
    system: &dyn TrueSystem,
    n: usize,
    episode: impl Fn(usize) -> T + Send + Sync,
) -> Vec<T> {
    if system.concurrent() {
        (0..n).into_par_iter().map(episode).collect()
    } else {
        (0..n).map(episode).collect()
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
    let parts: Vec<Dataset> = in_rollout_order(system, episodes, |e| {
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
    });
    let mut data = Dataset::new(dim, actions);
    for p in &parts {
        data.extend(p);
    }
    data
}

/// True-system performance of a policy.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Mean return over the rollouts.
    pub mean_return: f64,
    /// Standard error of that mean (over independent rollouts).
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
    let episodes: Vec<EpisodeSummary> = in_rollout_order(system, rollouts, |i| {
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
    });
    let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
    let (mean_return, standard_error) = mean_and_standard_error(&returns);
    Evaluation {
        mean_return,
        standard_error,
        episodes,
    }
}
