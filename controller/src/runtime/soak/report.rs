//! What `controller soak` writes (`soak.json`): the episodes, the totals, the checks.

use super::chaos::{ChaosReport, FaultKind};
use super::checks::{Check, RssFigures, SeqAccount};
use crate::mpc::Mode;
use crate::nan_serde::f64_or_nan;
use crate::runtime::round_trip::{RoundTripParts, RoundTripSample};
use crate::runtime::stats::Percentiles;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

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
    /// The chaos faults that hit this episode (the key only then): its control is not judged
    /// against the in-process loop.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultKind>,
    /// Controller restarts during the episode (chaos kills): each starts the commands'
    /// sequence numbers again, which `held_command_regressions` does not count.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub controller_restarts: u64,
    /// A killed controller served (part of) this episode and its per-cycle recording died with
    /// it: the states are accounted by the plant's counts only, not against the controller's.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub controller_recording_lost: bool,
    /// The plant could not write its recording (the key only then): no per-state figures.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub recording_lost: bool,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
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
    /// Of them, skipped while a chaos plant freeze or CPU hog lasted (the plant's counters
    /// before and after it).
    #[serde(default)]
    pub plant_overruns_in_faults: u64,
    /// Controller plans over budget.
    pub plans_late: u64,
    /// Watchdog entries.
    pub watchdog_events: u64,
    /// Plant restarts the controller saw (a new plant run id).
    pub plant_restarts_seen: u64,
    /// States of episodes a killed controller served, not in a surviving recording: the
    /// plant published them, and applied `commands_applied` of all commands (see
    /// [`Episode::controller_recording_lost`]).
    #[serde(default)]
    pub states_accounted_by_plant_only: u64,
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
    pub mode: Mode,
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
    /// The round trip's parts over every answered state both recordings hold (wake, cycle,
    /// delivery), microseconds.
    #[serde(default)]
    pub round_trip_parts: RoundTripParts,
    /// Those states' round trips, for the figure (not written).
    #[serde(skip)]
    pub round_trips: Vec<RoundTripSample>,
    /// The controller's resident memory.
    pub rss: Option<RssFigures>,
    /// The episode farthest from its goal (from 1): the drivetrain's with the largest angle
    /// error after the settle time, any other model's with the largest cost ratio to the
    /// in-process loop.
    pub worst_episode: Option<usize>,
    /// Every complete episode.
    pub episode: Vec<Episode>,
    /// The chaos soak's faults (`--chaos`; the key only then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chaos: Option<ChaosReport>,
    /// Episodes whose plant a chaos fault killed (from 1; the key only then).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub killed_episodes: Vec<usize>,
}
