//! `controller`: the real-time receding-horizon controller process and the demo launcher.
//!
//! - `controller run` serves the plant on a channel until SIGTERM/SIGINT and writes its cycle
//!   statistics.
//! - `controller demo` starts `plant-sim` and `controller run` as two processes, prints a status
//!   line a second, and writes the summary JSON and an SVG plot.
//! - `controller soak` checks both processes over many plant runs; `controller campaign` runs
//!   the in-process Monte Carlo campaign (or one slice of it), `controller campaign-merge` joins
//!   the slices.

#[path = "controller/campaign.rs"]
mod campaign;
#[path = "controller/closed_loop.rs"]
mod closed_loop;
#[path = "controller/demo.rs"]
mod demo;
#[path = "controller/demo_plot.rs"]
mod demo_plot;
#[path = "controller/soak.rs"]
mod soak;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use controller::config::Config;
use controller::model::{Describe, Drivetrain, FromParameters, ModelKind};
use controller::mpc::Mode;
use controller::ocp::Setpoint;
use controller::output::check_and_lock;
use controller::runtime::launch::PlantDisturbance;
use controller::runtime::record::Recorder;
use controller::runtime::report::write_report;
use controller::runtime::rt::RtOptions;
use controller::runtime::serve::{
    serve, ControllerReport, ControllerRunReport, CycleRecord, ServeSettings, WakeMode,
};
use controller::runtime::signal::install_shutdown_handler;
use controller::runtime::{
    bad, new_run_id, positive, ControllerCycle, CycleSettings, MpcPlanner, Planner,
};
use shm_types::{ServiceNames, DEFAULT_CHANNEL};
use std::path::{Path, PathBuf};

/// Counts allocations, so that `controller.json` (and the soak) can show that the control cycle
/// allocates nothing of its own.
#[global_allocator]
static ALLOCATOR: controller::runtime::alloc_count::CountingAllocator =
    controller::runtime::alloc_count::CountingAllocator;

#[derive(Parser, Debug)]
#[command(
    name = "controller",
    version,
    about = "Real-time receding-horizon gPC controller for the drivetrain, over iceoryx2",
    after_help = "Exit codes: 0 success, 2 bad input (a flag, a config key, an output path that \
                  cannot be written or that a running job owns, a channel that already has a \
                  live process in the same role), 130 interrupted (SIGINT/SIGTERM/SIGHUP; \
                  demo, soak and campaign write what they have first), 1 other failure."
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Serve the plant on a channel until SIGTERM/SIGINT; write the cycle statistics JSON.
    #[command(allow_negative_numbers = true)]
    Run(RunArgs),
    /// Start plant-sim and `controller run` as two processes for the configured model (the
    /// drivetrain's start-up scenario by default, e.g. do-mpc's CSTR with
    /// `--config configs/cstr.toml`), print a status line a second, write the summary JSON and
    /// an SVG plot.
    #[command(allow_negative_numbers = true)]
    Demo(DemoArgs),
    /// Closed-loop Monte Carlo campaign in process (no IPC, faster than real time): robust MPC
    /// against nominal MPC and an energy-matched nominal MPC over rest angles drawn from the
    /// prior, for several control rates and torque bounds; tables, JSON and histograms.
    /// `--shard K/N` runs one of N slices of the draws.
    #[command(allow_negative_numbers = true)]
    Campaign(campaign::CampaignArgs),
    /// Join the JSON documents of a campaign's slices (`campaign --shard K/N`) into the one a
    /// single run over all draws writes (draws, summaries and criteria recomputed); refuses
    /// slices of different settings, overlapping or missing slices.
    CampaignMerge(campaign::MergeArgs),
    /// Soak both processes: one `controller run` serves a sequence of plant-sim runs (rest
    /// angles drawn from the prior, the reference restarting with each), then the run is checked
    /// (every state answered or counted, no duplicate or out-of-order command, deadline misses,
    /// tracking, memory); exit 1 if a check fails.
    #[command(allow_negative_numbers = true)]
    Soak(soak::SoakArgs),
    /// In-process closed loop of any model (`[plant] model`, e.g. configs/cstr.toml): the
    /// configured MPC against a plant whose true parameters `--set NAME=VALUE` gives, one
    /// control period per MPC interval; writes the trajectories and solve times as JSON.
    #[command(allow_negative_numbers = true)]
    ClosedLoop(closed_loop::ClosedLoopArgs),
}

/// The longest spin window around a due state, us.
const MAX_SPIN_US: f64 = 2000.0;

