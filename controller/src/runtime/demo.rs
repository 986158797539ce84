//! `controller demo`: both processes on one channel (the drivetrain's start-up scenario, or any
//! model's closed loop), a status line a second in the model's names and units, and the summary
//! ([`DemoReport`], `run.json`) from the processes' own outputs.

use super::cycle::CycleCounters;
use super::launch::{
    child_failed, ensure_channel_free, side_path, start_controller, ChildProcess, PlantArgs, Spawn,
};
use super::plant_loop::{PlantRecord, PlantReport};
use super::ports::{create_node, LatestSubscriber};
use super::record::read_records;
use super::reference::ramp;
use super::report::read_report;
use super::round_trip::{join, RoundTripParts};
use super::serve::{ControllerRunReport, CycleRecord, PublishedEstimate};
use super::signal::shutdown_requested;
use super::stats::Percentiles;
use super::status::{softened_warning, status_line, ShownEstimate, StatusSnapshots};
use super::tracking::{tracking, Tracking};
use super::BadInput;
use crate::config::Config;
use crate::model::ModelKind;
use crate::mpc::Mode;
use crate::nan_serde::f64_or_nan;
use crate::ocp::ConstrainedState;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use shm_types::{ControllerTelemetry, InputPlan, PlantTelemetry, ServiceNames};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The messages along the loop plant -> controller -> plant.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LoopMessages {
    /// States the plant published.
    pub states_published: u64,
    /// States the controller took.
    pub states_received: u64,
    /// Commands the controller published.
    pub commands_sent: u64,
    /// Commands the plant applied.
    pub commands_applied: u64,
    /// States not answered by an applied command: overwritten before the controller took
    /// them, rejected, or unanswered at shutdown (normally the last one).
    pub lost: u64,
}

impl LoopMessages {
    /// The counts of one run from both reports.
    pub fn of(plant: &PlantReport, ctrl: &ControllerRunReport) -> Self {
        Self {
            states_published: plant.states_published,
            states_received: ctrl.report.messages.states_received,
            commands_sent: ctrl.report.messages.commands_sent,
            commands_applied: plant.commands_received,
            lost: plant
                .states_published
                .saturating_sub(plant.commands_received),
        }
    }
}

/// How closely one state held its `[mpc] setpoint` over the published states after the first
/// (each at the end of a control period when one state is published per period, as do-mpc's
/// closed-loop results list them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetpointTracking {
    /// The state's name.
    pub state: String,
    /// Its setpoint.
    pub setpoint: f64,
    /// `sum (x - setpoint)^2` over the states.
    #[serde(deserialize_with = "f64_or_nan")]
    pub sum_squared: f64,
    /// Root mean square of `x - setpoint`.
    #[serde(deserialize_with = "f64_or_nan")]
    pub rms: f64,
    /// The last state's value.
    #[serde(deserialize_with = "f64_or_nan")]
    pub last: f64,
}

/// A `[[constraint]]` bound on a state, checked on the true states the plant recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundCheck {
    /// The state's name.
    pub state: String,
    /// The upper bound, if any.
    pub upper: Option<f64>,
    /// The lower bound, if any.
    pub lower: Option<f64>,
    /// Largest value recorded.
    #[serde(deserialize_with = "f64_or_nan")]
    pub max: f64,
    /// Smallest value recorded.
    #[serde(deserialize_with = "f64_or_nan")]
    pub min: f64,
    /// Recorded states outside the bounds.
    pub violating: usize,
    /// Recorded states.
    pub states: usize,
}

