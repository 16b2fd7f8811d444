//! Policy search (`rbms-ps`): RBMS's search and MFMC objective over a
//! directly parameterised policy, with ML's planned model as the baseline.

mod common;

use rbms_core::domains::mountain_car::{MountainCarConfig, MountainCarDomain};
use rbms_core::domains::Domain;
use rbms_core::method::{
    evaluate, fit, Acceptance, FitReport, Method, MethodError, MethodSettings, Model, RbmsSettings,
};
use rbms_core::monitor::SILENT;

fn settings(accept: Acceptance, budget: usize) -> MethodSettings {
    MethodSettings {
        rbms: RbmsSettings {
            accept,
            restarts: 2,
            budget,
            ..RbmsSettings::default()
        },
        ..MethodSettings::default()
    }
}

/// The true return of a fitted model or policy (100 rollouts).
fn true_return(d: &dyn Domain, model: &Model) -> f64 {
    evaluate(d, &model.plan(d).unwrap(), 100, 7, SILENT)
        .unwrap()
        .mean_return
}

#[test]
fn policy_search_reaches_the_goal_on_mountain_car_with_the_rock_where_ml_does_not() {
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        ..Default::default()
    })
    .unwrap();
    let data = d.simulator().unwrap().collect(500, 1).unwrap();
    let ml = fit(
        &d,
        Method::Ml,
        &data,
        &settings(Acceptance::Always, 1),
        1,
        &|_| {},
    )
    .unwrap();
    let ps = fit(
        &d,
        Method::RbmsPs,
        &data,
        &MethodSettings::default(),
        1,
        &|_| {},
    )
    .unwrap();
    let Model::Policy(theta) = &ps.model else {
        panic!(
            "the switching line beats ML with confidence; got {:?}",
            ps.report
        )
    };
    let (ml_return, ps_return) = (true_return(&d, &ml.model), true_return(&d, &ps.model));
    eprintln!("ML {ml_return}, rbms-ps {ps_return} at {theta:?}");
    assert!(ml_return <= -400.0, "ML should miss the goal: {ml_return}");
    assert!(ps_return >= -150.0, "rbms-ps should reach it: {ps_return}");
    let FitReport::Rbms(r) = &ps.report else {
        unreachable!()
    };
    assert!(r.trace.iter().all(|p| p.theta.contains_key("offset")));
    assert_eq!(
        r.search,
        rbms_core::search::SearchKind::Compass,
        "its default"
    );
}

#[test]
fn confident_policy_search_keeps_ml_where_no_policy_is_truly_better() {
    let d = common::domain();
    let (mut always, mut confident) = (0, 0);
    let trials = 10;
    for seed in 0..trials {
        let data = d.simulator().unwrap().collect(60, seed).unwrap();
        let answer = |accept| {
            let s = settings(accept, 16);
            match fit(&d, Method::RbmsPs, &data, &s, seed, &|_| {})
                .unwrap()
                .model
            {
                Model::Policy(_) => 1,
                Model::Parametric(_) => 0,
                m => panic!("rbms-ps answers a policy or ML's model, not {m:?}"),
            }
        };
        always += answer(Acceptance::Always);
        confident += answer(Acceptance::Confident);
    }
    eprintln!("took the policy: always {always}, confident {confident} of {trials}");
    assert_eq!(always, trials, "always answers the search's best policy");
    assert!(
        confident <= 2,
        "confident took a policy {confident} of {trials} times"
    );
}

#[test]
fn policy_search_is_the_same_for_any_thread_count() {
    let d = common::domain();
    let data = d.simulator().unwrap().collect(60, 3).unwrap();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let f = fit(
                    &d,
                    Method::RbmsPs,
                    &data,
                    &settings(Acceptance::Confident, 16),
                    3,
                    &|_| {},
                )
                .unwrap();
                (f.model, f.report.without_timings())
            })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn a_domain_without_a_policy_class_cannot_run_policy_search() {
    let mut d = common::domain();
    d.policies = None;
    let data = d.simulator().unwrap().collect(10, 1).unwrap();
    let err = fit(
        &d,
        Method::RbmsPs,
        &data,
        &MethodSettings::default(),
        1,
        &|_| {},
    )
    .unwrap_err();
    assert_eq!(err, MethodError::NoPolicyClass("inert".into()));
    assert!(err.to_string().contains("no policy class"), "{err}");
    let Err(err) = Model::Policy(vec![0.0]).plan(&d) else {
        panic!("a policy model needs the policy class")
    };
    assert_eq!(err, MethodError::NoPolicyClass("inert".into()));
}

