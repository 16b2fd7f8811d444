//! Running episodes on a true system: collecting batch data from a behaviour
//! policy, and the true-system evaluation of a policy (mean return and its
//! standard error over independent rollouts).
//!
//! Every episode `i` draws from its own generator derived from `(seed, i)`,
//! so episodes can run in parallel and the result is the same for any
//! number of threads.

use rayon::prelude::*;

use crate::dataset::{Dataset, Transition};
use crate::monitor::{Interrupted, Monitor};
use crate::rng::{rng_for, SimRng, Stream};
use crate::stats::mean_and_standard_error;
use crate::task::{Policy, TrueSystem};

/// Why episodes on a true system could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RolloutError {
    /// The system left the finite numbers (a setting that makes its
    /// simulation unstable, typically a time step or a force too large).
    #[error(
        "the true system diverged: in episode {episode}, {at} has `{field}` = {value}; \
         its settings make the simulation unstable"
    )]
    Diverged {
        /// The episode, in collection or rollout order.
        episode: usize,
        /// "the start state", "the state after step t" or "step t".
        at: String,
        /// The state component's name, or `reward`.
        field: String,
        /// Its non-finite value.
        value: f64,
    },
    /// More episodes than a dataset can number (its ids are 32-bit), or
    /// than this machine can hold the results of.
    #[error("{count} {what} are more than {limit}")]
    TooMany {
        /// The count asked for.
        count: usize,
        /// `episodes` or `rollouts`.
        what: &'static str,
        /// What bounds it.
        limit: String,
    },
    /// The caller's [`Monitor`] asked the episodes to stop.
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
    /// Every episode ended before its first step.
    #[error("the {episodes} episodes collected hold no transition: every start state is terminal")]
    NoTransitions {
        /// The episodes asked for.
        episodes: usize,
    },
}

/// The first non-finite component of state `s` of `episode`, `steps`
/// steps in, as an error.
fn check_finite(
    system: &dyn TrueSystem,
    s: &[f64],
    episode: usize,
    steps: usize,
) -> Result<(), RolloutError> {
    let Some(d) = s.iter().position(|v| !v.is_finite()) else {
        return Ok(());
    };
    Err(RolloutError::Diverged {
        episode,
        at: if steps == 0 {
            "the start state".to_string()
        } else {
            format!("the state after step {}", steps - 1)
        },
        field: system.task().state_space().names[d].clone(),
        value: s[d],
    })
}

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
/// use rbms_core::monitor::SILENT;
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
/// let data = collect(&line, &line, &Committed, 20, 5, SILENT).unwrap();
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

/// Run episode `episode` from `start` for at most the task's horizon,
/// calling `record` for every step. The reward of a step is `R(s)` of the
/// state the step leaves; an episode stops at a terminal state. A
/// non-finite state (the start's or a step's) ends it with an error.
pub fn run_episode(
    system: &dyn TrueSystem,
    episode: usize,
    start: &[f64],
    rng: &mut SimRng,
    mut act: impl FnMut(&[f64], &mut SimRng) -> usize,
    mut record: impl FnMut(usize, &[f64], usize, f64, &[f64], bool, bool),
) -> Result<EpisodeSummary, RolloutError> {
    let task = system.task();
    let horizon = task.horizon();
    check_finite(system, start, episode, 0)?;
    let mut s = start.to_vec();
    let mut next = vec![0.0; s.len()];
    let mut hidden = vec![0.0; system.hidden_dim()];
    system.reset_hidden(&s, &mut hidden, rng);
    let mut ret = 0.0;
    for t in 0..horizon {
        if task.is_terminal(&s) {
            return Ok(EpisodeSummary {
                ret,
                steps: t,
                terminated: true,
            });
        }
        let a = act(&s, rng);
        let r = task.reward(&s);
        if !r.is_finite() {
            return Err(RolloutError::Diverged {
                episode,
                at: format!("step {t}"),
                field: "reward".to_string(),
                value: r,
            });
        }
        system.step(&s, &mut hidden, a, rng, &mut next);
        check_finite(system, &next, episode, t + 1)?;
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
            return Ok(EpisodeSummary {
                ret,
                steps: t + 1,
                terminated: true,
            });
        }
    }
    Ok(EpisodeSummary {
        ret,
        steps: horizon,
        terminated: false,
    })
}

