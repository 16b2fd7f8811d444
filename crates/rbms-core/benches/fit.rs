//! ML fit throughput in transitions fitted per second: mountain car with
//! `c = 0.005` on 2500 random-policy episodes (about one million
//! transitions), the default fit (6 starts screened on 50,000 transitions,
//! the best refined on all of them), on one thread and on all threads.
//! The unit of a fit's work, one pass of the model class's predictions
//! over every transition, is timed beside it on one thread, so a fit's
//! cost reads as a number of passes measured under the same load; the
//! residual evaluations each start used are printed.

mod common;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rbms_core::fit::MlFit;
use rbms_core::monitor::SILENT;
use rbms_core::task::DEFAULT_BATCH_ROWS;
use rbms_core::Domain;

fn fit(c: &mut Criterion) {
    let (d, data) = common::mountain_car_with_data(2500);
    let class = d.model_class();
    let fit = MlFit::default();
    let result = fit.fit(class, &data, SILENT).unwrap();
    eprintln!(
        "theta_ML = {:?}; residual evaluations per start: {:?}",
        result.theta,
        result
            .starts
            .iter()
            .map(|s| s.evaluations)
            .collect::<Vec<_>>()
    );

    let mut g = c.benchmark_group("fit");
    g.sample_size(10);
    g.throughput(Throughput::Elements(data.len() as u64));
    for threads in [1, rayon::current_num_threads()] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        g.bench_function(
            format!("ml_mountain_car_2500_episodes/{threads}_threads"),
            |b| b.iter(|| pool.install(|| fit.fit(class, &data, SILENT).unwrap())),
        );
    }
    // One pass of predictions over the data, in the fit's block size.
    let dim = data.dim();
    let mut next = vec![0.0; data.len() * dim];
    g.bench_function("prediction_pass_mountain_car_2500_episodes/1_thread", |b| {
        b.iter(|| {
            for (rows, out) in next.chunks_mut(dim * DEFAULT_BATCH_ROWS).enumerate() {
                let first = rows * DEFAULT_BATCH_ROWS;
                let count = out.len() / dim;
                let actions: Vec<usize> = (first..first + count).map(|i| data.action(i)).collect();
                class.predict_batch(
                    &result.theta,
                    &data.states()[first * dim..(first + count) * dim],
                    &actions,
                    out,
                );
            }
        })
    });
    g.finish();
}

criterion_group!(benches, fit);
criterion_main!(benches);
