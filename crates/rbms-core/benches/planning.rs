//! Planner throughput in interpolated backups per second: mountain car on
//! its 500 x 250 grid and cart-pole on its 50 x 30 x 30 grid, 2 actions,
//! and the hydrodynamic surrogate on its 7 x 11 x 11 x 11 grid, 21
//! actions (the 4-axis kernel Fig. 5's searches spend their time in), all
//! T = 500 (the paper's settings), on one thread and on all threads.
//! Throughput counts all `T - 1` sweeps of every node; a plan whose
//! values stop changing ends early, and blocks of nodes whose inputs did
//! not change (or all hold one value) are kept or filled, not swept (both
//! exactly), so its figure is an effective rate, and each plan's sweeps
//! and node backups are printed. Mountain car is planned with two models
//! of its class: an ML fit (all 499 sweeps: the kernel's own rate) and the
//! true parameters (the early stop ends it sooner). The ML fit's plan is
//! also timed with the reference kernel (a plain scalar loop of the same
//! plan, `reference/`) in the same run, so the one-thread ratio of the two
//! is measured under the same load. Discretisation (successor computation)
//! is measured separately.

mod reference;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rbms_core::domains::cart_pole::{CartPoleConfig, CartPoleDomain};
use rbms_core::domains::hydro::{HydroConfig, HydroDomain};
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
    let plan = vi.solve(task, successors);
    eprintln!(
        "{name}: {} of {} sweeps, {} of their {} node backups",
        plan.sweeps(),
        vi.horizon() - 1,
        plan.node_backups(),
        plan.sweeps() * vi.grid().len()
    );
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

/// Benchmark the plan of `domain`'s model class at `theta` on its own grid.
fn solve_domain_model(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    domain: &dyn Domain,
    theta: &[f64],
) {
    let vi = ValueIteration::new(domain.grid(), domain.task()).unwrap();
    let model = Bound {
        class: domain.model_class(),
        theta,
    };
    let successors = vi.successors(domain.task(), &model).unwrap();
    solve_on_each_thread_count(g, name, &vi, domain.task(), &successors);
}

fn planning(c: &mut Criterion) {
    let d = MountainCarDomain::new(MountainCarConfig::default()).unwrap();
    let vi = ValueIteration::new(d.grid(), d.task()).unwrap();
    let mut g = c.benchmark_group("planning");
    g.sample_size(10);
    for (name, theta) in [
        ("ml_fit", [-0.0073, 3.008]),
        ("true_params", [-0.0025, 3.0]),
    ] {
        let model = Bound {
            class: d.model_class(),
            theta: &theta,
        };
        let successors = vi.successors(d.task(), &model).unwrap();
        solve_on_each_thread_count(
            &mut g,
            &format!("mountain_car_500x250_T500_solve_{name}"),
            &vi,
            d.task(),
            &successors,
        );
        if name == "ml_fit" {
            let scalar = reference::Reference::new(vi.grid(), d.task(), &model);
            g.bench_function(
                format!("mountain_car_500x250_T500_reference_scalar_{name}/1_threads"),
                |b| b.iter(|| scalar.solve()),
            );
        } else {
            g.throughput(Throughput::Elements((vi.grid().len() * 2) as u64));
            g.bench_function("mountain_car_500x250_successors", |b| {
                b.iter(|| vi.successors(d.task(), &model))
            });
        }
    }

    // Cart-pole: trilinear backups on the 50 x 30 x 30 grid.
    let cp = CartPoleDomain::new(CartPoleConfig::default()).unwrap();
    solve_domain_model(&mut g, "cart_pole_50x30x30_T500_solve", &cp, &[1.0; 3]);

    // The surrogate: 4-axis backups, at its model class's box centre.
    let hy = HydroDomain::new(HydroConfig::default()).unwrap();
    let centre: Vec<f64> = hy
        .model_class()
        .params()
        .iter()
        .map(|p| p.from_unit(0.5))
        .collect();
    solve_domain_model(&mut g, "hydro_7x11x11x11_T500_solve", &hy, &centre);
    g.finish();
}

criterion_group!(benches, planning);
criterion_main!(benches);
