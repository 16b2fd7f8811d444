//! Figures of experiment results, written as PNG and SVG side by side.
//!
//! Two kinds of figure: line plots of aggregated results (one curve per
//! method, mean ± one standard error, optionally over a log-scale x axis) and
//! phase-space plots of MFMC artificial episodes (the paper's Fig. 2). Text is
//! drawn with the bundled DejaVu Sans font through plotters' `ab_glyph`
//! support, so no system font libraries are needed. Every output file is
//! written atomically (see `rbms_io::atomic`): rendered under a temporary
//! name, then put in the target's place.

use std::ffi::OsString;
use std::fs::File;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
use rbms_io::atomic::{self, write_atomically};

/// One method's curve: points (x, mean, standard error).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub method: String,
    pub points: Vec<(f64, f64, f64)>,
}

/// A figure of aggregated experiment results.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFigure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Log-scale x axis (data-size sweeps: 10..50000 episodes); every finite
    /// x must then be > 0.
    pub log_x: bool,
    /// Fixed y range (e.g. mountain car returns -500..0); `None`: from the
    /// data (means ± standard errors) with a margin. Whatever falls outside a
    /// fixed range is clipped at its edges.
    pub y_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
}

/// Histograms of scores over common bins (the sensitivity diagnostic: one
/// series per judge), each with an optional marked value (ML's score).
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramFigure {
    pub title: String,
    pub x_label: String,
    /// The bins' span; values outside it count in the end bins.
    pub x_range: (f64, f64),
    pub bins: usize,
    pub series: Vec<HistogramSeries>,
}

/// One histogram's values, colour and marked value.
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramSeries {
    pub label: String,
    pub colour: RGBColor,
    pub values: Vec<f64>,
    /// A value drawn as a vertical line, with its legend label.
    pub marker: Option<(String, f64)>,
}

/// A matched transition drawn as a segment: `(state, next_state)`.
pub type Segment = ((f64, f64), (f64, f64));

/// Phase-space figure of MFMC artificial episodes (the paper's Fig. 2).
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseFigure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Every transition's state, drawn small and light blue.
    pub data_points: Vec<(f64, f64)>,
    /// Per artificial episode, the matched transitions as
    /// `(state, next_state)` segments, drawn blue. The jumps, from one matched
    /// transition's next state to the next matched transition's state, are
    /// drawn red.
    pub episodes: Vec<Vec<Segment>>,
}

/// Size of a single figure in pixels (PNG) or user units (SVG).
const FIGURE_SIZE: (u32, u32) = (1000, 700);
/// Size of one panel of [`write_phase_panels`]; panels sit side by side.
const PANEL_SIZE: (u32, u32) = (700, 700);
/// Half-width of an error bar's caps, in pixels.
const CAP_HALF_WIDTH: i32 = 5;
/// Radius of a line figure's point markers, in pixels.
const MARKER_RADIUS: i32 = 4;
/// Fraction of the data's extent added on each side of an automatic range.
const MARGIN: f64 = 0.05;

const FONT_FAMILY: &str = "sans-serif";
/// The line figures' legend text size.
const LEGEND_FONT_SIZE: u32 = 18;
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

const DATA_COLOUR: RGBColor = RGBColor(150, 190, 240);
const EPISODE_COLOUR: RGBColor = RGBColor(0, 0, 220);
const JUMP_COLOUR: RGBColor = RGBColor(220, 0, 0);
const GRID_COLOUR: RGBColor = RGBColor(242, 242, 242);
const BOLD_GRID_COLOUR: RGBColor = RGBColor(210, 210, 210);

/// The paper's colour for a method: RBMS yellow (a gold readable on white),
/// ML blue, trimmed ML gray, tabular ML green, the true model red; safe
/// RBMS and policy search (not in the paper) purple and teal; any other
/// method black.
pub fn method_colour(method: &str) -> RGBColor {
    match method {
        "rbms" => RGBColor(230, 180, 0),
        "rbms-safe" => RGBColor(150, 0, 200),
        "rbms-ps" => RGBColor(0, 170, 170),
        "ml" => RGBColor(0, 0, 255),
        "ml-trimmed" => RGBColor(128, 128, 128),
        "ml-tabular" => RGBColor(0, 160, 0),
        "true-model" => RGBColor(255, 0, 0),
        _ => RGBColor(0, 0, 0),
    }
}

/// Write `<stem>.png` (1000x700) and `<stem>.svg` next to each other; returns
/// the two paths (PNG first).
///
/// Points with a non-finite x or mean are skipped; a non-finite standard
/// error only drops that point's error bar. A figure without any finite
/// point, a non-positive x on a log-scale axis, or an invalid fixed y range
/// is an error, and then nothing is written.
pub fn write_line_figure(fig: &LineFigure, stem: &Path) -> Result<[PathBuf; 2]> {
    let scene = LineScene::new(fig).with_context(|| format!("figure {}", stem.display()))?;
    write_both(stem, FIGURE_SIZE, &scene)
}

/// Write a histogram figure as `<stem>.png` (1000x700) and `<stem>.svg`;
/// returns the two paths (PNG first). Non-finite values are skipped; an
/// empty range, no bins or no finite value at all is an error.
pub fn write_histogram(fig: &HistogramFigure, stem: &Path) -> Result<[PathBuf; 2]> {
    let scene = HistogramScene::new(fig).with_context(|| format!("figure {}", stem.display()))?;
    write_both(stem, FIGURE_SIZE, &scene)
}

/// Write one phase-space figure as `<stem>.png` (1000x700) and `<stem>.svg`;
/// returns the two paths (PNG first). Non-finite points and segments are
/// skipped; a figure with nothing finite is an error.
pub fn write_phase_figure(fig: &PhaseFigure, stem: &Path) -> Result<[PathBuf; 2]> {
    let panel = PhasePanel::new(fig).with_context(|| format!("figure {}", stem.display()))?;
    let scene = PhaseScene {
        x: panel.x.clone(),
        y: panel.y.clone(),
        panels: vec![panel],
    };
    write_both(stem, FIGURE_SIZE, &scene)
}

