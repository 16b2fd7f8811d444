//! MFMC: exactness on on-policy data, the no-reuse invariant, agreement
//! with a brute-force implementation, and that estimates leave the data
//! untouched.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rbms_core::dataset::{Dataset, Transition};
use rbms_core::distance::DistanceSpec;
use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::kdtree::l1;
use rbms_core::mfmc::{Exhaustion, MfmcConfig, MfmcError, MfmcEstimator, MfmcIndex};
use rbms_core::planner::ValueIteration;
use rbms_core::rng::SimRng;
use rbms_core::rollout::run_episode;
use rbms_core::task::{Bound, Policy};
use rbms_core::{Domain, Task};

fn domain(cfg: MountainCarConfig) -> MountainCarDomain {
    MountainCarDomain::new(cfg).unwrap()
}

/// A deterministic, state-dependent test policy.
struct Wiggle;
impl Policy for Wiggle {
    fn act(&self, s: &[f64]) -> usize {
        (((s[0] * 37.0).sin() + (s[1] * 900.0).cos()) > 0.0) as usize
    }
}

#[test]
fn on_policy_data_of_a_deterministic_system_is_reproduced_exactly() {
    let d = domain(MountainCarConfig::default());
    let task = d.task();
    let truth = [-0.0025, 3.0];
    let model = Bound {
        class: d.model_class(),
        theta: &truth,
    };
    let plan = ValueIteration::new(d.grid(), task)
        .unwrap()
        .plan(task, &model)
        .unwrap();
    let policy = plan.policy(task, &model);
    let config = MfmcConfig {
        episodes: 10,
        seed: 4,
        ..MfmcConfig::default()
    };
    // The start states MFMC will use, and the policy's own episodes from them.
    let probe_data = {
        let mut one = Dataset::new(2, 2);
        one.push(Transition {
            episode: 0,
            step: 0,
            state: &[0.0, 0.0],
            action: 0,
            reward: -1.0,
            next_state: &[0.0, 0.0],
            terminated: false,
            truncated: false,
        })
        .unwrap();
        one
    };
    let probe_index = MfmcIndex::new(&probe_data, task, d.distance()).unwrap();
    let starts = MfmcEstimator::new(task, &probe_data, &probe_index, config.clone())
        .unwrap()
        .starts()
        .to_vec();
    let mut data = Dataset::new(2, 2);
    let mut returns = Vec::new();
    let mut rng = SimRng::seed_from_u64(0);
    for (e, s0) in starts.iter().enumerate() {
        let summary = run_episode(
            &d.system,
            e,
            s0,
            &mut rng,
            |s, _| policy.act(s),
            |step, s, a, r, s2, term, trunc| {
                data.push(Transition {
                    episode: e as u32,
                    step: step as u32,
                    state: s,
                    action: a,
                    reward: r,
                    next_state: s2,
                    terminated: term,
                    truncated: trunc,
                })
                .unwrap()
            },
        )
        .unwrap();
        assert!(summary.terminated);
        returns.push(summary.ret);
    }
    let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
    let est = MfmcEstimator::new(task, &data, &index, config)
        .unwrap()
        .estimate(&policy)
        .unwrap();
    let want = returns.iter().sum::<f64>() / returns.len() as f64;
    assert_eq!(est.mean_return, want);
    assert_eq!(est.returns, returns);
    assert_eq!(est.max_match_distance, 0.0);
    assert_eq!(est.transitions_used, data.len());
}

/// A straightforward MFMC with a linear scan, the oracle for the indexed one.
fn brute_force_mfmc(
    task: &dyn Task,
    data: &Dataset,
    distance: &DistanceSpec,
    starts: &[Vec<f64>],
    policy: &dyn Policy,
) -> Option<Vec<usize>> {
    let dims: Vec<usize> = (0..data.dim())
        .filter(|&k| distance.weights[k] > 0.0)
        .collect();
    let coords =
        |s: &[f64]| -> Vec<f64> { dims.iter().map(|&k| s[k] * distance.weights[k]).collect() };
    let mut used = vec![false; data.len()];
    let mut order = Vec::new();
    for start in starts {
        let mut s = start.clone();
        for _ in 0..task.horizon() {
            let a = policy.act(&s);
            let q = coords(&s);
            let mut best: Option<(f64, usize)> = None;
            for (i, &taken) in used.iter().enumerate() {
                if taken || data.action(i) != a {
                    continue;
                }
                let dist = l1(&q, &coords(data.state(i)));
                if best.is_none_or(|(bd, _)| dist < bd) {
                    best = Some((dist, i));
                }
            }
            let (_, i) = best?;
            used[i] = true;
            order.push(i);
            if data.terminated(i) {
                break;
            }
            s = data.next_state(i).to_vec();
        }
    }
    Some(order)
}

