//! The soak: one `controller run` serves a sequence of `plant-sim` runs (episodes), each with
//! a plant drawn from the prior (the drivetrain's rest angle, or every uncertain parameter of
//! any other model) and its clock restarting at t = 0; afterwards the recordings are checked
//! and every episode is compared with the exact in-process closed loop of the same plant.
//!
//! - [`SoakPlan::new`] checks the settings and draws the episodes' plants;
//! - [`run_episodes`] runs the processes (the controller once, a plant per episode) through
//!   [`super::launch`], sampling the controller's resident memory;
//! - [`analyse`] reads the recordings back and makes the [`SoakReport`] (`soak.json`) with its
//!   twelve [`Check`]s.
//!
//! The checks themselves are pure functions over the controller's per-cycle recording and the
//! plant's per-state recordings, so that each is testable on its own.

use super::launch::{
    rss_kib, side_path, start_controller, ChildProcess, PlantArgs, PlantDisturbance, Spawn,
};
use super::plant_loop::{PlantRecord, PlantReport};
use super::record::read_records;
use super::reference::ramp;
use super::report::{f64_or_nan, read_report};
use super::serve::{ControllerRunReport, CycleRecord};
use super::signal::shutdown_requested;
use super::stats::Percentiles;
use super::tracking::tracking;
use super::BadInput;
use crate::config::{Config, QpKind};
use crate::model::ModelKind;
use crate::mpc::campaign::{draw_parameters, draw_rest_angles, ROTATION_THRESHOLD};
use crate::mpc::{closed_loop, model_loop_at, ClosedLoopSpec, Mode, ModelLoopResult};
use crate::noise::NoiseSpec;
use crate::progress::Progress;
use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The plant's integration and publication rates (plant-sim's defaults, which the soak uses).
pub const PLANT_HZ: f64 = 1000.0;
/// States per second.
pub const PUBLISH_HZ: f64 = 100.0;

/// How the controller answered one plant run's states, from its per-cycle recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeqAccount {
    /// States the plant published in this run.
    pub published: u64,
    /// States the controller answered (a command went out).
    pub answered: u64,
    /// States skipped before the first answered one and between two answered ones: the
    /// controller counts these as missed.
    pub gaps: u64,
    /// States after the last answered one (never seen, never counted).
    pub tail_unaccounted: u64,
    /// Answered states whose seq was not above the previous answered one (a duplicate or an
    /// out-of-order answer: must be 0).
    pub not_increasing: u64,
}

impl SeqAccount {
    /// Every published state was answered or counted as missed.
    pub fn complete(&self) -> bool {
        self.tail_unaccounted == 0
            && self.not_increasing == 0
            && self.answered + self.gaps == self.published
    }
}

/// Accounts the states of one plant run: `answered` are the state seqs of that run in the order
/// the controller answered them, `published` how many states the plant published (seqs
/// `1..=published`).
pub fn account_states(answered: impl IntoIterator<Item = u64>, published: u64) -> SeqAccount {
    let mut acc = SeqAccount {
        published,
        ..SeqAccount::default()
    };
    let mut last: Option<u64> = None;
    for seq in answered {
        match last {
            None => acc.gaps += seq.saturating_sub(1),
            Some(prev) if seq <= prev => {
                acc.not_increasing += 1;
                continue;
            }
            Some(prev) => acc.gaps += seq - prev - 1,
        }
        acc.answered += 1;
        last = Some(seq);
    }
    acc.tail_unaccounted = match last {
        Some(l) => published.saturating_sub(l),
        None => published,
    };
    acc
}

/// One plant run as the controller saw it, from the rows of its per-cycle recording
/// ([`CycleRecord`]) with that run's id.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ControllerRun {
    /// The answered state seqs, in the order answered.
    pub answered: Vec<u64>,
    /// States the controller counted as missed (its own counter, per cycle).
    pub missed: u64,
    /// Plans over budget.
    pub late: u64,
    /// The most allocations of one cycle proper (NaN if not counted).
    pub cycle_allocations_max: f64,
    /// Publications that allocated more than one (iceoryx2's loan).
    pub publish_over_one: u64,
}

impl ControllerRun {
    /// Cycles answered in this run.
    pub fn cycles(&self) -> u64 {
        self.answered.len() as u64
    }
}

/// Splits a controller recording by plant run id.
pub fn controller_runs(rows: &[CycleRecord]) -> HashMap<u32, ControllerRun> {
    let mut by_run: HashMap<u32, ControllerRun> = HashMap::new();
    for r in rows {
        let e = by_run.entry(r.plant_run).or_default();
        e.answered.push(r.state_seq);
        e.missed += r.states_missed;
        e.late += r.plan_late;
        // NaN (not counted) wins over any count, so that a missing count cannot pass.
        e.cycle_allocations_max =
            if r.cycle_allocations.is_nan() || e.cycle_allocations_max.is_nan() {
                f64::NAN
            } else {
                e.cycle_allocations_max.max(r.cycle_allocations)
            };
        e.publish_over_one += u64::from(r.publish_allocations > 1.0);
    }
    by_run
}

/// How many times the command a plant held went back to an older one (seq decreasing): an
/// out-of-order or duplicate command applied. Seq 0 (no command yet) is skipped.
pub fn held_command_regressions(held: impl IntoIterator<Item = u64>) -> u64 {
    let mut last = 0;
    let mut regressions = 0;
    for seq in held.into_iter().filter(|&s| s != 0) {
        if seq < last {
            regressions += 1;
        } else {
            last = seq;
        }
    }
    regressions
}

/// Largest `|angle - reference(t)|` over the samples `(t, angle)` with `t >= settle`; 0 if none.
pub fn max_error_after(
    samples: impl IntoIterator<Item = (f64, f64)>,
    settle: f64,
    reference: impl Fn(f64) -> f64,
) -> f64 {
    samples
        .into_iter()
        .filter(|(t, _)| *t >= settle)
        .map(|(t, a)| (a - reference(t)).abs())
        .fold(0.0, f64::max)
}

/// Resident memory over a soak.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RssFigures {
    /// RSS at the end of the warm-up, KiB.
    pub after_warm_up_kib: u64,
    /// The last sample, KiB.
    pub end_kib: u64,
    /// The largest sample after the warm-up, KiB.
    pub max_kib: u64,
    /// `max_kib - after_warm_up_kib`.
    pub growth_kib: u64,
    /// Samples taken after the warm-up.
    pub samples: usize,
}

