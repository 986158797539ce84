//! Starting and stopping the processes: the one launcher of `controller demo`, `controller
//! soak` and the system tests. A [`ChildProcess`] is killed (with its process group, if it
//! leads one) when it is dropped unless it was reaped; [`start_controller`] waits until a new
//! `controller run` listens to the plant's states; [`PlantArgs`] builds a `plant-sim` command
//! line.

use super::plant_loop::{
    noise_spec, NoiseFlags, PlantFlags, PlantSetup, DEFAULT_PUBLISH_HZ, DEFAULT_RATE_HZ,
    DEFAULT_WATCHDOG_MS,
};
use super::ports::{channel_taken, latest_value_service, live_writer, Ipc, PortError};
use super::signal::shutdown_requested;
use super::{BadInput, Interrupted};
use crate::config::Config;
use crate::model::{Describe, FromParameters};
use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;
use shm_types::{Measurement, ServiceNames};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Where a child's standard output or error goes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Output {
    /// Discarded.
    Null,
    /// This process's own.
    Inherit,
    /// A file (created, or truncated).
    File(PathBuf),
}

impl Output {
    fn stdio(&self) -> Result<Stdio> {
        Ok(match self {
            Self::Null => Stdio::null(),
            Self::Inherit => Stdio::inherit(),
            Self::File(p) => Stdio::from(
                std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
            ),
        })
    }
}

/// How to start a child process.
#[derive(Clone, Debug)]
pub struct Spawn<'a> {
    /// Its name in messages.
    pub name: &'a str,
    /// The executable.
    pub program: &'a Path,
    /// Its arguments.
    pub args: &'a [String],
    /// Standard output (standard input is always closed).
    pub stdout: Output,
    /// Standard error.
    pub stderr: Output,
    /// Lead a new process group (as a shell starts a job), so that
    /// [`ChildProcess::signal_group`] is a terminal's Ctrl-C. Otherwise the child stays in
    /// this process's group, and a terminal's Ctrl-C reaches it too.
    pub own_group: bool,
}

impl<'a> Spawn<'a> {
    /// `program args` with standard output discarded and standard error inherited (the
    /// child's warnings reach the user), in this process's group.
    pub fn new(name: &'a str, program: &'a Path, args: &'a [String]) -> Self {
        Self {
            name,
            program,
            args,
            stdout: Output::Null,
            stderr: Output::Inherit,
            own_group: false,
        }
    }
}

/// Exit code of a child whose launcher died between the fork and the exec (it never runs).
pub const EXIT_ORPHANED: i32 = 125;

/// A child process, killed on drop unless it was reaped. It also dies (SIGTERM) when the
/// thread that spawned it ends, however it ends: a SIGKILLed launcher leaves no child behind.
#[derive(Debug)]
pub struct ChildProcess {
    name: String,
    child: Option<Child>,
    pid: u32,
    status: Option<ExitStatus>,
    own_group: bool,
}

