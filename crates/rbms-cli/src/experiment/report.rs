//! Aggregates stored records into the figure's points (mean and one
//! standard error over seeds) and writes them as CSV and plots.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use rbms_core::stats::mean_and_standard_error;

use super::spec::{ExperimentSpec, Kind, Metric};
use super::store::{Record, Status};
use crate::atomic::write_atomically;
use crate::plot::{
    write_line_figure, write_phase_figure, write_phase_panels, LineFigure, PhaseFigure, Segment,
    Series,
};

/// One point of a figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub x: f64,
    pub method: String,
    pub mean: f64,
    pub standard_error: f64,
    /// Seeds with a result.
    pub seeds: usize,
    /// Seeds whose job failed.
    pub failed: usize,
    /// Mean MFMC estimate over the same seeds (where available).
    pub mfmc_mean: Option<f64>,
    pub mean_wall_seconds: f64,
    /// Mean true return and its standard error over seeds (the same as
    /// `mean` under the return metric; beside the time under Fig. 5's).
    pub true_return: (f64, f64),
}

/// The record's y value under the spec's metric.
fn y_value(spec: &ExperimentSpec, r: &Record) -> Option<f64> {
    match spec.metric {
        Metric::Return => r.true_return,
        Metric::TimeStabilised => {
            let dt = serde_json::from_str::<serde_json::Value>(&r.condition).ok()?
                ["seconds_per_step"]
                .as_f64()?;
            r.mean_steps.map(|s| s * dt)
        }
    }
}

/// Mean and standard error over seeds per (x, method), in method order of
/// the spec, then x.
pub fn aggregate(spec: &ExperimentSpec, records: &[Record]) -> Vec<Point> {
    let mut groups: BTreeMap<(String, u64), Vec<&Record>> = BTreeMap::new();
    for r in records {
        groups
            .entry((r.method.clone(), r.x.to_bits()))
            .or_default()
            .push(r);
    }
    let order = |m: &str| {
        spec.methods
            .iter()
            .position(|n| n == m)
            .unwrap_or(usize::MAX)
    };
    let mut points: Vec<Point> = groups
        .into_iter()
        .map(|((method, xb), rs)| {
            let ok: Vec<f64> = rs.iter().filter_map(|r| y_value(spec, r)).collect();
            let (mean, standard_error) = mean_and_standard_error(&ok);
            let returns: Vec<f64> = rs.iter().filter_map(|r| r.true_return).collect();
            let mfmc: Vec<f64> = rs.iter().filter_map(|r| r.mfmc).collect();
            Point {
                x: f64::from_bits(xb),
                method,
                mean,
                standard_error,
                seeds: ok.len(),
                failed: rs.iter().filter(|r| r.status != Status::Ok).count(),
                mfmc_mean: (!mfmc.is_empty()).then(|| mfmc.iter().sum::<f64>() / mfmc.len() as f64),
                mean_wall_seconds: rs.iter().map(|r| r.wall_seconds).sum::<f64>() / rs.len() as f64,
                true_return: mean_and_standard_error(&returns),
            }
        })
        .collect();
    points.sort_by(|a, b| {
        order(&a.method)
            .cmp(&order(&b.method))
            .then(a.x.total_cmp(&b.x))
    });
    points
}

fn opt(v: Option<f64>) -> String {
    v.filter(|v| v.is_finite())
        .map_or_else(String::new, |v| format!("{v}"))
}