/// Episodes run side by side between two questions to the monitor: a
/// stop is heard within one such chunk (about a second of mountain-car
/// episodes), and a collection holds its transitions and at most this many
/// episodes apart.
const ROLLOUT_CHUNK: usize = 4096;

/// `episode(i)` for `i` in `range`, handed to `take` in index order, run a
/// chunk at a time: in parallel when the system may be stepped
/// concurrently ([`TrueSystem::concurrent`]), else one after another on
/// this thread. Stops at the first error (by index) or when `monitor`
/// asks, which it is asked before each chunk; it hears the episodes done
/// after each.
pub fn in_rollout_order<T: Send>(
    system: &dyn TrueSystem,
    range: std::ops::Range<usize>,
    monitor: &dyn Monitor,
    episode: impl Fn(usize) -> Result<T, RolloutError> + Send + Sync,
    mut take: impl FnMut(T),
) -> Result<(), RolloutError> {
    for first in range.clone().step_by(ROLLOUT_CHUNK) {
        if monitor.should_stop() {
            return Err(Interrupted.into());
        }
        let chunk = first..(first + ROLLOUT_CHUNK).min(range.end);
        let end = chunk.end;
        // Each episode's result, then the first error by index (rayon's
        // own collection into a `Result` would return any one of them).
        let results: Vec<Result<T, RolloutError>> = if system.concurrent() {
            chunk.into_par_iter().map(&episode).collect()
        } else {
            chunk.map(&episode).collect()
        };
        for result in results {
            take(result?);
        }
        monitor.advance(end - range.start);
    }
    Ok(())
}

