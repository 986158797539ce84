//! SVG figures: moments against Monte Carlo (the paper's Fig. 3), the OCP's Figs. 4-5, cost
//! histograms, and the pieces every figure of the binaries shares: tick labels without "-0.0",
//! margins that keep the last tick label inside the picture, a legend strip above the panels
//! (so that no legend covers data) and plot errors as sentences.

pub mod campaign;
pub mod demo;
pub mod gpc;
pub mod latency;
pub mod soak;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters_backend::DrawingErrorKind;
use std::path::Path;

/// A time series with an optional 99% band.
pub struct Band<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Mean.
    pub mean: &'a [f64],
    /// Standard deviation (band = mean +- 2.576 std), if any.
    pub std: Option<&'a [f64]>,
    /// Filled band (true) or band edges as lines (false).
    pub filled: bool,
    /// Colour.
    pub color: RGBColor,
}

/// One panel: a title, a y label and its series over the common time axis.
pub struct Panel<'a> {
    /// Caption above the panel.
    pub title: &'a str,
    /// Label of the y axis.
    pub y_label: &'a str,
    /// The series, drawn in order.
    pub series: Vec<Band<'a>>,
}

/// A plot that could not be drawn or written, as a sentence naming the file.
#[derive(Debug, thiserror::Error)]
#[error("cannot write the plot {path}: {reason}")]
pub struct PlotError {
    /// The SVG file.
    pub path: String,
    /// Why (the operating system's reason when the file could not be written).
    pub reason: String,
}

impl PlotError {
    /// From any error of plotters (or of the drawing code) while drawing `path`.
    pub fn new(path: &Path, e: &(dyn std::error::Error + 'static)) -> Self {
        Self {
            path: path.display().to_string(),
            reason: reason(e),
        }
    }
}

/// The reason inside plotters' nested error types: the I/O error of the SVG file, a font
/// problem, or the error's own text.
fn reason(e: &(dyn std::error::Error + 'static)) -> String {
    match e.downcast_ref::<DrawingAreaErrorKind<std::io::Error>>() {
        Some(DrawingAreaErrorKind::BackendError(DrawingErrorKind::DrawingError(io))) => {
            io.to_string()
        }
        Some(DrawingAreaErrorKind::BackendError(DrawingErrorKind::FontError(f))) => {
            format!("a font could not be loaded ({f})")
        }
        Some(DrawingAreaErrorKind::SharingError) => "the drawing area was shared".into(),
        Some(DrawingAreaErrorKind::LayoutError) => "the panels do not fit the figure".into(),
        None => e.to_string(),
    }
}

/// Runs `draw`, turning any error into a [`PlotError`] for `path`.
pub fn drawing(
    path: &Path,
    draw: impl FnOnce() -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), PlotError> {
    draw().map_err(|e| PlotError::new(path, e.as_ref()))
}

/// A tick label: plotters' own formatting, except that a value that rounds to zero is "0.0",
/// never "-0.0".
pub fn tick(v: &f64) -> String {
    let s = plotters::data::float::FloatPrettyPrinter {
        allow_scientific: false,
        min_decimal: 1,
        max_decimal: 5,
    }
    .print(*v);
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// Outer margin of a chart, pixels; the right one leaves room for half of the last x tick
/// label, which plotters centres on the axis end.
pub const MARGIN: u32 = 8;
/// Right margin of a chart, pixels.
pub const MARGIN_RIGHT: u32 = 24;

/// Height of the legend strip above the panels, pixels.
pub const LEGEND_HEIGHT: u32 = 34;

/// How a legend entry is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Swatch {
    /// A line.
    Line,
    /// A filled band with its centre line.
    Band,
    /// A dot.
    Dot,
}

/// One legend entry.
#[derive(Clone, Debug, PartialEq)]
pub struct LegendEntry {
    /// The text.
    pub label: String,
    /// The colour.
    pub color: RGBColor,
    /// Line, band or dot.
    pub swatch: Swatch,
}

impl LegendEntry {
    /// A line entry.
    pub fn line(label: impl Into<String>, color: RGBColor) -> Self {
        Self {
            label: label.into(),
            color,
            swatch: Swatch::Line,
        }
    }
}

/// Splits off a legend strip at the top of `area`, draws `entries` in it side by side (each
/// once), and returns the rest for the panels.
pub fn with_legend_strip<'a>(
    area: &DrawingArea<SVGBackend<'a>, Shift>,
    entries: &[LegendEntry],
) -> Result<DrawingArea<SVGBackend<'a>, Shift>, Box<dyn std::error::Error>> {
    let (strip, rest) = area.split_vertically(LEGEND_HEIGHT);
    let y = LEGEND_HEIGHT as i32 / 2;
    let mut x = 16;
    for e in distinct(entries) {
        x += draw_entry(&strip, e, (x, y))? + 24;
    }
    Ok(rest)
}

