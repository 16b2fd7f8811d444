//! Cart-pole end to end: a well-specified ML fit and the true-model planner.

use rbms_core::domains::cart_pole::{CartPoleConfig, CartPoleDomain};
use rbms_core::fit::MlFit;
use rbms_core::method::{evaluate, Model};
use rbms_core::monitor::SILENT;
use rbms_core::Domain;

#[test]
fn well_specified_ml_recovers_unit_masses_and_length() {
    let d = CartPoleDomain::new(CartPoleConfig {
        wind: 0.0,
        noise: 0.0,
        ..Default::default()
    })
    .unwrap();
    let data = d.simulator().unwrap().collect(400, 7).unwrap();
    let fit = MlFit::default()
        .fit(d.model_class(), &data, SILENT)
        .unwrap();
    for (name, v) in ["m_c", "m_p", "l"].iter().zip(&fit.theta) {
        assert!(
            (v - 1.0).abs() < 0.02,
            "{name} = {v} (theta {:?})",
            fit.theta
        );
    }
}

#[test]
fn true_model_planner_balances_for_the_whole_horizon_without_wind() {
    let d = CartPoleDomain::new(CartPoleConfig::default()).unwrap();
    let policy = Model::TrueModel.plan(&d).unwrap();
    let e = evaluate(&d, &policy, 20, 3, SILENT).unwrap();
    assert!(
        e.episodes
            .iter()
            .all(|ep| !ep.terminated && ep.steps == 500),
        "{:?}",
        e.mean_return
    );
    assert!(e.mean_return > 400.0, "{}", e.mean_return);
}
