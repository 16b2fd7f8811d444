//! The sensitivity diagnostic: whether the choice of parameters matters for
//! the task, and whether MFMC can tell the choices apart on the data.

use rbms_core::domains::cart_pole::{CartPoleConfig, CartPoleDomain};
use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::domains::Domain;
use rbms_core::method::MethodError;
use rbms_core::monitor::SILENT;
use rbms_core::sensitivity::{sensitivity, Judge, SensitivitySettings};

mod common;

fn car() -> MountainCarDomain {
    MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        ..Default::default()
    })
    .unwrap()
}

#[test]
fn on_mountain_car_some_random_models_beat_ml_and_mfmc_ranks_them_as_the_true_system_does() {
    let d = car();
    let data = d.simulator().unwrap().collect(500, 1).unwrap();
    let settings = SensitivitySettings {
        draws: 24,
        rollouts: 20,
        ..Default::default()
    };
    let r = sensitivity(&d, Some(&data), &settings, 3, SILENT).unwrap();
    let truth = r.column(Judge::TrueSystem, None).unwrap();
    let rho = r.rank_correlation().unwrap();
    eprintln!("{truth:?}\nrho {rho}");
    assert_eq!(r.return_range, (-500.0, 0.0), "one -1 per step, 500 steps");
    assert!(truth.ml.unwrap() <= -450.0, "ML misses the goal: {truth:?}");
    // The choice matters: a few models drawn at random plan a policy far
    // better than ML's (measured: 3 of 24, the best -177).
    assert!(truth.above_ml.unwrap() >= 2, "{truth:?}");
    assert!(truth.quantiles[6] >= -250.0, "{truth:?}");
    // And MFMC on 500 random episodes sees which (measured: rho = 1).
    assert!(rho >= 0.8, "rank correlation {rho}");
    assert!(r.draws.iter().all(|d| d.error.is_none()));
}

#[test]
fn cart_pole_random_models_balance_the_pole_far_more_often_than_random_policies() {
    // Issue #16: with this model class almost any model plans a policy
    // that balances the pole, so the experiment cannot show learning bias,
    // while few linear feedback laws do.
    let d = CartPoleDomain::new(CartPoleConfig {
        wind: 0.2,
        ..Default::default()
    })
    .unwrap();
    let run = |policies| {
        let settings = SensitivitySettings {
            draws: 16,
            rollouts: 10,
            policies,
            ..Default::default()
        };
        let r = sensitivity(&d, None, &settings, 5, SILENT).unwrap();
        assert!(r.ml.is_none() && r.draws.iter().all(|d| d.mfmc.is_none()));
        r.column(Judge::TrueSystem, Some(400.0)).unwrap()
    };
    let (models, policies) = (run(false), run(true));
    eprintln!("{models:?}\n{policies:?}");
    // Measured: 16 of 16 models and 1 of 16 policies (24 draws, with the
    // x feedback the class has since dropped: 24 of 24 and 1 of 24).
    assert!(models.at_least.unwrap().1 >= 0.8, "{models:?}");
    assert!(policies.at_least.unwrap().1 <= 0.2, "{policies:?}");
    // In the diagnostic's own terms: a poor model (10 % quantile) does
    // nearly as well as the best one, a poor policy does not.
    assert!(models.poor_share >= 0.75, "{models:?}");
    assert!(policies.poor_share <= 0.5, "{policies:?}");
}

#[test]
fn the_diagnostic_is_the_same_for_any_thread_count() {
    let d = car();
    let data = d.simulator().unwrap().collect(100, 2).unwrap();
    let settings = SensitivitySettings {
        draws: 12,
        rollouts: 5,
        policies: true,
        ..Default::default()
    };
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| sensitivity(&d, Some(&data), &settings, 9, SILENT).unwrap())
    };
    let one = run(1);
    assert_eq!(one, run(2));
    // The draws differ from each other, inside the box.
    let thetas: Vec<&[f64]> = one.draws.iter().map(|d| d.model.theta().unwrap()).collect();
    assert!(thetas.windows(2).all(|w| w[0] != w[1]));
    for theta in thetas {
        for (v, p) in theta.iter().zip(&one.params) {
            assert!((p.lo..=p.hi).contains(v), "{v} outside {p:?}");
        }
    }
}

#[test]
fn bad_settings_and_missing_classes_are_errors_naming_what_is_wrong() {
    let d = car();
    let data = d.simulator().unwrap().collect(5, 1).unwrap();
    let err = |settings: SensitivitySettings, data| {
        sensitivity(&d, data, &settings, 1, SILENT)
            .unwrap_err()
            .to_string()
    };
    let zero = SensitivitySettings {
        draws: 0,
        ..Default::default()
    };
    assert!(err(zero, Some(&data)).contains("`draws`"));
    let blind = SensitivitySettings {
        rollouts: 0,
        ..Default::default()
    };
    assert!(err(blind, None).contains("`rollouts`"));
    let p0 = SensitivitySettings {
        episodes_p: 0,
        ..Default::default()
    };
    assert!(err(p0, Some(&data)).contains("`episodes_p`"));
    let mut inert = common::domain();
    inert.policies = None;
    let policies = SensitivitySettings {
        policies: true,
        ..Default::default()
    };
    assert_eq!(
        sensitivity(&inert, None, &policies, 1, SILENT).unwrap_err(),
        MethodError::NoPolicyClass("inert".into())
    );
}
