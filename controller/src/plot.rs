//! SVG figures: moments against Monte Carlo (the paper's Fig. 3) and the OCP's Figs. 4-5.

use plotters::coord::Shift;
use plotters::prelude::*;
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
    pub title: &'a str,
    pub y_label: &'a str,
    pub series: Vec<Band<'a>>,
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
    panel: &Panel,
) -> Result<(), Box<dyn std::error::Error>> {
    let (lo, hi) = y_range(panel);
    let t_end = t.last().copied().unwrap_or(1.0);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(t[0]..t_end, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(panel.y_label)
        .draw()?;
    for s in &panel.series {
        let color = s.color;
        if let Some(sd) = s.std {
            let upper: Vec<(f64, f64)> = t
                .iter()
                .zip(s.mean)
                .zip(sd)
                .map(|((&t, m), d)| (t, m + Z99 * d))
                .collect();
            let lower: Vec<(f64, f64)> = t
                .iter()
                .zip(s.mean)
                .zip(sd)
                .map(|((&t, m), d)| (t, m - Z99 * d))
                .collect();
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
        chart
            .draw_series(LineSeries::new(
                t.iter().copied().zip(s.mean.iter().copied()),
                color.stroke_width(2),
            ))?
            .label(s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Draws `columns` of panels (each column a list of rows) into one SVG.
pub fn draw_grid(path: &Path, t: &[f64], columns: &[Vec<Panel>]) -> Result<(), String> {
    let rows = columns.iter().map(Vec::len).max().unwrap_or(1);
    let size = (560 * columns.len() as u32, 300 * rows as u32);
    let root = SVGBackend::new(path, size).into_drawing_area();
    let run = || -> Result<(), Box<dyn std::error::Error>> {
        root.fill(&WHITE)?;
        let cells = root.split_evenly((rows, columns.len()));
        for (c, column) in columns.iter().enumerate() {
            for (r, panel) in column.iter().enumerate() {
                draw_panel(&cells[r * columns.len() + c], t, panel)?;
            }
        }
        root.present()?;
        Ok(())
    };
    run().map_err(|e| format!("cannot draw {}: {e}", path.display()))
}

/// One histogram: a label, its colour and the values.
pub struct Histogram<'a> {
    pub label: &'a str,
    pub color: RGBColor,
    pub values: &'a [f64],
}

/// Histograms of several sets of values over common bins (`bins` equal bins on a log10 axis of
/// the values when `log`, linear otherwise), drawn as step outlines in one panel per `panels`
/// entry (title, histograms).
pub fn draw_histograms(
    path: &Path,
    x_label: &str,
    bins: usize,
    log: bool,
    panels: &[(&str, Vec<Histogram>)],
) -> Result<(), String> {
    let map = |v: f64| if log { v.max(1e-300).log10() } else { v };
    let all = panels
        .iter()
        .flat_map(|(_, h)| h.iter().flat_map(|h| h.values));
    let (lo, hi) = all
        .map(|&v| map(v))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let (lo, hi) = if lo < hi {
        (lo, hi)
    } else {
        (lo - 0.5, lo + 0.5)
    };
    let width = (hi - lo) / bins.max(1) as f64;
    let counts = |values: &[f64]| {
        let mut c = vec![0u32; bins.max(1)];
        for &v in values {
            let x = map(v);
            if x.is_finite() {
                c[(((x - lo) / width) as usize).min(bins.max(1) - 1)] += 1;
            }
        }
        c
    };
    let root = SVGBackend::new(path, (900, 320 * panels.len() as u32)).into_drawing_area();
    let run = || -> Result<(), Box<dyn std::error::Error>> {
        root.fill(&WHITE)?;
        let cells = root.split_evenly((panels.len(), 1));
        for ((title, hists), area) in panels.iter().zip(&cells) {
            let all_counts: Vec<Vec<u32>> = hists.iter().map(|h| counts(h.values)).collect();
            let top = all_counts
                .iter()
                .flatten()
                .copied()
                .max()
                .unwrap_or(1)
                .max(1);
            let mut chart = ChartBuilder::on(area)
                .caption(*title, ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(lo..hi, 0.0..f64::from(top) * 1.1)?;
            let desc = if log {
                format!("log10 {x_label}")
            } else {
                x_label.to_string()
            };
            chart.configure_mesh().x_desc(desc).y_desc("draws").draw()?;
            for (h, c) in hists.iter().zip(&all_counts) {
                let color = h.color;
                let mut outline = vec![(lo, 0.0)];
                for (i, &n) in c.iter().enumerate() {
                    let x0 = lo + i as f64 * width;
                    outline.push((x0, f64::from(n)));
                    outline.push((x0 + width, f64::from(n)));
                }
                outline.push((hi, 0.0));
                chart
                    .draw_series(LineSeries::new(outline, color.stroke_width(2)))?
                    .label(h.label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        root.present()?;
        Ok(())
    };
    run().map_err(|e| format!("cannot draw {}: {e}", path.display()))
}
