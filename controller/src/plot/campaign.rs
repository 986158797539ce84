//! The campaign's figures: the tracking-cost histograms per scenario ([`plot_costs`]), the
//! adaptive MPC's coverage and posterior over time ([`posterior_plot`]), and the calibration
//! of the chance constraints with the price of safety ([`calibration_plot`]). Each controller
//! has its [`Kind::colour`].

use super::{draw_histograms, Histogram, LegendEntry, PlotError};
use crate::campaign::record::ESTIMATE_TIMES;
use crate::campaign::{Kind, ScenarioResult};
use crate::config::Config;
use crate::mpc::ClosedLoopResult;
use plotters::coord::ranged1d::AsRangedCoord;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use plotters::style::RGBColor;
use std::path::Path;

/// One controller's tracking costs in a scenario: label, colour, costs.
type CostSet<'a> = (&'a str, RGBColor, Vec<f64>);

/// Histograms of the tracking cost of every controller, one panel per scenario.
pub fn plot_costs(path: &Path, scenarios: &[ScenarioResult]) -> Result<(), PlotError> {
    let data: Vec<(String, Vec<CostSet>)> = scenarios
        .iter()
        .map(|s| {
            let sets = s
                .controllers()
                .map(|(kind, c)| {
                    let costs = c.draws.iter().map(|d| d.cost).collect::<Vec<_>>();
                    (c.mode.mode(), kind.colour(), costs)
                })
                .collect();
            let title = format!("tracking cost, {}", s.name());
            (title, sets)
        })
        .collect();
    let panels: Vec<(&str, Vec<Histogram>)> = data
        .iter()
        .map(|(title, sets)| {
            let hists = sets
                .iter()
                .map(|(label, color, values)| Histogram {
                    label,
                    color: *color,
                    values,
                })
                .collect();
            (title.as_str(), hists)
        })
        .collect();
    let model = scenarios.iter().any(|s| s.control_hz.is_none());
    let label = match model {
        false => "int |x - r|^2 dt",
        true => "tracking cost sum_k w (x_k - r)^2",
    };
    draw_histograms(path, label, 40, true, &panels)
}

/// Coverage of the 99% interval at t = 0, 1, ..., 10 s: the criteria's, or from the adaptive
/// draws when the criteria were not computed (not all four controllers ran).
fn coverage(scenario: &ScenarioResult) -> Option<Vec<f64>> {
    if let Some(c) = &scenario.criteria {
        return Some(c.coverage.clone());
    }
    let a = scenario.get(Kind::Adaptive)?;
    let covered = |k: usize| {
        let hits: Vec<f64> = a
            .draws
            .iter()
            .filter_map(|d| d.estimate.zip(d.rest_angle))
            .map(|(t, x)| f64::from(u8::from(t.low99[k] <= x && x <= t.high99[k])))
            .collect();
        hits.iter().sum::<f64>() / hits.len().max(1) as f64
    };
    Some((0..ESTIMATE_TIMES).map(covered).collect())
}

/// A chart of a campaign figure with axes `X` and `Y`.
type PanelChart<'a, 'b, X, Y> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<<X as AsRangedCoord>::CoordDescType, <Y as AsRangedCoord>::CoordDescType>,
>;

/// A panel of the campaign's figures: a 16 pt caption, 10 px margins (the right one
/// [`super::MARGIN_RIGHT`]), 35 px of x labels and `y_labels` px of y labels, axes `x` and `y`.
fn panel<'a, 'b, X: AsRangedCoord, Y: AsRangedCoord>(
    area: &'a DrawingArea<SVGBackend<'b>, Shift>,
    caption: impl AsRef<str>,
    y_labels: u32,
    x: X,
    y: Y,
) -> Result<PanelChart<'a, 'b, X, Y>, DrawingAreaErrorKind<std::io::Error>> {
    ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .margin_right(super::MARGIN_RIGHT)
        .x_label_area_size(35)
        .y_label_area_size(y_labels)
        .build_cartesian_2d(x, y)
}

/// The mesh of a linear panel: both axes described and ticked with [`super::tick`].
fn mesh(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(&super::tick)
        .y_label_formatter(&super::tick)
        .draw()
}

/// A panel's series labels at `position`, framed, on translucent white.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(position)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
}

