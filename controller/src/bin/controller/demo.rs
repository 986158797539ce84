//! `controller demo`: both processes for the configured model (the drivetrain's start-up
//! scenario, or any model's closed loop), a status line a second, the summary JSON and the
//! plot. The run and the summary are `controller::runtime::demo`.

use super::{bad, positive, say, DemoArgs};
use anyhow::{Context, Result};
use controller::config::{Config, ConstraintSpec};
use controller::model::ModelKind;
use controller::output::{check_outputs, lock_output};
use controller::plot::demo::{drivetrain_run, Recorded};
use controller::runtime::demo::{
    plant_samples, run_pair, summarise, DemoFiles, DemoProcesses, DemoReport,
};
use controller::runtime::launch::{sibling_binary, PlantArgs};
use controller::runtime::plant_loop::PlantRecord;
use controller::runtime::record::read_records;
use controller::runtime::report::write_report;
use controller::runtime::round_trip::join;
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

/// Control periods a demo of a model other than the drivetrain runs by default (do-mpc's
/// closed loop of the CSTR).
const MODEL_DEMO_PERIODS: f64 = 50.0;

/// The checked configuration and the plant time to run. The plant's own flags (`--set`,
/// `--scale`, `--seed`, the noise flags) are checked next with plant-sim's checks
/// ([`PlantArgs::check`]).
fn check(a: &DemoArgs) -> Result<(Config, f64)> {
    let cfg = a.opts.check()?;
    let drivetrain = cfg.model == ModelKind::Drivetrain;
    let duration = match a.duration {
        Some(d) => d,
        None if drivetrain => 20.0,
        None => MODEL_DEMO_PERIODS * cfg.mpc.horizon / cfg.mpc.intervals as f64,
    };
    positive("--duration", duration)?;
    if let Some(r) = a.rest_angle {
        if !drivetrain {
            return Err(bad(format!(
                "--rest-angle is the drivetrain's; model \"{}\" takes --set NAME=VALUE",
                cfg.model.name()
            )));
        }
        if !r.is_finite() {
            return Err(bad(format!("--rest-angle must be finite, got {r}")));
        }
    }
    if drivetrain && a.seed.is_some() && !cfg.uncertain.iter().any(|u| u.parameter == "rest_angle")
    {
        return Err(bad(
            "--seed draws the rest angle from its [[uncertain]] distribution, but the config \
             has no uncertain rest_angle",
        ));
    }
    Ok((cfg, duration))
}

pub fn demo(mut a: DemoArgs) -> Result<()> {
    a.opts.default_channel("demo");
    let (cfg, duration) = check(&a)?;
    let files = DemoFiles::next_to(&a.out);
    let disturbance = a.plant.disturbance();
    let o = &a.opts;
    let plant = PlantArgs {
        channel: o.channel(),
        config: o.config.as_deref(),
        duration,
        rest_angle: a.rest_angle,
        seed: a.seed,
        set: &a.set,
        out: &files.plant_json,
        record: &files.plant_csv,
        rt_priority: o.rt_priority,
        mlockall: o.mlockall,
        disturbance: &disturbance,
        // Any model but the drivetrain (at rest under torque 0) starts where its x0 is not
        // an equilibrium of the safe input: its clock waits for the first plan.
        hold_until_command: cfg.model != ModelKind::Drivetrain,
        slow_down: a.plant.slow_down,
        spin_us: (o.spin_us > 0.0).then_some(o.spin_us),
    };
    // The flags passed on to plant-sim, with its own checks: a bad one is refused (exit 2,
    // naming it) before any process starts or any file is written.
    plant.check(&cfg)?;
    check_files(&a, &files)?;
    // This run owns --out (and the children's files beside it) until it ends: a second job on
    // the same path is refused here, before it starts anything.
    let _lock = lock_output("--out", &a.out)?;
    let plant_bin = sibling_binary("plant-sim")?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT/SIGHUP handler")?;
    // The summary reads only what this run's children write: no earlier run's files.
    for p in [
        &files.plant_json,
        &files.plant_csv,
        &files.ctrl_json,
        &files.ctrl_csv,
    ] {
        let _ = std::fs::remove_file(p);
    }
    let me = std::env::current_exe().context("locating the controller executable")?;
    let run_args = o
        .slowed(a.plant.slow_down)
        .run_args(&files.ctrl_json, &files.ctrl_csv, &[]);
    let processes = DemoProcesses {
        model: cfg.model,
        channel: o.channel(),
        mode: o.mode,
        controller: (&me, &run_args),
        plant_program: &plant_bin,
        plant,
    };
    let interrupted = run_pair(&processes, &mut |line| say(&line))?;

    let report = summarise(&cfg, o.mode, &files, interrupted)?;
    write_report(&a.out, &report)?;
    say(&final_line(&report));
    say(&format!("demo: wrote {}", a.out.display()));
    if let Some(plot) = &a.plot {
        match cfg.model {
            ModelKind::Drivetrain => plot_files(plot, &cfg.constraint, &files, &report)?,
            _ => super::demo_plot::plot_model_run(plot, &cfg, &files, &report)?,
        }
        say(&format!("demo: wrote {}", plot.display()));
    }
    if interrupted {
        return Err(
            Interrupted("demo interrupted: the summary covers the run until then".into()).into(),
        );
    }
    Ok(())
}

