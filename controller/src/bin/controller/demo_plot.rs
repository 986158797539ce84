//! The demo's figure for any model: one panel per state (with its setpoint and its
//! `[[constraint]]` bounds over their windows), one per input, and the controller's cycle time, in the model's
//! names and units. The drivetrain keeps its own figure (`demo.rs`).

use super::demo::value_range;
use anyhow::{Context, Result};
use controller::config::{Config, ConstraintSpec};
use controller::plot::{self, LegendEntry, PlotError};
use controller::runtime::demo::{DemoFiles, DemoReport};
use controller::runtime::plant_loop::PlantRecord;
use controller::runtime::record::read_records;
use controller::runtime::serve::CycleRecord;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One line of a panel: legend name, colour, points.
pub type Series<'a> = Vec<(&'a str, RGBColor, Vec<(f64, f64)>)>;

/// A panel of `series` against time `0..t_end`, with its legend in a column on the right.
pub fn panel(
    area: &DrawingArea<SVGBackend, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    t_end: f64,
    series: Series,
) -> Result<(), Box<dyn std::error::Error>> {
    let (lo, hi) = value_range(series.iter().flat_map(|s| s.2.iter().map(|p| p.1)));
    let legend: Vec<LegendEntry> = series
        .iter()
        .map(|(name, color, _)| LegendEntry::line(*name, *color))
        .collect();
    let area = plot::with_legend_column(area, &legend)?;
    let mut chart = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 16))
        .margin(plot::MARGIN)
        .margin_right(plot::MARGIN_RIGHT)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&plot::tick)
        .y_label_formatter(&plot::tick)
        .draw()?;
    for (_, color, pts) in series {
        chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
    }
    Ok(())
}

/// Colour of the `[[constraint]]` bounds in the demo's figures.
pub const BOUND_COLOUR: RGBColor = RGBColor(230, 140, 20);

/// Every `[[constraint]]` bound on `state` (its name in the configuration, e.g. `speed` or
/// `angle_error`) as a line over the constraint's window `[from, until)`, clipped to
/// `0..t_end`.
pub fn bound_series(constraints: &[ConstraintSpec], state: &str, t_end: f64) -> Series<'static> {
    let mut series: Series = Vec::new();
    for c in constraints.iter().filter(|c| c.state == state) {
        let from = c.from.unwrap_or(0.0).max(0.0);
        let until = c.until.unwrap_or(f64::INFINITY).min(t_end);
        if from >= until {
            continue;
        }
        for (name, bound) in [("upper bound", c.upper), ("lower bound", c.lower)] {
            if let Some(b) = bound {
                series.push((name, BOUND_COLOUR, vec![(from, b), (until, b)]));
            }
        }
    }
    series
}

/// A horizontal line at `v` over `0..t_end`.
fn level(v: f64, t_end: f64) -> Vec<(f64, f64)> {
    vec![(0.0, v), (t_end, v)]
}

/// The figure of a demo of a model other than the drivetrain, from its recordings.
pub fn plot_model_run(
    path: &Path,
    cfg: &Config,
    files: &DemoFiles,
    report: &DemoReport,
) -> Result<()> {
    let plant: Vec<PlantRecord> = read_records(&files.plant_csv)
        .with_context(|| format!("reading {}", files.plant_csv.display()))?;
    let cycles: Vec<CycleRecord> = read_records(&files.ctrl_csv)
        .with_context(|| format!("reading {}", files.ctrl_csv.display()))?;
    draw(path, cfg, &plant, &cycles, report)?;
    Ok(())
}

fn draw(
    path: &Path,
    cfg: &Config,
    plant: &[PlantRecord],
    cycles: &[CycleRecord],
    report: &DemoReport,
) -> Result<(), PlotError> {
    let model = cfg.model;
    let (states, inputs) = (model.states(), model.inputs());
    let t_end = plant.last().map_or(1.0, |r| r.t).max(1e-9);
    let x_label = format!("plant time [{}]", model.time_unit());
    let rows = states.len() + inputs.len() + 1;
    let root = SVGBackend::new(path, (1000, 240 * rows as u32)).into_drawing_area();
    plot::drawing(path, || {
        root.fill(&WHITE)?;
        let root = root.titled(
            &format!(
                "controller demo: {} {} mode, {} of plant time",
                model.name(),
                report.mode,
                plot::tick(&report.duration_s)
            ),
            ("sans-serif", 20),
        )?;
        let panels = root.split_evenly((rows, 1));
        for (k, q) in states.iter().enumerate() {
            let mut series: Series = vec![(
                q.name,
                BLUE,
                plant.iter().map(|r| (r.t, r.state()[k])).collect(),
            )];
            if let Some(s) = report.setpoints.iter().find(|s| s.state == q.name) {
                series.push(("setpoint", RED, level(s.setpoint, t_end)));
            }
            series.extend(bound_series(&cfg.constraint, q.name, t_end));
            panel(&panels[k], q.name, &x_label, q.unit, t_end, series)?;
        }
        for (j, q) in inputs.iter().enumerate() {
            let series = vec![(
                q.name,
                GREEN,
                plant.iter().map(|r| (r.t, r.inputs()[j])).collect(),
            )];
            let title = format!("{} applied", q.name);
            panel(
                &panels[states.len() + j],
                &title,
                &x_label,
                q.unit,
                t_end,
                series,
            )?;
        }
        let cycle = vec![(
            "cycle",
            MAGENTA,
            cycles.iter().map(|r| (r.plant_time, r.cycle_us)).collect(),
        )];
        panel(
            &panels[rows - 1],
            "controller cycle time (state received -> command published)",
            &x_label,
            "us",
            t_end,
            cycle,
        )?;
        root.present()?;
        Ok(())
    })
}
