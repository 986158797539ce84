//! Process plumbing shared by `demo` and `soak`: starting `controller run` and `plant-sim` as
//! children, waiting until the controller listens, stopping them, reading their outputs.

use super::ControllerOpts;
use anyhow::{anyhow, bail, Context, Result};
use controller::runtime::ports::Ipc;
use controller::runtime::ports::{channel_taken, live_writer};
use controller::runtime::signal::shutdown_requested;
use controller::runtime::{BadInput, Interrupted};
use iceoryx2::prelude::Node;
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe;
use shm_types::{Command, PlantState, ServiceNames};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A child process, killed on drop unless it was waited for.
pub struct Guard {
    pub name: &'static str,
    pub child: Option<Child>,
    /// Its exit status, once reaped.
    status: Option<ExitStatus>,
}

impl Guard {
    /// Starts `program args` with stdin and stdout closed (stderr is inherited: the children's
    /// warnings reach the user). The child stays in this process's group, so a terminal's
    /// Ctrl-C reaches it too (and it exits cleanly with its outputs written).
    pub fn spawn(name: &'static str, program: &Path, args: &[String]) -> Result<Self> {
        let child = Proc::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {}", program.display()))?;
        Ok(Self {
            name,
            child: Some(child),
            status: None,
        })
    }

    /// The process id (0 once reaped).
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.id())
    }

    pub fn signal(&self, sig: i32) {
        if let Some(c) = &self.child {
            // SAFETY: plain syscall on our own child's pid, not yet reaped.
            unsafe { libc::kill(c.id() as libc::pid_t, sig) };
        }
    }

    /// The exit status if it has exited (reaped then; the status is kept).
    pub fn try_wait(&mut self) -> Result<Option<ExitStatus>> {
        if self.status.is_some() {
            return Ok(self.status);
        }
        let status = match &mut self.child {
            Some(c) => c
                .try_wait()
                .with_context(|| format!("waiting for {}", self.name))?,
            None => None,
        };
        if status.is_some() {
            self.child = None;
            self.status = status;
        }
        Ok(status)
    }

    /// SIGTERM, then wait up to `timeout`, then SIGKILL; the status at once if it has exited.
    pub fn stop(&mut self, timeout: Duration) -> Result<ExitStatus> {
        if let Some(s) = self.try_wait()? {
            return Ok(s);
        }
        self.signal(libc::SIGTERM);
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.try_wait()? {
                return Ok(s);
            }
            if t0.elapsed() > timeout {
                eprintln!(
                    "controller: {} did not stop within {timeout:?}; killing it",
                    self.name
                );
                self.signal(libc::SIGKILL);
                let s = self.child.take().map(|mut c| c.wait()).transpose()?;
                self.status = s;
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

/// A binary next to this one (`plant-sim`, or this controller itself).
pub fn sibling_binary(name: &str) -> Result<PathBuf> {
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
            "{name} not found at {}: the demo and the soak start it from the directory of the \
             controller binary; build it with `cargo build --release --workspace` using the same \
             profile as this controller",
            path.display()
        );
    }
    Ok(path)
}

/// `<stem>.<suffix>` next to `out`.
pub fn side_path(out: &Path, suffix: &str) -> PathBuf {
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
    out.with_file_name(format!("{stem}.{suffix}"))
}

pub fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// A number in a JSON document (NaN when absent).
pub fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut cur = v;
    for p in path {
        cur = &cur[*p];
    }
    cur.as_f64().unwrap_or(f64::NAN)
}

/// A count in a JSON document (0 when absent).
pub fn count(v: &serde_json::Value, path: &[&str]) -> u64 {
    let mut cur = v;
    for p in path {
        cur = &cur[*p];
    }
    cur.as_u64().unwrap_or(0)
}

/// `controller run` arguments that pass the shared options on, plus `extra`.
fn run_args(o: &ControllerOpts, out: &Path, record: &Path, extra: &[String]) -> Vec<String> {
    let mut a: Vec<String> = vec![
        "run".into(),
        "--channel".into(),
        o.channel().to_string(),
        "--mode".into(),
        o.mode.name().into(),
        "--budget-us".into(),
        o.budget_us.to_string(),
        "--max-state-age-ms".into(),
        o.max_state_age_ms.to_string(),
        "--state-timeout-ms".into(),
        o.state_timeout_ms.to_string(),
        "--out".into(),
        out.display().to_string(),
        "--record".into(),
        record.display().to_string(),
    ];
    if let Some(c) = &o.config {
        a.extend(["--config".into(), c.display().to_string()]);
    }
    if o.busy_poll {
        a.push("--busy-poll".into());
    }
    if let Some(p) = o.rt_priority {
        a.extend(["--rt-priority".into(), p.to_string()]);
    }
    if let Some(c) = o.cpu {
        a.extend(["--cpu".into(), c.to_string()]);
    }
    if o.mlockall {
        a.push("--mlockall".into());
    }
    a.extend(extra.iter().cloned());
    a
}

