//! The results page: the paper's claims, checked against report CSVs.
//!
//! A claims file (TOML) lists figures. Each names its experiment, the CSVs
//! its lines come from (which methods from which file), and the paper's
//! claims, each in words and as checks of the points: a method's mean at
//! some x against a number or against another method's. `render_page`
//! rewrites every block of a Markdown page between `<!-- generated:ID -->`
//! and `<!-- /generated -->` with figure `ID`'s provenance, its table of
//! points (mean ± one standard error) and its claims with what we measured
//! and the verdict; the rest of the page is left as written.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use serde::Deserialize;

use super::provenance::{self, Known};
use super::report::{read_report, Point};
use super::spec::{ExperimentSpec, Kind};
use super::table::{self, all_rows, points_table, x_value, Table};

/// The end of a generated block.
const END: &str = "<!-- /generated -->";
/// How many standard errors of a difference make it significant.
const SIGNIFICANCE: f64 = 2.0;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ClaimsFile {
    #[serde(rename = "figure")]
    figures: Vec<FigureEntry>,
}

/// One figure of a claims file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FigureEntry {
    /// The block's name on the page (`<!-- generated:ID -->`).
    id: String,
    /// A built-in experiment, or its TOML file (relative to the claims
    /// file): how to read the CSVs.
    experiment: String,
    /// How the claims name x (`c`, `f`, `episodes`); the experiment's `x`
    /// by default.
    #[serde(default)]
    x_name: Option<String>,
    sources: Vec<Source>,
    #[serde(default, rename = "claim")]
    claims: Vec<ClaimEntry>,
}

/// Which methods' points come from which CSV.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Source {
    /// Relative to the claims file.
    csv: PathBuf,
    methods: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ClaimEntry {
    /// The claim in the paper's words.
    paper: String,
    /// What must hold for us to agree: every check.
    checks: Vec<CheckEntry>,
}

/// A check as written: `method`, where (`at`, or `from`/`to`, or every x),
/// and exactly one test.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CheckEntry {
    method: String,
    #[serde(default)]
    at: Option<Vec<f64>>,
    #[serde(default)]
    from: Option<f64>,
    #[serde(default)]
    to: Option<f64>,
    #[serde(default)]
    at_least: Option<f64>,
    #[serde(default)]
    at_most: Option<f64>,
    #[serde(default)]
    above: Option<String>,
    #[serde(default)]
    below: Option<String>,
    #[serde(default)]
    level: Option<String>,
    /// `level`: the difference allowed beyond two standard errors.
    #[serde(default)]
    within: Option<f64>,
    /// `above`, `below`, `level`: compare with the other method's point
    /// at this x, not at the same x.
    #[serde(default)]
    against_x: Option<f64>,
}

/// What a check tests at each x.
#[derive(Clone, Debug, PartialEq)]
enum Test {
    AtLeast(f64),
    AtMost(f64),
    /// Above the other method by more than two standard errors of the
    /// difference.
    Above(String),
    Below(String),
    /// Within `within` or two standard errors of the other, whichever is
    /// larger.
    Level(String, f64),
}

/// Which x a check looks at.
#[derive(Clone, Debug, PartialEq)]
enum Where {
    At(Vec<f64>),
    /// Every x of the method's points in `[from, to]`.
    Range(Option<f64>, Option<f64>),
}

#[derive(Clone, Debug, PartialEq)]
struct Check {
    method: String,
    at: Where,
    test: Test,
    against_x: Option<f64>,
}