/// Side-by-side panels (Fig. 2 has two: 5 and 50 episodes of data) in one
/// image, `<stem>.png` and `<stem>.svg`, each panel 700x700. The panels share
/// their axis ranges (the union of all panels' data) so they compare
/// directly.
pub fn write_phase_panels(figs: &[PhaseFigure], stem: &Path) -> Result<[PathBuf; 2]> {
    if figs.is_empty() {
        bail!("figure {}: no phase panels to draw", stem.display());
    }
    let panels = figs
        .iter()
        .enumerate()
        .map(|(i, f)| {
            PhasePanel::new(f).with_context(|| {
                format!("figure {}, panel {} ({:?})", stem.display(), i + 1, f.title)
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let union = |a: Range<f64>, b: Range<f64>| a.start.min(b.start)..a.end.max(b.end);
    let x = panels.iter().map(|p| p.x.clone()).reduce(union);
    let y = panels.iter().map(|p| p.y.clone()).reduce(union);
    let (Some(x), Some(y)) = (x, y) else {
        unreachable!("at least one panel");
    };
    let n = u32::try_from(panels.len()).context("too many phase panels")?;
    let size = (PANEL_SIZE.0.saturating_mul(n), PANEL_SIZE.1);
    write_both(stem, size, &PhaseScene { panels, x, y })
}

/// The legend every figure draws: a framed, translucent box at `position`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    font_size: u32,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT_FAMILY, font_size))
        .draw()
        .map_err(plot_error)
}

// ---------------------------------------------------------------------------
// Output

/// Something drawable on any plotters backend.
trait Scene {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Render `scene` into `<stem>.png` and `<stem>.svg`, each atomically.
fn write_both(stem: &Path, size: (u32, u32), scene: &impl Scene) -> Result<[PathBuf; 2]> {
    ensure_font()?;
    let [png, svg] = figure_paths(stem);
    write_png(&png, size, scene).with_context(|| format!("writing {}", png.display()))?;
    write_svg(&svg, size, scene).with_context(|| format!("writing {}", svg.display()))?;
    Ok([png, svg])
}

fn write_png(path: &Path, size: (u32, u32), scene: &impl Scene) -> Result<()> {
    // The encoder picks the format from the extension, so the temporary name
    // must end in `.png`.
    let tmp = atomic::temp_path(path, ".png")?;
    let drawn = (|| -> Result<()> {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        scene.draw(&root)?;
        root.present().map_err(plot_error)?;
        File::open(&tmp)
            .and_then(|f| f.sync_all())
            .with_context(|| format!("cannot write {}", tmp.display()))
    })();
    match drawn {
        Ok(()) => Ok(atomic::commit(&tmp, path)?),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn write_svg(path: &Path, size: (u32, u32), scene: &impl Scene) -> Result<()> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        scene.draw(&root)?;
        root.present().map_err(plot_error)?;
    }
    Ok(write_atomically(path, |w| w.write_all(text.as_bytes()))?)
}

/// `<stem>.<ext>`, keeping every dot of the stem (`Path::with_extension`
/// would turn experiment `fig5-b0.1`'s CSV into `fig5-b0.csv`).
/// The files a figure of `stem` is written to: `<stem>.png`, `<stem>.svg`.
pub fn figure_paths(stem: &Path) -> [PathBuf; 2] {
    ["png", "svg"].map(|ext| with_extension_appended(stem, ext))
}

pub(crate) fn with_extension_appended(stem: &Path, ext: &str) -> PathBuf {
    let mut s: OsString = stem.as_os_str().to_owned();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

fn plot_error(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("plotting failed: {e}")
}

/// Register the bundled font once, before any drawing.
fn ensure_font() -> Result<()> {
    static INIT: Once = Once::new();
    static OK: AtomicBool = AtomicBool::new(false);
    INIT.call_once(|| {
        let ok = register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok();
        OK.store(ok, Ordering::Release);
    });
    if OK.load(Ordering::Acquire) {
        Ok(())
    } else {
        bail!("the bundled font DejaVuSans.ttf could not be loaded")
    }
}

// ---------------------------------------------------------------------------
// Ranges

/// Finite `(min, max)` of `values`, or `None` if there are none.
fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `lo..hi` widened by [`MARGIN`] on each side (by a unit-ish amount when the
/// extent is a single value).
fn padded((lo, hi): (f64, f64)) -> Range<f64> {
    let span = hi - lo;
    let pad = if span > 0.0 && span.is_finite() {
        span * MARGIN
    } else {
        (lo.abs().max(hi.abs()) * 0.1).max(1.0)
    };
    (lo - pad)..(hi + pad)
}

/// `lo..hi` (both > 0) widened by [`MARGIN`] on each side in log space.
fn padded_log((lo, hi): (f64, f64)) -> Range<f64> {
    let ratio = hi / lo;
    let factor = if ratio > 1.0 && ratio.is_finite() {
        ratio.powf(MARGIN)
    } else {
        1.5
    };
    (lo / factor)..(hi * factor)
}

// ---------------------------------------------------------------------------
// Line figures

/// One series' finite points, sorted by x.
struct LineCurve {
    method: String,
    colour: RGBColor,
    /// `(x, mean, standard error if finite)`.
    points: Vec<(f64, f64, Option<f64>)>,
}

/// A validated line figure with its ranges.
struct LineScene<'a> {
    fig: &'a LineFigure,
    curves: Vec<LineCurve>,
    x: Range<f64>,
    y: Range<f64>,
}

impl<'a> LineScene<'a> {
    fn new(fig: &'a LineFigure) -> Result<Self> {
        let mut curves = Vec::new();
        for s in &fig.series {
            let mut points: Vec<(f64, f64, Option<f64>)> = s
                .points
                .iter()
                .filter(|&&(x, m, _)| x.is_finite() && m.is_finite())
                .map(|&(x, m, se)| (x, m, se.is_finite().then_some(se.abs())))
                .collect();
            if fig.log_x {
                if let Some(&(x, _, _)) = points.iter().find(|p| p.0 <= 0.0) {
                    bail!(
                        "series {:?} has x = {x}, but the log-scale x axis needs every x > 0",
                        s.method
                    );
                }
            }
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            if !points.is_empty() {
                curves.push(LineCurve {
                    method: s.method.clone(),
                    colour: method_colour(&s.method),
                    points,
                });
            }
        }
        let all = || curves.iter().flat_map(|c| c.points.iter());
        let Some(x_extent) = extent(all().map(|p| p.0)) else {
            bail!(
                "figure {:?} has no finite points to plot ({} series)",
                fig.title,
                fig.series.len()
            );
        };
        let x = if fig.log_x {
            padded_log(x_extent)
        } else {
            padded(x_extent)
        };
        let y = match fig.y_range {
            Some((lo, hi)) => {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    bail!("figure {:?}: invalid y range {lo}..{hi}", fig.title);
                }
                lo..hi
            }
            None => {
                let ends = all().flat_map(|&(_, m, se)| {
                    let se = se.unwrap_or(0.0);
                    [m - se, m + se]
                });
                padded(extent(ends).expect("finite means exist"))
            }
        };
        Ok(Self { fig, curves, x, y })
    }

    fn draw_on<DB, XS>(
        &self,
        root: &DrawingArea<DB, Shift>,
        x_spec: XS,
        x_format: Option<&dyn Fn(&f64) -> String>,
    ) -> Result<()>
    where
        DB: DrawingBackend,
        XS: AsRangedCoord<Value = f64>,
        XS::CoordDescType: ValueFormatter<f64>,
    {
        let fig = self.fig;
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(root)
            .caption(&fig.title, (FONT_FAMILY, 28))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(x_spec, self.y.clone())
            .map_err(plot_error)?;
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(fig.x_label.as_str())
            .y_desc(fig.y_label.as_str())
            .axis_desc_style((FONT_FAMILY, 20))
            .label_style((FONT_FAMILY, 16))
            .bold_line_style(BOLD_GRID_COLOUR)
            .light_line_style(GRID_COLOUR)
            .max_light_lines(4);
        if let Some(format) = x_format {
            mesh.x_label_formatter(format);
        }
        mesh.draw().map_err(plot_error)?;

        let (y_lo, y_hi) = (self.y.start, self.y.end);
        let inside = |y: f64| y >= y_lo && y <= y_hi;
        for curve in &self.curves {
            let colour = curve.colour;
            // Lines, clipped to the y range.
            let runs = clipped_runs(&curve.points, y_lo, y_hi, self.fig.log_x);
            chart
                .draw_series(
                    runs.into_iter()
                        .map(|run| PathElement::new(run, colour.stroke_width(2))),
                )
                .map_err(plot_error)?;
            // Error bars: whiskers clamped to the y range, caps where the
            // bar really ends.
            let bars = curve.points.iter().filter_map(|&(x, m, se)| {
                let se = se?;
                let (lo, hi) = ((m - se).max(y_lo), (m + se).min(y_hi));
                (lo < hi).then_some((x, m, se, lo, hi))
            });
            let whiskers = bars
                .clone()
                .map(|(x, _, _, lo, hi)| PathElement::new(vec![(x, lo), (x, hi)], colour));
            chart.draw_series(whiskers).map_err(plot_error)?;
            let caps = bars.flat_map(|(x, m, se, _, _)| {
                [m - se, m + se]
                    .into_iter()
                    .filter(|&y| inside(y))
                    .map(move |y| {
                        EmptyElement::at((x, y))
                            + PathElement::new(
                                vec![(-CAP_HALF_WIDTH, 0), (CAP_HALF_WIDTH, 0)],
                                colour,
                            )
                    })
            });
            chart.draw_series(caps).map_err(plot_error)?;
            // Markers, labelled for the legend.
            let markers = curve
                .points
                .iter()
                .filter(|p| inside(p.1))
                .map(|&(x, m, _)| Circle::new((x, m), MARKER_RADIUS, colour.filled()));
            chart
                .draw_series(markers)
                .map_err(plot_error)?
                .label(curve.method.as_str())
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(-10, 0), (10, 0)], colour.stroke_width(2))
                        + Circle::new((0, 0), MARKER_RADIUS, colour.filled())
                });
        }
        let labels: Vec<&str> = self.curves.iter().map(|c| c.method.as_str()).collect();
        let size = legend_size(&labels, LEGEND_FONT_SIZE)?;
        let (position, _) = self.legend_position(chart.plotting_area().dim_in_pixel(), size);
        draw_legend(&mut chart, position, LEGEND_FONT_SIZE)?;
        Ok(())
    }

    /// Where a legend box of `size` pixels covers the fewest points of
    /// the drawn lines and error bars, in a plotting area of `area`
    /// pixels: the corners and the edges' middles first, then a grid of
    /// positions (the first best wins, so an empty corner is kept). Lines
    /// are sampled every few pixels, and a box is counted as covering a
    /// point a few pixels outside it, so it does not sit on a line.
    /// Returns the position and the points it covers.
    fn legend_position(&self, area: (u32, u32), size: (i32, i32)) -> (SeriesLabelPosition, usize) {
        use SeriesLabelPosition::*;
        let (aw, ah) = (f64::from(area.0), f64::from(area.1));
        let unit_x = |x: f64| {
            if self.fig.log_x {
                (x.ln() - self.x.start.ln()) / (self.x.end.ln() - self.x.start.ln())
            } else {
                (x - self.x.start) / (self.x.end - self.x.start)
            }
        };
        let unit_y = |y: f64| (y - self.y.start) / (self.y.end - self.y.start);
        let pixel = |x: f64, y: f64| (unit_x(x) * aw, (1.0 - unit_y(y)) * ah);
        let mut samples = Vec::new();
        let mut segment = |a: (f64, f64), b: (f64, f64)| {
            let n = ((b.0 - a.0).hypot(b.1 - a.1) / LEGEND_SAMPLE_SPACING)
                .ceil()
                .max(1.0) as usize;
            samples.extend((0..=n).map(|i| {
                let t = i as f64 / n as f64;
                (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
            }));
        };
        for curve in &self.curves {
            let p: Vec<(f64, f64)> = curve.points.iter().map(|&(x, m, _)| pixel(x, m)).collect();
            if let [only] = p[..] {
                segment(only, only);
            }
            for w in p.windows(2) {
                segment(w[0], w[1]);
            }
            for &(x, m, se) in &curve.points {
                if let Some(se) = se {
                    segment(pixel(x, m - se), pixel(x, m + se));
                }
            }
        }
        let (w, h) = size;
        let (right, bottom) = (area.0 as i32 - w - 5, area.1 as i32 - h - 5);
        let named = [
            (UpperLeft, 5, 5),
            (UpperRight, right, 5),
            (LowerLeft, 5, bottom),
            (LowerRight, right, bottom),
            (MiddleRight, right, bottom / 2 + 2),
            (MiddleLeft, 5, bottom / 2 + 2),
            (UpperMiddle, right / 2 + 2, 5),
            (LowerMiddle, right / 2 + 2, bottom),
        ];
        let steps = LEGEND_GRID_STEPS as i32;
        let grid = (0..=steps).flat_map(|j| {
            (0..=steps).map(move |i| {
                let (x, y) = (5 + i * (right - 5) / steps, 5 + j * (bottom - 5) / steps);
                (Coordinate(x, y), x, y)
            })
        });
        let pad = LEGEND_CLEARANCE;
        let covered = |&(_, x0, y0): &(SeriesLabelPosition, i32, i32)| {
            let (x0, y0) = (f64::from(x0) - pad, f64::from(y0) - pad);
            let (x1, y1) = (x0 + f64::from(w) + 2.0 * pad, y0 + f64::from(h) + 2.0 * pad);
            samples
                .iter()
                .filter(|&&(x, y)| (x0..=x1).contains(&x) && (y0..=y1).contains(&y))
                .count()
        };
        let candidates: Vec<_> = named.into_iter().chain(grid).collect();
        let best = candidates.iter().map(covered).min().unwrap_or(0);
        let (position, _, _) = candidates
            .into_iter()
            .find(|c| covered(c) == best)
            .expect("candidates are not empty");
        (position, best)
    }
}

/// Pixels between the samples of a line when placing the legend.
const LEGEND_SAMPLE_SPACING: f64 = 3.0;
/// Pixels a line keeps clear of the legend box where it can.
const LEGEND_CLEARANCE: f64 = 6.0;
/// Positions along each axis of the grid the legend may be placed on.
const LEGEND_GRID_STEPS: usize = 20;

/// The legend box plotters draws for `labels` at `font_size`, in pixels:
/// the text, the marker column (30) and a margin of 10 on each side.
fn legend_size(labels: &[&str], font_size: u32) -> Result<(i32, i32)> {
    let mut text = MultiLineText::<(i32, i32), &str>::new((0, 0), (FONT_FAMILY, font_size));
    for label in labels {
        text.push_line(*label);
    }
    let (w, h) = text
        .estimate_dimension()
        .map_err(|e| anyhow!("measuring the legend: {e:?}"))?;
    Ok((w + 30 + 20, h + 20))
}

impl Scene for LineScene<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        if self.fig.log_x {
            // Over a decade or more, label only 1, 2 and 5 times powers of
            // ten: plotters' own log labels crowd each other.
            // Consecutive key points can round to the same label (99.99
            // and 100): keep the first.
            let last = std::cell::RefCell::new(String::new());
            let dedup = |x: &f64| {
                let label = log_tick_label(x);
                if label.is_empty() || *last.borrow() == label {
                    return String::new();
                }
                last.replace(label.clone());
                label
            };
            let format: &dyn Fn(&f64) -> String = &dedup;
            let wide = self.x.end / self.x.start >= 10.0;
            self.draw_on(
                root,
                (self.x.start..self.x.end).log_scale(),
                wide.then_some(format),
            )
        } else {
            self.draw_on(root, self.x.clone(), None)
        }
    }
}

