//! What a campaign (or one slice of it) runs, checked ([`CampaignSpec`]): the draws, the
//! scenarios and probabilities, the controllers, the noise, the tuning, the slice; and what
//! follows from it (the draws of the slice, the closed loops to do).

use super::kind::{Kind, Selection};
use super::run::ModelRun;
use super::shard::Shard;
use crate::config::Config;
use crate::mpc::Disturbances;
use std::ops::Range;

/// Everything a campaign (or one slice of it) runs.
#[derive(Clone, Debug)]
pub struct CampaignSpec {
    /// The configuration (the MPC of `[mpc]`, the prior of the rest angle).
    pub cfg: Config,
    /// Draws of the whole campaign.
    pub draws: usize,
    /// Seed of the draws.
    pub seed: u64,
    /// Simulated seconds per closed loop.
    pub duration: f64,
    /// `(control rate, torque bound)` per scenario.
    pub scenarios: Vec<(f64, f64)>,
    /// The constraints' probabilities to run each scenario at (empty: the configured ones).
    pub probabilities: Vec<f64>,
    /// The controller list as given (kept in the document).
    pub controllers: String,
    /// The parsed list.
    pub selection: Selection,
    /// Noise and mismatch.
    pub disturbances: Disturbances,
    /// Draws (the first ones) on which the energy-matched weight is tuned.
    pub tune_draws: usize,
    /// Bisection steps of that tuning.
    pub tune_steps: usize,
    /// The slice to run (`None`: all draws).
    pub shard: Option<Shard>,
    /// A model's closed loop instead of the drivetrain's start-up scenario (`None`): then
    /// `duration`, `scenarios`, `disturbances` and the tuning are unused, and the campaign runs
    /// once per probability.
    pub model_run: Option<ModelRun>,
}

impl CampaignSpec {
    /// The draws this run covers.
    pub fn range(&self) -> Range<usize> {
        self.shard.map_or(0..self.draws, |s| s.range(self.draws))
    }

    /// The draws the energy-matched weight is tuned on: the first `tune_draws`.
    pub(crate) fn tune_range(&self) -> Range<usize> {
        0..self.tune_draws.min(self.draws)
    }

    /// Closed loops this run will do (for a progress bar).
    pub fn loops(&self) -> u64 {
        let (mine, tune) = (self.range(), self.tune_range());
        let tuning = if self.selection.contains(Kind::EnergyMatched) {
            let overlap = mine.end.min(tune.end).saturating_sub(mine.start);
            self.tune_steps * tune.len() + (tune.len() - overlap.min(tune.len()))
        } else {
            0
        };
        let runs = self.runs().len();
        ((self.selection.runs_per_draw() * mine.len() + tuning) * runs) as u64
    }

    /// `(control rate, torque bound, probability)` of every scenario run (a model's campaign:
    /// no rate nor bound, one run per probability).
    pub(crate) fn runs(&self) -> Vec<(Option<f64>, Option<f64>, Option<f64>)> {
        let ps: Vec<Option<f64>> = if self.probabilities.is_empty() {
            vec![None]
        } else {
            self.probabilities.iter().map(|&p| Some(p)).collect()
        };
        if self.model_run.is_some() {
            return ps.into_iter().map(|p| (None, None, p)).collect();
        }
        self.scenarios
            .iter()
            .flat_map(|&(hz, b)| ps.iter().map(move |&p| (Some(hz), Some(b), p)))
            .collect()
    }
}
