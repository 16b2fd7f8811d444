//! RBMS: never worse than its ML start under its own objective, and the
//! same result for any number of threads.

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::method::{evaluate, fit, FitReport, Method, MethodSettings, RbmsSettings};
use rbms_core::monitor::SILENT;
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
            // The search itself: its trace holds only comparable estimates
            // (a coarsened search's is tested on its own below).
            coarsen: 1,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    }
}

#[test]
fn rbms_is_never_below_its_ml_start_and_is_thread_count_independent() {
    let d = small_domain();
    let data = d.simulator().unwrap().collect(300, 2).unwrap();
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
        let data = d.simulator().unwrap().collect(300, seed).unwrap();
        let true_return = |method| {
            let f = fit(&d, method, &data, &settings, seed, &|_| {}).unwrap();
            evaluate(&d, &f.model.plan(&d).unwrap(), 20, seed, SILENT).unwrap()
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

/// Gradient ascent widens its probes to leave a plateau only from the
/// first start (ML): on mountain car the ML start sits on the plateau of
/// models whose car never reaches the goal and widening finds its edge,
/// while a random restart on a plateau is given up after one ring of
/// probes (the executor tells the strategy which start it climbs).
#[test]
fn only_the_ml_start_widens_its_probes_on_a_plateau() {
    // On the coarser test grid ML's own plan already reaches the goal.
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        grid_x: 250,
        grid_v: 125,
        ..Default::default()
    })
    .unwrap();
    let data = d.simulator().unwrap().collect(300, 2).unwrap();
    let s = MethodSettings {
        rbms: RbmsSettings {
            search: Some(SearchKind::Gradient),
            restarts: 6,
            budget: 300,
            // The climbs on this grid, not on a coarsened one.
            coarsen: 1,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    };
    let f = fit(&d, Method::Rbms, &data, &s, 3, &|_| {}).unwrap();
    let FitReport::Rbms(r) = &f.report else {
        panic!("an RBMS report")
    };
    let ring = 1 + 2 * d.model_class().params().len();
    let climbs: Vec<Vec<f64>> = (0..=6)
        .map(|start| {
            r.trace
                .iter()
                .filter(|t| t.start == start)
                .map(|t| t.value.unwrap_or(f64::NEG_INFINITY))
                .collect()
        })
        .collect();
    let flat = |c: &[f64]| c.len() >= ring && c[..ring].iter().all(|&v| v == c[0]);
    assert!(
        flat(&climbs[0]),
        "the ML start is on a plateau: {:?}",
        climbs[0]
    );
    assert!(
        climbs[0].iter().any(|&v| v > climbs[0][0]),
        "widening leads the ML start off its plateau: {:?}",
        climbs[0]
    );
    let flat_restarts: Vec<&Vec<f64>> = climbs[1..].iter().filter(|c| flat(c)).collect();
    assert!(!flat_restarts.is_empty(), "some restart lands on a plateau");
    for c in flat_restarts {
        assert_eq!(
            c.len(),
            ring,
            "a restart on a plateau stops after one ring: {c:?}"
        );
    }
}

/// The search climbs every start ahead, side by side, before charging the
/// climbs in start order; that is exact because a point computed ahead is
/// charged as if it were computed when a charged climb asks for it. Held
/// here with the budget binding and not: an objective warmed with every
/// point of an earlier search (and points off its path) gives the same
/// best point, trace and evaluation count as a cold one.
#[test]
fn points_computed_ahead_are_charged_as_if_computed_when_asked() {
    use rbms_core::mfmc::{Exhaustion, MfmcConfig, MfmcEstimator, MfmcIndex};
    use rbms_core::planner::ValueIteration;
    use rbms_core::search::{Rbms, RbmsConfig, RbmsObjective};

    let d = small_domain();
    let data = d.simulator().unwrap().collect(200, 4).unwrap();
    let task = d.task();
    let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
    let config = MfmcConfig {
        on_exhausted: Exhaustion::Pessimistic,
        ..MfmcConfig::default()
    };
    let estimator = MfmcEstimator::new(task, &data, &index, config).unwrap();
    let planner = ValueIteration::new(d.grid(), task).unwrap();
    let strategy = SearchKind::Gradient.strategy();
    let first = [-0.006, 3.1];
    for budget in [14, 120] {
        let search = |objective: &RbmsObjective| {
            Rbms {
                objective,
                strategy: strategy.as_ref(),
                config: RbmsConfig {
                    restarts: 3,
                    budget,
                    seed: 5,
                },
            }
            .run(&first, SILENT)
            .unwrap()
        };
        let cold = RbmsObjective::new(task, d.model_class(), &planner, &estimator);
        let alone = search(&cold);
        assert!(alone.evaluations <= budget);
        let warm = RbmsObjective::new(task, d.model_class(), &planner, &estimator);
        let mut ahead: Vec<Vec<f64>> = alone.trace.iter().map(|t| t.theta.clone()).collect();
        ahead.push(vec![-0.02, 1.5]);
        let (_, computed) = warm.evaluate_ahead(&ahead);
        assert!(computed > alone.evaluations.min(budget) / 2);
        assert!(
            ahead.iter().all(|t| !warm.is_charged(t)),
            "ahead is not charged"
        );
        assert_eq!(search(&warm), alone, "budget {budget}");
    }
}

/// A coarsened search climbs on a grid with 4 times fewer cells per axis,
/// then judges ML's fit and its answer on the domain's grid, so every
/// number it compares and reports is the domain's grid's: the answer's `J`
/// is the MFMC estimate of its plan on the domain's grid, and ML's is
/// ML's there. It keeps the paper's claim (RBMS's policy reaches the goal
/// where ML's never does) and gives the same result on 1 and 2 threads.
#[test]
fn a_coarsened_search_is_judged_on_the_domains_grid_and_still_beats_ml() {
    use rbms_core::method::Model;
    use rbms_core::mfmc::{MfmcEstimator, MfmcIndex};

    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        grid_x: 240,
        grid_v: 120,
        ..Default::default()
    })
    .unwrap();
    let s = MethodSettings {
        rbms: RbmsSettings {
            budget: 16,
            restarts: 1,
            coarsen: 4,
            refine_budget: 8,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    };
    let seed = 2;
    let data = d.simulator().unwrap().collect(300, seed).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| fit(&d, Method::Rbms, &data, &s, seed, &|_| {}).unwrap())
    };
    let (coarsened, two) = (run(1), run(2));
    assert_eq!(coarsened.model, two.model, "1 and 2 threads differ");
    let FitReport::Rbms(r) = &coarsened.report else {
        panic!("an RBMS report")
    };
    let refine_start = s.rbms.restarts + 1;
    // Progress continues from the coarse stage into the refinement (on
    // one thread, where reports arrive in order).
    let heard = std::sync::Mutex::new(Vec::new());
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    one_thread.install(|| {
        fit(&d, Method::Rbms, &data, &s, seed, &|done| {
            heard.lock().unwrap().push(done)
        })
        .unwrap()
    });
    let heard = heard.into_inner().unwrap();
    assert!(
        heard.windows(2).all(|w| w[0] <= w[1]),
        "progress went back: {heard:?}"
    );
    assert!(*heard.last().unwrap() >= r.evaluations);
    let ml_fit = fit(&d, Method::Ml, &data, &s, seed, &|_| {}).unwrap();
    let ml_model = ml_fit.model;
    let ml_theta = named(d.model_class(), ml_model.theta().unwrap());
    let refined: Vec<_> = r.trace.iter().filter(|t| t.start == refine_start).collect();
    assert!(
        r.trace.iter().any(|t| t.start < refine_start),
        "a coarse stage ran"
    );
    assert!(refined.len() >= 2, "ML and the coarse answer refined");
    assert_eq!(refined[0].theta, ml_theta, "ML is judged first");
    let mut distinct_refined: Vec<&_> = Vec::new();
    for t in &refined {
        if !distinct_refined.contains(&&t.theta) {
            distinct_refined.push(&t.theta);
        }
    }
    assert!(distinct_refined.len() <= s.rbms.refine_budget);
    assert!(
        r.evaluations <= s.rbms.budget + s.rbms.refine_budget && r.evaluations > s.rbms.budget / 2,
        "{} evaluations",
        r.evaluations
    );

    // Judge the answer and ML on the domain's grid as the search's
    // objective does.
    let task = d.task();
    let index = MfmcIndex::new(&data, task, d.distance()).unwrap();
    let mfmc = MfmcEstimator::new(task, &data, &index, s.rbms.mfmc_config(seed)).unwrap();
    let on_domain_grid =
        |model: &Model| mfmc.estimate(&model.plan(&d).unwrap()).unwrap().mean_return;
    assert_eq!(r.value_ml, Some(on_domain_grid(&ml_model)));
    assert_eq!(r.value, Some(on_domain_grid(&coarsened.model)));
    assert!(r.value >= r.value_ml);

    let ml = evaluate(&d, &ml_model.plan(&d).unwrap(), 20, seed, SILENT).unwrap();
    let rbms = evaluate(&d, &coarsened.model.plan(&d).unwrap(), 20, seed, SILENT).unwrap();
    assert_eq!(ml.mean_return, -500.0, "ML's policy never reaches the goal");
    assert!(
        rbms.mean_return > ml.mean_return + 250.0,
        "coarsened RBMS {} +- {} against ML {}",
        rbms.mean_return,
        rbms.standard_error,
        ml.mean_return
    );
}

/// A grid with no axis above the coarsening floor (here 16 x 12 nodes) is
/// not coarsened: `coarsen = 4` would plan on 5 x 4 nodes, too few to
/// represent the policy, so the search is the uncoarsened one, bit for bit
/// (the same answer, estimate and trace, with no refinement stage).
#[test]
fn a_grid_at_the_coarsening_floor_is_searched_as_it_is() {
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        grid_x: 16,
        grid_v: 12,
        ..Default::default()
    })
    .unwrap();
    let seed = 3;
    let data = d.simulator().unwrap().collect(100, seed).unwrap();
    let with = |coarsen| {
        let s = MethodSettings {
            rbms: RbmsSettings {
                budget: 16,
                restarts: 1,
                coarsen,
                ..RbmsSettings::default()
            },
            ..MethodSettings::default()
        };
        let f = fit(&d, Method::Rbms, &data, &s, seed, &|_| {}).unwrap();
        let FitReport::Rbms(r) = f.report else {
            panic!("an RBMS report")
        };
        (f.model, r.value, r.evaluations, r.trace)
    };
    assert_eq!(with(4), with(1));
}
