//! Planner throughput in interpolated backups per second: mountain car on
//! its 500 x 250 grid and cart-pole on its 50 x 30 x 30 grid, 2 actions,
//! T = 500 (the paper's settings), on one thread and on all threads.
//! Discretisation (successor computation) is measured separately.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rbms_core::domains::cart_pole::{CartPoleConfig, CartPoleDomain};
use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::planner::ValueIteration;
use rbms_core::task::Bound;
use rbms_core::Domain;

/// Benchmark `solve` on one thread and on all threads.
fn solve_on_each_thread_count(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    vi: &ValueIteration,
    task: &dyn rbms_core::Task,
    successors: &rbms_core::planner::Successors,
) {
    g.throughput(Throughput::Elements(vi.backups(task.actions().len())));
    for threads in [1, rayon::current_num_threads()] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        g.bench_function(format!("{name}/{threads}_threads"), |b| {
            b.iter(|| pool.install(|| vi.solve(task, successors)))
        });
    }
}

fn planning(c: &mut Criterion) {
    let d = MountainCarDomain::new(MountainCarConfig::default()).unwrap();
    let vi = ValueIteration::new(d.grid(), d.task()).unwrap();
    let theta = [-0.0025, 3.0];
    let model = Bound {
        class: d.model_class(),
        theta: &theta,
    };
    let successors = vi.successors(d.task(), &model).unwrap();

    let mut g = c.benchmark_group("planning");
    g.sample_size(10);
    solve_on_each_thread_count(
        &mut g,
        "mountain_car_500x250_T500_solve",
        &vi,
        d.task(),
        &successors,
    );
    g.throughput(Throughput::Elements((vi.grid().len() * 2) as u64));
    g.bench_function("mountain_car_500x250_successors", |b| {
        b.iter(|| vi.successors(d.task(), &model))
    });

    // Cart-pole: trilinear backups on the 50 x 30 x 30 grid.
    let cp = CartPoleDomain::new(CartPoleConfig::default()).unwrap();
    let cvi = ValueIteration::new(cp.grid(), cp.task()).unwrap();
    let unit = [1.0, 1.0, 1.0];
    let cmodel = Bound {
        class: cp.model_class(),
        theta: &unit,
    };
    let csucc = cvi.successors(cp.task(), &cmodel).unwrap();
    solve_on_each_thread_count(
        &mut g,
        "cart_pole_50x30x30_T500_solve",
        &cvi,
        cp.task(),
        &csucc,
    );
    g.finish();
}

criterion_group!(benches, planning);
criterion_main!(benches);