/// A log axis tick label: `x` if it is 1, 2 or 5 times a power of ten
/// (written without a spurious fraction), else nothing.
fn log_tick_label(x: &f64) -> String {
    let x = *x;
    if !(x.is_finite() && x > 0.0) {
        return String::new();
    }
    let exponent = x.log10().floor();
    let mantissa = x / 10f64.powf(exponent);
    let Some(m) = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .find(|m| (mantissa - m).abs() < 1e-6 * m)
    else {
        return String::new();
    };
    let value = m * 10f64.powf(exponent);
    let decimals = if value >= 1.0 {
        0
    } else {
        (-value.log10().floor()) as usize
    };
    format!("{value:.decimals$}")
}

/// The polyline through `points` (sorted by x), clipped to `y_lo..=y_hi`, as
/// runs of connected points. On a log x axis the clipped ends are
/// interpolated in log x so that they lie on the drawn straight segments.
fn clipped_runs(
    points: &[(f64, f64, Option<f64>)],
    y_lo: f64,
    y_hi: f64,
    log_x: bool,
) -> Vec<Vec<(f64, f64)>> {
    let at = |(x0, y0): (f64, f64), (x1, y1): (f64, f64), t: f64| {
        let x = if log_x {
            x0 * (x1 / x0).powf(t)
        } else {
            x0 + (x1 - x0) * t
        };
        (x, y0 + (y1 - y0) * t)
    };
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut push = |a: (f64, f64), b: (f64, f64)| match runs.last_mut() {
        Some(run) if run.last() == Some(&a) => run.push(b),
        _ => runs.push(vec![a, b]),
    };
    for pair in points.windows(2) {
        let (a, b) = ((pair[0].0, pair[0].1), (pair[1].0, pair[1].1));
        // Parametric clip of the segment a + t (b - a), t in [0, 1], in y.
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        let dy = b.1 - a.1;
        if dy == 0.0 {
            if a.1 < y_lo || a.1 > y_hi {
                continue;
            }
        } else {
            let (ta, tb) = ((y_lo - a.1) / dy, (y_hi - a.1) / dy);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
            if t0 > t1 {
                continue;
            }
        }
        let start = if t0 > 0.0 { at(a, b, t0) } else { a };
        let end = if t1 < 1.0 { at(a, b, t1) } else { b };
        push(start, end);
    }
    if points.len() == 1 {
        let (x, y, _) = points[0];
        if y >= y_lo && y <= y_hi {
            runs.push(vec![(x, y)]);
        }
    }
    runs
}