/// The summary line: the drivetrain's tracking of the ramp, or any model's setpoints and
/// bounds; then the loop's figures.
fn final_line(report: &DemoReport) -> String {
    let estimate = match &report.last_estimate {
        Some(e) => format!(
            ", estimate {:.4} rad (99% interval [{:.4}, {:.4}], ESS {:.1})",
            e.estimate, e.low, e.high, e.ess
        ),
        None => String::new(),
    };
    let plant = match (&report.tracking, report.rest_angle) {
        (Some(t), Some(r)) => format!(
            "rest angle {r:.4} rad, rms angle error {:.4} rad, cost {:.4}",
            t.rms_angle, t.cost
        ),
        _ => {
            let mut parts: Vec<String> = report
                .setpoints
                .iter()
                .map(|s| {
                    format!(
                        "sum ({} - {})^2 = {:.5}, last {} = {:.4}",
                        s.state, s.setpoint, s.sum_squared, s.state, s.last
                    )
                })
                .collect();
            parts.extend(report.constraints.iter().map(|c| {
                format!(
                    "max {} = {:.3}, {} of {} states outside the bound",
                    c.state, c.max, c.violating, c.states
                )
            }));
            format!("{}: {}", report.model, parts.join(", "))
        }
    };
    let cycle = match &report.prepare_us {
        Some(p) => format!(
            "cycle (feedback) p50 {:.1} us, preparation p50 {:.1} us",
            report.cycle_us.p50, p.p50
        ),
        None => format!("cycle p50 {:.1} us", report.cycle_us.p50),
    };
    let parts = &report.round_trip_parts;
    format!(
        "demo: {plant}, {cycle}, round trip p50 {:.1} us (wake {:.1} + cycle {:.1} + delivery \
         {:.1}, medians), lost {}, plant periods skipped {}, plans late {} softened {} failed \
         {} (infeasible {}), watchdog events {}{estimate}",
        report.round_trip_us.p50,
        parts.wake_us.p50,
        parts.cycle_us.p50,
        parts.delivery_us.p50,
        report.messages.lost,
        report.plant_periods_skipped,
        report.plans.late,
        report.plans.softened,
        report.plans.failed,
        report.plans.infeasible,
        report.watchdog_events
    )
}

/// The plot from the recordings, with the `constraints`' bounds.
fn plot_files(
    plot: &Path,
    constraints: &[ConstraintSpec],
    files: &DemoFiles,
    report: &DemoReport,
) -> Result<()> {
    let plant: Vec<PlantRecord> = read_records(&files.plant_csv)
        .with_context(|| format!("reading {}", files.plant_csv.display()))?;
    let cycles: Vec<CycleRecord> = read_records(&files.ctrl_csv)
        .with_context(|| format!("reading {}", files.ctrl_csv.display()))?;
    let samples = plant_samples(&plant);
    let cycle_times: Vec<(f64, f64)> = cycles.iter().map(|r| (r.plant_time, r.cycle_us)).collect();
    let torque: Vec<(f64, f64)> = plant.iter().map(|r| (r.t, r.u0)).collect();
    let estimates: Vec<[f64; 4]> = cycles
        .iter()
        .filter(|r| r.estimate.is_finite())
        .map(|r| [r.plant_time, r.estimate, r.estimate_low, r.estimate_high])
        .collect();
    let round_trips = join(&plant, &cycles, None);
    let run = Recorded {
        samples: &samples,
        torque: &torque,
        cycles: &cycle_times,
        estimates: &estimates,
        round_trips: &round_trips,
    };
    drivetrain_run(plot, &run, constraints, report)?;
    Ok(())
}
