//! `rbms experiment report --html`: one self-contained page per experiment
//! (`<name>.html`) beside its report: the figure as inline SVG, the table
//! of points, every point's numbers, the provenance and, from a store,
//! each job's selection decision where an acceptance rule judged RBMS's
//! answer. It is a view of the report's own files (the CSV, the SVG and
//! the provenance file, read back), so it shows what they hold; it needs
//! no network, script or other file.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rbms_io::write_atomically;
use serde::Deserialize;

use super::provenance;
use super::report::read_report;
use super::spec::{ExperimentSpec, Kind};
use super::store::{Record, Status};
use super::table::{self, all_rows, points_table, x_value, Table};
use crate::plot::with_extension_appended;

/// `text` with the characters HTML gives a meaning escaped.
pub fn escape(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            '\'' => s.push_str("&#39;"),
            c => s.push(c),
        }
    }
    s
}

fn table_html(t: &Table) -> String {
    let row = |cells: &[String], tag: &str| {
        let cells: String = cells
            .iter()
            .map(|c| format!("<{tag}>{}</{tag}>", escape(c)))
            .collect();
        format!("<tr>{cells}</tr>\n")
    };
    let body: String = t.rows.iter().map(|r| row(r, "td")).collect();
    format!(
        "<table>\n<thead>{}</thead>\n<tbody>\n{body}</tbody>\n</table>\n",
        row(&t.header, "th")
    )
}

/// The part of a selection this page shows (the store's `extra` holds the
/// core's whole `Selection`; older records may lack fields it has now).
#[derive(Deserialize)]
struct Decision {
    rule: String,
    accepted: bool,
    reason: String,
}

