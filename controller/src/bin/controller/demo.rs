//! `controller demo`: both processes, the start-up scenario, a status line a second, the
//! summary JSON and the plot.

use super::launch::{
    child_failed, count, ensure_channel_free, num, read_json, sibling_binary, side_path,
    start_controller, PlantRun,
};
use super::{bad, positive, DemoArgs};
use anyhow::{Context, Result};
use controller::output::check_outputs;
use controller::plot::{self, LegendEntry, PlotError};
use controller::runtime::clock::monotonic_ns;
use controller::runtime::ports::{create_node, latest_value_service, LatestSubscriber};
use controller::runtime::record::read_csv;
use controller::runtime::reference::ramp;
use controller::runtime::signal::{install_shutdown_handler, shutdown_requested};
use controller::runtime::status::{status_line, ShownEstimate, StatusSnapshots};
use controller::runtime::tracking::{tracking, Tracking};
use controller::runtime::Interrupted;
use serde::Serialize;
use shm_types::{Command, ControllerTelemetry, PlantState, PlantTelemetry, ServiceNames};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Serialize)]
struct CycleUs {
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
}

#[derive(Serialize)]
struct RoundTripUs {
    p50: f64,
    p99: f64,
    max: f64,
}

#[derive(Serialize)]
struct Messages {
    states_published: u64,
    states_received: u64,
    commands_sent: u64,
    commands_applied: u64,
    lost: u64,
}

/// The demo's summary JSON: the documented keys, then `interrupted` and (adaptive mode) the
/// last published estimate.
#[derive(Serialize)]
struct DemoReport {
    duration_s: f64,
    rest_angle: f64,
    mode: &'static str,
    tracking: Tracking,
    cycle_us: CycleUs,
    round_trip_us: RoundTripUs,
    messages: Messages,
    deadline_misses: u64,
    watchdog_events: u64,
    /// SIGINT/SIGTERM stopped the plant before its duration (the key only then: a complete
    /// run has exactly the documented keys).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    interrupted: bool,
    /// The adaptive MPC's last estimate (`controller.json`'s `last_estimate`).
    #[serde(skip_serializing_if = "Option::is_none")]
    last_estimate: Option<serde_json::Value>,
}

/// The demo's output files: the summary, the plot, and the processes' own outputs beside the
/// summary.
struct DemoFiles {
    plant_json: PathBuf,
    plant_csv: PathBuf,
    ctrl_json: PathBuf,
    ctrl_csv: PathBuf,
}

impl DemoFiles {
    fn next_to(out: &Path) -> Self {
        Self {
            plant_json: side_path(out, "plant.json"),
            plant_csv: side_path(out, "plant.csv"),
            ctrl_json: side_path(out, "controller.json"),
            ctrl_csv: side_path(out, "controller.csv"),
        }
    }

    /// Every output can be written (checked before anything starts).
    fn check(&self, a: &DemoArgs) -> Result<()> {
        check_outputs([
            ("--out", Some(a.out.as_path())),
            ("--plot", a.plot.as_deref()),
            ("--out", Some(self.plant_json.as_path())),
            ("--out", Some(self.plant_csv.as_path())),
            ("--out", Some(self.ctrl_json.as_path())),
            ("--out", Some(self.ctrl_csv.as_path())),
        ])?;
        Ok(())
    }
}

fn check(a: &DemoArgs) -> Result<controller::config::Config> {
    let cfg = a.opts.check()?;
    positive("--duration", a.duration)?;
    if let Some(r) = a.rest_angle {
        if !r.is_finite() {
            return Err(bad(format!("--rest-angle must be finite, got {r}")));
        }
    }
    if a.seed.is_some() && !cfg.uncertain.iter().any(|u| u.parameter == "rest_angle") {
        return Err(bad(
            "--seed draws the rest angle from its [[uncertain]] distribution, but the config \
             has no uncertain rest_angle",
        ));
    }
    Ok(cfg)
}

