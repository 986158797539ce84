//! The live part of the soak: the controller once, then a plant-sim per episode, with the
//! controller's resident memory sampled and a line per episode.

use super::chaos::{FaultKind, Injected};
use super::inject::{ChaosRun, Effect, Targets};
use super::plan::{EpisodePlant, SoakPlan};
use crate::config::Config;
use crate::model::ModelKind;
use crate::output::lock_path;
use crate::runtime::launch::{
    rss_kib, side_path, start_controller, ChildProcess, PlantArgs, Spawn,
};
use crate::runtime::plant_loop::PlantReport;
use crate::runtime::report::read_report;
use crate::runtime::signal::shutdown_requested;
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The soak's files next to its `--out`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SoakFiles {
    /// The episodes' folder (`<stem>.episodes/`).
    pub episodes: PathBuf,
    /// The controller's `controller.json`.
    pub ctrl_json: PathBuf,
    /// The controller's recording.
    pub ctrl_csv: PathBuf,
}

impl SoakFiles {
    /// The files next to `out`.
    pub fn next_to(out: &Path) -> Self {
        Self {
            episodes: side_path(out, "episodes"),
            ctrl_json: side_path(out, "controller.json"),
            ctrl_csv: side_path(out, "controller.csv"),
        }
    }

    /// The controller's `controller.json` and recording of its run `g` (from 0; a chaos soak
    /// starts a new run after each kill): `controller.json`, then `controller.2.json`...
    pub fn controller_run(&self, g: usize) -> (PathBuf, PathBuf) {
        if g == 0 {
            return (self.ctrl_json.clone(), self.ctrl_csv.clone());
        }
        let with = |p: &Path, ext: &str| p.with_extension(format!("{}.{ext}", g + 1));
        (with(&self.ctrl_json, "json"), with(&self.ctrl_csv, "csv"))
    }

    /// Episode `i`'s plant output with extension `ext` (`json` or `csv`).
    pub fn episode(&self, i: usize, ext: &str) -> PathBuf {
        self.episodes.join(format!("episode{:05}.{ext}", i + 1))
    }
}

/// What the live part of the soak leaves behind.
#[derive(Clone, Debug, PartialEq)]
pub struct Live {
    /// Complete episodes.
    pub ran: usize,
    /// The controller's RSS samples, `(wall s, KiB)`.
    pub rss: Vec<(f64, u64)>,
    /// Wall time at the end of the first episode (half the only one's), s.
    pub warm_up_s: f64,
    /// Wall time of the whole, s.
    pub wall_s: f64,
    /// SIGINT/SIGTERM cut it short.
    pub interrupted: bool,
    /// Wall time of each episode's plant start, s.
    pub episode_starts: Vec<f64>,
    /// Episodes whose plant a chaos fault killed (no report, no recording).
    pub killed: Vec<usize>,
    /// Wall time of each controller run's start, s (more than one after chaos kills).
    pub controller_starts: Vec<f64>,
    /// The chaos soak's faults as injected.
    pub chaos: Vec<Injected>,
}

/// How the soak starts its processes.
#[derive(Clone, Copy)]
pub struct SoakProcesses<'a> {
    /// The channel.
    pub channel: &'a str,
    /// The controller executable and the `run` arguments (channel, mode, outputs...) of its
    /// run `g` (from 0; a chaos soak restarts it after each kill).
    pub controller: (&'a Path, &'a dyn Fn(usize) -> Vec<String>),
    /// The plant-sim executable.
    pub plant: &'a Path,
}