// ---------------------------------------------------------------------------
// Phase figures

/// A validated phase-space panel: finite points and segments, and the extent
/// of its data.
struct PhasePanel<'a> {
    fig: &'a PhaseFigure,
    points: Vec<(f64, f64)>,
    segments: Vec<[(f64, f64); 2]>,
    jumps: Vec<[(f64, f64); 2]>,
    x: Range<f64>,
    y: Range<f64>,
}

fn finite_point(p: (f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

impl<'a> PhasePanel<'a> {
    fn new(fig: &'a PhaseFigure) -> Result<Self> {
        let points: Vec<_> = fig
            .data_points
            .iter()
            .copied()
            .filter(|&p| finite_point(p))
            .collect();
        let mut segments = Vec::new();
        let mut jumps = Vec::new();
        for episode in &fig.episodes {
            for (i, &(s, s_next)) in episode.iter().enumerate() {
                if finite_point(s) && finite_point(s_next) {
                    segments.push([s, s_next]);
                }
                if let Some(&(following, _)) = episode.get(i + 1) {
                    if finite_point(s_next) && finite_point(following) && s_next != following {
                        jumps.push([s_next, following]);
                    }
                }
            }
        }
        let all = || {
            points
                .iter()
                .copied()
                .chain(segments.iter().chain(jumps.iter()).flatten().copied())
        };
        let (Some(x), Some(y)) = (extent(all().map(|p| p.0)), extent(all().map(|p| p.1))) else {
            bail!("phase figure {:?} has no finite points to plot", fig.title);
        };
        Ok(Self {
            fig,
            x: padded(x),
            y: padded(y),
            points,
            segments,
            jumps,
        })
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        x: &Range<f64>,
        y: &Range<f64>,
    ) -> Result<()> {
        let fig = self.fig;
        area.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(area)
            .caption(&fig.title, (FONT_FAMILY, 26))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(x.clone(), y.clone())
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc(fig.x_label.as_str())
            .y_desc(fig.y_label.as_str())
            .axis_desc_style((FONT_FAMILY, 20))
            .label_style((FONT_FAMILY, 16))
            .bold_line_style(BOLD_GRID_COLOUR)
            .light_line_style(GRID_COLOUR)
            .max_light_lines(4)
            .draw()
            .map_err(plot_error)?;
        if !self.points.is_empty() {
            chart
                .draw_series(
                    self.points
                        .iter()
                        .map(|&p| Circle::new(p, 1, DATA_COLOUR.filled())),
                )
                .map_err(plot_error)?
                .label("logged transitions")
                .legend(|(x, y)| Circle::new((x, y), 3, DATA_COLOUR.filled()));
        }
        if !self.segments.is_empty() {
            chart
                .draw_series(
                    self.segments
                        .iter()
                        .map(|s| PathElement::new(s.to_vec(), EPISODE_COLOUR.stroke_width(2))),
                )
                .map_err(plot_error)?
                .label("matched transitions")
                .legend(|(x, y)| {
                    PathElement::new(
                        vec![(x - 10, y), (x + 10, y)],
                        EPISODE_COLOUR.stroke_width(2),
                    )
                });
        }
        if !self.jumps.is_empty() {
            chart
                .draw_series(
                    self.jumps
                        .iter()
                        .map(|s| PathElement::new(s.to_vec(), JUMP_COLOUR)),
                )
                .map_err(plot_error)?
                .label("jumps")
                .legend(|(x, y)| PathElement::new(vec![(x - 10, y), (x + 10, y)], JUMP_COLOUR));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 16)?;
        Ok(())
    }
}

/// A validated histogram figure: per series, its count in each bin.
struct HistogramScene<'a> {
    fig: &'a HistogramFigure,
    counts: Vec<Vec<usize>>,
}

impl<'a> HistogramScene<'a> {
    fn new(fig: &'a HistogramFigure) -> Result<Self> {
        let (lo, hi) = fig.x_range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) || fig.bins == 0 {
            bail!(
                "histogram {:?}: invalid range {lo}..{hi} or {} bins",
                fig.title,
                fig.bins
            );
        }
        let width = (hi - lo) / fig.bins as f64;
        let counts: Vec<Vec<usize>> = fig
            .series
            .iter()
            .map(|s| {
                let mut c = vec![0; fig.bins];
                for v in s.values.iter().filter(|v| v.is_finite()) {
                    let bin = ((v - lo) / width).floor().clamp(0.0, (fig.bins - 1) as f64);
                    c[bin as usize] += 1;
                }
                c
            })
            .collect();
        if counts.iter().flatten().all(|&c| c == 0) {
            bail!("histogram {:?} has no finite values", fig.title);
        }
        Ok(Self { fig, counts })
    }
}

