//! Tables of a report's points, shared by the results page (Markdown) and
//! the HTML report: one row per method (and per method's return under a
//! time metric), one column per x, each cell the mean ± one standard error.

use super::report::Point;
use super::spec::{ExperimentSpec, Kind, Metric};

/// A table of text cells: the header and the rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// As a Markdown table (a `|` in a cell escaped).
    pub fn markdown(&self) -> String {
        let row = |cells: &[String]| {
            let cells: Vec<String> = cells.iter().map(|c| c.replace('|', "\\|")).collect();
            format!("| {} |\n", cells.join(" | "))
        };
        let mut s = row(&self.header);
        s.push_str(&format!("|{}\n", "---|".repeat(self.header.len())));
        for r in &self.rows {
            s.push_str(&row(r));
        }
        s
    }
}

/// What one row of a points table shows.
#[derive(Clone, Debug, PartialEq)]
pub enum RowOf {
    /// A method's points under the experiment's metric.
    Mean(String),
    /// A method's true return, beside the time under the time metric.
    Return(String),
}

/// Decimals of the experiment's y values: a return to 0.1, seconds to
/// 0.01, an MFMC trace's match distances to 0.0001.
pub fn decimals(spec: &ExperimentSpec) -> usize {
    match (spec.kind, spec.metric) {
        (Kind::MfmcTrace, _) => 4,
        (Kind::Sweep, Metric::Return) => 1,
        (Kind::Sweep, Metric::TimeStabilised) => 2,
    }
}

/// `v` to `decimals`, or `-` if it is not finite.
pub fn number(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "-".to_string()
    }
}

/// `mean ± se` to `decimals` (no-break spaces around `±`, so a narrow
/// column never splits a value); a value without a standard error alone
/// (as an integer if it is one, e.g. a count).
pub fn value(mean: f64, standard_error: f64, decimals: usize) -> String {
    if !mean.is_finite() {
        "-".to_string()
    } else if !standard_error.is_finite() {
        number(mean, if mean.fract() == 0.0 { 0 } else { decimals })
    } else {
        format!("{mean:.decimals$}\u{a0}±\u{a0}{standard_error:.decimals$}")
    }
}

/// What x is: the swept quantity's label, or a trace's data sizes.
pub fn x_label(spec: &ExperimentSpec) -> &str {
    match spec.kind {
        Kind::Sweep => &spec.x_label,
        Kind::MfmcTrace => "episodes of data",
    }
}

/// An x value as the profile wrote it (`0.005`, `10000`).
pub fn x_value(x: f64) -> String {
    format!("{x}")
}

/// The table of `points` with the given rows, its columns every x any of
/// them has, ascending; a missing point is `-`.
pub fn points_table(spec: &ExperimentSpec, points: &[Point], rows: &[RowOf]) -> Table {
    let mut xs: Vec<f64> = points.iter().map(|p| p.x).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut header = vec![match spec.kind {
        Kind::Sweep => "method",
        Kind::MfmcTrace => "statistic",
    }
    .to_string()];
    header.extend(xs.iter().map(|&x| x_value(x)));
    let d = decimals(spec);
    let rows = rows
        .iter()
        .map(|row| {
            let (method, label) = match row {
                RowOf::Mean(m) => (m, m.clone()),
                RowOf::Return(m) => (m, format!("{m} return")),
            };
            let mut cells = vec![label];
            cells.extend(xs.iter().map(|&x| {
                match points.iter().find(|p| &p.method == method && p.x == x) {
                    None => "-".to_string(),
                    Some(p) => match row {
                        RowOf::Mean(_) => value(p.mean, p.standard_error, d),
                        RowOf::Return(_) => value(p.true_return.0, p.true_return.1, 1),
                    },
                }
            }));
            cells
        })
        .collect();
    Table { header, rows }
}

/// Every method of `points` in order, and under the time metric each
/// one's return after them.
pub fn all_rows(spec: &ExperimentSpec, points: &[Point]) -> Vec<RowOf> {
    let mut methods: Vec<String> = Vec::new();
    for p in points {
        if !methods.contains(&p.method) {
            methods.push(p.method.clone());
        }
    }
    let mut rows: Vec<RowOf> = methods.iter().cloned().map(RowOf::Mean).collect();
    if spec.metric == Metric::TimeStabilised {
        rows.extend(methods.into_iter().map(RowOf::Return));
    }
    rows
}
