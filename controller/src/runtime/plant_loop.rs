//! The plant process's loop (`plant-sim`): any model's [`PlantCore`] at a fixed rate over
//! iceoryx2, as [`super::serve`] is the controller's.
//!
//! Each period (absolute deadlines; a missed period is skipped and counted, never caught up) it
//! takes one RK4 step under the held plan, and every `publish_every` steps it publishes a
//! [`Measurement`]. Between periods it sleeps on the command event (`ppoll` with the time left
//! to the deadline), so that a command is held as soon as it arrives and the round trip can be
//! measured. It never blocks on the controller: without a plan, with an exhausted plan or after
//! the command timeout it applies the safe input and raises the watchdog flag.
//!
//! Plant time is in the model's unit and runs `time_scale` units per wall second: 1 for the
//! drivetrain (seconds), so that a model in hours (the CSTR) can pass one control period of
//! its MPC in one published state.
//!
//! [`PlantSetup::new`] turns plant-sim's flags and the configuration into the core and the
//! loop's settings (every check, the true parameters, the `--seed` draw); [`plant_loop`] runs it
//! and returns the [`PlantReport`] (`plant.json`) and the recording ([`PlantRecord`] rows).

use super::clock::{monotonic_ns, sleep_until_ns, Pacer};
use super::plant::{PlantCore, PlantRejection, PlantSettings};
use super::ports::{create_node, EventWaiter, LatestPublisher, LatestSubscriber, PortError, Wake};
use super::record::Recorder;
use super::serve::TELEMETRY_PERIOD_NS;
use super::signal::shutdown_requested;
use super::stats::{LatencyHistogram, Percentiles};
use super::{bad, new_run_id};
use crate::config::Config;
use crate::model::{Describe, FromParameters, ModelKind, INERTIA, REST_ANGLE};
use crate::nan_serde::f64_or_nan;
use crate::noise::{process_noise_torque, NoiseSource, NoiseSpec, BOTH_PROCESS_NOISES};
use crate::prior::Prior;
use crate::setup::{initial_state, ProblemSettings};
use anyhow::Result;
use serde::{Deserialize, Serialize};
use shm_types::{
    InputPlan, Measurement, PlantTelemetry, ServiceNames, StatusFlags, MAX_INPUTS, MAX_STATES,
};
use std::collections::BTreeMap;

/// States remembered for the round-trip measurement.
const RING: usize = 256;

crate::record! {
    /// One row of the plant's recording (`plant-sim --record`): every published state, with
    /// the true state (without measurement noise) and the applied inputs, in the model's
    /// order (`x0` = the drivetrain's angle, `x1` its speed, `u0` its torque); columns past the
    /// model's sizes are 0.
    pub struct PlantRecord {
        /// Plant time, in the model's unit.
        t: f64,
        /// True state 0.
        x0: f64,
        /// True state 1.
        x1: f64,
        /// True state 2.
        x2: f64,
        /// True state 3.
        x3: f64,
        /// True state 4.
        x4: f64,
        /// True state 5.
        x5: f64,
        /// True state 6.
        x6: f64,
        /// True state 7.
        x7: f64,
        /// Input 0 applied in the last step.
        u0: f64,
        /// Input 1.
        u1: f64,
        /// Input 2.
        u2: f64,
        /// Input 3.
        u3: f64,
        /// Status flags of the published state ([`StatusFlags`] bits).
        flags: u32,
        /// Sequence number of the held command (0: none).
        command_seq: u64,
        /// Sequence number of the published state.
        state_seq: u64,
        /// The state's round trip: published -> its command held, microseconds (NaN: never
        /// answered).
        round_trip_us: f64,
    }
}

const _: () = assert!(
    MAX_STATES == 8 && MAX_INPUTS == 4,
    "PlantRecord has 8 + 4 columns"
);

impl PlantRecord {
    /// The row of a published state: true state `x`, applied inputs `u`, the held command's
    /// and the state's sequence numbers; its round trip not known yet (NaN).
    pub fn of(t: f64, x: &[f64], u: &[f64], flags: u32, seqs: (u64, u64)) -> Self {
        let (command_seq, state_seq) = seqs;
        let xs: [f64; MAX_STATES] = std::array::from_fn(|i| x.get(i).copied().unwrap_or(0.0));
        let us: [f64; MAX_INPUTS] = std::array::from_fn(|i| u.get(i).copied().unwrap_or(0.0));
        Self {
            t,
            x0: xs[0],
            x1: xs[1],
            x2: xs[2],
            x3: xs[3],
            x4: xs[4],
            x5: xs[5],
            x6: xs[6],
            x7: xs[7],
            u0: us[0],
            u1: us[1],
            u2: us[2],
            u3: us[3],
            flags,
            command_seq,
            state_seq,
            round_trip_us: f64::NAN,
        }
    }

    /// The true state, all [`MAX_STATES`] columns.
    pub fn state(&self) -> [f64; MAX_STATES] {
        [
            self.x0, self.x1, self.x2, self.x3, self.x4, self.x5, self.x6, self.x7,
        ]
    }

    /// The applied inputs, all [`MAX_INPUTS`] columns.
    pub fn inputs(&self) -> [f64; MAX_INPUTS] {
        [self.u0, self.u1, self.u2, self.u3]
    }
}

fn nan() -> f64 {
    f64::NAN
}

fn is_nan(v: &f64) -> bool {
    v.is_nan()
}