/// Collect `episodes` episodes of `behaviour` on `system`, from `starts`;
/// `monitor` hears the episodes collected and may stop the collection
/// ([`RolloutError::Interrupted`]).
pub fn collect(
    system: &dyn TrueSystem,
    starts: &dyn StartDistribution,
    behaviour: &dyn BehaviourPolicy,
    episodes: usize,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<Dataset, RolloutError> {
    let task = system.task();
    let (dim, actions) = (task.state_dim(), task.actions().len());
    let ids = u32::MAX as usize + 1;
    if episodes > ids {
        return Err(RolloutError::TooMany {
            count: episodes,
            what: "episodes",
            limit: format!("a dataset can number ({ids}: its episode ids are 32-bit)"),
        });
    }
    let mut data = Dataset::new(dim, actions);
    in_rollout_order(
        system,
        0..episodes,
        monitor,
        |e| {
            let mut rng = rng_for(seed, Stream::Data, e as u64);
            let mut s0 = vec![0.0; dim];
            starts.sample(&mut rng, &mut s0);
            let settings = behaviour.begin_episode(&mut rng);
            let mut part = Dataset::new(dim, actions);
            run_episode(
                system,
                e,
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
                    .expect("run_episode passes finite states only");
                },
            )?;
            Ok(part)
        },
        |part| {
            data.extend(&part)
                .expect("every collected episode has its own id")
        },
    )?;
    if data.is_empty() && episodes > 0 {
        return Err(RolloutError::NoTransitions { episodes });
    }
    Ok(data)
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
/// task's evaluation start distribution, seeded by `seed` alone; `monitor`
/// hears the rollouts done and may stop them ([`RolloutError::Interrupted`]).
pub fn evaluate(
    system: &dyn TrueSystem,
    policy: &dyn Policy,
    rollouts: usize,
    seed: u64,
    monitor: &dyn Monitor,
) -> Result<Evaluation, RolloutError> {
    let task = system.task();
    let dim = task.state_dim();
    // Said before any episode runs, rather than an abort after them all.
    let mut episodes = Vec::new();
    episodes
        .try_reserve_exact(rollouts)
        .map_err(|_| RolloutError::TooMany {
            count: rollouts,
            what: "rollouts",
            limit: "this machine's memory can hold".into(),
        })?;
    in_rollout_order(
        system,
        0..rollouts,
        monitor,
        |i| {
            let mut rng = rng_for(seed, Stream::Evaluation, i as u64);
            let mut s0 = vec![0.0; dim];
            task.sample_start(&mut rng, &mut s0);
            run_episode(
                system,
                i,
                &s0,
                &mut rng,
                |s, _| policy.act(s),
                |_, _, _, _, _, _, _| {},
            )
        },
        |summary| episodes.push(summary),
    )?;
    let returns: Vec<f64> = episodes.iter().map(|e| e.ret).collect();
    let (mean_return, standard_error) = mean_and_standard_error(&returns);
    Ok(Evaluation {
        mean_return,
        standard_error,
        episodes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::SILENT;
    use crate::task::{ActionSet, StateSpace, Task};

    /// A policy that always takes the first action.
    struct Idle;
    impl Policy for Idle {
        fn act(&self, _s: &[f64]) -> usize {
            0
        }
    }

    /// `x' = growth x` from `start`, counting the episodes it starts. With
    /// `growth = 10` ([`blowup`]) it is finite for a few steps from `x = 1`,
    /// then past `f64::MAX` (its reward is `x`, so the reward is the first
    /// to go when `start` is already infinite).
    struct Blowup {
        space: StateSpace,
        actions: ActionSet,
        start: f64,
        growth: f64,
        horizon: usize,
        started: std::sync::atomic::AtomicUsize,
    }

    impl Task for Blowup {
        fn state_space(&self) -> &StateSpace {
            &self.space
        }
        fn actions(&self) -> &ActionSet {
            &self.actions
        }
        fn reward(&self, s: &[f64]) -> f64 {
            s[0]
        }
        fn reward_bounds(&self) -> (f64, f64) {
            (0.0, 1.0)
        }
        fn is_terminal(&self, _s: &[f64]) -> bool {
            false
        }
        fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) {
            self.started
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            s[0] = self.start;
        }
        fn horizon(&self) -> usize {
            self.horizon
        }
    }

    impl TrueSystem for Blowup {
        fn task(&self) -> &dyn Task {
            self
        }
        fn step(&self, s: &[f64], _h: &mut [f64], _a: usize, _r: &mut SimRng, next: &mut [f64]) {
            next[0] = self.growth * s[0];
        }
    }

    impl StartDistribution for Blowup {
        fn sample(&self, rng: &mut SimRng, s: &mut [f64]) {
            self.sample_start(rng, s)
        }
    }

    fn blowup(start: f64) -> Blowup {
        Blowup {
            space: StateSpace::new(&["height"], &[0.0], &[1.0]),
            actions: ActionSet::new(vec![0.0, 1.0]),
            start,
            growth: 10.0,
            horizon: 400,
            started: Default::default(),
        }
    }

    /// A system that leaves the finite numbers is an error naming the
    /// episode, the step and the state component, for collecting and for
    /// scoring alike (never a panic, never a return computed from inf).
    /// More episodes than ids, or rollouts than memory, are refused before
    /// any is run (this system would diverge in the first).
    #[test]
    fn too_many_episodes_are_refused_before_any_runs() {
        let system = blowup(1.0);
        let uniform = UniformRandom { actions: 2 };
        let err =
            collect(&system, &system, &uniform, u32::MAX as usize + 2, 1, SILENT).unwrap_err();
        assert!(
            matches!(
                err,
                RolloutError::TooMany {
                    what: "episodes",
                    ..
                }
            ),
            "{err}"
        );
        assert!(
            err.to_string().contains("its episode ids are 32-bit"),
            "{err}"
        );
        let err = evaluate(&system, &Idle, usize::MAX, 1, SILENT).unwrap_err();
        assert!(
            matches!(
                err,
                RolloutError::TooMany {
                    what: "rollouts",
                    ..
                }
            ),
            "{err}"
        );
    }

    /// Asks to stop once it has heard of any progress; keeps the last count.
    #[derive(Default)]
    struct StopAfterFirstChunk(std::sync::atomic::AtomicUsize);

    impl Monitor for StopAfterFirstChunk {
        fn advance(&self, done: usize) {
            self.0.store(done, std::sync::atomic::Ordering::Relaxed);
        }
        fn should_stop(&self) -> bool {
            self.0.load(std::sync::atomic::Ordering::Relaxed) > 0
        }
    }

    /// A stop request ends a collection or an evaluation within one chunk
    /// of episodes (so Ctrl-C in Python is heard in about a second however
    /// many episodes were asked for), and the monitor hears the episodes
    /// done.
    #[test]
    fn a_stop_request_ends_rollouts_within_one_chunk() {
        // One step from 0 to 0.
        let system = Blowup {
            start: 0.0,
            growth: 1.0,
            horizon: 1,
            ..blowup(0.0)
        };
        let asked = 3 * ROLLOUT_CHUNK + 5;
        let uniform = UniformRandom { actions: 2 };
        let monitor = StopAfterFirstChunk::default();
        let err = collect(&system, &system, &uniform, asked, 1, &monitor).unwrap_err();
        assert_eq!(err, RolloutError::Interrupted(Interrupted));
        let started = |s: &Blowup| s.started.swap(0, std::sync::atomic::Ordering::Relaxed);
        assert_eq!(started(&system), ROLLOUT_CHUNK);
        assert_eq!(
            monitor.0.load(std::sync::atomic::Ordering::Relaxed),
            ROLLOUT_CHUNK
        );
        let monitor = StopAfterFirstChunk::default();
        let err = evaluate(&system, &Idle, asked, 1, &monitor).unwrap_err();
        assert_eq!(err, RolloutError::Interrupted(Interrupted));
        assert_eq!(started(&system), ROLLOUT_CHUNK);
        // Never asked to stop, every episode runs.
        let all = collect(&system, &system, &uniform, asked, 1, SILENT).unwrap();
        assert_eq!((all.len(), started(&system)), (asked, asked));
    }

    /// A collection joins its episodes a chunk at a time: across a chunk's
    /// end every episode is there, in order, and each is the one a
    /// collection of it alone gives.
    #[test]
    fn a_collection_across_chunks_keeps_every_episode_in_order() {
        use crate::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
        use crate::domains::Domain;
        let d = MountainCarDomain::new(MountainCarConfig {
            horizon: 2,
            grid_x: 20,
            grid_v: 20,
            ..Default::default()
        })
        .unwrap();
        let sim = d.simulator().unwrap();
        let n = ROLLOUT_CHUNK + 3;
        let data = sim.collect(n, 5).unwrap();
        assert_eq!(data.episode_count(), n);
        let ids: Vec<u32> = data.iter().map(|t| t.episode).collect();
        assert!(ids.windows(2).all(|w| w[0] <= w[1]) && ids[ids.len() - 1] as usize == n - 1);
        let first = sim.collect(ROLLOUT_CHUNK + 1, 5).unwrap();
        assert_eq!(data.first_episodes(ROLLOUT_CHUNK + 1), first);
    }

    #[test]
    fn a_diverging_system_is_an_error_naming_where() {
        let system = blowup(1.0);
        let uniform = UniformRandom { actions: 2 };
        // 10^308 is finite, 10^309 is not: the state after step 308.
        let expected = RolloutError::Diverged {
            episode: 0,
            at: "the state after step 308".into(),
            field: "height".into(),
            value: f64::INFINITY,
        };
        let err = collect(&system, &system, &uniform, 3, 1, SILENT).unwrap_err();
        assert_eq!(err, expected);
        let text = err.to_string();
        assert!(
            text.contains("episode 0") && text.contains("`height` = inf"),
            "{text}"
        );
        assert_eq!(
            evaluate(&system, &Idle, 2, 1, SILENT).unwrap_err(),
            expected
        );
        let at_start = evaluate(&blowup(f64::NAN), &Idle, 1, 1, SILENT).unwrap_err();
        assert!(
            matches!(at_start, RolloutError::Diverged { ref at, .. } if at == "the start state")
        );
        // Starts that are all terminal collect nothing: said, not returned.
        struct Done(Blowup);
        impl Task for Done {
            fn state_space(&self) -> &StateSpace {
                self.0.state_space()
            }
            fn actions(&self) -> &ActionSet {
                self.0.actions()
            }
            fn reward(&self, s: &[f64]) -> f64 {
                self.0.reward(s)
            }
            fn reward_bounds(&self) -> (f64, f64) {
                self.0.reward_bounds()
            }
            fn is_terminal(&self, _s: &[f64]) -> bool {
                true
            }
            fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
                self.0.sample_start(rng, s)
            }
            fn horizon(&self) -> usize {
                self.0.horizon()
            }
        }
        impl TrueSystem for Done {
            fn task(&self) -> &dyn Task {
                self
            }
            fn step(&self, s: &[f64], h: &mut [f64], a: usize, r: &mut SimRng, next: &mut [f64]) {
                self.0.step(s, h, a, r, next)
            }
        }
        let done = Done(blowup(1.0));
        assert_eq!(
            collect(&done, &system, &uniform, 4, 1, SILENT).unwrap_err(),
            RolloutError::NoTransitions { episodes: 4 }
        );
        // A short horizon stays finite and collects every step.
        let tame = blowup(1e-300);
        assert_eq!(
            collect(&tame, &tame, &uniform, 2, 1, SILENT).unwrap().len(),
            800
        );
    }
}
