//! RBMS: never worse than its ML start under its own objective, and the
//! same result for any number of threads.

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::pipeline::{fit_rbms, RbmsSettings, Strategy};
use rbms_core::rollout::collect;
use rbms_core::search::{CompassSearch, RbmsConfig};
use rbms_core::Domain;

fn small_domain() -> MountainCarDomain {
    // A coarse grid keeps each objective evaluation cheap.
    MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        grid_x: 120,
        grid_v: 60,
        ..Default::default()
    })
    .unwrap()
}

fn settings(strategy: Strategy) -> RbmsSettings {
    RbmsSettings {
        strategy,
        search: RbmsConfig {
            restarts: 2,
            budget: 24,
            seed: 9,
        },
        ..RbmsSettings::default()
    }
}

#[test]
fn rbms_is_never_below_its_ml_start_and_is_thread_count_independent() {
    let d = small_domain();
    let data = collect(d.system(), d.training_starts(), d.behaviour(), 300, 2);
    for strategy in [
        Strategy::Gradient(Default::default()),
        Strategy::Compass(CompassSearch::default()),
    ] {
        let s = settings(strategy);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| fit_rbms(&d, &data, &s, &|_| {}).unwrap())
        };
        let one = run(1);
        let two = run(2);
        let r = &one.search;
        assert!(
            r.evaluations <= 24 && r.evaluations > 1,
            "{}",
            r.evaluations
        );
        assert_eq!(
            r.first_start.theta, one.ml.theta,
            "the first start is the ML fit"
        );
        assert!(r.best.score() >= r.first_start.score());
        // The best is the maximum over the trace, and is in the trace.
        let max = r
            .trace
            .iter()
            .map(|t| t.value.unwrap_or(f64::NEG_INFINITY))
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(r.best.score(), max);
        assert!(r.trace.iter().any(|t| t.theta == r.best.theta));
        assert!(r.trace.iter().any(|t| t.start == 2), "every restart runs");
        assert_eq!(one.search, two.search, "1 and 2 threads differ");
        assert_eq!(one.ml, two.ml);
    }
}