/// What a plant writes when it ends (`plant.json`): the drivetrain's keys as `plant-sim` has
/// always written them (`rest_angle`, `final_angle`, `final_speed` only for the drivetrain),
/// and beside them the model, its final state and inputs, and the true parameters by name.
/// `plant.py` writes the same keys (without `record_dropped` and `noise`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    /// The plant's model (`[plant] model`).
    #[serde(default)]
    pub model: String,
    /// The true rest angle, rad (the drivetrain).
    #[serde(
        default = "nan",
        deserialize_with = "f64_or_nan",
        skip_serializing_if = "is_nan"
    )]
    pub rest_angle: f64,
    /// This run's id, as in its states (the controller records it per cycle).
    pub run_id: u32,
    /// Integration steps taken.
    pub steps: u64,
    /// States published.
    pub states_published: u64,
    /// Commands accepted.
    pub commands_received: u64,
    /// Commands refused (invalid, not newer, or of another model).
    pub commands_rejected: u64,
    /// Plant periods missed (skipped).
    pub overruns: u64,
    /// Entries into the watchdog state.
    pub watchdog_events: u64,
    /// Angle at the end, rad (the drivetrain).
    #[serde(
        default = "nan",
        deserialize_with = "f64_or_nan",
        skip_serializing_if = "is_nan"
    )]
    pub final_angle: f64,
    /// Speed at the end, rad/s (the drivetrain).
    #[serde(
        default = "nan",
        deserialize_with = "f64_or_nan",
        skip_serializing_if = "is_nan"
    )]
    pub final_speed: f64,
    /// The true state at the end, in the model's state order.
    #[serde(default)]
    pub final_state: Vec<f64>,
    /// The inputs applied in the last step, in the model's input order.
    #[serde(default)]
    pub final_input: Vec<f64>,
    /// Plant time at the end, in the model's unit.
    #[serde(deserialize_with = "f64_or_nan")]
    pub plant_time: f64,
    /// Plant time per wall second.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub time_scale: f64,
    /// State published -> answering command held, microseconds.
    pub round_trip_us: Percentiles,
    /// Accepted commands that answered an older state than the newest one published.
    pub late_commands: u64,
    /// Commands refused by their validation or for another model.
    pub rejected_invalid: u64,
    /// Commands refused as not newer than the held one.
    pub rejected_not_newer: u64,
    /// Recording rows dropped for lack of room.
    #[serde(default)]
    pub record_dropped: u64,
    /// Measurement noise per state and input disturbance per input.
    #[serde(default)]
    pub noise: NoiseSpec,
    /// The true plant parameters by name: drawn with `--seed`, set with `--set`, scaled with
    /// `--scale`.
    pub parameters: BTreeMap<String, f64>,
    /// Wall seconds from the plant's first state to the first accepted command: how long the
    /// plant held its safe input without ever hearing a controller (the whole run when none
    /// answered; [`NO_COMMAND_WARNING_NS`] in, plant-sim warns once).
    #[serde(default)]
    pub no_command_s: f64,
    /// CPU time the plant process used (user + system), seconds.
    #[serde(default)]
    pub cpu_s: f64,
    /// Wall time of the run, seconds (`cpu_s / wall_s`: the share of one core).
    #[serde(default)]
    pub wall_s: f64,
    /// SIGINT/SIGTERM/SIGHUP ended the run before its duration (the key only then).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub interrupted: bool,
    /// Why the `--record` file could not be written (the key only then: the run went on, its
    /// rows are lost, and plant-sim exits 1 after writing this report).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording_error: Option<String>,
}

/// plant-sim's flags as given, checked by [`PlantSetup::new`].
#[derive(Clone, Debug)]
pub struct PlantFlags<'a> {
    /// Prefix of the service names.
    pub channel: &'a str,
    /// `--rest-angle`: the true rest angle (the drivetrain).
    pub rest_angle: Option<f64>,
    /// `--seed`: draw the uncertain parameters from their distributions (the drivetrain: its
    /// rest angle, as it always did; any other model: every `[[uncertain]]` parameter).
    pub seed: Option<u64>,
    /// `--set NAME=VALUE` specs: true parameters by name.
    pub set: &'a [String],
    /// Integration rate, Hz (wall clock).
    pub rate_hz: f64,
    /// State publication rate, Hz (divides the rate).
    pub publish_hz: f64,
    /// Plant time per wall second (`None`: the model's default, see [`default_time_scale`]).
    pub time_scale: Option<f64>,
    /// Plant time to run, in the model's unit (`None`: until SIGTERM/SIGINT).
    pub duration: Option<f64>,
    /// Command timeout of the watchdog, ms.
    pub watchdog_ms: f64,
    /// The drivetrain's motor torque limit (`None`: 10 N m); any other model's inputs are
    /// clipped to their `[mpc]` bounds.
    pub torque_limit: Option<f64>,
    /// Measurement noise per state and input disturbance per input.
    pub noise: NoiseSpec,
    /// `--process-noise` (the drivetrain's; 0 when not given): the speed's random walk, rad/s
    /// per sqrt(s), which replaces `noise`'s torque disturbance by the one of the true inertia
    /// `J` and the plant step `h`, `J Q / sqrt(h)` ([`process_noise_torque`]).
    pub process_noise: f64,
    /// `--scale KEY=FACTOR` specs.
    pub scale: &'a [String],
    /// Whether the run is recorded.
    pub record: bool,
    /// `--hold-until-command`: the plant's clock starts with the first accepted command.
    pub hold_until_command: bool,
    /// `--slow-down K`: every wall-clock period (integration, publication, watchdog) K times
    /// longer, the plant's steps in its own time unchanged (1: real time).
    pub slow_down: f64,
    /// `--spin-us`: after publishing a state, poll for its command this long (us) before
    /// sleeping on the command event (0: sleep at once); never past the period's deadline.
    pub spin_us: f64,
}

/// The drivetrain's motor limit when `--torque-limit` is not given, N m.
pub const DEFAULT_TORQUE_LIMIT: f64 = 10.0;

/// plant-sim's `--rate-hz` when not given, Hz.
pub const DEFAULT_RATE_HZ: f64 = 1000.0;

/// plant-sim's `--publish-hz` when not given, Hz.
pub const DEFAULT_PUBLISH_HZ: f64 = 100.0;

/// plant-sim's `--watchdog-ms` when not given, ms.
pub const DEFAULT_WATCHDOG_MS: f64 = 100.0;

/// Settings of [`plant_loop`].
#[derive(Clone, Debug)]
pub struct LoopSettings {
    /// The services.
    pub names: ServiceNames,
    /// Integration period, ns (wall clock).
    pub period_ns: u64,
    /// A state is published every this many steps.
    pub publish_every: u64,
    /// Stop after this many steps (`None`: until SIGTERM/SIGINT).
    pub steps_total: Option<u64>,
    /// Plant time per wall second.
    pub time_scale: f64,
    /// Measurement noise per state and input disturbance per input.
    pub noise: NoiseSpec,
    /// Rows reserved for the recording (0: no recording).
    pub record_capacity: usize,
    /// The plant's model.
    pub model: ModelKind,
    /// The true parameters, in the model's order (for the report).
    pub parameters: Vec<f64>,
    /// The clock starts with the first accepted command (at most [`HOLD_LIMIT_NS`] after the
    /// first state), so that a model whose initial state is not at rest under the safe input
    /// is not left to drift while the controller starts up.
    pub hold_until_command: bool,
    /// After publishing a state, poll for its command this long (ns) before sleeping on the
    /// command event (0: sleep at once); never past the period's deadline.
    pub spin_ns: u64,
}

/// After this long from the first state without an accepted command, plant-sim warns (once)
/// that no controller answers on its channel.
pub const NO_COMMAND_WARNING_NS: u64 = 1_000_000_000;

/// How long `--hold-until-command` waits for a first command before the clock starts anyway.
pub const HOLD_LIMIT_NS: u64 = 10_000_000_000;

/// A checked plant of model `M`: the core at its initial state and the loop's settings.
#[derive(Clone, Debug)]
pub struct PlantSetup<M, const NX: usize = 2, const NU: usize = 1> {
    /// The plant's logic with the true parameters.
    pub core: PlantCore<M, NX, NU>,
    /// The loop's settings.
    pub settings: LoopSettings,
}