/// RSS figures from samples `(time, KiB)`: the first sample at or after `warm_up` is the
/// baseline.
pub fn rss_figures(samples: &[(f64, u64)], warm_up: f64) -> Option<RssFigures> {
    let after: Vec<u64> = samples
        .iter()
        .filter(|(t, _)| *t >= warm_up)
        .map(|s| s.1)
        .collect();
    let (&base, &end) = (after.first()?, after.last()?);
    let max = after.iter().copied().max().unwrap_or(base);
    Some(RssFigures {
        after_warm_up_kib: base,
        end_kib: end,
        max_kib: max,
        growth_kib: max.saturating_sub(base),
        samples: after.len(),
    })
}

/// One named check of a soak with its measured value and limit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// Short name.
    pub name: String,
    /// Whether it held.
    pub passed: bool,
    /// The measured value (`null` in JSON when not a number).
    #[serde(deserialize_with = "f64_or_nan")]
    pub value: f64,
    /// The limit it was held to (`null` in JSON when infinite: not checked).
    #[serde(deserialize_with = "f64_or_nan")]
    pub limit: f64,
    /// What it means.
    pub detail: String,
}

impl Check {
    /// A check that `value <= limit`.
    pub fn at_most(name: &str, value: f64, limit: f64, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            passed: value <= limit,
            value,
            limit,
            detail: detail.into(),
        }
    }

    /// A check that is not judged (it passes): `value` for the record, why in `detail`.
    pub fn not_judged(name: &str, value: f64, limit: f64, detail: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            passed: true,
            value,
            limit,
            detail: detail.into(),
        }
    }
}

/// One episode's figures. The drivetrain's keys (`rest_angle`, `rms_angle`,
/// `max_error_after_settle`, `final_angle`) are absent for another model, whose `parameters`,
/// `final_state` and bound counts are absent for the drivetrain.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// The drivetrain plant's true rest angle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_angle: Option<f64>,
    /// Any other model's drawn parameters by name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub parameters: BTreeMap<String, f64>,
    /// The plant run's id.
    pub run_id: u32,
    /// Tracking cost over the episode (two processes): the drivetrain's against its ramp, any
    /// other model's `sum (x - setpoint)^2` over its published states after the first.
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost: f64,
    /// The same of the exact in-process loop.
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost_in_process: f64,
    /// RMS angle error (the drivetrain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_angle: Option<f64>,
    /// Largest angle error after the settle time (the drivetrain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_error_after_settle: Option<f64>,
    /// The same of the exact in-process loop of the same rest angle (the drivetrain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_error_after_settle_in_process: Option<f64>,
    /// Largest gap to the in-process loop: the drivetrain's angle, rad; any other model's
    /// largest over its states, each as a fraction of its span in the in-process run.
    #[serde(deserialize_with = "f64_or_nan")]
    pub deviation_from_in_process: f64,
    /// The drivetrain plant's final angle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_angle: Option<f64>,
    /// The exact in-process loop's final angle (the drivetrain).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_angle_in_process: Option<f64>,
    /// Any other model's final state.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub final_state: Vec<f64>,
    /// Published states outside a `[[constraint]]` bound on a state (any model but the
    /// drivetrain), and the same of the in-process loop's states.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound_violations: Option<BoundCounts>,
    /// How the controller answered the states.
    pub states: SeqAccount,
    /// Commands the plant applied.
    pub commands_applied: u64,
    /// Commands the plant refused.
    pub commands_rejected: u64,
    /// Times the plant's held command went back.
    pub held_command_regressions: u64,
    /// Commands that answered an older state than the newest.
    pub late_commands: u64,
    /// Plant periods skipped.
    pub overruns: u64,
    /// Plant steps.
    pub steps: u64,
    /// Watchdog entries.
    pub watchdog_events: u64,
    /// Largest round trip, microseconds.
    #[serde(deserialize_with = "f64_or_nan")]
    pub round_trip_max_us: f64,
}

/// States outside the `[[constraint]]` bounds in an episode: the two processes' and the
/// in-process loop's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BoundCounts {
    /// Published states of the two-process run outside a bound (one per state and bound).
    pub two_processes: u64,
    /// The in-process loop's states at the same times outside a bound.
    pub in_process: u64,
}

/// Sums over the complete episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Totals {
    /// States the plants published.
    pub states_published: u64,
    /// States the controller answered.
    pub states_answered: u64,
    /// States skipped (counted as missed).
    pub states_missed: u64,
    /// States neither answered nor counted (must be 0).
    pub states_unaccounted: u64,
    /// Commands the plants applied.
    pub commands_applied: u64,
    /// States not answered by an applied command.
    pub commands_lost: u64,
    /// Plant steps.
    pub plant_steps: u64,
    /// Plant periods skipped.
    pub plant_overruns: u64,
    /// Controller plans over budget.
    pub plans_late: u64,
    /// Watchdog entries.
    pub watchdog_events: u64,
    /// Plant restarts the controller saw (a new plant run id).
    pub plant_restarts_seen: u64,
}

/// What `controller soak` writes (`soak.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SoakReport {
    /// Plant time of the complete episodes, in the model's time unit (s for the drivetrain).
    pub duration_s: f64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Complete episodes.
    pub episodes: usize,
    /// The plant's model.
    #[serde(default)]
    pub model: String,
    /// The unit of `duration_s`.
    #[serde(default)]
    pub time_unit: String,
    /// The planning mode.
    pub mode: String,
    /// Seed of the plants' draws.
    pub seed: u64,
    /// SIGINT/SIGTERM cut the soak short (the episode it interrupted is left out).
    pub interrupted: bool,
    /// Every check passed.
    pub passed: bool,
    /// The twelve checks.
    pub checks: Vec<Check>,
    /// Sums over the episodes.
    pub totals: Totals,
    /// The controller's cycle times over the whole soak.
    pub cycle_us: Percentiles,
    /// The largest round trip of any episode, microseconds.
    #[serde(deserialize_with = "f64_or_nan")]
    pub round_trip_max_us: f64,
    /// The controller's resident memory.
    pub rss: Option<RssFigures>,
    /// The episode farthest from its goal (from 1): the drivetrain's with the largest angle
    /// error after the settle time, any other model's with the largest cost ratio to the
    /// in-process loop.
    pub worst_episode: Option<usize>,
    /// Every complete episode.
    pub episode: Vec<Episode>,
}

