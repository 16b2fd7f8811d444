//! RBMS objective evaluations per second, end to end (plan the model on the
//! 500 x 250 grid, then MFMC with p = 10 on ~1M transitions), mountain car
//! with c = 0.005, on all threads. A full search (ML start + 4 restarts,
//! budget 200) costs about `200 / throughput` seconds plus the ML fit.
//! Policy search's objective (`rbms-ps`: MFMC of the switching-line policy,
//! no planning) is measured beside it on the same estimator, so the ratio
//! of the two is the saving per evaluation. Last, a whole default search
//! from the ML fit, in evaluations per second.
//!
//! The `rbms_fit` group times whole default fits (`rbms-safe`: ML's fit,
//! the search and the guarded rule's tests) with the paper's uncoarsened
//! search (`coarsen = 1`, the default), `coarsen = 2` and `coarsen = 4`,
//! beside one plan of the reference kernel on one thread in the same run:
//! the ratio of their times is "x one plan".

mod common;
mod reference;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rbms_core::method::{fit, Method, MethodSettings, RbmsSettings};
use rbms_core::mfmc::{Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
use rbms_core::monitor::SILENT;
use rbms_core::planner::ValueIteration;
use rbms_core::search::{Rbms, RbmsConfig, RbmsObjective, SearchKind, SearchSpace};
use rbms_core::task::Bound;
use rbms_core::Domain;

fn rbms(c: &mut Criterion) {
    let (d, data) = common::mountain_car_with_data(2500);
    let task = d.task();
    let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
    let config = MfmcConfig {
        on_exhausted: Exhaustion::Pessimistic,
        ..MfmcConfig::default()
    };
    let estimator = MfmcEstimator::new(task, &data, &index, config).unwrap();
    let vi = ValueIteration::new(d.grid(), task).unwrap();
    let objective = RbmsObjective::new(task, d.model_class(), &vi, &estimator);

    let mut g = c.benchmark_group("rbms");
    g.sample_size(10);
    g.throughput(Throughput::Elements(1));
    g.bench_function("objective_evaluation_mountain_car", |b| {
        b.iter(|| objective.evaluate_uncached(&[-0.004, 2.9]))
    });
    // A batch of four independent probes, as one gradient step evaluates.
    let probes: Vec<Vec<f64>> = (0..4)
        .map(|i| vec![-0.003 - 0.0005 * i as f64, 3.0])
        .collect();
    g.throughput(Throughput::Elements(4));
    g.bench_function("objective_batch_of_4_mountain_car", |b| {
        b.iter(|| {
            let fresh = RbmsObjective::new(task, d.model_class(), &vi, &estimator);
            fresh.evaluate_batch(&probes)
        })
    });
    let policies = RbmsObjective::over(
        SearchSpace::Policies(d.policy_class().expect("mountain car has a policy class")),
        &estimator,
    );
    g.throughput(Throughput::Elements(1));
    g.bench_function("policy_objective_evaluation_mountain_car", |b| {
        // Energy pumping with a switching line through (-0.4, 0): reaches the goal.
        b.iter(|| policies.evaluate_uncached(&[-0.4, 0.03]))
    });
    // A whole default search from the ML fit (ML start + 4 restarts,
    // budget 200, gradient ascent), in evaluations per second: the starts
    // are climbed ahead side by side, so on two threads this is about
    // twice the single-evaluation rate above, where a lone climb, which
    // alternates a ring of probes with one step, used about 1.25 cores.
    let ml = fit(
        &d,
        Method::Ml,
        &data,
        &MethodSettings::default(),
        1,
        &|_| {},
    )
    .unwrap();
    let first = ml.model.theta().unwrap().to_vec();
    let strategy = SearchKind::Gradient.strategy();
    let search = || {
        let objective = RbmsObjective::new(task, d.model_class(), &vi, &estimator);
        Rbms {
            objective: &objective,
            strategy: strategy.as_ref(),
            config: RbmsConfig::default(),
        }
        .run(&first, SILENT)
        .unwrap()
        .evaluations
    };
    g.throughput(Throughput::Elements(search() as u64));
    g.bench_function("default_search_mountain_car", |b| b.iter(search));
    g.finish();

    let mut g = c.benchmark_group("rbms_fit");
    g.sample_size(10);
    let model = Bound {
        class: d.model_class(),
        theta: &first,
    };
    let reference = reference::Reference::new(vi.grid(), task, &model);
    g.bench_function("reference_plan_mountain_car_500x250_T500/1_threads", |b| {
        b.iter(|| reference.solve())
    });
    for coarsen in [1, 2, 4] {
        let settings = MethodSettings {
            rbms: RbmsSettings {
                coarsen,
                ..RbmsSettings::default()
            },
            ..MethodSettings::default()
        };
        g.bench_function(
            format!("default_fit_mountain_car_2500_episodes/coarsen_{coarsen}"),
            |b| b.iter(|| fit(&d, Method::RbmsSafe, &data, &settings, 1, &|_| {}).unwrap()),
        );
    }
    g.finish();
}

criterion_group!(benches, rbms);
criterion_main!(benches);