impl Scene for HistogramScene<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let fig = self.fig;
        let (lo, hi) = fig.x_range;
        let width = (hi - lo) / fig.bins as f64;
        let top = self.counts.iter().flatten().copied().max().unwrap_or(1) as f64;
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(root)
            .caption(&fig.title, (FONT_FAMILY, 28))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(lo..hi, 0.0..top * (1.0 + 2.0 * MARGIN))
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc(fig.x_label.as_str())
            .y_desc("draws")
            .y_label_formatter(&|v| format!("{v:.0}"))
            .axis_desc_style((FONT_FAMILY, 20))
            .label_style((FONT_FAMILY, 16))
            .bold_line_style(BOLD_GRID_COLOUR)
            .light_line_style(GRID_COLOUR)
            .max_light_lines(4)
            .draw()
            .map_err(plot_error)?;
        // Series side by side within each bin, so none hides another.
        let slot = width / fig.series.len().max(1) as f64;
        for (k, (s, counts)) in fig.series.iter().zip(&self.counts).enumerate() {
            let colour = s.colour;
            let bars = counts
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .map(|(b, &c)| {
                    let x0 = lo + b as f64 * width + k as f64 * slot;
                    Rectangle::new([(x0, 0.0), (x0 + slot, c as f64)], colour.mix(0.8).filled())
                });
            chart
                .draw_series(bars)
                .map_err(plot_error)?
                .label(s.label.as_str())
                .legend(move |(x, y)| {
                    Rectangle::new([(x - 8, y - 6), (x + 8, y + 6)], colour.mix(0.8).filled())
                });
            if let Some((label, v)) = s.marker.as_ref().filter(|(_, v)| v.is_finite()) {
                let v = v.clamp(lo, hi);
                chart
                    .draw_series([PathElement::new(
                        vec![(v, 0.0), (v, top * (1.0 + MARGIN))],
                        colour.stroke_width(3),
                    )])
                    .map_err(plot_error)?
                    .label(label.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y - 8), (x, y + 8)], colour.stroke_width(3))
                    });
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperMiddle, 18)?;
        Ok(())
    }
}