/// The limits of the checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoakLimits {
    /// Deadline misses allowed, as a fraction of plant periods and of controller cycles.
    pub max_miss_fraction: f64,
    /// The drivetrain: largest angle error allowed after the settle time, rad; `None`: each
    /// episode's error judged against its in-process loop's (see [`SoakLimits::excess_allowed`]).
    pub max_angle_error: Option<f64>,
    /// The drivetrain: settle time of an episode, s.
    pub settle: f64,
    /// Largest deviation from the in-process closed loop: the drivetrain's angle in rad; any
    /// other model's states each as a fraction of its span over the in-process run.
    pub max_deviation: f64,
    /// Any model but the drivetrain: the largest ratio of an episode's setpoint cost to the
    /// in-process loop's.
    pub max_cost_ratio: f64,
    /// Largest growth of the controller's RSS after the first episode, KiB.
    pub max_rss_growth_kib: u64,
}

impl SoakLimits {
    /// The drivetrain without `--max-angle-error`: how far an episode's angle error after the
    /// settle time may exceed its in-process loop's: `max_deviation` (the two processes follow
    /// the exact loop), or 0.5 rad when the plant has noise or a mismatch that loop lacks.
    pub fn excess_allowed(&self, disturbed: bool) -> f64 {
        if disturbed {
            0.5
        } else {
            self.max_deviation
        }
    }
}

/// The true plant of one episode.
#[derive(Clone, Debug, PartialEq)]
pub enum EpisodePlant {
    /// The drivetrain's rest angle (plant-sim's `--rest-angle`).
    RestAngle(f64),
    /// Any other model's uncertain parameters by name (plant-sim's `--set NAME=VALUE`).
    Parameters(Vec<(String, f64)>),
}

impl EpisodePlant {
    /// The drivetrain's rest angle.
    pub fn rest_angle(&self) -> Option<f64> {
        match self {
            Self::RestAngle(a) => Some(*a),
            Self::Parameters(_) => None,
        }
    }

    /// plant-sim's `--set` values (`NAME=VALUE`, exact: Rust prints an f64 that reads back
    /// to itself).
    pub fn set_args(&self) -> Vec<String> {
        match self {
            Self::RestAngle(_) => Vec::new(),
            Self::Parameters(p) => p.iter().map(|(n, v)| format!("{n}={v}")).collect(),
        }
    }

    /// The model's parameter vector of this plant: the configured one with the drawn values.
    fn truth(&self, cfg: &Config) -> Vec<f64> {
        let mut truth = cfg.parameter_vector();
        let names = cfg.model.parameter_names();
        if let Self::Parameters(p) = self {
            for (name, v) in p {
                if let Some(i) = names.iter().position(|n| n == name) {
                    truth[i] = *v;
                }
            }
        }
        truth
    }
}

/// A checked soak: its settings and the episodes' plants.
#[derive(Clone, Debug)]
pub struct SoakPlan {
    /// The configuration (of the controller and the plants).
    pub cfg: Config,
    /// Its file, passed on to the plants.
    pub config_path: Option<PathBuf>,
    /// The planning mode.
    pub mode: Mode,
    /// Plant time of one episode, in the model's time unit.
    pub episode: f64,
    /// Plant time between two published states (one control period), in the model's unit.
    pub state_period: f64,
    /// Seed of the plants' draws.
    pub seed: u64,
    /// The true plant of each episode.
    pub plants: Vec<EpisodePlant>,
    /// The limits of the checks.
    pub limits: SoakLimits,
    /// The plants' noise and mismatch.
    pub disturbance: PlantDisturbance,
    /// The plants' SCHED_FIFO priority and mlockall.
    pub rt_priority: Option<i32>,
    /// mlockall for the plants.
    pub mlockall: bool,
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

/// The soak's durations as given: total and per episode, in the model's time unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoakLength {
    /// Total plant time (`--duration`).
    pub duration: f64,
    /// One episode (`--episode`).
    pub episode: f64,
}

impl SoakLength {
    /// The number of episodes: the duration must be a whole number of episodes.
    fn episodes(&self) -> Result<usize> {
        let (duration, episode) = (self.duration, self.episode);
        let n = (duration / episode).round();
        if n < 1.0 || (n * episode - duration).abs() > 1e-9 * duration {
            return Err(bad(format!(
                "--duration {duration} s is not a whole number of --episode {episode} s \
                 episodes (the soak runs whole episodes): give a multiple of --episode, or \
                 --episode {duration} (and a --settle below it) for one episode"
            )));
        }
        if n > 1_000_000.0 {
            return Err(bad(format!(
                "--duration / --episode gives {n} episodes; at most 1000000"
            )));
        }
        Ok(n as usize)
    }
}

fn check_limits(l: &SoakLimits, episode: f64) -> Result<()> {
    if let Some(a) = l.max_angle_error {
        positive("--max-angle-error", a)?;
    }
    positive("--max-deviation", l.max_deviation)?;
    positive("--max-cost-ratio", l.max_cost_ratio)?;
    if !(l.max_miss_fraction.is_finite() && (0.0..=1.0).contains(&l.max_miss_fraction)) {
        return Err(bad(format!(
            "--max-miss-fraction must lie in [0, 1], got {}",
            l.max_miss_fraction
        )));
    }
    if !(l.settle.is_finite() && l.settle >= 0.0 && l.settle < episode) {
        return Err(bad(format!(
            "--settle must lie in [0, --episode = {episode}), got {}",
            l.settle
        )));
    }
    Ok(())
}

/// Plant time per published state: plant-sim's 10 ms state period at its default time scale
/// (the drivetrain in seconds; any other model one `[mpc]` control interval per state).
pub fn state_period(cfg: &Config) -> f64 {
    match cfg.model {
        ModelKind::Drivetrain => 1.0 / PUBLISH_HZ,
        _ => cfg.mpc.horizon / cfg.mpc.intervals as f64,
    }
}

