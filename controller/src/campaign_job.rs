//! A closed-loop campaign as a job: what it runs ([`CampaignSpec`]), the slice of the draws it
//! runs on one machine ([`Shard`], `--shard K/N`), what it leaves when interrupted, its JSON
//! document ([`CampaignDoc`]), and the [`merge`] of the slices' documents into exactly the
//! document that one run over all draws writes.
//!
//! Why the slices add up: draw `i` has the same rest angle (the campaign's seeded sequence) and
//! the same noise seed (`noise seed + i`) in whichever slice runs it, every closed loop is
//! deterministic, and everything computed over several draws (summaries, the adaptive MPC's
//! criteria, the energy-matched nominal MPC's control weight) is computed from draws in index
//! order. The energy-matched weight is tuned on the first `tune_draws` draws against the robust
//! MPC's mean energy **on those same draws**, which every slice can compute (it runs the ones
//! outside its own range), so every slice tunes the same weight.

use crate::config::{Config, ConfigError};
use crate::mpc::campaign::{
    adaptive_criteria, draw_parameters, energy_matched_r, run_controller_draws, run_model_draws,
    summarise, summarise_model, summarise_violation, AdaptiveCriteria, CampaignSummary,
    Controller as Kind, DrawResult, DrawSet, ModelRun, PriorDraws, ViolationSummary,
};
use crate::mpc::Disturbances;
use crate::setup::Uncertainty;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::ops::Range;

/// Which controllers a campaign runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Selection {
    /// The robust gPC MPC.
    pub robust: bool,
    /// The nominal MPC.
    pub nominal: bool,
    /// The nominal MPC with the control weight that spends the robust MPC's energy.
    pub energy_matched: bool,
    /// The adaptive gPC MPC.
    pub adaptive: bool,
    /// The nominal MPC given the true parameters.
    pub oracle: bool,
    /// The robust MPC with the constraints on the mean only.
    pub robust_mean: bool,
    /// The robust MPC with the constraints at every quadrature node.
    pub robust_nodes: bool,
    /// The robust MPC with the constraints tightened to the sampled quantile.
    pub robust_quantile: bool,
    /// The robust MPC without the constraints (measured against them).
    pub robust_unconstrained: bool,
}

/// A campaign flag that does not parse (the message names what was expected).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CampaignArgError {
    /// A controller name outside the list.
    #[error(
        "unknown controller {0:?} (robust | nominal | energy-matched | adaptive | oracle | \
         robust-mean | robust-nodes | robust-quantile | robust-unconstrained)"
    )]
    UnknownController(String),
    /// An empty controller list.
    #[error("name at least one controller")]
    NoController,
    /// A scenario without its `:`.
    #[error("{0:?}: expected CONTROL_HZ:TORQUE_BOUND")]
    ScenarioShape(String),
    /// A scenario's rate or bound that is not a positive number.
    #[error("{input:?}: {what} must be a positive number")]
    NotPositive {
        /// The scenario as given.
        input: String,
        /// Which of its two numbers.
        what: &'static str,
    },
    /// A control rate above the plant's.
    #[error("{0:?}: the control rate cannot exceed the plant's 1000 Hz")]
    RateTooHigh(String),
    /// A shard that is not `K/N` with `1 <= K <= N`.
    #[error("expected K/N with 1 <= K <= N (e.g. 3/8), got {0:?}")]
    Shard(String),
}

impl Selection {
    /// Parses a comma-separated list of `robust`, `nominal`, `energy-matched`, `adaptive`,
    /// `oracle`, `robust-mean`, `robust-nodes`, `robust-quantile`, `robust-unconstrained`.
    pub fn parse(list: &str) -> Result<Self, CampaignArgError> {
        let mut s = Self::default();
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            match name {
                "robust" => s.robust = true,
                "nominal" => s.nominal = true,
                "energy-matched" => s.energy_matched = true,
                "adaptive" => s.adaptive = true,
                "oracle" => s.oracle = true,
                "robust-mean" => s.robust_mean = true,
                "robust-nodes" => s.robust_nodes = true,
                "robust-quantile" => s.robust_quantile = true,
                "robust-unconstrained" => s.robust_unconstrained = true,
                other => return Err(CampaignArgError::UnknownController(other.into())),
            }
        }
        if s == Self::default() {
            return Err(CampaignArgError::NoController);
        }
        Ok(s)
    }

    /// The JSON keys of the selected controllers, in the document's order; the energy-matched
    /// nominal MPC only in a scenario with a control rate (the drivetrain's: `rated`).
    pub fn keys(&self, rated: bool) -> Vec<&'static str> {
        [
            ("robust", self.robust),
            ("nominal", self.nominal),
            ("nominal_energy_matched", self.energy_matched && rated),
            ("adaptive", self.adaptive),
            ("oracle", self.oracle),
            ("robust_mean", self.robust_mean),
            ("robust_nodes", self.robust_nodes),
            ("robust_quantile", self.robust_quantile),
            ("robust_unconstrained", self.robust_unconstrained),
        ]
        .into_iter()
        .filter_map(|(k, on)| on.then_some(k))
        .collect()
    }

    /// Closed loops per draw of the slice: each selected controller once, and the robust MPC
    /// also when only the energy-matched one needs it.
    fn runs_per_draw(&self) -> usize {
        [
            self.robust || self.energy_matched,
            self.nominal,
            self.energy_matched,
            self.adaptive,
            self.oracle,
            self.robust_mean,
            self.robust_nodes,
            self.robust_quantile,
            self.robust_unconstrained,
        ]
        .iter()
        .filter(|b| **b)
        .count()
    }
}

