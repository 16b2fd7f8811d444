//! Safe selection: where no parameter is truly better than ML's, the
//! `confident` rule keeps ML's fit although the search's noisy best
//! estimate beats it; its settings are checked.

mod common;

use common::{domain, InertDomain};
use rbms_core::config::ConfigError;
use rbms_core::dataset::Dataset;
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
fn confident_keeps_ml_where_every_improvement_is_noise_and_always_does_not() {
    let d = domain();
    let (mut always, mut confident) = (0, 0);
    let trials: usize = 12;
    for seed in 0..trials {
        let data = d.simulator().unwrap().collect(60, seed as u64);
        always += usize::from(moved(&d, &data, Acceptance::Always, seed as u64));
        confident += usize::from(moved(&d, &data, Acceptance::Confident, seed as u64));
    }
    eprintln!("left ML: always {always}, confident {confident} of {trials}");
    // Nominal 5 % false acceptances: at most 2 of 12 leaves room for noise;
    // the unguarded rule takes its winner's-curse pick most of the time.
    assert!(
        confident <= 2,
        "confident left ML in {confident} of {trials} trials"
    );
    assert!(
        always >= trials / 2,
        "always left ML in only {always} of {trials}"
    );
}

#[test]
fn bad_safe_selection_settings_are_errors_naming_the_field() {
    let d = domain();
    let data = d.simulator().unwrap().collect(10, 1);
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
