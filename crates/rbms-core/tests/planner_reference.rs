//! The planner against its reference kernel (the scalar loop the
//! `planning` bench times it against): bit-identical values for mountain
//! car's true model and a misspecified one, on one thread and on two, so
//! neither the parallel sweep nor the early stop changes a single bit.

#[path = "../benches/reference/mod.rs"]
mod reference;

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::planner::ValueIteration;
use rbms_core::task::Bound;
use rbms_core::Domain;

#[test]
fn planner_values_are_bit_identical_to_the_reference_kernel() {
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        ..Default::default()
    })
    .unwrap();
    let task = d.task();
    let vi = ValueIteration::new(d.grid(), task).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    // The model class at the true system's parameters and at an ML-like fit.
    for theta in [[-0.0025, 3.0], [-0.0073, 3.008]] {
        let model = Bound {
            class: d.model_class(),
            theta: &theta,
        };
        let want = bits(&reference::Reference::new(vi.grid(), task, &model).solve());
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let plan = pool.install(|| vi.plan(task, &model)).unwrap();
            assert_eq!(
                bits(plan.values()),
                want,
                "theta {theta:?}, {threads} threads"
            );
        }
    }
}
