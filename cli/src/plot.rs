//! Plots of benchmark results, drawn with `plotters` into an RGB buffer and written as PNG:
//! render time against error with each scene's Pareto front, rays per second per scene and
//! backend, and log-log scaling of render time against triangle and pixel count with fitted
//! slopes. Data flows one way: [`crate::bench`] results in, image files out. The analysis
//! ([`pareto_front`], [`fit_power_law`]) is pure and tested on its own.
//!
//! Text needs a font: DejaVu Sans (or another TrueType font from a few usual paths, or the file
//! `GRIDTRACE_FONT` names) is loaded at run time. Without one the plots are drawn without any
//! text (axes, grid, points and lines only), and [`PlotReport::font`] says so.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::combinators::{LogCoord, WithKeyPoints};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::bench::BenchResult;
use gridtrace::error::{Error, Result};
use gridtrace::output;

/// Plot size in pixels.
pub const SIZE: (u32, u32) = (800, 500);

/// Font files tried in order when `GRIDTRACE_FONT` is not set.
pub const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// The plot files [`write_plots`] writes, in order.
pub const PLOT_FILES: [&str; 4] = ["time-vs-error.png", "mrays.png", "scaling-triangles.png", "scaling-pixels.png"];

/// Indices of the points not dominated by any other (no other point is at most as large in both
/// coordinates and smaller in one), sorted by x. Both coordinates are costs (smaller is better:
/// time and error). Of equal points only the first is kept; non-finite points are ignored.
pub fn pareto_front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> =
        (0..points.len()).filter(|&i| points[i].0.is_finite() && points[i].1.is_finite()).collect();
    order.sort_by(|&a, &b| {
        points[a].0.total_cmp(&points[b].0).then(points[a].1.total_cmp(&points[b].1)).then(a.cmp(&b))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in order {
        // Sorted by x, then y: a point is on the front exactly when its y beats every point before it.
        if points[i].1 < best {
            best = points[i].1;
            front.push(i);
        }
    }
    front
}

/// A least-squares fit of `y = scale * x^slope` on log-log axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PowerFit {
    /// The exponent: the slope of the line through `(ln x, ln y)`.
    pub slope: f64,
    /// The factor `exp(intercept)`.
    pub scale: f64,
    /// Coefficient of determination of the log-log line (1 when every point lies on it).
    pub r2: f64,
    /// Points fitted.
    pub points: usize,
}

impl PowerFit {
    /// The fitted `y` at `x`.
    pub fn eval(&self, x: f64) -> f64 {
        self.scale * x.powf(self.slope)
    }
}

/// Fits `y = scale * x^slope` by least squares on `(ln x, ln y)`. Points with a non-positive or
/// non-finite coordinate are left out; `None` when fewer than two distinct x values remain.
pub fn fit_power_law(points: &[(f64, f64)]) -> Option<PowerFit> {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite() && *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = logs.len() as f64;
    if logs.len() < 2 {
        return None;
    }
    let (mx, my) = (logs.iter().map(|p| p.0).sum::<f64>() / n, logs.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = logs.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx <= 1e-12 * (1.0 + mx * mx) {
        return None;
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let residual: f64 = logs.iter().map(|p| (p.1 - intercept - slope * p.0).powi(2)).sum();
    let r2 = if syy > 0.0 { 1.0 - residual / syy } else { 1.0 };
    Some(PowerFit { slope, scale: intercept.exp(), r2, points: logs.len() })
}

/// Which scaling series.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scaling {
    /// Render time against triangle count (`scaling-triangles` rows).
    Triangles,
    /// Render time against pixel count (`scaling-pixels` rows).
    Pixels,
}

impl Scaling {
    /// The `series` of the rows.
    pub fn series(self) -> &'static str {
        match self {
            Scaling::Triangles => "scaling-triangles",
            Scaling::Pixels => "scaling-pixels",
        }
    }

    fn x(self, r: &BenchResult) -> f64 {
        match self {
            Scaling::Triangles => r.triangles as f64,
            Scaling::Pixels => r.width as f64 * r.height as f64,
        }
    }
}

