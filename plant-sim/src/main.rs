//! `plant-sim`: the drivetrain, hardware-in-the-loop style, at a fixed rate.
//!
//! Integrates the drivetrain of `controller::model` with fixed-step RK4 at `--rate-hz`, paced by
//! absolute deadlines (missed periods are skipped and counted), publishes its state every
//! `--publish-hz`, and applies the newest valid command's piecewise-linear plan at its own rate.
//! While waiting for the next period it sleeps on the command event (ppoll with the time left to
//! the absolute deadline, then `clock_nanosleep(TIMER_ABSTIME)`), so that a command is held as
//! soon as it arrives and the round trip can be measured. It never blocks on the controller:
//! without a plan, with an exhausted plan or after `--watchdog-ms` without a command it applies
//! the safe torque 0 and raises the watchdog flag.

use anyhow::{Context, Result};
use clap::Parser;
use controller::config::Config;
use controller::model::Drivetrain;
use controller::output::check_outputs;
use controller::runtime::clock::{monotonic_ns, sleep_until_ns, Pacer};
use controller::runtime::plant::{PlantCore, PlantRejection, PlantSettings};
use controller::runtime::ports::{
    create_node, EventWaiter, LatestPublisher, LatestSubscriber, Wake,
};
use controller::runtime::record::Recorder;
use controller::runtime::rt::RtOptions;
use controller::runtime::serve::TELEMETRY_PERIOD_NS;
use controller::runtime::signal::{install_shutdown_handler, shutdown_requested};
use controller::runtime::stats::{LatencyHistogram, Percentiles};
use controller::runtime::{exit_code, new_run_id, BadInput};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use shm_types::{Command, PlantState, PlantTelemetry, ServiceNames, StatusFlags, DEFAULT_CHANNEL};
use std::path::PathBuf;

/// Index of the rest angle in the drivetrain's parameter vector.
const REST_ANGLE: usize = 5;
/// States remembered for the round-trip measurement.
const RING: usize = 256;

#[derive(Parser, Debug)]
#[command(
    name = "plant-sim",
    version,
    allow_negative_numbers = true,
    about = "Hardware-in-the-loop drivetrain simulator: RK4 at a fixed rate, state out and \
             torque plans in over iceoryx2 shared memory",
    after_help = "Runs until --duration (plant time) ends or SIGTERM/SIGINT, then writes the run \
                  summary JSON to --out (stdout without it). Refuses (exit 2) a channel on which \
                  another plant-sim is alive. Exit codes: 0 success, 2 bad input (a flag, a \
                  config key, an output path that cannot be written, a live plant on the \
                  channel), 1 other failure."
)]
struct Args {
    /// TOML configuration (plant parameters, the rest-angle distribution); default: the paper's.
    #[arg(long, value_name = "F")]
    config: Option<PathBuf>,
    /// The true rest angle, rad (unknown to the controller).
    #[arg(long, value_name = "A", conflicts_with = "seed")]
    rest_angle: Option<f64>,
    /// Draw the true rest angle from the configured distribution with this seed.
    /// Without --rest-angle and --seed the nominal `[plant] rest_angle` is used.
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Integration rate, Hz.
    #[arg(long, default_value_t = 1000.0, value_name = "HZ")]
    rate_hz: f64,
    /// State publication rate, Hz; must divide --rate-hz.
    #[arg(long, default_value_t = 100.0, value_name = "HZ")]
    publish_hz: f64,
    /// Stop after this much plant time, seconds (default: run until SIGTERM/SIGINT).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Where to write the run summary JSON.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Prefix of the iceoryx2 service names.
    #[arg(long, default_value = DEFAULT_CHANNEL, value_name = "NAME")]
    channel: String,
    /// Safe torque and watchdog flag after this long without a valid command, ms.
    #[arg(long, default_value_t = 100.0, value_name = "MS")]
    watchdog_ms: f64,
    /// Motor torque limit: applied torques are clipped to [-L, L].
    #[arg(long, default_value_t = 10.0, value_name = "L")]
    torque_limit: f64,
    /// Record the run (every published state) as CSV to this file.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// SCHED_FIFO priority (a warning if refused).
    #[arg(long, value_name = "P")]
    rt_priority: Option<i32>,
    /// Pin to this CPU (a warning if refused).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Lock memory with mlockall (a warning if refused).
    #[arg(long)]
    mlockall: bool,
    /// Measurement noise: standard deviation of the Gaussian noise added to the published angle,
    /// rad (the recording keeps the true state). Off by default.
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    angle_noise: f64,
    /// Measurement noise on the published speed, rad/s.
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    speed_noise: f64,
    /// Process noise: standard deviation of a Gaussian torque disturbance drawn every plant
    /// step and added to the applied torque, N m.
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    torque_noise: f64,
    /// Seed of the measurement and process noise.
    #[arg(long, default_value_t = 0, value_name = "S")]
    noise_seed: u64,
    /// Model mismatch the controller does not know of: multiply the plant parameter KEY by
    /// FACTOR (repeatable), e.g. `--scale damping=1.2`. Keys: inertia, radius, stiffness,
    /// damping, distance.
    #[arg(long = "scale", value_name = "KEY=FACTOR")]
    scale: Vec<String>,
}

