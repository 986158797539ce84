//! A campaign's JSON document ([`CampaignDoc`]): its settings, per scenario each controller's
//! draws and summaries ([`ScenarioResult`], its controllers keyed by [`Kind`]), the slice a
//! `--shard` run holds, and how far an interrupted run got ([`ScenarioDraws`]).
//!
//! The JSON is the format of the recorded campaigns (`tests/data/campaign_*`): a scenario's
//! controllers are its keys [`Kind::key`], in [`Kind::all`]'s order, each present only when it
//! ran ([`Results`] writes and reads them so).

use super::kind::{Kind, KINDS};
use super::prior::parameter_support;
use super::record::DrawResult;
use super::run::ModelRun;
use super::summary::{
    adaptive_criteria, summarise, summarise_model, summarise_violation, AdaptiveCriteria,
    CampaignSummary, ViolationSummary,
};
use crate::config::{Config, ConfigError};
use crate::mpc::Disturbances;
use serde::de::{IgnoredAny, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;

/// One controller's draws in a scenario and their summary.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ControllerResult {
    /// Which controller, written as its [`Kind::mode`] label: `robust`, `nominal`,
    /// `nominal, energy-matched`, `adaptive`, `oracle`, `robust-mean`, `robust-nodes`,
    /// `robust-quantile` or `robust-unconstrained`.
    #[serde(with = "super::kind::as_mode")]
    pub mode: Kind,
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
    pub fn new(mode: Kind, r_weight: Option<f64>, draws: Vec<DrawResult>, model: bool) -> Self {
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

/// A scenario's controllers, by kind (absent: not selected, or no draw finished). In JSON, a
/// map from [`Kind::key`] to the result, in [`Kind::all`]'s order, absent ones left out.
#[derive(Clone, Debug, Default)]
pub struct Results([Option<ControllerResult>; KINDS]);

impl Results {
    /// The result of `kind`, if it ran.
    pub fn get(&self, kind: Kind) -> Option<&ControllerResult> {
        self.0[kind.index()].as_ref()
    }

    /// The place of `kind`'s result, present or not.
    pub fn slot_mut(&mut self, kind: Kind) -> &mut Option<ControllerResult> {
        &mut self.0[kind.index()]
    }

    /// The results present, in the document's order.
    pub fn iter(&self) -> impl Iterator<Item = (Kind, &ControllerResult)> {
        Kind::all()
            .into_iter()
            .zip(&self.0)
            .filter_map(|(k, c)| c.as_ref().map(|c| (k, c)))
    }
}

impl Serialize for Results {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(None)?;
        for (kind, c) in self.iter() {
            map.serialize_entry(kind.key(), c)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Results {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ByKey;
        impl<'de> Visitor<'de> for ByKey {
            type Value = Results;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a scenario's controllers by key")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Results, A::Error> {
                let mut out = Results::default();
                while let Some(key) = map.next_key::<String>()? {
                    // Keys of no controller are ignored, as the fields' derive did.
                    match Kind::from_key(&key) {
                        Some(kind) => *out.slot_mut(kind) = Some(map.next_value()?),
                        None => {
                            map.next_value::<IgnoredAny>()?;
                        }
                    }
                }
                Ok(out)
            }
        }
        d.deserialize_map(ByKey)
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
    /// Each controller that ran, by kind (in JSON: the scenario's keys [`Kind::key`]).
    #[serde(flatten)]
    pub results: Results,
    /// The adaptive MPC's criteria (with adaptive, oracle, nominal and robust all run), over
    /// the draws all four finished.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub criteria: Option<AdaptiveCriteria>,
}

impl ScenarioResult {
    /// The controllers present, in the document's order.
    pub fn controllers(&self) -> impl Iterator<Item = (Kind, &ControllerResult)> {
        self.results.iter()
    }

    /// The controller `kind`, if it ran.
    pub fn get(&self, kind: Kind) -> Option<&ControllerResult> {
        self.results.get(kind)
    }

    /// The controller of JSON key `key`, if it ran.
    pub fn controller(&self, key: &str) -> Option<&ControllerResult> {
        Kind::from_key(key).and_then(|k| self.get(k))
    }

    /// `100 Hz, +-3` (and `, p = 0.9` for a `--probability` run); another model's run:
    /// `p = 0.9` or `configured p`.
    pub fn name(&self) -> String {
        run_name(self.control_hz, self.torque_bound, self.probability)
    }

    /// The adaptive MPC's criteria when adaptive, oracle, nominal and robust all ran, over the
    /// draws all four finished (all of them unless interrupted), and the rest angle is
    /// uncertain (the criteria's "ends" are those of the rest angle's prior).
    pub fn criteria_of(&self, cfg: &Config) -> Result<Option<AdaptiveCriteria>, ConfigError> {
        let of = |k| self.get(k);
        let (Some(ad), Some(or), Some(no), Some(ro)) = (
            of(Kind::Adaptive),
            of(Kind::Oracle),
            of(Kind::Nominal),
            of(Kind::Robust),
        ) else {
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
}

/// A scenario's name from its rate, bound and probability (see [`ScenarioResult::name`]).
pub fn run_name(
    control_hz: Option<f64>,
    torque_bound: Option<f64>,
    probability: Option<f64>,
) -> String {
    let rate = match (control_hz, torque_bound) {
        (Some(hz), Some(bound)) => Some(format!("{hz} Hz, +-{bound}")),
        _ => None,
    };
    match (rate, probability) {
        (Some(r), Some(p)) => format!("{r}, p = {p}"),
        (Some(r), None) => r,
        (None, Some(p)) => format!("p = {p}"),
        (None, None) => "configured p".into(),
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
    pub(crate) fn entries(&self) -> [(&'static str, Value); 9] {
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

impl ScenarioDraws {
    /// The scenario's name as in the table ([`run_name`]).
    pub fn name(&self) -> String {
        run_name(self.control_hz, self.torque_bound, self.probability)
    }
}

/// Why slices cannot be merged, or a file is no campaign document (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct MergeError(pub String);

/// A [`MergeError`] saying `msg`.
pub(crate) fn merge_error(msg: impl Into<String>) -> MergeError {
    MergeError(msg.into())
}
