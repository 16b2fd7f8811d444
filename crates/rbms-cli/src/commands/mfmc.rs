//! `rbms mfmc`: the MFMC estimate of a model's policy from a dataset, with
//! its bootstrap interval and, against a second model, the paired
//! difference.

use anyhow::Result;
use rbms_core::domains::registry::Registry;
use rbms_core::method::{self, MfmcReport};
use rbms_core::mfmc::MfmcEstimate;
use rbms_core::monitor::SILENT;
use rbms_core::stats::Interval;
use rbms_io::{dataset_file, model_file};
use serde::Serialize;

use crate::args::MfmcCmdArgs;
use crate::render::print_json;
use crate::settings;

#[derive(Serialize)]
struct Estimate<'a> {
    #[serde(flatten)]
    estimate: &'a MfmcEstimate,
    model: &'a str,
    interval: Option<Interval>,
}

#[derive(Serialize)]
struct MfmcOutput<'a> {
    #[serde(flatten)]
    first: Estimate<'a>,
    episodes_p: usize,
    dataset_transitions: usize,
    /// Infinite where an action's pool holds fewer than `p T` transitions:
    /// written `"Infinity"`, as in model files (`null` is "not computed").
    #[serde(
        rename = "sparsity_alpha_pT",
        with = "rbms_core::float_encoding::option"
    )]
    sparsity_alpha_pt: Option<f64>,
    /// `C alpha_pT`, with `--lipschitz`.
    #[serde(with = "rbms_core::float_encoding::option")]
    bias_bound: Option<f64>,
    /// The fewest transitions any action can be matched to, and the `p T`
    /// a full-horizon estimate needs there.
    smallest_pool: usize,
    full_horizon_need: usize,
    /// With `--against`: that model's estimate and the paired difference.
    against: Option<Against<'a>>,
}

#[derive(Serialize)]
struct Against<'a> {
    #[serde(flatten)]
    estimate: Estimate<'a>,
    /// `J(model) - J(against)` on the same start states.
    difference: f64,
    difference_interval: Option<Interval>,
}

fn interval_text(i: Option<Interval>) -> String {
    i.map_or_else(String::new, |i| {
        format!(
            " ({:.0} % interval {:.2} to {:.2})",
            100.0 * i.confidence,
            i.lo,
            i.hi
        )
    })
}

fn line(model: &str, r: &MfmcReport, p: usize, of: usize) -> String {
    let e = &r.estimate;
    format!(
        "{model}: MFMC estimate {:.2} +- {:.2} over p = {p} episodes{}; {} transitions used of {of}; match distance mean {:.4}, max {:.4}{}",
        e.mean_return,
        e.standard_error,
        interval_text(r.interval),
        e.transitions_used,
        e.mean_match_distance,
        e.max_match_distance,
        if e.exhausted_episodes > 0 {
            format!("; {} episodes ran out of data (pessimistic fill)", e.exhausted_episodes)
        } else {
            String::new()
        },
    )
}

pub fn run(registry: &Registry, a: MfmcCmdArgs) -> Result<()> {
    let mfmc_settings = a.mfmc_settings()?;
    let built = settings::build_for_data(registry, &a.domain, &a.data)?;
    let d = built.domain.as_ref();
    let data = dataset_file::read(&a.data, d.task())?;
    let model = model_file::load(&a.model, registry, &built)?;
    let policy = model.plan(d)?;
    let (first, against) = match &a.against {
        None => (
            method::estimate(d, &data, &policy, &mfmc_settings, SILENT)?,
            None,
        ),
        Some(spec) => {
            let other = model_file::load(spec, registry, &built)?;
            let other_policy = other.plan(d)?;
            let c = method::compare(d, &data, &policy, &other_policy, &mfmc_settings, SILENT)?;
            (
                c.first,
                Some((spec.as_str(), c.second, c.difference, c.difference_interval)),
            )
        }
    };
    let out = MfmcOutput {
        first: Estimate {
            estimate: &first.estimate,
            model: &a.model,
            interval: first.interval,
        },
        episodes_p: mfmc_settings.episodes_p,
        dataset_transitions: data.len(),
        sparsity_alpha_pt: first.sparsity_alpha_pt,
        bias_bound: first.bias_bound,
        smallest_pool: first.smallest_pool,
        full_horizon_need: first.full_horizon_need,
        against: against
            .as_ref()
            .map(|(model, r, difference, interval)| Against {
                estimate: Estimate {
                    estimate: &r.estimate,
                    model,
                    interval: r.interval,
                },
                difference: *difference,
                difference_interval: *interval,
            }),
    };
    if a.output.json {
        return print_json(&out);
    }
    let p = out.episodes_p;
    println!(
        "{}{}{}",
        line(&a.model, &first, p, data.len()),
        out.sparsity_alpha_pt
            .map_or_else(String::new, |v| format!("; sparsity alpha_pT ~ {v:.4}")),
        out.bias_bound
            .map_or_else(String::new, |v| format!("; bias bound C alpha_pT ~ {v:.4}")),
    );
    if out.smallest_pool < out.full_horizon_need {
        eprintln!(
            "warning: some action can be matched to only {} logged transitions, fewer than the p T = {} \
             that p episodes of the whole horizon need: the estimate cannot show whether a policy \
             lasts the horizon (the default acceptance rule keeps ML's fit on such data)",
            out.smallest_pool, out.full_horizon_need
        );
    }
    if let Some((model, r, difference, interval)) = &against {
        println!("{}", line(model, r, p, data.len()));
        println!(
            "difference {} - {}: {difference:.2}{}",
            a.model,
            model,
            interval_text(*interval)
        );
    }
    Ok(())
}