/// Noise settings, echoed in the summary.
#[derive(Clone, Copy, Debug, Serialize)]
struct Noise {
    angle: f64,
    speed: f64,
    torque: f64,
    seed: u64,
}

/// The summary JSON (the keys the README lists first, then extras).
#[derive(Serialize)]
struct Report {
    rest_angle: f64,
    /// This run's id, as in its states (the controller records it per cycle).
    run_id: u32,
    steps: u64,
    states_published: u64,
    commands_received: u64,
    commands_rejected: u64,
    overruns: u64,
    watchdog_events: u64,
    final_angle: f64,
    final_speed: f64,
    /// Plant time at the end, s.
    plant_time: f64,
    /// State published -> answering command held, microseconds.
    round_trip_us: Percentiles,
    /// Valid commands that answered an older state than the newest published.
    late_commands: u64,
    /// Rejections by reason.
    rejected_invalid: u64,
    rejected_not_newer: u64,
    /// Recording rows dropped for lack of room.
    record_dropped: u64,
    /// Measurement and process noise.
    noise: Noise,
    /// The true plant parameters (after any `--scale`).
    parameters: controller::model::DrivetrainParams,
}

/// Checked settings.
struct Setup {
    cfg: Config,
    rest_angle: f64,
    period_ns: u64,
    step: f64,
    publish_every: u64,
    steps_total: Option<u64>,
    names: ServiceNames,
    /// The true parameters: the config's, the rest angle and any `--scale` applied.
    params: controller::model::DrivetrainParams,
    noise: Noise,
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

/// Applies `--scale KEY=FACTOR` to the true parameters.
fn scale_parameters(p: &mut controller::model::DrivetrainParams, specs: &[String]) -> Result<()> {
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
            "inertia" => &mut p.inertia,
            "radius" => &mut p.radius,
            "stiffness" => &mut p.stiffness,
            "damping" => &mut p.damping,
            "distance" => &mut p.distance,
            other => {
                return Err(bad(format!(
                    "--scale {spec:?}: unknown parameter {other:?} (inertia, radius, stiffness, \
                     damping, distance; the rest angle has --rest-angle)"
                )))
            }
        };
        *slot *= factor;
    }
    Ok(())
}

fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

fn check(args: &Args) -> Result<Setup> {
    let cfg = Config::load(args.config.as_deref())?;
    let names = ServiceNames::new(&args.channel).map_err(|e| bad(e.to_string()))?;
    if !(args.rate_hz.is_finite() && args.rate_hz > 0.0 && args.rate_hz <= 100_000.0) {
        return Err(bad(format!(
            "--rate-hz must lie in (0, 100000], got {}",
            args.rate_hz
        )));
    }
    if !(args.publish_hz.is_finite() && args.publish_hz > 0.0 && args.publish_hz <= args.rate_hz) {
        return Err(bad(format!(
            "--publish-hz must lie in (0, --rate-hz = {}], got {}",
            args.rate_hz, args.publish_hz
        )));
    }
    let ratio = args.rate_hz / args.publish_hz;
    let publish_every = ratio.round() as u64;
    if (ratio - publish_every as f64).abs() > 1e-6 {
        return Err(bad(format!(
            "--publish-hz {} must divide --rate-hz {} (a whole number of steps per state)",
            args.publish_hz, args.rate_hz
        )));
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(bad(format!(
                "--duration must be a positive number of seconds, got {d}"
            )));
        }
    }
    if !(args.watchdog_ms.is_finite() && args.watchdog_ms > 0.0) {
        return Err(bad(format!(
            "--watchdog-ms must be > 0, got {}",
            args.watchdog_ms
        )));
    }
    if !(args.torque_limit.is_finite() && args.torque_limit > 0.0) {
        return Err(bad(format!(
            "--torque-limit must be > 0, got {}",
            args.torque_limit
        )));
    }
    let rest_angle =
        match (args.rest_angle, args.seed) {
            (Some(a), _) => {
                if !a.is_finite() {
                    return Err(bad(format!("--rest-angle must be finite, got {a}")));
                }
                a
            }
            (None, Some(seed)) => {
                let dist = cfg
                .uncertain_parameters()?
                .into_iter()
                .find(|(i, _)| *i == REST_ANGLE)
                .map(|(_, d)| d)
                .ok_or_else(|| {
                    bad("--seed draws the rest angle from its [[uncertain]] distribution, but the \
                         config has no uncertain rest_angle")
                })?;
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                dist.to_physical(dist.sample_standard(&mut rng))
            }
            (None, None) => cfg.plant.rest_angle,
        };
    non_negative_std("--angle-noise", args.angle_noise)?;
    non_negative_std("--speed-noise", args.speed_noise)?;
    non_negative_std("--torque-noise", args.torque_noise)?;
    let mut params = cfg.plant;
    params.rest_angle = rest_angle;
    scale_parameters(&mut params, &args.scale)?;
    let noise = Noise {
        angle: args.angle_noise,
        speed: args.speed_noise,
        torque: args.torque_noise,
        seed: args.noise_seed,
    };
    let step = 1.0 / args.rate_hz;
    let steps_total = args
        .duration
        .map(|d| (d * args.rate_hz).round().max(1.0) as u64);
    Ok(Setup {
        cfg,
        rest_angle,
        period_ns: (1e9 / args.rate_hz).round() as u64,
        step,
        publish_every,
        steps_total,
        names,
        params,
        noise,
    })
}

