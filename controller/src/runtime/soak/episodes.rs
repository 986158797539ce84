//! The live part of the soak: the controller once, then a plant-sim per episode, with the
//! controller's resident memory sampled and a line per episode.

use super::plan::{EpisodePlant, SoakPlan};
use crate::config::Config;
use crate::model::ModelKind;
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
}

/// How the soak starts its processes.
#[derive(Clone, Debug)]
pub struct SoakProcesses<'a> {
    /// The channel.
    pub channel: &'a str,
    /// The controller executable and its `run` arguments (channel, mode, outputs...).
    pub controller: (&'a Path, &'a [String]),
    /// The plant-sim executable.
    pub plant: &'a Path,
}

/// Starts the controller, then the episodes one after the other, sampling the controller's
/// RSS every 250 ms, until all ran or SIGINT/SIGTERM (to the soak, or to its whole process
/// group as a terminal's Ctrl-C sends, which reaches the children too). The episode an
/// interruption cuts short is left out. `say` gets the progress lines.
pub fn run_episodes(
    plan: &SoakPlan,
    procs: &SoakProcesses,
    files: &SoakFiles,
    say: &mut dyn FnMut(String),
) -> Result<Live> {
    let (program, args) = procs.controller;
    let spawn = Spawn::new("controller run", program, args);
    let mut ctrl = start_controller(&spawn, procs.channel, Duration::from_secs(30))?;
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
    };
    for (i, truth) in plan.plants.iter().enumerate() {
        let (out, record) = (files.episode(i, "json"), files.episode(i, "csv"));
        let set = truth.set_args();
        let mut plant =
            episode_plant(plan, procs.channel, truth, &set, [&out, &record]).start(procs.plant)?;
        let status = watch_episode(&mut plant, &mut ctrl, &mut live, t0)?;
        // A plant that the group's SIGINT stopped exits 0 before the soak looks at its flag.
        live.interrupted |= shutdown_requested();
        if live.interrupted {
            say(format!(
                "soak: interrupted during episode {}; it is left out",
                i + 1
            ));
            break;
        }
        if !status.success() {
            bail!("plant-sim failed in episode {} ({status})", i + 1);
        }
        live.ran += 1;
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
    let cs = ctrl.stop(Duration::from_secs(30))?;
    if !cs.success() {
        bail!("controller run failed ({cs})");
    }
    live.wall_s = t0.elapsed().as_secs_f64();
    Ok(live)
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
    }
}

/// Waits for one episode's plant, sampling the controller's RSS; stops the plant on
/// SIGINT/SIGTERM (marking `live` interrupted).
fn watch_episode(
    plant: &mut ChildProcess,
    ctrl: &mut ChildProcess,
    live: &mut Live,
    t0: Instant,
) -> Result<std::process::ExitStatus> {
    loop {
        if shutdown_requested() {
            live.interrupted = true;
            return plant.stop(Duration::from_secs(10));
        }
        if let Some(s) = plant.try_wait()? {
            return Ok(s);
        }
        if let Some(s) = ctrl.try_wait()? {
            if shutdown_requested() {
                // The group's SIGINT reached it first: the branch above stops the plant.
                continue;
            }
            plant.stop(Duration::from_secs(10))?;
            bail!("controller run exited during the soak ({s})");
        }
        if let Some(k) = rss_kib(ctrl.pid()) {
            live.rss.push((t0.elapsed().as_secs_f64(), k));
        }
        std::thread::sleep(Duration::from_millis(250));
    }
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
