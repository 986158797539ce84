//! `plant-sim`: the drivetrain, hardware-in-the-loop style, at a fixed rate.
//!
//! Parses the flags; the plant and its loop are `controller::runtime::plant_loop` (RK4 at
//! `--rate-hz` paced by absolute deadlines, a state every `--publish-hz`, the newest valid
//! command's plan applied at its own rate, the watchdog); this writes what it reports.

use anyhow::{Context, Result};
use clap::Parser;
use controller::config::Config;
use controller::output::check_outputs;
use controller::runtime::plant_loop::{
    plant_loop, PlantFlags, PlantNoise, PlantOutcome, PlantSetup,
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

fn run(args: Args) -> Result<()> {
    let cfg = Config::load(args.config.as_deref())?;
    cfg.require_drivetrain("plant-sim")?;
    let setup = PlantSetup::new(
        &cfg,
        &PlantFlags {
            channel: &args.channel,
            rest_angle: args.rest_angle,
            seed: args.seed,
            rate_hz: args.rate_hz,
            publish_hz: args.publish_hz,
            duration: args.duration,
            watchdog_ms: args.watchdog_ms,
            torque_limit: args.torque_limit,
            noise: PlantNoise {
                angle: args.angle_noise,
                speed: args.speed_noise,
                torque: args.torque_noise,
                seed: args.noise_seed,
            },
            scale: &args.scale,
            record: args.record.is_some(),
        },
    )?;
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
    tracing::debug!(?rt, "real-time set-up");

    let PlantOutcome { report, recording } = plant_loop(setup.core, &setup.settings)?;
    if let Some(path) = &args.record {
        recording
            .write_csv(path)
            .with_context(|| format!("writing the recording {}", path.display()))?;
    }
    match &args.out {
        Some(path) => write_report(path, &report)?,
        None => println!("{}", serde_json::to_string_pretty(&report)?),
    }
    Ok(())
}

fn main() {
    let args = Args::parse();
    controller::runtime::init_logging();
    controller::exit::exit_on_error("plant-sim", run(args));
}
