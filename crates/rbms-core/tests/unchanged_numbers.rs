//! On state spaces with no periodic dimension (every built-in domain), the
//! planner, the tabular model, MFMC and the sparsity are bit for bit what
//! they were before periodic dimensions existed: the constants below were
//! recorded from that code. The paper's figures depend on these numbers,
//! so any change to them (a wrap applied to a line, a changed summation
//! order in the distance or the kd-tree bound, a different node state)
//! fails here.

use rbms_core::domains::registry::Registry;
use rbms_core::method::{fit, Method, MethodSettings, Model};
use rbms_core::mfmc::{sparsity, Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
use rbms_core::planner::ValueIteration;
use rbms_core::tabular::{TabularModel, Unvisited};
use rbms_core::task::Bound;

/// FNV-1a over the bits of a value vector: one number per plan.
fn fingerprint(values: &[f32]) -> u64 {
    values.iter().fold(0xcbf2_9ce4_8422_2325, |h, v| {
        (h ^ u64::from(v.to_bits())).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Per built-in domain: its model class planned at the centre of the
/// class's box (values, sweeps), the tabular model of 30 logged episodes
/// planned on the same grid, and MFMC's estimate of the planned policy
/// from those episodes (return, mean match distance, matches) with the
/// data's sparsity, and ML's fit to them (its parameters' bits).
#[test]
fn numbers_without_periodic_dimensions_are_the_recorded_ones() {
    let registry = Registry::builtin();
    let mut got = Vec::new();
    for name in ["mountain-car", "cart-pole", "hydro-cart-pole"] {
        let built = registry.build(name, Default::default()).unwrap();
        let d = &built.domain;
        let (task, class) = (d.task(), d.model_class());
        assert!(!task.state_space().any_periodic(), "{name}");
        let theta: Vec<f64> = class.params().iter().map(|p| 0.5 * (p.lo + p.hi)).collect();
        let model = Bound {
            class,
            theta: &theta,
        };
        let vi = ValueIteration::new(d.grid(), task).unwrap();
        let plan = vi.plan(task, &model).unwrap();
        let data = d.simulator().unwrap().collect(30, 11).unwrap();
        let tabular = TabularModel::fit(vi.grid(), task, &data, Unvisited::Pessimistic);
        let tabular_plan = tabular.plan(&vi, task);
        let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
        let config = MfmcConfig {
            episodes: 8,
            on_exhausted: Exhaustion::Pessimistic,
            seed: 5,
            trace: false,
        };
        let mfmc = MfmcEstimator::new(task, &data, &index, config).unwrap();
        let estimate = mfmc.estimate(&plan.policy(task, &model)).unwrap();
        let alpha = sparsity(&data, task, &d.distance(), 20, 16, 3).unwrap();
        let ml = fit(
            d.as_ref(),
            Method::Ml,
            &data,
            &MethodSettings::default(),
            7,
            &|_: usize| {},
        )
        .unwrap();
        let Model::Parametric(ml_theta) = ml.model else {
            panic!("ML fits parameters")
        };
        got.push((
            name,
            fingerprint(plan.values()),
            plan.sweeps(),
            fingerprint(tabular_plan.values()),
            estimate.mean_return.to_bits(),
            estimate.mean_match_distance.to_bits(),
            estimate.transitions_used,
            alpha.to_bits(),
            ml_theta.iter().map(|t| t.to_bits()).collect::<Vec<_>>(),
        ));
    }
    let want = [
        (
            "mountain-car",
            18204830706558140255,
            499,
            8840064008228101829,
            13867643181882933248,
            4577618156985851548,
            2530,
            4595261346222510801,
            vec![13798725850957568824, 4613952156703918981],
        ),
        (
            "cart-pole",
            9625835431911021545,
            424,
            8503320353812789028,
            4633683647259221721,
            4584947508846984229,
            648,
            4606675160812801083,
            vec![4607182418800017408; 3],
        ),
        (
            "hydro-cart-pole",
            16510154472141192228,
            499,
            10471097177615314726,
            4627993804054550614,
            4593446228147385645,
            242,
            4610125558192343534,
            vec![
                4609151293093963316,
                4576918229304594184,
                4594673475111789011,
            ],
        ),
    ];
    assert_eq!(got, want);
}
