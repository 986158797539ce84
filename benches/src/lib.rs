//! Shared pieces of the benchmarks: recorded closed-loop states to feed the controller cycle.

use controller::config::Config;
use controller::model::Drivetrain;
use controller::mpc::{closed_loop, ClosedLoopSpec, Mode};
use controller::runtime::planner::model_tag;
use shm_types::Measurement;

/// The states a 100 Hz controller measures along an in-process closed loop of the robust MPC
/// (`duration` seconds from rest at `rest_angle`), as wire messages with increasing sequence
/// numbers: realistic inputs for one controller cycle, warm start included.
pub fn closed_loop_states(cfg: &Config, rest_angle: f64, duration: f64) -> Vec<Measurement> {
    let spec = ClosedLoopSpec {
        duration,
        plant_hz: 1000.0,
        control_hz: 100.0,
        rest_angle,
    };
    let run = closed_loop(cfg, Mode::Robust, spec).expect("the default config is valid");
    run.samples
        .iter()
        .enumerate()
        .map(|(i, &[t, angle, speed])| {
            let mut s = Measurement {
                seq: i as u64 + 1,
                plant_time: t,
                run_id: 1,
                model: model_tag::<Drivetrain, 2, 1>(),
                ..Default::default()
            };
            s.x[..2].copy_from_slice(&[angle, speed]);
            s
        })
        .collect()
}

/// Replays `states` into a cycle forever: after the last one, the sequence numbers go on and a
/// new plant run id starts the clock again (the controller resets its warm start, as it would).
pub struct Replay {
    states: Vec<Measurement>,
    next: usize,
    lap: u64,
}

impl Replay {
    /// Replays `states` (non-empty).
    pub fn new(states: Vec<Measurement>) -> Self {
        assert!(!states.is_empty());
        Self {
            states,
            next: 0,
            lap: 0,
        }
    }

    /// The next state, stamped `now_ns`.
    pub fn next_state(&mut self, now_ns: u64) -> Measurement {
        let mut s = self.states[self.next];
        s.run_id = 1 + self.lap as u32;
        s.timestamp_ns = now_ns;
        self.next += 1;
        if self.next == self.states.len() {
            self.next = 0;
            self.lap += 1;
        }
        s
    }
}

/// One series of [`scaling_plot`]: `(nodes, p50, p99)` in us.
pub struct ScalingSeries {
    /// Legend label.
    pub label: String,
    /// `(nodes, p50, p99)` per configuration.
    pub points: Vec<(f64, f64, f64)>,
}

/// The cycle's p50 (solid, markers) and p99 (dashed) against the number of gPC nodes, log-log.
pub fn scaling_plot(series: &[ScalingSeries], path: &std::path::Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let all = || series.iter().flat_map(|s| s.points.iter());
    let x_hi = all().map(|p| p.0).fold(1.0, f64::max) * 1.5;
    let y_lo = all().map(|p| p.1).fold(f64::INFINITY, f64::min).max(1.0) * 0.7;
    let y_hi = all().map(|p| p.2).fold(1.0, f64::max) * 1.4;
    let mut chart = ChartBuilder::on(&root)
        .caption("controller cycle against gPC nodes", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((0.8..x_hi).log_scale(), (y_lo..y_hi).log_scale())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("nodes q")
        .y_desc("cycle [us]: p50 solid, p99 dashed")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let p50: Vec<(f64, f64)> = s.points.iter().map(|p| (p.0, p.1)).collect();
        let p99: Vec<(f64, f64)> = s.points.iter().map(|p| (p.0, p.2)).collect();
        chart
            .draw_series(LineSeries::new(p50.clone(), color.stroke_width(2)))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(&s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
            });
        chart
            .draw_series(p50.iter().map(|&p| Circle::new(p, 4, color.filled())))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .draw_series(DashedLineSeries::new(p99, 6, 4, color.stroke_width(1)))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}