/// Height of a legend strip of `entries` entries in rows of `per_row`, pixels.
pub fn legend_rows_height(entries: usize, per_row: usize) -> u32 {
    LEGEND_HEIGHT + 22 * (entries.div_ceil(per_row.max(1)).max(1) as u32 - 1)
}

/// Like [`with_legend_strip`] for more entries than one line holds: `entries` in rows of
/// `per_row`, each entry in a column of equal width; the strip is
/// [`legend_rows_height`] high.
pub fn with_legend_rows<'a>(
    area: &DrawingArea<SVGBackend<'a>, Shift>,
    entries: &[LegendEntry],
    per_row: usize,
) -> Result<DrawingArea<SVGBackend<'a>, Shift>, Box<dyn std::error::Error>> {
    let entries = distinct(entries);
    let per_row = per_row.max(1);
    let (strip, rest) = area.split_vertically(legend_rows_height(entries.len(), per_row));
    let column = (area.dim_in_pixel().0 as i32 - 32) / per_row as i32;
    for (i, e) in entries.iter().enumerate() {
        let x = 16 + column * (i % per_row) as i32;
        let y = LEGEND_HEIGHT as i32 / 2 + 22 * (i / per_row) as i32;
        draw_entry(&strip, e, (x, y))?;
    }
    Ok(rest)
}

/// Width of the legend column beside a panel, pixels.
pub const LEGEND_WIDTH: u32 = 160;

/// Splits off a legend column at the right of `area` (a panel with its own series), draws
/// `entries` in it one under the other, and returns the rest for the chart: the legend never
/// covers data.
pub fn with_legend_column<'a>(
    area: &DrawingArea<SVGBackend<'a>, Shift>,
    entries: &[LegendEntry],
) -> Result<DrawingArea<SVGBackend<'a>, Shift>, Box<dyn std::error::Error>> {
    let (width, _) = area.dim_in_pixel();
    let (chart, column) = area.split_horizontally(width.saturating_sub(LEGEND_WIDTH));
    let mut y = 48;
    for e in distinct(entries) {
        draw_entry(&column, e, (4, y))?;
        y += 22;
    }
    Ok(chart)
}

/// The entries, each (label and colour) once, in order.
fn distinct(entries: &[LegendEntry]) -> Vec<&LegendEntry> {
    let mut seen: Vec<&LegendEntry> = Vec::new();
    for e in entries {
        if !seen
            .iter()
            .any(|s| s.label == e.label && s.color == e.color)
        {
            seen.push(e);
        }
    }
    seen
}

/// Draws one entry (swatch and label) centred vertically on `y`; returns its width.
fn draw_entry(
    area: &DrawingArea<SVGBackend, Shift>,
    e: &LegendEntry,
    (x, y): (i32, i32),
) -> Result<i32, Box<dyn std::error::Error>> {
    let font: TextStyle = ("sans-serif", 15).into_font().into();
    match e.swatch {
        Swatch::Band => {
            area.draw(&Rectangle::new(
                [(x, y - 7), (x + 24, y + 7)],
                e.color.mix(0.25).filled(),
            ))?;
            area.draw(&PathElement::new(
                vec![(x, y), (x + 24, y)],
                e.color.stroke_width(2),
            ))?;
        }
        Swatch::Line => {
            area.draw(&PathElement::new(
                vec![(x, y), (x + 24, y)],
                e.color.stroke_width(2),
            ))?;
        }
        Swatch::Dot => {
            area.draw(&Circle::new((x + 12, y), 4, e.color.filled()))?;
        }
    }
    let (w, h) = area.estimate_text_size(&e.label, &font)?;
    area.draw(&Text::new(
        e.label.clone(),
        (x + 30, y - h as i32 / 2),
        font,
    ))?;
    Ok(30 + w as i32)
}

const Z99: f64 = 2.576;

