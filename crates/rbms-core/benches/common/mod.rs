//! Setup shared by the benchmarks: the paper's mountain-car setting.

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::{Dataset, Domain};

/// Mountain car with `c = 0.005` and `episodes` random-policy episodes
/// (2500 give about one million transitions).
pub fn mountain_car_with_data(episodes: usize) -> (MountainCarDomain, Dataset) {
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        ..Default::default()
    })
    .unwrap();
    let data = d.simulator().unwrap().collect(episodes, 1).unwrap();
    (d, data)
}
