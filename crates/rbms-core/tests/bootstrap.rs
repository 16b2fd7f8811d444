//! The MFMC bootstrap: its percentile interval covers the true return at
//! about its nominal rate where the answer is known, resamples honour
//! multiplicities, paired replicates of one policy differ by nothing, and
//! the replicates do not depend on the thread count.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use rbms_core::dataset::{Dataset, Transition};
use rbms_core::distance::DistanceSpec;
use rbms_core::mfmc::{Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
use rbms_core::monitor::SILENT;
use rbms_core::rng::{rng_for, SimRng, Stream};
use rbms_core::stats::{percentile_interval, recentred_interval};
use rbms_core::task::{ActionSet, Policy, StateSpace, Task};

/// One-step episodes from `x ~ U(0, 1)`; the logged reward is noise around
/// a known mean whatever the state, so MFMC is unbiased and the true
/// return of any policy is that mean.
struct OneStep {
    space: StateSpace,
    actions: ActionSet,
    horizon: usize,
}

impl OneStep {
    fn new() -> Self {
        Self::with_horizon(1)
    }

    fn with_horizon(horizon: usize) -> Self {
        Self {
            space: StateSpace::new(&["x"], &[0.0], &[1.0]),
            actions: ActionSet::new(vec![0.0, 1.0]),
            horizon,
        }
    }
}

impl Task for OneStep {
    fn state_space(&self) -> &StateSpace {
        &self.space
    }
    fn actions(&self) -> &ActionSet {
        &self.actions
    }
    fn reward(&self, _s: &[f64]) -> f64 {
        0.0
    }
    fn reward_bounds(&self) -> (f64, f64) {
        (-10.0, 10.0)
    }
    fn is_terminal(&self, _s: &[f64]) -> bool {
        false
    }
    fn sample_start(&self, rng: &mut SimRng, s: &mut [f64]) {
        s[0] = rng.random::<f64>();
    }
    fn horizon(&self) -> usize {
        self.horizon
    }
}

struct Always0;
impl Policy for Always0 {
    fn act(&self, _s: &[f64]) -> usize {
        0
    }
}

const MEAN: f64 = 1.5;

/// `n` one-step episodes with action 0, rewards `N(MEAN, 1)`.
fn data(n: usize, seed: u64) -> Dataset {
    let mut rng = rng_for(seed, Stream::Data, 0);
    let noise = Normal::new(MEAN, 1.0).unwrap();
    let mut d = Dataset::new(1, 2);
    for e in 0..n {
        let x = [rng.random::<f64>()];
        d.push(Transition {
            episode: e as u32,
            step: 0,
            state: &x,
            action: 0,
            reward: noise.sample(&mut rng),
            next_state: &x,
            terminated: true,
            truncated: false,
        })
        .unwrap();
    }
    d
}

/// The MFMC index every test here matches through (range-normalised L1).
fn index(d: &Dataset, task: &OneStep) -> MfmcIndex {
    MfmcIndex::new(d, task, DistanceSpec::range_normalised(task.state_space())).unwrap()
}

fn config(episodes: usize) -> MfmcConfig {
    MfmcConfig {
        episodes,
        on_exhausted: Exhaustion::Fail,
        seed: 3,
        trace: false,
    }
}

#[test]
fn the_percentile_interval_covers_the_true_return_at_about_its_nominal_rate() {
    let task = OneStep::new();
    let (trials, confidence) = (300, 0.9);
    let (mut covered, mut plain) = (0, 0);
    for t in 0..trials {
        let d = data(100, t);
        let index = index(&d, &task);
        let mfmc = MfmcEstimator::new(&task, &d, &index, config(10)).unwrap();
        let estimate = mfmc.estimate(&Always0).unwrap().mean_return;
        let reps = mfmc.bootstrap(&[&Always0], 200, t, SILENT).unwrap();
        let i = recentred_interval(estimate, &reps[0], confidence);
        covered += usize::from(i.lo <= MEAN && MEAN <= i.hi);
        let p = percentile_interval(&reps[0], confidence);
        plain += usize::from(p.lo <= MEAN && MEAN <= p.hi);
    }
    let rate = covered as f64 / trials as f64;
    // 300 trials: the binomial standard error at 0.9 is about 0.017.
    assert!(
        (0.85..=0.95).contains(&rate),
        "coverage {rate} for nominal {confidence}"
    );
    // The plain percentile interval is centred on the smoother bagged
    // mean and over-covers: the reason for re-centring.
    let plain = plain as f64 / trials as f64;
    eprintln!("coverage: re-centred {rate}, plain percentile {plain}");
    assert!(plain > 0.97, "plain percentile coverage {plain}");
}

#[test]
fn a_transition_drawn_m_times_can_be_matched_m_times_and_undrawn_ones_never() {
    // Two episodes; with p = 2 start states every resample must find two
    // matches among its draws: a resample of one episode drawn twice uses
    // that transition twice.
    let task = OneStep::new();
    let d = data(2, 1);
    let index = index(&d, &task);
    let mfmc = MfmcEstimator::new(&task, &d, &index, config(2)).unwrap();
    let reps = mfmc.bootstrap(&[&Always0], 64, 5, SILENT).unwrap();
    let (r0, r1) = (d.reward(0), d.reward(1));
    let allowed = [r0, r1, (r0 + r1) / 2.0];
    assert!(reps[0]
        .iter()
        .all(|m| allowed.iter().any(|a| (a - m).abs() < 1e-12)));
    assert!(
        reps[0].contains(&r0) && reps[0].contains(&r1),
        "both one-episode resamples occur"
    );
}

#[test]
fn paired_replicates_of_one_policy_are_equal_and_thread_count_independent() {
    let task = OneStep::new();
    let d = data(300, 2);
    let index = index(&d, &task);
    let mfmc = MfmcEstimator::new(&task, &d, &index, config(10)).unwrap();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                mfmc.bootstrap(&[&Always0, &Always0], 50, 9, SILENT)
                    .unwrap()
            })
    };
    let one = run(1);
    assert_eq!(one[0], one[1], "paired: the same resample and starts");
    assert_eq!(one, run(2));
    // Resamples differ from one another.
    assert!(one[0].iter().any(|&m| m != one[0][0]));
}

