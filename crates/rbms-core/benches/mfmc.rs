//! MFMC throughput in matched steps (nearest-neighbour queries with
//! removal) per second, on a mountain-car dataset of about one million
//! transitions (2500 random-policy episodes), single-threaded. Two
//! policies: the ML fit's (which never reaches the goal, so every estimate
//! runs the full p * T = 5000 steps) and the true right-valley model's.

mod common;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rbms_core::mfmc::{MfmcConfig, MfmcEstimator, MfmcIndex};
use rbms_core::planner::ValueIteration;
use rbms_core::task::Bound;
use rbms_core::Domain;

fn mfmc(c: &mut Criterion) {
    let (d, data) = common::mountain_car_with_data(2500);
    let task = d.task();
    let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
    let estimator = MfmcEstimator::new(task, &data, &index, MfmcConfig::default()).unwrap();
    let vi = ValueIteration::new(d.grid(), task).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();

    let mut g = c.benchmark_group("mfmc");
    g.sample_size(20);
    for (name, theta) in [
        ("ml_policy", [-0.0073, 3.008]),
        ("good_policy", [-0.0025, 3.0]),
    ] {
        let model = Bound {
            class: d.model_class(),
            theta: &theta,
        };
        let plan = vi.plan(task, &model).unwrap();
        let policy = plan.policy(task, &model);
        let steps = estimator.estimate(&policy).unwrap().transitions_used;
        g.throughput(Throughput::Elements(steps as u64));
        g.bench_function(
            format!("{name}_{}k_transitions_p10", data.len() / 1000),
            |b| b.iter(|| pool.install(|| estimator.estimate(&policy).unwrap())),
        );
    }
    g.sample_size(10);
    g.throughput(Throughput::Elements(data.len() as u64));
    g.bench_function("index_build", |b| {
        b.iter(|| MfmcIndex::new(&data, task, d.distance()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, mfmc);
criterion_main!(benches);
