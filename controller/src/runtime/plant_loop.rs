//! The plant process's loop (`plant-sim`): the drivetrain of [`PlantCore`] at a fixed rate over
//! iceoryx2, as [`super::serve`] is the controller's.
//!
//! Each period (absolute deadlines; a missed period is skipped and counted, never caught up) it
//! takes one RK4 step under the held plan, and every `publish_every` steps it publishes a
//! [`PlantState`]. Between periods it sleeps on the command event (`ppoll` with the time left to
//! the deadline), so that a command is held as soon as it arrives and the round trip can be
//! measured. It never blocks on the controller: without a plan, with an exhausted plan or after
//! the command timeout it applies the safe torque 0 and raises the watchdog flag.
//!
//! [`PlantSetup::new`] turns plant-sim's flags and the configuration into the core and the
//! loop's settings (every check, the true parameters, the `--seed` draw); [`plant_loop`] runs it
//! and returns the [`PlantReport`] (`plant.json`) and the recording ([`PlantRecord`] rows).

use super::clock::{monotonic_ns, sleep_until_ns, Pacer};
use super::plant::{PlantCore, PlantSettings};
use super::ports::{create_node, EventWaiter, LatestPublisher, LatestSubscriber, PortError, Wake};
use super::record::Recorder;
use super::report::f64_or_nan;
use super::serve::TELEMETRY_PERIOD_NS;
use super::signal::shutdown_requested;
use super::stats::{LatencyHistogram, Percentiles};
use super::{new_run_id, BadInput};
use crate::config::Config;
use crate::model::REST_ANGLE;
use crate::model::{Drivetrain, DrivetrainParams};
use anyhow::Result;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use shm_types::{Command, PlantState, PlantTelemetry, ServiceNames, StatusFlags};

/// States remembered for the round-trip measurement.
const RING: usize = 256;

crate::record! {
    /// One row of the plant's recording (`plant-sim --record`): every published state, with
    /// the true state (without measurement noise).
    pub struct PlantRecord {
        /// Plant time, s.
        t: f64,
        /// True angle, rad.
        angle: f64,
        /// True speed, rad/s.
        speed: f64,
        /// Torque applied in the last step, N m.
        torque: f64,
        /// Status flags of the published state ([`StatusFlags`] bits).
        flags: u32,
        /// Sequence number of the held command (0: none).
        command_seq: u64,
    }
}

/// Measurement and process noise of the plant (all off at 0), echoed in `plant.json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantNoise {
    /// Standard deviation of the noise on the published angle, rad.
    pub angle: f64,
    /// On the published speed, rad/s.
    pub speed: f64,
    /// Of the torque disturbance drawn every step, N m.
    pub torque: f64,
    /// Seed of the noise.
    pub seed: u64,
}

/// What a plant writes when it ends (`plant.json`): the keys `plant-sim` has always written,
/// in that order. `plant.py` writes the same keys (without `record_dropped` and `noise`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    /// The true rest angle, rad.
    #[serde(deserialize_with = "f64_or_nan")]
    pub rest_angle: f64,
    /// This run's id, as in its states (the controller records it per cycle).
    pub run_id: u32,
    /// Integration steps taken.
    pub steps: u64,
    /// States published.
    pub states_published: u64,
    /// Commands accepted.
    pub commands_received: u64,
    /// Commands refused (invalid or not newer).
    pub commands_rejected: u64,
    /// Plant periods missed (skipped).
    pub overruns: u64,
    /// Entries into the watchdog state.
    pub watchdog_events: u64,
    /// Angle at the end, rad.
    #[serde(deserialize_with = "f64_or_nan")]
    pub final_angle: f64,
    /// Speed at the end, rad/s.
    #[serde(deserialize_with = "f64_or_nan")]
    pub final_speed: f64,
    /// Plant time at the end, s.
    #[serde(deserialize_with = "f64_or_nan")]
    pub plant_time: f64,
    /// State published -> answering command held, microseconds.
    pub round_trip_us: Percentiles,
    /// Accepted commands that answered an older state than the newest one published.
    pub late_commands: u64,
    /// Commands refused by their validation.
    pub rejected_invalid: u64,
    /// Commands refused as not newer than the held one.
    pub rejected_not_newer: u64,
    /// Recording rows dropped for lack of room.
    #[serde(default)]
    pub record_dropped: u64,
    /// Measurement and process noise.
    #[serde(default)]
    pub noise: PlantNoise,
    /// The true plant parameters: drawn with `--seed`, scaled with `--scale`.
    pub parameters: DrivetrainParams,
    /// SIGINT/SIGTERM ended the run before its duration (the key only then).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub interrupted: bool,
}