/// Starts the controller, then the episodes one after the other, sampling the controller's
/// RSS every 250 ms, until all ran or SIGINT/SIGTERM (to the soak, or to its whole process
/// group as a terminal's Ctrl-C sends, which reaches the children too). The episode an
/// interruption cuts short is left out. With `plan.chaos`, faults are injected meanwhile
/// ([`ChaosRun`]). `say` gets the progress lines.
pub fn run_episodes(
    plan: &SoakPlan,
    procs: &SoakProcesses,
    files: &SoakFiles,
    say: &mut dyn FnMut(String),
) -> Result<Live> {
    let (program, args_of) = procs.controller;
    let start = |g: usize| -> Result<ChildProcess> {
        let args = args_of(g);
        let spawn = Spawn::new("controller run", program, &args);
        start_controller(&spawn, procs.channel, Duration::from_secs(30))
    };
    let mut ctrl = start(0)?;
    let n = plan.plants.len();
    say(format!(
        "soak: {} mode, {n} episodes of {} s on channel {:?} (controller pid {})",
        plan.mode.name(),
        plan.episode,
        procs.channel,
        ctrl.pid()
    ));
    let t0 = Instant::now();
    let mut live = Live {
        ran: 0,
        rss: Vec::new(),
        warm_up_s: f64::NAN,
        wall_s: 0.0,
        interrupted: false,
        episode_starts: Vec::new(),
        killed: Vec::new(),
        controller_starts: vec![0.0],
        chaos: Vec::new(),
    };
    let mut chaos = match plan.chaos {
        Some(c) => {
            say(format!(
                "soak: chaos seed {}, {} faults a minute",
                c.seed, c.rate_per_min
            ));
            Some(ChaosRun::new(
                c.seed,
                c.rate_per_min,
                procs.channel,
                CHAOS_WARM_UP_S,
                plan.episode_wall_s(),
            )?)
        }
        None => None,
    };
    let mut generation = 0;
    let result = (|| -> Result<()> {
        for (i, truth) in plan.plants.iter().enumerate() {
            let (out, record) = (files.episode(i, "json"), files.episode(i, "csv"));
            let set = truth.set_args();
            let mut plant = episode_plant(plan, procs.channel, truth, &set, [&out, &record])
                .start(procs.plant)?;
            live.episode_starts.push(t0.elapsed().as_secs_f64());
            if let Some(c) = chaos.as_mut() {
                c.plant_started();
            }
            let mut restart = || {
                // The killed run's output locks outlive it.
                let (json, csv) = files.controller_run(generation);
                for p in [&json, &csv] {
                    let _ = std::fs::remove_file(lock_path(p));
                }
                generation += 1;
                start(generation)
            };
            let mut watch = Watch {
                plant: &mut plant,
                ctrl: &mut ctrl,
                chaos: chaos.as_mut(),
                episode: i,
                record: &record,
                restart: &mut restart,
                say: &mut *say,
            };
            let ended = watch.run(&mut live, t0)?;
            if let Some(c) = chaos.as_mut() {
                c.episode_ended(i, t0.elapsed().as_secs_f64());
                live.chaos.clone_from(&c.log);
            }
            // A plant that the group's SIGINT stopped exits 0 before the soak looks at its flag.
            live.interrupted |= shutdown_requested();
            if live.interrupted {
                say(format!(
                    "soak: interrupted during episode {}; it is left out",
                    i + 1
                ));
                return Ok(());
            }
            live.ran += 1;
            match ended {
                Ended::Killed => {
                    live.killed.push(i);
                    // Its output locks outlive it.
                    for p in [&out, &record] {
                        let _ = std::fs::remove_file(lock_path(p));
                    }
                    say(format!(
                        "soak: episode {:>5}/{n}  plant killed (chaos)",
                        i + 1
                    ));
                    continue;
                }
                Ended::Exited(status) if !status.success() && !recording_blocked(&live, i) => {
                    bail!("plant-sim failed in episode {} ({status})", i + 1);
                }
                Ended::Exited(_) => {}
            }
            if i == 0 || n == 1 {
                live.warm_up_s = t0.elapsed().as_secs_f64() * if n == 1 { 0.5 } else { 1.0 };
            }
            say(episode_line(
                i,
                n,
                &plant_words(&plan.cfg, truth, &out),
                &out,
                &live.rss,
                t0.elapsed().as_secs_f64(),
            ));
        }
        Ok(())
    })();
    if let Some(c) = chaos.as_mut() {
        c.finish();
        live.chaos.clone_from(&c.log);
    }
    result?;
    live.controller_starts = controller_starts(&live.chaos);
    let cs = ctrl.stop(Duration::from_secs(30))?;
    if !cs.success() {
        bail!("controller run failed ({cs})");
    }
    live.wall_s = t0.elapsed().as_secs_f64();
    Ok(live)
}

/// Wall time before the first fault, s: the loop and the controller's memory settle first.
pub const CHAOS_WARM_UP_S: f64 = 5.0;

/// The controller runs' start times: 0, then the end of each kill's restart.
fn controller_starts(log: &[Injected]) -> Vec<f64> {
    std::iter::once(0.0)
        .chain(
            log.iter()
                .filter(|f| f.kind == Some(FaultKind::ControllerKill))
                .map(|f| f.at_s + f.restart_ms.unwrap_or(0.0) * 1e-3),
        )
        .collect()
}

/// A chaos fault blocked episode `i`'s recording (its plant then exits 1 with its report).
fn recording_blocked(live: &Live, i: usize) -> bool {
    live.chaos
        .iter()
        .any(|f| f.episode == i && f.kind == Some(FaultKind::RecordingUnwritable))
}

/// The plant-sim run of one episode: its plant `truth` (`set`: its `--set` values), its
/// outputs `[json, csv]`.
pub(super) fn episode_plant<'a>(
    plan: &'a SoakPlan,
    channel: &'a str,
    truth: &EpisodePlant,
    set: &'a [String],
    outputs: [&'a Path; 2],
) -> PlantArgs<'a> {
    PlantArgs {
        channel,
        config: plan.config_path.as_deref(),
        duration: plan.episode,
        rest_angle: truth.rest_angle(),
        seed: None,
        set,
        out: outputs[0],
        record: outputs[1],
        rt_priority: plan.rt_priority,
        mlockall: plan.mlockall,
        disturbance: &plan.disturbance,
        // As in the demo: a model whose initial state is not at rest under the safe input
        // waits for the first plan (the drivetrain is at rest under torque 0).
        hold_until_command: plan.cfg.model != ModelKind::Drivetrain,
        slow_down: plan.slow_down,
        spin_us: None,
    }
}