fn y_range(panel: &Panel) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in &panel.series {
        for (i, m) in s.mean.iter().enumerate() {
            let w = s.std.map_or(0.0, |sd| Z99 * sd[i]);
            if (m - w).is_finite() && (m + w).is_finite() {
                lo = lo.min(m - w);
                hi = hi.max(m + w);
            }
        }
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

fn draw_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    t: &[f64],
    time_unit: &str,
    panel: &Panel,
) -> Result<(), Box<dyn std::error::Error>> {
    let (lo, hi) = y_range(panel);
    let t_end = t.last().copied().unwrap_or(1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.title, ("sans-serif", 18))
        .margin(MARGIN)
        .margin_right(MARGIN_RIGHT)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(t[0]..t_end, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc(format!("t [{time_unit}]"))
        .y_desc(panel.y_label)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()?;
    for s in &panel.series {
        let color = s.color;
        if let Some(sd) = s.std {
            let edge = |sign: f64| -> Vec<(f64, f64)> {
                t.iter()
                    .zip(s.mean)
                    .zip(sd)
                    .map(|((&t, m), d)| (t, m + sign * Z99 * d))
                    .collect()
            };
            let (upper, lower) = (edge(1.0), edge(-1.0));
            if s.filled {
                let mut poly = upper.clone();
                poly.extend(lower.iter().rev());
                chart.draw_series(std::iter::once(Polygon::new(
                    poly,
                    color.mix(0.25).filled(),
                )))?;
            } else {
                chart.draw_series(LineSeries::new(upper, color.stroke_width(1)))?;
                chart.draw_series(LineSeries::new(lower, color.stroke_width(1)))?;
            }
        }
        // Non-finite values (a bound outside its window) split the line into segments.
        let points: Vec<(f64, f64)> = t.iter().copied().zip(s.mean.iter().copied()).collect();
        for run in points.split(|p| !p.1.is_finite()).filter(|r| !r.is_empty()) {
            chart.draw_series(LineSeries::new(run.iter().copied(), color.stroke_width(2)))?;
        }
    }
    Ok(())
}

/// Draws `columns` of panels (each column a list of rows) into one SVG, under one legend strip
/// of every series label; time in seconds.
pub fn draw_grid(path: &Path, t: &[f64], columns: &[Vec<Panel>]) -> Result<(), PlotError> {
    draw_grid_in(path, t, "s", columns)
}

/// [`draw_grid`] with the time axis in `time_unit` (a model's [`crate::model::Describe::TIME_UNIT`]).
pub fn draw_grid_in(
    path: &Path,
    t: &[f64],
    time_unit: &str,
    columns: &[Vec<Panel>],
) -> Result<(), PlotError> {
    let rows = columns.iter().map(Vec::len).max().unwrap_or(1);
    let size = (
        560 * columns.len() as u32,
        300 * rows as u32 + LEGEND_HEIGHT,
    );
    let legend: Vec<LegendEntry> = columns
        .iter()
        .flatten()
        .flat_map(|p| &p.series)
        .map(|s| LegendEntry {
            label: s.label.to_string(),
            color: s.color,
            swatch: if s.filled { Swatch::Band } else { Swatch::Line },
        })
        .collect();
    let root = SVGBackend::new(path, size).into_drawing_area();
    drawing(path, || {
        root.fill(&WHITE)?;
        let body = with_legend_strip(&root, &legend)?;
        let cells = body.split_evenly((rows, columns.len()));
        for (c, column) in columns.iter().enumerate() {
            for (r, panel) in column.iter().enumerate() {
                draw_panel(&cells[r * columns.len() + c], t, time_unit, panel)?;
            }
        }
        root.present()?;
        Ok(())
    })
}

/// One histogram: a label, its colour and the values.
pub struct Histogram<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Colour of its outline.
    pub color: RGBColor,
    /// The values binned.
    pub values: &'a [f64],
}

/// The bins of a histogram: `count` of `width` from `lo`, one empty bin beyond the smallest
/// and the largest value on each side, so that every value is drawn clear of the axes.
#[derive(Clone, Copy, Debug, PartialEq)]
struct HistogramBins {
    lo: f64,
    width: f64,
    count: usize,
}

impl HistogramBins {
    /// `inner` bins across the finite `values`, and the two margin bins.
    fn covering(values: &[f64], inner: usize) -> Self {
        let inner = inner.max(1);
        let (lo, hi) = values
            .iter()
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo < hi {
            (lo, hi)
        } else if lo.is_finite() {
            (lo - 0.5, lo + 0.5)
        } else {
            (0.0, 1.0)
        };
        let width = (hi - lo) / inner as f64;
        Self {
            lo: lo - width,
            width,
            count: inner + 2,
        }
    }

    /// The upper end of the last bin.
    fn hi(&self) -> f64 {
        self.lo + self.count as f64 * self.width
    }

    /// How many of the finite `values` fall in each bin (the largest value closes the last
    /// inner bin; the margins stay empty for the values the bins were made to cover).
    fn counts(&self, values: impl Iterator<Item = f64>) -> Vec<u32> {
        let mut c = vec![0u32; self.count];
        for x in values.filter(|x| x.is_finite()) {
            let i = ((x - self.lo) / self.width).max(0.0) as usize;
            c[i.clamp(1, self.count - 2)] += 1;
        }
        c
    }
}