impl CheckEntry {
    fn check(self) -> Result<Check> {
        let tests = [
            self.at_least.map(Test::AtLeast),
            self.at_most.map(Test::AtMost),
            self.above.map(Test::Above),
            self.below.map(Test::Below),
            self.level
                .map(|m| Test::Level(m, self.within.unwrap_or(0.0))),
        ];
        let mut tests = tests.into_iter().flatten();
        let (Some(test), None) = (tests.next(), tests.next()) else {
            bail!(
                "a check of `{}` needs exactly one of `at_least`, `at_most`, `above`, `below`, `level`",
                self.method
            );
        };
        if self.within.is_some() && !matches!(test, Test::Level(..)) {
            bail!("`within` is for `level` only");
        }
        if self.against_x.is_some() && matches!(test, Test::AtLeast(_) | Test::AtMost(_)) {
            bail!("`against_x` is for `above`, `below` and `level` only");
        }
        let at = match (self.at, self.from, self.to) {
            (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                bail!("`at` and `from`/`to` exclude each other")
            }
            (Some(xs), None, None) if xs.is_empty() => bail!("`at` is empty"),
            (Some(xs), None, None) => Where::At(xs),
            (None, from, to) => Where::Range(from, to),
        };
        Ok(Check {
            method: self.method,
            at,
            test,
            against_x: self.against_x,
        })
    }
}

/// One figure ready to render: its spec, points, sources and claims.
struct Figure {
    id: String,
    spec: ExperimentSpec,
    x_name: String,
    points: Vec<Point>,
    /// Each source's CSV, its methods and its provenance.
    sources: Vec<(PathBuf, Vec<String>, Known)>,
    claims: Vec<(String, Vec<Check>)>,
}

/// The outcome of a check at one x.
struct Outcome {
    x: f64,
    /// Positive (or zero, for the inclusive tests) when it holds; the
    /// smallest is the closest call.
    margin: f64,
    holds: bool,
    /// The numbers compared.
    detail: String,
}

impl Figure {
    fn point(&self, method: &str, x: f64) -> Result<&Point> {
        self.points
            .iter()
            .find(|p| p.method == method && p.x == x)
            .ok_or_else(|| {
                anyhow!(
                    "`{method}` has no point at {} = {}",
                    self.x_name,
                    x_value(x)
                )
            })
    }

    /// The x a check looks at, in order.
    fn xs(&self, check: &Check) -> Result<Vec<f64>> {
        let xs: Vec<f64> = match &check.at {
            Where::At(xs) => xs.clone(),
            Where::Range(from, to) => self
                .points
                .iter()
                .filter(|p| p.method == check.method)
                .map(|p| p.x)
                .filter(|&x| from.is_none_or(|f| x >= f) && to.is_none_or(|t| x <= t))
                .collect(),
        };
        if xs.is_empty() {
            bail!("`{}` has no points where the check looks", check.method);
        }
        Ok(xs)
    }

    fn outcome(&self, check: &Check, x: f64) -> Result<Outcome> {
        let d = table::decimals(&self.spec);
        let a = self.point(&check.method, x)?;
        let shown = |p: &Point| table::value(p.mean, p.standard_error, d);
        let se = |p: &Point| {
            if p.standard_error.is_finite() {
                p.standard_error
            } else {
                0.0
            }
        };
        let (margin, holds, detail) = match &check.test {
            Test::AtLeast(v) => (a.mean - v, a.mean >= *v, shown(a)),
            Test::AtMost(v) => (v - a.mean, a.mean <= *v, shown(a)),
            Test::Above(other) | Test::Below(other) | Test::Level(other, _) => {
                let bx = check.against_x.unwrap_or(x);
                let b = self.point(other, bx)?;
                let diff = a.mean - b.mean;
                let noise = SIGNIFICANCE * se(a).hypot(se(b));
                let margin = match &check.test {
                    Test::Above(_) => diff - noise,
                    Test::Below(_) => -diff - noise,
                    Test::Level(_, within) => within.max(noise) - diff.abs(),
                    _ => unreachable!("a comparison"),
                };
                let holds = match check.test {
                    Test::Level(..) => margin >= 0.0,
                    _ => margin > 0.0,
                };
                let other_at = match check.against_x {
                    Some(bx) => format!(" at {} = {}", self.x_name, x_value(bx)),
                    None => String::new(),
                };
                (
                    margin,
                    holds,
                    format!("{} against {}{other_at}", shown(a), shown(b)),
                )
            }
        };
        Ok(Outcome {
            x,
            margin: if margin.is_nan() {
                f64::NEG_INFINITY
            } else {
                margin
            },
            holds: holds && !margin.is_nan(),
            detail,
        })
    }