/// Write `<out>/<name>.csv` and the figure; returns the written paths.
pub fn write_report(spec: &ExperimentSpec, records: &[Record], out: &Path) -> Result<Vec<PathBuf>> {
    if records.is_empty() {
        bail!(
            "the store has no records of experiment `{}` for this profile: run it first",
            spec.name
        );
    }
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", out.display()))?;
    let stem = out.join(&spec.name);
    let mut written = Vec::new();
    match spec.kind {
        Kind::Sweep => {
            let points = aggregate(spec, records);
            let csv = stem.with_extension("csv");
            // Under the time metric the returns come too, in columns of
            // their own after the others.
            let timed = spec.metric == Metric::TimeStabilised;
            write_atomically(&csv, |w| {
                writeln!(
                    w,
                    "x,method,{},standard_error,seeds,failed,mfmc_mean,mean_wall_seconds{}",
                    if timed { "mean_seconds" } else { "mean_return" },
                    if timed {
                        ",mean_return,return_standard_error"
                    } else {
                        ""
                    },
                )?;
                for p in &points {
                    write!(
                        w,
                        "{},{},{},{},{},{},{},{}",
                        p.x,
                        p.method,
                        opt(Some(p.mean)),
                        opt(Some(p.standard_error)),
                        p.seeds,
                        p.failed,
                        opt(p.mfmc_mean),
                        p.mean_wall_seconds
                    )?;
                    if timed {
                        let (m, se) = p.true_return;
                        write!(w, ",{},{}", opt(Some(m)), opt(Some(se)))?;
                    }
                    writeln!(w)?;
                }
                Ok(())
            })?;
            written.push(csv);
            let mut series: Vec<Series> = Vec::new();
            for p in &points {
                if series.last().is_none_or(|s| s.method != p.method) {
                    series.push(Series {
                        method: p.method.clone(),
                        points: Vec::new(),
                    });
                }
                series.last_mut().expect("just pushed").points.push((
                    p.x,
                    p.mean,
                    p.standard_error,
                ));
            }
            let fig = LineFigure {
                title: spec.title.clone(),
                x_label: spec.x_label.clone(),
                y_label: spec.y_label.clone(),
                log_x: spec.log_x,
                y_range: spec.y_range.map(|[a, b]| (a, b)),
                series,
            };
            written.extend(write_line_figure(&fig, &stem)?);
        }
        Kind::MfmcTrace => {
            let mut panels = Vec::new();
            // One CSV row per matched transition: the figure's segments,
            // with the distance at which each was matched.
            let mut rows = String::from(
                "data_episodes,seed,artificial_episode,step,x,v,next_x,next_v,match_distance\n",
            );
            for r in records.iter().filter(|r| r.status == Status::Ok) {
                let extra: serde_json::Value =
                    serde_json::from_str(r.extra.as_deref().unwrap_or("null"))?;
                let pair = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap_or(f64::NAN);
                let data_points = extra["data_points"]
                    .as_array()
                    .map(|a| a.iter().map(|p| (pair(p, 0), pair(p, 1))).collect())
                    .unwrap_or_default();
                let mut episodes: Vec<Vec<Segment>> = Vec::new();
                for m in extra["matches"].as_array().into_iter().flatten() {
                    let e = m[0].as_u64().unwrap_or(0) as usize;
                    while episodes.len() <= e {
                        episodes.push(Vec::new());
                    }
                    rows.push_str(&format!(
                        "{},{},{e},{},{},{},{},{},{}\n",
                        r.x,
                        r.seed,
                        episodes[e].len(),
                        pair(m, 1),
                        pair(m, 2),
                        pair(m, 3),
                        pair(m, 4),
                        // Records from before the distance was stored.
                        opt(m.get(5).and_then(|d| d.as_f64())),
                    ));
                    episodes[e].push(((pair(m, 1), pair(m, 2)), (pair(m, 3), pair(m, 4))));
                }
                panels.push(PhaseFigure {
                    title: format!("{} episodes of data (seed {})", r.x, r.seed),
                    x_label: spec.x_label.clone(),
                    y_label: spec.y_label.clone(),
                    data_points,
                    episodes,
                });
            }
            if panels.is_empty() {
                bail!("no successful records of `{}` to plot", spec.name);
            }
            let csv = stem.with_extension("csv");
            write_atomically(&csv, |w| Ok(w.write_all(rows.as_bytes())?))?;
            written.push(csv);
            written.extend(if panels.len() == 1 {
                write_phase_figure(&panels[0], &stem)?
            } else {
                write_phase_panels(&panels, &stem)?
            });
        }
    }
    Ok(written)
}

/// A text table of the points, for the end of a run.
pub fn summary_table(spec: &ExperimentSpec, records: &[Record]) -> String {
    let y = match spec.metric {
        Metric::Return => "return",
        Metric::TimeStabilised => "seconds",
    };
    let mut s = format!(
        "{:>12} {:<12} {:>10} {:>8} {:>6} {:>10}\n",
        spec.x, "method", y, "+- se", "seeds", "mfmc"
    );
    for p in aggregate(spec, records) {
        s.push_str(&format!(
            "{:>12} {:<12} {:>10.1} {:>8.1} {:>6} {:>10}\n",
            p.x,
            p.method,
            p.mean,
            p.standard_error,
            p.seeds,
            p.mfmc_mean
                .map_or_else(|| "-".into(), |m| format!("{m:.1}"))
        ));
    }
    s
}
