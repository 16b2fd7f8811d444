//! `rbms sensitivity`: random parameter draws over a class's box (and ML's
//! fit), scored by MFMC on a dataset and on the true system; a summary of
//! each score's distribution, their rank correlation, and what it means.

use std::path::Path;

use anyhow::{bail, Result};
use plotters::style::RGBColor;
use rbms_core::domains::registry::Registry;
use rbms_core::domains::Domain;
use rbms_core::lack_of_fit::LackOfFit;
use rbms_core::method::NamedSettings;
use rbms_core::sensitivity::{
    sensitivity, Column, Draw, Judge, Score, SensitivityReport, SensitivitySettings,
};
use rbms_core::task::Named;
use rbms_io::{dataset_file, write_atomically};
use serde::Serialize;

use crate::args::SensitivityArgs;
use crate::plot::{figure_paths, write_histogram, HistogramFigure, HistogramSeries};
use crate::render::{print_json, progress_bar};
use crate::settings;

/// When a poor draw (10 % quantile) gets at least this share of the best
/// draw's true return (from the lowest possible), the parameters hardly
/// matter.
const FLAT_SHARE: f64 = 0.75;
/// Below this rank correlation MFMC is a poor judge of the draws.
const WEAK_CORRELATION: f64 = 0.5;
/// Histogram bins over the return range.
const BINS: usize = 25;

#[derive(Serialize)]
struct ParamOutput<'a> {
    name: &'a str,
    lo: f64,
    hi: f64,
    log_scale: bool,
}

#[derive(Serialize)]
struct DrawOutput {
    parameters: Option<Named>,
    mfmc: Option<Score>,
    corrected_mfmc: Option<Score>,
    true_return: Option<Score>,
    error: Option<String>,
}

#[derive(Serialize)]
struct SensitivityOutput<'a> {
    domain: &'a str,
    class: &'a str,
    policies: bool,
    params: Vec<ParamOutput<'a>>,
    seed: u64,
    rollouts: usize,
    episodes_p: usize,
    return_range: (f64, f64),
    /// The true-system column, when the simulator was used.
    true_system: Option<Column>,
    /// The MFMC column, with data.
    mfmc: Option<Column>,
    /// The model-corrected MFMC column, with data.
    corrected_mfmc: Option<Column>,
    /// The lack-of-fit test of ML's fit, with data.
    lack_of_fit: Option<LackOfFit>,
    /// Spearman's rho between the two columns.
    rank_correlation: Option<f64>,
    failed_draws: usize,
    /// ML's fit, with data.
    ml: Option<DrawOutput>,
    draws: Vec<DrawOutput>,
    /// What the numbers say, in words.
    findings: Vec<String>,
}

fn draw_output(d: &dyn Domain, draw: &Draw) -> Result<DrawOutput> {
    Ok(DrawOutput {
        parameters: draw.model.named_theta(d)?,
        mfmc: draw.mfmc,
        corrected_mfmc: draw.corrected,
        true_return: draw.true_return,
        error: draw.error.clone(),
    })
}

/// Where plain and model-corrected MFMC rate ML's policy this far apart (as
/// a share of the return range), plain MFMC is not to be trusted.
const JUDGES_DISAGREE: f64 = 0.1;

/// The data's trust findings: the lack-of-fit verdict and whether the two
/// MFMC judges agree on ML's policy.
fn trust_findings(report: &SensitivityReport) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(l) = &report.lack_of_fit {
        out.push(format!(
            "ML's fit: {} (residual / noise floor F = {}, lower bound {})",
            l.verdict.describe(),
            join(&l.ratio),
            join(&l.lower_bound)
        ));
    }
    let (lo, hi) = report.return_range;
    if let Some((plain, corrected)) = report
        .ml
        .as_ref()
        .and_then(|m| Some((m.mfmc?.mean, m.corrected?.mean)))
    {
        let share = (plain - corrected).abs() / (hi - lo).max(f64::MIN_POSITIVE);
        out.push(if share > JUDGES_DISAGREE {
            format!(
                "MFMC rates ML's policy {plain:.2} and model-corrected MFMC {corrected:.2} ({:.0} % of the return range apart): the data do not cover where the policy goes, so plain MFMC's estimates are not to be trusted",
                100.0 * share
            )
        } else {
            format!(
                "MFMC and model-corrected MFMC agree on ML's policy ({plain:.2} and {corrected:.2})"
            )
        });
    }
    out
}