/// How an episode's plant ended.
enum Ended {
    /// It exited by itself (or was stopped for an interruption).
    Exited(std::process::ExitStatus),
    /// A chaos fault killed it.
    Killed,
}

/// One episode's watch: the plant, the controller, the chaos.
struct Watch<'a> {
    plant: &'a mut ChildProcess,
    ctrl: &'a mut ChildProcess,
    chaos: Option<&'a mut ChaosRun>,
    episode: usize,
    record: &'a Path,
    restart: &'a mut dyn FnMut() -> Result<ChildProcess>,
    /// The progress lines (a line per injected fault).
    say: &'a mut dyn FnMut(String),
}

/// How often the chaos soak looks at its faults; the plain soak only samples the RSS.
const CHAOS_TICK: Duration = Duration::from_millis(5);
const RSS_EVERY: Duration = Duration::from_millis(250);

impl Watch<'_> {
    /// Waits for the episode's plant, sampling the controller's RSS and injecting the due
    /// faults; stops the plant on SIGINT/SIGTERM (marking `live` interrupted).
    fn run(&mut self, live: &mut Live, t0: Instant) -> Result<Ended> {
        let start_s = live.episode_starts.last().copied().unwrap_or(0.0);
        let mut last_rss: Option<Instant> = None;
        loop {
            if shutdown_requested() {
                live.interrupted = true;
                // A frozen plant must run again to stop.
                if let Some(chaos) = self.chaos.as_deref_mut() {
                    chaos.finish();
                }
                return Ok(Ended::Exited(self.plant.stop(Duration::from_secs(10))?));
            }
            if let Some(s) = self.plant.try_wait()? {
                return Ok(Ended::Exited(s));
            }
            if let Some(s) = self.ctrl.try_wait()? {
                if shutdown_requested() {
                    // The group's SIGINT reached it first: the branch above stops the plant.
                    continue;
                }
                self.plant.stop(Duration::from_secs(10))?;
                bail!("controller run exited during the soak ({s})");
            }
            if let Some(chaos) = self.chaos.as_deref_mut() {
                let mut targets = Targets {
                    ctrl: self.ctrl,
                    plant: self.plant,
                    episode: (self.episode, start_s),
                    record: self.record,
                    restart: self.restart,
                };
                let logged = chaos.log.len();
                let effect = chaos.poll(t0.elapsed().as_secs_f64(), &mut targets)?;
                if let Some(f) = chaos.log.get(logged) {
                    (self.say)(fault_line(f));
                }
                if effect == Effect::PlantKilled {
                    return Ok(Ended::Killed);
                }
            }
            if last_rss.is_none_or(|t| t.elapsed() >= RSS_EVERY) {
                last_rss = Some(Instant::now());
                if let Some(k) = rss_kib(self.ctrl.pid()) {
                    live.rss.push((t0.elapsed().as_secs_f64(), k));
                }
            }
            std::thread::sleep(if self.chaos.is_some() {
                CHAOS_TICK
            } else {
                RSS_EVERY
            });
        }
    }
}

/// The progress line of an injected fault.
fn fault_line(f: &Injected) -> String {
    format!(
        "soak: fault {} at {:.1} s in episode {}{}: {}",
        f.kind.map_or("?", FaultKind::name),
        f.at_s,
        f.episode + 1,
        if f.length_s > 0.0 {
            format!(" for {:.0} ms", f.length_s * 1e3)
        } else {
            String::new()
        },
        f.note
    )
}

/// An episode's plant in words for its progress line: the drivetrain's rest angle and final
/// angle, or any other model's drawn parameters and final state.
fn plant_words(cfg: &Config, truth: &EpisodePlant, out: &Path) -> String {
    let p: Option<PlantReport> = read_report(out).ok();
    match truth {
        EpisodePlant::RestAngle(angle) => format!(
            "rest angle {angle:.3}  final angle {:6.2}",
            p.as_ref().map_or(f64::NAN, |p| p.final_angle)
        ),
        EpisodePlant::Parameters(values) => {
            let drawn: Vec<String> = values.iter().map(|(n, v)| format!("{n} {v:.4}")).collect();
            let finals: Vec<String> = cfg
                .model
                .state_names()
                .iter()
                .zip(p.iter().flat_map(|p| p.final_state.iter()))
                .map(|(n, v)| format!("{n} {v:.4}"))
                .collect();
            format!("{}  final {}", drawn.join(" "), finals.join(" "))
        }
    }
}

fn episode_line(
    i: usize,
    n: usize,
    plant: &str,
    out: &Path,
    rss: &[(f64, u64)],
    wall: f64,
) -> String {
    let p: Option<PlantReport> = read_report(out).ok();
    let field = |f: fn(&PlantReport) -> u64| p.as_ref().map_or(0, f);
    format!(
        "soak: episode {:>5}/{n}  wall {:7.1} s  {plant}  commands {}/{}  overruns {}  \
         watchdog {}  controller RSS {} KiB",
        i + 1,
        wall,
        field(|p| p.commands_received),
        field(|p| p.states_published),
        field(|p| p.overruns),
        field(|p| p.watchdog_events),
        rss.last().map_or(0, |r| r.1),
    )
}
