//! The soak: one `controller run` serves a sequence of `plant-sim` runs (episodes), each with
//! a plant drawn from the prior (the drivetrain's rest angle, or every uncertain parameter of
//! any other model) and its clock restarting at t = 0; afterwards the recordings are checked
//! and every episode is compared with the exact in-process closed loop of the same plant.
//!
//! - [`plan`]: [`SoakPlan::new`] checks the settings and draws the episodes' plants;
//! - [`episodes`]: [`run_episodes`] runs the processes (the controller once, a plant per
//!   episode) through [`super::launch`], sampling the controller's resident memory;
//! - [`analysis`]: [`analyse`] reads the recordings back, runs the in-process loop of every
//!   episode's plant and makes the [`SoakReport`] ([`report`], `soak.json`);
//! - [`checks`]: its twelve [`Check`]s, pure functions over the controller's per-cycle
//!   recording and the plant's per-state recordings, so that each is testable on its own;
//! - [`chaos`] and [`inject`]: the chaos soak (`--chaos SEED`): faults on a seeded schedule
//!   ([`chaos::ChaosSchedule`]) injected into the live processes ([`inject::ChaosRun`]), and
//!   each fault's outcome read from the plant's recording ([`chaos::outcome`]).

pub mod analysis;
pub mod chaos;
pub mod checks;
pub mod episodes;
pub mod inject;
pub mod plan;
pub mod report;

pub use analysis::analyse;
pub use chaos::{ChaosReport, FaultKind, FaultOutcome};
pub use checks::{
    account_states, controller_runs, held_command_regressions, held_command_regressions_across,
    max_error_after, rss_figures, Check, ControllerRun, RssFigures, SeqAccount,
};
pub use episodes::{run_episodes, Live, SoakFiles, SoakProcesses};
pub use plan::{state_period, ChaosSettings, EpisodePlant, SoakLength, SoakLimits, SoakPlan};
pub use report::{BoundCounts, Episode, SoakReport, Totals};

use super::{bad, positive};

/// The plant's integration and publication rates (plant-sim's defaults, which the soak uses).
pub const PLANT_HZ: f64 = 1000.0;
/// States per second.
pub const PUBLISH_HZ: f64 = 100.0;
