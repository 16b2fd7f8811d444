//! The tabular model's costs: fitting (counting) transitions per second and
//! planning with sparse stochastic backups (backups per second), on
//! mountain car with 10,000 random episodes (about 4 million transitions).

mod common;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rbms_core::planner::ValueIteration;
use rbms_core::tabular::TabularModel;
use rbms_core::Domain;

fn tabular(c: &mut Criterion) {
    let (d, data) = common::mountain_car_with_data(10_000);
    let task = d.task();
    let vi = ValueIteration::new(d.grid(), task).unwrap();
    let model = TabularModel::fit(vi.grid(), task, &data, d.options().unvisited);

    let mut g = c.benchmark_group("tabular");
    g.sample_size(10);
    g.throughput(Throughput::Elements(data.len() as u64));
    g.bench_function(
        format!("fit_mountain_car_{}k_transitions", data.len() / 1000),
        |b| b.iter(|| TabularModel::fit(vi.grid(), task, &data, d.options().unvisited)),
    );
    g.throughput(Throughput::Elements(vi.backups(2)));
    g.bench_function("plan_mountain_car_500x250_T500_sparse", |b| {
        b.iter(|| model.plan(&vi, task))
    });
    g.finish();
}

criterion_group!(benches, tabular);
criterion_main!(benches);