/// plant-sim's flags as given, checked by [`PlantSetup::new`].
#[derive(Clone, Debug)]
pub struct PlantFlags<'a> {
    /// Prefix of the service names.
    pub channel: &'a str,
    /// `--rest-angle`: the true rest angle.
    pub rest_angle: Option<f64>,
    /// `--seed`: draw every uncertain parameter from its distribution.
    pub seed: Option<u64>,
    /// Integration rate, Hz.
    pub rate_hz: f64,
    /// State publication rate, Hz (divides the rate).
    pub publish_hz: f64,
    /// Plant time to run, s (`None`: until SIGTERM/SIGINT).
    pub duration: Option<f64>,
    /// Command timeout of the watchdog, ms.
    pub watchdog_ms: f64,
    /// Motor torque limit.
    pub torque_limit: f64,
    /// Measurement and process noise.
    pub noise: PlantNoise,
    /// `--scale KEY=FACTOR` specs.
    pub scale: &'a [String],
    /// Whether the run is recorded.
    pub record: bool,
}

/// Settings of [`plant_loop`].
#[derive(Clone, Debug)]
pub struct LoopSettings {
    /// The services.
    pub names: ServiceNames,
    /// Integration period, ns.
    pub period_ns: u64,
    /// A state is published every this many steps.
    pub publish_every: u64,
    /// Stop after this many steps (`None`: until SIGTERM/SIGINT).
    pub steps_total: Option<u64>,
    /// Measurement and process noise.
    pub noise: PlantNoise,
    /// Rows reserved for the recording (0: no recording).
    pub record_capacity: usize,
    /// The true parameters (for the report).
    pub parameters: DrivetrainParams,
}

/// A checked plant: the core at its initial state and the loop's settings.
#[derive(Clone, Debug)]
pub struct PlantSetup {
    /// The plant's logic with the true parameters.
    pub core: PlantCore<Drivetrain>,
    /// The loop's settings.
    pub settings: LoopSettings,
}

fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

fn non_negative_std(flag: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(format!(
            "{flag} must be a finite standard deviation >= 0, got {v}"
        )))
    }
}

/// The drivetrain parameter called `name` (a key of `[plant]`).
fn parameter_mut<'p>(p: &'p mut DrivetrainParams, name: &str) -> Option<&'p mut f64> {
    Some(match name {
        "inertia" => &mut p.inertia,
        "radius" => &mut p.radius,
        "stiffness" => &mut p.stiffness,
        "damping" => &mut p.damping,
        "distance" => &mut p.distance,
        "rest_angle" => &mut p.rest_angle,
        _ => return None,
    })
}

/// The true rest angle drawn with `seed` from its `[[uncertain]]` distribution (one draw of a
/// ChaCha8 generator seeded with `seed`: what `--seed` has always drawn). Any other uncertain
/// parameter keeps its configured value.
pub fn draw_rest_angle(cfg: &Config, seed: u64) -> Result<f64> {
    let dist = cfg
        .uncertain_parameters()?
        .into_iter()
        .find(|(i, _)| *i == REST_ANGLE)
        .map(|(_, d)| d)
        .ok_or_else(|| {
            bad(
                "--seed draws the rest angle from its [[uncertain]] distribution, but the \
                 config has no uncertain rest_angle",
            )
        })?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    Ok(dist.to_physical(dist.sample_standard(&mut rng)))
}