#[test]
fn a_job_names_a_policys_parameters_by_the_policy_class() {
    use rbms_core::experiment::{run_job, JobSettings};
    use rbms_core::method::Learner;
    let d = common::domain();
    let data = d.simulator().unwrap().collect(30, 2).unwrap();
    let settings = JobSettings {
        rollouts: 5,
        methods: settings(Acceptance::Always, 8),
    };
    let policy = run_job(
        &Learner::new(&d, &data),
        Method::RbmsPs,
        2,
        &settings,
        &|_| {},
    )
    .unwrap();
    let names: Vec<_> = policy.theta.unwrap().into_keys().collect();
    assert_eq!(names, ["threshold"]);
    let model = run_job(&Learner::new(&d, &data), Method::Ml, 2, &settings, &|_| {}).unwrap();
    let names: Vec<_> = model.theta.unwrap().into_keys().collect();
    assert_eq!(names, ["gain"]);
}

/// RBMS's report of a fit.
fn rbms_report(f: &rbms_core::Fit) -> &rbms_core::method::RbmsReport {
    let FitReport::Rbms(r) = &f.report else {
        panic!("not an RBMS fit: {:?}", f.report)
    };
    r
}

#[test]
fn finalists_judged_again_on_fresh_start_states_undo_the_winners_curse() {
    // Fig. 3(a)'s seed 10 at c = 0.005: the search's best estimate (-112)
    // is a switching line that truly returns about -255, because its 10
    // start states flatter it; 5 replicates on fresh ones expose it, and
    // the best of the ten finalists there reaches the goal (measured:
    // -117).
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        ..Default::default()
    })
    .unwrap();
    let data = d.simulator().unwrap().collect(2500, 10).unwrap();
    let with = |finalists| {
        let mut s = settings(Acceptance::Always, 200);
        s.rbms.restarts = 4;
        s.rbms.finalists = finalists;
        fit(&d, Method::RbmsPs, &data, &s, 10, &|_| {}).unwrap()
    };
    let (once, again) = (with(Some(1)), with(None));
    let (r1, r10) = (rbms_report(&once), rbms_report(&again));
    assert!(r1.finalists.is_empty(), "one finalist: no second judgement");
    assert_eq!(r10.finalists.len(), 10, "the default judges ten");
    // The finalists are the search's best distinct estimates, best first,
    // and the answer is the one the fresh start states rate highest.
    let search: Vec<f64> = r10.finalists.iter().map(|f| f.search_value).collect();
    assert!(search.windows(2).all(|w| w[0] >= w[1]), "{search:?}");
    assert_eq!(Some(search[0]), r1.value, "the same search either way");
    let best = r10
        .finalists
        .iter()
        .max_by(|a, b| a.final_value.unwrap().total_cmp(&b.final_value.unwrap()))
        .unwrap();
    assert_eq!(r10.value, best.final_value);
    assert_eq!(
        again.model.named_theta(&d).unwrap().as_ref(),
        Some(&best.theta)
    );
    let (plain, judged) = (true_return(&d, &once.model), true_return(&d, &again.model));
    eprintln!("true return: best estimate {plain}, best finalist {judged}");
    assert!(plain <= -200.0, "the curse strikes on this seed: {plain}");
    assert!(judged >= -150.0, "the finalists undo it: {judged}");
}

#[test]
fn model_search_keeps_the_papers_rule_unless_asked_for_finalists() {
    let d = common::domain();
    let data = d.simulator().unwrap().collect(40, 4).unwrap();
    let run = |finalists| {
        let mut s = settings(Acceptance::Always, 12);
        s.rbms.finalists = finalists;
        fit(&d, Method::Rbms, &data, &s, 4, &|_| {}).unwrap()
    };
    let default = run(None);
    assert!(rbms_report(&default).finalists.is_empty());
    let one = run(Some(1));
    assert_eq!(
        (default.model, default.report.without_timings()),
        (one.model, one.report.without_timings()),
        "None is 1 for models"
    );
    let asked = run(Some(3));
    assert_eq!(rbms_report(&asked).finalists.len(), 3);
    // Bad settings name the field.
    let mut s = settings(Acceptance::Always, 12);
    s.rbms.finalists = Some(0);
    let err = fit(&d, Method::Rbms, &data, &s, 4, &|_| {}).unwrap_err();
    assert!(err.to_string().contains("`finalists`"), "{err}");
    s.rbms.finalists = None;
    s.rbms.finalist_replicates = 0;
    let err = fit(&d, Method::Rbms, &data, &s, 4, &|_| {}).unwrap_err();
    assert!(err.to_string().contains("`finalist_replicates`"), "{err}");
}

