//! The chaos soak's live part: injects the scheduled faults into the running processes, one at
//! a time, and logs what it did ([`Injected`]). The soak calls [`ChaosRun::poll`] every few
//! milliseconds while an episode's plant runs.

use super::chaos::{ChaosSchedule, Fault, FaultKind, Injected, SETTLE_S};
use crate::runtime::launch::ChildProcess;
use crate::runtime::ports::{create_node, refuses_payload, refuses_publisher, LatestSubscriber};
use anyhow::Result;
use shm_types::{InputPlan, Measurement, PlantTelemetry, ServiceNames};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What an injection asks of the episode loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Effect {
    /// Nothing: the episode goes on.
    None,
    /// The episode's plant was killed: the episode ends here.
    PlantKilled,
}

/// The processes and files a fault may hit.
pub struct Targets<'a> {
    /// The controller (replaced by a new one after a kill).
    pub ctrl: &'a mut ChildProcess,
    /// The episode's plant.
    pub plant: &'a mut ChildProcess,
    /// The episode (index from 0) and the wall time its plant started, s.
    pub episode: (usize, f64),
    /// The episode's recording path.
    pub record: &'a Path,
    /// Starts a new controller (after a kill), ready on the channel.
    pub restart: &'a mut dyn FnMut() -> Result<ChildProcess>,
}

/// A fault still in force.
enum Active {
    /// A stopped process, to continue at `until_s`.
    Freeze {
        pid: u32,
        since: Instant,
        until_s: f64,
    },
    /// The hog's thread (it returns its CPU share).
    Hog {
        thread: JoinHandle<f64>,
        since: Instant,
    },
    /// The idle subscriber's ports, dropped at `until_s`.
    Idle {
        ports: Box<IdlePorts>,
        since: Instant,
        until_s: f64,
    },
    /// A directory where an episode's recording goes, removed when that episode has ended.
    Recording { path: PathBuf, episode: usize },
}

/// A subscriber to states and one to commands that never read.
struct IdlePorts {
    states: LatestSubscriber<Measurement>,
    commands: LatestSubscriber<InputPlan>,
    _node: iceoryx2::node::Node<crate::runtime::ports::Ipc>,
}

/// The live chaos: the schedule, the fault in force, the log.
pub struct ChaosRun {
    schedule: ChaosSchedule,
    next: Fault,
    active: Option<Active>,
    names: ServiceNames,
    /// Every injected fault, in order.
    pub log: Vec<Injected>,
    /// A plant kill waiting for the next plant's start (its log index and instant).
    pending_plant_restart: Option<(usize, Instant)>,
    /// Wall time of one episode, s.
    episode_wall_s: f64,
    /// The last episode a fault hit: one fault an episode, so that each outcome is read from
    /// a recording of its own.
    last_hit: Option<usize>,
    /// The plant's counters (four a second), for the periods it skipped during a fault.
    telemetry: LatestSubscriber<PlantTelemetry>,
    /// The plant's skipped periods at a freeze's or hog's start (its log index, the count),
    /// and when to read them again (wall s: after the fault, once the plant has published).
    overruns_from: Option<(usize, u64, Option<f64>)>,
    last_telemetry: PlantTelemetry,
    _node: iceoryx2::node::Node<crate::runtime::ports::Ipc>,
}

/// How long after a freeze or hog the plant's skipped periods are read again, s: its counters
/// come four times a second.
const TELEMETRY_LAG_S: f64 = 0.6;

/// Wall time a fault leaves after the episode's start, and before its end beyond the fault's
/// length, s: the plant is up before it, and the loop's recovery shows in the same recording.
pub const EPISODE_MARGINS_S: (f64, f64) = (0.5, 2.5);

/// The shortest episode a chaos soak accepts, wall s: room for the margins and a fault.
pub const MIN_CHAOS_EPISODE_S: f64 = 4.0;

impl ChaosRun {
    /// The faults of `seed` at `rate_per_min` on `channel`, the first after `warm_up_s` of
    /// wall time, in episodes of `episode_wall_s` (at least [`MIN_CHAOS_EPISODE_S`]).
    pub fn new(
        seed: u64,
        rate_per_min: f64,
        channel: &str,
        warm_up_s: f64,
        episode_wall_s: f64,
    ) -> Result<Self> {
        let mut schedule = ChaosSchedule::new(seed, rate_per_min);
        let next = schedule.next_after(warm_up_s);
        let names = ServiceNames::new(channel).map_err(|e| anyhow::anyhow!(e.0))?;
        let node = create_node("soak-chaos")?;
        let telemetry = LatestSubscriber::create(&node, &names.plant_telemetry)?;
        Ok(Self {
            schedule,
            next,
            active: None,
            names,
            log: Vec::new(),
            pending_plant_restart: None,
            episode_wall_s,
            last_hit: None,
            telemetry,
            overruns_from: None,
            last_telemetry: PlantTelemetry::default(),
            _node: node,
        })
    }