/// Parses a scenario `CONTROL_HZ:TORQUE_BOUND` (the control rate at most the plant's 1000 Hz).
pub fn parse_scenario(s: &str) -> Result<(f64, f64), CampaignArgError> {
    let (hz, bound) = s
        .split_once(':')
        .ok_or_else(|| CampaignArgError::ScenarioShape(s.into()))?;
    let parse = |v: &str, what: &'static str| -> Result<f64, CampaignArgError> {
        match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
            _ => Err(CampaignArgError::NotPositive {
                input: s.into(),
                what,
            }),
        }
    };
    let hz = parse(hz, "the control rate")?;
    if hz > 1000.0 {
        return Err(CampaignArgError::RateTooHigh(s.into()));
    }
    Ok((hz, parse(bound, "the torque bound")?))
}

/// The `index`-th (1-based) of `count` disjoint, consecutive slices of a campaign's draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which slice, `1..=count`.
    pub index: usize,
    /// How many slices.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = CampaignArgError;

    /// `K/N` with `1 <= K <= N`.
    fn from_str(s: &str) -> Result<Self, CampaignArgError> {
        let bad = || CampaignArgError::Shard(s.into());
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            k.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl Shard {
    /// The draws of this slice out of `draws`: `[(K-1) D / N, K D / N)`, so the N slices are
    /// disjoint, cover every draw and differ in length by at most one.
    pub fn range(&self, draws: usize) -> Range<usize> {
        let at = |k: usize| k * draws / self.count;
        at(self.index - 1)..at(self.index)
    }
}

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

    fn tune_range(&self) -> Range<usize> {
        0..self.tune_draws.min(self.draws)
    }

    /// Closed loops this run will do (for a progress bar).
    pub fn loops(&self) -> u64 {
        let (mine, tune) = (self.range(), self.tune_range());
        let tuning = if self.selection.energy_matched {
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
    fn runs(&self) -> Vec<(Option<f64>, Option<f64>, Option<f64>)> {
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

/// One controller's draws in a scenario and their summary.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ControllerResult {
    /// `robust`, `nominal`, `nominal, energy-matched`, `adaptive`, `oracle`, `robust-mean`,
    /// `robust-nodes`, `robust-quantile` or `robust-unconstrained`.
    pub mode: String,
    /// The control weight R it ran with (the drivetrain's; absent for another model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r_weight: Option<f64>,
    /// Statistics over its draws.
    pub summary: CampaignSummary,
    /// With `[[constraint]]`: the true state against the constraints over its draws.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub violation: Option<ViolationSummary>,
    /// Its draws, in index order.
    pub draws: Vec<DrawResult>,
}

impl ControllerResult {
    /// `mode` over `draws`, with their summaries (the drivetrain's, or with `model` another
    /// model's: [`summarise_model`]).
    fn new(mode: String, r_weight: Option<f64>, draws: Vec<DrawResult>, model: bool) -> Self {
        Self {
            mode,
            r_weight,
            summary: match model {
                false => summarise(&draws),
                true => summarise_model(&draws),
            },
            violation: summarise_violation(&draws),
            draws,
        }
    }
}

/// One scenario's controllers.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScenarioResult {
    /// Control rate, Hz (the drivetrain's scenario; absent for another model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_hz: Option<f64>,
    /// Torque bound, N m (the drivetrain's scenario; absent for another model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_bound: Option<f64>,
    /// The constraints' probability this scenario ran at (`--probability`; absent: the
    /// configured ones).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// The robust gPC MPC.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust: Option<ControllerResult>,
    /// The nominal MPC.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nominal: Option<ControllerResult>,
    /// The energy-matched nominal MPC.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nominal_energy_matched: Option<ControllerResult>,
    /// The adaptive gPC MPC.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<ControllerResult>,
    /// The oracle.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle: Option<ControllerResult>,
    /// The robust MPC with the constraints on the mean.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust_mean: Option<ControllerResult>,
    /// The robust MPC with the constraints at every quadrature node.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust_nodes: Option<ControllerResult>,
    /// The robust MPC with the constraints tightened to the sampled quantile.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust_quantile: Option<ControllerResult>,
    /// The robust MPC without the constraints.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust_unconstrained: Option<ControllerResult>,
    /// The adaptive MPC's criteria (with adaptive, oracle, nominal and robust all run), over
    /// the draws all four finished.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub criteria: Option<AdaptiveCriteria>,
}

impl ScenarioResult {
    /// The controllers present, with their JSON keys.
    pub fn controllers(&self) -> impl Iterator<Item = (&'static str, &ControllerResult)> {
        [
            ("robust", &self.robust),
            ("nominal", &self.nominal),
            ("nominal_energy_matched", &self.nominal_energy_matched),
            ("adaptive", &self.adaptive),
            ("oracle", &self.oracle),
            ("robust_mean", &self.robust_mean),
            ("robust_nodes", &self.robust_nodes),
            ("robust_quantile", &self.robust_quantile),
            ("robust_unconstrained", &self.robust_unconstrained),
        ]
        .into_iter()
        .filter_map(|(k, c)| c.as_ref().map(|c| (k, c)))
    }

    /// Every controller's place, present or not, with its JSON key.
    fn slots_mut(&mut self) -> [(&'static str, &mut Option<ControllerResult>); 9] {
        [
            ("robust", &mut self.robust),
            ("nominal", &mut self.nominal),
            ("nominal_energy_matched", &mut self.nominal_energy_matched),
            ("adaptive", &mut self.adaptive),
            ("oracle", &mut self.oracle),
            ("robust_mean", &mut self.robust_mean),
            ("robust_nodes", &mut self.robust_nodes),
            ("robust_quantile", &mut self.robust_quantile),
            ("robust_unconstrained", &mut self.robust_unconstrained),
        ]
    }

    /// The controller of JSON key `key`, if it ran.
    pub fn controller(&self, key: &str) -> Option<&ControllerResult> {
        self.controllers().find(|(k, _)| *k == key).map(|(_, c)| c)
    }
}

/// Which slice a document holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SliceInfo {
    /// K of `--shard K/N`.
    pub index: usize,
    /// N.
    pub count: usize,
    /// Its first draw.
    pub first: usize,
    /// One past its last draw.
    pub end: usize,
}

/// The settings every slice of a campaign shares; they are the document's first keys.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Settings {
    /// Draws of the whole campaign.
    pub draws: usize,
    /// Seed of the draws.
    pub seed: u64,
    /// Simulated seconds per closed loop (the drivetrain's; absent for another model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Noise and mismatch (the drivetrain's; absent for another model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disturbances: Option<Disturbances>,
    /// The controller list.
    pub controllers: String,
    /// Draws the energy-matched weight is tuned on (the drivetrain's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tune_draws: Option<usize>,
    /// Bisection steps of the tuning (the drivetrain's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tune_steps: Option<usize>,
    /// The effective configuration.
    pub config: Config,
    /// Another model's closed loop: its model, control periods, period, plant substeps and
    /// noise (absent for the drivetrain's start-up scenario).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_loop: Option<ModelRun>,
}

impl Settings {
    /// Each setting as `(JSON key, value)`, in the document's order (slices must agree on all
    /// of them).
    fn entries(&self) -> [(&'static str, Value); 9] {
        fn json<T: Serialize>(v: &T) -> Value {
            serde_json::to_value(v).expect("a setting serialises")
        }
        [
            ("draws", json(&self.draws)),
            ("seed", json(&self.seed)),
            ("duration_s", json(&self.duration_s)),
            ("disturbances", json(&self.disturbances)),
            ("controllers", json(&self.controllers)),
            ("tune_draws", json(&self.tune_draws)),
            ("tune_steps", json(&self.tune_steps)),
            ("config", json(&self.config)),
            ("model_loop", json(&self.model_loop)),
        ]
    }
}

/// A campaign's JSON document (written by `controller campaign`, read back by
/// `controller campaign-merge` and the tests as this type).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CampaignDoc {
    /// The settings.
    #[serde(flatten)]
    pub settings: Settings,
    /// The slice, for `--shard` runs (absent for a run over all draws and for a merge).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shard: Option<SliceInfo>,
    /// SIGINT/SIGTERM stopped the run: the document holds the draws finished until then.
    pub interrupted: bool,
    /// An interrupted run only: every scenario the run was to do and how many draws each
    /// selected controller finished in it (`scenarios` lacks a controller that finished none,
    /// and a scenario that never started).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draws_run: Option<Vec<ScenarioDraws>>,
    /// The scenarios.
    pub scenarios: Vec<ScenarioResult>,
}

/// How far an interrupted run got in one scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioDraws {
    /// Control rate, Hz (absent for a model's campaign).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_hz: Option<f64>,
    /// Torque bound, N m (absent for a model's campaign).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_bound: Option<f64>,
    /// The constraints' probability (absent: the configured ones).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// The draws each controller was to run (those of the run's slice).
    pub draws: usize,
    /// Each selected controller's finished draws, in the document's order.
    pub controllers: Vec<ControllerDraws>,
}

