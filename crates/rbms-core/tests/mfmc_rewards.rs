//! MFMC credits the *matched transition's* reward (the paper's Algorithm 1),
//! not the task's reward at the artificial state: on mountain car every
//! reward is -1, so nothing else would catch a mix-up.

use rbms_core::dataset::{Dataset, Transition};
use rbms_core::distance::DistanceSpec;
use rbms_core::mfmc::{Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
use rbms_core::rng::SimRng;
use rbms_core::task::{ActionSet, Policy, StateSpace, Task};

/// A plane whose own reward is -1 everywhere; episodes start near the origin.
struct Plane {
    space: StateSpace,
    actions: ActionSet,
}

impl Task for Plane {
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
        (-1.0, 10.0)
    }
    fn is_terminal(&self, _s: &[f64]) -> bool {
        false
    }
    fn sample_start(&self, _rng: &mut SimRng, s: &mut [f64]) {
        s.copy_from_slice(&[0.1, 0.0]);
    }
    fn horizon(&self) -> usize {
        10
    }
}

/// (state, action, reward, next state, terminated).
type Row = ([f64; 2], usize, f64, [f64; 2], bool);

struct Always0;
impl Policy for Always0 {
    fn act(&self, _s: &[f64]) -> usize {
        0
    }
}

#[test]
fn the_estimate_sums_the_matched_transitions_rewards() {
    let task = Plane {
        space: StateSpace::new(&["x", "y"], &[-5.0, -5.0], &[5.0, 5.0]),
        actions: ActionSet::new(vec![-1.0, 1.0]),
    };
    let mut data = Dataset::new(2, 2);
    // A two-step path from the
    // origin, and a decoy of action 1 at the start that must not match.
    let rows: [Row; 3] = [
        ([0.0, 0.0], 0, 5.0, [1.0, 0.0], false),
        ([1.0, 0.0], 0, 7.0, [2.0, 0.0], true),
        ([0.1, 0.0], 1, 100.0, [3.0, 0.0], false),
    ];
    for (i, (s, a, r, s2, term)) in rows.iter().enumerate() {
        data.push(Transition {
            episode: i as u32,
            step: 0,
            state: s,
            action: *a,
            reward: *r,
            next_state: s2,
            terminated: *term,
            truncated: false,
        })
        .unwrap();
    }
    let index = MfmcIndex::new(&data, &task, DistanceSpec::range_normalised(&task.space)).unwrap();
    let config = MfmcConfig {
        episodes: 1,
        on_exhausted: Exhaustion::Fail,
        seed: 0,
        trace: true,
    };
    let e = MfmcEstimator::new(&task, &data, &index, config)
        .unwrap()
        .estimate(&Always0)
        .unwrap();
    // 5 + 7 from the matched transitions; the task's own reward would give -2.
    assert_eq!(e.mean_return, 12.0);
    let matched: Vec<usize> = e.trace.iter().map(|m| m.transition).collect();
    assert_eq!(matched, [0, 1], "the action-1 decoy is never matched");
    assert_eq!(e.transitions_used, 2);
}