/// One fitted line of a scaling series.
#[derive(Clone, Debug)]
pub struct ScalingFit {
    /// What was fitted, e.g. `render, baseline (cpu)`.
    pub label: String,
    /// The `(x, y)` points (x: triangles or pixels, y: milliseconds).
    pub points: Vec<(f64, f64)>,
    /// The fit, when there are enough points.
    pub fit: Option<PowerFit>,
}

/// The fitted lines of a scaling series: the median render time per configuration, and for the
/// triangle series also the grid build time of the first configuration (built on the CPU for
/// every backend; measured once per scene, so noisier).
pub fn scaling_fits(results: &[BenchResult], scaling: Scaling) -> Vec<ScalingFit> {
    let rows: Vec<&BenchResult> = results.iter().filter(|r| r.series == scaling.series()).collect();
    let mut configs: Vec<(String, String)> = Vec::new();
    for r in &rows {
        let key = (r.config.name.clone(), r.config.backend.clone());
        if !configs.contains(&key) {
            configs.push(key);
        }
    }
    let mut fits = Vec::new();
    let mut add = |label: String, points: Vec<(f64, f64)>| {
        let fit = fit_power_law(&points);
        fits.push(ScalingFit { label, points, fit });
    };
    for (k, (name, backend)) in configs.iter().enumerate() {
        let mine: Vec<&&BenchResult> =
            rows.iter().filter(|r| &r.config.name == name && &r.config.backend == backend).collect();
        add(format!("render, {name} ({backend})"), mine.iter().map(|r| (scaling.x(r), r.render_ms_median)).collect());
        // The grid is built on the CPU for every backend: one build line, the first configuration's.
        if scaling == Scaling::Triangles && k == 0 {
            add(format!("grid build (CPU), {name}"), mine.iter().map(|r| (scaling.x(r), r.build_ms)).collect());
        }
    }
    fits
}

/// What [`write_plots`] did.
#[derive(Clone, Debug, Default)]
pub struct PlotReport {
    /// Files written.
    pub written: Vec<PathBuf>,
    /// Plots not written, each with the reason (no data for it).
    pub skipped: Vec<String>,
    /// The font the labels use, `None` when none was found (the plots then have no text).
    pub font: Option<PathBuf>,
}

/// Creates `dir` if needed and checks that the plots can be written there, before any work.
pub fn prepare_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Output {
        path: dir.to_owned(),
        message: format!("cannot create the plot directory: {e}"),
    })?;
    for name in PLOT_FILES {
        output::check_writable(&dir.join(name))?;
    }
    Ok(())
}

/// Writes every plot that has data into `dir` (see [`PLOT_FILES`]).
pub fn write_plots(dir: &Path, results: &[BenchResult]) -> Result<PlotReport> {
    prepare_dir(dir)?;
    let font = font();
    let mut report = PlotReport { font: font.clone(), ..Default::default() };
    let labels = font.is_some();
    let plots = [Plot::TimeVsError, Plot::Mrays, Plot::Scaling(Scaling::Triangles), Plot::Scaling(Scaling::Pixels)];
    for (name, plot) in PLOT_FILES.iter().zip(plots) {
        let path = dir.join(name);
        let has_data = match plot {
            Plot::TimeVsError => has_errors(results),
            Plot::Mrays => has_sweep(results),
            Plot::Scaling(s) => has_series(results, s),
        };
        if !has_data {
            report.skipped.push(format!("{name}: no rows for it in this sweep"));
            continue;
        }
        let (w, h) = SIZE;
        let mut buf = vec![255u8; w as usize * h as usize * 3];
        {
            let area = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
            let drawn = area
                .fill(&WHITE)
                .map_err(e)
                .and_then(|_| match plot {
                    Plot::TimeVsError => time_vs_error(&area, results, labels),
                    Plot::Mrays => mrays(&area, results, labels),
                    Plot::Scaling(s) => scaling(&area, results, s, labels),
                })
                .and_then(|_| area.present().map_err(e));
            drawn
                .map_err(|message| Error::Output { path: path.clone(), message: format!("cannot draw: {message}") })?;
        }
        output::write_srgb8(&path, w, h, &buf)?;
        report.written.push(path);
    }
    Ok(report)
}

type PlotResult = std::result::Result<(), String>;