/// One controller's finished draws in a scenario of an interrupted run.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerDraws {
    /// Its JSON key in a scenario (`robust`, `nominal`, `nominal_energy_matched`, ...).
    pub controller: String,
    /// The draws it finished (0: it did not run).
    pub finished: usize,
}

impl CampaignDoc {
    /// Reads the document of file `name` from its text (a [`MergeError`] naming the file: not
    /// JSON, or JSON that is not a campaign document).
    pub fn parse(name: &str, text: &str) -> Result<Self, MergeError> {
        serde_json::from_str(text).map_err(|e| {
            merge_error(if e.is_syntax() || e.is_eof() {
                format!("{name} is not a JSON document: {e}")
            } else {
                format!("{name} is not a campaign document: {e}")
            })
        })
    }

    /// The JSON text. Written through [`serde_json::Value`], so that a run and a merge of its
    /// slices write byte-identical files.
    pub fn to_json(&self) -> String {
        let value = serde_json::to_value(self).expect("a campaign document serialises");
        serde_json::to_string_pretty(&value).expect("a JSON value prints") + "\n"
    }
}

/// The support of the configured prior of parameter `name` (a bounded prior's; otherwise its
/// mean +- 3 standard deviations); `None` when `name` is not uncertain.
pub fn parameter_support(cfg: &Config, name: &str) -> Result<Option<(f64, f64)>, ConfigError> {
    let unc = Uncertainty::from_config(cfg)?;
    let names = cfg.model.parameter_names();
    let Some(k) = unc.indices.iter().position(|&i| names[i] == name) else {
        return Ok(None);
    };
    let d = &unc.dists[k];
    let (lo, hi) = d.standard_support();
    if lo.is_finite() && hi.is_finite() {
        Ok(Some((d.to_physical(lo), d.to_physical(hi))))
    } else {
        let (m, s) = (d.mean(), d.variance().sqrt());
        Ok(Some((m - 3.0 * s, m + 3.0 * s)))
    }
}