    /// Whether the due fault `f` may hit the episode that started at `start_s` now: the
    /// episode has no fault yet and room for it (else it waits for the next episode).
    fn fits(&self, f: &Fault, episode: usize, start_s: f64, now_s: f64) -> bool {
        let (after_start, before_end) = EPISODE_MARGINS_S;
        self.last_hit != Some(episode)
            && now_s - start_s >= after_start
            && now_s + f.length_s + before_end <= start_s + self.episode_wall_s
    }

    /// Ends a fault in force whose time is up, or injects the next one when due (`now_s`:
    /// wall time since the soak's start). A fault whose end needs the episode's end (the
    /// recording) waits for [`ChaosRun::episode_ended`].
    pub fn poll(&mut self, now_s: f64, t: &mut Targets) -> Result<Effect> {
        let latest = self.telemetry.take_latest();
        if let (Some((i, from, Some(at))), Some(now)) = (self.overruns_from, latest) {
            if now_s >= at {
                self.log[i].overruns = Some(now.overruns.saturating_sub(from));
                self.overruns_from = None;
            }
        }
        if let Some(tm) = latest {
            self.last_telemetry = tm;
        }
        if self.active.is_some() {
            self.end_if_due(now_s);
            return Ok(Effect::None);
        }
        if now_s < self.next.at_s {
            return Ok(Effect::None);
        }
        let (episode, start_s) = t.episode;
        // A fault longer than an episode allows is shortened to fit one.
        let (after_start, before_end) = EPISODE_MARGINS_S;
        let room = self.episode_wall_s - after_start - before_end;
        self.next.length_s = self.next.length_s.min(room);
        if !self.fits(&self.next, episode, start_s, now_s) {
            return Ok(Effect::None);
        }
        self.last_hit = Some(episode);
        let fault = self.next;
        let effect = self.inject(fault, now_s, t)?;
        if self.active.is_none() {
            self.schedule_after(now_s);
        }
        Ok(effect)
    }

    /// A new episode's plant started: completes a plant kill's restart time.
    pub fn plant_started(&mut self) {
        if let Some((i, since)) = self.pending_plant_restart.take() {
            self.log[i].restart_ms = Some(since.elapsed().as_secs_f64() * 1e3);
        }
    }

    /// Episode `i` has ended (its plant exited): a recording fault on it is lifted.
    pub fn episode_ended(&mut self, i: usize, now_s: f64) {
        if let Some(Active::Recording { path, episode }) = &self.active {
            if *episode == i {
                let _ = std::fs::remove_dir(path);
                self.active = None;
                self.schedule_after(now_s);
            }
        }
    }

    /// Lifts whatever is in force (the soak is ending or was interrupted): continues a stopped
    /// process, waits for the hog, drops the idle ports, removes the recording's blocker.
    pub fn finish(&mut self) {
        match self.active.take() {
            Some(Active::Recording { path, .. }) => {
                let _ = std::fs::remove_dir(path);
            }
            Some(other) => {
                self.active = Some(other);
                self.end_if_due(f64::INFINITY);
            }
            None => {}
        }
    }

    fn schedule_after(&mut self, end_s: f64) {
        self.next = self.schedule.next_after(end_s + SETTLE_S);
    }