/// Refuses (exit 2) a channel on which a plant-sim or a controller already runs, before a
/// launcher starts its own pair into it.
pub fn ensure_channel_free(node: &Node<Ipc>, names: &ServiceNames) -> Result<()> {
    if let Some(owner) = live_writer::<PlantState>(node, &names.state)? {
        return Err(channel_taken("plant-sim", &names.state, &owner).into());
    }
    if let Some(owner) = live_writer::<Command>(node, &names.command)? {
        return Err(channel_taken("controller", &names.command, &owner).into());
    }
    Ok(())
}

/// A child's exit status as an error: exit code 2 (it refused its input, and said why on
/// stderr) is bad input here too.
pub fn child_failed(what: &str, s: ExitStatus) -> anyhow::Error {
    let msg = format!("{what} failed ({s})");
    if s.code() == Some(2) {
        BadInput(msg).into()
    } else {
        anyhow!(msg)
    }
}

/// Starts `controller run` and waits (up to 30 s) until it subscribes to the state service,
/// so that it hears the plant's first state.
pub fn start_controller(
    state_service: &publish_subscribe::PortFactory<Ipc, PlantState, ()>,
    o: &ControllerOpts,
    out: &Path,
    record: &Path,
    extra: &[String],
) -> Result<Guard> {
    let before = state_service.dynamic_config().number_of_subscribers();
    let me = std::env::current_exe().context("locating the controller executable")?;
    let mut ctrl = Guard::spawn("controller run", &me, &run_args(o, out, record, extra))?;
    let t0 = Instant::now();
    while state_service.dynamic_config().number_of_subscribers() <= before {
        if let Some(s) = ctrl.try_wait()? {
            let msg = format!("controller run exited before it was ready ({s})");
            return Err(if s.code() == Some(2) {
                BadInput(msg).into()
            } else {
                anyhow!(msg)
            });
        }
        if shutdown_requested() {
            ctrl.stop(Duration::from_secs(5))?;
            return Err(Interrupted("interrupted while waiting for the controller".into()).into());
        }
        if t0.elapsed() > Duration::from_secs(30) {
            bail!("controller run did not subscribe to the plant's states within 30 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(ctrl)
}

/// plant-sim's noise and mismatch options, passed through by `demo` and `soak` (plant-sim
/// checks them).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PlantDisturbance {
    /// Measurement noise on the angle plant-sim publishes (std, rad; off by default).
    #[arg(long, value_name = "STD")]
    pub angle_noise: Option<f64>,
    /// Measurement noise on the published speed (std, rad/s).
    #[arg(long, value_name = "STD")]
    pub speed_noise: Option<f64>,
    /// Process noise: a torque disturbance per plant step (std, N m).
    #[arg(long, value_name = "STD")]
    pub torque_noise: Option<f64>,
    /// Seed of plant-sim's noise.
    #[arg(long, value_name = "S")]
    pub noise_seed: Option<u64>,
    /// Model mismatch unknown to the controller: plant-sim's `--scale KEY=FACTOR` (repeatable).
    #[arg(long = "scale", value_name = "KEY=FACTOR")]
    pub scale: Vec<String>,
}

impl PlantDisturbance {
    /// The plant-sim arguments.
    pub fn args(&self) -> Vec<String> {
        let mut a = Vec::new();
        for (flag, v) in [
            ("--angle-noise", self.angle_noise),
            ("--speed-noise", self.speed_noise),
            ("--torque-noise", self.torque_noise),
        ] {
            if let Some(v) = v {
                a.extend([flag.to_string(), v.to_string()]);
            }
        }
        if let Some(s) = self.noise_seed {
            a.extend(["--noise-seed".into(), s.to_string()]);
        }
        for s in &self.scale {
            a.extend(["--scale".into(), s.clone()]);
        }
        a
    }
}

/// What one `plant-sim` run is asked to do.
pub struct PlantRun<'a> {
    pub channel: &'a str,
    pub config: Option<&'a Path>,
    pub duration: f64,
    pub rest_angle: Option<f64>,
    pub seed: Option<u64>,
    pub out: &'a Path,
    pub record: &'a Path,
    /// Passed on from the controller's options: SCHED_FIFO priority and mlockall.
    pub rt_priority: Option<i32>,
    pub mlockall: bool,
    /// Noise and mismatch.
    pub disturbance: &'a PlantDisturbance,
}

impl PlantRun<'_> {
    /// Starts `plant-sim` with these settings.
    pub fn start(&self, plant_bin: &Path) -> Result<Guard> {
        let mut a: Vec<String> = vec![
            "--channel".into(),
            self.channel.into(),
            "--duration".into(),
            self.duration.to_string(),
            "--out".into(),
            self.out.display().to_string(),
            "--record".into(),
            self.record.display().to_string(),
        ];
        if let Some(c) = self.config {
            a.extend(["--config".into(), c.display().to_string()]);
        }
        if let Some(r) = self.rest_angle {
            a.extend(["--rest-angle".into(), r.to_string()]);
        }
        if let Some(s) = self.seed {
            a.extend(["--seed".into(), s.to_string()]);
        }
        if let Some(p) = self.rt_priority {
            a.extend(["--rt-priority".into(), p.to_string()]);
        }
        if self.mlockall {
            a.push("--mlockall".into());
        }
        a.extend(self.disturbance.args());
        Guard::spawn("plant-sim", plant_bin, &a)
    }
}

/// Resident memory of a process, KiB (`VmRSS` in `/proc/<pid>/status`), if readable.
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}
