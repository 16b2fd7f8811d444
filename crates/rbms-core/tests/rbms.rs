//! RBMS: never worse than its ML start under its own objective, and the
//! same result for any number of threads.

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::method::{fit, FitReport, Method, MethodSettings, RbmsSettings};
use rbms_core::search::SearchKind;
use rbms_core::task::named;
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

fn settings(search: SearchKind) -> MethodSettings {
    MethodSettings {
        rbms: RbmsSettings {
            search,
            restarts: 2,
            budget: 24,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    }
}

#[test]
fn rbms_is_never_below_its_ml_start_and_is_thread_count_independent() {
    let d = small_domain();
    let data = d.simulator().unwrap().collect(300, 2);
    for search in SearchKind::ALL {
        let s = settings(search);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| fit(&d, Method::Rbms, &data, &s, 9, &|_| {}).unwrap())
        };
        let one = run(1);
        let two = run(2);
        let FitReport::Rbms(r) = &one.report else {
            panic!("an RBMS report")
        };
        assert!(
            r.evaluations <= 24 && r.evaluations > 1,
            "{}",
            r.evaluations
        );
        let ml = fit(&d, Method::Ml, &data, &s, 9, &|_| {}).unwrap();
        assert_eq!(
            r.ml_parameters,
            named(d.model_class(), ml.model.theta().unwrap()),
            "the first start is the ML fit"
        );
        assert!(r.value.unwrap() >= r.value_ml.unwrap());
        // The answer is the maximum over the trace, and is in the trace.
        let max = r
            .trace
            .iter()
            .map(|t| t.value.unwrap_or(f64::NEG_INFINITY))
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(r.value, Some(max));
        let best = named(d.model_class(), one.model.theta().unwrap());
        assert!(r.trace.iter().any(|t| t.theta == best));
        assert!(r.trace.iter().any(|t| t.start == 2), "every restart runs");
        assert_eq!(
            one.clone().report.without_timings(),
            two.report.clone().without_timings(),
            "1 and 2 threads differ"
        );
        assert_eq!(one.model, two.model);
    }
}
