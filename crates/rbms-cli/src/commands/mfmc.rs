//! `rbms mfmc`: the MFMC estimate of a model's policy from a dataset.

use anyhow::Result;
use rbms_core::domains::registry::Registry;
use rbms_core::method;
use rbms_core::mfmc::MfmcEstimate;
use serde::Serialize;

use crate::args::MfmcCmdArgs;
use crate::render::print_json;
use crate::{dataset_file, model_file, settings};

#[derive(Serialize)]
struct MfmcOutput<'a> {
    #[serde(flatten)]
    estimate: &'a MfmcEstimate,
    model: &'a str,
    episodes_p: usize,
    dataset_transitions: usize,
    #[serde(rename = "sparsity_alpha_pT")]
    sparsity_alpha_pt: Option<f64>,
}

pub fn run(registry: &Registry, a: MfmcCmdArgs) -> Result<()> {
    let mfmc_settings = a.mfmc_settings();
    let built = settings::build_for_data(registry, &a.domain, &a.data)?;
    let d = built.domain.as_ref();
    let data = dataset_file::read(&a.data, d.task())?;
    let model = model_file::load(&a.model, registry, &built)?;
    let policy = model.plan(d)?;
    let report = method::estimate(d, &data, &policy, &mfmc_settings)?;
    let e = &report.estimate;
    let out = MfmcOutput {
        estimate: e,
        model: &a.model,
        episodes_p: mfmc_settings.episodes_p,
        dataset_transitions: data.len(),
        sparsity_alpha_pt: report.sparsity_alpha_pt,
    };
    if a.output.json {
        return print_json(&out);
    }
    println!(
        "{}: MFMC estimate {:.2} +- {:.2} over p = {} episodes; {} transitions used of {}; match distance mean {:.4}, max {:.4}{}{}",
        a.model,
        e.mean_return,
        e.standard_error,
        out.episodes_p,
        e.transitions_used,
        data.len(),
        e.mean_match_distance,
        e.max_match_distance,
        if e.exhausted_episodes > 0 {
            format!("; {} episodes ran out of data (pessimistic fill)", e.exhausted_episodes)
        } else {
            String::new()
        },
        out.sparsity_alpha_pt
            .map_or_else(String::new, |v| format!("; sparsity alpha_pT ~ {v:.4}"))
    );
    Ok(())
}
