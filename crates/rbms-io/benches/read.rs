//! Reading a dataset file: 2500 mountain-car episodes (about a million
//! transitions, 100 MB of CSV) parsed from memory, on every core and, as
//! the reference in the same run, on one thread (the batched reader's
//! blocks parsed one after another).

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::Domain;

fn read(c: &mut Criterion) {
    let domain = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        ..Default::default()
    })
    .unwrap();
    let data = domain.simulator().unwrap().collect(2500, 1).unwrap();
    let task = domain.task();
    let dir = std::env::temp_dir().join(format!("rbms-read-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("data.csv");
    rbms_io::dataset_file::write(&file, task, &data).unwrap();
    let bytes = std::fs::read(&file).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();

    let mut group = c.benchmark_group("read");
    group.sample_size(10);
    group.throughput(Throughput::Elements(data.len() as u64));
    let parse = || rbms_io::dataset_file::parse(Path::new("data.csv"), &bytes[..], task).unwrap();
    assert_eq!(parse(), data, "the file reads back as written");
    group.bench_function("mountain_car_2500_episodes", |b| b.iter(parse));
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    group.bench_function("mountain_car_2500_episodes_one_thread", |b| {
        b.iter(|| one_thread.install(parse))
    });
    group.finish();
}

criterion_group!(benches, read);
criterion_main!(benches);