/// What `controller demo` writes (`run.json`): the documented keys, then `interrupted` and
/// (adaptive mode) the last published estimate. The drivetrain's `rest_angle` and `tracking`
/// (against the ramp of eq. 29) only for the drivetrain; any model's setpoint tracking and
/// constraint checks beside them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoReport {
    /// The plant's model.
    #[serde(default)]
    pub model: String,
    /// Plant time run, in the model's unit (seconds for the drivetrain).
    #[serde(deserialize_with = "f64_or_nan")]
    pub duration_s: f64,
    /// The unit of `duration_s`.
    #[serde(default)]
    pub time_unit: String,
    /// The plant's true rest angle (the drivetrain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_angle: Option<f64>,
    /// The true parameters of the plant by name.
    #[serde(default)]
    pub parameters: std::collections::BTreeMap<String, f64>,
    /// The planning mode.
    pub mode: Mode,
    /// Tracking of the drivetrain's reference over the plant's recorded states.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<Tracking>,
    /// Any model's states with a setpoint.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub setpoints: Vec<SetpointTracking>,
    /// The `[[constraint]]` bounds on plain states, on the recorded true states.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub constraints: Vec<BoundCheck>,
    /// The controller's cycle: state taken -> command published, microseconds.
    pub cycle_us: Percentiles,
    /// The plant's round trip: state published -> answering command held, microseconds.
    pub round_trip_us: Percentiles,
    /// The round trip's parts over the states both recordings hold (wake, cycle, delivery;
    /// [`RoundTripParts`]), microseconds.
    #[serde(default)]
    pub round_trip_parts: RoundTripParts,
    /// Split real-time iterations (`[mpc] phases = "split"`): the controller's preparation
    /// after each command, microseconds, outside `cycle_us` (the key only then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prepare_us: Option<Percentiles>,
    /// The message counts.
    pub messages: LoopMessages,
    /// Plant periods skipped plus controller plans over budget (both named apart below).
    pub deadline_misses: u64,
    /// Plant periods skipped (the plant's overruns).
    pub plant_periods_skipped: u64,
    /// The controller's plans by outcome.
    pub plans: PlanOutcomes,
    /// Watchdog entries of the plant.
    pub watchdog_events: u64,
    /// SIGINT/SIGTERM stopped the plant before its duration (the key only then: a complete
    /// run has exactly the documented keys).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub interrupted: bool,
    /// The adaptive MPC's last estimate (`controller.json`'s `last_estimate`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_estimate: Option<PublishedEstimate>,
}

/// The controller's plans by outcome (`controller.json`'s counters): every one but the failed
/// went out as planned; a failed or late plan was bridged by the shifted previous plan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlanOutcomes {
    /// Over the time budget.
    pub late: u64,
    /// The planner failed (bridged when a previous plan existed).
    pub failed: u64,
    /// Of the failed, those whose hard chance constraints were infeasible.
    pub infeasible: u64,
    /// Failed with nothing to bridge: no command went out.
    pub unbridged: u64,
    /// Relaxed a soft chance constraint.
    pub softened: u64,
    /// Constrained QPs solved again from the cold start (the plan unaffected, only its time).
    pub qp_cold_restarts: u64,
}

impl PlanOutcomes {
    /// From the controller's counters.
    pub fn of(k: &CycleCounters) -> Self {
        Self {
            late: k.plans_late,
            failed: k.plans_failed,
            infeasible: k.plans_infeasible,
            unbridged: k.plans_unbridged,
            softened: k.plans_softened,
            qp_cold_restarts: k.qp_cold_restarts,
        }
    }
}

/// The demo's output files beside its summary.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DemoFiles {
    /// The plant's report.
    pub plant_json: PathBuf,
    /// The plant's recording.
    pub plant_csv: PathBuf,
    /// The controller's report.
    pub ctrl_json: PathBuf,
    /// The controller's recording.
    pub ctrl_csv: PathBuf,
}

impl DemoFiles {
    /// `<stem>.plant.json`, `<stem>.plant.csv`, `<stem>.controller.json` and
    /// `<stem>.controller.csv` next to `out`.
    pub fn next_to(out: &Path) -> Self {
        Self {
            plant_json: side_path(out, "plant.json"),
            plant_csv: side_path(out, "plant.csv"),
            ctrl_json: side_path(out, "controller.json"),
            ctrl_csv: side_path(out, "controller.csv"),
        }
    }
}

/// The two processes of a demo.
#[derive(Clone, Debug)]
pub struct DemoProcesses<'a> {
    /// The plant's model (the status line's names and units).
    pub model: ModelKind,
    /// The channel.
    pub channel: &'a str,
    /// The planning mode, for the first line.
    pub mode: Mode,
    /// The controller executable and its `run` arguments.
    pub controller: (&'a Path, &'a [String]),
    /// The plant-sim executable.
    pub plant_program: &'a Path,
    /// Its run.
    pub plant: PlantArgs<'a>,
}