pub fn demo(mut a: DemoArgs) -> Result<()> {
    a.opts.default_channel("demo");
    check(&a)?;
    let files = DemoFiles::next_to(&a.out);
    files.check(&a)?;
    let plant_bin = sibling_binary("plant-sim")?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;
    for p in [&files.plant_json, &files.ctrl_json] {
        let _ = std::fs::remove_file(p);
    }
    let interrupted = run_pair(&a, &files, &plant_bin)?;

    let report = summarise(&a, &files, interrupted)?;
    std::fs::write(&a.out, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", a.out.display()))?;
    print_final_line(&report);
    println!("demo: wrote {}", a.out.display());
    if let Some(plot) = &a.plot {
        plot_files(plot, &files, &report)?;
        println!("demo: wrote {}", plot.display());
    }
    if interrupted {
        return Err(
            Interrupted("demo interrupted: the summary covers the run until then".into()).into(),
        );
    }
    Ok(())
}

/// Starts both processes, prints the status line each second until the plant finishes (or
/// SIGINT/SIGTERM), stops the controller. Returns whether it was interrupted.
fn run_pair(a: &DemoArgs, files: &DemoFiles, plant_bin: &Path) -> Result<bool> {
    let o = &a.opts;
    let names = ServiceNames::new(o.channel()).map_err(|e| bad(e.to_string()))?;
    let node = create_node("demo")?;
    ensure_channel_free(&node, &names)?;
    let state_service = latest_value_service::<PlantState>(&node, &names.state)?;
    let mut plant_tel = LatestSubscriber::<PlantTelemetry>::create(&node, &names.plant_telemetry)?;
    let mut ctrl_tel =
        LatestSubscriber::<ControllerTelemetry>::create(&node, &names.controller_telemetry)?;
    // The commands carry the adaptive MPC's estimate.
    let mut commands = LatestSubscriber::<Command>::create(&node, &names.command)?;

    // The controller first, so that it hears the plant's first state.
    let mut ctrl = start_controller(&state_service, o, &files.ctrl_json, &files.ctrl_csv, &[])?;
    let mut plant = PlantRun {
        channel: o.channel(),
        config: o.config.as_deref(),
        duration: a.duration,
        rest_angle: a.rest_angle,
        seed: a.seed,
        out: &files.plant_json,
        record: &files.plant_csv,
        rt_priority: o.rt_priority,
        mlockall: o.mlockall,
        disturbance: &a.plant,
    }
    .start(plant_bin)?;
    println!(
        "demo: {} mode, {} s on channel {:?} (plant-sim pid {}, controller pid {})",
        o.mode.name(),
        a.duration,
        o.channel(),
        plant.pid(),
        ctrl.pid(),
    );

    let mut next = monotonic_ns() + 1_000_000_000;
    let mut snapshots = StatusSnapshots::new();
    let mut estimate = None;
    let plant_status = loop {
        if shutdown_requested() {
            println!("demo: interrupted; stopping the plant");
            break plant.stop(Duration::from_secs(10))?;
        }
        if let Some(s) = plant.try_wait()? {
            break s;
        }
        if let Some(s) = ctrl.try_wait()? {
            if shutdown_requested() {
                // The group's SIGINT reached it first: the interrupted branch stops the plant.
                continue;
            }
            plant.stop(Duration::from_secs(10))?;
            return Err(child_failed("controller run (exited during the demo)", s));
        }
        // Every plant sample is kept: the line pairs it with the controller's consistently.
        if let Some(t) = plant_tel.take_latest() {
            snapshots.push_plant(t);
        }
        if let Some(t) = ctrl_tel.take_latest() {
            snapshots.set_controller(t);
        }
        if let Some(c) = commands.take_latest() {
            estimate = Some(ShownEstimate {
                mean: c.estimate,
                low: c.estimate_low,
                high: c.estimate_high,
            });
        }
        let now = monotonic_ns();
        if now >= next {
            next += 1_000_000_000;
            match snapshots.pair() {
                Some((p, c)) => {
                    println!("{}", status_line(p, c, ramp(p.plant_time).angle, estimate))
                }
                None => println!("demo: waiting for the first answered state"),
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let interrupted = shutdown_requested();
    let ctrl_status = ctrl.stop(Duration::from_secs(10))?;
    drop((plant_tel, ctrl_tel, commands, state_service, node));
    if !plant_status.success() {
        return Err(child_failed("plant-sim", plant_status));
    }
    if !ctrl_status.success() {
        return Err(child_failed("controller run", ctrl_status));
    }
    Ok(interrupted)
}

/// The summary from the processes' outputs.
fn summarise(a: &DemoArgs, files: &DemoFiles, interrupted: bool) -> Result<DemoReport> {
    let pj = read_json(&files.plant_json)?;
    let cj = read_json(&files.ctrl_json)?;
    let (_, prow) = read_csv(&files.plant_csv)
        .with_context(|| format!("reading {}", files.plant_csv.display()))?;
    let samples: Vec<(f64, f64, f64)> = prow.iter().map(|r| (r[0], r[1], r[2])).collect();
    let states_published = count(&pj, &["states_published"]);
    let commands_applied = count(&pj, &["commands_received"]);
    Ok(DemoReport {
        duration_s: num(&pj, &["plant_time"]),
        rest_angle: num(&pj, &["rest_angle"]),
        mode: a.opts.mode.name(),
        tracking: tracking(&samples),
        cycle_us: CycleUs {
            p50: num(&cj, &["cycle_us", "p50"]),
            p99: num(&cj, &["cycle_us", "p99"]),
            p999: num(&cj, &["cycle_us", "p999"]),
            max: num(&cj, &["cycle_us", "max"]),
        },
        round_trip_us: RoundTripUs {
            p50: num(&pj, &["round_trip_us", "p50"]),
            p99: num(&pj, &["round_trip_us", "p99"]),
            max: num(&pj, &["round_trip_us", "max"]),
        },
        messages: Messages {
            states_published,
            states_received: count(&cj, &["messages", "states_received"]),
            commands_sent: count(&cj, &["messages", "commands_sent"]),
            commands_applied,
            lost: states_published.saturating_sub(commands_applied),
        },
        deadline_misses: count(&pj, &["overruns"]) + count(&cj, &["deadline_misses"]),
        watchdog_events: count(&pj, &["watchdog_events"]),
        interrupted,
        last_estimate: Some(cj["last_estimate"].clone()).filter(|e| e.is_object()),
    })
}

fn print_final_line(report: &DemoReport) {
    let estimate = match &report.last_estimate {
        Some(e) => format!(
            ", estimate {:.4} rad (99% interval [{:.4}, {:.4}], ESS {:.1})",
            num(e, &["estimate"]),
            num(e, &["low"]),
            num(e, &["high"]),
            num(e, &["ess"])
        ),
        None => String::new(),
    };
    println!(
        "demo: rest angle {:.4} rad, rms angle error {:.4} rad, cost {:.4}, cycle p50 {:.1} us, \
         round trip p50 {:.1} us, lost {}, deadline misses {}, watchdog events {}{estimate}",
        report.rest_angle,
        report.tracking.rms_angle,
        report.tracking.cost,
        report.cycle_us.p50,
        report.round_trip_us.p50,
        report.messages.lost,
        report.deadline_misses,
        report.watchdog_events
    );
}

/// The plot from the recordings.
fn plot_files(plot: &Path, files: &DemoFiles, report: &DemoReport) -> Result<()> {
    let (_, prow) = read_csv(&files.plant_csv)
        .with_context(|| format!("reading {}", files.plant_csv.display()))?;
    let (header, crow) = read_csv(&files.ctrl_csv)
        .with_context(|| format!("reading {}", files.ctrl_csv.display()))?;
    let samples: Vec<(f64, f64, f64)> = prow.iter().map(|r| (r[0], r[1], r[2])).collect();
    let cycles: Vec<(f64, f64)> = crow.iter().map(|r| (r[0], r[2])).collect();
    let torque: Vec<(f64, f64)> = prow.iter().map(|r| (r[0], r[3])).collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let estimates: Vec<[f64; 4]> =
        match (col("estimate"), col("estimate_low"), col("estimate_high")) {
            (Some(m), Some(l), Some(h)) => crow
                .iter()
                .filter(|r| r[m].is_finite())
                .map(|r| [r[0], r[m], r[l], r[h]])
                .collect(),
            _ => Vec::new(),
        };
    plot_run(plot, &samples, &torque, &cycles, &estimates, report)?;
    Ok(())
}

fn plot_run(
    path: &Path,
    samples: &[(f64, f64, f64)],
    torque: &[(f64, f64)],
    cycles: &[(f64, f64)],
    estimates: &[[f64; 4]],
    report: &DemoReport,
) -> Result<(), PlotError> {
    use plotters::prelude::*;
    let t_end = samples.last().map_or(1.0, |s| s.0).max(1e-3);
    let rows = if estimates.is_empty() { 4 } else { 5 };
    let root = SVGBackend::new(path, (1000, 300 * rows as u32)).into_drawing_area();
    let reference: Vec<(f64, f64, f64)> = samples
        .iter()
        .map(|s| {
            let r = ramp(s.0);
            (s.0, r.angle, r.speed)
        })
        .collect();
    type Series<'a> = Vec<(&'a str, RGBColor, Vec<(f64, f64)>)>;
    let draw = |area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
                title: &str,
                ylabel: &str,
                series: Series|
     -> Result<(), Box<dyn std::error::Error>> {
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
            .x_desc("plant time [s]")
            .y_desc(ylabel)
            .x_label_formatter(&plot::tick)
            .y_label_formatter(&plot::tick)
            .draw()?;
        for (_, color, pts) in series {
            chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
        }
        Ok(())
    };
    plot::drawing(path, || {
        root.fill(&WHITE)?;
        let root = root.titled(
            &format!(
                "controller demo: {} mode, rest angle {:.3} rad, rms angle error {:.3} rad",
                report.mode, report.rest_angle, report.tracking.rms_angle
            ),
            ("sans-serif", 20),
        )?;
        let panels = root.split_evenly((rows, 1));
        draw(
            &panels[0],
            "angle",
            "rad",
            vec![
                ("angle", BLUE, samples.iter().map(|s| (s.0, s.1)).collect()),
                (
                    "reference r1",
                    RED,
                    reference.iter().map(|s| (s.0, s.1)).collect(),
                ),
            ],
        )?;
        draw(
            &panels[1],
            "speed",
            "rad/s",
            vec![
                ("speed", BLUE, samples.iter().map(|s| (s.0, s.2)).collect()),
                (
                    "reference r2",
                    RED,
                    reference.iter().map(|s| (s.0, s.2)).collect(),
                ),
            ],
        )?;
        draw(
            &panels[2],
            "torque applied",
            "N m",
            vec![("torque", GREEN, torque.to_vec())],
        )?;
        draw(
            &panels[3],
            "controller cycle time (state received -> command published)",
            "us",
            vec![("cycle", MAGENTA, cycles.to_vec())],
        )?;
        if !estimates.is_empty() {
            let col = |k: usize| estimates.iter().map(|e| (e[0], e[k])).collect::<Vec<_>>();
            draw(
                &panels[4],
                "rest-angle posterior: mean and 99% interval against the true value",
                "rad",
                vec![
                    ("posterior mean", BLUE, col(1)),
                    ("99% low", CYAN, col(2)),
                    ("99% high", RGBColor(230, 140, 20), col(3)),
                    (
                        "true rest angle",
                        RED,
                        vec![(0.0, report.rest_angle), (t_end, report.rest_angle)],
                    ),
                ],
            )?;
        }
        root.present()?;
        Ok(())
    })
}

/// The finite range of `values`, padded by 5% (0..1 when there is none).
fn value_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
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