fn run(args: Args) -> Result<()> {
    let setup = check(&args)?;
    check_outputs([
        ("--out", args.out.as_deref()),
        ("--record", args.record.as_deref()),
    ])?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;
    let rt = RtOptions {
        priority: args.rt_priority,
        cpu: args.cpu,
        mlockall: args.mlockall,
    }
    .apply();

    let params = setup.params;
    let model = Drivetrain::new(setup.cfg.plant);
    let x0 = [
        setup.cfg.initial.angle.unwrap_or(setup.rest_angle),
        setup.cfg.initial.speed.unwrap_or(0.0),
    ];
    let mut core = PlantCore::new(
        model,
        params.to_vec(),
        x0,
        PlantSettings {
            step: setup.step,
            command_timeout_ns: (args.watchdog_ms * 1e6) as u64,
            torque_limit: args.torque_limit,
        },
    );

    let names = &setup.names;
    let node = create_node("plant-sim")?;
    // The state publisher first: a second plant on a live channel is refused before it
    // creates any port that the running pair would see.
    let mut states = LatestPublisher::<PlantState>::create_sole(
        &node,
        &names.state,
        Some(&names.state_event),
        "plant-sim",
    )?;
    let mut commands = LatestSubscriber::<Command>::create(&node, &names.command)?;
    let waiter = EventWaiter::create(&node, &names.command_event)?;
    let mut telemetry =
        LatestPublisher::<PlantTelemetry>::create(&node, &names.plant_telemetry, None)?;

    let publish_hz = args.publish_hz;
    let capacity = match (&args.record, setup.steps_total) {
        (None, _) => 0,
        (Some(_), Some(n)) => (n / setup.publish_every) as usize + 16,
        (Some(_), None) => (3600.0 * publish_hz) as usize,
    };
    let mut recorder = Recorder::new(
        ["t", "angle", "speed", "torque", "flags", "command_seq"],
        capacity,
    );
    let run_id = new_run_id();
    let mut ring = [(0u64, 0u64); RING];
    let mut rt_hist = LatencyHistogram::new();
    let mut seq = 0u64;
    let (mut received, mut rej_invalid, mut rej_order, mut late) = (0u64, 0u64, 0u64, 0u64);
    let mut logged = 0u32;
    let mut overrun_pending = false;

    tracing::info!(
        channel = %names.channel,
        rest_angle = setup.rest_angle,
        rate_hz = args.rate_hz,
        publish_hz,
        fifo = ?rt.fifo_priority,
        "plant-sim running"
    );

    let noise = setup.noise;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(noise.seed);
    let mut gauss = move |std: f64| {
        if std > 0.0 {
            std * rng.sample::<f64, _>(rand_distr::StandardNormal)
        } else {
            0.0
        }
    };
    let publish = |core: &PlantCore<Drivetrain>,
                   noise_angle: f64,
                   noise_speed: f64,
                   seq: &mut u64,
                   ring: &mut [(u64, u64); RING],
                   states: &mut LatestPublisher<PlantState>,
                   recorder: &mut Recorder<6>,
                   extra: StatusFlags| {
        *seq += 1;
        let x = core.state();
        let flags = core.flags() | extra;
        let ts = monotonic_ns();
        let s = PlantState {
            seq: *seq,
            plant_time: core.time(),
            timestamp_ns: ts,
            angle: x[0] + noise_angle,
            speed: x[1] + noise_speed,
            torque: core.torque(),
            command_seq: core.held_seq(),
            flags: flags.0,
            run_id,
        };
        ring[(*seq as usize) % RING] = (*seq, ts);
        states.send(&s);
        recorder.push([
            s.plant_time,
            x[0],
            x[1],
            s.torque,
            flags.0 as f64,
            s.command_seq as f64,
        ]);
    };

    // The state at t = 0, so that a waiting controller can answer at once.
    publish(
        &core,
        gauss(noise.angle),
        gauss(noise.speed),
        &mut seq,
        &mut ring,
        &mut states,
        &mut recorder,
        StatusFlags::NONE,
    );
    let start_ns = monotonic_ns();
    let mut pacer = Pacer::new(setup.period_ns, start_ns);
    let mut next_telemetry = start_ns + TELEMETRY_PERIOD_NS;

    'run: loop {
        // Wait for the deadline, holding every command as soon as it arrives.
        loop {
            if let Some(cmd) = commands.take_latest() {
                let now = monotonic_ns();
                match core.accept(&cmd, now) {
                    Ok(()) => {
                        received += 1;
                        let (s, ts) = ring[(cmd.answers_state_seq as usize) % RING];
                        if s == cmd.answers_state_seq && s != 0 {
                            rt_hist.record_ns(now.saturating_sub(ts));
                        }
                        if cmd.answers_state_seq < seq {
                            late += 1;
                        }
                    }
                    Err(r) => {
                        match r {
                            PlantRejection::Invalid(_) => rej_invalid += 1,
                            PlantRejection::NotNewer { .. } => rej_order += 1,
                        }
                        if logged < 20 {
                            logged += 1;
                            tracing::warn!(seq = cmd.seq, "command rejected: {r}");
                        }
                    }
                }
            }
            if shutdown_requested() {
                break 'run;
            }
            let now = monotonic_ns();
            let deadline = pacer.deadline_ns();
            if now >= deadline {
                break;
            }
            match waiter.wait_ns(deadline - now) {
                Wake::Timeout => {
                    sleep_until_ns(deadline);
                }
                Wake::Error => {
                    // Fall back to plain pacing rather than spin.
                    sleep_until_ns(deadline);
                }
                Wake::Notified | Wake::Interrupted => {}
            }
        }

        let now = monotonic_ns();
        core.set_disturbance(gauss(noise.torque));
        core.step(now);
        if core.steps() % setup.publish_every == 0 {
            let extra = if overrun_pending {
                StatusFlags::OVERRUN
            } else {
                StatusFlags::NONE
            };
            publish(
                &core,
                gauss(noise.angle),
                gauss(noise.speed),
                &mut seq,
                &mut ring,
                &mut states,
                &mut recorder,
                extra,
            );
            overrun_pending = false;
        }
        if let Some(n) = setup.steps_total {
            if core.steps() >= n {
                break;
            }
        }
        let done = monotonic_ns();
        if pacer.advance(done) > 0 {
            overrun_pending = true;
        }
        if done >= next_telemetry {
            next_telemetry = done + TELEMETRY_PERIOD_NS;
            let x = core.state();
            telemetry.send(&PlantTelemetry {
                plant_time: core.time(),
                angle: x[0],
                speed: x[1],
                torque: core.torque(),
                steps: core.steps(),
                states_published: seq,
                commands_received: received,
                commands_rejected: rej_invalid + rej_order,
                overruns: pacer.overruns(),
                watchdog_events: core.watchdog_events(),
                round_trip_p50_us: rt_hist.quantile_us(0.5),
                round_trip_p99_us: rt_hist.quantile_us(0.99),
                flags: core.flags().0,
                reserved: 0,
            });
        }
    }

    let x = core.state();
    let report = Report {
        rest_angle: setup.rest_angle,
        run_id,
        steps: core.steps(),
        states_published: seq,
        commands_received: received,
        commands_rejected: rej_invalid + rej_order,
        overruns: pacer.overruns(),
        watchdog_events: core.watchdog_events(),
        final_angle: x[0],
        final_speed: x[1],
        plant_time: core.time(),
        round_trip_us: rt_hist.percentiles(),
        late_commands: late,
        rejected_invalid: rej_invalid,
        rejected_not_newer: rej_order,
        record_dropped: if args.record.is_some() {
            recorder.dropped()
        } else {
            0
        },
        noise,
        parameters: params,
    };
    // Release the ports before the (slow) file output.
    drop((states, commands, waiter, telemetry, node));
    if let Some(path) = &args.record {
        recorder
            .write_csv(path)
            .with_context(|| format!("writing the recording {}", path.display()))?;
    }
    let json = serde_json::to_string_pretty(&report)?;
    match &args.out {
        Some(path) => std::fs::write(path, json + "\n")
            .with_context(|| format!("writing {}", path.display()))?,
        None => println!("{json}"),
    }
    tracing::info!(
        steps = report.steps,
        states = report.states_published,
        commands = report.commands_received,
        overruns = report.overruns,
        "plant-sim done"
    );
    Ok(())
}

fn main() {
    let args = Args::parse();
    controller::runtime::init_logging();
    if let Err(e) = run(args) {
        eprintln!("plant-sim: error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}
