//! The round trip's distribution as a panel of the demo's and the soak's figures: the
//! cumulative distribution of the plant's round trip and of its parts (wake, cycle, delivery;
//! [`RoundTripSample`]) on a logarithmic time axis, with the round trip's p50, p99 and p99.9
//! marked.

use super::LegendEntry;
use crate::runtime::round_trip::RoundTripSample;
use crate::runtime::stats::Percentiles;
use plotters::coord::Shift;
use plotters::prelude::*;

/// A curve of the panel: its legend, its colour and how it reads a sample.
type Part = (&'static str, RGBColor, fn(&RoundTripSample) -> f64);

/// The parts drawn.
const PARTS: [Part; 4] = [
    ("round trip", BLACK, |s| s.round_trip_us),
    ("wake (state -> controller)", BLUE, |s| s.wake_us),
    ("cycle (controller)", MAGENTA, |s| s.cycle_us),
    ("delivery (command -> plant)", RGBColor(0, 150, 0), |s| {
        s.delivery_us
    }),
];

/// The marker colour of the round trip's percentiles.
const MARKER: RGBColor = RGBColor(200, 0, 0);

/// The empirical distribution of `values` as steps `(value, fraction at or below)`, the
/// non-positive and non-finite values left out (a log axis).
fn cdf(mut values: Vec<f64>) -> Vec<(f64, f64)> {
    values.retain(|v| v.is_finite() && *v > 0.0);
    values.sort_by(f64::total_cmp);
    let n = values.len() as f64;
    values
        .iter()
        .enumerate()
        .map(|(i, v)| (*v, (i + 1) as f64 / n))
        .collect()
}

/// The time axis: from a little below the smallest value to a little above the largest.
fn axis_range(curves: &[Vec<(f64, f64)>]) -> (f64, f64) {
    let values = || curves.iter().flatten().map(|p| p.0);
    let lo = values().fold(f64::INFINITY, f64::min);
    let hi = values().fold(0.0, f64::max);
    if !(lo.is_finite() && hi > 0.0) {
        return (1.0, 1000.0);
    }
    (lo * 0.8, hi * 1.25)
}

/// The panel on `area`: title, legend column, the curves and the round trip's percentiles.
pub fn round_trip_panel(
    area: &DrawingArea<SVGBackend, Shift>,
    samples: &[RoundTripSample],
) -> Result<(), Box<dyn std::error::Error>> {
    let curves: Vec<Vec<(f64, f64)>> = PARTS
        .iter()
        .map(|(_, _, part)| cdf(samples.iter().map(part).collect()))
        .collect();
    let p = Percentiles::of_values(samples.iter().map(|s| s.round_trip_us).collect());
    let mut legend: Vec<LegendEntry> = PARTS
        .iter()
        .map(|(name, colour, _)| LegendEntry::line(*name, *colour))
        .collect();
    legend.push(LegendEntry::line("p50 / p99 / p99.9", MARKER));
    let area = super::with_legend_column(area, &legend)?;
    let (lo, hi) = axis_range(&curves);
    let title = format!(
        "round trip (state published -> command held), {} states: p50 {:.0} / p99 {:.0} / \
         p99.9 {:.0} us",
        p.count, p.p50, p.p99, p.p999
    );
    let mut chart = ChartBuilder::on(&area)
        .caption(title, ("sans-serif", 16))
        .margin(super::MARGIN)
        .margin_right(super::MARGIN_RIGHT)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("us (log scale)")
        .y_desc("fraction of states")
        .x_label_formatter(&super::tick)
        .y_label_formatter(&super::tick)
        .draw()?;
    for ((_, colour, _), pts) in PARTS.iter().zip(curves) {
        chart.draw_series(LineSeries::new(pts, colour.stroke_width(2)))?;
    }
    if p.count > 0 {
        for (v, q) in [(p.p50, 0.5), (p.p99, 0.99), (p.p999, 0.999)] {
            chart.draw_series(LineSeries::new([(v, 0.0), (v, q)], MARKER.stroke_width(1)))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_distribution_rises_to_one_over_the_positive_values() {
        let c = cdf(vec![3.0, 1.0, f64::NAN, 2.0, 0.0]);
        assert_eq!(c, vec![(1.0, 1.0 / 3.0), (2.0, 2.0 / 3.0), (3.0, 1.0)]);
        assert!(cdf(vec![]).is_empty());
        assert_eq!(axis_range(&[c]), (0.8, 3.75));
        assert_eq!(axis_range(&[Vec::new()]), (1.0, 1000.0));
    }
}