/// The true rest angle drawn with `seed` from its `[[uncertain]]` distribution (one draw of a
/// ChaCha8 generator seeded with `seed`: what `--seed` has always drawn). Any other uncertain
/// parameter keeps its configured value.
pub fn draw_rest_angle(cfg: &Config, seed: u64) -> Result<f64> {
    let angles = Prior::from_config(cfg)?
        .draws_of("rest_angle", 1, seed)
        .map_err(|_| {
            bad(
                "--seed draws the rest angle from its [[uncertain]] distribution, but the \
                 config has no uncertain rest_angle",
            )
        })?;
    Ok(angles[0])
}

/// Every `[[uncertain]]` parameter drawn into `p` with `seed`, in the configuration's order
/// from one ChaCha8 stream (any model but the drivetrain, whose `--seed` keeps its draw).
fn draw_uncertain(cfg: &Config, seed: u64, p: &mut [f64]) -> Result<()> {
    let prior = Prior::from_config(cfg)?;
    prior
        .require_any()
        .map_err(|_| bad("--seed draws the [[uncertain]] parameters, but the config has none"))?;
    let drawn = prior.parameter_vectors(p, 1, seed).remove(0);
    p.copy_from_slice(&drawn);
    Ok(())
}

/// `NAME=VALUE` with a finite value, for the flag `flag`.
pub fn parse_assignment<'s>(flag: &str, spec: &'s str) -> Result<(&'s str, f64)> {
    let (name, value) = spec
        .split_once('=')
        .ok_or_else(|| bad(format!("{flag} expects NAME=VALUE, got {spec:?}")))?;
    let v: f64 = value
        .trim()
        .parse()
        .map_err(|_| bad(format!("{flag} {spec:?}: {value:?} is not a number")))?;
    if !v.is_finite() {
        return Err(bad(format!("{flag} {spec:?}: the value must be finite")));
    }
    Ok((name.trim(), v))
}

/// The index of parameter `name` of `model`, or an error for `flag` that lists them.
fn parameter_index(model: ModelKind, flag: &str, name: &str) -> Result<usize> {
    let names = model.parameter_names();
    names.iter().position(|n| *n == name).ok_or_else(|| {
        bad(format!(
            "{flag}: \"{name}\" is not a parameter of model \"{}\" ({})",
            model.name(),
            names.join(", ")
        ))
    })
}

/// Applies `--set NAME=VALUE` to the true parameters, each within its valid range.
fn set_parameters(model: ModelKind, p: &mut [f64], specs: &[String]) -> Result<()> {
    for spec in specs {
        let (name, v) = parse_assignment("--set", spec)?;
        let i = parameter_index(model, "--set", name)?;
        let range = &model.parameters()[i];
        if !range.accepts(v) {
            return Err(bad(format!(
                "--set {name}={v}: {name} must lie in [{}, {}]",
                range.min, range.max
            )));
        }
        p[i] = v;
    }
    Ok(())
}

/// Applies `--scale KEY=FACTOR` to the true parameters (the drivetrain's rest angle has
/// `--rest-angle`); a scaled value must stay in the parameter's range.
pub fn scale_parameters(model: ModelKind, p: &mut [f64], specs: &[String]) -> Result<()> {
    for spec in specs {
        let (key, factor) = spec
            .split_once('=')
            .ok_or_else(|| bad(format!("--scale expects KEY=FACTOR, got {spec:?}")))?;
        let factor: f64 = factor
            .trim()
            .parse()
            .map_err(|_| bad(format!("--scale {spec:?}: FACTOR is not a number")))?;
        if !(factor.is_finite() && factor > 0.0) {
            return Err(bad(format!("--scale {spec:?}: FACTOR must be > 0")));
        }
        let key = key.trim();
        if model == ModelKind::Drivetrain && key == "rest_angle" {
            return Err(bad(format!(
                "--scale {spec:?}: the rest angle has --rest-angle (scale inertia, radius, \
                 stiffness, damping, distance)"
            )));
        }
        let i = parameter_index(model, "--scale", key)?;
        let scaled = p[i] * factor;
        let range = &model.parameters()[i];
        if !range.accepts(scaled) {
            return Err(bad(format!(
                "--scale {spec:?}: {key} = {scaled} leaves its range [{}, {}]",
                range.min, range.max
            )));
        }
        p[i] = scaled;
    }
    Ok(())
}

/// The rates: `(period_ns, publish_every)`.
fn rates(rate_hz: f64, publish_hz: f64) -> Result<(u64, u64)> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
        return Err(bad(format!(
            "--rate-hz must lie in (0, 100000], got {rate_hz}"
        )));
    }
    if !(publish_hz.is_finite() && publish_hz > 0.0 && publish_hz <= rate_hz) {
        return Err(bad(format!(
            "--publish-hz must lie in (0, --rate-hz = {rate_hz}], got {publish_hz}"
        )));
    }
    let ratio = rate_hz / publish_hz;
    let publish_every = ratio.round() as u64;
    if (ratio - publish_every as f64).abs() > 1e-6 {
        return Err(bad(format!(
            "--publish-hz {publish_hz} must divide --rate-hz {rate_hz} (a whole number of \
             steps per state)"
        )));
    }
    Ok(((1e9 / rate_hz).round() as u64, publish_every))
}

/// The wall period and the plant time per wall second, `slow_down` times slower.
fn slowed(period_ns: u64, time_scale: f64, slow_down: f64) -> (u64, f64) {
    (
        (period_ns as f64 * slow_down).round() as u64,
        time_scale / slow_down,
    )
}

/// Checks the flags that are plain positive numbers.
fn check_limits(f: &PlantFlags) -> Result<()> {
    let positive = |flag: &str, v: Option<f64>| match v {
        Some(v) if !(v.is_finite() && v > 0.0) => {
            Err(bad(format!("{flag} must be a positive number, got {v}")))
        }
        _ => Ok(()),
    };
    positive("--duration", f.duration)?;
    positive("--watchdog-ms", Some(f.watchdog_ms))?;
    positive("--torque-limit", f.torque_limit)?;
    positive("--time-scale", f.time_scale)?;
    positive("--slow-down", Some(f.slow_down))?;
    if f.slow_down > MAX_SLOW_DOWN {
        return Err(bad(format!(
            "--slow-down must be at most {MAX_SLOW_DOWN}, got {}",
            f.slow_down
        )));
    }
    if !(f.spin_us.is_finite() && (0.0..=MAX_SPIN_US).contains(&f.spin_us)) {
        return Err(bad(format!(
            "--spin-us must lie in [0, {MAX_SPIN_US}], got {}",
            f.spin_us
        )));
    }
    Ok(())
}

/// The longest `--spin-us`, us.
pub const MAX_SPIN_US: f64 = 2000.0;

/// The largest `--slow-down`: a 1 kHz plant then steps once a second.
pub const MAX_SLOW_DOWN: f64 = 1000.0;

