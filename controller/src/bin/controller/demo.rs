//! `controller demo`: both processes, the start-up scenario, a status line a second, the
//! summary JSON and the plot. The run and the summary are `controller::runtime::demo`.

use super::{bad, positive, DemoArgs};
use anyhow::{Context, Result};
use controller::output::check_outputs;
use controller::plot::{self, LegendEntry, PlotError};
use controller::runtime::demo::{
    plant_samples, run_pair, summarise, DemoFiles, DemoProcesses, DemoReport,
};
use controller::runtime::launch::{sibling_binary, PlantArgs};
use controller::runtime::plant_loop::PlantRecord;
use controller::runtime::record::read_records;
use controller::runtime::reference::ramp;
use controller::runtime::report::write_report;
use controller::runtime::serve::CycleRecord;
use controller::runtime::signal::install_shutdown_handler;
use controller::runtime::Interrupted;
use std::path::Path;

/// Every output can be written (checked before anything starts).
fn check_files(a: &DemoArgs, files: &DemoFiles) -> Result<()> {
    check_outputs([
        ("--out", Some(a.out.as_path())),
        ("--plot", a.plot.as_deref()),
        ("--out", Some(files.plant_json.as_path())),
        ("--out", Some(files.plant_csv.as_path())),
        ("--out", Some(files.ctrl_json.as_path())),
        ("--out", Some(files.ctrl_csv.as_path())),
    ])?;
    Ok(())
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
    check_files(&a, &files)?;
    let plant_bin = sibling_binary("plant-sim")?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;
    for p in [&files.plant_json, &files.ctrl_json] {
        let _ = std::fs::remove_file(p);
    }
    let me = std::env::current_exe().context("locating the controller executable")?;
    let run_args = a.opts.run_args(&files.ctrl_json, &files.ctrl_csv, &[]);
    let disturbance = a.plant.disturbance();
    let o = &a.opts;
    let processes = DemoProcesses {
        channel: o.channel(),
        mode: o.mode.name(),
        controller: (&me, &run_args),
        plant_program: &plant_bin,
        plant: PlantArgs {
            channel: o.channel(),
            config: o.config.as_deref(),
            duration: a.duration,
            rest_angle: a.rest_angle,
            seed: a.seed,
            out: &files.plant_json,
            record: &files.plant_csv,
            rt_priority: o.rt_priority,
            mlockall: o.mlockall,
            disturbance: &disturbance,
        },
    };
    let interrupted = run_pair(&processes, &mut |line| println!("{line}"))?;

    let report = summarise(o.mode.name(), &files, interrupted)?;
    write_report(&a.out, &report)?;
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

fn print_final_line(report: &DemoReport) {
    let estimate = match &report.last_estimate {
        Some(e) => format!(
            ", estimate {:.4} rad (99% interval [{:.4}, {:.4}], ESS {:.1})",
            e.estimate, e.low, e.high, e.ess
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
    let plant: Vec<PlantRecord> = read_records(&files.plant_csv)
        .with_context(|| format!("reading {}", files.plant_csv.display()))?;
    let cycles: Vec<CycleRecord> = read_records(&files.ctrl_csv)
        .with_context(|| format!("reading {}", files.ctrl_csv.display()))?;
    let samples = plant_samples(&plant);
    let cycle_times: Vec<(f64, f64)> = cycles.iter().map(|r| (r.plant_time, r.cycle_us)).collect();
    let torque: Vec<(f64, f64)> = plant.iter().map(|r| (r.t, r.torque)).collect();
    let estimates: Vec<[f64; 4]> = cycles
        .iter()
        .filter(|r| r.estimate.is_finite())
        .map(|r| [r.plant_time, r.estimate, r.estimate_low, r.estimate_high])
        .collect();
    plot_run(plot, &samples, &torque, &cycle_times, &estimates, report)?;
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