/// Phase panels side by side, sharing their axis ranges.
struct PhaseScene<'a> {
    panels: Vec<PhasePanel<'a>>,
    x: Range<f64>,
    y: Range<f64>,
}

impl Scene for PhaseScene<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        root.fill(&WHITE).map_err(plot_error)?;
        let areas = root.split_evenly((1, self.panels.len()));
        for (panel, area) in self.panels.iter().zip(&areas) {
            panel.draw(area, &self.x, &self.y)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

    fn series(method: &str, points: &[(f64, f64, f64)]) -> Series {
        Series {
            method: method.to_string(),
            points: points.to_vec(),
        }
    }

    fn line_figure(log_x: bool, series: Vec<Series>) -> LineFigure {
        LineFigure {
            title: "Mountain car".to_string(),
            x_label: "episodes of data".to_string(),
            y_label: "return".to_string(),
            log_x,
            y_range: Some((-500.0, 0.0)),
            series,
        }
    }

    fn sweep() -> Vec<Series> {
        vec![
            series(
                "rbms",
                &[
                    (50.0, -150.0, 10.0),
                    (10.0, -300.0, 25.0),
                    (500.0, -110.0, 3.0),
                ],
            ),
            series(
                "ml",
                &[
                    (10.0, -450.0, 30.0),
                    (50.0, -400.0, f64::NAN),
                    (500.0, -380.0, 5.0),
                ],
            ),
            series("true-model", &[(10.0, -100.0, 0.0), (500.0, -100.0, 0.0)]),
        ]
    }

    fn phase_figure(title: &str, n: usize) -> PhaseFigure {
        let data_points = (0..200)
            .map(|i| {
                let t = i as f64 / 20.0;
                (t.sin() * 0.8 - 0.3, (t * 1.3).cos() * 0.05)
            })
            .collect();
        let episodes = (0..n)
            .map(|e| {
                (0..30)
                    .map(|k| {
                        let t = (e * 30 + k) as f64 / 25.0;
                        let s = (t.sin() * 0.8 - 0.3, t.cos() * 0.05);
                        let s2 = ((t + 0.03).sin() * 0.8 - 0.3, (t + 0.03).cos() * 0.05);
                        (s, s2)
                    })
                    .collect()
            })
            .collect();
        PhaseFigure {
            title: title.to_string(),
            x_label: "position".to_string(),
            y_label: "velocity".to_string(),
            data_points,
            episodes,
        }
    }

    /// Both files exist, the PNG is a real, non-trivial PNG; returns the SVG.
    fn check_outputs(paths: &[PathBuf; 2], stem: &Path) -> String {
        assert_eq!(paths[0], with_extension_appended(stem, "png"));
        assert_eq!(paths[1], with_extension_appended(stem, "svg"));
        let png = std::fs::read(&paths[0]).unwrap();
        assert!(png.starts_with(PNG_SIGNATURE), "not a PNG");
        assert!(
            png.len() > 5 * 1024,
            "PNG suspiciously small: {} bytes",
            png.len()
        );
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        assert!(
            svg.starts_with("<svg"),
            "not an SVG: {}",
            &svg[..50.min(svg.len())]
        );
        // No temporary files left behind.
        let dir = stem.parent().unwrap();
        for entry in std::fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.starts_with('.'), "temporary file left: {name}");
        }
        svg
    }

    fn stroke_colour(c: RGBColor) -> String {
        format!("stroke=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2)
    }

    /// Count of line-like SVG elements (`<line`, `<polyline`, `<path`)
    /// stroked in `colour`.
    fn lines_in(svg: &str, colour: RGBColor) -> usize {
        let stroke = stroke_colour(colour);
        svg.lines()
            .filter(|l| {
                let l = l.trim_start();
                (l.starts_with("<line") || l.starts_with("<polyline") || l.starts_with("<path"))
                    && l.to_ascii_uppercase()
                        .contains(&stroke.to_ascii_uppercase())
            })
            .count()
    }

    #[test]
    fn line_figure_writes_png_and_svg_with_legend_and_lines() {
        let dir = tempfile::tempdir().unwrap();
        for log_x in [false, true] {
            let stem = dir.path().join(format!("sweep-{log_x}"));
            let fig = line_figure(log_x, sweep());
            let paths = write_line_figure(&fig, &stem).unwrap();
            let svg = check_outputs(&paths, &stem);
            assert!(svg.contains("Mountain car"));
            assert!(svg.contains("episodes of data") && svg.contains("return"));
            for s in &fig.series {
                assert!(svg.contains(&format!(">{}<", s.method)) || svg.contains(&s.method));
                let colour = method_colour(&s.method);
                // Line + whiskers + caps + legend: several per series.
                assert!(
                    lines_in(&svg, colour) >= 2,
                    "too few lines for {} in\n{svg}",
                    s.method
                );
            }
        }
    }

    /// The legend goes where the lines are not, in the pixels it is drawn
    /// in: an empty corner when there is one; fig5's shape (lines along the
    /// top and the bottom) leaves the middle of an edge; and in the quick
    /// Fig. 3(a)'s (lines along the top, ML's along the bottom, one falling
    /// between with wide error bars) the legend covers no point, where a
    /// box of the wrong size put it on ML's line.
    #[test]
    fn legend_avoids_the_lines() {
        ensure_font().unwrap();
        let place = |log_x, series| {
            let fig = line_figure(log_x, series);
            let scene = LineScene::new(&fig).unwrap();
            let labels: Vec<&str> = scene.curves.iter().map(|c| c.method.as_str()).collect();
            let size = legend_size(&labels, LEGEND_FONT_SIZE).unwrap();
            let (position, covered) = scene.legend_position((880, 560), size);
            (format!("{position:?}"), covered)
        };
        let top = |m: &str| series(m, &[(10.0, -5.0, 0.0), (316.0, -5.0, 0.0)]);
        let bottom = series("ml-tabular", &[(10.0, -495.0, 0.0), (316.0, -490.0, 0.0)]);
        assert_eq!(
            place(true, vec![top("ml"), top("rbms"), bottom]),
            ("MiddleRight".into(), 0)
        );
        // A curve falling from the upper left to the lower right.
        let falling = series("rbms", &[(0.0, -10.0, 0.0), (1.0, -490.0, 0.0)]);
        assert_eq!(place(false, vec![falling]), ("UpperRight".into(), 0));
        // Nothing in the way: the upper left.
        let flat = series("ml", &[(0.0, -250.0, 0.0), (1.0, -250.0, 0.0)]);
        assert_eq!(place(false, vec![flat]), ("UpperLeft".into(), 0));
        let near_top = |m: &str, at_end: f64| {
            series(
                m,
                &[(0.0, -100.0, 1.4), (0.01, -108.0, 0.3), (0.03, at_end, 1.5)],
            )
        };
        let quick_fig3a = vec![
            near_top("true-model", -130.0),
            series(
                "ml",
                &[(0.0, -500.0, 0.0), (0.01, -500.0, 0.0), (0.03, -500.0, 0.0)],
            ),
            near_top("ml-trimmed", -192.0),
            near_top("rbms", -137.0),
            near_top("rbms-safe", -137.0),
            series(
                "rbms-ps",
                &[
                    (0.0, -113.5, 0.9),
                    (0.01, -203.6, 36.5),
                    (0.03, -365.2, 8.9),
                ],
            ),
            near_top("ml-tabular", -136.6),
        ];
        let (position, covered) = place(false, quick_fig3a);
        assert_eq!(
            covered, 0,
            "the legend at {position} covers {covered} points"
        );
    }

    #[test]
    fn line_figure_with_automatic_y_range_and_single_points() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("auto");
        let mut fig = line_figure(false, vec![series("ml-trimmed", &[(3.0, 7.0, 0.5)])]);
        fig.series
            .push(series("ml-tabular", &[(-2.0, 1.0, 0.1), (4.0, 2.0, 0.2)]));
        fig.series
            .push(series("other", &[(f64::INFINITY, 1.0, 0.1)]));
        fig.y_range = None;
        let paths = write_line_figure(&fig, &stem).unwrap();
        let svg = check_outputs(&paths, &stem);
        assert!(svg.contains("ml-trimmed") && svg.contains("ml-tabular"));
        // A series without finite points has no legend entry.
        assert!(!svg.contains(">other<"));
    }

    #[test]
    fn log_x_with_non_positive_x_is_an_error_naming_the_series() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("bad");
        let mut series = sweep();
        series[1].points.push((0.0, -400.0, 1.0));
        let err = write_line_figure(&line_figure(true, series), &stem).unwrap_err();
        let message = format!("{err:#}");
        assert!(message.contains("\"ml\""), "{message}");
        assert!(message.contains("log"), "{message}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn figures_without_finite_points_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("nan");
        let nan = f64::NAN;
        let fig = line_figure(
            false,
            vec![series(
                "rbms",
                &[(nan, 1.0, 1.0), (1.0, nan, 1.0), (nan, nan, nan)],
            )],
        );
        let message = format!("{:#}", write_line_figure(&fig, &stem).unwrap_err());
        assert!(message.contains("no finite points"), "{message}");
        let empty = line_figure(true, vec![]);
        assert!(write_line_figure(&empty, &stem).is_err());

        let phase = PhaseFigure {
            title: "nothing".to_string(),
            x_label: "x".to_string(),
            y_label: "y".to_string(),
            data_points: vec![(nan, 0.0)],
            episodes: vec![vec![((0.0, nan), (f64::INFINITY, 1.0))]],
        };
        let message = format!("{:#}", write_phase_figure(&phase, &stem).unwrap_err());
        assert!(message.contains("no finite points"), "{message}");
        assert!(write_phase_panels(&[phase_figure("ok", 1), phase], &stem).is_err());
        assert!(write_phase_panels(&[], &stem).is_err());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn invalid_fixed_y_range_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let mut fig = line_figure(false, sweep());
        fig.y_range = Some((0.0, -500.0));
        assert!(write_line_figure(&fig, &dir.path().join("y")).is_err());
    }

    #[test]
    fn phase_figure_and_panels_write_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("phase");
        let fig = phase_figure("5 episodes", 3);
        let svg = check_outputs(&write_phase_figure(&fig, &stem).unwrap(), &stem);
        assert!(svg.contains("5 episodes") && svg.contains("position"));
        assert!(svg.contains("jumps") && svg.contains("matched transitions"));
        assert!(lines_in(&svg, EPISODE_COLOUR) >= 3 * 30);
        assert!(lines_in(&svg, JUMP_COLOUR) >= 1);

        let stem = dir.path().join("fig2");
        let figs = [
            phase_figure("5 episodes", 2),
            phase_figure("50 episodes", 4),
        ];
        let svg = check_outputs(&write_phase_panels(&figs, &stem).unwrap(), &stem);
        assert!(svg.contains("5 episodes") && svg.contains("50 episodes"));
        assert!(svg.contains("width=\"1400\""), "{}", &svg[..200]);
        assert!(lines_in(&svg, EPISODE_COLOUR) >= 6 * 30);
    }

    #[test]
    fn rewriting_replaces_the_old_files() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("again");
        let first = line_figure(false, sweep());
        write_line_figure(&first, &stem).unwrap();
        let mut second = first.clone();
        second.title = "Second version".to_string();
        let paths = write_line_figure(&second, &stem).unwrap();
        let svg = check_outputs(&paths, &stem);
        assert!(svg.contains("Second version"));
    }

    #[test]
    fn log_ticks_label_one_two_five() {
        let labels: Vec<String> = [10.0, 20.0, 30.0, 50.0, 100.0, 0.05, 0.07, 5e4]
            .iter()
            .map(log_tick_label)
            .collect();
        assert_eq!(labels, ["10", "20", "", "50", "100", "0.05", "", "50000"]);
    }

    #[test]
    fn histogram_counts_every_finite_value_once_and_rejects_nonsense() {
        let fig = HistogramFigure {
            title: "Sensitivity".into(),
            x_label: "return".into(),
            x_range: (-500.0, 0.0),
            bins: 5,
            series: vec![
                HistogramSeries {
                    label: "true system".into(),
                    colour: RGBColor(200, 60, 0),
                    // Bins of 100 from -500; -600 and 10 fall outside and
                    // count in the end bins; -100 opens the last bin.
                    values: vec![-600.0, -450.0, -120.0, -100.0, 10.0, f64::NAN],
                    marker: Some(("ML".into(), -500.0)),
                },
                HistogramSeries {
                    label: "MFMC".into(),
                    colour: RGBColor(0, 110, 200),
                    values: vec![-250.0],
                    marker: None,
                },
            ],
        };
        let scene = HistogramScene::new(&fig).unwrap();
        assert_eq!(scene.counts, vec![vec![2, 0, 0, 1, 2], vec![0, 0, 1, 0, 0]]);
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("hist");
        let svg = check_outputs(&write_histogram(&fig, &stem).unwrap(), &stem);
        assert!(svg.contains("Sensitivity") && svg.contains("MFMC") && svg.contains("ML"));
        let empty = HistogramFigure {
            series: vec![],
            ..fig.clone()
        };
        assert!(HistogramScene::new(&empty).is_err());
        let backwards = HistogramFigure {
            x_range: (0.0, -1.0),
            ..fig
        };
        assert!(write_histogram(&backwards, &dir.path().join("bad")).is_err());
        assert!(!dir.path().join("bad.png").exists());
    }

    #[test]
    fn method_colours_follow_the_paper() {
        assert_eq!(method_colour("rbms"), RGBColor(230, 180, 0));
        assert_eq!(method_colour("ml"), RGBColor(0, 0, 255));
        assert_eq!(method_colour("ml-trimmed"), RGBColor(128, 128, 128));
        assert_eq!(method_colour("ml-tabular"), RGBColor(0, 160, 0));
        assert_eq!(method_colour("true-model"), RGBColor(255, 0, 0));
        assert_eq!(method_colour("something else"), RGBColor(0, 0, 0));
    }

    #[test]
    fn clipping_keeps_lines_inside_the_y_range() {
        let pts = [
            (1.0, -600.0, None),
            (10.0, -100.0, None),
            (100.0, 50.0, None),
        ];
        let runs = clipped_runs(&pts, -500.0, 0.0, true);
        assert_eq!(runs.len(), 1);
        let run = &runs[0];
        assert_eq!(run.len(), 3);
        assert!(run.iter().all(|&(_, y)| (-500.0..=0.0).contains(&y)));
        assert!((run[0].1 + 500.0).abs() < 1e-9 && (run[2].1).abs() < 1e-9);
        // Entirely outside: nothing.
        let out = [(1.0, 5.0, None), (2.0, 6.0, None)];
        assert!(clipped_runs(&out, -1.0, 1.0, false).is_empty());
    }
}