/// Settings shared by `run` and `demo` (the demo passes them on to `run`).
#[derive(Args, Debug, Clone)]
struct ControllerOpts {
    /// TOML configuration; default: the paper's.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Planning mode.
    #[arg(long, value_enum, default_value_t = Mode::Robust)]
    mode: Mode,
    /// Prefix of the iceoryx2 service names. Default: `drivetrain` for `run`; `demo` and
    /// `soak` take a channel of their own (`demo-<pid>`, `soak-<pid>`), so that concurrent runs
    /// never meet.
    #[arg(long, value_name = "NAME")]
    channel: Option<String>,
    /// Spin on the state subscriber instead of sleeping on the state event (lowest latency,
    /// burns a core; not for a loaded machine).
    #[arg(long)]
    busy_poll: bool,
    /// With event wake-ups, wake this long before the next state is due and poll for it
    /// until as long after (the due time learnt from the states' timestamps); the demo passes
    /// it to plant-sim too, which polls for the command that long after publishing a state.
    /// 0: sleep on the events alone.
    #[arg(long, default_value_t = 0.0, value_name = "US")]
    spin_us: f64,
    /// Time budget of one plan, microseconds; a later plan is replaced by the shifted previous
    /// plan and counted as a deadline miss.
    #[arg(long, default_value_t = 5000.0, value_name = "US")]
    budget_us: f64,
    /// States older than this when received are stale and rejected, ms.
    #[arg(long, default_value_t = 50.0, value_name = "MS")]
    max_state_age_ms: f64,
    /// Warn (and count) when no state arrives for this long, ms.
    #[arg(long, default_value_t = 500.0, value_name = "MS")]
    state_timeout_ms: f64,
    /// SCHED_FIFO priority for the controller (a warning if refused); the demo and the soak give
    /// it to plant-sim too.
    #[arg(long, value_name = "P")]
    rt_priority: Option<i32>,
    /// Pin the controller to this CPU (a warning if refused).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Lock the controller's memory with mlockall (a warning if refused).
    #[arg(long)]
    mlockall: bool,
}

#[derive(Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    opts: ControllerOpts,
    /// Where to write the statistics JSON (stdout without it).
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Record every cycle (plant time, state seq, cycle and solve time, status, estimate,
    /// the cycle's missed states, late plan and allocations) as CSV.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// Rows reserved (and touched) for the recording at start-up; cycles beyond are counted
    /// and dropped. Default: one hour at 100 Hz.
    #[arg(long, default_value_t = 360_000, value_name = "N")]
    record_rows: usize,
    /// Fault injection: hold every command until this long after its state arrived, ms (a
    /// slow controller; for tests of the plant's handling of late commands).
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    artificial_delay_ms: f64,
}

/// plant-sim's noise and mismatch options, passed through by `demo` and `soak` (plant-sim
/// checks them).
#[derive(clap::Args, Debug, Clone, Default)]
struct PlantDisturbanceArgs {
    /// Measurement noise on the angle plant-sim publishes (std, rad; off by default).
    #[arg(long, value_name = "STD")]
    angle_noise: Option<f64>,
    /// Measurement noise on the published speed (std, rad/s).
    #[arg(long, value_name = "STD")]
    speed_noise: Option<f64>,
    /// Process noise: a torque disturbance per plant step (std, N m). Not with
    /// --process-noise.
    #[arg(long, value_name = "STD")]
    torque_noise: Option<f64>,
    /// Process noise as the campaign's `--process-noise`: the speed's random walk, rad/s per
    /// sqrt(s), i.e. the torque disturbance J*Q/sqrt(h) per plant step h (J the plant's true
    /// inertia). Not with --torque-noise.
    #[arg(long, value_name = "Q")]
    process_noise: Option<f64>,
    /// Seed of plant-sim's noise.
    #[arg(long, value_name = "S")]
    noise_seed: Option<u64>,
    /// Model mismatch unknown to the controller: plant-sim's `--scale KEY=FACTOR` (repeatable).
    #[arg(long = "scale", value_name = "KEY=FACTOR")]
    scale: Vec<String>,
    /// Run the pair K times slower than real time (plant-sim's `--slow-down K`; at most
    /// 1000): the same plant steps and control periods in plant time, each K times longer on
    /// the wall clock, and the controller's --budget-us, --max-state-age-ms and
    /// --state-timeout-ms (given for real time) K times longer too. For a host or a model
    /// that cannot keep the real rate.
    #[arg(long, value_name = "K")]
    slow_down: Option<f64>,
}

impl PlantDisturbanceArgs {
    fn disturbance(&self) -> PlantDisturbance {
        PlantDisturbance {
            angle_noise: self.angle_noise,
            speed_noise: self.speed_noise,
            torque_noise: self.torque_noise,
            process_noise: self.process_noise,
            noise_seed: self.noise_seed,
            scale: self.scale.clone(),
        }
    }
}