#[derive(Clone, Copy)]
enum Plot {
    TimeVsError,
    Mrays,
    Scaling(Scaling),
}

/// Registers the first readable font as plotters' `sans-serif` (once per process).
fn font() -> Option<PathBuf> {
    static FONT: OnceLock<Option<PathBuf>> = OnceLock::new();
    FONT.get_or_init(|| {
        let candidates: Vec<PathBuf> = match std::env::var_os("GRIDTRACE_FONT") {
            Some(p) => vec![PathBuf::from(p)],
            None => FONT_PATHS.iter().map(PathBuf::from).collect(),
        };
        candidates.into_iter().find(|path| {
            let Ok(bytes) = std::fs::read(path) else { return false };
            // plotters keeps fonts for the whole process: the bytes live as long.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        })
    })
    .clone()
}

/// A sweep row with a positive error (an image equal to its reference has none to plot on a log axis).
fn has_error(r: &BenchResult) -> bool {
    r.series == "sweep" && r.flip.is_some_and(|f| f > 0.0) && r.render_ms_median > 0.0
}

fn has_errors(results: &[BenchResult]) -> bool {
    results.iter().any(has_error)
}

fn has_sweep(results: &[BenchResult]) -> bool {
    results.iter().any(|r| r.series == "sweep" && r.mrays_per_s > 0.0)
}

fn has_series(results: &[BenchResult], s: Scaling) -> bool {
    scaling_fits(results, s).iter().any(|f| !f.points.is_empty())
}

/// Distinct colors (matplotlib's tab10).
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Scene names in order of first appearance among `rows`.
fn scene_names<'a>(rows: impl Iterator<Item = &'a BenchResult>) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        if !names.contains(&r.scene) {
            names.push(r.scene.clone());
        }
    }
    names
}

/// Short numbers for log axes: 1.5k, 4M, 0.02.
fn short(v: f64) -> String {
    let a = v.abs();
    let (value, suffix) = if a >= 1e6 {
        (v / 1e6, "M")
    } else if a >= 1e3 {
        (v / 1e3, "k")
    } else {
        (v, "")
    };
    // Three significant digits, trailing zeros dropped.
    let digits = if value == 0.0 { 0 } else { (2 - value.abs().log10().floor() as i32).clamp(0, 6) as usize };
    let text = format!("{value:.digits$}");
    let text = if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.') } else { &text };
    format!("{text}{suffix}")
}

/// A log range around positive values, padded by a factor on each side.
fn log_bounds(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite() && *v > 0.0).fold((f64::MAX, 0.0f64), |(l, h), v| (l.min(v), h.max(v)));
    if hi <= 0.0 {
        return (0.1, 10.0);
    }
    (lo / pad, hi * pad)
}

/// Tick values for a log axis over `[lo, hi]`: labelled ticks at 1-2-5 steps per decade (only
/// powers of ten over a wide range, every integer multiple over a narrow one), and unlabelled
/// grid lines at every integer multiple of each power of ten.
pub fn log_ticks(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    if !(lo > 0.0 && hi > lo && lo.is_finite() && hi.is_finite()) {
        return (Vec::new(), Vec::new());
    }
    let within = |v: &f64| *v >= lo * (1.0 - 1e-9) && *v <= hi * (1.0 + 1e-9);
    let multiples = |steps: &[f64]| -> Vec<f64> {
        let (first, last) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        (first..=last).flat_map(|k| steps.iter().map(move |m| m * 10f64.powi(k))).filter(within).collect()
    };
    let all: Vec<f64> = multiples(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
    let mut bold = multiples(&[1.0, 2.0, 5.0]);
    if bold.len() > 10 {
        bold = multiples(&[1.0]);
    } else if bold.len() < 3 {
        bold = all.clone();
    }
    let light = all.into_iter().filter(|v| !bold.iter().any(|b| (b / v - 1.0).abs() < 1e-9)).collect();
    (bold, light)
}

/// A log axis over `[lo, hi]` with the ticks of [`log_ticks`].
fn log_axis(lo: f64, hi: f64) -> WithKeyPoints<LogCoord<f64>> {
    let (bold, light) = log_ticks(lo, hi);
    let axis: LogCoord<f64> = (lo..hi).log_scale().into();
    axis.with_key_points(bold).with_light_points(light)
}

fn chart_builder<'a, 'c>(
    area: &'a DrawingArea<BitMapBackend<'c>, Shift>,
    title: &str,
    labels: bool,
) -> ChartBuilder<'a, 'static, BitMapBackend<'c>> {
    let mut builder = ChartBuilder::on(area);
    builder.margin(16);
    if labels {
        builder.caption(title, ("sans-serif", 20)).x_label_area_size(48).y_label_area_size(64);
    } else {
        builder.x_label_area_size(0).y_label_area_size(0);
    }
    builder
}