/// Applies `--scale KEY=FACTOR` to the true parameters.
pub fn scale_parameters(p: &mut DrivetrainParams, specs: &[String]) -> Result<()> {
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
        let slot = match key.trim() {
            "rest_angle" => None,
            k => parameter_mut(p, k),
        };
        let Some(slot) = slot else {
            return Err(bad(format!(
                "--scale {spec:?}: unknown parameter {:?} (inertia, radius, stiffness, \
                 damping, distance; the rest angle has --rest-angle)",
                key.trim()
            )));
        };
        *slot *= factor;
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

/// Checks the flags that are plain positive numbers.
fn check_limits(f: &PlantFlags) -> Result<()> {
    if let Some(d) = f.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(bad(format!(
                "--duration must be a positive number of seconds, got {d}"
            )));
        }
    }
    if !(f.watchdog_ms.is_finite() && f.watchdog_ms > 0.0) {
        return Err(bad(format!(
            "--watchdog-ms must be > 0, got {}",
            f.watchdog_ms
        )));
    }
    if !(f.torque_limit.is_finite() && f.torque_limit > 0.0) {
        return Err(bad(format!(
            "--torque-limit must be > 0, got {}",
            f.torque_limit
        )));
    }
    Ok(())
}

/// The true parameters: the configured plant with its rest angle set by `--rest-angle` or
/// drawn with `--seed`; then `--scale`.
fn true_parameters(cfg: &Config, f: &PlantFlags) -> Result<DrivetrainParams> {
    let mut params = match (f.rest_angle, f.seed) {
        (Some(a), _) => {
            if !a.is_finite() {
                return Err(bad(format!("--rest-angle must be finite, got {a}")));
            }
            DrivetrainParams {
                rest_angle: a,
                ..cfg.plant
            }
        }
        (None, Some(seed)) => DrivetrainParams {
            rest_angle: draw_rest_angle(cfg, seed)?,
            ..cfg.plant
        },
        (None, None) => cfg.plant,
    };
    non_negative_std("--angle-noise", f.noise.angle)?;
    non_negative_std("--speed-noise", f.noise.speed)?;
    non_negative_std("--torque-noise", f.noise.torque)?;
    scale_parameters(&mut params, f.scale)?;
    Ok(params)
}