/// Left: coverage of the 99% interval over time; right: the posterior density of one run at
/// t = 0, 1, ..., with the true rest angle.
pub fn posterior_plot(
    path: &Path,
    scenario: &ScenarioResult,
    run: &ClosedLoopResult,
    truth: f64,
) -> Result<(), PlotError> {
    let root = SVGBackend::new(path, (1200, 450)).into_drawing_area();
    let coverage = coverage(scenario);
    super::drawing(path, || {
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(500);
        let mut chart = panel(
            &left,
            "coverage of the 99% credible interval over the draws",
            50,
            0.0..10.0,
            0.8..1.0,
        )?;
        mesh(
            &mut chart,
            "t (s)",
            "fraction containing the true rest angle",
        )?;
        if let Some(c) = &coverage {
            chart
                .draw_series(LineSeries::new(
                    c.iter().enumerate().map(|(k, v)| (k as f64, v.max(0.8))),
                    BLUE.stroke_width(2),
                ))?
                .label("adaptive MPC")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
            chart.draw_series(
                c.iter()
                    .enumerate()
                    .map(|(k, v)| Circle::new((k as f64, v.max(0.8)), 3, BLUE.filled())),
            )?;
        }
        chart
            .draw_series(LineSeries::new(vec![(0.0, 0.97), (10.0, 0.97)], RED))?
            .label("target 0.97")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, 0.99), (10.0, 0.99)],
                BLACK.mix(0.4),
            ))?
            .label("nominal 0.99")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.4)));
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        let grid = &run.posterior_grid;
        let cell = if grid.len() > 1 {
            grid[1] - grid[0]
        } else {
            1.0
        };
        let peak = run
            .posteriors
            .iter()
            .flat_map(|(_, w)| w.iter())
            .fold(0.0f64, |m, v| m.max(*v))
            / cell;
        let (lo, hi) = (
            grid.first().copied().unwrap_or(0.0),
            grid.last().copied().unwrap_or(1.0),
        );
        let mut chart = panel(
            &right,
            format!("posterior of the rest angle over time, one run (true {truth:.3} rad)"),
            60,
            lo..hi,
            (1e-3f64..peak.max(1.0) * 1.5).log_scale(),
        )?;
        chart
            .configure_mesh()
            .x_desc("rest angle (rad)")
            .y_desc("posterior density (log)")
            .x_label_formatter(&super::tick)
            .draw()?;
        let n = run.posteriors.len().max(2) as f64;
        for (i, (t, w)) in run.posteriors.iter().enumerate() {
            let f = i as f64 / (n - 1.0);
            let colour = RGBColor((30.0 + 200.0 * f) as u8, 60, (220.0 - 180.0 * f) as u8);
            chart
                .draw_series(LineSeries::new(
                    grid.iter().zip(w).map(|(x, v)| (*x, (v / cell).max(1e-3))),
                    colour.stroke_width(if i == 0 { 2 } else { 1 }),
                ))?
                .label(format!("t = {t:.2} s"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart.draw_series(LineSeries::new(
            vec![(truth, 1e-3), (truth, peak.max(1.0) * 1.5)],
            BLACK.stroke_width(2),
        ))?;
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        root.present()?;
        Ok(())
    })
}

/// One point of the calibration plot: the target p, the fraction of steps satisfied with its
/// 95% interval, and the price of safety.
#[derive(Clone, Copy)]
struct CalibrationPoint {
    p: f64,
    satisfied: f64,
    interval: Option<(f64, f64)>,
    price: f64,
}

/// A calibration series: its legend label, its controller, its points by p.
type CalibrationSeries = (String, Kind, Vec<CalibrationPoint>);

/// The calibration plot's series, one per controller and `(rate, bound)`, and whether the
/// price is relative (median cost over the unconstrained robust MPC's, the same draws and p)
/// or, without that controller, the median cost itself.
fn calibration_series(
    scenarios: &[ScenarioResult],
    cfg: &Config,
) -> (Vec<CalibrationSeries>, bool) {
    let configured = cfg.constraint.first().map_or(f64::NAN, |c| c.probability);
    let free = |s: &ScenarioResult| {
        s.controllers()
            .find(|(kind, _)| *kind == Kind::RobustUnconstrained)
            .map(|(_, c)| c.summary.cost_median)
    };
    let relative = scenarios.iter().all(|s| free(s).is_some());
    let mut series: Vec<CalibrationSeries> = Vec::new();
    for s in scenarios {
        let reference = free(s).filter(|_| relative).unwrap_or(1.0);
        for (key, c) in s.controllers() {
            let Some(v) = &c.violation else { continue };
            let label = match (s.control_hz, s.torque_bound) {
                (Some(hz), Some(bound)) => format!("{}, {hz} Hz, +-{bound}", c.mode.mode()),
                _ => c.mode.mode().to_string(),
            };
            let point = CalibrationPoint {
                p: s.probability.unwrap_or(configured),
                satisfied: 1.0 - v.time_fraction,
                interval: v.time_interval.map(|i| (1.0 - i.upper, 1.0 - i.lower)),
                price: c.summary.cost_median / reference,
            };
            match series.iter_mut().find(|(l, _, _)| *l == label) {
                Some((_, _, pts)) => pts.push(point),
                None => series.push((label, key, vec![point])),
            }
        }
    }
    for (_, _, pts) in &mut series {
        pts.sort_by(|a, b| a.p.total_cmp(&b.p));
    }
    (series, relative)
}

