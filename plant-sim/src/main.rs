//! `plant-sim`: any model of the configuration (`[plant] model`), hardware-in-the-loop style,
//! at a fixed rate.
//!
//! Parses the flags; the plant and its loop are `controller::runtime::plant_loop` (RK4 at
//! `--rate-hz` paced by absolute deadlines, a state every `--publish-hz`, the newest valid
//! command's plan applied at its own rate, the watchdog); this writes what it reports.

use anyhow::{bail, Context, Result};
use clap::Parser;
use controller::config::Config;
use controller::model::{Describe, FromParameters};
use controller::output::check_and_lock;
use controller::runtime::plant_loop::{
    noise_spec, outside_prior_warnings, plant_loop, NoiseFlags, PlantFlags, PlantOutcome,
    PlantSetup, DEFAULT_PUBLISH_HZ, DEFAULT_RATE_HZ, DEFAULT_WATCHDOG_MS,
};
use controller::runtime::report::write_report;
use controller::runtime::rt::RtOptions;
use controller::runtime::signal::install_shutdown_handler;
use shm_types::DEFAULT_CHANNEL;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "plant-sim",
    version,
    allow_negative_numbers = true,
    about = "Hardware-in-the-loop plant simulator of any configured model (the paper's \
             drivetrain by default, do-mpc's CSTR with configs/cstr.toml): RK4 at a fixed rate, \
             states out and input plans in over iceoryx2 shared memory",
    after_help = "Runs until --duration (plant time, in the model's unit) ends or \
                  SIGTERM/SIGINT/SIGHUP, then writes the run summary JSON to --out (stdout \
                  without it). Warns once if no controller has answered 1 s after the first \
                  state. Refuses (exit 2) a channel on which another plant-sim is alive, and a \
                  controller of another model (its first plan), naming both models. A true \
                  uncertain parameter outside its prior's support gets a warning. Exit codes: \
                  0 success, 2 bad input (a flag, a config key, an output path that cannot be \
                  written or that a running job owns, a live plant on the channel, a controller of another model), 1 \
                  other failure."
)]
struct Args {
    /// TOML configuration (`[plant] model`, its parameters, the `[[uncertain]]`
    /// distributions); default: the paper's drivetrain.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The drivetrain's true rest angle, rad (unknown to the controller).
    #[arg(long, value_name = "A", conflicts_with = "seed")]
    rest_angle: Option<f64>,
    /// Draw the true parameters with this seed: the drivetrain's rest angle from its
    /// distribution; any other model's every `[[uncertain]]` parameter. Without it (and
    /// --rest-angle, --set) the configured values are used.
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// A true plant parameter, NAME=VALUE (repeatable; applied after --seed), e.g.
    /// `--set alpha=0.95 --set beta=0.9`; each must lie in the model's valid range.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// Plant time per wall second. Default: 1 for the drivetrain (seconds); any other model
    /// passes one [mpc] control interval per published state (the CSTR: 0.005 h per 10 ms,
    /// 0.5 h per second).
    #[arg(long, value_name = "X")]
    time_scale: Option<f64>,
    /// Integration rate, Hz.
    #[arg(long, default_value_t = DEFAULT_RATE_HZ, value_name = "HZ")]
    rate_hz: f64,
    /// State publication rate, Hz; must divide --rate-hz.
    #[arg(long, default_value_t = DEFAULT_PUBLISH_HZ, value_name = "HZ")]
    publish_hz: f64,
    /// Stop after this much plant time, in the model's unit (default: run until
    /// SIGTERM/SIGINT).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Where to write the run summary JSON.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Prefix of the iceoryx2 service names.
    #[arg(long, default_value = DEFAULT_CHANNEL, value_name = "NAME")]
    channel: String,
    /// Safe input (the middle of each input's limits: the drivetrain's torque 0) and watchdog
    /// flag after this long without a valid command, ms (wall clock).
    #[arg(long, default_value_t = DEFAULT_WATCHDOG_MS, value_name = "MS")]
    watchdog_ms: f64,
    /// The drivetrain's motor torque limit: applied torques are clipped to [-L, L] (default
    /// 10). Any other model's inputs are clipped to its [mpc] input_min / input_max.
    #[arg(long, value_name = "L")]
    torque_limit: Option<f64>,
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
    /// Measurement noise of any model: STATE=STD adds Gaussian noise of that standard
    /// deviation to the published state (repeatable, e.g. `--noise T_R=0.1`; the recording
    /// keeps the true state). Off by default.
    #[arg(long = "noise", value_name = "STATE=STD")]
    noise: Vec<String>,
    /// Process noise of any model: INPUT=STD adds a Gaussian disturbance of that standard
    /// deviation, drawn every plant step, to the applied input (repeatable, e.g.
    /// `--input-noise F=0.5`; the limits do not clip it).
    #[arg(long = "input-noise", value_name = "INPUT=STD")]
    input_noise: Vec<String>,
    /// The drivetrain's measurement noise on the published angle, rad (`--noise angle=STD`).
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    angle_noise: f64,
    /// The drivetrain's measurement noise on the published speed, rad/s (`--noise speed=STD`).
    #[arg(long, default_value_t = 0.0, value_name = "STD")]
    speed_noise: f64,
    /// The drivetrain's torque disturbance, N m (`--input-noise torque=STD`): the standard
    /// deviation of a Gaussian torque drawn every plant step. Default 0. Not with
    /// --process-noise.
    #[arg(long, value_name = "STD")]
    torque_noise: Option<f64>,
    /// The drivetrain's torque disturbance as the campaign's `--process-noise`: the speed's
    /// random walk, rad/s per sqrt(s), i.e. the standard deviation J*Q/sqrt(h) per plant step
    /// h (J the plant's true inertia, h its step; plant.json's `noise` records that). Not with
    /// --torque-noise or --input-noise.
    #[arg(long, value_name = "Q")]
    process_noise: Option<f64>,
    /// Seed of the measurement and process noise.
    #[arg(long, default_value_t = 0, value_name = "S")]
    noise_seed: u64,
    /// Model mismatch the controller does not know of: multiply the plant parameter KEY by
    /// FACTOR (repeatable), e.g. `--scale damping=1.2` (any parameter of the model but the
    /// drivetrain's rest angle, which has --rest-angle).
    #[arg(long = "scale", value_name = "KEY=FACTOR")]
    scale: Vec<String>,
    /// Start the plant's clock with the first accepted command (at most 10 s after the state
    /// at t = 0), so that a plant whose initial state is not at rest under the safe input (the
    /// CSTR at do-mpc's x0) does not drift while the controller starts up.
    #[arg(long)]
    hold_until_command: bool,
    /// Run K times slower than real time: every wall-clock period (integration, publication,
    /// the watchdog's timeout) K times longer, the same steps in plant time, for a host or a
    /// controller that cannot keep the real rate (at most 1000).
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    slow_down: f64,
    /// After publishing a state, poll for its command this long, us, before sleeping on the
    /// command event (never past the period's deadline; 0: sleep at once).
    #[arg(long, default_value_t = 0.0, value_name = "US")]
    spin_us: f64,
}

