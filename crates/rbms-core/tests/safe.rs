//! Safe selection: where no parameter is truly better than ML's, the
//! `confident` and `guarded` rules keep ML's fit although the search's noisy best
//! estimate beats it; it also keeps ML's fit where the data are too few to
//! show a whole horizon; the `margin` rule with a Lipschitz constant
//! rejects a gain below `2 C alpha_pT`, accepts one above it and holds the
//! search's steps back; the settings are checked.

mod common;

use common::{domain, InertDomain};
use rbms_core::config::ConfigError;
use rbms_core::dataset::Dataset;
use rbms_core::domains::hydro::{HydroConfig, HydroDomain};
use rbms_core::domains::Domain;
use rbms_core::method::{
    fit, Acceptance, FitReport, Method, MethodError, MethodSettings, RbmsSettings,
};

fn settings(accept: Acceptance) -> MethodSettings {
    MethodSettings {
        rbms: RbmsSettings {
            accept,
            restarts: 2,
            budget: 16,
            episodes_p: 5,
            bootstrap: 100,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    }
}

/// Whether RBMS's answer differs from its ML start.
fn moved(d: &InertDomain, data: &Dataset, accept: Acceptance, seed: u64) -> bool {
    let f = fit(d, Method::Rbms, data, &settings(accept), seed, &|_| {}).unwrap();
    let FitReport::Rbms(r) = &f.report else {
        unreachable!()
    };
    let selection = r.selection.as_ref().unwrap();
    assert_eq!(selection.rule, accept);
    f.model.theta().unwrap()
        != r.ml_parameters
            .values()
            .copied()
            .collect::<Vec<_>>()
            .as_slice()
}

#[test]
fn the_safe_rules_keep_ml_where_every_improvement_is_noise_and_always_does_not() {
    let d = domain();
    let (mut always, mut confident, mut guarded) = (0, 0, 0);
    let trials: usize = 12;
    for seed in 0..trials {
        let data = d.simulator().unwrap().collect(60, seed as u64).unwrap();
        always += usize::from(moved(&d, &data, Acceptance::Always, seed as u64));
        confident += usize::from(moved(&d, &data, Acceptance::Confident, seed as u64));
        guarded += usize::from(moved(&d, &data, Acceptance::Guarded, seed as u64));
    }
    eprintln!("left ML: always {always}, confident {confident}, guarded {guarded} of {trials}");
    // Nominal 5 % false acceptances: at most 2 of 12 leaves room for noise;
    // the unguarded rule takes its winner's-curse pick most of the time.
    assert!(
        confident <= 2,
        "confident left ML in {confident} of {trials} trials"
    );
    assert!(
        guarded <= 2,
        "guarded left ML in {guarded} of {trials} trials"
    );
    assert!(
        always >= trials / 2,
        "always left ML in only {always} of {trials}"
    );
}

/// The Fig. 5 failure at 30 episodes: every logged episode of the
/// hand-designed controllers falls within about 35 steps, so MFMC judges
/// only the first few dozen of the 500 steps. The bootstrap is confident
/// of a gain there, yet a model it favoured (seed 8 at paper scale) fell
/// in 4 of 10 true rollouts where ML's never did. With fewer logged
/// transitions than the `p T` that `p` full-horizon episodes need,
/// `confident` keeps ML's fit; with 150 episodes (just over `p T`) the
/// same search's confident gain is accepted, so the data size decides.
#[test]
fn confident_keeps_ml_where_the_data_cannot_hold_p_full_horizon_episodes() {
    let d = HydroDomain::new(HydroConfig::default()).unwrap();
    let need = 10 * d.task().horizon();
    let settings = MethodSettings {
        rbms: RbmsSettings {
            accept: Acceptance::Confident,
            restarts: 0,
            budget: 8,
            episodes_p: 10,
            bootstrap: 100,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    };
    let run = |episodes: usize| {
        let data = d.simulator().unwrap().collect(episodes, 8).unwrap();
        let f = fit(&d, Method::Rbms, &data, &settings, 8, &|_| {}).unwrap();
        let FitReport::Rbms(r) = &f.report else {
            unreachable!()
        };
        let answer = f.model.named_theta(&d).unwrap().unwrap();
        let selection = r.selection.clone().unwrap();
        // Actions are matched by distance here, so the pool is all the data.
        assert_eq!(selection.smallest_pool, Some(data.len()));
        assert_eq!(selection.full_horizon_need, Some(need));
        let lower = selection.improvement_lower_bound.unwrap();
        assert!(lower > 0.0, "the bootstrap is not confident: {selection:?}");
        (selection, answer == r.ml_parameters)
    };
    let (few, kept_ml) = run(30);
    assert!(few.smallest_pool.unwrap() < need);
    assert!(!few.accepted && kept_ml, "{few:?}");
    assert!(few.reason.contains("p T = 5000"), "{}", few.reason);

    let (enough, kept_ml) = run(150);
    assert!(enough.smallest_pool.unwrap() >= need);
    assert!(enough.accepted && !kept_ml, "{enough:?}");
}

/// `margin` with `C > 0` (the paper's Sec. IV-B): the required gain is
/// `2 C alpha_pT`; with a tiny `C` the search's best point (which beats ML
/// on noise) is accepted, with a huge one it is rejected and the answer is
/// ML's fit, and no step of the climb is taken (every point the climb
/// evaluates lies on a probe ring or a first step around ML's fit, while
/// with the tiny margin the climb moves beyond them).
#[test]
fn margin_rejects_gains_below_2_c_alpha_pt_accepts_above_and_holds_steps_back() {
    let d = domain();
    let data = d.simulator().unwrap().collect(60, 3).unwrap();
    let spec = d.model_class().params()[0].clone();
    let run = |c: f64| {
        let mut s = settings(Acceptance::Margin);
        s.rbms.lipschitz = Some(c);
        s.rbms.restarts = 0;
        s.rbms.budget = 40;
        let f = fit(&d, Method::Rbms, &data, &s, 3, &|_| {}).unwrap();
        let FitReport::Rbms(r) = f.report else {
            unreachable!()
        };
        let selection = r.selection.clone().unwrap();
        let alpha = selection.alpha_pt.expect("margin needs alpha_pT");
        assert!(alpha.is_finite() && alpha > 0.0, "alpha_pT = {alpha}");
        assert_eq!(selection.margin, 2.0 * c * alpha);
        let gain = selection.candidate_value.unwrap() - r.value_ml.unwrap();
        assert_eq!(selection.accepted, gain > selection.margin, "{selection:?}");
        let ml = spec.to_unit(r.ml_parameters["gain"]);
        // How far from ML's fit the climb went, in the unit cube.
        let reach = r
            .trace
            .iter()
            .map(|p| (spec.to_unit(p.theta["gain"]) - ml).abs())
            .fold(0.0, f64::max);
        let answer = f.model.theta().unwrap()[0];
        (selection, gain, answer, r.ml_parameters["gain"], reach)
    };
    let (small, gain, answer, ml, reach) = run(1e-9);
    assert!(gain > small.margin && small.accepted, "{small:?}");
    assert_eq!(answer, small.candidate["gain"]);
    assert_ne!(answer, ml, "the search found no gain over ML to test with");
    // The largest probe ring is 0.2 wide and the first step 0.1 long.
    assert!(
        reach > 0.2 + 1e-12,
        "the climb never stepped: reach {reach}"
    );

    let (large, gain, answer, ml, reach) = run(1e9);
    assert!(gain <= large.margin && !large.accepted, "{large:?}");
    assert!(large.reason.contains("not above"), "{}", large.reason);
    assert_eq!(answer, ml, "a rejected candidate must leave ML's fit");
    assert!(reach <= 0.2 + 1e-12, "a step was taken: reach {reach}");
}

#[test]
fn bad_safe_selection_settings_are_errors_naming_the_field() {
    let d = domain();
    let data = d.simulator().unwrap().collect(10, 1).unwrap();
    let field = |rbms: RbmsSettings| match fit(
        &d,
        Method::Rbms,
        &data,
        &MethodSettings {
            rbms,
            ..MethodSettings::default()
        },
        1,
        &|_| {},
    ) {
        Err(MethodError::Config(ConfigError { field, .. })) => field,
        other => panic!("expected a settings error, got {other:?}"),
    };
    let base = RbmsSettings::default();
    assert_eq!(
        field(RbmsSettings {
            bootstrap: 0,
            ..base.clone()
        }),
        "bootstrap"
    );
    assert_eq!(
        field(RbmsSettings {
            confidence: 1.0,
            ..base.clone()
        }),
        "confidence"
    );
    assert_eq!(
        field(RbmsSettings {
            confidence: 0.0,
            ..base.clone()
        }),
        "confidence"
    );
    assert_eq!(
        field(RbmsSettings {
            lipschitz: Some(-1.0),
            ..base.clone()
        }),
        "lipschitz"
    );
    assert_eq!(
        field(RbmsSettings {
            accept: Acceptance::Margin,
            ..base.clone()
        }),
        "lipschitz",
        "margin needs C"
    );
}
