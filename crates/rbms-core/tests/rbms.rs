//! RBMS: never worse than its ML start under its own objective, and the
//! same result for any number of threads.

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::method::{evaluate, fit, FitReport, Method, MethodSettings, RbmsSettings};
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
            search: Some(search),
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

/// The paper's claim on mountain car, on the true system: with the left
/// valley's data in the set (c = 0.005), ML's policy never reaches the goal
/// while RBMS's, chosen by its MFMC return, does. A coarse grid, 300
/// episodes and a 16-evaluation search keep it to seconds; two data seeds.
#[test]
fn rbms_policy_beats_ml_on_the_true_mountain_car() {
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        grid_x: 150,
        grid_v: 75,
        ..Default::default()
    })
    .unwrap();
    let settings = MethodSettings {
        rbms: RbmsSettings {
            budget: 16,
            restarts: 1,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    };
    for seed in [1, 2] {
        let data = d.simulator().unwrap().collect(300, seed);
        let true_return = |method| {
            let f = fit(&d, method, &data, &settings, seed, &|_| {}).unwrap();
            evaluate(&d, &f.model.plan(&d).unwrap(), 20, seed).unwrap()
        };
        let ml = true_return(Method::Ml);
        let rbms = true_return(Method::Rbms);
        assert_eq!(
            ml.mean_return, -500.0,
            "seed {seed}: ML's policy never reaches the goal"
        );
        assert!(
            rbms.mean_return > ml.mean_return + 250.0,
            "seed {seed}: RBMS {} +- {} against ML {}",
            rbms.mean_return,
            rbms.standard_error,
            ml.mean_return
        );
    }
}