/// The episodes' plants drawn from the configured prior with `seed`: the drivetrain's rest
/// angle (the configured one when it is not uncertain), or every uncertain parameter of any
/// other model (the configured plant in every episode when none is).
fn draw_plants(cfg: &Config, n: usize, seed: u64) -> Result<Vec<EpisodePlant>> {
    if cfg.model == ModelKind::Drivetrain {
        let angles = if cfg.uncertain.iter().any(|u| u.parameter == "rest_angle") {
            draw_rest_angles(cfg, n, seed)?
        } else {
            vec![cfg.plant.rest_angle; n]
        };
        return Ok(angles.into_iter().map(EpisodePlant::RestAngle).collect());
    }
    if cfg.uncertain.is_empty() {
        return Ok(vec![EpisodePlant::Parameters(Vec::new()); n]);
    }
    let draws = draw_parameters(cfg, n, seed)?;
    Ok(draws
        .values
        .iter()
        .map(|v| {
            let named = draws
                .names
                .iter()
                .map(|n| n.to_string())
                .zip(v.iter().copied());
            EpisodePlant::Parameters(named.collect())
        })
        .collect())
}

impl SoakPlan {
    /// Checks the durations and limits (a [`BadInput`] naming the flag) and draws the
    /// episodes' plants from the configured prior with `seed`. `plan.config_path`,
    /// `rt_priority`, `mlockall` and `disturbance` are left at their defaults for the caller
    /// to set.
    pub fn new(
        cfg: Config,
        mode: Mode,
        length: SoakLength,
        seed: u64,
        limits: SoakLimits,
    ) -> Result<Self> {
        positive("--duration", length.duration)?;
        positive("--episode", length.episode)?;
        check_limits(&limits, length.episode)?;
        let period = state_period(&cfg);
        let periods = length.episode / period;
        if periods.round() < 1.0 || (periods - periods.round()).abs() > 1e-9 * periods {
            return Err(bad(format!(
                "--episode must be a whole number of state periods ({period} {}), got {}",
                cfg.model.time_unit(),
                length.episode
            )));
        }
        let n = length.episodes()?;
        let plants = draw_plants(&cfg, n, seed)?;
        Ok(Self {
            cfg,
            config_path: None,
            mode,
            episode: length.episode,
            state_period: period,
            seed,
            plants,
            limits,
            disturbance: PlantDisturbance::default(),
            rt_priority: None,
            mlockall: false,
        })
    }

    /// plant-sim's flags (noise, mismatch), checked as plant-sim checks them, so that a bad one
    /// is refused (exit 2, naming it) before any process starts or any file is written; the
    /// drawn parameters lie inside their ranges by construction.
    pub fn check_plant_flags(&self, channel: &str, files: &SoakFiles) -> Result<()> {
        let Some(first) = self.plants.first() else {
            return Ok(());
        };
        let set = first.set_args();
        let paths = [files.episode(0, "json"), files.episode(0, "csv")];
        episode_plant(self, channel, first, &set, [&paths[0], &paths[1]]).check(&self.cfg)
    }

    /// Published states per episode (t = 0 included).
    fn states_per_episode(&self) -> usize {
        (self.episode / self.state_period).round() as usize + 1
    }

    /// Rows the controller's recording needs: every state of every episode, and a margin.
    pub fn record_rows(&self) -> usize {
        self.states_per_episode() * self.plants.len() + 1024
    }
}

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
fn episode_plant<'a>(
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

/// The controller's figures over the plant runs of the complete episodes (an interrupted
/// episode's cycles, misses and allocations left out).
struct ControllerFigures {
    cycles: u64,
    missed: u64,
    late: u64,
    cycle_allocations_max: f64,
    publish_over_one: u64,
}

impl ControllerFigures {
    fn of<'a>(runs: impl Iterator<Item = &'a ControllerRun>) -> Self {
        let mut f = Self {
            cycles: 0,
            missed: 0,
            late: 0,
            cycle_allocations_max: 0.0,
            publish_over_one: 0,
        };
        for r in runs {
            f.cycles += r.cycles();
            f.missed += r.missed;
            f.late += r.late;
            f.cycle_allocations_max = if r.cycle_allocations_max.is_nan() {
                f64::NAN
            } else {
                f.cycle_allocations_max.max(r.cycle_allocations_max)
            };
            f.publish_over_one += r.publish_over_one;
        }
        f
    }
}

/// The soak's report from its recordings: every complete episode against the in-process
/// loop of its rest angle (in parallel), the totals and the twelve checks.
pub fn analyse(plan: &SoakPlan, files: &SoakFiles, live: &Live) -> Result<SoakReport> {
    let ctrl_report: ControllerRunReport = read_report(&files.ctrl_json)?;
    let rows: Vec<CycleRecord> = read_records(&files.ctrl_csv)
        .with_context(|| format!("reading {}", files.ctrl_csv.display()))?;
    let runs = controller_runs(&rows);
    let progress = Progress::new(live.ran as u64, "soak: in-process reference", "episodes");
    let episodes: Vec<Episode> = (0..live.ran)
        .into_par_iter()
        .map(|i| {
            let e = episode(plan, files, i, &runs);
            progress.inc();
            e
        })
        .collect::<Result<_>>()?;
    progress.finish();
    let ctrl = ControllerFigures::of(episodes.iter().filter_map(|e| runs.get(&e.run_id)));
    let totals = totals(&episodes, &ctrl, ctrl_report.report.counters.plant_restarts);
    let rss = rss_figures(&live.rss, live.warm_up_s);
    let checks = checks(plan, &episodes, &totals, &ctrl, rss.as_ref(), live);
    let worst = episodes
        .iter()
        .enumerate()
        .max_by(|x, y| badness(x.1).total_cmp(&badness(y.1)))
        .map(|(i, _)| i + 1);
    Ok(SoakReport {
        duration_s: episodes.len() as f64 * plan.episode,
        wall_s: live.wall_s,
        episodes: episodes.len(),
        model: plan.cfg.model.name().to_string(),
        time_unit: plan.cfg.model.time_unit().to_string(),
        mode: plan.mode.name().to_string(),
        seed: plan.seed,
        interrupted: live.interrupted,
        passed: checks.iter().all(|c| c.passed),
        checks,
        totals,
        cycle_us: ctrl_report.report.cycle_us,
        round_trip_max_us: episodes
            .iter()
            .map(|e| e.round_trip_max_us)
            .fold(0.0, f64::max),
        rss,
        worst_episode: worst,
        episode: episodes,
    })
}

/// How far an episode is from its goal: the drivetrain's largest angle error after the settle
/// time, any other model's cost over the in-process loop's.
fn badness(e: &Episode) -> f64 {
    e.max_error_after_settle
        .unwrap_or(e.cost / e.cost_in_process.max(f64::MIN_POSITIVE))
}