/// The methods of one experiment group share ML's fit of their data: a
/// second ML job on the same `Learner` makes no prediction at all, and
/// ML's and RBMS's fits through it are those of fresh fits (the sharing is
/// exact); another seed is fitted afresh.
#[test]
fn methods_of_one_group_share_one_ml_fit_exactly() {
    use rbms_core::method::Learner;
    let d = common::domain();
    let data = d.simulator().unwrap().collect(40, 3).unwrap();
    let s = settings(Acceptance::Always, 12);
    let shared = Learner::new(&d, &data);
    let before = d.predictions();
    let ml = shared.fit(Method::Ml, &s, 3, &|_| {}).unwrap();
    assert!(d.predictions() > before, "the first ML job fits");
    let before = d.predictions();
    let again = shared.fit(Method::Ml, &s, 3, &|_| {}).unwrap();
    assert_eq!(d.predictions(), before, "the second ML job refitted");
    assert_eq!(again, ml);
    assert_eq!(fit(&d, Method::Ml, &data, &s, 3, &|_| {}).unwrap(), ml);

    let rbms = shared.fit(Method::Rbms, &s, 3, &|_| {}).unwrap();
    let fresh = fit(&d, Method::Rbms, &data, &s, 3, &|_| {}).unwrap();
    assert_eq!(rbms.model, fresh.model);
    let (FitReport::Rbms(a), FitReport::Rbms(b)) = (&rbms.report, &fresh.report) else {
        panic!("RBMS reports")
    };
    assert_eq!((&a.ml_parameters, &a.trace), (&b.ml_parameters, &b.trace));

    let before = d.predictions();
    shared.fit(Method::Ml, &s, 4, &|_| {}).unwrap();
    assert!(d.predictions() > before, "another seed must be fitted");
}

/// `rbms-safe` runs `rbms`'s search and only judges its answer, so in one
/// group it reuses that search: it then predicts exactly what a fresh
/// `rbms-safe` fit predicts less what a fresh `rbms` fit does (ML's fit and
/// the search), and its fit is the fresh one. `margin` steers the search's
/// steps, so its search is not reused.
#[test]
fn rbms_safe_reuses_its_groups_rbms_search_exactly() {
    use rbms_core::method::Learner;
    let d = common::domain();
    let data = d.simulator().unwrap().collect(40, 3).unwrap();
    let s = settings(Acceptance::Always, 12);
    let counted = |f: &dyn Fn() -> rbms_core::Fit| {
        let before = d.predictions();
        let fitted = f();
        (fitted, d.predictions() - before)
    };
    let (_, fresh_rbms) = counted(&|| fit(&d, Method::Rbms, &data, &s, 3, &|_| {}).unwrap());
    let (fresh, fresh_safe) =
        counted(&|| fit(&d, Method::RbmsSafe, &data, &s, 3, &|_| {}).unwrap());
    let shared = Learner::new(&d, &data);
    shared.fit(Method::Rbms, &s, 3, &|_| {}).unwrap();
    // Again: what an RBMS fit spends besides ML's fit and the search (the
    // lack-of-fit residuals and the model-corrected estimates).
    let (_, besides) = counted(&|| shared.fit(Method::Rbms, &s, 3, &|_| {}).unwrap());
    let (safe, shared_safe) = counted(&|| shared.fit(Method::RbmsSafe, &s, 3, &|_| {}).unwrap());
    assert!(fresh_rbms > besides && shared_safe < fresh_safe);
    // The shared safe fit saves exactly the RBMS fit's ML fit and search.
    assert_eq!(shared_safe, fresh_safe - (fresh_rbms - besides));
    assert_eq!(safe.model, fresh.model);
    let (a, b) = (rbms_report(&safe), rbms_report(&fresh));
    assert_eq!(
        (&a.trace, a.evaluations, &a.selection),
        (&b.trace, b.evaluations, &b.selection)
    );

    // A search depends on the rule only through the gain a step must
    // make: `margin` with C = 0 steps as `always` does and reuses its
    // search exactly; with C > 0 (a positive bias bound) it searches
    // afresh, and only ML's fit is reused.
    for (c, reused) in [(0.0, true), (1.0, false)] {
        let mut always = s.clone();
        always.rbms.lipschitz = Some(c);
        let mut margin = always.clone();
        margin.rbms.accept = Acceptance::Margin;
        let shared = Learner::new(&d, &data);
        let first = shared.fit(Method::Rbms, &always, 3, &|_| {}).unwrap();
        let (through, shared_margin) =
            counted(&|| shared.fit(Method::Rbms, &margin, 3, &|_| {}).unwrap());
        let (fresh, fresh_margin) =
            counted(&|| fit(&d, Method::Rbms, &data, &margin, 3, &|_| {}).unwrap());
        let (_, ml) = counted(&|| fit(&d, Method::Ml, &data, &margin, 3, &|_| {}).unwrap());
        let (through, fresh, first) = (
            rbms_report(&through),
            rbms_report(&fresh),
            rbms_report(&first),
        );
        assert_eq!(
            (&through.trace, &through.selection),
            (&fresh.trace, &fresh.selection),
            "C = {c}"
        );
        if reused {
            assert_eq!(through.trace, first.trace);
            assert!(
                shared_margin < fresh_margin - ml,
                "C = 0: the search ran again"
            );
        } else {
            assert!(through.selection.as_ref().unwrap().margin > 0.0);
            assert_eq!(
                shared_margin,
                fresh_margin - ml,
                "C = 1: the search was reused"
            );
        }
    }
}