/// The selection decisions of `records` whose answer a rule other than
/// `always` judged: a summary per method and x, and one row per job.
fn decisions(spec: &ExperimentSpec, records: &[Record]) -> Option<(Table, Table)> {
    let mut jobs: Vec<(&Record, Decision)> = records
        .iter()
        .filter(|r| r.status == Status::Ok)
        .filter_map(|r| {
            let extra: serde_json::Value = serde_json::from_str(r.extra.as_deref()?).ok()?;
            let d: Decision = serde_json::from_value(extra.get("selection")?.clone()).ok()?;
            (d.rule != "always").then_some((r, d))
        })
        .collect();
    if jobs.is_empty() {
        return None;
    }
    let order = |m: &str| spec.methods.iter().position(|n| n == m);
    jobs.sort_by(|(a, _), (b, _)| {
        order(&a.method)
            .cmp(&order(&b.method))
            .then(a.x.total_cmp(&b.x))
            .then(a.seed.cmp(&b.seed))
    });
    // Per (method, x), consecutive in the sorted jobs: accepted, of how many.
    let mut counts: Vec<(&str, f64, usize, usize)> = Vec::new();
    for (r, d) in &jobs {
        match counts.last_mut() {
            Some(c) if c.0 == r.method && c.1 == r.x => {
                c.2 += usize::from(d.accepted);
                c.3 += 1;
            }
            _ => counts.push((&r.method, r.x, usize::from(d.accepted), 1)),
        }
    }
    let summary = Table {
        header: [
            &*spec.x,
            "method",
            "RBMS's answer accepted",
            "ML's fit kept",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        rows: counts
            .into_iter()
            .map(|(method, x, accepted, n)| {
                vec![
                    x_value(x),
                    method.to_string(),
                    format!("{accepted} of {n}"),
                    format!("{} of {n}", n - accepted),
                ]
            })
            .collect(),
    };
    let each = Table {
        header: [&*spec.x, "method", "seed", "rule", "answer", "why"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        rows: jobs
            .into_iter()
            .map(|(r, d)| {
                vec![
                    x_value(r.x),
                    r.method.clone(),
                    r.seed.to_string(),
                    d.rule,
                    if d.accepted {
                        "RBMS's answer"
                    } else {
                        "ML's fit"
                    }
                    .to_string(),
                    d.reason,
                ]
            })
            .collect(),
    };
    Some((summary, each))
}

const STYLE: &str = "body{font-family:'DejaVu Sans',Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:1.8em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:0.8em 0;font-size:0.9em}
th,td{border:1px solid #bbb;padding:0.25em 0.6em;text-align:left;vertical-align:top;white-space:nowrap}
td:last-child{white-space:normal}
th{background:#eef2f7}tbody tr:nth-child(even){background:#f7f7f7}
figure{margin:1em 0}figure svg{max-width:100%;height:auto;border:1px solid #ddd}
.meta{color:#555}";

/// Write `<out>/<name>.html` from the report in `out` (written before:
/// its CSV, SVG and provenance file), with the selection decisions of
/// `records` when the report came from a store. Returns its path.
pub fn write_page(
    spec: &ExperimentSpec,
    out: &Path,
    records: Option<&[Record]>,
) -> Result<PathBuf> {
    let stem = out.join(&spec.name);
    let csv = with_extension_appended(&stem, "csv");
    let svg_path = with_extension_appended(&stem, "svg");
    let points = read_report(spec, &csv)?;
    let svg = std::fs::read_to_string(&svg_path)
        .with_context(|| format!("reading the report's figure {}", svg_path.display()))?;
    let mut body = String::new();
    let title = if spec.title.is_empty() {
        &spec.name
    } else {
        &spec.title
    };
    body.push_str(&format!("<h1>{}</h1>\n", escape(title)));
    body.push_str(&format!(
        "<p class=\"meta\">Experiment <code>{}</code> on the <code>{}</code> domain: {}.</p>\n",
        escape(&spec.name),
        escape(&spec.domain),
        escape(&match spec.kind {
            Kind::Sweep => format!(
                "{} against {}, each point the mean over seeds with one standard error",
                spec.y_label, spec.x_label
            ),
            Kind::MfmcTrace => format!(
                "MFMC episodes of the true-model policy in phase space ({} against {}), by episodes of data",
                spec.y_label, spec.x_label
            ),
        }),
    ));
    body.push_str("<h2>Provenance</h2>\n");
    let runs = provenance::read(&csv)?.lines();
    body.push_str("<ul>\n");
    for line in runs {
        body.push_str(&format!("<li>{}</li>\n", escape(&line)));
    }
    body.push_str("</ul>\n");
    body.push_str(&format!(
        "<h2>Figure</h2>\n<figure>\n{}\n</figure>\n",
        svg.trim()
    ));
    body.push_str(&format!(
        "<h2>Points</h2>\n<p>{}, by {}:</p>\n{}",
        escape(match spec.kind {
            Kind::Sweep => "Mean ± one standard error over seeds",
            Kind::MfmcTrace => "Statistics of the MFMC episodes",
        }),
        escape(table::x_label(spec)),
        table_html(&points_table(spec, &points, &all_rows(spec, &points)))
    ));
    if spec.kind == Kind::Sweep {
        let d = table::decimals(spec);
        let every = Table {
            header: [
                &*spec.x,
                "method",
                "mean",
                "standard error",
                "seeds",
                "failed",
                "mean MFMC estimate",
                "mean wall time (s)",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            rows: points
                .iter()
                .map(|p| {
                    vec![
                        x_value(p.x),
                        p.method.clone(),
                        table::number(p.mean, d),
                        table::number(p.standard_error, d),
                        p.seeds.to_string(),
                        p.failed.to_string(),
                        p.mfmc_mean.map_or("-".to_string(), |m| table::number(m, d)),
                        table::number(p.mean_wall_seconds, 1),
                    ]
                })
                .collect(),
        };
        body.push_str(&format!("<h2>Every point</h2>\n{}", table_html(&every)));
    }
    if let Some((summary, each)) = records.and_then(|r| decisions(spec, r)) {
        body.push_str(
            "<h2>Selection decisions</h2>\n<p>Where an acceptance rule judged RBMS's answer against ML's fit: how often it was accepted, then each job with the rule's reason.</p>\n",
        );
        body.push_str(&table_html(&summary));
        body.push_str(&table_html(&each));
    }
    let page = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>{}</title>\n<style>\n{STYLE}\n</style>\n</head>\n<body>\n{body}</body>\n</html>\n",
        escape(title)
    );
    let path = with_extension_appended(&stem, "html");
    write_atomically(&path, |w| w.write_all(page.as_bytes()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Text reaches the page as text: no character of it opens markup.
    #[test]
    fn text_is_escaped() {
        assert_eq!(
            escape(r#"<script>alert("x & 'y'")</script>"#),
            "&lt;script&gt;alert(&quot;x &amp; &#39;y&#39;&quot;)&lt;/script&gt;"
        );
        let t = Table {
            header: vec!["a<b".into()],
            rows: vec![vec!["</td>".into()]],
        };
        let html = table_html(&t);
        assert!(
            html.contains("<th>a&lt;b</th>") && html.contains("<td>&lt;/td&gt;</td>"),
            "{html}"
        );
    }
}