fn totals(episodes: &[Episode], ctrl: &ControllerFigures, restarts: u64) -> Totals {
    let sum = |f: &dyn Fn(&Episode) -> u64| episodes.iter().map(f).sum::<u64>();
    Totals {
        states_published: sum(&|e| e.states.published),
        states_answered: sum(&|e| e.states.answered),
        states_missed: sum(&|e| e.states.gaps),
        states_unaccounted: sum(&|e| e.states.tail_unaccounted + e.states.not_increasing),
        commands_applied: sum(&|e| e.commands_applied),
        commands_lost: sum(&|e| e.states.published.saturating_sub(e.commands_applied)),
        plant_steps: sum(&|e| e.steps),
        plant_overruns: sum(&|e| e.overruns),
        plans_late: ctrl.late,
        watchdog_events: sum(&|e| e.watchdog_events),
        plant_restarts_seen: restarts,
    }
}

/// How an episode's control went, against the exact in-process loop of the same plant.
struct ControlFit {
    cost: f64,
    cost_in_process: f64,
    deviation: f64,
    /// The drivetrain's angle errors.
    angle_errors: Option<AngleErrors>,
    bound_violations: Option<BoundCounts>,
}

/// The drivetrain's tracking of its ramp, by the two processes and by the in-process loop.
#[derive(Clone, Copy)]
struct AngleErrors {
    rms: f64,
    after_settle: f64,
    after_settle_in_process: f64,
    final_in_process: f64,
}

/// The drivetrain's episode at rest angle `rest_angle`: its ramp tracking, and its angle against
/// the in-process closed loop ([`closed_loop`]) at equal times.
fn drivetrain_fit(plan: &SoakPlan, rest_angle: f64, rows: &[PlantRecord]) -> Result<ControlFit> {
    let samples = super::demo::plant_samples(rows);
    let track = tracking(&samples);
    let reference = closed_loop(
        &plan.cfg,
        plan.mode,
        ClosedLoopSpec {
            duration: plan.episode,
            plant_hz: PLANT_HZ,
            control_hz: PUBLISH_HZ,
            rest_angle,
        },
    )?;
    // Both loops sample at the state period: compare at equal times.
    let deviation = samples
        .iter()
        .filter_map(|&(t, angle, _)| {
            let k = (t * PUBLISH_HZ).round() as usize;
            reference.samples.get(k).map(|s| (s[1] - angle).abs())
        })
        .fold(0.0, f64::max);
    let (settle, ramp_angle) = (plan.limits.settle, |t| ramp(t).angle);
    let in_process = reference.samples.iter().map(|s| (s[0], s[1]));
    let errors = AngleErrors {
        rms: track.rms_angle,
        after_settle: max_error_after(samples.iter().map(|s| (s.0, s.1)), settle, ramp_angle),
        after_settle_in_process: max_error_after(in_process, settle, ramp_angle),
        final_in_process: reference.samples.last().map_or(f64::NAN, |s| s[1]),
    };
    Ok(ControlFit {
        cost: track.cost,
        cost_in_process: reference.cost,
        deviation,
        angle_errors: Some(errors),
        bound_violations: None,
    })
}

/// The in-process loop of any model at `truth`, one state per control period from t = 0 (the
/// initial state first), as the plant publishes them.
fn in_process_states(plan: &SoakPlan, truth: &[f64], x0: &[f64]) -> Result<Vec<Vec<f64>>> {
    let steps = plan.states_per_episode() - 1;
    let substeps = (PLANT_HZ / PUBLISH_HZ).round() as usize;
    let (cfg, noise) = (&plan.cfg, NoiseSpec::default());
    let run: ModelLoopResult = crate::with_model!(
        cfg.model,
        model_loop_at,
        (cfg, plan.mode, truth, steps, substeps, &noise)
    )?;
    Ok(std::iter::once(x0.to_vec()).chain(run.x).collect())
}

/// Largest gap of `recorded` to `reference` over states and equal times, each state's as a
/// fraction of its span over `reference` (a state that does not move: of its magnitude, at
/// least 1e-9).
fn relative_deviation<S: AsRef<[f64]>>(recorded: &[S], reference: &[Vec<f64>]) -> f64 {
    let nx = reference.first().map_or(0, Vec::len);
    (0..nx)
        .map(|i| {
            let (lo, hi) = reference
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                    (l.min(x[i]), h.max(x[i]))
                });
            let scale = (hi - lo).max(1e-6 * hi.abs().max(lo.abs())).max(1e-9);
            let gap = recorded
                .iter()
                .zip(reference)
                .map(|(r, x)| (r.as_ref()[i] - x[i]).abs())
                .fold(0.0, f64::max);
            gap / scale
        })
        .fold(0.0, f64::max)
}

/// Any other model's episode: its setpoint cost and `[[constraint]]` bounds against those of
/// the in-process loop of the same plant, and its states' relative gap to it.
fn model_fit(plan: &SoakPlan, truth: &EpisodePlant, rows: &[PlantRecord]) -> Result<ControlFit> {
    let recorded = super::demo::recorded_states(rows);
    let nx = plan.cfg.model.state_names().len();
    let x0 = recorded.first().map_or(&[][..], |x| &x[..nx]);
    let reference = in_process_states(plan, &truth.truth(&plan.cfg), x0)?;
    let cost = |t: Vec<super::demo::SetpointTracking>| t.iter().map(|s| s.sum_squared).sum();
    let violations = |b: Vec<super::demo::BoundCheck>| b.iter().map(|b| b.violating as u64).sum();
    // The recording's states at the reference's times (the same count when none was lost).
    let n = recorded.len().min(reference.len());
    Ok(ControlFit {
        cost: cost(super::demo::setpoint_tracking(&plan.cfg, &recorded)),
        cost_in_process: cost(super::demo::setpoint_tracking(&plan.cfg, &reference)),
        deviation: relative_deviation(&recorded[..n], &reference[..n]),
        angle_errors: None,
        bound_violations: Some(BoundCounts {
            two_processes: violations(super::demo::bound_checks(&plan.cfg, &recorded)),
            in_process: violations(super::demo::bound_checks(&plan.cfg, &reference)),
        }),
    })
}

