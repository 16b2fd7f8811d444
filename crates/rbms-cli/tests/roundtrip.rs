//! Every report a model file holds reads back into the same value: a
//! property test over generated reports with infinite numbers (`alpha_pT`
//! and the margin `2 C alpha_pT` are infinite when a pool holds fewer than
//! `p T` transitions), extreme finite ones (subnormals, the largest
//! double, negative zero) and empty traces, written by `ModelFile::write`
//! and read by `ModelFile::read`. With serde_json's default encoding of a
//! non-finite number (`null`) the infinite margin does not read at all
//! and an infinite `Option` reads back as `None`, so this test fails.

use std::collections::BTreeMap;

use proptest::prelude::*;
use rbms_core::lack_of_fit::{FitVerdict, LackOfFit};
use rbms_core::method::{
    Acceptance, Finalist, FitReport, Method, MlReport, RbmsReport, SearchPoint, Selection,
    TabularReport,
};
use rbms_core::mfmc::MfmcEstimate;
use rbms_core::search::SearchKind;
use rbms_core::tabular::Unvisited;
use rbms_core::task::Named;
use rbms_io::model_file::{DataSource, FitSection, ModelFile, FORMAT};

/// Any float but NaN (NaN is never equal to itself, and no report holds
/// one): ordinary values, infinities and the edges of the format.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1e6..1e6f64,
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(5e-324),
        1 => Just(-0.0),
        1 => Just(0.0),
        1 => any::<f64>().prop_filter("not NaN", |x| !x.is_nan()),
    ]
}

fn maybe_number() -> impl Strategy<Value = Option<f64>> {
    prop::option::of(number())
}

/// Parameters are finite (a model file's parameters are checked against
/// their box on read).
fn named() -> impl Strategy<Value = Named> {
    prop::collection::btree_map("theta[0-9]", -1e3..1e3f64, 0..3)
}

fn estimate() -> impl Strategy<Value = MfmcEstimate> {
    (
        number(),
        number(),
        prop::collection::vec(number(), 0..4),
        number(),
        number(),
        0..1000usize,
        0..10usize,
    )
        .prop_map(
            |(mean, se, returns, mean_d, max_d, used, exhausted)| MfmcEstimate {
                mean_return: mean,
                standard_error: se,
                returns,
                mean_match_distance: mean_d,
                max_match_distance: max_d,
                transitions_used: used,
                exhausted_episodes: exhausted,
                trace: Vec::new(),
            },
        )
}

fn selection() -> impl Strategy<Value = Selection> {
    (
        prop_oneof![
            Just(Acceptance::Always),
            Just(Acceptance::Margin),
            Just(Acceptance::Confident),
            Just(Acceptance::Guarded)
        ],
        named(),
        (maybe_number(), maybe_number(), number()),
        (maybe_number(), maybe_number(), maybe_number()),
        (
            prop::option::of(0..100usize),
            prop::option::of(0..100usize),
            prop::option::of(0..100usize),
        ),
        any::<bool>(),
        ".{0,12}",
        (
            maybe_number(),
            maybe_number(),
            prop::option::of(0..100usize),
        ),
    )
        .prop_map(
            |(
                rule,
                candidate,
                (value, alpha_pt, margin),
                (mean, lower, confidence),
                counts,
                accepted,
                reason,
                (corrected_mean, corrected_lower, corrected_resamples),
            )| {
                Selection {
                    rule,
                    candidate,
                    candidate_value: value,
                    alpha_pt,
                    margin,
                    improvement_mean: mean,
                    improvement_lower_bound: lower,
                    resamples: counts.0,
                    confidence,
                    smallest_pool: counts.1,
                    full_horizon_need: counts.2,
                    corrected_improvement_mean: corrected_mean,
                    corrected_improvement_lower_bound: corrected_lower,
                    corrected_resamples,
                    accepted,
                    reason,
                }
            },
        )
}

/// Parameters by name at finite fitted values (they lie in a box).
fn fitted_values() -> impl Strategy<Value = BTreeMap<String, f64>> {
    prop::collection::btree_map("[a-z]{1,6}", -1e6..1e6f64, 0..3)
}

