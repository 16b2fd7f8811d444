//! Aggregates stored records into the figure's points (mean and one
//! standard error over seeds) and writes them as CSV and plots.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Result};
use rbms_core::stats::mean_and_standard_error;
use rbms_io::write_atomically;

use super::provenance::{self, Run};
use super::spec::{ExperimentSpec, Kind, Metric};
use super::store::{Record, Status};
use crate::plot::{
    with_extension_appended, write_line_figure, write_phase_figure, write_phase_panels, LineFigure,
    PhaseFigure, Segment, Series,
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

/// The CSV's columns: under the time metric the returns come too, in
/// columns of their own after the others.
fn csv_header(spec: &ExperimentSpec) -> Vec<&'static str> {
    let timed = spec.metric == Metric::TimeStabilised;
    let mut h = vec![
        "x",
        "method",
        if timed { "mean_seconds" } else { "mean_return" },
        "standard_error",
        "seeds",
        "failed",
        "mfmc_mean",
        "mean_wall_seconds",
    ];
    if timed {
        h.extend(["mean_return", "return_standard_error"]);
    }
    h
}

/// Write a sweep's points as `<stem>.csv` and its line figure.
fn write_points(spec: &ExperimentSpec, points: &[Point], stem: &Path) -> Result<Vec<PathBuf>> {
    let csv = with_extension_appended(stem, "csv");
    let timed = spec.metric == Metric::TimeStabilised;
    write_atomically(&csv, |w| -> Result<()> {
        writeln!(w, "{}", csv_header(spec).join(","))?;
        for p in points {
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
    let mut written = vec![csv];
    let mut series: Vec<Series> = Vec::new();
    for p in points {
        if series.last().is_none_or(|s| s.method != p.method) {
            series.push(Series {
                method: p.method.clone(),
                points: Vec::new(),
            });
        }
        series
            .last_mut()
            .expect("just pushed")
            .points
            .push((p.x, p.mean, p.standard_error));
    }
    let fig = LineFigure {
        title: spec.title.clone(),
        x_label: spec.x_label.clone(),
        y_label: spec.y_label.clone(),
        log_x: spec.log_x,
        y_range: spec.y_range.map(|[a, b]| (a, b)),
        series,
    };
    written.extend(write_line_figure(&fig, stem)?);
    Ok(written)
}

/// Read the points of a sweep's CSV as `write_points` wrote them, each
/// with its line number. Every problem names the file and the line.
fn read_points(spec: &ExperimentSpec, path: &Path) -> Result<Vec<(Point, u64)>> {
    let context = |line: u64, what: String| anyhow!("{}: line {line}: {what}", path.display());
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(path)
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let expected = csv_header(spec);
    let found = reader
        .headers()
        .map_err(|e| context(1, e.to_string()))?
        .clone();
    if found.iter().ne(expected.iter().copied()) {
        bail!(
            "{}: line 1: expected the header of experiment `{}`'s report `{}`, found `{}`",
            path.display(),
            spec.name,
            expected.join(","),
            found.iter().collect::<Vec<_>>().join(",")
        );
    }
    let timed = spec.metric == Metric::TimeStabilised;
    let mut points = Vec::new();
    for row in reader.records() {
        let row = row.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            context(line, e.to_string())
        })?;
        let line = row.position().map_or(0, |p| p.line());
        let field = |i: usize| row.get(i).unwrap_or("");
        // An empty cell is a value the report had none of (written by `opt`).
        let number = |i: usize| -> Result<f64> {
            match field(i) {
                "" => Ok(f64::NAN),
                v => v
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        context(
                            line,
                            format!("`{}` is not a finite number: `{v}`", expected[i]),
                        )
                    }),
            }
        };
        let count = |i: usize| -> Result<usize> {
            field(i).parse::<usize>().map_err(|_| {
                context(
                    line,
                    format!("`{}` is not a count: `{}`", expected[i], field(i)),
                )
            })
        };
        let method = field(1).to_string();
        if !spec.methods.contains(&method) {
            bail!(context(
                line,
                format!(
                    "method `{method}` is not one of experiment `{}`'s methods ({})",
                    spec.name,
                    spec.methods.join(", ")
                )
            ));
        }
        let x = number(0)?;
        // A report holds only its profile's values: another x is another
        // experiment's CSV (e.g. Fig. 4(a)'s winds read as Fig. 4(b)'s sizes).
        if !spec.profiles.values().any(|p| p.values.contains(&x)) {
            bail!(context(
                line,
                format!(
                    "{} = {} is in none of experiment `{}`'s profiles: is this its CSV?",
                    spec.x,
                    field(0),
                    spec.name
                )
            ));
        }
        let (mean, standard_error) = (number(2)?, number(3)?);
        let mfmc = number(6)?;
        let point = Point {
            x,
            method,
            mean,
            standard_error,
            seeds: count(4)?,
            failed: count(5)?,
            mfmc_mean: (!mfmc.is_nan()).then_some(mfmc),
            mean_wall_seconds: number(7)?,
            true_return: if timed {
                (number(8)?, number(9)?)
            } else {
                (mean, standard_error)
            },
        };
        // A report leaves the mean empty only where every seed failed.
        if point.mean.is_nan() && point.seeds > point.failed {
            bail!(context(
                line,
                format!(
                    "`{}` is empty although {} of its {} seeds succeeded",
                    expected[2],
                    point.seeds - point.failed,
                    point.seeds
                )
            ));
        }
        points.push((point, line));
    }
    Ok(points)
}

