//! `controller`: the real-time receding-horizon controller process and the demo launcher.
//!
//! - `controller run` serves the plant on a channel until SIGTERM/SIGINT and writes its cycle
//!   statistics.
//! - `controller demo` starts `plant-sim` and `controller run` as two processes, prints a status
//!   line a second, and writes the summary JSON and an SVG plot.

#[path = "controller/campaign.rs"]
mod campaign;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use controller::config::Config;
use controller::runtime::clock::monotonic_ns;
use controller::runtime::ports::{create_node, latest_value_service, LatestSubscriber};
use controller::runtime::record::read_csv;
use controller::runtime::reference::ramp;
use controller::runtime::rt::RtOptions;
use controller::runtime::serve::{serve, ControllerReport, ServeSettings, WakeMode};
use controller::runtime::signal::{install_shutdown_handler, request_shutdown, shutdown_requested};
use controller::runtime::tracking::{tracking, Tracking};
use controller::runtime::{
    exit_code, new_run_id, BadInput, ControllerCycle, CycleSettings, MpcPlanner, Planner,
};
use iceoryx2::prelude::PortFactory as _;
use serde::Serialize;
use shm_types::{ControllerTelemetry, PlantState, PlantTelemetry, ServiceNames, DEFAULT_CHANNEL};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, ExitStatus, Stdio};
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "controller",
    version,
    about = "Real-time receding-horizon gPC controller for the drivetrain, over iceoryx2",
    after_help = "Exit codes: 0 success, 2 bad input, 1 other failure."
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
    /// Start plant-sim and `controller run` as two processes, run the start-up scenario, print a
    /// status line a second, write the summary JSON and an SVG plot.
    #[command(allow_negative_numbers = true)]
    Demo(DemoArgs),
    /// Closed-loop Monte Carlo campaign in process (no IPC, faster than real time): robust MPC
    /// against nominal MPC and an energy-matched nominal MPC over rest angles drawn from the
    /// prior, for several control rates and torque bounds; tables, JSON and histograms.
    Campaign(campaign::CampaignArgs),
}

/// Robust (uncertain rest angle) or nominal (theta0 = pi/2) planning.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
enum Mode {
    /// The robust gPC MPC over the rest-angle distribution.
    Robust,
    /// A deterministic MPC at the nominal rest angle.
    Nominal,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Robust => "robust",
            Mode::Nominal => "nominal",
        }
    }

    fn planning(self) -> controller::mpc::Mode {
        match self {
            Mode::Robust => controller::mpc::Mode::Robust,
            Mode::Nominal => controller::mpc::Mode::Nominal,
        }
    }
}

/// Settings shared by `run` and `demo` (the demo passes them on to `run`).
#[derive(Args, Debug, Clone)]
struct ControllerOpts {
    /// TOML configuration; default: the paper's.
    #[arg(long, value_name = "F")]
    config: Option<PathBuf>,
    /// Planning mode.
    #[arg(long, value_enum, default_value_t = Mode::Robust)]
    mode: Mode,
    /// Prefix of the iceoryx2 service names.
    #[arg(long, default_value = DEFAULT_CHANNEL, value_name = "NAME")]
    channel: String,
    /// Spin on the state subscriber instead of sleeping on the state event (lowest latency,
    /// burns a core; not for a loaded machine).
    #[arg(long)]
    busy_poll: bool,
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
    /// SCHED_FIFO priority for the controller (a warning if refused).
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
    /// Record every cycle (plant time, state seq, cycle and solve time, status) as CSV.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct DemoArgs {
    #[command(flatten)]
    opts: ControllerOpts,
    /// Plant time to run, seconds.
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    duration: f64,
    /// The plant's true rest angle, rad.
    #[arg(long, value_name = "A", conflicts_with = "seed")]
    rest_angle: Option<f64>,
    /// Draw the plant's rest angle from the configured distribution with this seed.
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Summary JSON; the processes' own outputs go next to it (`<stem>.plant.json`,
    /// `<stem>.controller.json`, `<stem>.plant.csv`, `<stem>.controller.csv`).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// SVG plot of the closed loop.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

fn positive(flag: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(format!("{flag} must be a positive number, got {v}")))
    }
}

impl ControllerOpts {
    fn check(&self) -> Result<Config> {
        let cfg = Config::load(self.config.as_deref())?;
        ServiceNames::new(&self.channel).map_err(|e| bad(e.to_string()))?;
        positive("--budget-us", self.budget_us)?;
        positive("--max-state-age-ms", self.max_state_age_ms)?;
        positive("--state-timeout-ms", self.state_timeout_ms)?;
        Ok(cfg)
    }
}