/// Starts both processes (the controller first, so that it hears the plant's first state),
/// gives `say` a status line each second until the plant finishes (or SIGINT/SIGTERM), stops
/// the controller. Returns whether it was interrupted.
pub fn run_pair(p: &DemoProcesses, say: &mut dyn FnMut(String)) -> Result<bool> {
    let names = ServiceNames::new(p.channel).map_err(|e| BadInput(e.to_string()))?;
    let node = create_node("demo")?;
    ensure_channel_free(&node, &names)?;
    let mut plant_tel = LatestSubscriber::<PlantTelemetry>::create(&node, &names.plant_telemetry)?;
    let mut ctrl_tel =
        LatestSubscriber::<ControllerTelemetry>::create(&node, &names.controller_telemetry)?;
    // The commands carry the adaptive MPC's estimate.
    let mut commands = LatestSubscriber::<InputPlan>::create(&node, &names.command)?;

    let (program, args) = p.controller;
    let spawn = Spawn::new("controller run", program, args);
    let mut ctrl = start_controller(&spawn, p.channel, Duration::from_secs(30))?;
    let mut plant = p.plant.start(p.plant_program)?;
    say(format!(
        "demo: {} {} mode, {} {} on channel {:?} (plant-sim pid {}, controller pid {})",
        p.model.name(),
        p.mode,
        p.plant.duration,
        p.model.time_unit(),
        p.channel,
        plant.pid(),
        ctrl.pid(),
    ));
    let mut status = Status {
        model: p.model,
        snapshots: StatusSnapshots::new(),
        estimate: None,
        next_ns: super::clock::monotonic_ns() + 1_000_000_000,
        warned_softened: false,
    };
    let plant_status = loop {
        if shutdown_requested() {
            say("demo: interrupted; stopping the plant".into());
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
            status.snapshots.push_plant(t);
        }
        if let Some(t) = ctrl_tel.take_latest() {
            if let Some(w) = softened_warning(&t).filter(|_| !status.warned_softened) {
                status.warned_softened = true;
                say(format!("demo: {w}"));
            }
            status.snapshots.set_controller(t);
        }
        if let Some(c) = commands.take_latest() {
            status.estimate = Some(ShownEstimate {
                mean: c.estimate,
                low: c.estimate_low,
                high: c.estimate_high,
            });
        }
        if let Some(line) = status.line_due() {
            say(line);
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let interrupted = shutdown_requested();
    finish(plant_status, &mut ctrl)?;
    drop((plant_tel, ctrl_tel, commands, node));
    Ok(interrupted)
}

/// Stops the controller; either process's failure is the error.
fn finish(plant_status: std::process::ExitStatus, ctrl: &mut ChildProcess) -> Result<()> {
    let ctrl_status = ctrl.stop(Duration::from_secs(10))?;
    if !plant_status.success() {
        return Err(child_failed("plant-sim", plant_status));
    }
    if !ctrl_status.success() {
        return Err(child_failed("controller run", ctrl_status));
    }
    Ok(())
}

/// The status line's state.
struct Status {
    model: ModelKind,
    snapshots: StatusSnapshots,
    estimate: Option<ShownEstimate>,
    next_ns: u64,
    /// The softened plans' warning was given.
    warned_softened: bool,
}

impl Status {
    /// The line, once a second.
    fn line_due(&mut self) -> Option<String> {
        let now = super::clock::monotonic_ns();
        if now < self.next_ns {
            return None;
        }
        self.next_ns += 1_000_000_000;
        Some(match self.snapshots.pair() {
            Some((p, c)) => {
                let r1 = (self.model == ModelKind::Drivetrain).then(|| ramp(p.plant_time).angle);
                status_line(p, c, self.model, r1, self.estimate)
            }
            None => "demo: waiting for the first answered state".into(),
        })
    }
}

/// The drivetrain's recorded states as `(t, angle, speed)`.
pub fn plant_samples(rows: &[PlantRecord]) -> Vec<(f64, f64, f64)> {
    rows.iter().map(|r| (r.t, r.x0, r.x1)).collect()
}

/// Every `[mpc] setpoint` of `cfg` over the states after the first (each state a model's
/// state vector, or longer: a [`PlantRecord`]'s columns).
pub fn setpoint_tracking<S: AsRef<[f64]>>(cfg: &Config, states: &[S]) -> Vec<SetpointTracking> {
    let Some(setpoints) = &cfg.mpc.setpoint else {
        return Vec::new();
    };
    let names = cfg.model.state_names();
    let after_first = states.get(1..).unwrap_or(&[]);
    setpoints
        .iter()
        .filter_map(|(name, &setpoint)| {
            let k = names.iter().position(|n| n == name)?;
            let errors: Vec<f64> = after_first
                .iter()
                .map(|x| x.as_ref()[k] - setpoint)
                .collect();
            let sum_squared: f64 = errors.iter().map(|e| e * e).sum();
            Some(SetpointTracking {
                state: name.clone(),
                setpoint,
                sum_squared,
                rms: (sum_squared / errors.len().max(1) as f64).sqrt(),
                last: states.last().map_or(f64::NAN, |x| x.as_ref()[k]),
            })
        })
        .collect()
}

/// The `[[constraint]]` bounds of `cfg` on plain states (not `_error` ones) against every
/// state of `states` (as in [`setpoint_tracking`]).
pub fn bound_checks<S: AsRef<[f64]>>(cfg: &Config, states: &[S]) -> Vec<BoundCheck> {
    let names = cfg.model.state_names();
    cfg.constraint
        .iter()
        .filter_map(|c| {
            let state = ConstrainedState::parse(&c.state, &names).filter(|s| !s.is_error())?;
            let values: Vec<f64> = states
                .iter()
                .map(|x| x.as_ref()[state.component()])
                .collect();
            let outside = |v: f64| c.upper.is_some_and(|u| v > u) || c.lower.is_some_and(|l| v < l);
            Some(BoundCheck {
                state: c.state.clone(),
                upper: c.upper,
                lower: c.lower,
                max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                min: values.iter().copied().fold(f64::INFINITY, f64::min),
                violating: values.iter().filter(|v| outside(**v)).count(),
                states: values.len(),
            })
        })
        .collect()
}

/// The recorded true states, all [`shm_types::MAX_STATES`] columns of each row.
pub fn recorded_states(rows: &[PlantRecord]) -> Vec<[f64; shm_types::MAX_STATES]> {
    rows.iter().map(|r| r.state()).collect()
}

/// The summary from the processes' outputs, for the configuration `cfg` both ran.
pub fn summarise(
    cfg: &Config,
    mode: Mode,
    files: &DemoFiles,
    interrupted: bool,
) -> Result<DemoReport> {
    let plant: PlantReport = read_report(&files.plant_json)?;
    let ctrl: ControllerRunReport = read_report(&files.ctrl_json)?;
    let rows: Vec<PlantRecord> = read_records(&files.plant_csv)
        .with_context(|| format!("reading {}", files.plant_csv.display()))?;
    // Without the controller's recording the summary still stands, without the parts.
    let cycles: Vec<CycleRecord> = read_records(&files.ctrl_csv).unwrap_or_else(|e| {
        tracing::warn!(
            "{}: {e}; the round trip's parts are left out",
            files.ctrl_csv.display()
        );
        Vec::new()
    });
    let parts = RoundTripParts::of(&join(&rows, &cycles, Some(plant.run_id)));
    let drivetrain = cfg.model == ModelKind::Drivetrain;
    Ok(DemoReport {
        model: cfg.model.name().to_string(),
        duration_s: plant.plant_time,
        time_unit: cfg.model.time_unit().to_string(),
        rest_angle: drivetrain.then_some(plant.rest_angle),
        parameters: plant.parameters.clone(),
        mode,
        tracking: drivetrain.then(|| tracking(&plant_samples(&rows))),
        setpoints: setpoint_tracking(cfg, &recorded_states(&rows)),
        constraints: bound_checks(cfg, &recorded_states(&rows)),
        cycle_us: ctrl.report.cycle_us,
        round_trip_us: plant.round_trip_us,
        round_trip_parts: parts,
        prepare_us: (ctrl.report.prepare_us.count > 0).then_some(ctrl.report.prepare_us),
        messages: LoopMessages::of(&plant, &ctrl),
        deadline_misses: plant.overruns + ctrl.report.deadline_misses,
        plant_periods_skipped: plant.overruns,
        plans: PlanOutcomes::of(&ctrl.report.counters),
        watchdog_events: plant.watchdog_events,
        interrupted,
        last_estimate: ctrl.report.last_estimate,
    })
}