/// Plant time per wall second when `--time-scale` is not given: 1 for the drivetrain (it runs
/// in seconds); any other model passes one `[mpc]` control interval per published state, so
/// that the controller answering each state runs its MPC at the model's own control period
/// (the CSTR: 0.005 h per 10 ms at 100 Hz, i.e. 0.5 h per wall second).
pub fn default_time_scale<const NX: usize, const NU: usize>(cfg: &Config, publish_hz: f64) -> f64 {
    match cfg.model {
        ModelKind::Drivetrain => 1.0,
        _ => ProblemSettings::<NX, NU>::for_model(cfg).grid.spacing() * publish_hz,
    }
}

/// A warning in words for each uncertain parameter whose true value lies outside its prior's
/// support: the controller's expansion then extrapolates (empty when all lie inside).
pub fn outside_prior_warnings(cfg: &Config, p: &[f64]) -> Result<Vec<String>> {
    let names = cfg.model.parameter_names();
    Ok(cfg
        .uncertain_parameters()?
        .into_iter()
        .filter_map(|(i, dist)| {
            let (a, b) = dist.standard_support();
            let (a, b) = (dist.to_physical(a), dist.to_physical(b));
            let (lo, hi) = (a.min(b), a.max(b));
            (p[i] < lo || p[i] > hi).then(|| {
                format!(
                    "the true {} = {} lies outside the controller's prior for it, whose \
                     support is [{lo}, {hi}]: the robust MPC plans for parameters it does not \
                     cover here and may not hold its constraints",
                    names[i], p[i]
                )
            })
        })
        .collect())
}

/// The true parameters of any model: the configured ones, with the drivetrain's rest angle set
/// by `--rest-angle` or drawn with `--seed` (another model: every uncertain parameter drawn);
/// then `--set`, then `--scale`.
fn true_parameters(cfg: &Config, f: &PlantFlags) -> Result<Vec<f64>> {
    let model = cfg.model;
    let mut p = cfg.parameter_vector();
    if let Some(a) = f.rest_angle {
        if model != ModelKind::Drivetrain {
            return Err(bad(format!(
                "--rest-angle is the drivetrain's; model \"{}\" takes --set NAME=VALUE",
                model.name()
            )));
        }
        if !a.is_finite() {
            return Err(bad(format!("--rest-angle must be finite, got {a}")));
        }
        p[REST_ANGLE] = a;
    } else if let Some(seed) = f.seed {
        match model {
            ModelKind::Drivetrain => p[REST_ANGLE] = draw_rest_angle(cfg, seed)?,
            _ => draw_uncertain(cfg, seed, &mut p)?,
        }
    }
    set_parameters(model, &mut p, f.set)?;
    scale_parameters(model, &mut p, f.scale)?;
    Ok(p)
}

/// The drivetrain's noise flags on top of the generic ones: `--angle-noise`, `--speed-noise`
/// are the measurement noise of states 0 and 1, `--torque-noise` the disturbance of input 0.
pub fn drivetrain_noise(angle: f64, speed: f64, torque: f64, seed: u64) -> NoiseSpec {
    NoiseSpec {
        measurement: vec![angle, speed],
        input: vec![torque],
        seed,
    }
}

/// plant-sim's noise flags as given, turned into a [`NoiseSpec`] by [`noise_spec`].
#[derive(Clone, Copy, Debug, Default)]
pub struct NoiseFlags<'a> {
    /// `--angle-noise` (the drivetrain's; 0 when not given).
    pub angle_noise: f64,
    /// `--speed-noise` (the drivetrain's).
    pub speed_noise: f64,
    /// `--torque-noise` (the drivetrain's; `None` when not given).
    pub torque_noise: Option<f64>,
    /// `--process-noise` (the drivetrain's): the same torque disturbance as the speed's random
    /// walk, which [`PlantSetup::new`] converts ([`PlantFlags::process_noise`]).
    pub process_noise: Option<f64>,
    /// `--noise-seed`.
    pub noise_seed: u64,
    /// `--noise STATE=STD`, repeated.
    pub noise: &'a [String],
    /// `--input-noise INPUT=STD`, repeated.
    pub input_noise: &'a [String],
}

/// The noise flags by name for model `M`: `--noise STATE=STD`, `--input-noise INPUT=STD`, and
/// for the drivetrain its three named flags (which a `--noise` of the same state overrides) and
/// `--process-noise`, checked here (not with `--torque-noise` nor `--input-noise`: the same
/// disturbance) and converted by [`PlantSetup::new`].
/// A bad flag is a [`BadInput`](super::BadInput) naming it. plant-sim and the launchers (which check the flags
/// they pass on before starting anything) both call this.
pub fn noise_spec<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    f: &NoiseFlags,
) -> Result<NoiseSpec> {
    if f.process_noise.is_some() && f.torque_noise.is_some() {
        return Err(bad(BOTH_PROCESS_NOISES));
    }
    let torque_noise = f.torque_noise.unwrap_or(0.0);
    let process_noise = f.process_noise.unwrap_or(0.0);
    let mut spec = drivetrain_noise(f.angle_noise, f.speed_noise, torque_noise, f.noise_seed);
    let named = [f.angle_noise, f.speed_noise, torque_noise, process_noise];
    let flags = [
        "--angle-noise",
        "--speed-noise",
        "--torque-noise",
        "--process-noise",
    ];
    for (flag, v) in flags.iter().zip(named) {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(format!(
                "{flag} must be a finite standard deviation >= 0, got {v}"
            )));
        }
    }
    if M::NAME != "drivetrain" {
        if process_noise != 0.0 {
            return Err(bad(format!(
                "--process-noise is the drivetrain's (the random walk of its speed); model \
                 \"{}\" takes --input-noise INPUT=STD",
                M::NAME
            )));
        }
        if named.iter().any(|v| *v != 0.0) {
            return Err(bad(format!(
                "--angle-noise, --speed-noise and --torque-noise are the drivetrain's; model \
                 \"{}\" takes --noise STATE=STD and --input-noise INPUT=STD",
                M::NAME
            )));
        }
        spec.measurement = vec![0.0; NX];
        spec.input = vec![0.0; NU];
    }
    let lists = [
        (
            "--noise",
            f.noise,
            &mut spec.measurement,
            M::STATES.map(|q| q.name).to_vec(),
        ),
        (
            "--input-noise",
            f.input_noise,
            &mut spec.input,
            M::INPUTS.map(|q| q.name).to_vec(),
        ),
    ];
    if f.process_noise.is_some() && !f.input_noise.is_empty() {
        return Err(bad(
            "--process-noise and --input-noise both set the torque disturbance: give one of them",
        ));
    }
    for (flag, specs, values, names) in lists {
        values.resize(names.len(), 0.0);
        for s in specs {
            let (name, std) = parse_assignment(flag, s)?;
            let i = names.iter().position(|n| *n == name).ok_or_else(|| {
                bad(format!(
                    "{flag} {s:?}: \"{name}\" is not one of model \"{}\"'s ({})",
                    M::NAME,
                    names.join(", ")
                ))
            })?;
            values[i] = std;
        }
    }
    Ok(spec)
}