fn join(xs: &[f64]) -> String {
    xs.iter()
        .map(|x| format!("{x:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The plain-words reading of the numbers.
fn findings(
    truth: Option<&Column>,
    mfmc: Option<&Column>,
    rho: Option<f64>,
    failed: usize,
) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(t) = truth {
        let share = 100.0 * t.poor_share;
        let best = t.ml.map_or(t.quantiles[6], |m| m.max(t.quantiles[6]));
        if t.quantiles[0] == best {
            let and_ml = if t.ml.is_some() { " and ML's fit" } else { "" };
            out.push(format!(
                "every draw{and_ml} gets the same true return ({best:.2}): these draws cannot tell the parameters apart (try more draws, or a box that holds a working model)"
            ));
        } else if t.poor_share >= FLAT_SHARE {
            out.push(format!(
                "the parameters hardly matter for this task: a poor draw (10 % quantile) gets {share:.0} % of the best draw's true return, so no fit can do much better or worse than another"
            ));
        } else {
            out.push(format!(
                "the parameters matter: a poor draw (10 % quantile) gets {share:.0} % of the best draw's true return"
            ));
        }
        if let (Some(ml), Some(above)) = (t.ml, t.above_ml) {
            out.push(format!(
                "{above} of {} draws plan a policy truly better than ML's ({ml:.2})",
                t.scored
            ));
        }
    }
    match (rho, mfmc) {
        (Some(r), _) if r < WEAK_CORRELATION => out.push(format!(
            "MFMC ranks the draws unlike the true system (rho = {r:.2}): on these data it is a poor judge of this class, so trust RBMS's choice over ML's only under the default `--accept guarded`"
        )),
        (Some(r), _) => out.push(format!(
            "MFMC ranks the draws much as the true system does (rho = {r:.2})"
        )),
        (None, Some(m)) if m.poor_share >= FLAT_SHARE => out.push(
            "MFMC scores the draws nearly alike: the data may not separate them (no true system to check against)".into(),
        ),
        _ => {}
    }
    if failed > 0 {
        out.push(format!(
            "{failed} draws could not be scored (see `error` in --json)"
        ));
    }
    out
}

fn column_line(c: &Column, threshold: Option<f64>) -> String {
    let q: Vec<String> = c.quantiles.iter().map(|v| format!("{v:>9.2}")).collect();
    let at_least = match (threshold, c.at_least) {
        (Some(_), Some((_, f))) => format!(" {:>9.0} %", 100.0 * f),
        _ => String::new(),
    };
    format!(
        "{:<12}{}{:>9.2}{:>8.0} %{at_least}",
        match c.judge {
            Judge::Mfmc => "MFMC",
            Judge::CorrectedMfmc => "corrected",
            Judge::TrueSystem => "true system",
        },
        q.join(""),
        c.mean,
        100.0 * c.poor_share,
    )
}

fn write_csv(path: &Path, d: &dyn Domain, r: &SensitivityReport) -> Result<()> {
    Ok(write_atomically(path, |w| -> Result<()> {
        let mut out = csv::Writer::from_writer(w);
        let mut header = vec!["draw".to_string()];
        header.extend(r.params.iter().map(|p| p.name.clone()));
        header.extend(
            [
                "mfmc",
                "mfmc_se",
                "corrected_mfmc",
                "corrected_mfmc_se",
                "true_return",
                "true_se",
                "error",
            ]
            .map(String::from),
        );
        out.write_record(&header)?;
        let cell = |v: Option<f64>| v.map_or_else(String::new, |v| v.to_string());
        let rows =
            r.ml.iter()
                .map(|m| ("ml".to_string(), m))
                .chain(r.draws.iter().enumerate().map(|(i, m)| (i.to_string(), m)));
        for (label, draw) in rows {
            let mut row = vec![label];
            // ML's row in policy space is a model: its parameters are not
            // the class's, so its parameter cells stay empty.
            let named = draw.model.named_theta(d)?;
            let same_class = named
                .as_ref()
                .is_some_and(|n| r.params.iter().all(|p| n.contains_key(&p.name)));
            row.extend(r.params.iter().map(|p| match (&named, same_class) {
                (Some(n), true) => n[&p.name].to_string(),
                _ => String::new(),
            }));
            row.push(cell(draw.mfmc.map(|s| s.mean)));
            row.push(cell(draw.mfmc.map(|s| s.standard_error)));
            row.push(cell(draw.corrected.map(|s| s.mean)));
            row.push(cell(draw.corrected.map(|s| s.standard_error)));
            row.push(cell(draw.true_return.map(|s| s.mean)));
            row.push(cell(draw.true_return.map(|s| s.standard_error)));
            row.push(draw.error.clone().unwrap_or_default());
            out.write_record(&row)?;
        }
        out.flush()?;
        Ok(())
    })?)
}

fn write_plot(stem: &Path, domain: &str, r: &SensitivityReport) -> Result<()> {
    let series = [
        (Judge::TrueSystem, "true system", RGBColor(200, 60, 0)),
        (Judge::Mfmc, "MFMC", RGBColor(0, 110, 200)),
    ]
    .into_iter()
    .filter_map(|(judge, label, colour)| {
        let values: Vec<f64> = r
            .draws
            .iter()
            .filter_map(|d| d.score(judge).map(|s| s.mean))
            .collect();
        (!values.is_empty()).then(|| HistogramSeries {
            label: format!("draws, {label}"),
            colour,
            values,
            marker: r
                .ml
                .as_ref()
                .and_then(|m| m.score(judge))
                .map(|s| (format!("ML's fit, {label}"), s.mean)),
        })
    })
    .collect();
    let fig = HistogramFigure {
        title: format!(
            "{domain}: returns of {} draws of `{}`",
            r.draws.len(),
            r.class
        ),
        x_label: "return".into(),
        x_range: r.return_range,
        bins: BINS,
        series,
    };
    write_histogram(&fig, stem)?;
    Ok(())
}

pub fn run(registry: &Registry, a: SensitivityArgs) -> Result<()> {
    let built = match &a.data {
        Some(path) => settings::build_for_data(registry, &a.domain, path)?,
        None => settings::build(registry, &a.domain)?,
    };
    let d = built.domain.as_ref();
    let inputs: Vec<_> = a.data.iter().map(|p| ("--data", p.as_path())).collect();
    let plots: Vec<_> = a.plot.iter().flat_map(|stem| figure_paths(stem)).collect();
    let outputs: Vec<_> = a
        .csv
        .iter()
        .map(|p| ("--csv", p.as_path()))
        .chain(plots.iter().map(|p| ("--plot", p.as_path())))
        .collect();
    super::check_outputs(&inputs, &outputs)?;
    let settings = SensitivitySettings::from_named(settings::given_flags(&a.settings))?;
    if a.data.is_none() && settings.rollouts == 0 {
        bail!("--rollouts 0 needs --data: nothing else can score the draws");
    }
    let data = a
        .data
        .as_ref()
        .map(|path| dataset_file::read(path, d.task()))
        .transpose()?;
    let bar = progress_bar(
        settings.draws + usize::from(data.is_some()),
        a.quiet || a.output.json,
        "policies",
        "scoring draws",
    );
    let report = sensitivity(d, data.as_ref(), &settings, a.seed, &|done| {
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    let truth = report.column(Judge::TrueSystem, a.threshold);
    let mfmc = report.column(Judge::Mfmc, a.threshold);
    let corrected = report.column(Judge::CorrectedMfmc, a.threshold);
    let rho = report.rank_correlation();
    let failed = report.draws.iter().filter(|d| d.error.is_some()).count();
    if let Some(path) = &a.csv {
        write_csv(path, d, &report)?;
    }
    if let Some(stem) = &a.plot {
        write_plot(stem, d.name(), &report)?;
    }
    let mut findings = findings(truth.as_ref(), mfmc.as_ref(), rho, failed);
    findings.extend(trust_findings(&report));
    if a.output.json {
        return print_json(&SensitivityOutput {
            domain: d.name(),
            class: &report.class,
            policies: settings.policies,
            params: report
                .params
                .iter()
                .map(|p| ParamOutput {
                    name: &p.name,
                    lo: p.lo,
                    hi: p.hi,
                    log_scale: p.log_scale,
                })
                .collect(),
            seed: a.seed,
            rollouts: settings.rollouts,
            episodes_p: settings.episodes_p,
            return_range: report.return_range,
            true_system: truth,
            mfmc,
            corrected_mfmc: corrected,
            lack_of_fit: report.lack_of_fit.clone(),
            rank_correlation: rho,
            failed_draws: failed,
            ml: report.ml.as_ref().map(|m| draw_output(d, m)).transpose()?,
            draws: report
                .draws
                .iter()
                .map(|m| draw_output(d, m))
                .collect::<Result<_>>()?,
            findings,
        });
    }
    println!(
        "{}: {} draws of {} `{}` over its box ({}), seed {}; return range {:.0} to {:.0}",
        d.name(),
        report.draws.len(),
        if settings.policies {
            "policy class"
        } else {
            "model class"
        },
        report.class,
        report
            .params
            .iter()
            .map(|p| format!("{} in [{}, {}]", p.name, p.lo, p.hi))
            .collect::<Vec<_>>()
            .join(", "),
        a.seed,
        report.return_range.0,
        report.return_range.1,
    );
    let threshold_head = a
        .threshold
        .map_or_else(String::new, |t| format!(" {:>11}", format!(">= {t}")));
    println!(
        "{:<12}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}{:>10}{threshold_head}",
        "", "min", "10 %", "25 %", "median", "75 %", "90 %", "max", "mean", "10 %/max"
    );
    for c in truth.iter().chain(mfmc.iter()).chain(corrected.iter()) {
        println!("{}", column_line(c, a.threshold));
    }
    if let Some(ml) = &report.ml {
        let score = |s: Option<Score>| s.map_or_else(|| "-".into(), |s| format!("{:.2}", s.mean));
        println!(
            "ML's fit: true system {}, MFMC {}, model-corrected MFMC {}{}",
            score(ml.true_return),
            score(ml.mfmc),
            score(ml.corrected),
            ml.error
                .as_ref()
                .map_or_else(String::new, |e| format!(" (failed: {e})")),
        );
    }
    for f in &findings {
        println!("- {f}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rbms_core::sensitivity::Judge;

    fn column(judge: Judge, poor_share: f64) -> Column {
        Column {
            judge,
            scored: 8,
            mean: -100.0,
            quantiles: [-200.0, -150.0, -120.0, -100.0, -80.0, -60.0, -50.0],
            poor_share,
            ml: Some(-90.0),
            above_ml: Some(3),
            at_least: None,
        }
    }

    /// The wording switches exactly at the thresholds: a poor draw's share
    /// of `FLAT_SHARE` (75 %) or more "hardly matters", below it "matters";
    /// a rank correlation below `WEAK_CORRELATION` (0.5) is "a poor judge",
    /// from 0.5 up "much as the true system does"; without a true system,
    /// MFMC's own flat column is called out. (Moving either threshold, or
    /// turning `>=` into `>`, fails one of these lines.)
    #[test]
    fn findings_word_the_numbers_at_the_thresholds() {
        let truth = |share| column(Judge::TrueSystem, share);
        let first = |share: f64, rho: f64| findings(Some(&truth(share)), None, Some(rho), 0);
        assert!(first(0.75, 0.9)[0].starts_with("the parameters hardly matter"));
        assert!(first(0.7499, 0.9)[0].starts_with("the parameters matter:"));
        assert!(first(0.75, 0.9)[0].contains("75 %"));
        // Every draw, and ML, at one return: said as such, not "hardly matter".
        let same = Column {
            quantiles: [-500.0; 7],
            ml: Some(-500.0),
            poor_share: 1.0,
            ..truth(1.0)
        };
        assert!(findings(Some(&same), None, None, 0)[0]
            .starts_with("every draw and ML's fit gets the same true return (-500.00)"));
        assert_eq!(
            first(0.2, 0.9)[1],
            "3 of 8 draws plan a policy truly better than ML's (-90.00)"
        );
        assert!(
            first(0.2, 0.4999)[2].contains("a poor judge"),
            "{:?}",
            first(0.2, 0.4999)
        );
        assert!(first(0.2, 0.5)[2]
            .starts_with("MFMC ranks the draws much as the true system does (rho = 0.50)"));
        let mfmc = |share| column(Judge::Mfmc, share);
        assert_eq!(
            findings(None, Some(&mfmc(0.75)), None, 0),
            ["MFMC scores the draws nearly alike: the data may not separate them (no true system to check against)"]
        );
        assert!(findings(None, Some(&mfmc(0.7499)), None, 0).is_empty());
        assert_eq!(
            findings(None, None, None, 2),
            ["2 draws could not be scored (see `error` in --json)"]
        );
    }
}