fn rbms_report() -> impl Strategy<Value = RbmsReport> {
    (
        (
            maybe_number(),
            maybe_number(),
            named(),
            number(),
            fitted_values(),
        ),
        (
            prop_oneof![Just(SearchKind::Gradient), Just(SearchKind::Compass)],
            0..5usize,
            0..500usize,
            0..500usize,
            0..50usize,
            1..50usize,
        ),
        (
            any::<u64>(),
            prop::option::of(estimate()),
            any::<u64>(),
            maybe_number(),
        ),
        prop::collection::vec(
            (0..4usize, named(), maybe_number()).prop_map(|(start, theta, value)| SearchPoint {
                start,
                theta,
                value,
            }),
            0..4,
        ),
        prop::option::of(selection()),
        prop::collection::vec(
            (named(), number(), maybe_number()).prop_map(|(theta, search, fin)| Finalist {
                theta,
                search_value: search,
                final_value: fin,
            }),
            0..3,
        ),
        (
            prop::option::of(lack_of_fit()),
            maybe_number(),
            maybe_number(),
        ),
    )
        .prop_map(
            |(
                (value, value_ml, ml_parameters, ml_mse, ml_undetermined),
                (search, restarts, budget, evaluations, failed_evaluations, episodes_p),
                (mfmc_seed, mfmc, seed, wall_seconds),
                trace,
                selection,
                finalists,
                (lack_of_fit, value_corrected, value_ml_corrected),
            )| RbmsReport {
                value,
                value_ml,
                ml_parameters,
                ml_mse,
                ml_undetermined,
                search,
                restarts,
                budget,
                evaluations,
                failed_evaluations,
                episodes_p,
                mfmc_seed,
                mfmc,
                seed,
                wall_seconds,
                trace,
                selection,
                finalists,
                lack_of_fit,
                value_corrected,
                value_ml_corrected,
            },
        )
}

/// A lack-of-fit test, with infinite ratios (a zero noise floor under a
/// non-zero residual) among its edge values.
fn lack_of_fit() -> impl Strategy<Value = LackOfFit> {
    (
        prop_oneof![
            Just(FitVerdict::Exact),
            Just(FitVerdict::NoiseFloor),
            Just(FitVerdict::Misspecified)
        ],
        prop::collection::vec(number(), 0..4),
        prop::collection::vec(number(), 0..4),
        (number(), number()),
        0..1000usize,
    )
        .prop_map(
            |(verdict, ratio, lower_bound, (distance, confidence), pairs)| LackOfFit {
                verdict,
                residual_rms: ratio.iter().map(|r| r.abs()).collect(),
                noise_floor_rms: lower_bound.iter().map(|r| r.abs()).collect(),
                ratio,
                lower_bound,
                pairs,
                mean_pair_distance: distance,
                confidence,
            },
        )
}

fn report() -> impl Strategy<Value = FitReport> {
    prop_oneof![
        rbms_report().prop_map(|r| FitReport::Rbms(Box::new(r))),
        (
            number(),
            0..1000usize,
            prop::collection::vec(number(), 0..4),
            any::<u64>(),
            fitted_values(),
        )
            .prop_map(|(mse, transitions, residual_scales, seed, undetermined)| {
                FitReport::Ml(MlReport {
                    mse,
                    transitions,
                    residual_scales,
                    starts: 3,
                    seed,
                    undetermined,
                })
            }),
        (0..100usize, maybe_number()).prop_map(|(pairs, secs)| FitReport::Tabular(TabularReport {
            unvisited: Unvisited::Pessimistic,
            visited_pairs: pairs,
            entries: pairs * 2,
            memory_bytes: pairs * 16,
            fit_seconds: secs,
        })),
    ]
    // No `TrueModel`: nothing is fitted, so no model file is written for it.
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn model_files_read_back_into_the_same_report(report in report()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        let file = ModelFile {
            format: FORMAT.into(),
            domain: "mountain-car".into(),
            domain_config: Default::default(),
            model_class: "standard-mountain-car".into(),
            parameters: BTreeMap::from([("theta1".to_string(), -0.0025)]),
            method: Method::Rbms,
            fit: FitSection { report, data_hash: None },
            data: DataSource { path: "d.csv".into(), transitions: 1, episodes: 1 },
        };
        file.write(&path).unwrap();
        let back = ModelFile::read(&path)
            .map_err(|e| {
                let cause = std::error::Error::source(&e).map(|c| c.to_string());
                format!("{e} ({cause:?}): {}", std::fs::read_to_string(&path).unwrap())
            })
            .unwrap();
        prop_assert_eq!(back, file);
    }
}