/// The support of the configured rest-angle prior ([`parameter_support`] of `rest_angle`, an
/// error when the rest angle is not uncertain): its outer 10% on each side are the adaptive
/// criteria's "ends".
pub fn prior_support(cfg: &Config) -> Result<(f64, f64), ConfigError> {
    parameter_support(cfg, "rest_angle")?.ok_or_else(|| ConfigError::Invalid {
        key: "uncertain".into(),
        message: "the adaptive MPC's criteria need an uncertain rest_angle".into(),
    })
}

/// What [`run`] needs besides the spec: a tick per finished closed loop and the interrupt flag.
pub struct Hooks<'a> {
    /// Called once per finished closed loop.
    pub tick: &'a (dyn Fn() + Sync),
    /// True once the run should stop (SIGINT): draws not yet started are skipped.
    pub stop: &'a (dyn Fn() -> bool + Sync),
}

/// Runs the campaign (or its slice). When `hooks.stop()` turns true, the draws that finished
/// are kept and the document is marked `interrupted`.
pub fn run(spec: &CampaignSpec, hooks: &Hooks) -> Result<CampaignDoc, ConfigError> {
    let all = draw_parameters(&spec.cfg, spec.draws, spec.seed)?;
    let mut scenarios = Vec::new();
    let mut complete = true;
    for (hz, bound, p) in spec.runs() {
        if (hooks.stop)() {
            complete = false;
            break;
        }
        let (s, done) = run_scenario(spec, &all, (hz, bound, p), hooks)?;
        complete &= done;
        scenarios.push(s);
    }
    let draws_run = (!complete).then(|| draws_run(spec, &scenarios));
    Ok(CampaignDoc {
        settings: settings(spec),
        shard: spec.shard.map(|s| {
            let r = s.range(spec.draws);
            SliceInfo {
                index: s.index,
                count: s.count,
                first: r.start,
                end: r.end,
            }
        }),
        interrupted: !complete,
        draws_run,
        scenarios,
    })
}

/// Every scenario of `spec` with the draws each selected controller finished in `done` (the
/// scenarios run, in `spec`'s order: a prefix of them).
fn draws_run(spec: &CampaignSpec, done: &[ScenarioResult]) -> Vec<ScenarioDraws> {
    spec.runs()
        .into_iter()
        .enumerate()
        .map(
            |(i, (control_hz, torque_bound, probability))| ScenarioDraws {
                control_hz,
                torque_bound,
                probability,
                draws: spec.range().len(),
                controllers: spec
                    .selection
                    .keys(control_hz.is_some())
                    .into_iter()
                    .map(|key| ControllerDraws {
                        controller: key.to_string(),
                        finished: done
                            .get(i)
                            .and_then(|s| s.controller(key))
                            .map_or(0, |c| c.draws.len()),
                    })
                    .collect(),
            },
        )
        .collect()
}

fn settings(spec: &CampaignSpec) -> Settings {
    let drivetrain = spec.model_run.is_none();
    Settings {
        draws: spec.draws,
        seed: spec.seed,
        duration_s: drivetrain.then_some(spec.duration),
        disturbances: drivetrain.then_some(spec.disturbances),
        controllers: spec.controllers.clone(),
        tune_draws: drivetrain.then_some(spec.tune_draws),
        tune_steps: drivetrain.then_some(spec.tune_steps),
        config: spec.cfg.clone(),
        model_loop: spec.model_run.clone(),
    }
}

/// The configuration with a scenario's torque bound.
pub fn with_bound(cfg: &Config, bound: f64) -> Config {
    let mut c = cfg.clone();
    c.mpc.torque_min = -bound;
    c.mpc.torque_max = bound;
    c
}