/// The planner of each mode: the receding-horizon gPC MPC of `[mpc]`, against the configured
/// uncertainty (robust) or the nominal parameters (nominal). The cycle is generic over the
/// planner, so the hot path has no dynamic dispatch.
fn serve_mode(
    cfg: &Config,
    mode: Mode,
    cycle: CycleSettings,
    settings: &ServeSettings,
) -> Result<Served> {
    let planner = MpcPlanner::from_config(cfg, mode.planning())?;
    serve_with(planner, cycle, settings)
}

type Served = (ControllerReport, controller::runtime::record::Recorder<6>);

fn serve_with<P: Planner>(
    planner: P,
    cycle: CycleSettings,
    settings: &ServeSettings,
) -> Result<Served> {
    Ok(serve(ControllerCycle::new(planner, cycle), settings)?)
}

/// `controller run`'s JSON.
#[derive(Serialize)]
struct RunReport<'a> {
    mode: &'static str,
    #[serde(flatten)]
    report: &'a ControllerReport,
}

fn run(a: RunArgs) -> Result<()> {
    let cfg = a.opts.check()?;
    install_shutdown_handler().context("installing the SIGTERM/SIGINT handler")?;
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
        channel: a.opts.channel.clone(),
        wake: if a.opts.busy_poll {
            WakeMode::BusyPoll
        } else {
            WakeMode::Event
        },
        state_timeout_ns: (a.opts.state_timeout_ms * 1e6) as u64,
        // One hour of 100 Hz cycles when recording.
        record_capacity: if a.record.is_some() { 360_000 } else { 0 },
        max_runtime_ns: None,
    };
    tracing::debug!(?rt, "real-time set-up");
    let (report, recorder) = serve_mode(&cfg, a.opts.mode, cycle, &settings)?;
    if let Some(path) = &a.record {
        recorder
            .write_csv(path)
            .with_context(|| format!("writing the recording {}", path.display()))?;
    }
    let json = serde_json::to_string_pretty(&RunReport {
        mode: a.opts.mode.name(),
        report: &report,
    })?;
    match &a.out {
        Some(p) => {
            std::fs::write(p, json + "\n").with_context(|| format!("writing {}", p.display()))?
        }
        None => println!("{json}"),
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------
// demo
// ------------------------------------------------------------------------------------------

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

/// The demo's summary JSON, keys as in DESIGN.md.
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

/// Kills a child on drop unless it was waited for.
struct Guard {
    name: &'static str,
    child: Option<Child>,
}

impl Guard {
    fn signal(&self, sig: i32) {
        if let Some(c) = &self.child {
            // SAFETY: plain syscall on our own child's pid.
            unsafe { libc::kill(c.id() as libc::pid_t, sig) };
        }
    }

    fn try_wait(&mut self) -> Result<Option<ExitStatus>> {
        match &mut self.child {
            Some(c) => Ok(c
                .try_wait()
                .with_context(|| format!("waiting for {}", self.name))?),
            None => Ok(None),
        }
    }

    /// SIGTERM, then wait up to `timeout`, then SIGKILL.
    fn stop(&mut self, timeout: Duration) -> Result<ExitStatus> {
        self.signal(libc::SIGTERM);
        let t0 = std::time::Instant::now();
        loop {
            if let Some(s) = self.try_wait()? {
                self.child = None;
                return Ok(s);
            }
            if t0.elapsed() > timeout {
                eprintln!(
                    "demo: {} did not stop within {timeout:?}; killing it",
                    self.name
                );
                self.signal(libc::SIGKILL);
                let s = self.child.take().map(|mut c| c.wait()).transpose()?;
                return s.ok_or_else(|| anyhow!("{} vanished", self.name));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn sibling_binary(name: &str) -> Result<PathBuf> {
    let me = std::env::current_exe().context("locating the controller executable")?;
    let dir = me.parent().ok_or_else(|| {
        anyhow!(
            "the controller executable {} has no directory",
            me.display()
        )
    })?;
    let path = dir.join(name);
    if !path.is_file() {
        bail!(
            "{name} not found at {}: the demo starts it from the directory of the controller \
             binary; build it with `cargo build --release -p plant-sim` (or `cargo build \
             --release --workspace`) using the same profile as this controller",
            path.display()
        );
    }
    Ok(path)
}

fn side_path(out: &Path, suffix: &str) -> PathBuf {
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
    out.with_file_name(format!("{stem}.{suffix}"))
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut cur = v;
    for p in path {
        cur = &cur[*p];
    }
    cur.as_f64().unwrap_or(f64::NAN)
}

fn count(v: &serde_json::Value, path: &[&str]) -> u64 {
    let mut cur = v;
    for p in path {
        cur = &cur[*p];
    }
    cur.as_u64().unwrap_or(0)
}

fn demo(a: DemoArgs) -> Result<()> {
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
    let controller_bin = std::env::current_exe().context("locating the controller executable")?;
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
    let subscribers_before = state_service.dynamic_config().number_of_subscribers();

    // The controller first, so that it hears the plant's first state.
    let o = &a.opts;
    let mut cargs: Vec<String> = vec![
        "run".into(),
        "--channel".into(),
        o.channel.clone(),
        "--mode".into(),
        o.mode.name().into(),
        "--budget-us".into(),
        o.budget_us.to_string(),
        "--max-state-age-ms".into(),
        o.max_state_age_ms.to_string(),
        "--state-timeout-ms".into(),
        o.state_timeout_ms.to_string(),
        "--out".into(),
        ctrl_json.display().to_string(),
        "--record".into(),
        ctrl_csv.display().to_string(),
    ];
    if let Some(c) = &o.config {
        cargs.extend(["--config".into(), c.display().to_string()]);
    }
    if o.busy_poll {
        cargs.push("--busy-poll".into());
    }
    if let Some(p) = o.rt_priority {
        cargs.extend(["--rt-priority".into(), p.to_string()]);
    }
    if let Some(c) = o.cpu {
        cargs.extend(["--cpu".into(), c.to_string()]);
    }
    if o.mlockall {
        cargs.push("--mlockall".into());
    }
    let mut ctrl = Guard {
        name: "controller run",
        child: Some(
            Proc::new(&controller_bin)
                .args(&cargs)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .with_context(|| format!("starting {}", controller_bin.display()))?,
        ),
    };
    let t0 = std::time::Instant::now();
    while state_service.dynamic_config().number_of_subscribers() <= subscribers_before {
        if let Some(s) = ctrl.try_wait()? {
            bail!("controller run exited before it was ready ({s})");
        }
        if shutdown_requested() {
            ctrl.stop(Duration::from_secs(5))?;
            bail!("interrupted while waiting for the controller");
        }
        if t0.elapsed() > Duration::from_secs(30) {
            bail!(
                "controller run did not subscribe to {} within 30 s",
                names.state
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }

    let mut pargs: Vec<String> = vec![
        "--channel".into(),
        o.channel.clone(),
        "--duration".into(),
        a.duration.to_string(),
        "--out".into(),
        plant_json.display().to_string(),
        "--record".into(),
        plant_csv.display().to_string(),
    ];
    if let Some(c) = &o.config {
        pargs.extend(["--config".into(), c.display().to_string()]);
    }
    if let Some(r) = a.rest_angle {
        pargs.extend(["--rest-angle".into(), r.to_string()]);
    }
    if let Some(s) = a.seed {
        pargs.extend(["--seed".into(), s.to_string()]);
    }
    let mut plant = Guard {
        name: "plant-sim",
        child: Some(
            Proc::new(&plant_bin)
                .args(&pargs)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .with_context(|| format!("starting {}", plant_bin.display()))?,
        ),
    };
    println!(
        "demo: {} mode, {} s on channel {:?} (plant-sim pid {}, controller pid {})",
        o.mode.name(),
        a.duration,
        o.channel,
        plant.child.as_ref().map_or(0, |c| c.id()),
        ctrl.child.as_ref().map_or(0, |c| c.id()),
    );

    // One status line a second until the plant finishes its duration.
    let mut next = monotonic_ns() + 1_000_000_000;
    let (mut pt, mut ct) = (PlantTelemetry::default(), ControllerTelemetry::default());
    let plant_status = loop {
        if let Some(s) = plant.try_wait()? {
            plant.child = None;
            break s;
        }
        if let Some(s) = ctrl.try_wait()? {
            ctrl.child = None;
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
        plot_run(plot, &samples, &torque, &cycles, &report)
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
    report: &DemoReport,
) -> Result<()> {
    use plotters::prelude::*;
    let t_end = samples.last().map_or(1.0, |s| s.0).max(1e-3);
    let root = SVGBackend::new(path, (1000, 1200)).into_drawing_area();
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
    let panels = root.split_evenly((4, 1));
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
    root.present().map_err(|e| anyhow!("{e:?}"))?;
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    controller::runtime::init_logging();
    let result = match cli.command {
        Cmd::Run(a) => run(a),
        Cmd::Demo(a) => demo(a),
        Cmd::Campaign(a) => campaign::campaign(a),
    };
    if let Err(e) = result {
        eprintln!("controller: error: {e:#}");
        std::process::exit(exit_code(&e));
    }
}