#[derive(Args, Debug)]
struct DemoArgs {
    #[command(flatten)]
    opts: ControllerOpts,
    #[command(flatten)]
    plant: PlantDisturbanceArgs,
    /// Plant time to run, in the model's unit. Default: 20 s for the drivetrain; 50 control
    /// periods for any other model (the CSTR: 0.25 h, do-mpc's closed loop, in 0.5 s).
    #[arg(long, value_name = "T")]
    duration: Option<f64>,
    /// The drivetrain plant's true rest angle, rad.
    #[arg(long, value_name = "A", conflicts_with = "seed")]
    rest_angle: Option<f64>,
    /// Draw the plant's true parameters with this seed (plant-sim's --seed).
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// A true plant parameter, NAME=VALUE (repeatable; plant-sim's --set), e.g.
    /// `--set alpha=0.95 --set beta=0.9`.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// Summary JSON; the processes' own outputs go next to it (`<stem>.plant.json`,
    /// `<stem>.controller.json`, `<stem>.plant.csv`, `<stem>.controller.csv`).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// SVG plot of the closed loop.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

/// A line on stdout. A terminal that has gone (closed, which is what sent the SIGHUP) fails
/// the write (EIO): a launcher goes on to write its summary rather than panic.
fn say(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout(), "{line}");
}

impl ControllerOpts {
    /// The channel: `--channel`, else `drivetrain` (`controller run`'s default; `demo` and
    /// `soak` set their own first with [`ControllerOpts::default_channel`]).
    fn channel(&self) -> &str {
        self.channel.as_deref().unwrap_or(DEFAULT_CHANNEL)
    }

    /// These options with the wall-clock limits (budget, state age, state timeout) `k` times
    /// longer, for a pair run `k` times slower than real time (`None`: as they are).
    fn slowed(&self, k: Option<f64>) -> Self {
        let k = k.unwrap_or(1.0);
        Self {
            budget_us: self.budget_us * k,
            max_state_age_ms: self.max_state_age_ms * k,
            state_timeout_ms: self.state_timeout_ms * k,
            ..self.clone()
        }
    }

    /// Without `--channel`, a channel of this process's own: `<prefix>-<pid>`.
    fn default_channel(&mut self, prefix: &str) {
        self.channel
            .get_or_insert_with(|| format!("{prefix}-{}", std::process::id()));
    }

    /// `controller run` arguments that pass these options on, writing `out` and `record`,
    /// plus `extra`.
    fn run_args(&self, out: &Path, record: &Path, extra: &[String]) -> Vec<String> {
        let mut a: Vec<String> = vec![
            "run".into(),
            "--channel".into(),
            self.channel().to_string(),
            "--mode".into(),
            self.mode.name().into(),
            "--budget-us".into(),
            self.budget_us.to_string(),
            "--max-state-age-ms".into(),
            self.max_state_age_ms.to_string(),
            "--state-timeout-ms".into(),
            self.state_timeout_ms.to_string(),
            "--out".into(),
            out.display().to_string(),
            "--record".into(),
            record.display().to_string(),
        ];
        if let Some(c) = &self.config {
            a.extend(["--config".into(), c.display().to_string()]);
        }
        if self.busy_poll {
            a.push("--busy-poll".into());
        }
        if self.spin_us > 0.0 {
            a.extend(["--spin-us".into(), self.spin_us.to_string()]);
        }
        if let Some(p) = self.rt_priority {
            a.extend(["--rt-priority".into(), p.to_string()]);
        }
        if let Some(c) = self.cpu {
            a.extend(["--cpu".into(), c.to_string()]);
        }
        if self.mlockall {
            a.push("--mlockall".into());
        }
        a.extend(extra.iter().cloned());
        a
    }

    fn check(&self) -> Result<Config> {
        let cfg = Config::load(self.config.as_deref())?;
        if self.mode == Mode::Adaptive {
            cfg.require_drivetrain("--mode adaptive")?;
        }
        ServiceNames::new(self.channel()).map_err(|e| bad(e.to_string()))?;
        positive("--budget-us", self.budget_us)?;
        positive("--max-state-age-ms", self.max_state_age_ms)?;
        positive("--state-timeout-ms", self.state_timeout_ms)?;
        if !(self.spin_us.is_finite() && (0.0..=MAX_SPIN_US).contains(&self.spin_us)) {
            return Err(bad(format!(
                "--spin-us must lie in [0, {MAX_SPIN_US}] (a share of the 10 ms period), got {}",
                self.spin_us
            )));
        }
        Ok(cfg)
    }
}