/// The calibration plot: per controller and `(rate, bound)`, the fraction of plant steps inside
/// the windows that satisfy the constraints against the target probability (left, with the
/// diagonal and each point's 95% interval: on or above the diagonal the target holds per
/// step), and the price of safety against p (right: the median cost over the unconstrained
/// robust MPC's when it ran). The legend sits in its own strip below, clear of the data.
pub fn calibration_plot(
    path: &Path,
    scenarios: &[ScenarioResult],
    cfg: &Config,
) -> Result<(), PlotError> {
    let (series, relative) = calibration_series(scenarios, cfg);
    let all = || series.iter().flat_map(|(_, _, p)| p.iter());
    let p_lo = all().map(|p| p.p).fold(1.0f64, f64::min);
    let sat_lo = all()
        .map(|p| p.interval.map_or(p.satisfied, |i| i.0))
        .fold(p_lo, f64::min);
    let lo = (sat_lo - 0.02).max(0.0);
    let price_lo = all().map(|p| p.price).fold(f64::INFINITY, f64::min);
    let price_hi = all().map(|p| p.price).fold(0.0f64, f64::max);
    let price_range = match relative {
        true => (price_lo.min(1.0) - 0.02).max(0.0)..(price_hi * 1.05).max(1.05),
        false => 0.0..(price_hi * 1.15).max(1e-3),
    };
    let mut entries = vec![LegendEntry::line(
        "target (diagonal); bars: 95% interval",
        RGBColor(128, 128, 128),
    )];
    entries.extend(
        series
            .iter()
            .map(|(l, k, _)| LegendEntry::line(l, k.colour())),
    );
    let strip = super::legend_rows_height(entries.len(), 3);
    let root = SVGBackend::new(path, (1200, 480 + strip)).into_drawing_area();
    super::drawing(path, || {
        root.fill(&WHITE)?;
        let panels = super::with_legend_rows(&root, &entries, 3)?;
        let (left, right) = panels.split_horizontally(600);
        let mut chart = panel(
            &left,
            "plant steps satisfying the constraints against the target",
            55,
            lo..1.0,
            lo..1.0,
        )?;
        mesh(
            &mut chart,
            "target probability p",
            "achieved fraction of steps satisfied",
        )?;
        chart.draw_series(LineSeries::new(vec![(lo, lo), (1.0, 1.0)], BLACK.mix(0.5)))?;
        for (_, kind, pts) in &series {
            let c = kind.colour();
            chart.draw_series(LineSeries::new(
                pts.iter().map(|p| (p.p, p.satisfied)),
                c.stroke_width(2),
            ))?;
            chart.draw_series(
                pts.iter()
                    .map(|p| Circle::new((p.p, p.satisfied), 3, c.filled())),
            )?;
            chart.draw_series(pts.iter().filter_map(|p| {
                let (a, b) = p.interval?;
                Some(PathElement::new(
                    vec![(p.p, a), (p.p, b)],
                    c.stroke_width(1),
                ))
            }))?;
        }
        let (caption, y) = match relative {
            true => (
                "the price of safety: median cost over the unconstrained robust MPC",
                "median cost / unconstrained robust's",
            ),
            false => (
                "the price of safety: tracking cost against p",
                "median tracking cost",
            ),
        };
        let mut chart = panel(&right, caption, 55, lo..1.0, price_range)?;
        mesh(&mut chart, "target probability p", y)?;
        for (_, kind, pts) in &series {
            let c = kind.colour();
            chart.draw_series(LineSeries::new(
                pts.iter().map(|p| (p.p, p.price)),
                c.stroke_width(2),
            ))?;
            chart.draw_series(
                pts.iter()
                    .map(|p| Circle::new((p.p, p.price), 3, c.filled())),
            )?;
        }
        root.present()?;
        Ok(())
    })
}
