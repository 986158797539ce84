//! The demo's figures: the drivetrain's start-up scenario ([`drivetrain_run`]: angle and speed
//! against the ramp of eq. (29), the tracking errors, the torque, the cycle time and the
//! adaptive estimate) and any other model's closed loop ([`model_run`]: one panel per state,
//! with its setpoint and its `[[constraint]]` bounds over their windows, one per input, and the
//! controller's cycle time, in the model's names and units).

use super::{LegendEntry, PlotError};
use crate::config::{Config, ConstraintSpec};
use crate::runtime::demo::DemoReport;
use crate::runtime::plant_loop::PlantRecord;
use crate::runtime::reference::ramp;
use crate::runtime::round_trip::RoundTripSample;
use crate::runtime::serve::CycleRecord;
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
    let area = super::with_legend_column(area, &legend)?;
    let mut chart = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 16))
        .margin(super::MARGIN)
        .margin_right(super::MARGIN_RIGHT)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&super::tick)
        .y_label_formatter(&super::tick)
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

/// The figure of a demo of a model other than the drivetrain, from its recordings: the plant's
/// samples and the controller's cycles.
pub fn model_run(
    path: &Path,
    cfg: &Config,
    plant: &[PlantRecord],
    cycles: &[CycleRecord],
    round_trips: &[RoundTripSample],
    report: &DemoReport,
) -> Result<(), PlotError> {
    let model = cfg.model;
    let (states, inputs) = (model.states(), model.inputs());
    let t_end = plant.last().map_or(1.0, |r| r.t).max(1e-9);
    let x_label = format!("plant time [{}]", model.time_unit());
    let rows = states.len() + inputs.len() + 2;
    let root = SVGBackend::new(path, (1000, 240 * rows as u32)).into_drawing_area();
    super::drawing(path, || {
        root.fill(&WHITE)?;
        let root = root.titled(
            &format!(
                "controller demo: {} {} mode, {} of plant time",
                model.name(),
                report.mode,
                super::tick(&report.duration_s)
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
            &panels[rows - 2],
            "controller cycle time (state received -> command published)",
            &x_label,
            "us",
            t_end,
            cycle,
        )?;
        super::latency::round_trip_panel(&panels[rows - 1], round_trips)?;
        root.present()?;
        Ok(())
    })
}

/// What the drivetrain's demo figure draws: plant samples `(t, angle, speed)`, the applied
/// torque, the cycle times, the adaptive estimates `(t, mean, low, high)` and the round trips.
pub struct Recorded<'a> {
    /// Plant samples `(t, angle, speed)`.
    pub samples: &'a [(f64, f64, f64)],
    /// The applied torque `(t, u)`.
    pub torque: &'a [(f64, f64)],
    /// Cycle times `(plant time, us)`.
    pub cycles: &'a [(f64, f64)],
    /// Adaptive estimates `(t, mean, low, high)`.
    pub estimates: &'a [[f64; 4]],
    /// The answered states' round trips and their parts.
    pub round_trips: &'a [RoundTripSample],
}

/// The drivetrain's demo figure: angle and speed against the ramp of eq. (29), with a
/// constraint's bounds over its window; when a constraint is configured, the tracking errors
/// with any error bounds; the torque, the cycle time, (adaptive) the estimate and the round
/// trip's distribution.
pub fn drivetrain_run(
    path: &Path,
    run: &Recorded,
    constraints: &[ConstraintSpec],
    report: &DemoReport,
) -> Result<(), PlotError> {
    let Recorded {
        samples,
        torque,
        cycles,
        estimates,
        round_trips,
    } = *run;
    let t_end = samples.last().map_or(1.0, |s| s.0).max(1e-3);
    let errors = !constraints.is_empty();
    let rows = 5 + usize::from(errors) + usize::from(!estimates.is_empty());
    let root = SVGBackend::new(path, (1000, 300 * rows as u32)).into_drawing_area();
    let reference: Vec<(f64, f64, f64)> = samples
        .iter()
        .map(|s| {
            let r = ramp(s.0);
            (s.0, r.angle, r.speed)
        })
        .collect();
    let draw = |area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
                title: &str,
                ylabel: &str,
                series: Series|
     -> Result<(), Box<dyn std::error::Error>> {
        panel(area, title, "plant time [s]", ylabel, t_end, series)
    };
    super::drawing(path, || {
        root.fill(&WHITE)?;
        let rest_angle = report.rest_angle.unwrap_or(f64::NAN);
        let rms = report.tracking.map_or(f64::NAN, |t| t.rms_angle);
        let root = root.titled(
            &format!(
                "controller demo: {} mode, rest angle {rest_angle:.3} rad, rms angle error \
                 {rms:.3} rad",
                report.mode
            ),
            ("sans-serif", 20),
        )?;
        let panels = root.split_evenly((rows, 1));
        let bounds = |state: &str| bound_series(constraints, state, t_end);
        // Component k (1: angle, 2: speed) of (t, angle, speed) rows.
        let column = |rows: &[(f64, f64, f64)], k: usize| -> Vec<(f64, f64)> {
            let pick = |s: &(f64, f64, f64)| if k == 1 { s.1 } else { s.2 };
            rows.iter().map(|s| (s.0, pick(s))).collect()
        };
        let states = [
            ("angle", "rad", "reference r1"),
            ("speed", "rad/s", "reference r2"),
        ];
        for (i, (name, unit, reference_name)) in states.into_iter().enumerate() {
            let mut series: Series = vec![
                (name, BLUE, column(samples, i + 1)),
                (reference_name, RED, column(&reference, i + 1)),
            ];
            series.extend(bounds(name));
            draw(&panels[i], name, unit, series)?;
        }
        let mut next = 2;
        if errors {
            let error = |k: usize| -> Vec<(f64, f64)> {
                let (x, r) = (column(samples, k), column(&reference, k));
                x.iter().zip(&r).map(|(x, r)| (x.0, x.1 - r.1)).collect()
            };
            let mut series: Series = vec![
                ("angle error", BLUE, error(1)),
                ("speed error", RGBColor(0, 150, 0), error(2)),
            ];
            series.extend(bounds("angle_error"));
            series.extend(bounds("speed_error"));
            draw(
                &panels[next],
                "tracking error: state - reference of eq. (29)",
                "rad, rad/s",
                series,
            )?;
            next += 1;
        }
        draw(
            &panels[next],
            "torque applied",
            "N m",
            vec![("torque", GREEN, torque.to_vec())],
        )?;
        draw(
            &panels[next + 1],
            "controller cycle time (state received -> command published)",
            "us",
            vec![("cycle", MAGENTA, cycles.to_vec())],
        )?;
        if !estimates.is_empty() {
            let col = |k: usize| estimates.iter().map(|e| (e[0], e[k])).collect::<Vec<_>>();
            draw(
                &panels[next + 2],
                "rest-angle posterior: mean and 99% interval against the true value",
                "rad",
                vec![
                    ("posterior mean", BLUE, col(1)),
                    ("99% low", CYAN, col(2)),
                    ("99% high", RGBColor(230, 140, 20), col(3)),
                    (
                        "true rest angle",
                        RED,
                        vec![(0.0, rest_angle), (t_end, rest_angle)],
                    ),
                ],
            )?;
        }
        super::latency::round_trip_panel(&panels[rows - 1], round_trips)?;
        root.present()?;
        Ok(())
    })
}

/// The finite range of `values`, padded by 5% (0..1 when there is none).
pub fn value_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}