/// One scenario (at the constraints' probability `p`, if given); the flag is false when an
/// interruption left draws undone.
fn run_scenario(
    spec: &CampaignSpec,
    all: &PriorDraws,
    (rate, bound, p): (Option<f64>, Option<f64>, Option<f64>),
    hooks: &Hooks,
) -> Result<(ScenarioResult, bool), ConfigError> {
    let sel = spec.selection;
    let mut c = match bound {
        Some(b) => with_bound(&spec.cfg, b),
        None => spec.cfg.clone(),
    };
    if let Some(p) = p {
        c = c.with_constraint_probability(p);
    }
    let hz = rate.unwrap_or(f64::NAN);
    let mine = DrawSet::slice(all, spec.range());
    let run = |cfg: &Config, kind: Kind| -> Result<ControllerResult, ConfigError> {
        if let Some(m) = &spec.model_run {
            let draws = run_model_draws(cfg, kind, m, mine, hooks.tick, hooks.stop)?;
            return Ok(ControllerResult::new(kind.name().into(), None, draws, true));
        }
        let draws = run_controller_draws(
            cfg,
            kind,
            spec.duration,
            hz,
            mine,
            &spec.disturbances,
            hooks.tick,
            hooks.stop,
        )?;
        Ok(ControllerResult::new(
            kind.name().into(),
            Some(cfg.mpc.r_weight),
            draws,
            false,
        ))
    };
    let robust = (sel.robust || sel.energy_matched)
        .then(|| run(&c, Kind::Robust))
        .transpose()?;
    let nominal = sel.nominal.then(|| run(&c, Kind::Nominal)).transpose()?;
    let nominal_energy_matched = match (&robust, sel.energy_matched && rate.is_some()) {
        (Some(robust), true) => match energy_matched_weight(spec, all, &c, hz, robust, hooks)? {
            Some(r) => {
                let mut tuned = c.clone();
                tuned.mpc.r_weight = r;
                let mut m = run(&tuned, Kind::Nominal)?;
                m.mode = "nominal, energy-matched".into();
                Some(m)
            }
            None => None,
        },
        _ => None,
    };
    let adaptive = sel.adaptive.then(|| run(&c, Kind::Adaptive)).transpose()?;
    let oracle = sel.oracle.then(|| run(&c, Kind::Oracle)).transpose()?;
    let robust_mean = sel
        .robust_mean
        .then(|| run(&c, Kind::RobustMean))
        .transpose()?;
    let robust_nodes = sel
        .robust_nodes
        .then(|| run(&c, Kind::RobustNodes))
        .transpose()?;
    let robust_quantile = sel
        .robust_quantile
        .then(|| run(&c, Kind::RobustQuantile))
        .transpose()?;
    let robust_unconstrained = sel
        .robust_unconstrained
        .then(|| run(&c, Kind::RobustUnconstrained))
        .transpose()?;
    let complete = [
        &robust,
        &nominal,
        &nominal_energy_matched,
        &adaptive,
        &oracle,
        &robust_mean,
        &robust_nodes,
        &robust_quantile,
        &robust_unconstrained,
    ]
    .iter()
    .all(|c| c.as_ref().is_none_or(|c| c.draws.len() == mine.len()))
        && (!sel.energy_matched || nominal_energy_matched.is_some());
    let nonempty = |c: Option<ControllerResult>| c.filter(|c| !c.draws.is_empty());
    let mut s = ScenarioResult {
        control_hz: rate,
        torque_bound: bound,
        probability: p,
        robust: if sel.robust { nonempty(robust) } else { None },
        nominal: nonempty(nominal),
        nominal_energy_matched: nonempty(nominal_energy_matched),
        adaptive: nonempty(adaptive),
        oracle: nonempty(oracle),
        robust_mean: nonempty(robust_mean),
        robust_nodes: nonempty(robust_nodes),
        robust_quantile: nonempty(robust_quantile),
        robust_unconstrained: nonempty(robust_unconstrained),
        criteria: None,
    };
    s.criteria = criteria(&s, &spec.cfg)?;
    Ok((s, complete))
}

/// The energy-matched nominal MPC's control weight: bisection on the tuning draws (without
/// disturbances: R is a property of the controller) towards the robust MPC's mean energy on
/// those draws (with the campaign's disturbances). `None` if interrupted.
fn energy_matched_weight(
    spec: &CampaignSpec,
    all: &PriorDraws,
    cfg: &Config,
    hz: f64,
    robust: &ControllerResult,
    hooks: &Hooks,
) -> Result<Option<f64>, ConfigError> {
    let tune = spec.tune_range();
    let Some(target) = robust_energy_on(spec, all, cfg, hz, tune.clone(), &robust.draws, hooks)?
    else {
        return Ok(None);
    };
    energy_matched_r(
        cfg,
        target,
        spec.duration,
        hz,
        DrawSet::slice(all, tune),
        spec.tune_steps,
        hooks.tick,
        hooks.stop,
    )
}

/// The robust MPC's mean energy on the draws `tune`: from `have` where this slice ran them,
/// otherwise run here; summed in index order (the same number in every slice). `None` if
/// interrupted.
fn robust_energy_on(
    spec: &CampaignSpec,
    all: &PriorDraws,
    cfg: &Config,
    hz: f64,
    tune: Range<usize>,
    have: &[DrawResult],
    hooks: &Hooks,
) -> Result<Option<f64>, ConfigError> {
    let mut energy: Vec<Option<f64>> = vec![None; tune.len()];
    for d in have.iter().filter(|d| tune.contains(&d.draw)) {
        energy[d.draw - tune.start] = d.energy;
    }
    for gap in missing_ranges(&energy) {
        let range = tune.start + gap.start..tune.start + gap.end;
        let extra = run_controller_draws(
            cfg,
            Kind::Robust,
            spec.duration,
            hz,
            DrawSet::slice(all, range),
            &spec.disturbances,
            hooks.tick,
            hooks.stop,
        )?;
        for d in extra {
            energy[d.draw - tune.start] = d.energy;
        }
    }
    let values: Option<Vec<f64>> = energy.into_iter().collect();
    Ok(values.map(|v| v.iter().sum::<f64>() / v.len().max(1) as f64))
}

/// The maximal runs of `None` in `v`, as index ranges.
fn missing_ranges<T>(v: &[Option<T>]) -> Vec<Range<usize>> {
    let mut out: Vec<Range<usize>> = Vec::new();
    for (i, x) in v.iter().enumerate() {
        if x.is_some() {
            continue;
        }
        match out.last_mut() {
            Some(r) if r.end == i => r.end = i + 1,
            _ => out.push(i..i + 1),
        }
    }
    out
}