/// One episode from its recordings, with the in-process closed loop of the same plant.
fn episode(
    plan: &SoakPlan,
    files: &SoakFiles,
    i: usize,
    runs: &HashMap<u32, ControllerRun>,
) -> Result<Episode> {
    let p: PlantReport = read_report(&files.episode(i, "json"))?;
    let csv = files.episode(i, "csv");
    let rows: Vec<PlantRecord> =
        read_records(&csv).with_context(|| format!("reading {}", csv.display()))?;
    let answered = runs.get(&p.run_id).map(|r| r.answered.as_slice());
    let states = account_states(answered.into_iter().flatten().copied(), p.states_published);
    let truth = &plan.plants[i];
    let fit = match truth {
        EpisodePlant::RestAngle(a) => drivetrain_fit(plan, *a, &rows)?,
        EpisodePlant::Parameters(_) => model_fit(plan, truth, &rows)?,
    };
    let drivetrain = truth.rest_angle().is_some();
    let parameters = match truth {
        EpisodePlant::Parameters(v) => v.iter().cloned().collect(),
        EpisodePlant::RestAngle(_) => BTreeMap::new(),
    };
    Ok(Episode {
        rest_angle: truth.rest_angle(),
        parameters,
        run_id: p.run_id,
        cost: fit.cost,
        cost_in_process: fit.cost_in_process,
        rms_angle: fit.angle_errors.map(|e| e.rms),
        max_error_after_settle: fit.angle_errors.map(|e| e.after_settle),
        max_error_after_settle_in_process: fit.angle_errors.map(|e| e.after_settle_in_process),
        deviation_from_in_process: fit.deviation,
        final_angle: drivetrain.then_some(p.final_angle),
        final_angle_in_process: fit.angle_errors.map(|e| e.final_in_process),
        final_state: if drivetrain {
            Vec::new()
        } else {
            p.final_state.clone()
        },
        bound_violations: fit.bound_violations,
        states,
        commands_applied: p.commands_received,
        commands_rejected: p.commands_rejected,
        held_command_regressions: held_command_regressions(rows.iter().map(|r| r.command_seq)),
        late_commands: p.late_commands,
        overruns: p.overruns,
        steps: p.steps,
        watchdog_events: p.watchdog_events,
        round_trip_max_us: p.round_trip_us.max,
    })
}

/// Allocations one cycle may make upstream (see the README): Clarabel's timer map once per QP
/// solve (the box QP none).
fn upstream_allocations_per_cycle(cfg: &Config) -> u64 {
    u64::from(cfg.mpc.qp != QpKind::Box) * cfg.mpc.iterations as u64
}

/// The twelve checks over the complete episodes. The controller's own figures (missed states,
/// late plans, allocations) are those of the complete episodes' plant runs, from its per-cycle
/// recording, so that an interrupted episode can fail none of them.
fn checks(
    plan: &SoakPlan,
    episodes: &[Episode],
    t: &Totals,
    ctrl: &ControllerFigures,
    rss: Option<&RssFigures>,
    live: &Live,
) -> Vec<Check> {
    let l = &plan.limits;
    let max_of = |f: &dyn Fn(&Episode) -> f64| episodes.iter().map(f).fold(0.0, f64::max);
    let cycles = ctrl.cycles.max(1);
    let regressions: u64 = episodes.iter().map(|e| e.held_command_regressions).sum();
    let rejected: u64 = episodes.iter().map(|e| e.commands_rejected).sum();
    let [tracking, bounds_or_rotation] = control_checks(plan, episodes);
    vec![
        Check::at_most(
            "every_state_answered_or_counted",
            t.states_unaccounted as f64,
            0.0,
            "states neither answered nor counted as missed (after the last answer of a plant \
             run, or answered twice / out of order)",
        ),
        Check::at_most(
            "missed_count_matches",
            (ctrl.missed as f64 - t.states_missed as f64).abs(),
            0.0,
            format!(
                "the controller's own missed count ({}) against the gaps in its answers ({})",
                ctrl.missed, t.states_missed
            ),
        ),
        Check::at_most(
            "no_out_of_order_command_applied",
            regressions as f64,
            0.0,
            "times the plant's held command went back to an older one",
        ),
        Check::at_most(
            "no_command_rejected",
            rejected as f64,
            0.0,
            "commands the plant rejected (invalid or not newer)",
        ),
        Check::at_most(
            "plant_deadline_misses",
            t.plant_overruns as f64 / t.plant_steps.max(1) as f64,
            l.max_miss_fraction,
            format!(
                "skipped plant periods / periods ({} of {})",
                t.plant_overruns, t.plant_steps
            ),
        ),
        Check::at_most(
            "controller_deadline_misses",
            t.plans_late as f64 / cycles as f64,
            l.max_miss_fraction,
            format!("plans over budget / cycles ({} of {cycles})", t.plans_late),
        ),
        tracking,
        bounds_or_rotation,
        matches_in_process(plan, max_of(&|e| e.deviation_from_in_process)),
        Check::at_most(
            "no_allocation_in_cycle",
            ctrl.cycle_allocations_max,
            upstream_allocations_per_cycle(&plan.cfg) as f64,
            format!(
                "most heap allocations in one cycle (state checks, planner, command) of the \
                 controller process, counting allocator, over {} cycles; the limit is \
                 Clarabel's one per QP solve",
                ctrl.cycles
            ),
        ),
        Check::at_most(
            "publish_allocations",
            ctrl.publish_over_one as f64,
            2.0 * episodes.len() as f64,
            "publications that allocated more than iceoryx2's one loan per sample; allowed: \
             two per plant run (iceoryx2 updates its connections when a plant connects and \
             when it leaves)",
        ),
        rss_flat(l, rss, live.interrupted),
    ]
}

/// The two checks of the control itself: the drivetrain's ramp tracking after the settle time
/// and its rotation; any other model's setpoint cost and `[[constraint]]` bounds against the
/// in-process loop of the same plant.
fn control_checks(plan: &SoakPlan, episodes: &[Episode]) -> [Check; 2] {
    if plan.cfg.model == ModelKind::Drivetrain {
        return drivetrain_checks(plan, episodes);
    }
    let l = &plan.limits;
    let ratio = episodes
        .iter()
        .map(|e| e.cost / e.cost_in_process.max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max);
    let counts = episodes.iter().filter_map(|e| e.bound_violations);
    let (two, one) = counts.fold((0, 0), |(a, b), c| (a + c.two_processes, b + c.in_process));
    let bounds = Check::at_most(
        "bounds_as_in_process",
        two as f64,
        (one + episodes.len() as u64) as f64,
        format!(
            "published states outside a [[constraint]] bound, against the in-process loop's \
             {one} at the same times and one per episode"
        ),
    );
    let cost = Check::at_most(
        "setpoint_cost_as_in_process",
        ratio,
        l.max_cost_ratio,
        "largest ratio of an episode's sum (x - setpoint)^2 to the in-process loop's of the same \
         plant",
    );
    if plan.disturbance.is_none() {
        [cost, bounds]
    } else {
        let not_judged = |c: Check| Check::not_judged(&c.name, c.value, f64::INFINITY, NOISY);
        [not_judged(cost), not_judged(bounds)]
    }
}