impl<M, const NX: usize, const NU: usize> PlantSetup<M, NX, NU>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    /// Checks plant-sim's flags against the configuration (of model `M`) and builds the
    /// plant: a bad flag is a [`BadInput`](super::BadInput) naming it.
    pub fn new(cfg: &Config, f: &PlantFlags) -> Result<Self> {
        if cfg.model.name() != M::NAME {
            return Err(bad(format!(
                "the configuration is for model \"{}\", this plant runs \"{}\"",
                cfg.model.name(),
                M::NAME
            )));
        }
        let names = ServiceNames::new(f.channel).map_err(|e| bad(e.to_string()))?;
        let (period_ns, publish_every) = rates(f.rate_hz, f.publish_hz)?;
        check_limits(f)?;
        let state_names = M::STATES.map(|q| q.name);
        let input_names = M::INPUTS.map(|q| q.name);
        f.noise
            .check(&state_names, &input_names)
            .map_err(|e| bad(format!("--noise: {e}")))?;
        let parameters = true_parameters(cfg, f)?;
        let time_scale = f
            .time_scale
            .unwrap_or_else(|| default_time_scale::<NX, NU>(cfg, f.publish_hz));
        let step = time_scale / f.rate_hz;
        let mut noise = f.noise.clone();
        if f.process_noise != 0.0 {
            if cfg.model != ModelKind::Drivetrain
                || !(f.process_noise.is_finite() && f.process_noise > 0.0)
            {
                return Err(bad(format!(
                    "--process-noise is a finite standard deviation >= 0 of the drivetrain's \
                     speed, got {} for model \"{}\"",
                    f.process_noise,
                    M::NAME
                )));
            }
            noise.input.resize(NU, 0.0);
            noise.input[0] = process_noise_torque(parameters[INERTIA], f.process_noise, step);
        }
        // Slowed down, the same steps take K times longer on the wall clock.
        let (period_ns, time_scale) = slowed(period_ns, time_scale, f.slow_down);
        let steps_total = f.duration.map(|d| (d / step).round().max(1.0) as u64);
        let record_capacity = match (f.record, steps_total) {
            (false, _) => 0,
            (true, Some(n)) => (n / publish_every) as usize + 16,
            (true, None) => (3600.0 * f.publish_hz) as usize,
        };
        let limits = match cfg.model {
            ModelKind::Drivetrain => {
                let l = f.torque_limit.unwrap_or(DEFAULT_TORQUE_LIMIT);
                std::array::from_fn(|_| (-l, l))
            }
            _ => ProblemSettings::<NX, NU>::for_model(cfg).bounds,
        };
        let model = M::from_parameters(&parameters);
        let x0 = initial_state::<NX>(cfg).state(&model, &parameters);
        let core = PlantCore::new(
            model,
            parameters.clone(),
            x0,
            PlantSettings {
                step,
                command_timeout_ns: (f.watchdog_ms * f.slow_down * 1e6) as u64,
                limits,
                safe_input: PlantSettings::midpoint(&limits),
            },
        );
        Ok(Self {
            core,
            settings: LoopSettings {
                names,
                period_ns,
                publish_every,
                steps_total,
                time_scale,
                noise,
                record_capacity,
                model: cfg.model,
                parameters,
                hold_until_command: f.hold_until_command,
                spin_ns: (f.spin_us * 1e3) as u64,
            },
        })
    }
}

/// What [`plant_loop`] leaves: the report and the recording.
#[derive(Clone, Debug)]
pub struct PlantOutcome {
    /// `plant.json`.
    pub report: PlantReport,
    /// Every published state (empty without a recording).
    pub recording: Recorder<PlantRecord>,
}

/// The plant's ports.
struct PlantPorts {
    states: LatestPublisher<Measurement>,
    commands: LatestSubscriber<InputPlan>,
    waiter: EventWaiter,
    telemetry: LatestPublisher<PlantTelemetry>,
    // Declared last: dropped after its ports.
    _node: iceoryx2::prelude::Node<super::ports::Ipc>,
}

impl PlantPorts {
    fn create(names: &ServiceNames) -> Result<Self, PortError> {
        let node = create_node("plant-sim")?;
        // The state publisher first: a second plant on a live channel is refused before it
        // creates any port that the running pair would see.
        let states = LatestPublisher::create_sole(&node, &names.state, "plant-sim")?;
        Ok(Self {
            states,
            commands: LatestSubscriber::create(&node, &names.command)?,
            waiter: EventWaiter::create(&node, names.command.event_name())?,
            telemetry: LatestPublisher::create(&node, &names.plant_telemetry)?,
            _node: node,
        })
    }
}

/// The round trip: a ring of the publication times of the last states, and their answers.
struct RoundTrip {
    /// Per recent state: its seq, when it was published and its recorded row.
    ring: [(u64, u64, Option<usize>); RING],
    hist: LatencyHistogram,
    /// The newest state published and the newest one answered.
    newest: u64,
    newest_answered: u64,
}

impl RoundTrip {
    fn new() -> Self {
        Self {
            ring: [(0, 0, None); RING],
            hist: LatencyHistogram::new(),
            newest: 0,
            newest_answered: 0,
        }
    }

    fn published(&mut self, seq: u64, ts: u64, row: Option<usize>) {
        self.ring[(seq as usize) % RING] = (seq, ts, row);
        self.newest = seq;
    }

    /// Records the round trip of state `state_seq` answered at `now`; returns it (ns) with the
    /// state's recorded row, if the state is still in the ring.
    fn answered(&mut self, state_seq: u64, now: u64) -> Option<(u64, Option<usize>)> {
        self.newest_answered = self.newest_answered.max(state_seq);
        let (s, ts, row) = self.ring[(state_seq as usize) % RING];
        if s != state_seq || s == 0 {
            return None;
        }
        let ns = now.saturating_sub(ts);
        self.hist.record_ns(ns);
        Some((ns, row))
    }

    /// Whether the newest state published has its command.
    fn last_answered(&self) -> bool {
        self.newest_answered >= self.newest
    }
}

/// The running plant.
struct PlantLoop<'a, M, const NX: usize, const NU: usize> {
    core: PlantCore<M, NX, NU>,
    settings: &'a LoopSettings,
    ports: PlantPorts,
    run_id: u32,
    recorder: Recorder<PlantRecord>,
    round_trip: RoundTrip,
    noise: NoiseSource<NX, NU>,
    logged: u32,
    /// A command of another model before any was accepted: the run ends, naming both.
    refused_model: Option<PlantRejection>,
    /// When the first state was published (0: not yet).
    first_state_ns: u64,
    /// When the first command was accepted (0: none yet).
    first_command_ns: u64,
    /// The warning that no controller answers has been given.
    warned_silence: bool,
    /// Until when the loop polls for the last state's command (the spin window).
    spin_until_ns: u64,
}