    /// What a check found, in words, and whether it holds everywhere.
    fn judge(&self, check: &Check) -> Result<(String, bool)> {
        let xs = self.xs(check)?;
        let outcomes = xs
            .iter()
            .map(|&x| self.outcome(check, x))
            .collect::<Result<Vec<_>>>()?;
        let test = match &check.test {
            Test::AtLeast(v) => format!("at least {}", table::value(*v, f64::NAN, 1)),
            Test::AtMost(v) => format!("at most {}", table::value(*v, f64::NAN, 1)),
            Test::Above(o) => format!("above `{o}`"),
            Test::Below(o) => format!("below `{o}`"),
            Test::Level(o, w) if *w > 0.0 => format!("level with `{o}` (within {w})"),
            Test::Level(o, _) => format!("level with `{o}`"),
        };
        let x = |x: f64| format!("{} = {}", self.x_name, x_value(x));
        let span = if xs.len() == 1 {
            x(xs[0])
        } else {
            format!(
                "{} to {} ({} values)",
                x(xs[0]),
                x_value(xs[xs.len() - 1]),
                xs.len()
            )
        };
        let worst = outcomes
            .iter()
            .min_by(|a, b| a.margin.total_cmp(&b.margin))
            .expect("at least one x");
        let failed: Vec<&Outcome> = outcomes.iter().filter(|o| !o.holds).collect();
        let found = if outcomes.len() == 1 {
            worst.detail.clone()
        } else if failed.is_empty() {
            format!("closest at {}: {}", x(worst.x), worst.detail)
        } else {
            let listed: Vec<String> = failed.iter().map(|o| x_value(o.x)).collect();
            format!(
                "fails at {} = {} ({} of {}); at {}: {}",
                self.x_name,
                listed.join(", "),
                failed.len(),
                outcomes.len(),
                x(worst.x),
                worst.detail
            )
        };
        Ok((
            format!("`{}` {test} at {span}: {found}", check.method),
            failed.is_empty(),
        ))
    }

    /// The block's Markdown: provenance, the points and the claims.
    fn markdown(&self, page_dir: &Path, claims_dir: &Path) -> Result<String> {
        let mut s = String::from(
            "<!-- Written by `rbms experiment results` from the claims file and the CSVs it names; edit those, not this block. -->\n\n",
        );
        s.push_str("Provenance:\n\n");
        for (csv, methods, known) in &self.sources {
            let name = csv
                .strip_prefix(claims_dir)
                .unwrap_or(csv)
                .display()
                .to_string();
            let link = match relative_to(csv, page_dir) {
                Some(rel) => format!("[{name}]({rel})"),
                None => format!("`{name}`"),
            };
            let runs = known.lines().join(". ");
            s.push_str(&format!("- {link} ({}): {runs}.\n", methods.join(", ")));
        }
        let metric = match self.spec.kind {
            Kind::MfmcTrace => "Statistics of the MFMC episodes".to_string(),
            Kind::Sweep => {
                format!("Mean {} ± one standard error over seeds", self.spec.y_label)
            }
        };
        s.push_str(&format!(
            "\n{metric}, against {}:\n\n",
            table::x_label(&self.spec)
        ));
        s.push_str(
            &points_table(
                &self.spec,
                &self.points,
                &all_rows(&self.spec, &self.points),
            )
            .markdown(),
        );
        if !self.claims.is_empty() {
            let mut claims = Table {
                header: vec![
                    "the paper says".to_string(),
                    "we measured".to_string(),
                    "verdict".to_string(),
                ],
                rows: Vec::new(),
            };
            for (i, (paper, checks)) in self.claims.iter().enumerate() {
                let judged = checks
                    .iter()
                    .map(|c| self.judge(c))
                    .collect::<Result<Vec<_>>>()
                    .with_context(|| format!("claim {}", i + 1))?;
                let agreed = judged.iter().all(|(_, ok)| *ok);
                claims.rows.push(vec![
                    format!("“{paper}”"),
                    judged
                        .into_iter()
                        .map(|(text, _)| text)
                        .collect::<Vec<_>>()
                        .join("; "),
                    if agreed {
                        "**agreed**"
                    } else {
                        "**not reproduced**"
                    }
                    .to_string(),
                ]);
            }
            s.push('\n');
            s.push_str(&claims.markdown());
        }
        Ok(s)
    }
}