/// The header of an MFMC trace's CSV: one row per matched transition.
const TRACE_HEADER: &str =
    "data_episodes,seed,artificial_episode,step,x,v,next_x,next_v,match_distance";

/// The statistics of an MFMC trace, per data size, as the "methods" of its
/// points: how many transitions the episodes matched, and the mean and
/// largest distance of a match (a jump in the phase plot).
pub const TRACE_STATISTICS: [&str; 3] = [
    "matched transitions",
    "mean match distance",
    "largest match distance",
];

/// A trace's statistics per data size (x), read from its CSV; each problem
/// names the file and the line.
fn read_trace_points(path: &Path) -> Result<Vec<Point>> {
    let context = |line: u64, what: String| anyhow!("{}: line {line}: {what}", path.display());
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(path)
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let found = reader.headers().map_err(|e| context(1, e.to_string()))?;
    if found.iter().ne(TRACE_HEADER.split(',')) {
        bail!(
            "{}: line 1: expected an MFMC trace's header `{TRACE_HEADER}`, found `{}`",
            path.display(),
            found.iter().collect::<Vec<_>>().join(",")
        );
    }
    // Per data size: the seeds, and the match distances.
    let mut sizes: BTreeMap<u64, (std::collections::BTreeSet<String>, Vec<f64>)> = BTreeMap::new();
    for row in reader.records() {
        let row = row.map_err(|e| context(e.position().map_or(0, |p| p.line()), e.to_string()))?;
        let line = row.position().map_or(0, |p| p.line());
        let number = |i: usize| -> Result<f64> {
            let v = row.get(i).unwrap_or("");
            v.parse::<f64>().map_err(|_| {
                context(
                    line,
                    format!(
                        "`{}` is not a number: `{v}`",
                        TRACE_HEADER.split(',').nth(i).unwrap_or("")
                    ),
                )
            })
        };
        let x = number(0)?;
        let entry = sizes.entry(x.to_bits()).or_default();
        entry.0.insert(row.get(1).unwrap_or("").to_string());
        // An empty distance: a record from before distances were stored.
        entry.1.push(match row.get(8) {
            Some("") | None => f64::NAN,
            Some(_) => number(8)?,
        });
    }
    let mut points = Vec::new();
    for (name, i) in TRACE_STATISTICS.iter().zip(0..) {
        for (xb, (seeds, distances)) in &sizes {
            let known: Vec<f64> = distances
                .iter()
                .copied()
                .filter(|d| d.is_finite())
                .collect();
            let value = match i {
                0 => distances.len() as f64,
                1 if !known.is_empty() => known.iter().sum::<f64>() / known.len() as f64,
                2 => known.iter().copied().fold(f64::NAN, f64::max),
                _ => f64::NAN,
            };
            points.push(Point {
                x: f64::from_bits(*xb),
                method: name.to_string(),
                mean: value,
                standard_error: f64::NAN,
                seeds: seeds.len(),
                failed: 0,
                mfmc_mean: None,
                mean_wall_seconds: f64::NAN,
                true_return: (f64::NAN, f64::NAN),
            });
        }
    }
    // Statistic by statistic, each by x (the map's order of positive bits).
    Ok(points)
}

/// A report's points read back from its CSV: a sweep's points, or an
/// MFMC trace's statistics per data size ([`TRACE_STATISTICS`]).
pub fn read_report(spec: &ExperimentSpec, path: &Path) -> Result<Vec<Point>> {
    match spec.kind {
        Kind::Sweep => Ok(read_points(spec, path)?
            .into_iter()
            .map(|(p, _)| p)
            .collect()),
        Kind::MfmcTrace => read_trace_points(path),
    }
}