/// Counts its calls; says it pays per call, as a Python class does.
struct PaysPerCall<'a> {
    inner: rbms_core::task::BoundPolicy<'a>,
    calls: std::sync::atomic::AtomicUsize,
    rows: std::sync::atomic::AtomicUsize,
}

impl rbms_core::task::Policy for PaysPerCall<'_> {
    fn act(&self, s: &[f64]) -> usize {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.inner.act(s)
    }
    fn act_batch(&self, states: &[f64], actions: &mut [usize]) {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.rows
            .fetch_add(actions.len(), std::sync::atomic::Ordering::Relaxed);
        self.inner.act_batch(states, actions)
    }
    fn batch_rows(&self) -> usize {
        usize::MAX
    }
}

/// A policy that pays per call is asked for its actions a logged episode
/// at a time (and once per start state), not once per step, and only about
/// the episodes the estimate reaches; the estimate is the step-by-step one.
#[test]
fn a_policy_that_pays_per_call_is_asked_once_per_estimate() {
    use rbms_core::method::{estimate, MfmcSettings};
    use rbms_core::task::BoundPolicy;
    use std::sync::atomic::Ordering;
    let d = MountainCarDomain::new(MountainCarConfig {
        rock: 0.005,
        ..MountainCarConfig::default()
    })
    .unwrap();
    let data = d.simulator().unwrap().collect(200, 4).unwrap();
    let class = d.policy_class().unwrap();
    let theta = [-0.5, 0.05];
    let stepwise = BoundPolicy {
        class,
        theta: &theta,
    };
    let batched = PaysPerCall {
        inner: BoundPolicy {
            class,
            theta: &theta,
        },
        calls: 0.into(),
        rows: 0.into(),
    };
    let settings = MfmcSettings {
        episodes_p: 10,
        ..MfmcSettings::default()
    };
    let want = estimate(&d, &data, &stepwise, &settings, SILENT).unwrap();
    let got = estimate(&d, &data, &batched, &settings, SILENT).unwrap();
    assert_eq!(got.estimate, want.estimate);
    assert!(want.estimate.transitions_used > 1000, "long episodes");
    let (calls, rows) = (
        batched.calls.load(Ordering::Relaxed),
        batched.rows.load(Ordering::Relaxed),
    );
    let steps = want.estimate.transitions_used;
    eprintln!(
        "{calls} calls, {rows} rows, {steps} steps, {} transitions",
        data.len()
    );
    assert!(calls * 5 < steps, "{calls} calls for {steps} steps");
    assert!(rows < data.len(), "asked about every logged state: {rows}");
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(60))]
    /// Every built-in policy class reads only what MFMC matches on: a
    /// state dimension the distance ignores never changes an action (else
    /// MFMC acts on an unrelated logged value of it: cart-pole's `x`
    /// feedback made chosen laws return 283 that MFMC rated 457).
    #[test]
    fn built_in_policies_ignore_the_dimensions_mfmc_does_not_match_on(
        unit in proptest::collection::vec(0.0..1.0f64, 8),
        point in proptest::collection::vec(0.0..1.0f64, 8),
        shift in -10.0..10.0f64,
    ) {
        let registry = rbms_core::domains::registry::Registry::builtin();
        let mut no_xdot = rbms_core::domains::registry::Settings::new();
        no_xdot.insert("distance_xdot".into(), false.into());
        let variants = registry
            .names()
            .into_iter()
            .map(|n| (n, Default::default()))
            .chain([("cart-pole", no_xdot)]);
        for (name, settings) in variants {
            let built = registry.build(name, settings).unwrap();
            let d = built.domain.as_ref();
            let Some(class) = d.policy_class() else { continue };
            let theta: Vec<f64> = class.params().iter().zip(&unit).map(|(p, &u)| p.from_unit(u)).collect();
            let space = d.task().state_space();
            let s: Vec<f64> = (0..space.dim())
                .map(|i| space.lo[i] + point[i] * (space.hi[i] - space.lo[i]))
                .collect();
            let weights = d.distance().weights;
            for (i, _) in weights.iter().enumerate().filter(|(_, &w)| w == 0.0) {
                let mut moved = s.clone();
                moved[i] += shift;
                proptest::prop_assert_eq!(
                    class.act(&theta, &s),
                    class.act(&theta, &moved),
                    "{}: dimension {} moved by {}", name, space.names[i], shift
                );
            }
        }
    }
}