impl ChildProcess {
    /// Starts the child.
    pub fn spawn(s: &Spawn) -> Result<Self> {
        use std::os::unix::process::CommandExt;
        let mut cmd = Proc::new(s.program);
        cmd.args(s.args)
            .env(super::LAUNCHED_ENV, "1")
            .stdin(Stdio::null())
            .stdout(s.stdout.stdio()?)
            .stderr(s.stderr.stdio()?);
        if s.own_group {
            cmd.process_group(0);
        }
        // The child dies with this process: SIGTERM to it when the thread that spawned it ends
        // (a SIGKILLed launcher included), so that it never runs on with parent 1. If this
        // process died before the child armed that, the parent is another already: leave.
        // SAFETY: getpid before the fork; between fork and exec only async-signal-safe calls
        // (prctl, getppid, _exit), no allocation.
        let launcher = unsafe { libc::getpid() };
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(
                    libc::PR_SET_PDEATHSIG,
                    libc::SIGTERM as libc::c_ulong,
                    0,
                    0,
                    0,
                ) != 0
                {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() != launcher {
                    libc::_exit(EXIT_ORPHANED);
                }
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", s.program.display()))?;
        Ok(Self {
            name: s.name.to_string(),
            pid: child.id(),
            child: Some(child),
            status: None,
            own_group: s.own_group,
        })
    }

    /// Its name in messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The process id (also after it exited).
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// Sends `sig` to the child, if it has not been reaped.
    pub fn signal(&self, sig: i32) {
        if self.child.is_some() {
            // SAFETY: plain syscall on our own child's pid, not yet reaped.
            unsafe { libc::kill(self.pid as libc::pid_t, sig) };
        }
    }

    /// Sends `sig` to the child's whole process group (it must lead one).
    pub fn signal_group(&self, sig: i32) {
        assert!(
            self.own_group,
            "{} does not lead a process group",
            self.name
        );
        if self.child.is_some() {
            // SAFETY: plain syscall on the group our own child leads.
            unsafe { libc::kill(-(self.pid as libc::pid_t), sig) };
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

    /// Waits up to `timeout` for the exit (polling every 10 ms); `None` if it has not come.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Result<Option<ExitStatus>> {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.try_wait()? {
                return Ok(Some(s));
            }
            if t0.elapsed() > timeout {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGKILL, then waits for the exit.
    pub fn kill(&mut self) -> Result<ExitStatus> {
        if let Some(s) = self.try_wait()? {
            return Ok(s);
        }
        self.signal(libc::SIGKILL);
        let status = match self.child.take() {
            Some(mut c) => c
                .wait()
                .with_context(|| format!("waiting for {}", self.name))?,
            None => return Err(anyhow!("{} vanished", self.name)),
        };
        self.status = Some(status);
        Ok(status)
    }

    /// SIGTERM, then waits up to `timeout`, then SIGKILL; the status at once if it has exited.
    pub fn stop(&mut self, timeout: Duration) -> Result<ExitStatus> {
        if let Some(s) = self.try_wait()? {
            return Ok(s);
        }
        self.signal(libc::SIGTERM);
        if let Some(s) = self.wait_timeout(timeout)? {
            return Ok(s);
        }
        eprintln!("{} did not stop within {timeout:?}; killing it", self.name);
        self.kill()
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            if self.own_group {
                // Its children too (a soak's controller and plant).
                // SAFETY: plain syscall on the group our own child leads.
                unsafe { libc::kill(-(self.pid as libc::pid_t), libc::SIGKILL) };
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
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

/// A binary next to this process's executable (`plant-sim`, or the controller itself).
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

/// Refuses (exit 2) a channel on which a plant-sim or a controller already runs, before a
/// launcher starts its own pair into it.
pub fn ensure_channel_free(node: &Node<Ipc>, names: &ServiceNames) -> Result<(), PortError> {
    if let Some(owner) = live_writer(node, &names.state)? {
        return Err(channel_taken("plant-sim", &names.state.name, &owner));
    }
    if let Some(owner) = live_writer(node, &names.command)? {
        return Err(channel_taken("controller", &names.command.name, &owner));
    }
    Ok(())
}

/// Whether a live iceoryx2 node of process `pid` subscribes to `service`. (A count of
/// subscribers would not do: a SIGKILLed controller's subscriber stays listed until a cleanup
/// removes it, which the new one's start-up does.)
pub fn subscribed_by(
    service: &publish_subscribe::PortFactory<Ipc, Measurement, ()>,
    pid: u32,
) -> bool {
    let mut nodes = Vec::new();
    service.dynamic_config().list_subscribers(|s| {
        nodes.push(s.node_id);
        CallbackProgression::Continue
    });
    let mut found = false;
    let _ = service.nodes(|state| {
        if !nodes.contains(state.node_id()) {
            return CallbackProgression::Continue;
        }
        if let NodeState::Alive(view) = &state {
            if view
                .details()
                .as_ref()
                .is_some_and(|d| d.process_id().value() as u32 == pid)
            {
                found = true;
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    found
}

/// Starts `controller run` (`spawn`) and waits up to `timeout` until it subscribes to the
/// plant's states on `channel`, so that it hears the plant's first state. A controller that
/// exits first is an error (bad input if it exited with 2); so is SIGINT/SIGTERM to this
/// process meanwhile ([`Interrupted`], after stopping the child).
pub fn start_controller(spawn: &Spawn, channel: &str, timeout: Duration) -> Result<ChildProcess> {
    let names = ServiceNames::new(channel).map_err(|e| BadInput(e.to_string()))?;
    let node = super::ports::create_node("launcher")?;
    let service = latest_value_service(&node, &names.state)?;
    let mut ctrl = ChildProcess::spawn(spawn)?;
    let t0 = Instant::now();
    while !subscribed_by(&service, ctrl.pid()) {
        if let Some(s) = ctrl.try_wait()? {
            let msg = format!("{} exited before it was ready ({s})", ctrl.name());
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
        if t0.elapsed() > timeout {
            bail!(
                "{} did not subscribe to the plant's states within {timeout:?}",
                ctrl.name()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(ctrl)
}

/// plant-sim's noise and mismatch flags as a launcher passes them on (checked with plant-sim's
/// own checks by [`PlantArgs::check`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlantDisturbance {
    /// `--angle-noise`.
    pub angle_noise: Option<f64>,
    /// `--speed-noise`.
    pub speed_noise: Option<f64>,
    /// `--torque-noise`.
    pub torque_noise: Option<f64>,
    /// `--process-noise` (the same disturbance as `--torque-noise`, as the speed's random walk).
    pub process_noise: Option<f64>,
    /// `--noise-seed`.
    pub noise_seed: Option<u64>,
    /// `--scale KEY=FACTOR`, repeated.
    pub scale: Vec<String>,
}

impl PlantDisturbance {
    /// Whether the plant is the exact model (no noise, no mismatch).
    pub fn is_none(&self) -> bool {
        self.args().is_empty()
    }

    /// The plant-sim arguments.
    pub fn args(&self) -> Vec<String> {
        let mut a = Vec::new();
        for (flag, v) in [
            ("--angle-noise", self.angle_noise),
            ("--speed-noise", self.speed_noise),
            ("--torque-noise", self.torque_noise),
            ("--process-noise", self.process_noise),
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
#[derive(Clone, Debug)]
pub struct PlantArgs<'a> {
    /// The channel.
    pub channel: &'a str,
    /// `--config`.
    pub config: Option<&'a Path>,
    /// Plant time, in the model's unit.
    pub duration: f64,
    /// `--rest-angle` (the drivetrain).
    pub rest_angle: Option<f64>,
    /// `--set NAME=VALUE`, repeated: true parameters of any model.
    pub set: &'a [String],
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--out`.
    pub out: &'a Path,
    /// `--record`.
    pub record: &'a Path,
    /// SCHED_FIFO priority.
    pub rt_priority: Option<i32>,
    /// `--mlockall`.
    pub mlockall: bool,
    /// Noise and mismatch.
    pub disturbance: &'a PlantDisturbance,
    /// `--hold-until-command`.
    pub hold_until_command: bool,
    /// `--slow-down K` (`None`: real time).
    pub slow_down: Option<f64>,
    /// `--spin-us` (`None`: plant-sim's default).
    pub spin_us: Option<f64>,
}

impl PlantArgs<'_> {
    /// The command line.
    pub fn args(&self) -> Vec<String> {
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
        for s in self.set {
            a.extend(["--set".into(), s.clone()]);
        }
        if let Some(p) = self.rt_priority {
            a.extend(["--rt-priority".into(), p.to_string()]);
        }
        if self.mlockall {
            a.push("--mlockall".into());
        }
        if self.hold_until_command {
            a.push("--hold-until-command".into());
        }
        if let Some(k) = self.slow_down {
            a.extend(["--slow-down".into(), k.to_string()]);
        }
        if let Some(us) = self.spin_us {
            a.extend(["--spin-us".into(), us.to_string()]);
        }
        a.extend(self.disturbance.args());
        a
    }

    /// Checks these settings against `cfg` (the configuration plant-sim loads from
    /// [`PlantArgs::config`]) with plant-sim's own checks ([`noise_spec`],
    /// [`PlantSetup::new`]: `--set`, `--scale`, `--seed`, `--rest-angle`, the noise flags, the
    /// channel), so that a launcher refuses a bad flag (exit 2, naming it) before it starts
    /// any process or writes any file.
    pub fn check(&self, cfg: &Config) -> Result<()> {
        crate::with_model!(cfg.model, check_plant, (cfg, self))
    }

    /// Starts `plant-sim` (at `program`) with these settings.
    pub fn start(&self, program: &Path) -> Result<ChildProcess> {
        ChildProcess::spawn(&Spawn::new("plant-sim", program, &self.args()))
    }
}

/// [`PlantArgs::check`] for model `M`: what plant-sim builds from these flags (and its own
/// defaults for the rest), then dropped.
fn check_plant<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    cfg: &Config,
    a: &PlantArgs,
) -> Result<()>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let d = a.disturbance;
    let noise = noise_spec::<M, NX, NU>(&NoiseFlags {
        angle_noise: d.angle_noise.unwrap_or(0.0),
        speed_noise: d.speed_noise.unwrap_or(0.0),
        torque_noise: d.torque_noise,
        process_noise: d.process_noise,
        noise_seed: d.noise_seed.unwrap_or(0),
        noise: &[],
        input_noise: &[],
    })?;
    PlantSetup::<M, NX, NU>::new(
        cfg,
        &PlantFlags {
            channel: a.channel,
            rest_angle: a.rest_angle,
            seed: a.seed,
            set: a.set,
            rate_hz: DEFAULT_RATE_HZ,
            publish_hz: DEFAULT_PUBLISH_HZ,
            time_scale: None,
            duration: Some(a.duration),
            watchdog_ms: DEFAULT_WATCHDOG_MS,
            torque_limit: None,
            noise,
            process_noise: d.process_noise.unwrap_or(0.0),
            scale: &d.scale,
            // Nothing is reserved for a recording here.
            record: false,
            hold_until_command: a.hold_until_command,
            slow_down: a.slow_down.unwrap_or(1.0),
            spin_us: a.spin_us.unwrap_or(0.0),
        },
    )?;
    Ok(())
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