fn random_data(d: &MountainCarDomain, n: usize, seed: u64, grain: f64) -> Dataset {
    let mut rng = SimRng::seed_from_u64(seed);
    let mut data = Dataset::new(2, 2);
    let mut next = [0.0; 2];
    for i in 0..n {
        // Coarse values on a lattice make exact distance ties common.
        let s = [
            (rng.random_range(-3.2..0.55f64) / grain).round() * grain,
            (rng.random_range(-0.07..0.07f64) / (grain / 10.0)).round() * (grain / 10.0),
        ];
        let a = rng.random_range(0..2);
        rbms_core::Dynamics::step(&d.system, &s, a, &mut next);
        data.push(Transition {
            episode: i as u32,
            step: 0,
            state: &s,
            action: a,
            reward: -1.0,
            next_state: &next,
            terminated: d.task().is_terminal(&next),
            truncated: false,
        })
        .unwrap();
    }
    data
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    #[test]
    fn indexed_mfmc_matches_brute_force_and_never_reuses(
        n in 50usize..600,
        seed in 0u64..1000,
        p in 1usize..5,
        horizon in 5usize..60,
        coarse in prop::bool::ANY,
    ) {
        let d = domain(MountainCarConfig { horizon, ..Default::default() });
        let task = d.task();
        let data = random_data(&d, n, seed, if coarse { 0.1 } else { 1e-9 });
        let before = data.clone();
        let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
        let config = MfmcConfig { episodes: p, seed, trace: true, on_exhausted: Exhaustion::Fail };
        let est = MfmcEstimator::new(task, &data, &index, config).unwrap();
        let fast = est.estimate(&Wiggle);
        let slow = brute_force_mfmc(task, &data, &d.distance(), est.starts(), &Wiggle);
        match (fast, slow) {
            (Ok(e), Some(order)) => {
                let got: Vec<usize> = e.trace.iter().map(|m| m.transition).collect();
                prop_assert_eq!(&got, &order);
                let mut uniq = got.clone();
                uniq.sort_unstable();
                uniq.dedup();
                prop_assert_eq!(uniq.len(), got.len(), "a transition was used twice");
                prop_assert_eq!(e.transitions_used, got.len());
                // Returns are the matched transitions' rewards.
                prop_assert_eq!(e.returns.iter().sum::<f64>(), -(got.len() as f64));
            }
            (Err(MfmcError::OutOfData { .. }), None) => {}
            (f, s) => prop_assert!(false, "fast {:?} vs brute force {:?}", f.map(|e| e.trace.len()), s.map(|o| o.len())),
        }
        prop_assert_eq!(&data, &before);
        // A second estimate on the same index gives the same answer: the
        // index's removal state was restored.
        let again = MfmcEstimator::new(task, &data, &index, MfmcConfig { episodes: p, seed, trace: true, on_exhausted: Exhaustion::Fail }).unwrap().estimate(&Wiggle);
        prop_assert_eq!(est.estimate(&Wiggle).ok(), again.ok());
    }
}

#[test]
fn running_out_of_data_is_an_error_or_an_explicit_fill() {
    let d = domain(MountainCarConfig {
        horizon: 100,
        ..Default::default()
    });
    let data = random_data(&d, 30, 1, 1e-9);
    let index = MfmcIndex::new(&data, d.task(), d.distance()).unwrap();
    let fail = MfmcEstimator::new(d.task(), &data, &index, MfmcConfig::default()).unwrap();
    let err = fail.estimate(&Wiggle).unwrap_err();
    assert!(matches!(err, MfmcError::OutOfData { .. }));
    assert!(err.to_string().contains("ran out of data"), "{err}");
    let fill = MfmcEstimator::new(
        d.task(),
        &data,
        &index,
        MfmcConfig {
            on_exhausted: Exhaustion::Pessimistic,
            ..MfmcConfig::default()
        },
    )
    .unwrap()
    .estimate(&Wiggle)
    .unwrap();
    assert!(fill.exhausted_episodes > 0);
    assert!(fill.transitions_used <= 30);
    // Every unserved step of an exhausted episode counts at the worst reward
    // (-1), so the total is below minus the matched steps by at least one
    // step per exhausted episode, and no episode is below -T.
    let total: f64 = fill.returns.iter().sum();
    assert!(
        total <= -((fill.transitions_used + fill.exhausted_episodes) as f64),
        "{total}"
    );
    assert!(fill.returns.iter().all(|&r| r >= -100.0));
    assert!(fill.returns.iter().any(|&r| r == -100.0));
    assert!(MfmcIndex::new(&Dataset::new(2, 2), d.task(), d.distance()).is_err());
}

/// Another deterministic policy, to use other transitions than [`Wiggle`].
struct Contrary;
impl Policy for Contrary {
    fn act(&self, s: &[f64]) -> usize {
        1 - Wiggle.act(s)
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20))]

    /// The estimator reuses its removal states (reset by their undo log):
    /// estimates after other policies' estimates, successful or out of data,
    /// equal the first one bit for bit, and so do estimates run
    /// concurrently from rayon threads.
    #[test]
    fn reused_removal_state_gives_the_first_estimate_again(
        n in 50usize..600,
        seed in 0u64..1000,
        p in 1usize..5,
        horizon in 5usize..60,
        pessimistic in prop::bool::ANY,
    ) {
        use rayon::prelude::*;
        let d = domain(MountainCarConfig { horizon, ..Default::default() });
        let task = d.task();
        let data = random_data(&d, n, seed, 0.1);
        let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
        let on_exhausted = if pessimistic { Exhaustion::Pessimistic } else { Exhaustion::Fail };
        let config = MfmcConfig { episodes: p, seed, trace: true, on_exhausted };
        let est = MfmcEstimator::new(task, &data, &index, config).unwrap();
        let first = est.estimate(&Wiggle);
        let contrary = est.estimate(&Contrary);
        let second = est.estimate(&Wiggle);
        prop_assert_eq!(est.estimate(&Contrary), contrary.clone());
        let third = est.estimate(&Wiggle);
        prop_assert_eq!(&second, &first);
        prop_assert_eq!(&third, &first);
        let policies: [&(dyn Policy + Sync); 2] = [&Wiggle, &Contrary];
        let concurrent: Vec<_> = (0..8)
            .into_par_iter()
            .map(|i| est.estimate(policies[i % 2]))
            .collect();
        for (i, e) in concurrent.iter().enumerate() {
            prop_assert_eq!(e, if i % 2 == 0 { &first } else { &contrary });
        }
    }
}