/// Whether two points agree on everything their records determine (not
/// on wall time). NaN, an empty cell, agrees with anything.
fn same_results(a: &Point, b: &Point) -> bool {
    let eq = |u: f64, v: f64| u.is_nan() || v.is_nan() || u == v;
    eq(a.mean, b.mean)
        && eq(a.standard_error, b.standard_error)
        && a.seeds == b.seeds
        && a.failed == b.failed
        && eq(
            a.mfmc_mean.unwrap_or(f64::NAN),
            b.mfmc_mean.unwrap_or(f64::NAN),
        )
        && eq(a.true_return.0, b.true_return.0)
        && eq(a.true_return.1, b.true_return.1)
}

/// The union of several reports' points, in the spec's method order. A
/// point in more than one file (the same records reported twice, e.g. ML
/// beside each method run on its own) must agree; its empty cells are
/// filled from the later files.
pub fn merge_csv_reports(spec: &ExperimentSpec, files: &[PathBuf]) -> Result<Vec<Point>> {
    if spec.kind != Kind::Sweep {
        bail!(
            "experiment `{}` is a trace figure; only a sweep's CSV can be re-plotted",
            spec.name
        );
    }
    let mut merged: BTreeMap<(usize, u64), (Point, String)> = BTreeMap::new();
    let order = |m: &str| spec.methods.iter().position(|n| n == m).expect("checked");
    for path in files {
        for (p, line) in read_points(spec, path)? {
            let at = format!("{}: line {line}", path.display());
            let key = (order(&p.method), p.x.to_bits());
            match merged.get_mut(&key) {
                None => {
                    merged.insert(key, (p, at));
                }
                Some((q, first)) => {
                    if !same_results(q, &p) {
                        bail!(
                            "{at}: ({} = {}, {}) disagrees with {first}: the same point with other results",
                            spec.x,
                            p.x,
                            p.method
                        );
                    }
                    let fill = |u: &mut f64, v: f64| {
                        if u.is_nan() {
                            *u = v
                        }
                    };
                    fill(&mut q.true_return.0, p.true_return.0);
                    fill(&mut q.true_return.1, p.true_return.1);
                    q.mfmc_mean = q.mfmc_mean.or(p.mfmc_mean);
                }
            }
        }
    }
    if merged.is_empty() {
        bail!("the CSV files hold no points");
    }
    // Keys sort by method order, then by x's bits: sort x numerically.
    let mut points: Vec<Point> = merged.into_values().map(|(p, _)| p).collect();
    points.sort_by(|a, b| {
        order(&a.method)
            .cmp(&order(&b.method))
            .then(a.x.total_cmp(&b.x))
    });
    Ok(points)
}

/// Write `<out>/<name>.csv`, the figure and the provenance (`runs`, those
/// of the input CSVs: [`provenance::runs_of`]) of points merged from
/// earlier reports (`merge_csv_reports`); returns the written paths.
pub fn write_merged_report(
    spec: &ExperimentSpec,
    points: &[Point],
    runs: Vec<Run>,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).map_err(|e| anyhow!("cannot create {}: {e}", out.display()))?;
    let mut written = write_points(spec, points, &out.join(&spec.name))?;
    written.push(provenance::write(&written[0], runs)?);
    Ok(written)
}

/// Write `<out>/<name>.csv`, the figure and the provenance of the records
/// (one experiment's profile); returns the written paths, the CSV first.
pub fn write_report(spec: &ExperimentSpec, records: &[Record], out: &Path) -> Result<Vec<PathBuf>> {
    if records.is_empty() {
        bail!(
            "the store has no records of experiment `{}` for this profile: run it first",
            spec.name
        );
    }
    std::fs::create_dir_all(out).map_err(|e| anyhow!("cannot create {}: {e}", out.display()))?;
    let stem = out.join(&spec.name);
    let mut written = Vec::new();
    match spec.kind {
        Kind::Sweep => written.extend(write_points(spec, &aggregate(spec, records), &stem)?),
        Kind::MfmcTrace => {
            let mut panels = Vec::new();
            // One CSV row per matched transition: the figure's segments,
            // with the distance at which each was matched.
            let mut rows = format!("{TRACE_HEADER}\n");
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
            let csv = with_extension_appended(&stem, "csv");
            write_atomically(&csv, |w| w.write_all(rows.as_bytes()))?;
            written.push(csv);
            written.extend(if panels.len() == 1 {
                write_phase_figure(&panels[0], &stem)?
            } else {
                write_phase_panels(&panels, &stem)?
            });
        }
    }
    let run = Run::of_records(&spec.name, &records[0].profile, records);
    written.push(provenance::write(&written[0], vec![run])?);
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