/// The adaptive MPC's criteria when adaptive, oracle, nominal and robust all ran, over the
/// draws all four finished (all of them unless interrupted), and the rest angle is uncertain
/// (the criteria's "ends" are those of the rest angle's prior).
fn criteria(s: &ScenarioResult, cfg: &Config) -> Result<Option<AdaptiveCriteria>, ConfigError> {
    let (Some(ad), Some(or), Some(no), Some(ro)) = (&s.adaptive, &s.oracle, &s.nominal, &s.robust)
    else {
        return Ok(None);
    };
    let Some(support) = parameter_support(cfg, "rest_angle")? else {
        return Ok(None);
    };
    let sets = [&ad.draws, &or.draws, &no.draws, &ro.draws];
    let common = |d: &DrawResult| sets.iter().all(|s| s.iter().any(|x| x.draw == d.draw));
    let pick = |v: &[DrawResult]| v.iter().filter(|d| common(d)).cloned().collect::<Vec<_>>();
    Ok(Some(adaptive_criteria(
        &pick(&ad.draws),
        &pick(&or.draws),
        &pick(&no.draws),
        &pick(&ro.draws),
        support,
    )))
}

/// Why slices cannot be merged (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct MergeError(pub String);

fn merge_error(msg: impl Into<String>) -> MergeError {
    MergeError(msg.into())
}

/// Joins the documents of a campaign's slices (`(file name, document)`) into the document one
/// run over all draws writes: the draws in index order, summaries and criteria computed from
/// them. Refuses documents of different settings, interrupted runs, draws that appear in two
/// documents (overlapping slices) and draws that appear in none (a slice is missing).
pub fn merge(files: &[(String, CampaignDoc)]) -> Result<CampaignDoc, MergeError> {
    let (first_name, first) = files
        .first()
        .ok_or_else(|| merge_error("no campaign documents to merge"))?;
    for (name, doc) in files {
        if doc.interrupted {
            return Err(merge_error(format!(
                "{name} is an interrupted run: it lacks draws; run its slice again"
            )));
        }
        check_same_settings((first_name, first), (name, doc))?;
    }
    let settings = first.settings.clone();
    let scenarios = (0..first.scenarios.len())
        .map(|k| merge_scenario(files, k, &settings))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CampaignDoc {
        settings,
        shard: None,
        interrupted: false,
        draws_run: None,
        scenarios,
    })
}

/// Two documents of the same campaign: equal settings and the same scenarios and controllers.
fn check_same_settings(a: (&str, &CampaignDoc), b: (&str, &CampaignDoc)) -> Result<(), MergeError> {
    let differ = |what: String| {
        merge_error(format!(
            "{} and {} are not slices of one campaign: {what}",
            a.0, b.0
        ))
    };
    for ((key, x), (_, y)) in
        a.1.settings
            .entries()
            .into_iter()
            .zip(b.1.settings.entries())
    {
        if x != y {
            return Err(differ(if key == "config" {
                "their configurations differ".into()
            } else {
                format!("{key} is {x} in one and {y} in the other")
            }));
        }
    }
    let (sa, sb) = (&a.1.scenarios, &b.1.scenarios);
    if sa.len() != sb.len() {
        return Err(differ(format!(
            "{} scenarios against {}",
            sa.len(),
            sb.len()
        )));
    }
    for (x, y) in sa.iter().zip(sb) {
        let shape = |s: &ScenarioResult| {
            let controllers: Vec<(&str, Option<u64>)> = s
                .controllers()
                .map(|(k, c)| (k, c.r_weight.map(f64::to_bits)))
                .collect();
            (
                s.control_hz.map(f64::to_bits),
                s.torque_bound.map(f64::to_bits),
                s.probability.map(f64::to_bits),
                controllers,
            )
        };
        if shape(x) != shape(y) {
            return Err(differ(match (x.control_hz, x.torque_bound) {
                (Some(hz), Some(bound)) => format!(
                    "the scenario {} Hz, +-{} has other controllers or control weights",
                    Value::from(hz),
                    Value::from(bound)
                ),
                _ => "a run has other controllers".into(),
            }));
        }
    }
    Ok(())
}

/// Scenario `k` of the merged document: the first file's, with every controller's draws from
/// all files and the summaries and criteria computed again.
fn merge_scenario(
    files: &[(String, CampaignDoc)],
    k: usize,
    settings: &Settings,
) -> Result<ScenarioResult, MergeError> {
    let mut s = files[0].1.scenarios[k].clone();
    s.criteria = None;
    for (key, slot) in s.slots_mut() {
        if let Some(head) = slot.take() {
            let draws = merged_draws(files, k, key, settings.draws)?;
            let model = settings.model_loop.is_some();
            *slot = Some(ControllerResult::new(
                head.mode,
                head.r_weight,
                draws,
                model,
            ));
        }
    }
    s.criteria = criteria(&s, &settings.config).map_err(|e| merge_error(e.to_string()))?;
    Ok(s)
}