/// The drivetrain's tracking after the settle time and its rotation. With `--max-angle-error`
/// the error is judged against that fixed limit; without it, against the design's own: an
/// episode's error beyond that of the in-process loop of the same rest angle (a speed limit, say,
/// slows the catch-up in both), by at most `--max-deviation` (the plant's noise or mismatch: 0.5
/// rad). An episode must rotate where its in-process loop does.
fn drivetrain_checks(plan: &SoakPlan, episodes: &[Episode]) -> [Check; 2] {
    let l = &plan.limits;
    let largest = |f: &dyn Fn(&Episode) -> f64| episodes.iter().map(f).fold(0.0, f64::max);
    let error = |e: &Episode| e.max_error_after_settle.unwrap_or(f64::NAN);
    let tracking = match l.max_angle_error {
        Some(limit) => Check::at_most(
            "tracking_error_after_settle",
            largest(&error),
            limit,
            format!("largest |angle - r1| after {} s in any episode, rad", l.settle),
        ),
        None => Check::at_most(
            "tracking_error_after_settle",
            largest(&|e| error(e) - e.max_error_after_settle_in_process.unwrap_or(f64::NAN)),
            l.excess_allowed(!plan.disturbance.is_none()),
            format!(
                "largest excess of an episode's |angle - r1| after {} s over the in-process \
                 loop's of the same rest angle, rad",
                l.settle
            ),
        ),
    };
    let rotates = |a: Option<f64>| a.is_some_and(|a| a > ROTATION_THRESHOLD);
    let not_rotated = episodes
        .iter()
        .filter(|e| !rotates(e.final_angle) && rotates(e.final_angle_in_process))
        .count();
    let rotation = Check::at_most(
        "every_episode_rotates",
        not_rotated as f64,
        0.0,
        "episodes whose final angle stays below 2 pi where the in-process loop's passes it",
    );
    [tracking, rotation]
}

/// Why a check against the exact in-process loop is not judged.
const NOISY: &str =
    "not checked: the plant has noise or a mismatch that the in-process loop does not";

fn matches_in_process(plan: &SoakPlan, deviation: f64) -> Check {
    const NAME: &str = "matches_in_process_loop";
    if plan.disturbance.is_none() {
        let detail = if plan.cfg.model == ModelKind::Drivetrain {
            "largest angle gap to the exact in-process closed loop of the same rest angle, rad"
        } else {
            "largest gap of a state to the exact in-process closed loop of the same plant, as a \
             fraction of that state's span in the in-process run"
        };
        Check::at_most(NAME, deviation, plan.limits.max_deviation, detail)
    } else {
        Check::not_judged(NAME, deviation, f64::INFINITY, NOISY)
    }
}

