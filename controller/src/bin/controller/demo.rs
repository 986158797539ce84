//! `controller demo`: both processes, the start-up scenario, a status line a second, the
//! summary JSON and the plot.

use super::launch::{count, num, read_json, sibling_binary, side_path, start_controller, PlantRun};
use super::{bad, positive, DemoArgs};
use anyhow::{anyhow, bail, Context, Result};
use controller::runtime::clock::monotonic_ns;
use controller::runtime::ports::{create_node, latest_value_service, LatestSubscriber};
use controller::runtime::record::read_csv;
use controller::runtime::reference::ramp;
use controller::runtime::signal::{install_shutdown_handler, request_shutdown, shutdown_requested};
use controller::runtime::tracking::{tracking, Tracking};
use serde::Serialize;
use shm_types::{ControllerTelemetry, PlantState, PlantTelemetry, ServiceNames};
use std::path::Path;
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

/// The demo's summary JSON.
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
}

pub fn demo(a: DemoArgs) -> Result<()> {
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
    let plant_bin = sibling_binary("plant-sim")?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;

    let plant_json = side_path(&a.out, "plant.json");
    let plant_csv = side_path(&a.out, "plant.csv");
    let ctrl_json = side_path(&a.out, "controller.json");
    let ctrl_csv = side_path(&a.out, "controller.csv");
    for p in [&plant_json, &ctrl_json] {
        let _ = std::fs::remove_file(p);
    }

    let names = ServiceNames::new(&a.opts.channel).map_err(|e| bad(e.to_string()))?;
    let node = create_node("demo")?;
    let state_service = latest_value_service::<PlantState>(&node, &names.state)?;
    let mut plant_tel = LatestSubscriber::<PlantTelemetry>::create(&node, &names.plant_telemetry)?;
    let mut ctrl_tel =
        LatestSubscriber::<ControllerTelemetry>::create(&node, &names.controller_telemetry)?;

    // The controller first, so that it hears the plant's first state.
    let o = &a.opts;
    let mut ctrl = start_controller(&state_service, o, &ctrl_json, &ctrl_csv, &[])?;
    let mut plant = PlantRun {
        channel: &o.channel,
        config: o.config.as_deref(),
        duration: a.duration,
        rest_angle: a.rest_angle,
        seed: a.seed,
        out: &plant_json,
        record: &plant_csv,
        rt_priority: o.rt_priority,
        mlockall: o.mlockall,
        disturbance: &a.plant,
    }
    .start(&plant_bin)?;
    println!(
        "demo: {} mode, {} s on channel {:?} (plant-sim pid {}, controller pid {})",
        o.mode.name(),
        a.duration,
        o.channel,
        plant.pid(),
        ctrl.pid(),
    );

    // One status line a second until the plant finishes its duration.
    let mut next = monotonic_ns() + 1_000_000_000;
    let (mut pt, mut ct) = (PlantTelemetry::default(), ControllerTelemetry::default());
    let plant_status = loop {
        if let Some(s) = plant.try_wait()? {
            break s;
        }
        if let Some(s) = ctrl.try_wait()? {
            plant.stop(Duration::from_secs(10))?;
            bail!("controller run exited during the demo ({s})");
        }
        if shutdown_requested() {
            println!("demo: interrupted; stopping the plant");
            break plant.stop(Duration::from_secs(10))?;
        }
        let now = monotonic_ns();
        if now >= next {
            next += 1_000_000_000;
            if let Some(t) = plant_tel.take_latest() {
                pt = t;
            }
            if let Some(t) = ctrl_tel.take_latest() {
                ct = t;
            }
            if pt.steps == 0 {
                println!("t=  0.00 s  waiting for the plant's first telemetry");
                continue;
            }
            let err = pt.angle - ramp(pt.plant_time).angle;
            println!(
                "t={:6.2} s  angle={:7.3} rad  err={:+7.3}  cycle p50/p99={:6.1}/{:6.1} us  \
                 cmds sent/recv/lost={}/{}/{}  misses={}  watchdog={}",
                pt.plant_time,
                pt.angle,
                err,
                ct.cycle_p50_us,
                ct.cycle_p99_us,
                ct.commands_sent,
                pt.commands_received,
                pt.states_published.saturating_sub(pt.commands_received),
                pt.overruns + ct.plans_late,
                pt.watchdog_events,
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let ctrl_status = ctrl.stop(Duration::from_secs(10))?;
    drop((plant_tel, ctrl_tel, state_service, node));
    if !plant_status.success() {
        bail!("plant-sim failed ({plant_status})");
    }
    if !ctrl_status.success() {
        bail!("controller run failed ({ctrl_status})");
    }

    let pj = read_json(&plant_json)?;
    let cj = read_json(&ctrl_json)?;
    let (_, prow) =
        read_csv(&plant_csv).with_context(|| format!("reading {}", plant_csv.display()))?;
    let (_, crow) =
        read_csv(&ctrl_csv).with_context(|| format!("reading {}", ctrl_csv.display()))?;
    let samples: Vec<(f64, f64, f64)> = prow.iter().map(|r| (r[0], r[1], r[2])).collect();
    let states_published = count(&pj, &["states_published"]);
    let commands_applied = count(&pj, &["commands_received"]);
    let report = DemoReport {
        duration_s: num(&pj, &["plant_time"]),
        rest_angle: num(&pj, &["rest_angle"]),
        mode: o.mode.name(),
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
    };
    std::fs::write(&a.out, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "demo: rest angle {:.4} rad, rms angle error {:.4} rad, cost {:.4}, cycle p50 {:.1} us, \
         round trip p50 {:.1} us, lost {}, deadline misses {}, watchdog events {}",
        report.rest_angle,
        report.tracking.rms_angle,
        report.tracking.cost,
        report.cycle_us.p50,
        report.round_trip_us.p50,
        report.messages.lost,
        report.deadline_misses,
        report.watchdog_events
    );
    println!("demo: wrote {}", a.out.display());
    if let Some(plot) = &a.plot {
        let cycles: Vec<(f64, f64)> = crow.iter().map(|r| (r[0], r[2])).collect();
        let torque: Vec<(f64, f64)> = prow.iter().map(|r| (r[0], r[3])).collect();
        // Columns 7..=9 of the controller recording: estimate and its 99% interval.
        let estimates: Vec<[f64; 4]> = crow
            .iter()
            .filter(|r| r.len() > 9 && r[7].is_finite())
            .map(|r| [r[0], r[7], r[8], r[9]])
            .collect();
        plot_run(plot, &samples, &torque, &cycles, &estimates, &report)
            .with_context(|| format!("writing the plot {}", plot.display()))?;
        println!("demo: wrote {}", plot.display());
    }
    if shutdown_requested() {
        request_shutdown();
    }
    Ok(())
}

fn plot_run(
    path: &Path,
    samples: &[(f64, f64, f64)],
    torque: &[(f64, f64)],
    cycles: &[(f64, f64)],
    estimates: &[[f64; 4]],
    report: &DemoReport,
) -> Result<()> {
    use plotters::prelude::*;
    let t_end = samples.last().map_or(1.0, |s| s.0).max(1e-3);
    let rows = if estimates.is_empty() { 4 } else { 5 };
    let root = SVGBackend::new(path, (1000, 300 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
    let root = root
        .titled(
            &format!(
                "controller demo: {} mode, rest angle {:.3} rad, rms angle error {:.3} rad",
                report.mode, report.rest_angle, report.tracking.rms_angle
            ),
            ("sans-serif", 20),
        )
        .map_err(|e| anyhow!("{e:?}"))?;
    let panels = root.split_evenly((rows, 1));
    let range = |vals: &mut dyn Iterator<Item = f64>| {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in vals {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if !lo.is_finite() {
            (0.0, 1.0)
        } else {
            let pad = ((hi - lo) * 0.05).max(1e-3);
            (lo - pad, hi + pad)
        }
    };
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
     -> Result<()> {
        let (lo, hi) = range(&mut series.iter().flat_map(|s| s.2.iter().map(|p| p.1)));
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(|e| anyhow!("{e:?}"))?;
        chart
            .configure_mesh()
            .x_desc("plant time [s]")
            .y_desc(ylabel)
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
        for (name, color, pts) in series {
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(|e| anyhow!("{e:?}"))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow!("{e:?}"))?;
        Ok(())
    };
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
                ("99% high", CYAN, col(3)),
                (
                    "true rest angle",
                    RED,
                    vec![(0.0, report.rest_angle), (t_end, report.rest_angle)],
                ),
            ],
        )?;
    }
    root.present().map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}