fn e(err: impl std::fmt::Display) -> String {
    err.to_string()
}

/// Render time (x, log) against mean FLIP (y, log) for every sweep row with a reference; one color
/// per scene, circles for the CPU and triangles for the GPU, and each scene's Pareto front (the
/// settings no other setting beats in both time and error) as a line.
fn time_vs_error(area: &DrawingArea<BitMapBackend, Shift>, results: &[BenchResult], labels: bool) -> PlotResult {
    let rows: Vec<&BenchResult> = results.iter().filter(|r| has_error(r)).collect();
    let (x0, x1) = log_bounds(rows.iter().map(|r| r.render_ms_median), 1.5);
    let (y0, y1) = log_bounds(rows.iter().filter_map(|r| r.flip), 1.3);
    // Headroom above the points for the legend (upper right), so it hides none of them.
    let y1 = if labels { y1 * (y1 / y0).powf(0.6) } else { y1 };
    let mut chart = chart_builder(area, "Render time against error (mean FLIP vs the scene's reference)", labels)
        .build_cartesian_2d(log_axis(x0, x1), log_axis(y0, y1))
        .map_err(e)?;
    let mut mesh = chart.configure_mesh();
    let fmt = |v: &f64| short(*v);
    if labels {
        mesh.x_desc("render time, ms (log scale)")
            .y_desc("mean FLIP against the reference (log scale)")
            .x_label_formatter(&fmt)
            .y_label_formatter(&fmt);
    }
    mesh.draw().map_err(e)?;
    for (i, scene) in scene_names(rows.iter().copied()).iter().enumerate() {
        let c = color(i);
        let mine: Vec<&&BenchResult> = rows.iter().filter(|r| &r.scene == scene).collect();
        let points: Vec<(f64, f64)> = mine.iter().map(|r| (r.render_ms_median, r.flip.unwrap_or(0.0))).collect();
        let front = pareto_front(&points);
        let line =
            chart.draw_series(LineSeries::new(front.iter().map(|&k| points[k]), c.stroke_width(2))).map_err(e)?;
        line.label(scene.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        for (r, p) in mine.iter().zip(&points) {
            if r.config.backend == "gpu" {
                chart.draw_series(std::iter::once(TriangleMarker::new(*p, 6, c.filled()))).map_err(e)?;
            } else {
                chart.draw_series(std::iter::once(Circle::new(*p, 4, c.filled()))).map_err(e)?;
            }
        }
        // Rings around the front's points.
        chart.draw_series(front.iter().map(|&k| Circle::new(points[k], 7, c.stroke_width(1)))).map_err(e)?;
    }
    if labels {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(e)?
            .label("cpu (line: Pareto front)")
            .legend(|(x, y)| Circle::new((x + 9, y), 4, BLACK.filled()));
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(e)?
            .label("gpu")
            .legend(|(x, y)| TriangleMarker::new((x + 9, y), 6, BLACK.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// Rays per second (all rays over the median render time) per scene and backend: a bar for
/// the best configuration of each backend, a dot for every configuration.
fn mrays(area: &DrawingArea<BitMapBackend, Shift>, results: &[BenchResult], labels: bool) -> PlotResult {
    let rows: Vec<&BenchResult> = results.iter().filter(|r| r.series == "sweep" && r.mrays_per_s > 0.0).collect();
    let scenes = scene_names(rows.iter().copied());
    let mut backends: Vec<String> = Vec::new();
    for r in &rows {
        if !backends.contains(&r.config.backend) {
            backends.push(r.config.backend.clone());
        }
    }
    let (y0, y1) = log_bounds(rows.iter().map(|r| r.mrays_per_s), 2.0);
    let n = scenes.len();
    let mut chart = chart_builder(area, "Rays per second (primary and shadow) per scene and backend", labels)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), log_axis(y0, y1))
        .map_err(e)?;
    let names: Vec<String> =
        scenes.iter().map(|s| s.trim_end_matches(".gltf").trim_end_matches(".glb").to_owned()).collect();
    let xfmt = |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < n {
            names[i as usize].clone()
        } else {
            String::new()
        }
    };
    let yfmt = |v: &f64| short(*v);
    let mut mesh = chart.configure_mesh();
    mesh.disable_x_mesh().x_labels(n + 1);
    if labels {
        mesh.x_label_formatter(&xfmt).y_label_formatter(&yfmt).y_desc("Mrays/s (log scale)");
    }
    mesh.draw().map_err(e)?;
    let k = backends.len().max(1) as f64;
    for (b, backend) in backends.iter().enumerate() {
        let c = color(b);
        let mut bars = Vec::new();
        let mut dots = Vec::new();
        for (i, scene) in scenes.iter().enumerate() {
            let values: Vec<f64> = rows
                .iter()
                .filter(|r| &r.scene == scene && &r.config.backend == backend)
                .map(|r| r.mrays_per_s)
                .collect();
            let left = i as f64 - 0.4 + 0.8 * b as f64 / k;
            let right = left + 0.8 / k;
            if let Some(best) = values.iter().copied().reduce(f64::max) {
                bars.push(Rectangle::new([(left + 0.02, y0), (right - 0.02, best)], c.mix(0.75).filled()));
            }
            dots.extend(values.into_iter().map(|v| Circle::new(((left + right) / 2.0, v), 3, BLACK.filled())));
        }
        let series = chart.draw_series(bars).map_err(e)?;
        series
            .label(format!("{backend}: best configuration"))
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 18, y + 6)], c.mix(0.75).filled()));
        chart.draw_series(dots).map_err(e)?;
    }
    if labels {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(e)?
            .label("every configuration")
            .legend(|(x, y)| Circle::new((x + 9, y), 3, BLACK.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// A log-log scaling plot: every fitted line of the series with its points, the slope in the legend.
fn scaling(area: &DrawingArea<BitMapBackend, Shift>, results: &[BenchResult], s: Scaling, labels: bool) -> PlotResult {
    let fits = scaling_fits(results, s);
    let (title, xdesc) = match s {
        Scaling::Triangles => {
            ("Time against triangle count (generated height fields)".to_owned(), "triangles (log scale)")
        }
        Scaling::Pixels => {
            let scene = results.iter().find(|r| r.series == s.series()).map_or("", |r| r.scene.as_str());
            (format!("Render time against pixel count ({scene})"), "pixels (log scale)")
        }
    };
    let (x0, x1) = log_bounds(fits.iter().flat_map(|f| f.points.iter().map(|p| p.0)), 1.3);
    let (y0, y1) = log_bounds(fits.iter().flat_map(|f| f.points.iter().map(|p| p.1)), 1.6);
    let mut chart =
        chart_builder(area, &title, labels).build_cartesian_2d(log_axis(x0, x1), log_axis(y0, y1)).map_err(e)?;
    let fmt = |v: &f64| short(*v);
    let mut mesh = chart.configure_mesh();
    if labels {
        mesh.x_desc(xdesc).y_desc("milliseconds (log scale)").x_label_formatter(&fmt).y_label_formatter(&fmt);
    }
    mesh.draw().map_err(e)?;
    for (i, f) in fits.iter().enumerate() {
        let c = color(i);
        chart.draw_series(f.points.iter().map(|p| Circle::new(*p, 4, c.filled()))).map_err(e)?;
        let label = match f.fit {
            Some(fit) => format!("{}: slope {:.2} (R² {:.2})", f.label, fit.slope, fit.r2),
            None => format!("{}: too few points to fit", f.label),
        };
        let (lo, hi) = log_bounds(f.points.iter().map(|p| p.0), 1.0);
        let line: Vec<(f64, f64)> = match f.fit {
            Some(fit) => (0..=32).map(|k| lo * (hi / lo).powf(k as f64 / 32.0)).map(|x| (x, fit.eval(x))).collect(),
            None => Vec::new(),
        };
        let series = chart.draw_series(LineSeries::new(line, c.stroke_width(2))).map_err(e)?;
        series.label(label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    if labels {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pareto_front_keeps_exactly_the_non_dominated_points() {
        // (time, error)
        let pts = [(1.0, 0.9), (2.0, 0.5), (2.5, 0.6), (4.0, 0.2), (3.0, 0.5), (8.0, 0.2), (0.5, 1.0), (9.0, 0.1)];
        // (2.5, 0.6) is beaten by (2.0, 0.5); (3.0, 0.5) ties (2.0, 0.5) in error but is slower;
        // (8.0, 0.2) ties (4.0, 0.2) in error but is slower.
        assert_eq!(pareto_front(&pts), vec![6, 0, 1, 3, 7]);
        // Equal points: the first only. Non-finite points never enter.
        assert_eq!(pareto_front(&[(1.0, 1.0), (1.0, 1.0), (f64::NAN, 0.0), (0.5, f64::INFINITY)]), vec![0]);
        // Same time, different error: only the lower error.
        assert_eq!(pareto_front(&[(1.0, 0.3), (1.0, 0.1)]), vec![1]);
        assert!(pareto_front(&[]).is_empty());
        // One point beating all others is the whole front.
        assert_eq!(pareto_front(&[(5.0, 5.0), (1.0, 1.0), (2.0, 3.0)]), vec![1]);
    }

    #[test]
    fn power_law_fit_recovers_known_exponents() {
        let cubic: Vec<(f64, f64)> = [1.0, 2.0, 4.0, 8.0, 16.0].iter().map(|&x| (x, 3.0 * x * x * x)).collect();
        let f = fit_power_law(&cubic).unwrap();
        assert!((f.slope - 3.0).abs() < 1e-9 && (f.scale - 3.0).abs() < 1e-9 && (f.r2 - 1.0).abs() < 1e-12, "{f:?}");
        assert!((f.eval(10.0) - 3000.0).abs() < 1e-6);
        // Constant y: slope 0.
        let flat = fit_power_law(&[(10.0, 5.0), (100.0, 5.0), (1000.0, 5.0)]).unwrap();
        assert!(flat.slope.abs() < 1e-12 && (flat.scale - 5.0).abs() < 1e-9);
        // Noisy square root: slope near 0.5, R² below 1.
        let noisy = [(1e3, 1.0 * 1.1), (1e4, 3.16 / 1.1), (1e5, 10.0 * 1.1), (1e6, 31.6 / 1.1)];
        let n = fit_power_law(&noisy).unwrap();
        assert!((n.slope - 0.5).abs() < 0.05 && n.r2 < 0.999 && n.r2 > 0.9, "{n:?}");
        // Two points define the line exactly; one point, one distinct x or non-positive values do not.
        assert!((fit_power_law(&[(1.0, 1.0), (10.0, 100.0)]).unwrap().slope - 2.0).abs() < 1e-12);
        assert!(fit_power_law(&[(1.0, 1.0)]).is_none());
        assert!(fit_power_law(&[(2.0, 1.0), (2.0, 5.0)]).is_none());
        assert_eq!(fit_power_law(&[(0.0, 1.0), (-1.0, 2.0), (1.0, 2.0), (4.0, 4.0)]).unwrap().points, 2);
    }

    fn row(series: &str, backend: &str, triangles: usize, width: u32, ms: f64, build_ms: f64) -> BenchResult {
        BenchResult {
            series: series.into(),
            scene: "s".into(),
            triangles,
            config: crate::bench::BenchConfig { backend: backend.into(), ..crate::bench::BenchConfig::baseline() },
            adapter: None,
            width,
            height: 10,
            build_ms,
            light_buffer_build_ms: None,
            render_ms_median: ms,
            render_ms_min: ms,
            render_ms_max: ms,
            primary_only_ms_median: ms,
            shadow_ms: 0.0,
            trace_ms_median: None,
            shade_ms_median: None,
            shadow_search_ms_median: None,
            primary_rays: 1,
            shadow_rays: 0,
            rays_per_pixel: 1.0,
            mrays_per_s: 1.0,
            primary_mrays_per_s: 1.0,
            shadow_mrays_per_s: 0.0,
            primary_cells_per_ray: 1.0,
            primary_tests_per_ray: 1.0,
            shadow_cells_per_ray: 0.0,
            shadow_tests_per_ray: 0.0,
            grid_bytes: 0,
            light_buffer_bytes: 0,
            reference: None,
            reference_spp: None,
            rmse: None,
            psnr: None,
            flip: None,
            embree: None,
        }
    }

    #[test]
    fn results_written_before_the_trace_shade_split_still_read() {
        let mut v = serde_json::to_value(row("sweep", "cpu", 10, 10, 1.0, 1.0)).unwrap();
        let map = v.as_object_mut().unwrap();
        assert!(map.remove("trace_ms_median").is_some() && map.remove("shade_ms_median").is_some());
        assert!(map.remove("shadow_search_ms_median").is_some());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.jsonl");
        std::fs::write(&path, format!("{v}\n")).unwrap();
        let rows = crate::bench::read_results(&path).unwrap();
        assert_eq!((rows[0].trace_ms_median, rows[0].shade_ms_median), (None, None));
        assert_eq!(rows[0].shadow_search_ms_median, None);
        assert_eq!(rows[0].render_ms_median, 1.0);
    }

    #[test]
    fn scaling_fits_separate_configurations_and_series() {
        let mut rows = Vec::new();
        for n in [1_000usize, 10_000, 100_000] {
            let x = n as f64;
            rows.push(row("scaling-triangles", "cpu", n, 10, 2.0 * x.powf(0.25), 1e-3 * x));
            rows.push(row("scaling-triangles", "gpu", n, 10, 5.0 * x.powf(0.5), 1e-3 * x));
            rows.push(row("scaling-pixels", "cpu", 12, (n / 100) as u32, 1e-2 * x, 0.1));
        }
        rows.push(row("sweep", "cpu", 5, 10, 1e6, 1e6));
        let fits = scaling_fits(&rows, Scaling::Triangles);
        let labels: Vec<&str> = fits.iter().map(|f| f.label.as_str()).collect();
        assert_eq!(labels, ["render, baseline (cpu)", "grid build (CPU), baseline", "render, baseline (gpu)"]);
        let slopes: Vec<f64> = fits.iter().map(|f| f.fit.unwrap().slope).collect();
        for (got, want) in slopes.iter().zip([0.25, 1.0, 0.5]) {
            assert!((got - want).abs() < 1e-9, "{slopes:?}");
        }
        // Pixels: x is width x height (10 rows high), so 100x the pixels is 100x the time.
        let pixels = scaling_fits(&rows, Scaling::Pixels);
        assert_eq!(pixels.len(), 1);
        assert_eq!(pixels[0].points[0].0, 100.0);
        assert!((pixels[0].fit.unwrap().slope - 1.0).abs() < 1e-9);
    }

    #[test]
    fn log_ticks_cover_the_range_at_readable_steps() {
        let (bold, light) = log_ticks(1.5, 85.0);
        assert_eq!(bold, vec![2.0, 5.0, 10.0, 20.0, 50.0]);
        assert!(light.contains(&3.0) && light.contains(&80.0) && !light.contains(&90.0) && !light.contains(&10.0));
        // Six decades: powers of ten only.
        assert_eq!(log_ticks(500.0, 5e6).0, vec![1e3, 1e4, 1e5, 1e6]);
        // Under a factor of three: every integer multiple is labelled.
        assert_eq!(log_ticks(2.5, 6.5).0, vec![3.0, 4.0, 5.0, 6.0]);
        assert!(log_ticks(0.0, 1.0).0.is_empty() && log_ticks(5.0, 1.0).0.is_empty());
    }

    #[test]
    fn short_numbers_for_axes() {
        assert_eq!(short(4_000_000.0), "4M");
        assert_eq!(short(1500.0), "1.5k");
        assert_eq!(short(20.0), "20");
        assert_eq!(short(0.02), "0.02");
        assert_eq!(short(0.5), "0.5");
        assert_eq!(short(2.25), "2.25");
        assert_eq!(short(0.0005), "0.0005");
        assert_eq!(short(0.0), "0");
    }
}