impl<M: Describe<NX, NU>, const NX: usize, const NU: usize> PlantLoop<'_, M, NX, NU> {
    /// Publishes the current state (with `extra` flags) and records it.
    fn publish(&mut self, extra: StatusFlags) {
        let noise = self.noise.measurement();
        let ts = monotonic_ns();
        let s = self.core.measure(ts, noise, extra, self.run_id);
        self.ports.states.send(&s);
        self.spin_until_ns = monotonic_ns() + self.settings.spin_ns;
        let row = self.recorder.push(PlantRecord::of(
            s.plant_time,
            &self.core.state(),
            &self.core.input(),
            s.flags,
            (s.command_seq, s.seq),
        ));
        self.round_trip.published(s.seq, ts, row);
    }

    /// Holds the newest command, if one arrived.
    fn take_command(&mut self) {
        let Some(cmd) = self.ports.commands.take_latest() else {
            return;
        };
        let now = monotonic_ns();
        match self.core.accept(&cmd, now) {
            Ok(()) => {
                let answer = self.round_trip.answered(cmd.answers_state_seq, now);
                if let Some((ns, Some(row))) = answer {
                    if let Some(r) = self.recorder.row_mut(row) {
                        r.round_trip_us = ns as f64 / 1000.0;
                    }
                }
                if self.first_command_ns == 0 {
                    self.first_command_ns = now;
                }
            }
            Err(r @ PlantRejection::WrongModel { .. })
                if self.core.counters().commands_received == 0 =>
            {
                self.refused_model = Some(r);
            }
            Err(r) => {
                if self.logged < 20 {
                    self.logged += 1;
                    tracing::warn!(seq = cmd.seq, "command rejected: {r}");
                }
            }
        }
    }

    /// Waits for the period's deadline, holding every command as soon as it arrives. Returns
    /// `false` on SIGTERM/SIGINT or a controller of another model. Within the spin window
    /// after a publication, until its command came, it polls instead of sleeping.
    fn wait_for(&mut self, deadline: u64) -> bool {
        loop {
            self.take_command();
            if shutdown_requested() || self.refused_model.is_some() {
                return false;
            }
            let now = monotonic_ns();
            if now >= deadline {
                return true;
            }
            if now < self.spin_until_ns && !self.round_trip.last_answered() {
                std::hint::spin_loop();
                continue;
            }
            match self.ports.waiter.wait_ns(deadline - now) {
                // On a failing ppoll, plain pacing rather than a spin.
                Wake::Timeout | Wake::Error => {
                    sleep_until_ns(deadline);
                }
                Wake::Notified | Wake::Interrupted => {}
            }
        }
    }

    fn send_telemetry(&mut self, pacer: &Pacer) {
        let k = *self.core.counters();
        let mut x = [0.0; MAX_STATES];
        x[..NX].copy_from_slice(&self.core.state());
        let mut u = [0.0; MAX_INPUTS];
        u[..NU].copy_from_slice(&self.core.input());
        self.ports.telemetry.send(&PlantTelemetry {
            plant_time: self.core.time(),
            steps: self.core.steps(),
            states_published: k.states_published,
            commands_received: k.commands_received,
            commands_rejected: k.commands_rejected(),
            overruns: pacer.overruns(),
            watchdog_events: k.watchdog_events,
            round_trip_p50_us: self.round_trip.hist.quantile_us(0.5),
            round_trip_p99_us: self.round_trip.hist.quantile_us(0.99),
            flags: self.core.flags().0,
            reserved: 0,
            model: self.core.model_tag(),
            x,
            u,
        });
    }

    /// Once, [`NO_COMMAND_WARNING_NS`] after the first state without an accepted command: a
    /// warning in words that no controller answers (a typo in the channel, a controller that
    /// did not start). Called between periods, after the step: the one message of a run
    /// formats (and allocates) once, never again.
    fn warn_if_silent(&mut self, now: u64) {
        if self.warned_silence
            || self.first_command_ns != 0
            || now < self.first_state_ns + NO_COMMAND_WARNING_NS
        {
            return;
        }
        self.warned_silence = true;
        tracing::warn!(
            "no controller has answered on channel {:?} within {} s: the plant holds the safe \
             input",
            self.settings.names.channel,
            NO_COMMAND_WARNING_NS / 1_000_000_000
        );
    }

    /// Wall seconds the plant went without any accepted command, until `end_ns`.
    fn no_command_s(&self, end_ns: u64) -> f64 {
        let until = if self.first_command_ns != 0 {
            self.first_command_ns
        } else {
            end_ns
        };
        until.saturating_sub(self.first_state_ns) as f64 * 1e-9
    }

    /// With `hold_until_command`, waits (period by period, taking commands) until the first
    /// command is accepted, [`HOLD_LIMIT_NS`] passes or a signal comes; returns `false` on a
    /// signal or a controller of another model.
    fn hold(&mut self) -> bool {
        if !self.settings.hold_until_command {
            return true;
        }
        let until = monotonic_ns() + HOLD_LIMIT_NS;
        let mut deadline = monotonic_ns();
        while self.core.counters().commands_received == 0 && deadline < until {
            deadline += self.settings.period_ns;
            if !self.wait_for(deadline) {
                return false;
            }
            self.warn_if_silent(monotonic_ns());
        }
        true
    }

    /// The periods until the duration ends or SIGTERM/SIGINT; returns whether a signal ended
    /// them.
    fn run(&mut self) -> (Pacer, bool) {
        // The state at t = 0, so that a waiting controller can answer at once.
        self.publish(StatusFlags::NONE);
        self.first_state_ns = monotonic_ns();
        if !self.hold() {
            return (Pacer::new(self.settings.period_ns, monotonic_ns()), true);
        }
        let start_ns = monotonic_ns();
        let mut pacer = Pacer::new(self.settings.period_ns, start_ns);
        let mut next_telemetry = start_ns + TELEMETRY_PERIOD_NS;
        let mut overrun_pending = false;
        loop {
            if !self.wait_for(pacer.deadline_ns()) {
                return (pacer, true);
            }
            let disturbance = self.noise.input();
            self.core.set_disturbance(disturbance);
            self.core.step(monotonic_ns());
            if self
                .core
                .steps()
                .is_multiple_of(self.settings.publish_every)
            {
                let extra = if overrun_pending {
                    StatusFlags::OVERRUN
                } else {
                    StatusFlags::NONE
                };
                self.publish(extra);
                overrun_pending = false;
            }
            if self
                .settings
                .steps_total
                .is_some_and(|n| self.core.steps() >= n)
            {
                return (pacer, false);
            }
            let done = monotonic_ns();
            if pacer.advance(done) > 0 {
                overrun_pending = true;
            }
            if done >= next_telemetry {
                next_telemetry = done + TELEMETRY_PERIOD_NS;
                self.send_telemetry(&pacer);
            }
            self.warn_if_silent(done);
        }
    }

    fn report(&self, pacer: &Pacer, interrupted: bool, end_ns: u64) -> PlantReport {
        let x = self.core.state();
        let k = *self.core.counters();
        let drivetrain = self.settings.model == ModelKind::Drivetrain;
        let (rest_angle, final_angle, final_speed) = match (drivetrain, x.as_slice()) {
            (true, &[angle, speed]) => (self.settings.parameters[REST_ANGLE], angle, speed),
            _ => (f64::NAN, f64::NAN, f64::NAN),
        };
        let names = self.settings.model.parameter_names();
        PlantReport {
            model: self.settings.model.name().to_string(),
            rest_angle,
            run_id: self.run_id,
            steps: self.core.steps(),
            states_published: k.states_published,
            commands_received: k.commands_received,
            commands_rejected: k.commands_rejected(),
            overruns: pacer.overruns(),
            watchdog_events: k.watchdog_events,
            final_angle,
            final_speed,
            final_state: x.to_vec(),
            final_input: self.core.input().to_vec(),
            plant_time: self.core.time(),
            time_scale: self.settings.time_scale,
            round_trip_us: self.round_trip.hist.percentiles(),
            late_commands: k.late_commands,
            rejected_invalid: k.rejected_invalid,
            rejected_not_newer: k.rejected_not_newer,
            record_dropped: if self.settings.record_capacity > 0 {
                self.recorder.dropped()
            } else {
                0
            },
            noise: self.settings.noise.clone(),
            parameters: names
                .iter()
                .zip(&self.settings.parameters)
                .map(|(n, v)| (n.to_string(), *v))
                .collect(),
            no_command_s: self.no_command_s(end_ns),
            cpu_s: super::clock::cpu_seconds(),
            wall_s: end_ns.saturating_sub(self.first_state_ns) as f64 * 1e-9,
            interrupted,
            recording_error: None,
        }
    }
}