/// One controller's draws of scenario `k` from every file, in index order; each of the
/// `total` draws exactly once.
fn merged_draws(
    files: &[(String, CampaignDoc)],
    k: usize,
    key: &str,
    total: usize,
) -> Result<Vec<DrawResult>, MergeError> {
    let mut slots: Vec<Option<(&DrawResult, &str)>> = vec![None; total];
    for (name, doc) in files {
        let draws = doc.scenarios[k]
            .controller(key)
            .map_or(&[][..], |c| c.draws.as_slice());
        for d in draws {
            let slot = slots.get_mut(d.draw).ok_or_else(|| {
                merge_error(format!(
                    "{name}: draw {} is outside the campaign's {total} draws",
                    d.draw
                ))
            })?;
            if let Some((_, other)) = slot {
                return Err(merge_error(format!(
                    "draw {} is in both {other} and {name}: the slices overlap",
                    d.draw
                )));
            }
            *slot = Some((d, name));
        }
    }
    let missing = missing_ranges(&slots);
    if !missing.is_empty() {
        let list: Vec<String> = missing
            .iter()
            .map(|r| format!("{}..{}", r.start, r.end))
            .collect();
        return Err(merge_error(format!(
            "draws {} (of {key}) are in none of the files: a slice is missing",
            list.join(", ")
        )));
    }
    Ok(slots
        .into_iter()
        .flatten()
        .map(|(d, _)| d.clone())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_disjoint_and_cover_every_draw() {
        for draws in [0, 1, 7, 10, 1000] {
            for count in 1..=9 {
                let mut next = 0;
                for index in 1..=count {
                    let r = Shard { index, count }.range(draws);
                    assert_eq!(r.start, next, "{draws} draws, {index}/{count}");
                    assert!(r.len() <= draws / count + 1);
                    next = r.end;
                }
                assert_eq!(next, draws);
            }
        }
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        for bad in ["0/4", "5/4", "4", "a/b", "1/0", ""] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn lists_and_scenarios_parse_or_name_the_problem() {
        let s = Selection::parse("robust, oracle").unwrap();
        assert!(s.robust && s.oracle && !s.nominal);
        assert!(Selection::parse("robust,magic")
            .unwrap_err()
            .to_string()
            .contains("magic"));
        assert!(Selection::parse(" , ").is_err());
        assert_eq!(parse_scenario("50:1.5"), Ok((50.0, 1.5)));
        assert!(parse_scenario("2000:3")
            .unwrap_err()
            .to_string()
            .contains("1000 Hz"));
        assert!(parse_scenario("100").is_err());
        assert!(parse_scenario("100:-1")
            .unwrap_err()
            .to_string()
            .contains("torque bound"));
    }

    #[test]
    fn missing_ranges_are_maximal_runs() {
        let v = [None, None, Some(1), None, Some(2), None];
        assert_eq!(missing_ranges(&v), vec![0..2, 3..4, 5..6]);
        assert!(missing_ranges(&[Some(0)]).is_empty());
    }

    fn spec(draws: usize, shard: Option<Shard>) -> CampaignSpec {
        CampaignSpec {
            cfg: Config::paper(),
            draws,
            seed: 5,
            duration: 1.0,
            scenarios: vec![(50.0, 3.0)],
            probabilities: vec![],
            controllers: "robust,nominal,energy-matched".into(),
            selection: Selection::parse("robust,nominal,energy-matched").unwrap(),
            disturbances: Disturbances::default(),
            tune_draws: 2,
            tune_steps: 2,
            shard,
            model_run: None,
        }
    }

    fn count_loops(spec: &CampaignSpec) -> (CampaignDoc, u64) {
        let n = std::sync::atomic::AtomicU64::new(0);
        let tick = || {
            n.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        let hooks = Hooks {
            tick: &tick,
            stop: &|| false,
        };
        let doc = run(spec, &hooks).unwrap();
        (doc, n.into_inner())
    }

    #[test]
    fn two_slices_merge_into_the_whole_run_and_the_loop_count_is_exact() {
        let whole = spec(3, None);
        let (all, loops) = count_loops(&whole);
        assert_eq!(loops, whole.loops());
        assert!(!all.interrupted);
        assert!(all.draws_run.is_none());
        assert!(!all.to_json().contains("draws_run"));
        let mut files = Vec::new();
        for index in 1..=2 {
            let s = spec(3, Some(Shard { index, count: 2 }));
            let (doc, loops) = count_loops(&s);
            assert_eq!(loops, s.loops(), "slice {index}");
            let name = format!("slice{index}.json");
            let read = CampaignDoc::parse(&name, &doc.to_json()).unwrap();
            files.push((name, read));
        }
        let merged = merge(&files).unwrap();
        assert_eq!(merged.to_json(), all.to_json());
        // The slice without the tuning draws tuned the same weight.
        let r = |d: &CampaignDoc| {
            let matched = d.scenarios[0].nominal_energy_matched.as_ref();
            matched.expect("the energy-matched MPC").r_weight
        };
        assert_eq!(r(&files[0].1), r(&files[1].1));

        files.pop();
        let e = merge(&files).unwrap_err().to_string();
        assert!(e.contains("a slice is missing"), "{e}");
        files.push(files[0].clone());
        let e = merge(&files).unwrap_err().to_string();
        assert!(e.contains("overlap"), "{e}");
    }

    #[test]
    fn an_interrupted_run_keeps_its_finished_draws_and_is_marked() {
        let s = spec(4, None);
        let done = std::sync::atomic::AtomicU64::new(0);
        let tick = || {
            done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        };
        // Stop once three closed loops have finished (within the robust MPC's four draws).
        let stop = || done.load(std::sync::atomic::Ordering::Relaxed) >= 3;
        let doc = run(
            &s,
            &Hooks {
                tick: &tick,
                stop: &stop,
            },
        )
        .unwrap();
        assert!(doc.interrupted);
        let robust = doc.scenarios[0].robust.as_ref().expect("robust draws");
        // Draws already started when the flag turned finish; none starts after it.
        assert!(robust.draws.len() >= 3, "{}", robust.draws.len());
        assert!(
            doc.scenarios[0].nominal.is_none(),
            "no nominal draw should start"
        );
        assert_eq!(robust.summary.draws, robust.draws.len());
        assert!(doc.scenarios[0].nominal_energy_matched.is_none());
        // Every selected controller's count, the unfinished ones too.
        let ran = doc
            .draws_run
            .as_ref()
            .expect("the draws each controller ran");
        assert_eq!(ran.len(), 1);
        assert_eq!(
            (ran[0].control_hz, ran[0].torque_bound),
            (Some(50.0), Some(3.0))
        );
        assert_eq!(ran[0].draws, 4);
        let counts: Vec<(&str, usize)> = ran[0]
            .controllers
            .iter()
            .map(|c| (c.controller.as_str(), c.finished))
            .collect();
        assert_eq!(
            counts,
            [
                ("robust", robust.draws.len()),
                ("nominal", 0),
                ("nominal_energy_matched", 0)
            ]
        );
        let read = CampaignDoc::parse("i.json", &doc.to_json()).unwrap();
        assert!(read.interrupted);
        assert_eq!(read.draws_run, doc.draws_run);
        let e = merge(&[("i.json".into(), read)]).unwrap_err().to_string();
        assert!(e.contains("interrupted"), "{e}");
    }

    /// A small CSTR campaign at p = 0.95: every controller's draws name alpha and beta inside
    /// their supports; each controller's aggregate violation is the one recomputed from the
    /// draws' trajectories (T_R > 140 after a control period); the document has the model's keys
    /// instead of the drivetrain's; two slices merge into the whole run.
    #[test]
    fn a_small_cstr_campaign_runs_and_its_violations_match_its_trajectories() {
        let cfg = Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/cstr.toml"
        ))))
        .unwrap();
        let list = "robust,robust-unconstrained,nominal";
        let spec = |shard| CampaignSpec {
            model_run: Some(ModelRun::new(&cfg, 20, 10, Default::default())),
            scenarios: vec![],
            probabilities: vec![0.95],
            controllers: list.into(),
            selection: Selection::parse(list).unwrap(),
            cfg: cfg.clone(),
            ..spec(3, shard)
        };
        let whole = spec(None);
        let (doc, loops) = count_loops(&whole);
        assert_eq!(loops, whole.loops());
        assert_eq!(loops, 9);
        assert_eq!(doc.scenarios.len(), 1);
        let s = &doc.scenarios[0];
        assert_eq!(
            (s.control_hz, s.torque_bound, s.probability),
            (None, None, Some(0.95))
        );
        let keys: Vec<&str> = s.controllers().map(|(k, _)| k).collect();
        assert_eq!(keys, ["robust", "nominal", "robust_unconstrained"]);
        for (key, c) in s.controllers() {
            assert_eq!(c.draws.len(), 3, "{key}");
            assert_eq!(c.r_weight, None);
            assert!(c.summary.cost_p95.is_some() && c.summary.energy_mean.is_none());
            let (mut steps, mut over, mut any, mut worst) = (0, 0, 0, 0.0f64);
            for d in &c.draws {
                let (alpha, beta) = (d.parameters["alpha"], d.parameters["beta"]);
                assert!((0.95..=1.05).contains(&alpha), "{key}: alpha {alpha}");
                assert!((0.9..=1.1).contains(&beta), "{key}: beta {beta}");
                let x = &d.trajectory.as_ref().expect("trajectories").x;
                let excess: Vec<f64> = x.iter().map(|x| x[2] - 140.0).collect();
                let n = excess.iter().filter(|e| **e > 0.0).count();
                steps += x.len();
                over += n;
                any += usize::from(n > 0);
                worst = excess.iter().copied().fold(worst, f64::max);
            }
            let v = c.violation.expect("T_R <= 140 measured");
            assert!(
                (v.time_fraction - over as f64 / steps as f64).abs() < 1e-15,
                "{key}"
            );
            assert!((v.draws_fraction - any as f64 / 3.0).abs() < 1e-15, "{key}");
            assert_eq!(v.max_excess, worst.max(0.0), "{key}");
        }
        // The same draws for every controller.
        let drawn = |k: &str| -> Vec<_> {
            let c = s.controller(k).unwrap();
            c.draws.iter().map(|d| d.parameters.clone()).collect()
        };
        assert_eq!(drawn("robust"), drawn("nominal"));
        let json: Value = serde_json::from_str(&doc.to_json()).unwrap();
        for absent in ["duration_s", "disturbances", "tune_draws", "tune_steps"] {
            assert!(json.get(absent).is_none(), "{absent}");
        }
        assert_eq!(json["model_loop"]["model"], "cstr");
        assert_eq!(json["model_loop"]["steps"], 20);
        let d0 = &json["scenarios"][0]["robust"]["draws"][0];
        for absent in ["rest_angle", "energy", "rotated", "trajectory"] {
            assert!(d0.get(absent).is_none(), "{absent}");
        }
        let files: Vec<(String, CampaignDoc)> = (1..=2)
            .map(|index| {
                let (d, _) = count_loops(&spec(Some(Shard { index, count: 2 })));
                let name = format!("cstr{index}.json");
                let read = CampaignDoc::parse(&name, &d.to_json()).unwrap();
                (name, read)
            })
            .collect();
        assert_eq!(merge(&files).unwrap().to_json(), doc.to_json());
    }
}