/// The plant of model `M` (the configuration's), run until its duration or a signal.
fn run_model<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    cfg: &Config,
    args: &Args,
) -> Result<()>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let setup = PlantSetup::<M, NX, NU>::new(
        cfg,
        &PlantFlags {
            channel: &args.channel,
            rest_angle: args.rest_angle,
            seed: args.seed,
            set: &args.set,
            rate_hz: args.rate_hz,
            publish_hz: args.publish_hz,
            time_scale: args.time_scale,
            duration: args.duration,
            watchdog_ms: args.watchdog_ms,
            torque_limit: args.torque_limit,
            noise: noise_spec::<M, NX, NU>(&NoiseFlags {
                angle_noise: args.angle_noise,
                speed_noise: args.speed_noise,
                torque_noise: args.torque_noise,
                process_noise: args.process_noise,
                noise_seed: args.noise_seed,
                noise: &args.noise,
                input_noise: &args.input_noise,
            })?,
            process_noise: args.process_noise.unwrap_or(0.0),
            scale: &args.scale,
            record: args.record.is_some(),
            hold_until_command: args.hold_until_command,
            slow_down: args.slow_down,
            spin_us: args.spin_us,
        },
    )?;
    for warning in outside_prior_warnings(cfg, &setup.settings.parameters)? {
        eprintln!("plant-sim: warning: {warning}");
    }
    let _locks = check_and_lock([
        ("--out", args.out.as_deref()),
        ("--record", args.record.as_deref()),
    ])?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT/SIGHUP handler")?;
    let rt = RtOptions {
        priority: args.rt_priority,
        cpu: args.cpu,
        mlockall: args.mlockall,
    }
    .apply();
    tracing::debug!(?rt, "real-time set-up");
    controller::runtime::announce(format_args!(
        "plant-sim: the {} stepping at {} Hz on channel '{}', publishing its state at {} Hz and waiting for a controller's commands (controller run --channel {}); Ctrl-C stops",
        cfg.model.name(),
        args.rate_hz,
        args.channel,
        args.publish_hz,
        args.channel
    ));

    let PlantOutcome {
        mut report,
        recording,
    } = plant_loop(setup.core, &setup.settings)?;
    // A recording that cannot be written does not cost the report.
    report.recording_error = args.record.as_ref().and_then(|path| {
        recording
            .write_csv(path)
            .err()
            .map(|e| format!("writing the recording {}: {e}", path.display()))
    });
    match &args.out {
        Some(path) => write_report(path, &report)?,
        None => println!("{}", serde_json::to_string_pretty(&report)?),
    }
    if let Some(e) = report.recording_error {
        bail!("{e} (the report was written; the recording's rows are lost)");
    }
    Ok(())
}

fn run(args: Args) -> Result<()> {
    let cfg = Config::load(args.config.as_deref())?;
    controller::with_model!(cfg.model, run_model, (&cfg, &args))
}

fn main() {
    let args = Args::parse();
    controller::runtime::init_logging();
    controller::exit::exit_on_error("plant-sim", run(args));
}