    fn inject(&mut self, f: Fault, now_s: f64, t: &mut Targets) -> Result<Effect> {
        let mut log = Injected {
            kind: Some(f.kind),
            at_s: now_s,
            length_s: f.length_s,
            episode: t.episode.0,
            episode_start_s: t.episode.1,
            ..Injected::default()
        };
        let mut effect = Effect::None;
        if matches!(f.kind, FaultKind::PlantFreeze | FaultKind::CpuHog) {
            self.overruns_from = Some((self.log.len(), self.last_telemetry.overruns, None));
        }
        match f.kind {
            FaultKind::ControllerKill => {
                let since = Instant::now();
                let status = t.ctrl.kill()?;
                *t.ctrl = (t.restart)()?;
                let ms = since.elapsed().as_secs_f64() * 1e3;
                log.restart_ms = Some(ms);
                log.note = format!(
                    "killed ({status}); restarted as pid {}, subscribed after {ms:.0} ms",
                    t.ctrl.pid()
                );
            }
            FaultKind::PlantKill => {
                let status = t.plant.kill()?;
                self.pending_plant_restart = Some((self.log.len(), Instant::now()));
                log.note = format!("killed ({status})");
                effect = Effect::PlantKilled;
            }
            FaultKind::ControllerFreeze | FaultKind::PlantFreeze => {
                let pid = if f.kind == FaultKind::ControllerFreeze {
                    t.ctrl.pid()
                } else {
                    t.plant.pid()
                };
                signal(pid, libc::SIGSTOP);
                log.note = format!("SIGSTOP to pid {pid}");
                self.active = Some(Active::Freeze {
                    pid,
                    since: Instant::now(),
                    until_s: now_s + f.length_s,
                });
            }
            FaultKind::CpuHog => {
                let cpu = last_cpu(t.ctrl.pid());
                log.note = match cpu {
                    Some(c) => format!("a busy thread on CPU {c}, the controller's"),
                    None => "a busy thread (the controller's CPU unknown)".into(),
                };
                let length = Duration::from_secs_f64(f.length_s);
                self.active = Some(Active::Hog {
                    thread: std::thread::spawn(move || hog(cpu, length)),
                    since: Instant::now(),
                });
            }
            FaultKind::StrayWrongType => {
                let node = create_node("soak-stray")?;
                let refused = refuses_payload::<u64>(&node, &self.names.state.name)?;
                log.refused = Some(refused);
                log.note = if refused {
                    "opening the state service with a u64 payload was refused".into()
                } else {
                    "opening the state service with a u64 payload was NOT refused".into()
                };
            }
            FaultKind::StrayPublisher => {
                let node = create_node("soak-stray")?;
                let states = refuses_publisher(&node, &self.names.state)?;
                let commands = refuses_publisher(&node, &self.names.command)?;
                log.refused = Some(states && commands);
                log.note = format!(
                    "a publisher of states {}, of commands {}",
                    refusal(states),
                    refusal(commands)
                );
            }
            FaultKind::StrayIdleSubscriber => {
                let node = create_node("soak-stray")?;
                let ports = IdlePorts {
                    states: LatestSubscriber::create(&node, &self.names.state)?,
                    commands: LatestSubscriber::create(&node, &self.names.command)?,
                    _node: node,
                };
                log.note = "subscribed to states and commands, never reading".into();
                self.active = Some(Active::Idle {
                    ports: Box::new(ports),
                    since: Instant::now(),
                    until_s: now_s + f.length_s,
                });
            }
            FaultKind::RecordingUnwritable => {
                let path = t.record.to_path_buf();
                log.note = match std::fs::create_dir(&path) {
                    Ok(()) => format!("a directory at {}", path.display()),
                    Err(e) => format!("could not block {}: {e}", path.display()),
                };
                self.active = Some(Active::Recording {
                    path,
                    episode: t.episode.0,
                });
            }
        }
        self.log.push(log);
        Ok(effect)
    }

    fn end_if_due(&mut self, now_s: f64) {
        let Some(active) = self.active.take() else {
            return;
        };
        let last = self.log.len().saturating_sub(1);
        match active {
            Active::Freeze {
                pid,
                since,
                until_s,
            } if now_s >= until_s => {
                signal(pid, libc::SIGCONT);
                self.log[last].length_s = since.elapsed().as_secs_f64();
            }
            Active::Hog { thread, since } if thread.is_finished() || now_s.is_infinite() => {
                let share = thread.join().unwrap_or(f64::NAN);
                self.log[last].length_s = since.elapsed().as_secs_f64();
                self.log[last].cpu_share = Some(share);
                self.log[last]
                    .note
                    .push_str(&format!(" ({:.0}% of a CPU)", share * 100.0));
            }
            Active::Idle {
                mut ports,
                since,
                until_s,
            } if now_s >= until_s => {
                let waiting =
                    ports.states.take_latest().is_some() && ports.commands.take_latest().is_some();
                self.log[last].length_s = since.elapsed().as_secs_f64();
                self.log[last].samples_waiting = Some(waiting);
            }
            still => {
                self.active = Some(still);
                return;
            }
        }
        if let Some((i, from, None)) = self.overruns_from {
            self.overruns_from = Some((i, from, Some(now_s.min(1e300) + TELEMETRY_LAG_S)));
        }
        self.schedule_after(now_s.min(self.log[last].at_s + self.log[last].length_s));
    }
}

fn refusal(refused: bool) -> &'static str {
    if refused {
        "refused"
    } else {
        "NOT refused"
    }
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid of our own child.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

/// The CPU `pid` last ran on (`/proc/PID/stat`'s 39th field).
fn last_cpu(pid: u32) -> Option<usize> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after_name = &stat[stat.rfind(')')? + 1..];
    after_name.split_whitespace().nth(36)?.parse().ok()
}

/// Spins for `length` on `cpu` (if known); returns the thread's CPU time over `length`.
fn hog(cpu: Option<usize>, length: Duration) -> f64 {
    if let Some(cpu) = cpu {
        // SAFETY: a zeroed cpu_set_t with one bit set, for this thread (pid 0).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        }
    }
    let cpu0 = thread_cpu_s();
    let t0 = Instant::now();
    let mut x = 0u64;
    while t0.elapsed() < length {
        for _ in 0..10_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
    (thread_cpu_s() - cpu0) / t0.elapsed().as_secs_f64()
}

fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec.
    unsafe {
        libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_cpu_of_this_process_is_read() {
        let cpu = last_cpu(std::process::id()).expect("a CPU");
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert!(cpu < n.max(64), "{cpu}");
    }

    #[test]
    fn the_hog_uses_its_cpu() {
        let share = hog(last_cpu(std::process::id()), Duration::from_millis(200));
        assert!(share > 0.0 && share <= 1.05, "{share}");
    }
}
