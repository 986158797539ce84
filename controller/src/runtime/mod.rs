//! The process side: iceoryx2 ports, cycle timing, pacing, the plant's and the controller's
//! loops, and the [`Planner`] trait the controller cycle is generic over.
//!
//! - [`alloc_count`]: a counting global allocator (the controller process checks its cycle)
//! - [`clock`]: `CLOCK_MONOTONIC`, absolute-deadline sleeps, a pacer that skips missed periods
//! - [`ports`]: latest-value publishers / subscribers and event wake-ups over iceoryx2
//! - [`planner`]: the [`Planner`] trait and the computed-torque [`FeedforwardPlanner`]
//! - [`mpc_planner`]: the receding-horizon gPC controller as a [`Planner`]
//! - [`cycle`]: one controller cycle (checks, plan, fallback to the shifted previous plan)
//! - [`serve`]: the controller's loop (`controller run`)
//! - [`plant`]: the plant's logic (RK4, held plan, watchdog, counters)
//! - [`plant_loop`]: the plant's loop (`plant-sim`)
//! - [`launch`]: starting and stopping the processes (the demo, the soak, the system tests)
//! - [`demo`]: `controller demo`'s run and summary
//! - [`soak`]: `controller soak`'s episodes and checks
//! - [`status`]: the demo's status line from consistent telemetry samples
//! - [`report`], [`record`]: the JSON reports and CSV recordings, written and read as types
//! - [`plan`], [`reference`](mod@reference), [`stats`], [`tracking`], [`rt`], [`signal`]: the
//!   pieces

pub mod alloc_count;
pub mod clock;
pub mod cycle;
pub mod demo;
pub mod launch;
pub mod mpc_planner;
pub mod plan;
pub mod planner;
pub mod plant;
pub mod plant_loop;
pub mod ports;
pub mod record;
pub mod reference;
pub mod report;
pub mod round_trip;
pub mod rt;
pub mod serve;
pub mod signal;
pub mod soak;
pub mod stats;
pub mod status;
pub mod tracking;

pub use cycle::{ControllerCycle, CycleSettings};
pub use mpc_planner::MpcPlanner;
pub use planner::{FeedforwardPlanner, PlanOutcome, PlanStatus, Planner};

/// A bad command-line flag or configuration value: the binaries exit with code 2
/// ([`crate::exit::BAD_INPUT`]).
#[derive(Debug)]
pub struct BadInput(pub String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// `msg` as a [`BadInput`] error (the binaries exit with code 2).
pub fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

/// A flag's value must be a finite positive number: else a [`BadInput`] naming the flag.
pub fn positive(flag: &str, v: f64) -> anyhow::Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(format!("{flag} must be a positive number, got {v}")))
    }
}

/// The run was stopped by SIGINT or SIGTERM after it had written what it had: the binaries exit
/// with code 130 ([`crate::exit::INTERRUPTED`]), as a shell does for a process killed by Ctrl-C.
#[derive(Debug)]
pub struct Interrupted(pub String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// A non-zero identifier for one run of a process (from the pid and the clock).
pub fn new_run_id() -> u32 {
    let t = clock::monotonic_ns();
    let mixed = (t ^ (t >> 29) ^ (u64::from(std::process::id()) << 7)) as u32;
    mixed.max(1)
}

/// Set in the environment of every process that [`launch`] starts: its launcher (the demo, the
/// soak, the system tests) reports the run, so the child does not announce itself.
pub const LAUNCHED_ENV: &str = "GPC_LAUNCHED";

/// One line on stderr saying what a process started to do, where, and whom it waits for, at
/// the default log level; nothing when a launcher started it ([`LAUNCHED_ENV`]).
pub fn announce(line: std::fmt::Arguments<'_>) {
    if std::env::var_os(LAUNCHED_ENV).is_none() {
        eprintln!("{line}");
    }
}

/// Logs of the processes go to stderr, filtered by `RUST_LOG` (default: warnings and errors),
/// coloured only when stderr is a terminal (a log file gets plain text).
pub fn init_logging() {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
}
