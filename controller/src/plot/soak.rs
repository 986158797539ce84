//! The soak's figure ([`soak`]): the controller's RSS over the run, the tracking cost per
//! episode of the two processes against the in-process loop, the round trip's distribution
//! and (with chaos) each fault's recovery.

use super::{LegendEntry, PlotError, Swatch};
use crate::runtime::soak::analysis::CONTROLLER_RECOVERY_P99_MS;
use crate::runtime::soak::{ChaosReport, FaultKind, FaultOutcome, SoakReport};
use plotters::prelude::*;
use std::path::Path;

/// The soak figure of report `r` with the RSS samples `rss` (`(wall time s, KiB)`) and the
/// warm-up's end `warm_up` (s).
pub fn soak(
    path: &Path,
    r: &SoakReport,
    rss: &[(f64, u64)],
    warm_up: f64,
) -> Result<(), PlotError> {
    let height = if r.chaos.is_some() { 1600 } else { 1200 };
    let root = SVGBackend::new(path, (1000, height)).into_drawing_area();
    super::drawing(path, || draw_soak(&root, r, rss, warm_up))
}

/// A tick label of a count axis: the integer at an integral tick, nothing between integers
/// (so that an axis of a few episodes reads `1 2 3`, not `0 0 1 2 2 2`).
fn count_tick(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{v:.0}")
    } else {
        String::new()
    }
}

/// Draws the soak figure's panels on `root`.
fn draw_soak(
    root: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    r: &SoakReport,
    rss: &[(f64, u64)],
    warm_up: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    root.fill(&WHITE)?;
    let panels = root.split_evenly((if r.chaos.is_some() { 4 } else { 3 }, 1));
    let t_end = rss.last().map_or(1.0, |s| s.0).max(1.0);
    let (lo, hi) = rss
        .iter()
        .fold((u64::MAX, 0), |(l, h), s| (l.min(s.1), h.max(s.1)));
    let (lo, hi) = if lo > hi {
        (0.0, 1.0)
    } else {
        (lo as f64, hi as f64)
    };
    let pad = ((hi - lo) * 0.1).max(64.0);
    let mut c = chart(
        &panels[0],
        &format!("controller RSS over the soak (warm-up ends at {warm_up:.0} s)"),
        0.0..t_end,
        (lo - pad)..(hi + pad),
    )?;
    c.configure_mesh()
        .x_desc("wall time [s]")
        .y_desc("RSS [KiB]")
        .x_label_formatter(&super::tick)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;
    c.draw_series(LineSeries::new(
        rss.iter().map(|s| (s.0, s.1 as f64)),
        BLUE.stroke_width(2),
    ))?;

    let n = r.episode.len().max(1) as f64;
    let cmax = r
        .episode
        .iter()
        .map(|x| x.cost.max(x.cost_in_process))
        .fold(0.0, f64::max)
        .max(1e-3);
    let mut c = chart(
        &panels[1],
        "tracking cost per episode: two processes (dots; rings: a chaos fault hit it) vs \
         in-process loop (line)",
        0.0..n + 1.0,
        0.0..cmax * 1.1,
    )?;
    c.configure_mesh()
        .x_desc("episode")
        .y_desc("cost")
        .x_label_formatter(&count_tick)
        .y_label_formatter(&super::tick)
        .draw()?;
    c.draw_series(LineSeries::new(
        r.episode
            .iter()
            .enumerate()
            .map(|(i, x)| (i as f64 + 1.0, x.cost_in_process)),
        RED.stroke_width(1),
    ))?;
    c.draw_series(
        r.episode
            .iter()
            .enumerate()
            .filter(|(_, x)| x.faults.is_empty())
            .map(|(i, x)| Circle::new((i as f64 + 1.0, x.cost), 3, BLUE.filled())),
    )?;
    // Episodes a chaos fault hit: not judged against the in-process loop.
    c.draw_series(
        r.episode
            .iter()
            .enumerate()
            .filter(|(_, x)| !x.faults.is_empty())
            .map(|(i, x)| Circle::new((i as f64 + 1.0, x.cost), 4, ORANGE.stroke_width(2))),
    )?;
    super::latency::round_trip_panel(&panels[2], &r.round_trips)?;
    if let Some(chaos) = &r.chaos {
        draw_recoveries(&panels[3], chaos, t_end)?;
    }
    root.present()?;
    Ok(())
}

/// A panel's chart with the soak figure's caption, margins and label areas.
fn chart<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<Chart<'a, 'b>, Box<dyn std::error::Error>> {
    Ok(ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(super::MARGIN)
        .margin_right(super::MARGIN_RIGHT)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)?)
}

/// A soak panel's chart.
type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::types::RangedCoordf64,
        plotters::coord::types::RangedCoordf64,
    >,
>;

/// Rings of the episodes a chaos fault hit.
const ORANGE: RGBColor = RGBColor(230, 120, 0);

/// One colour per fault kind, in [`FaultKind::ALL`]'s order.
const KIND_COLOURS: [RGBColor; 9] = [
    RGBColor(200, 0, 0),
    RGBColor(120, 0, 160),
    RGBColor(240, 120, 0),
    RGBColor(0, 140, 200),
    RGBColor(0, 150, 60),
    RGBColor(120, 120, 120),
    RGBColor(0, 0, 0),
    RGBColor(180, 150, 0),
    RGBColor(0, 60, 200),
];

/// Each fault's recovery time against its wall time, a colour per kind, with the controller
/// faults' p99 limit.
fn draw_recoveries(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    chaos: &ChaosReport,
    t_end: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let colour = |k: FaultKind| {
        let i = FaultKind::ALL.iter().position(|&x| x == k).unwrap_or(0);
        KIND_COLOURS[i % KIND_COLOURS.len()]
    };
    let mut entries: Vec<LegendEntry> = chaos
        .kinds
        .iter()
        .filter(|k| k.injected > 0)
        .map(|k| LegendEntry {
            label: k.kind.name().to_string(),
            color: colour(k.kind),
            swatch: Swatch::Dot,
        })
        .collect();
    entries.push(LegendEntry::line(
        format!("{CONTROLLER_RECOVERY_P99_MS} ms"),
        RGBColor(128, 128, 128),
    ));
    let area = super::with_legend_column(area, &entries)?;
    let shown = |f: &FaultOutcome| {
        if f.recovery_ms.is_finite() {
            f.recovery_ms
        } else {
            0.0
        }
    };
    let top = chaos
        .faults
        .iter()
        .map(shown)
        .fold(CONTROLLER_RECOVERY_P99_MS, f64::max)
        * 1.1;
    let t_end = chaos.faults.iter().map(|f| f.at_s).fold(t_end, f64::max);
    let mut c = chart(
        &area,
        "chaos: each fault's recovery (until the plant holds a fresh plan; 0 if none needed)",
        0.0..t_end,
        0.0..top,
    )?;
    c.configure_mesh()
        .x_desc("wall time [s]")
        .y_desc("recovery [ms]")
        .x_label_formatter(&super::tick)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;
    c.draw_series(LineSeries::new(
        [
            (0.0, CONTROLLER_RECOVERY_P99_MS),
            (t_end, CONTROLLER_RECOVERY_P99_MS),
        ],
        RGBColor(128, 128, 128).stroke_width(1),
    ))?;
    c.draw_series(
        chaos
            .faults
            .iter()
            .map(|f| Circle::new((f.at_s, shown(f)), 4, colour(f.kind).filled())),
    )?;
    Ok(())
}