/// The directory of a file (`.` for a bare file name).
fn parent(file: &Path) -> &Path {
    file.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// `path` relative to `dir` when it lies under it (`/` separated).
fn relative_to(path: &Path, dir: &Path) -> Option<String> {
    let path = std::fs::canonicalize(path).ok()?;
    let dir = std::fs::canonicalize(dir).ok()?;
    let rel = path.strip_prefix(&dir).ok()?;
    Some(
        rel.components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join("/"),
    )
}

/// Read the claims file and every CSV it names.
fn load(claims_path: &Path) -> Result<Vec<Figure>> {
    let text = std::fs::read_to_string(claims_path)
        .with_context(|| format!("claims file {}", claims_path.display()))?;
    let file: ClaimsFile = toml::from_str(&text)
        .with_context(|| format!("{}: invalid claims file", claims_path.display()))?;
    let dir = parent(claims_path);
    let mut figures: Vec<Figure> = Vec::new();
    for entry in file.figures {
        let id = entry.id.clone();
        let figure = load_figure(entry, dir)
            .with_context(|| format!("{}: figure `{id}`", claims_path.display()))?;
        if figures.iter().any(|f| f.id == figure.id) {
            bail!("{}: figure `{id}` appears twice", claims_path.display());
        }
        figures.push(figure);
    }
    Ok(figures)
}

fn load_figure(entry: FigureEntry, dir: &Path) -> Result<Figure> {
    let local = dir.join(&entry.experiment);
    let spec = if local.is_file() {
        ExperimentSpec::load(&local.to_string_lossy())?
    } else {
        ExperimentSpec::load(&entry.experiment)?
    };
    let x_name = entry.x_name.unwrap_or_else(|| spec.x.clone());
    let mut points: Vec<Point> = Vec::new();
    let mut sources = Vec::new();
    for source in entry.sources {
        let csv = dir.join(&source.csv);
        let read = read_report(&spec, &csv)?;
        for method in &source.methods {
            let of: Vec<Point> = read
                .iter()
                .filter(|p| &p.method == method)
                .cloned()
                .collect();
            if of.is_empty() {
                bail!("{}: no points of `{method}`", csv.display());
            }
            if let Some(p) = of
                .iter()
                .find(|p| points.iter().any(|q| q.method == p.method && q.x == p.x))
            {
                bail!(
                    "{}: `{method}` at {x_name} = {} comes from an earlier source too",
                    csv.display(),
                    x_value(p.x)
                );
            }
            points.extend(of);
        }
        let known = provenance::read(&csv)?;
        sources.push((csv, source.methods, known));
    }
    // Rows in the experiment's method order (a trace's in the sources').
    let order = |m: &str| spec.methods.iter().position(|n| n == m);
    points.sort_by(|a, b| {
        order(&a.method)
            .cmp(&order(&b.method))
            .then(a.x.total_cmp(&b.x))
    });
    let claims = entry
        .claims
        .into_iter()
        .enumerate()
        .map(|(i, c)| {
            let checks = c
                .checks
                .into_iter()
                .map(CheckEntry::check)
                .collect::<Result<Vec<_>>>()
                .with_context(|| format!("claim {}", i + 1))?;
            if checks.is_empty() {
                bail!("claim {} has no checks", i + 1);
            }
            Ok((c.paper, checks))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Figure {
        id: entry.id,
        spec,
        x_name,
        points,
        sources,
        claims,
    })
}

/// The page `page_text` (at `page_path`) with every generated block
/// rewritten from the claims file at `claims_path`, and the warnings to
/// print (CSVs whose provenance is not recorded). Every figure must have
/// a block, and every block a figure.
pub fn render_page(
    claims_path: &Path,
    page_path: &Path,
    page_text: &str,
) -> Result<(String, Vec<String>)> {
    let figures = load(claims_path)?;
    let page_dir = parent(page_path);
    let claims_dir = parent(claims_path);
    let mut warnings = Vec::new();
    for f in &figures {
        for (csv, _, known) in &f.sources {
            match known {
                Known::Recorded(_) => {}
                Known::Missing => warnings.push(format!(
                    "{}: no provenance file beside it ({})",
                    csv.display(),
                    provenance::path_for(csv).display()
                )),
                Known::Stale => warnings.push(format!(
                    "{}: its provenance file describes another version of it (rewrite both with `rbms experiment report`)",
                    csv.display()
                )),
            }
        }
    }
    let at = |line: usize| format!("{}: line {}", page_path.display(), line + 1);
    let mut out = String::new();
    let mut used = vec![false; figures.len()];
    let lines: Vec<&str> = page_text.split_inclusive('\n').collect();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        out.push_str(line);
        let trimmed = line.trim();
        if trimmed == END {
            bail!("{}: `{END}` without a block opening it", at(i));
        }
        let Some(id) = trimmed
            .strip_prefix("<!-- generated:")
            .and_then(|r| r.strip_suffix("-->"))
            .map(str::trim)
        else {
            i += 1;
            continue;
        };
        let end = (i + 1..lines.len())
            .find(|&j| lines[j].trim() == END || lines[j].trim().starts_with("<!-- generated:"))
            .filter(|&j| lines[j].trim() == END)
            .ok_or_else(|| anyhow!("{}: block `{id}` is not closed by `{END}`", at(i)))?;
        let k = figures
            .iter()
            .position(|f| f.id == id)
            .ok_or_else(|| anyhow!("{}: no figure `{id}` in {}", at(i), claims_path.display()))?;
        used[k] = true;
        out.push_str(
            &figures[k]
                .markdown(page_dir, claims_dir)
                .with_context(|| format!("{}: figure `{id}`", claims_path.display()))?,
        );
        out.push_str(lines[end]);
        i = end + 1;
    }
    let unused: Vec<&str> = figures
        .iter()
        .zip(&used)
        .filter(|(_, u)| !**u)
        .map(|(f, _)| f.id.as_str())
        .collect();
    if !unused.is_empty() {
        bail!(
            "{}: no block for figure(s) {} of {}",
            page_path.display(),
            unused.join(", "),
            claims_path.display()
        );
    }
    Ok((out, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEC: &str = r#"
name = "tiny"
domain = "mountain-car"
x = "rock"
x_label = "rock strength c"
methods = ["true-model", "ml", "rbms"]
[profiles.quick]
values = [0.0, 0.01, 0.03]
episodes = 10
seeds = [1, 2]
"#;

    const CSV: &str = "x,method,mean_return,standard_error,seeds,failed,mfmc_mean,mean_wall_seconds
0,true-model,-100,0.5,2,0,-101,1
0.01,true-model,-107,0.5,2,0,-108,1
0.03,true-model,-127,0.5,2,0,-130,1
0,ml,-500,0,2,0,-500,1
0.01,ml,-500,0,2,0,-500,1
0.03,ml,-500,0,2,0,-500,1
0,rbms,-101,1,2,0,-100,1
0.01,rbms,-110,1,2,0,-111,1
0.03,rbms,-300,50,2,0,-200,1
";

    /// A directory with the experiment, its CSV, a claims file and a page.
    fn setup(claims: &str, page: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir(d.join("results")).unwrap();
        std::fs::write(d.join("results/tiny.toml"), SPEC).unwrap();
        std::fs::write(d.join("results/tiny.csv"), CSV).unwrap();
        std::fs::write(d.join("results/claims.toml"), claims).unwrap();
        std::fs::write(d.join("page.md"), page).unwrap();
        let (c, p) = (d.join("results/claims.toml"), d.join("page.md"));
        (dir, c, p)
    }

    /// The rendered page, its values' no-break spaces as spaces.
    fn render(claims: &str, page: &str) -> Result<String> {
        let (_dir, c, p) = setup(claims, page);
        render_page(&c, &p, page).map(|(text, _)| text.replace('\u{a0}', " "))
    }

    const FIGURE: &str = r#"
[[figure]]
id = "tiny"
experiment = "tiny.toml"
x_name = "c"
sources = [{ csv = "tiny.csv", methods = ["true-model", "ml", "rbms"] }]
"#;

    const PAGE: &str =
        "# Results\n\nBefore.\n\n<!-- generated:tiny -->\nstale\n<!-- /generated -->\n\nAfter.\n";

    /// A claim is agreed when every check holds at every x it looks at;
    /// otherwise the cell says where it failed, with the numbers.
    #[test]
    fn claims_are_judged_against_the_points_with_their_standard_errors() {
        let claims = format!(
            r#"{FIGURE}
[[figure.claim]]
paper = "ML never performs well."
checks = [{{ method = "ml", at_most = -450 }}]

[[figure.claim]]
paper = "RBMS matches the true model."
checks = [{{ method = "rbms", level = "true-model", within = 2 }}]

[[figure.claim]]
paper = "RBMS beats ML where the rock matters."
checks = [{{ method = "rbms", above = "ml", from = 0.01 }}, {{ method = "rbms", below = "true-model", at = [0.03] }}]

[[figure.claim]]
paper = "Without the rock RBMS is no better than with it."
checks = [{{ method = "rbms", above = "rbms", at = [0.0], against_x = 0.01 }}]
"#
        );
        let page = render(&claims, PAGE).unwrap();
        assert!(
            page.starts_with("# Results\n\nBefore.\n\n<!-- generated:tiny -->\n"),
            "{page}"
        );
        assert!(page.ends_with("<!-- /generated -->\n\nAfter.\n"), "{page}");
        assert!(!page.contains("stale"));
        // The points table: the methods by x, to a tenth.
        assert!(
            page.contains("| method | 0 | 0.01 | 0.03 |\n|---|---|---|---|\n"),
            "{page}"
        );
        assert!(
            page.contains("| rbms | -101.0 ± 1.0 | -110.0 ± 1.0 | -300.0 ± 50.0 |"),
            "{page}"
        );
        assert!(page.contains("| “ML never performs well.” | `ml` at most -450 at c = 0 to 0.03 (3 values): closest at c = 0: -500.0 ± 0.0 | **agreed** |"), "{page}");
        // -110 against -107 is 3 apart, beyond 2 and two standard errors
        // (2.2); -300 ± 50 is 173 from -127, beyond two standard errors
        // (100), the worst.
        assert!(page.contains("| “RBMS matches the true model.” | `rbms` level with `true-model` (within 2) at c = 0 to 0.03 (3 values): fails at c = 0.01, 0.03 (2 of 3); at c = 0.03: -300.0 ± 50.0 against -127.0 ± 0.5 | **not reproduced** |"), "{page}");
        // Both checks hold: -300 ± 50 is 4 standard errors above -500 and
        // 3.5 below -127.
        assert!(page.contains("`rbms` above `ml` at c = 0.01 to 0.03 (2 values): closest at c = 0.03: -300.0 ± 50.0 against -500.0 ± 0.0; `rbms` below `true-model` at c = 0.03: -300.0 ± 50.0 against -127.0 ± 0.5 | **agreed** |"), "{page}");
        assert!(page.contains("`rbms` above `rbms` at c = 0: -101.0 ± 1.0 against -110.0 ± 1.0 at c = 0.01 | **agreed** |"), "{page}");
        assert!(page.contains("Provenance:\n\n- [tiny.csv](results/tiny.csv) (true-model, ml, rbms): not recorded.\n"), "{page}");
    }

    /// Rendering twice gives the same page: only the blocks change.
    #[test]
    fn rendering_is_idempotent() {
        let (_dir, c, p) = setup(FIGURE, PAGE);
        let (once, warnings) = render_page(&c, &p, PAGE).unwrap();
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains("no provenance file"), "{warnings:?}");
        let (twice, _) = render_page(&c, &p, &once).unwrap();
        assert_eq!(once, twice);
    }

    /// Mistakes in the claims file or the page are errors naming the file,
    /// the figure or the line.
    #[test]
    fn bad_claims_and_pages_are_clear_errors() {
        let fails = |claims: &str, page: &str, expected: &[&str]| {
            let message = format!("{:#}", render(claims, page).unwrap_err());
            for e in expected {
                assert!(message.contains(e), "{expected:?} not in: {message}");
            }
        };
        let with = |check: &str| {
            format!("{FIGURE}\n[[figure.claim]]\npaper = \"p\"\nchecks = [{check}]\n")
        };
        fails(
            &with(r#"{ method = "ml" }"#),
            PAGE,
            &["claims.toml", "`tiny`", "claim 1", "exactly one"],
        );
        fails(
            &with(r#"{ method = "ml", at_most = 1, above = "rbms" }"#),
            PAGE,
            &["exactly one"],
        );
        fails(
            &with(r#"{ method = "ml", at_most = 1, within = 2 }"#),
            PAGE,
            &["`within`"],
        );
        fails(
            &with(r#"{ method = "ml", at_most = 1, at = [0.02] }"#),
            PAGE,
            &["`ml` has no point at c = 0.02"],
        );
        fails(
            &with(r#"{ method = "ml", level = "nobody" }"#),
            PAGE,
            &["`nobody` has no point"],
        );
        fails(
            &with(r#"{ method = "ml", at_most = 1, colour = "red" }"#),
            PAGE,
            &["claims.toml", "colour"],
        );
        fails(
            &FIGURE.replace("\"rbms\"]", "\"rbms\", \"ml-tabular\"]"),
            PAGE,
            &["tiny.csv", "no points of `ml-tabular`"],
        );
        let twice = FIGURE.replace(
            "\"rbms\"] }]",
            "\"rbms\"] }, { csv = \"tiny.csv\", methods = [\"ml\"] }]",
        );
        fails(
            &twice,
            PAGE,
            &["tiny.csv", "`ml` at c = 0 comes from an earlier source"],
        );
        fails(
            FIGURE,
            "<!-- generated:tiny -->\nnever closed\n",
            &["page.md: line 1", "not closed"],
        );
        fails(
            FIGURE,
            "<!-- generated:other -->\n<!-- /generated -->\n",
            &["page.md: line 1", "no figure `other`"],
        );
        fails(FIGURE, "no blocks\n", &["no block for figure(s) tiny"]);
        fails(
            FIGURE,
            "<!-- /generated -->\n",
            &["line 1", "without a block"],
        );
    }

    /// The results page of this guide is the claims file's and the CSVs'
    /// rendering: a CSV, a claim or a provenance file changed fails this
    /// until the page is regenerated (`rbms experiment results`, or
    /// `RBMS_BLESS=1` here).
    #[test]
    fn the_guides_results_page_is_current() {
        let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
        let claims = root.join("docs/results/claims.toml");
        let page = root.join("docs/results.md");
        let current = std::fs::read_to_string(&page).unwrap();
        let (rendered, warnings) = render_page(&claims, &page, &current).unwrap();
        if std::env::var_os("RBMS_BLESS").is_some() {
            std::fs::write(&page, &rendered).unwrap();
        }
        let committed = std::fs::read_to_string(&page).unwrap();
        assert!(
            warnings.is_empty(),
            "every CSV of the results page has its provenance: {warnings:?}"
        );
        assert!(
            committed == rendered,
            "docs/results.md is stale: run `cargo run -p rbms -- experiment results` (or RBMS_BLESS=1 cargo test -p rbms results_page)"
        );
    }
}
