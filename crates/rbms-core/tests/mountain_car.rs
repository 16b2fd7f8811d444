//! End-to-end checks of the mountain-car domain: ML fits, the planner with
//! the true model, and the misspecification the paper is about.

use rbms_core::dataset::{StateAtLeast, StateFilter};
use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::fit::MlFit;
use rbms_core::monitor::SILENT;
use rbms_core::planner::ValueIteration;
use rbms_core::rollout::evaluate;
use rbms_core::task::Bound;
use rbms_core::Domain;

fn domain(rock: f64) -> MountainCarDomain {
    MountainCarDomain::new(MountainCarConfig {
        rock,
        ..Default::default()
    })
    .unwrap()
}

#[test]
fn well_specified_ml_recovers_the_right_valley() {
    let d = domain(0.0);
    let data = d.simulator().unwrap().collect(200, 11).unwrap();
    let right = StateAtLeast {
        dim: 0,
        min: -std::f64::consts::FRAC_PI_2,
    }
    .apply(&data);
    assert!(right.len() > 10_000);
    let fit = MlFit::default()
        .fit(d.model_class(), &right, SILENT)
        .unwrap();
    let (t1, t2) = (fit.theta[0], fit.theta[1]);
    assert!(((t1 + 0.0025) / 0.0025).abs() < 0.01, "theta1 = {t1}");
    assert!(((t2 - 3.0) / 3.0).abs() < 0.01, "theta2 = {t2}");
}

#[test]
fn true_right_valley_model_reaches_the_goal() {
    let d = domain(0.0);
    let vi = ValueIteration::new(d.grid(), d.task()).unwrap();
    let truth = [-0.0025, 3.0];
    let model = Bound {
        class: d.model_class(),
        theta: &truth,
    };
    let plan = vi.plan(d.task(), &model).unwrap();
    let eval = evaluate(&d.system, &plan.policy(d.task(), &model), 100, 5, SILENT).unwrap();
    assert!(
        (-115.0..=-95.0).contains(&eval.mean_return),
        "mean return {} +- {}",
        eval.mean_return,
        eval.standard_error
    );
    assert!(eval.episodes.iter().all(|e| e.terminated));
}

#[test]
fn ml_on_all_data_is_pulled_off_by_the_left_valley() {
    let d = domain(0.005);
    let data = d.simulator().unwrap().collect(2500, 3).unwrap();
    let fit = MlFit::default()
        .fit(d.model_class(), &data, SILENT)
        .unwrap();
    // The left valley is four times steeper: the fit lands far from -0.0025.
    assert!(fit.theta[0] < -0.004, "theta = {:?}", fit.theta);
    let trimmed = d.options().relevant_region.unwrap().apply(&data);
    let fit_trimmed = MlFit::default()
        .fit(d.model_class(), &trimmed, SILENT)
        .unwrap();
    assert!(
        (fit_trimmed.theta[0] + 0.0025).abs() < 0.0005,
        "trimmed theta = {:?}",
        fit_trimmed.theta
    );
}