/// Histograms of several sets of values over common bins (`bins` equal bins across all values
/// on a log10 axis of the values when `log`, linear otherwise, and an empty bin beyond each
/// end, so that no draw hides against an axis), drawn as step outlines in one panel per `panels`
/// entry (title, histograms), with whole-number count ticks and one legend strip on top.
pub fn draw_histograms(
    path: &Path,
    x_label: &str,
    bins: usize,
    log: bool,
    panels: &[(&str, Vec<Histogram>)],
) -> Result<(), PlotError> {
    let map = |v: f64| if log { v.max(1e-300).log10() } else { v };
    let all: Vec<f64> = panels
        .iter()
        .flat_map(|(_, h)| h.iter().flat_map(|h| h.values))
        .map(|&v| map(v))
        .collect();
    let bins = HistogramBins::covering(&all, bins);
    let (lo, hi, width) = (bins.lo, bins.hi(), bins.width);
    let counts = |values: &[f64]| bins.counts(values.iter().map(|&v| map(v)));
    let legend: Vec<LegendEntry> = panels
        .iter()
        .flat_map(|(_, h)| h)
        .map(|h| LegendEntry::line(h.label, h.color))
        .collect();
    let size = (900, 320 * panels.len().max(1) as u32 + LEGEND_HEIGHT);
    let root = SVGBackend::new(path, size).into_drawing_area();
    drawing(path, || {
        root.fill(&WHITE)?;
        let body = with_legend_strip(&root, &legend)?;
        let cells = body.split_evenly((panels.len().max(1), 1));
        for ((title, hists), area) in panels.iter().zip(&cells) {
            let all_counts: Vec<Vec<u32>> = hists.iter().map(|h| counts(h.values)).collect();
            let top = all_counts.iter().flatten().copied().max().unwrap_or(1);
            // An integer axis: count ticks are whole numbers.
            let y_top = top + top / 10 + 1;
            let mut chart = ChartBuilder::on(area)
                .caption(*title, ("sans-serif", 18))
                .margin(MARGIN)
                .margin_right(MARGIN_RIGHT)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(lo..hi, 0u32..y_top)?;
            let desc = if log {
                format!("log10 {x_label}")
            } else {
                x_label.to_string()
            };
            chart
                .configure_mesh()
                .x_desc(desc)
                .y_desc("draws")
                .x_label_formatter(&tick)
                .y_labels((y_top as usize + 1).min(11))
                .draw()?;
            for (h, c) in hists.iter().zip(&all_counts) {
                let mut outline = vec![(lo, 0u32)];
                for (i, &n) in c.iter().enumerate() {
                    let x0 = lo + i as f64 * width;
                    outline.push((x0, n));
                    outline.push((x0 + width, n));
                }
                outline.push((hi, 0));
                chart.draw_series(LineSeries::new(outline, h.color.stroke_width(2)))?;
            }
        }
        root.present()?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every finite value is counted once, none in the margin bins: the smallest and the
    /// largest draw stand clear of the axes.
    #[test]
    fn histogram_bins_hold_every_value_inside_the_margins() {
        let values = [3.0, -1.0, 7.5, 7.5, 0.25, f64::NAN, 2.0, f64::INFINITY];
        let bins = HistogramBins::covering(&values, 10);
        let c = bins.counts(values.iter().copied());
        assert_eq!(c.len(), 12);
        assert_eq!(c.iter().sum::<u32>(), 6);
        assert_eq!((c[0], c[11]), (0, 0));
        assert_eq!((c[1], c[10]), (1, 2));
        assert!(bins.lo < -1.0 && bins.hi() > 7.5);
        let one = HistogramBins::covering(&[4.0], 5);
        assert_eq!(one.counts([4.0].into_iter()).iter().sum::<u32>(), 1);
    }

    #[test]
    fn tick_labels_have_no_negative_zero() {
        assert_eq!(tick(&-1e-17), "0.0");
        assert_eq!(tick(&0.0), "0.0");
        assert_eq!(tick(&-0.5), "-0.5");
        assert_eq!(tick(&2.0), "2.0");
    }

    #[test]
    fn a_plot_into_a_missing_directory_is_a_sentence_naming_the_file() {
        let path = std::env::temp_dir()
            .join(format!("gpc-no-such-dir-{}", std::process::id()))
            .join("fig.svg");
        let t = [0.0, 1.0];
        let mean = [0.0, 1.0];
        let panel = Panel {
            title: "x",
            y_label: "y",
            series: vec![Band {
                label: "s",
                mean: &mean,
                std: None,
                filled: false,
                color: BLUE,
            }],
        };
        let e = draw_grid(&path, &t, &[vec![panel]]).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("cannot write the plot {}: ", path.display())),
            "{msg}"
        );
        assert!(msg.contains("No such file or directory"), "{msg}");
        assert!(!msg.contains("BackendError"), "{msg}");
    }
}