/// The planner of each mode for the configured model: the receding-horizon gPC MPC of
/// `[mpc]`, against the configured uncertainty (robust) or the nominal parameters (nominal);
/// the drivetrain's tracks the ramp of eq. (29), any other model its `[mpc] setpoint`s. The
/// cycle is generic over the planner, so the hot path has no dynamic dispatch.
fn serve_mode(
    cfg: &Config,
    mode: Mode,
    cycle: CycleSettings,
    settings: &ServeSettings,
) -> Result<Served> {
    match cfg.model {
        ModelKind::Drivetrain => {
            let x0 = initial_state_of::<Drivetrain, 2, 1>(cfg);
            serve_with(MpcPlanner::from_config(cfg, mode)?, cycle, settings, &x0)
        }
        other => controller::with_model!(other, serve_setpoints, (cfg, mode, cycle, settings)),
    }
}

/// The configured initial state of model `M` (`[initial]`, else its rest state).
fn initial_state_of<M, const NX: usize, const NU: usize>(cfg: &Config) -> [f64; NX]
where
    M: Describe<NX, NU> + FromParameters,
{
    let p = cfg.parameter_vector();
    controller::setup::initial_state::<NX>(cfg).state(&M::from_parameters(&p), &p)
}

/// [`serve_mode`] for a model `M` that tracks setpoints.
fn serve_setpoints<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    cfg: &Config,
    mode: Mode,
    cycle: CycleSettings,
    settings: &ServeSettings,
) -> Result<Served>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let planner = MpcPlanner::<M, Setpoint<NX>, NX, NU, NW, NG>::for_model(cfg, mode)?;
    serve_with(
        planner,
        cycle,
        settings,
        &initial_state_of::<M, NX, NU>(cfg),
    )
}

type Served = (ControllerReport, Recorder<CycleRecord>);

/// Serves with `planner`, warmed up on the configured initial state `x0` first.
fn serve_with<P: Planner>(
    planner: P,
    cycle: CycleSettings,
    settings: &ServeSettings,
    x0: &[f64],
) -> Result<Served> {
    let mut cycle = ControllerCycle::new(planner, cycle);
    cycle.warm_up(x0);
    Ok(serve(cycle, settings)?)
}

fn run(a: RunArgs) -> Result<()> {
    let cfg = a.opts.check()?;
    if !(a.artificial_delay_ms.is_finite() && (0.0..=10_000.0).contains(&a.artificial_delay_ms)) {
        return Err(bad(format!(
            "--artificial-delay-ms must lie in [0, 10000], got {}",
            a.artificial_delay_ms
        )));
    }
    const MAX_ROWS: usize = 100_000_000;
    if a.record_rows > MAX_ROWS {
        let gb = (MAX_ROWS * std::mem::size_of::<CycleRecord>()) as f64 / 1e9;
        return Err(bad(format!(
            "--record-rows must be at most {MAX_ROWS} ({gb:.0} GB), got {}",
            a.record_rows
        )));
    }
    let _locks = check_and_lock([
        ("--out", a.out.as_deref()),
        ("--record", a.record.as_deref()),
    ])?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT/SIGHUP handler")?;
    let rt = RtOptions {
        priority: a.opts.rt_priority,
        cpu: a.opts.cpu,
        mlockall: a.opts.mlockall,
    }
    .apply();
    let cycle = CycleSettings {
        budget_ns: (a.opts.budget_us * 1e3) as u64,
        max_state_age_ns: (a.opts.max_state_age_ms * 1e6) as u64,
        run_id: new_run_id(),
    };
    let settings = ServeSettings {
        channel: a.opts.channel().to_string(),
        wake: if a.opts.busy_poll {
            WakeMode::BusyPoll
        } else {
            WakeMode::Event
        },
        state_timeout_ns: (a.opts.state_timeout_ms * 1e6) as u64,
        record_capacity: if a.record.is_some() { a.record_rows } else { 0 },
        max_runtime_ns: None,
        artificial_delay_ns: (a.artificial_delay_ms * 1e6) as u64,
        spin_ns: (a.opts.spin_us * 1e3) as u64,
    };
    tracing::debug!(?rt, "real-time set-up");
    let (report, recorder) = serve_mode(&cfg, a.opts.mode, cycle, &settings)?;
    if let Some(path) = &a.record {
        recorder
            .write_csv(path)
            .with_context(|| format!("writing the recording {}", path.display()))?;
    }
    let report = ControllerRunReport {
        mode: a.opts.mode,
        report,
    };
    match &a.out {
        Some(p) => write_report(p, &report)?,
        None => println!("{}", serde_json::to_string_pretty(&report)?),
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    controller::runtime::init_logging();
    let result = match cli.command {
        Cmd::Run(a) => run(a),
        Cmd::Demo(a) => demo::demo(a),
        Cmd::Soak(a) => soak::soak(a),
        Cmd::Campaign(a) => campaign::campaign(a),
        Cmd::CampaignMerge(a) => campaign::campaign_merge(a),
        Cmd::ClosedLoop(a) => closed_loop::closed_loop(a),
    };
    controller::exit::exit_on_error("controller", result);
}