/// Runs the plant until its duration ends or SIGTERM/SIGINT. Everything is allocated before
/// the loop; the loop allocates nothing of its own (iceoryx2 loans one small `Rc` per
/// published sample). A controller of another model (its first command) ends the run with a
/// [`PortError`] that is the user's to fix (exit code 2), naming both models.
pub fn plant_loop<M: Describe<NX, NU>, const NX: usize, const NU: usize>(
    core: PlantCore<M, NX, NU>,
    settings: &LoopSettings,
) -> Result<PlantOutcome, PortError> {
    let ports = PlantPorts::create(&settings.names)?;
    let mut plant = PlantLoop {
        core,
        settings,
        ports,
        run_id: new_run_id(),
        recorder: Recorder::new(settings.record_capacity),
        round_trip: RoundTrip::new(),
        noise: NoiseSource::new(&settings.noise),
        logged: 0,
        refused_model: None,
        first_state_ns: 0,
        first_command_ns: 0,
        warned_silence: false,
        spin_until_ns: 0,
    };
    tracing::info!(
        channel = %settings.names.channel,
        model = settings.model.name(),
        period_ns = settings.period_ns,
        publish_every = settings.publish_every,
        time_scale = settings.time_scale,
        "plant-sim running"
    );
    let (pacer, interrupted) = plant.run();
    let end_ns = monotonic_ns();
    if let Some(r) = plant.refused_model {
        return Err(PortError {
            message: format!(
                "channel {:?}: {r}; start the controller with this plant's configuration",
                settings.names.channel
            ),
            bad_input: true,
        });
    }
    let report = plant.report(&pacer, interrupted, end_ns);
    tracing::info!(
        steps = report.steps,
        states = report.states_published,
        commands = report.commands_received,
        overruns = report.overruns,
        "plant-sim done"
    );
    // The ports are released before the (slow) file output of the caller.
    let PlantLoop { recorder, .. } = plant;
    Ok(PlantOutcome {
        report,
        recording: recorder,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Cstr, Drivetrain, DAMPING};
    use crate::runtime::BadInput;

    fn flags(seed: Option<u64>) -> PlantFlags<'static> {
        PlantFlags {
            channel: "unit/plant-loop",
            rest_angle: None,
            seed,
            set: &[],
            rate_hz: 1000.0,
            publish_hz: 100.0,
            time_scale: None,
            duration: Some(1.0),
            watchdog_ms: 100.0,
            torque_limit: None,
            process_noise: 0.0,
            noise: NoiseSpec::default(),
            scale: &[],
            record: true,
            hold_until_command: false,
            slow_down: 1.0,
            spin_us: 0.0,
        }
    }

    fn drivetrain(cfg: &Config, f: &PlantFlags) -> Result<PlantSetup<Drivetrain>> {
        PlantSetup::new(cfg, f)
    }

    /// `--seed` draws what it always drew: the rest angle, one draw from its distribution.
    #[test]
    fn the_seeded_rest_angle_is_the_draw_it_always_was() {
        use rand::SeedableRng;
        let cfg = Config::paper();
        let (index, dist) = cfg.uncertain_parameters().unwrap()[0];
        assert_eq!(index, REST_ANGLE);
        for seed in [0, 3, 11] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let before = dist.to_physical(dist.sample_standard(&mut rng));
            let angle = draw_rest_angle(&cfg, seed).unwrap();
            assert_eq!(angle.to_bits(), before.to_bits(), "seed {seed}");
            let setup = drivetrain(&cfg, &flags(Some(seed))).unwrap();
            let p = &setup.settings.parameters;
            assert_eq!(p[REST_ANGLE].to_bits(), before.to_bits());
            let mut nominal = p.clone();
            nominal[REST_ANGLE] = cfg.plant.rest_angle;
            assert_eq!(nominal, cfg.plant.to_vec());
            assert_eq!(&setup.core.params()[..p.len()], p.as_slice());
            assert_eq!(setup.core.state(), [p[REST_ANGLE], 0.0]);
        }
        // Without an uncertain rest angle there is nothing to draw: bad input naming it.
        let mut none = Config::paper();
        none.uncertain.clear();
        let e = drivetrain(&none, &flags(Some(1))).unwrap_err();
        assert!(
            e.is::<BadInput>() && e.to_string().contains("rest_angle"),
            "{e}"
        );
    }

    /// `--process-noise Q` is the torque disturbance `J Q / sqrt(h)` of the true inertia and
    /// the plant step; with `--torque-noise` (or `--input-noise`) it is refused, naming both,
    /// and another model refuses it.
    #[test]
    fn process_noise_is_the_torque_noise_of_the_true_inertia_and_step() {
        let of = |torque, process, input: &'static [String]| NoiseFlags {
            torque_noise: torque,
            process_noise: process,
            input_noise: input,
            ..NoiseFlags::default()
        };
        let refused = |f: &NoiseFlags, other: &str| {
            let e = noise_spec::<Drivetrain, 2, 1>(f).unwrap_err();
            let m = e.to_string();
            assert!(e.is::<BadInput>(), "{m}");
            assert!(m.contains("--process-noise") && m.contains(other), "{m}");
        };
        refused(&of(Some(0.1), Some(0.05), &[]), "--torque-noise");
        refused(&of(Some(0.0), Some(0.0), &[]), "--torque-noise");
        let input = Box::leak(Box::new(["torque=0.1".to_string()]));
        refused(&of(None, Some(0.05), input), "--input-noise");
        refused(&of(None, Some(-1.0), &[]), "--process-noise");
        assert!(noise_spec::<Cstr, 4, 2>(&of(None, Some(0.05), &[]))
            .unwrap_err()
            .to_string()
            .contains("--process-noise"));
        let noise = noise_spec::<Drivetrain, 2, 1>(&of(None, Some(0.05), &[])).unwrap();
        assert_eq!(
            noise.input,
            [0.0],
            "converted by the setup, with the true inertia"
        );
        let scale = ["inertia=2".to_string()];
        let f = PlantFlags {
            noise,
            process_noise: 0.05,
            scale: &scale,
            ..flags(None)
        };
        let setup = drivetrain(&Config::paper(), &f).unwrap();
        let sd = process_noise_torque(2.0, 0.05, 1.0 / 1000.0);
        assert_eq!(setup.settings.noise.input, [sd]);
        assert_eq!(sd, 2.0 * 0.05 / 0.001f64.sqrt());
        // --torque-noise alone is taken as it is.
        let noise = noise_spec::<Drivetrain, 2, 1>(&of(Some(0.5), None, &[])).unwrap();
        let setup = drivetrain(
            &Config::paper(),
            &PlantFlags {
                noise,
                ..flags(None)
            },
        )
        .unwrap();
        assert_eq!(setup.settings.noise.input, [0.5]);
    }

    #[test]
    fn flags_are_checked() {
        let cfg = Config::paper();
        let setup = drivetrain(&cfg, &flags(None)).unwrap();
        let s = &setup.settings;
        assert_eq!(
            (s.period_ns, s.publish_every, s.steps_total),
            (1_000_000, 10, Some(1000))
        );
        assert_eq!(s.record_capacity, 116);
        let bad = |f: PlantFlags, needle: &str| {
            let e = drivetrain(&cfg, &f).unwrap_err();
            assert!(e.to_string().contains(needle), "{e}");
        };
        bad(
            PlantFlags {
                publish_hz: 300.0,
                ..flags(None)
            },
            "must divide",
        );
        bad(
            PlantFlags {
                scale: &["rest_angle=2".to_string()],
                ..flags(None)
            },
            "--rest-angle",
        );
        bad(
            PlantFlags {
                set: &["damping=-0.5".to_string()],
                ..flags(None)
            },
            "must lie in",
        );
        bad(
            PlantFlags {
                set: &["alpha=1".to_string()],
                ..flags(None)
            },
            "not a parameter of model \"drivetrain\"",
        );
        bad(
            PlantFlags {
                set: &["damping=nan".to_string()],
                ..flags(None)
            },
            "finite",
        );
        bad(
            PlantFlags {
                noise: NoiseSpec {
                    measurement: vec![0.0, -1.0],
                    ..NoiseSpec::default()
                },
                ..flags(None)
            },
            "speed",
        );
        let mut scaled = flags(None);
        let spec = ["damping=1.2".to_string()];
        scaled.scale = &spec;
        let s = drivetrain(&cfg, &scaled).unwrap();
        assert!((s.settings.parameters[DAMPING] - 0.6).abs() < 1e-12);
        // A config of one model cannot build a plant of another.
        let cstr = Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/cstr.toml"
        ))))
        .unwrap();
        let e = drivetrain(&cstr, &flags(None)).unwrap_err();
        assert!(e.to_string().contains("\"cstr\""), "{e}");
    }

    fn cstr_config() -> Config {
        Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/cstr.toml"
        ))))
        .unwrap()
    }

    /// The CSTR as plant-sim builds it: do-mpc's x0, its true parameters set by name, one MPC
    /// interval (0.005 h) per published state, inputs clipped to the `[mpc]` bounds and the
    /// watchdog's safe input their middle.
    #[test]
    fn a_slowed_plant_takes_the_same_steps_k_times_longer() {
        let cfg = cstr_config();
        let real = PlantSetup::<Cstr, 4, 2>::new(&cfg, &flags(None)).unwrap();
        let slow = PlantSetup::<Cstr, 4, 2>::new(
            &cfg,
            &PlantFlags {
                slow_down: 10.0,
                ..flags(None)
            },
        )
        .unwrap();
        let (r, s) = (&real.settings, &slow.settings);
        assert_eq!(s.period_ns, 10 * r.period_ns);
        assert!((s.time_scale - r.time_scale / 10.0).abs() < 1e-15);
        // Same steps of plant time: the same count, every state published at the same time.
        assert_eq!(
            (s.steps_total, s.publish_every),
            (r.steps_total, r.publish_every)
        );
        assert_eq!(
            slow.core.settings().command_timeout_ns,
            10 * real.core.settings().command_timeout_ns
        );
        for k in [0.0, -1.0, f64::NAN, f64::INFINITY, 1001.0] {
            let e = PlantSetup::<Cstr, 4, 2>::new(
                &cfg,
                &PlantFlags {
                    slow_down: k,
                    ..flags(None)
                },
            )
            .unwrap_err();
            assert!(e.to_string().contains("--slow-down"), "{k}: {e}");
        }
    }

    #[test]
    fn a_cstr_plant_runs_in_hours_with_its_own_parameters() {
        let cfg = cstr_config();
        let set = ["alpha=0.95".to_string(), "beta=0.9".to_string()];
        let f = PlantFlags {
            set: &set,
            duration: Some(0.25),
            ..flags(None)
        };
        let setup = PlantSetup::<Cstr, 4, 2>::new(&cfg, &f).unwrap();
        let s = &setup.settings;
        assert!((s.time_scale - 0.5).abs() < 1e-12, "{}", s.time_scale);
        assert_eq!(s.steps_total, Some(500));
        assert_eq!((s.parameters[0], s.parameters[1]), (0.95, 0.9));
        assert_eq!(setup.core.state(), [0.8, 0.5, 134.14, 130.0]);
        assert_eq!(setup.core.input(), [52.5, -4250.0]);
        assert!(outside_prior_warnings(&cfg, &s.parameters)
            .unwrap()
            .is_empty());
        // Outside the prior U(0.95, 1.05): a warning that names the parameter and the support.
        let mut p = s.parameters.clone();
        p[0] = 1.2;
        let w = outside_prior_warnings(&cfg, &p).unwrap();
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("alpha = 1.2") && w[0].contains("[0.95, 1.05]"),
            "{w:?}"
        );
        let e = PlantSetup::<Cstr, 4, 2>::new(
            &cfg,
            &PlantFlags {
                rest_angle: Some(1.0),
                ..flags(None)
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("--set"), "{e}");
        // --seed draws both uncertain parameters inside their supports.
        let drawn = PlantSetup::<Cstr, 4, 2>::new(&cfg, &flags(Some(5))).unwrap();
        let p = &drawn.settings.parameters;
        assert!(
            (0.95..=1.05).contains(&p[0]) && (0.9..=1.1).contains(&p[1]),
            "{p:?}"
        );
        assert_ne!((p[0], p[1]), (1.0, 1.0));
    }
}