/// A policy counting its calls.
struct Counted(std::sync::atomic::AtomicUsize);
impl Policy for Counted {
    fn act(&self, _s: &[f64]) -> usize {
        self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        0
    }
}

#[test]
fn resamples_ask_a_policy_once_per_logged_state() {
    // Two-step episodes, so the second step acts at a logged next state.
    let task = OneStep::with_horizon(2);
    let mut d = Dataset::new(1, 2);
    let mut rng = rng_for(4, Stream::Data, 0);
    for e in 0..200u32 {
        let x = [rng.random::<f64>()];
        let y = [rng.random::<f64>()];
        for (step, s, n, terminated) in [(0, &x, &y, false), (1, &y, &x, true)] {
            d.push(Transition {
                episode: e,
                step,
                state: s,
                action: 0,
                reward: 1.0,
                next_state: n,
                terminated,
                truncated: false,
            })
            .unwrap();
        }
    }
    let index = index(&d, &task);
    let mfmc = MfmcEstimator::new(&task, &d, &index, config(10)).unwrap();
    let policy = Counted(Default::default());
    let (resamples, p) = (100, 10);
    let reps = mfmc.bootstrap(&[&policy], resamples, 1, SILENT).unwrap();
    assert_eq!(reps[0].len(), resamples);
    let calls = policy.0.load(std::sync::atomic::Ordering::Relaxed);
    // Every start state is asked once per resample; a logged next state at
    // most once over all resamples: at most the 200 non-terminal
    // transitions' next states. Asked per resample instead, about half of
    // the 1000 artificial episodes would take a second step (~500 calls).
    assert!(
        calls >= resamples * p && calls <= resamples * p + 200,
        "{calls} calls"
    );
}

/// A gain test draws its resamples in rounds; the rounds' replicates,
/// joined, are one call's, so a test that runs to the end is the
/// fixed-size test bit for bit.
#[test]
fn resamples_drawn_in_rounds_are_one_calls_resamples() {
    let task = OneStep::new();
    let d = data(300, 2);
    let index = index(&d, &task);
    let mfmc = MfmcEstimator::new(&task, &d, &index, config(10)).unwrap();
    let policies: [&dyn Policy; 1] = [&Always0];
    let whole = mfmc.bootstrap(&policies, 40, 9, SILENT).unwrap();
    let rounds = mfmc.bootstrapper(&policies, 9, SILENT);
    let mut joined = rounds.replicates(0..10).unwrap();
    joined[0].extend(rounds.replicates(10..40).unwrap().remove(0));
    assert_eq!(joined, whole);
    assert!(rounds.replicates(5..5).unwrap()[0].is_empty());
}

/// Stops from its `after`-th question on, counting the questions.
struct StopAt {
    after: usize,
    asked: std::sync::atomic::AtomicUsize,
}

impl rbms_core::monitor::Monitor for StopAt {
    fn should_stop(&self) -> bool {
        self.asked
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
            + 1
            >= self.after
    }
}

/// A bootstrap asks its monitor before each resample, and one asked to
/// stop returns `Interrupted` instead of replicates; never asked, it is
/// asked once per resample and gives the unmonitored replicates.
#[test]
fn a_bootstrap_stops_between_resamples_when_asked() {
    let task = OneStep::new();
    let d = data(300, 2);
    let index = index(&d, &task);
    let mfmc = MfmcEstimator::new(&task, &d, &index, config(10)).unwrap();
    let stop = StopAt {
        after: 3,
        asked: Default::default(),
    };
    let out = mfmc.bootstrap(&[&Always0], 10_000, 9, &stop);
    assert!(
        matches!(out, Err(rbms_core::mfmc::MfmcError::Interrupted(_))),
        "{out:?}"
    );
    // Resamples run side by side, so a few in flight may still ask.
    let asked = stop.asked.load(std::sync::atomic::Ordering::Relaxed);
    assert!(asked < 100, "asked {asked} times after the stop");
    let never = StopAt {
        after: usize::MAX,
        asked: Default::default(),
    };
    let watched = mfmc.bootstrap(&[&Always0], 40, 9, &never).unwrap();
    assert_eq!(never.asked.into_inner(), 40);
    assert_eq!(watched, mfmc.bootstrap(&[&Always0], 40, 9, SILENT).unwrap());
}