impl PlantSetup {
    /// Checks plant-sim's flags against the configuration and builds the plant: a bad flag
    /// is a [`BadInput`] naming it.
    pub fn new(cfg: &Config, f: &PlantFlags) -> Result<Self> {
        let names = ServiceNames::new(f.channel).map_err(|e| bad(e.to_string()))?;
        let (period_ns, publish_every) = rates(f.rate_hz, f.publish_hz)?;
        check_limits(f)?;
        let parameters = true_parameters(cfg, f)?;
        let steps_total = f.duration.map(|d| (d * f.rate_hz).round().max(1.0) as u64);
        let record_capacity = match (f.record, steps_total) {
            (false, _) => 0,
            (true, Some(n)) => (n / publish_every) as usize + 16,
            (true, None) => (3600.0 * f.publish_hz) as usize,
        };
        let x0 = [
            cfg.initial.angle.unwrap_or(parameters.rest_angle),
            cfg.initial.speed.unwrap_or(0.0),
        ];
        let core = PlantCore::new(
            Drivetrain::new(cfg.plant),
            parameters.to_vec(),
            x0,
            PlantSettings {
                step: 1.0 / f.rate_hz,
                command_timeout_ns: (f.watchdog_ms * 1e6) as u64,
                torque_limit: f.torque_limit,
            },
        );
        Ok(Self {
            core,
            settings: LoopSettings {
                names,
                period_ns,
                publish_every,
                steps_total,
                noise: f.noise,
                record_capacity,
                parameters,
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
    states: LatestPublisher<PlantState>,
    commands: LatestSubscriber<Command>,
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
        let states = LatestPublisher::<PlantState>::create_sole(
            &node,
            &names.state,
            Some(&names.state_event),
            "plant-sim",
        )?;
        Ok(Self {
            states,
            commands: LatestSubscriber::<Command>::create(&node, &names.command)?,
            waiter: EventWaiter::create(&node, &names.command_event)?,
            telemetry: LatestPublisher::create(&node, &names.plant_telemetry, None)?,
            _node: node,
        })
    }
}

/// Seeded Gaussian measurement and process noise.
struct NoiseSource {
    noise: PlantNoise,
    rng: rand_chacha::ChaCha8Rng,
}

impl NoiseSource {
    fn new(noise: PlantNoise) -> Self {
        Self {
            noise,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(noise.seed),
        }
    }

    fn gauss(&mut self, std: f64) -> f64 {
        if std > 0.0 {
            std * self.rng.sample::<f64, _>(rand_distr::StandardNormal)
        } else {
            0.0
        }
    }

    /// Noise on the measured `[angle, speed]` (drawn in that order).
    fn measurement(&mut self) -> [f64; 2] {
        let angle = self.gauss(self.noise.angle);
        let speed = self.gauss(self.noise.speed);
        [angle, speed]
    }

    fn torque(&mut self) -> f64 {
        self.gauss(self.noise.torque)
    }
}

/// The round trip: a ring of the publication times of the last states, and their answers.
struct RoundTrip {
    ring: [(u64, u64); RING],
    hist: LatencyHistogram,
}

impl RoundTrip {
    fn new() -> Self {
        Self {
            ring: [(0, 0); RING],
            hist: LatencyHistogram::new(),
        }
    }

    fn published(&mut self, seq: u64, ts: u64) {
        self.ring[(seq as usize) % RING] = (seq, ts);
    }

    fn answered(&mut self, state_seq: u64, now: u64) {
        let (s, ts) = self.ring[(state_seq as usize) % RING];
        if s == state_seq && s != 0 {
            self.hist.record_ns(now.saturating_sub(ts));
        }
    }
}

/// The running plant.
struct PlantLoop<'a> {
    core: PlantCore<Drivetrain>,
    settings: &'a LoopSettings,
    ports: PlantPorts,
    run_id: u32,
    recorder: Recorder<PlantRecord>,
    round_trip: RoundTrip,
    noise: NoiseSource,
    logged: u32,
}

impl PlantLoop<'_> {
    /// Publishes the current state (with `extra` flags) and records it.
    fn publish(&mut self, extra: StatusFlags) {
        let noise = self.noise.measurement();
        let ts = monotonic_ns();
        let s = self.core.measure(ts, noise, extra, self.run_id);
        self.round_trip.published(s.seq, ts);
        self.ports.states.send(&s);
        let x = self.core.state();
        self.recorder.push(PlantRecord {
            t: s.plant_time,
            angle: x[0],
            speed: x[1],
            torque: s.torque,
            flags: s.flags,
            command_seq: s.command_seq,
        });
    }

    /// Holds the newest command, if one arrived.
    fn take_command(&mut self) {
        let Some(cmd) = self.ports.commands.take_latest() else {
            return;
        };
        let now = monotonic_ns();
        match self.core.accept(&cmd, now) {
            Ok(()) => self.round_trip.answered(cmd.answers_state_seq, now),
            Err(r) => {
                if self.logged < 20 {
                    self.logged += 1;
                    tracing::warn!(seq = cmd.seq, "command rejected: {r}");
                }
            }
        }
    }

    /// Waits for the period's deadline, holding every command as soon as it arrives. Returns
    /// `false` on SIGTERM/SIGINT.
    fn wait_for(&mut self, deadline: u64) -> bool {
        loop {
            self.take_command();
            if shutdown_requested() {
                return false;
            }
            let now = monotonic_ns();
            if now >= deadline {
                return true;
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
        let x = self.core.state();
        let k = *self.core.counters();
        self.ports.telemetry.send(&PlantTelemetry {
            plant_time: self.core.time(),
            angle: x[0],
            speed: x[1],
            torque: self.core.torque(),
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
        });
    }

    /// The periods until the duration ends or SIGTERM/SIGINT; returns whether a signal ended
    /// them.
    fn run(&mut self) -> (Pacer, bool) {
        // The state at t = 0, so that a waiting controller can answer at once.
        self.publish(StatusFlags::NONE);
        let start_ns = monotonic_ns();
        let mut pacer = Pacer::new(self.settings.period_ns, start_ns);
        let mut next_telemetry = start_ns + TELEMETRY_PERIOD_NS;
        let mut overrun_pending = false;
        loop {
            if !self.wait_for(pacer.deadline_ns()) {
                return (pacer, true);
            }
            let disturbance = self.noise.torque();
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
        }
    }

    fn report(&self, pacer: &Pacer, interrupted: bool) -> PlantReport {
        let x = self.core.state();
        let k = *self.core.counters();
        PlantReport {
            rest_angle: self.settings.parameters.rest_angle,
            run_id: self.run_id,
            steps: self.core.steps(),
            states_published: k.states_published,
            commands_received: k.commands_received,
            commands_rejected: k.commands_rejected(),
            overruns: pacer.overruns(),
            watchdog_events: k.watchdog_events,
            final_angle: x[0],
            final_speed: x[1],
            plant_time: self.core.time(),
            round_trip_us: self.round_trip.hist.percentiles(),
            late_commands: k.late_commands,
            rejected_invalid: k.rejected_invalid,
            rejected_not_newer: k.rejected_not_newer,
            record_dropped: if self.settings.record_capacity > 0 {
                self.recorder.dropped()
            } else {
                0
            },
            noise: self.settings.noise,
            parameters: self.settings.parameters,
            interrupted,
        }
    }
}

/// Runs the plant until its duration ends or SIGTERM/SIGINT. Everything is allocated before
/// the loop; the loop allocates nothing of its own (iceoryx2 loans one small `Rc` per
/// published sample).
pub fn plant_loop(
    core: PlantCore<Drivetrain>,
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
        noise: NoiseSource::new(settings.noise),
        logged: 0,
    };
    tracing::info!(
        channel = %settings.names.channel,
        rest_angle = settings.parameters.rest_angle,
        period_ns = settings.period_ns,
        publish_every = settings.publish_every,
        "plant-sim running"
    );
    let (pacer, interrupted) = plant.run();
    let report = plant.report(&pacer, interrupted);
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

    fn flags(seed: Option<u64>) -> PlantFlags<'static> {
        PlantFlags {
            channel: "unit/plant-loop",
            rest_angle: None,
            seed,
            rate_hz: 1000.0,
            publish_hz: 100.0,
            duration: Some(1.0),
            watchdog_ms: 100.0,
            torque_limit: 10.0,
            noise: PlantNoise::default(),
            scale: &[],
            record: true,
        }
    }

    /// `--seed` draws what it always drew: the rest angle, one draw from its distribution.
    #[test]
    fn the_seeded_rest_angle_is_the_draw_it_always_was() {
        let cfg = Config::paper();
        let (index, dist) = cfg.uncertain_parameters().unwrap()[0];
        assert_eq!(index, REST_ANGLE);
        for seed in [0, 3, 11] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let before = dist.to_physical(dist.sample_standard(&mut rng));
            let angle = draw_rest_angle(&cfg, seed).unwrap();
            assert_eq!(angle.to_bits(), before.to_bits(), "seed {seed}");
            let setup = PlantSetup::new(&cfg, &flags(Some(seed))).unwrap();
            let p = setup.settings.parameters;
            assert_eq!(p.rest_angle.to_bits(), before.to_bits());
            assert_eq!(
                DrivetrainParams {
                    rest_angle: cfg.plant.rest_angle,
                    ..p
                },
                cfg.plant
            );
            assert_eq!(setup.core.params(), p.to_vec().as_slice());
            assert_eq!(setup.core.state(), [p.rest_angle, 0.0]);
        }
        // Without an uncertain rest angle there is nothing to draw: bad input naming it.
        let mut none = Config::paper();
        none.uncertain.clear();
        let e = PlantSetup::new(&none, &flags(Some(1))).unwrap_err();
        assert!(
            e.is::<BadInput>() && e.to_string().contains("rest_angle"),
            "{e}"
        );
    }

    #[test]
    fn flags_are_checked() {
        let cfg = Config::paper();
        let setup = PlantSetup::new(&cfg, &flags(None)).unwrap();
        let s = &setup.settings;
        assert_eq!(
            (s.period_ns, s.publish_every, s.steps_total),
            (1_000_000, 10, Some(1000))
        );
        assert_eq!(s.record_capacity, 116);
        let bad = |f: PlantFlags, needle: &str| {
            let e = PlantSetup::new(&cfg, &f).unwrap_err();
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
        let mut scaled = flags(None);
        let spec = ["damping=1.2".to_string()];
        scaled.scale = &spec;
        let s = PlantSetup::new(&cfg, &scaled).unwrap();
        assert!((s.settings.parameters.damping - 0.6).abs() < 1e-12);
    }
}