fn rss_flat(l: &SoakLimits, rss: Option<&RssFigures>, interrupted: bool) -> Check {
    const NAME: &str = "rss_flat_after_warm_up";
    match (rss, interrupted) {
        (None, true) => Check::not_judged(
            NAME,
            f64::NAN,
            l.max_rss_growth_kib as f64,
            "not judged: interrupted before a sample after the first episode",
        ),
        _ => Check::at_most(
            NAME,
            rss.map_or(f64::NAN, |r| r.growth_kib as f64),
            l.max_rss_growth_kib as f64,
            "growth of the controller's resident memory after the first episode, KiB",
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::record::Record;

    #[test]
    fn a_complete_run_with_gaps_is_complete() {
        let a = account_states([1, 2, 4, 5, 8, 9, 10], 10);
        assert_eq!(a.answered, 7);
        assert_eq!(a.gaps, 3);
        assert!(a.complete(), "{a:?}");
    }

    #[test]
    fn missing_tail_and_duplicates_are_found() {
        // The first two are missed (counted), then a duplicate, a backwards one and a gap.
        let a = account_states([3, 4, 4, 2, 6], 8);
        assert_eq!(a.not_increasing, 2);
        assert_eq!(a.gaps, 3);
        assert_eq!(a.tail_unaccounted, 2);
        assert!(!a.complete());
        let none = account_states([], 5);
        assert_eq!(none.tail_unaccounted, 5);
        assert!(!none.complete());
    }

    #[test]
    fn a_recording_splits_by_plant_run() {
        let row =
            |seq: u64, run: u32, missed: u64, late: u64, cycle: f64, publish: f64| CycleRecord {
                state_seq: seq,
                plant_run: run,
                states_missed: missed,
                plan_late: late,
                cycle_allocations: cycle,
                publish_allocations: publish,
                ..CycleRecord::from_values(&[])
            };
        let rows = vec![
            row(1, 7, 0, 0, 1.0, 40.0),
            row(3, 7, 1, 1, 1.0, 1.0),
            row(1, 9, 0, 0, 2.0, 3.0),
            row(2, 9, 0, 0, 1.0, 1.0),
        ];
        let runs = controller_runs(&rows);
        let a = &runs[&7];
        assert_eq!(a.answered, vec![1, 3]);
        assert_eq!((a.missed, a.late, a.cycles()), (1, 1, 2));
        assert_eq!((a.cycle_allocations_max, a.publish_over_one), (1.0, 1));
        assert_eq!(runs[&9].cycle_allocations_max, 2.0);
        let mut uncounted = rows.clone();
        uncounted[3].cycle_allocations = f64::NAN;
        assert!(controller_runs(&uncounted)[&9]
            .cycle_allocations_max
            .is_nan());
        // A recording without the columns the soak needs does not read.
        let path = std::env::temp_dir().join(format!("soak-rows-{}.csv", std::process::id()));
        std::fs::write(&path, "state_seq,plant_run\n1,7\n").unwrap();
        assert!(read_records::<CycleRecord>(&path).is_err());
        std::fs::remove_file(&path).ok();
    }

    #[test]
    fn held_commands_must_not_go_back() {
        assert_eq!(held_command_regressions([0, 0, 3, 3, 4, 7, 7]), 0);
        assert_eq!(held_command_regressions([0, 3, 2, 4, 1, 5]), 2);
    }

    #[test]
    fn error_after_settle_ignores_the_transient() {
        let s = [(0.0, 5.0), (1.0, 1.2), (2.0, 2.1), (3.0, 2.95)];
        let e = max_error_after(s, 1.0, |t| t);
        assert!((e - 0.2).abs() < 1e-12, "{e}");
        assert_eq!(max_error_after(s, 10.0, |t| t), 0.0);
    }

    #[test]
    fn rss_growth_is_from_the_warm_up_baseline() {
        let s = [
            (0.0, 100),
            (5.0, 900),
            (10.0, 1000),
            (20.0, 1010),
            (30.0, 1004),
        ];
        let r = rss_figures(&s, 10.0).unwrap();
        assert_eq!(r.after_warm_up_kib, 1000);
        assert_eq!(r.max_kib, 1010);
        assert_eq!(r.growth_kib, 10);
        assert_eq!(r.end_kib, 1004);
        assert_eq!(r.samples, 3);
        assert!(rss_figures(&s, 40.0).is_none());
    }

    #[test]
    fn the_relative_deviation_is_of_each_states_span() {
        let reference = vec![vec![0.0, 100.0], vec![1.0, 100.0], vec![2.0, 100.0]];
        // State 0 spans 2: a gap of 0.1 is 5%; state 1 does not move: its scale is 1e-4.
        let recorded = [[0.0, 100.0], [1.1, 100.0], [2.0, 100.0]];
        let d = relative_deviation(&recorded, &reference);
        assert!((d - 0.05).abs() < 1e-12, "{d}");
        let moved = [[0.0, 100.0], [1.0, 100.00001], [2.0, 100.0]];
        let d = relative_deviation(&moved, &reference);
        assert!((d - 0.1).abs() < 1e-6, "{d}");
    }

    #[test]
    fn another_models_episodes_draw_every_uncertain_parameter() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml");
        let cfg = Config::load(Some(Path::new(path))).unwrap();
        let plants = draw_plants(&cfg, 5, 3).unwrap();
        let again = draw_plants(&cfg, 5, 3).unwrap();
        assert_eq!(plants, again, "the seed fixes the draws");
        let mut seen = Vec::new();
        for p in &plants {
            let EpisodePlant::Parameters(v) = p else {
                panic!("{p:?}")
            };
            let names: Vec<&str> = v.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, ["alpha", "beta"]);
            assert!((0.95..=1.05).contains(&v[0].1) && (0.9..=1.1).contains(&v[1].1));
            // plant-sim's --set reads back the exact value.
            for (arg, (_, x)) in p.set_args().iter().zip(v) {
                let back: f64 = arg.split_once('=').unwrap().1.parse().unwrap();
                assert_eq!(back.to_bits(), x.to_bits());
            }
            let truth = p.truth(&cfg);
            assert_eq!((truth[0], truth[1]), (v[0].1, v[1].1));
            seen.push(v[0].1);
        }
        assert!(seen.windows(2).all(|w| w[0] != w[1]), "{seen:?}");
        // Without an uncertain parameter every episode runs the configured plant.
        let mut fixed = cfg.clone();
        fixed.uncertain.clear();
        let same = draw_plants(&fixed, 3, 3).unwrap();
        assert!(same.iter().all(|p| p.set_args().is_empty()));
        assert_eq!(same[0].truth(&fixed), fixed.parameter_vector());
        // The drivetrain draws its rest angle only, as before.
        let d = draw_plants(&Config::paper(), 2, 3).unwrap();
        assert!(d
            .iter()
            .all(|p| p.rest_angle().is_some() && p.set_args().is_empty()));
    }

    /// Without `--max-angle-error` the drivetrain's tracking is judged against the in-process
    /// loop's of the same rest angle (a design that lags is not a runtime failure); with it,
    /// against the fixed limit.
    #[test]
    fn the_drivetrains_tracking_is_judged_against_its_in_process_loop() {
        let limits = SoakLimits {
            max_miss_fraction: 0.05,
            max_angle_error: None,
            settle: 5.0,
            max_deviation: 0.05,
            max_cost_ratio: 1.25,
            max_rss_growth_kib: 1024,
        };
        let length = SoakLength {
            duration: 20.0,
            episode: 10.0,
        };
        let mut plan = SoakPlan::new(Config::paper(), Mode::Robust, length, 1, limits).unwrap();
        let episode = |error: f64, in_process: f64, angle: f64, angle_in_process: f64| Episode {
            max_error_after_settle: Some(error),
            max_error_after_settle_in_process: Some(in_process),
            final_angle: Some(angle),
            final_angle_in_process: Some(angle_in_process),
            ..Episode::default()
        };
        // A lagging design (0.6 rad, as under a speed limit) followed to 0.01 rad passes.
        let lagging = [episode(0.61, 0.60, 7.0, 7.0), episode(0.2, 0.2, 7.0, 7.0)];
        let [tracking, rotation] = control_checks(&plan, &lagging);
        assert!(tracking.passed && rotation.passed, "{tracking:?} {rotation:?}");
        assert!((tracking.value - 0.01).abs() < 1e-12, "{tracking:?}");
        // 0.1 rad beyond the loop's own error fails; so does a plant that stops where the
        // loop rotates, but not one that stops where the loop stops too.
        let worse = [episode(0.7, 0.6, 5.0, 7.0), episode(0.2, 0.2, 5.0, 5.0)];
        let [tracking, rotation] = control_checks(&plan, &worse);
        assert!(!tracking.passed && !rotation.passed, "{tracking:?} {rotation:?}");
        assert_eq!(rotation.value, 1.0);
        // The fixed limit judges the error itself; noise allows 0.5 rad beyond the loop's.
        plan.limits.max_angle_error = Some(0.5);
        assert!(!control_checks(&plan, &lagging)[0].passed);
        plan.limits.max_angle_error = None;
        plan.disturbance.angle_noise = Some(0.01);
        assert!(control_checks(&plan, &worse)[0].passed);
    }

    #[test]
    fn checks_compare_with_their_limit() {
        assert!(Check::at_most("x", 1.0, 1.0, "").passed);
        assert!(!Check::at_most("x", 1.5, 1.0, "").passed);
        assert!(!Check::at_most("x", f64::NAN, 1.0, "").passed);
    }
}
