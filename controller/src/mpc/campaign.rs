//! A closed-loop Monte Carlo campaign: every uncertain parameter drawn from its prior, each
//! draw run through the exact in-process loop, in parallel over the cores: the drivetrain's
//! start-up scenario ([`super::closed_loop()`], [`run_controller_draws`]) or any model's loop
//! ([`super::model_loop_at`], [`run_model_draws`]). It compares controllers fairly: same draws,
//! same plant, same duration, same noise.

use super::closed_loop::closed_loop_measured;
use super::confidence::{clopper_pearson, cluster_interval, Interval};
use super::{model_loop_at, ModelLoopResult, MpcSettings};
use super::{ClosedLoopResult, ClosedLoopSpec, Disturbances, Mode, Violation};
use crate::config::{Config, ConfigError};
use crate::model::DrivetrainParams;
use crate::model::{Cstr, Describe, Drivetrain, FromParameters, ModelKind, REST_ANGLE};
use crate::noise::NoiseSpec;
use crate::ocp::{ConstraintMethod, Setpoint};
use crate::pce::physical_draws;
use crate::setup::Uncertainty;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A run "fails to rotate" when its final angle stays below this (one revolution from the
/// start of the ramp, as in the paper's Monte Carlo check).
pub const ROTATION_THRESHOLD: f64 = 2.0 * std::f64::consts::PI;

/// A controller of a campaign.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Controller {
    /// The gPC MPC against the prior ([`Mode::Robust`]).
    Robust,
    /// The nominal MPC ([`Mode::Nominal`]).
    Nominal,
    /// The adaptive gPC MPC ([`Mode::Adaptive`]).
    Adaptive,
    /// A nominal MPC given the plant's true parameters.
    Oracle,
    /// The robust MPC with every `[[constraint]]` imposed on the mean only.
    RobustMean,
    /// The robust MPC with every `[[constraint]]` imposed at every quadrature node.
    RobustNodes,
    /// The robust MPC with every `[[constraint]]` tightened to the expansion's sampled quantile.
    RobustQuantile,
    /// The robust MPC without the constraints (measured against them all the same).
    RobustUnconstrained,
}

/// A controller name outside [`Controller::parse`]'s list.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown controller \"{0}\" (robust | nominal | adaptive | oracle | robust-mean | \
     robust-nodes | robust-quantile | robust-unconstrained)"
)]
pub struct UnknownController(pub String);

impl Controller {
    /// Parses `robust` | `nominal` | `adaptive` | `oracle` | `robust-mean` | `robust-nodes` |
    /// `robust-quantile` | `robust-unconstrained`.
    pub fn parse(s: &str) -> Result<Self, UnknownController> {
        match s {
            "robust" => Ok(Self::Robust),
            "nominal" => Ok(Self::Nominal),
            "adaptive" => Ok(Self::Adaptive),
            "oracle" => Ok(Self::Oracle),
            "robust-mean" => Ok(Self::RobustMean),
            "robust-nodes" => Ok(Self::RobustNodes),
            "robust-quantile" => Ok(Self::RobustQuantile),
            "robust-unconstrained" => Ok(Self::RobustUnconstrained),
            other => Err(UnknownController(other.into())),
        }
    }

    /// The spelling of [`Controller::parse`].
    pub fn name(&self) -> &'static str {
        match self {
            Self::Robust => "robust",
            Self::Nominal => "nominal",
            Self::Adaptive => "adaptive",
            Self::Oracle => "oracle",
            Self::RobustMean => "robust-mean",
            Self::RobustNodes => "robust-nodes",
            Self::RobustQuantile => "robust-quantile",
            Self::RobustUnconstrained => "robust-unconstrained",
        }
    }

    /// One closed loop of this controller on a plant with the true parameters `parameters`
    /// (`(index, value)`, after the spec's rest angle), measured against the configuration's
    /// constraints.
    pub fn closed_loop(
        &self,
        cfg: &Config,
        spec: ClosedLoopSpec,
        disturbances: &Disturbances,
        parameters: &[(usize, f64)],
    ) -> Result<ClosedLoopResult, ConfigError> {
        let measure = cfg.chance_constraints();
        let run = |c: &Config, mode| {
            closed_loop_measured(c, mode, spec, disturbances, parameters, &measure)
        };
        match self {
            Self::Robust => run(cfg, Mode::Robust),
            Self::Nominal => run(cfg, Mode::Nominal),
            Self::Adaptive => run(cfg, Mode::Adaptive),
            Self::Oracle => {
                let mut c = cfg.clone();
                c.plant.rest_angle = spec.rest_angle;
                for &(i, v) in parameters {
                    set_parameter(&mut c.plant, i, v);
                }
                run(&c, Mode::Nominal)
            }
            Self::RobustMean => run(
                &cfg.with_constraint_method(ConstraintMethod::Mean),
                Mode::Robust,
            ),
            Self::RobustNodes => run(
                &cfg.with_constraint_method(ConstraintMethod::Nodes),
                Mode::Robust,
            ),
            Self::RobustQuantile => run(
                &cfg.with_constraint_method(ConstraintMethod::Quantile),
                Mode::Robust,
            ),
            Self::RobustUnconstrained => {
                let mut c = cfg.clone();
                c.constraint.clear();
                run(&c, Mode::Robust)
            }
        }
    }
}

impl Controller {
    /// The configuration and planning mode this controller runs on a model's plant whose
    /// uncertain parameters took the values `drawn` (by name): the oracle's model knows them.
    /// The adaptive MPC is the drivetrain's.
    pub fn model_config(
        &self,
        cfg: &Config,
        drawn: &BTreeMap<String, f64>,
    ) -> Result<(Config, Mode), ConfigError> {
        Ok(match self {
            Self::Robust => (cfg.clone(), Mode::Robust),
            Self::Nominal => (cfg.clone(), Mode::Nominal),
            Self::Oracle => {
                let mut c = cfg.clone();
                for (name, v) in drawn {
                    c.parameters.insert(name.clone(), *v);
                }
                (c, Mode::Nominal)
            }
            Self::RobustMean => (
                cfg.with_constraint_method(ConstraintMethod::Mean),
                Mode::Robust,
            ),
            Self::RobustNodes => (
                cfg.with_constraint_method(ConstraintMethod::Nodes),
                Mode::Robust,
            ),
            Self::RobustQuantile => (
                cfg.with_constraint_method(ConstraintMethod::Quantile),
                Mode::Robust,
            ),
            Self::RobustUnconstrained => {
                let mut c = cfg.clone();
                c.constraint.clear();
                (c, Mode::Robust)
            }
            Self::Adaptive => {
                return Err(ConfigError::Invalid {
                    key: "plant.model".into(),
                    message: format!(
                        "the adaptive MPC runs the drivetrain only, not model \"{}\"",
                        cfg.model.name()
                    ),
                })
            }
        })
    }
}

/// Sets parameter `index` (in [`crate::model::PARAMETER_NAMES`] order) of `p`.
fn set_parameter(p: &mut DrivetrainParams, index: usize, v: f64) {
    match index {
        0 => p.inertia = v,
        1 => p.radius = v,
        2 => p.stiffness = v,
        3 => p.damping = v,
        4 => p.distance = v,
        _ => p.rest_angle = v,
    }
}

/// Whole seconds at which the adaptive MPC's estimate is recorded: `t = 0, 1, ..., 10`.
pub const ESTIMATE_TIMES: usize = 11;

/// The adaptive MPC's estimate at `t = 0, 1, ..., 10` s (NaN past the run's end; JSON writes
/// NaN as `null`, and reading takes `null` back as NaN).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateTrace {
    /// Posterior mean.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub mean: [f64; ESTIMATE_TIMES],
    /// Lower end of the 99% credible interval.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub low99: [f64; ESTIMATE_TIMES],
    /// Upper end.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub high99: [f64; ESTIMATE_TIMES],
    /// Effective sample size.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub ess: [f64; ESTIMATE_TIMES],
}

impl EstimateTrace {
    /// From a closed loop's `[t, mean, low, high, ess]` rows: the first row at or after each
    /// whole second (the last row for the run's end if it is within 60 ms of it).
    pub fn from_rows(rows: &[[f64; 5]]) -> Option<Self> {
        if rows.is_empty() {
            return None;
        }
        let mut out = Self {
            mean: [f64::NAN; ESTIMATE_TIMES],
            low99: [f64::NAN; ESTIMATE_TIMES],
            high99: [f64::NAN; ESTIMATE_TIMES],
            ess: [f64::NAN; ESTIMATE_TIMES],
        };
        for k in 0..ESTIMATE_TIMES {
            // The run's last cycle is one period short of its end: it stands for the end.
            let found = rows.iter().find(|r| r[0] >= k as f64 - 1e-9).or_else(|| {
                rows.last()
                    .filter(|r| r[0] > k as f64 - 0.06 && r[0] < k as f64)
            });
            if let Some(r) = found {
                out.mean[k] = r[1];
                out.low99[k] = r[2];
                out.high99[k] = r[3];
                out.ess[k] = r[4];
            }
        }
        Some(out)
    }
}

/// One draw of a campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrawResult {
    /// The draw's index in the campaign (0-based): its parameters are the campaign's draw of
    /// that index and its noise seed the noise seed plus the index, whichever slice runs it.
    pub draw: usize,
    /// The drivetrain's rest angle (absent for another model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_angle: Option<f64>,
    /// The drawn value of every uncertain parameter, by name.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// The tracking cost: the drivetrain's `int |x - r|^2 dt`; another model's
    /// [`tracking_cost`] (a sum over its control periods).
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost: f64,
    /// The drivetrain's `int u^2 dt` (absent for another model).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub energy: Option<f64>,
    /// Whether the drivetrain's final angle passed [`ROTATION_THRESHOLD`] (absent for another
    /// model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotated: Option<bool>,
    /// Controller cycles whose solve failed.
    pub failed_cycles: usize,
    /// The adaptive MPC's estimate over time.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub estimate: Option<EstimateTrace>,
    /// With `[[constraint]]`: the true state against the constraints.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub violation: Option<Violation>,
    /// With `[[constraint]]`: cycles whose plan relaxed a soft constraint.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub softened_cycles: Option<usize>,
    /// With `[[constraint]]`: cycles whose hard constraints were infeasible.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub infeasible_cycles: Option<usize>,
    /// Another model's closed loop itself (its trajectories; not written to the JSON).
    #[serde(skip)]
    pub trajectory: Option<Box<ModelLoopResult>>,
}

/// The campaign's draws of every uncertain parameter from its prior.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorDraws {
    /// The uncertain parameters' indices in the model's parameter vector, in `[[uncertain]]`
    /// order.
    pub indices: Vec<usize>,
    /// Their names, in that order.
    pub names: Vec<&'static str>,
    /// Per draw, the value of each uncertain parameter (in that order).
    pub values: Vec<Vec<f64>>,
    /// Per draw, the plant's rest angle: drawn, or the configured one when it is not uncertain.
    pub rest_angles: Vec<f64>,
}

impl PriorDraws {
    /// The draws given by their rest angles alone (the rest angle the one uncertain parameter).
    pub fn rest_angles(angles: &[f64]) -> Self {
        Self {
            indices: vec![REST_ANGLE],
            names: vec![crate::model::PARAMETER_NAMES[REST_ANGLE]],
            values: angles.iter().map(|&a| vec![a]).collect(),
            rest_angles: angles.to_vec(),
        }
    }

    /// Number of draws.
    pub fn len(&self) -> usize {
        self.rest_angles.len()
    }

    /// No draw.
    pub fn is_empty(&self) -> bool {
        self.rest_angles.is_empty()
    }
}

/// Consecutive draws of a campaign: draw `first + i` has the rest angle `angles[i]` and the
/// uncertain parameters' values `values[i]`.
#[derive(Clone, Copy, Debug)]
pub struct DrawSet<'a> {
    /// Index of the first draw in the campaign.
    pub first: usize,
    /// The rest angles.
    pub angles: &'a [f64],
    /// The uncertain parameters' values, per draw.
    pub values: &'a [Vec<f64>],
    /// Their indices in the model's parameter vector.
    pub indices: &'a [usize],
    /// Their names.
    pub names: &'a [&'static str],
}

impl<'a> DrawSet<'a> {
    /// All of `draws`, from draw 0.
    pub fn all(draws: &'a PriorDraws) -> Self {
        Self::slice(draws, 0..draws.len())
    }

    /// The draws `range` (campaign indices) of the campaign's `all`.
    pub fn slice(all: &'a PriorDraws, range: std::ops::Range<usize>) -> Self {
        Self {
            first: range.start,
            angles: &all.rest_angles[range.clone()],
            values: &all.values[range],
            indices: &all.indices,
            names: &all.names,
        }
    }

    /// Number of draws.
    pub fn len(&self) -> usize {
        self.angles.len()
    }

    /// No draw at all.
    pub fn is_empty(&self) -> bool {
        self.angles.is_empty()
    }

    /// The `(index, value)` pairs of draw `k` of this set.
    fn parameters(&self, k: usize) -> Vec<(usize, f64)> {
        self.indices
            .iter()
            .copied()
            .zip(self.values[k].iter().copied())
            .collect()
    }

    /// The drawn values of draw `k` by parameter name.
    fn named(&self, k: usize) -> BTreeMap<String, f64> {
        self.names
            .iter()
            .zip(&self.values[k])
            .map(|(n, v)| (n.to_string(), *v))
            .collect()
    }
}

/// Never stop early (for [`run_controller_draws`]).
pub fn never_stop() -> bool {
    false
}

/// Statistics over the draws of one controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    /// Draws.
    pub draws: usize,
    /// Mean tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_mean: f64,
    /// Median tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_median: f64,
    /// 90th percentile of the tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_p90: f64,
    /// Largest tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_max: f64,
    /// 95th percentile of the tracking cost (another model's campaign; absent for the
    /// drivetrain's).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub cost_p95: Option<f64>,
    /// Mean control energy (the drivetrain's; absent for another model).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub energy_mean: Option<f64>,
    /// Fraction of draws that fail to rotate (the drivetrain's; absent for another model).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub fail_fraction: Option<f64>,
    /// Failed solves over all draws.
    pub failed_cycles: usize,
}

/// The constraints over the draws of one controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViolationSummary {
    /// Fraction of draws with at least one violating plant step.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub draws_fraction: f64,
    /// Violating plant steps over all plant steps inside the windows, all draws together.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub time_fraction: f64,
    /// The [95%](super::confidence::CONFIDENCE) interval of `draws_fraction` (Clopper-Pearson over the draws).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draws_interval: Option<Interval>,
    /// The [95%](super::confidence::CONFIDENCE) interval of `time_fraction`, the draws as clusters of steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_interval: Option<Interval>,
    /// The largest excess over a bound in any draw.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub max_excess: f64,
    /// Cycles whose plan relaxed a soft constraint, over all draws.
    pub softened_cycles: usize,
    /// Cycles whose hard constraints were infeasible, over all draws.
    pub infeasible_cycles: usize,
}

/// The constraint statistics of `draws` (`None` when they carry none: no constraints).
pub fn summarise_violation(draws: &[DrawResult]) -> Option<ViolationSummary> {
    let v: Vec<Violation> = draws.iter().filter_map(|d| d.violation).collect();
    if v.is_empty() {
        return None;
    }
    let steps: usize = v.iter().map(|x| x.steps).sum();
    let violating: usize = v.iter().map(|x| x.violating_steps).sum();
    let any = v.iter().filter(|x| x.any).count();
    let clusters: Vec<(usize, usize)> = v.iter().map(|x| (x.violating_steps, x.steps)).collect();
    Some(ViolationSummary {
        draws_fraction: any as f64 / v.len() as f64,
        time_fraction: violating as f64 / steps.max(1) as f64,
        draws_interval: clopper_pearson(any as f64, v.len() as f64),
        time_interval: cluster_interval(&clusters),
        max_excess: v.iter().fold(0.0, |m, x| m.max(x.max_excess)),
        softened_cycles: draws.iter().filter_map(|d| d.softened_cycles).sum(),
        infeasible_cycles: draws.iter().filter_map(|d| d.infeasible_cycles).sum(),
    })
}

/// `n` draws (seeded) of every uncertain parameter of the configured model from its
/// distribution: per draw, one sample of each in `[[uncertain]]` order from one seeded stream,
/// so that a configuration whose only uncertain parameter is the rest angle draws exactly
/// [`draw_rest_angles`]. The rest angles are the drivetrain's (the configured one where it is
/// not uncertain; unused for another model).
pub fn draw_parameters(cfg: &Config, n: usize, seed: u64) -> Result<PriorDraws, ConfigError> {
    let unc = Uncertainty::from_config(cfg)?;
    if unc.indices.is_empty() {
        return Err(ConfigError::Invalid {
            key: "uncertain".into(),
            message: "the campaign draws the uncertain parameters: configure at least one".into(),
        });
    }
    let values = physical_draws(&unc.dists, n, seed);
    let at = unc.indices.iter().position(|&i| i == REST_ANGLE);
    let rest_angles = values
        .iter()
        .map(|v| at.map_or(cfg.plant.rest_angle, |k| v[k]))
        .collect();
    let names = cfg.model.parameter_names();
    Ok(PriorDraws {
        names: unc.indices.iter().map(|&i| names[i]).collect(),
        indices: unc.indices,
        values,
        rest_angles,
    })
}

/// `n` rest angles drawn (seeded) from the configured rest-angle distribution.
pub fn draw_rest_angles(cfg: &Config, n: usize, seed: u64) -> Result<Vec<f64>, ConfigError> {
    let unc = Uncertainty::from_config(cfg)?;
    let k = unc
        .indices
        .iter()
        .position(|&i| i == REST_ANGLE)
        .ok_or_else(|| ConfigError::Invalid {
            key: "uncertain".into(),
            message: "the campaign needs an uncertain rest_angle".into(),
        })?;
    let draws = physical_draws(&unc.dists[k..=k], n, seed);
    Ok(draws.into_iter().map(|v| v[0]).collect())
}

/// Runs `controller` on every draw of `draws` (in parallel) with `disturbances`; draw `i` uses
/// the noise seed `disturbances.seed + i`, so every controller sees the same noise on a draw,
/// in whichever slice of the campaign it runs. A draw not yet started when `stop()` turns true
/// is skipped (an interrupted campaign): the result holds the finished draws, in index order.
#[allow(clippy::too_many_arguments)]
pub fn run_controller_draws(
    cfg: &Config,
    controller: Controller,
    duration: f64,
    control_hz: f64,
    draws: DrawSet,
    disturbances: &Disturbances,
    tick: &(dyn Fn() + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<DrawResult>, ConfigError> {
    let results: Vec<Option<DrawResult>> = draws
        .angles
        .par_iter()
        .enumerate()
        .map(|(k, &rest_angle)| {
            if stop() {
                return Ok(None);
            }
            let i = draws.first + k;
            let spec = ClosedLoopSpec {
                duration,
                plant_hz: 1000.0,
                control_hz,
                rest_angle,
            };
            let d = Disturbances {
                seed: disturbances.seed.wrapping_add(i as u64),
                ..*disturbances
            };
            let r = controller.closed_loop(cfg, spec, &d, &draws.parameters(k))?;
            tick();
            let constrained = r.violation.is_some();
            Ok(Some(DrawResult {
                draw: i,
                rest_angle: Some(rest_angle),
                parameters: draws.named(k),
                cost: r.cost,
                energy: Some(r.energy),
                rotated: Some(r.final_angle > ROTATION_THRESHOLD),
                failed_cycles: r.failed_cycles,
                estimate: EstimateTrace::from_rows(&r.estimates),
                violation: r.violation,
                softened_cycles: constrained.then_some(r.softened_cycles),
                infeasible_cycles: constrained.then_some(r.infeasible_cycles),
                trajectory: None,
            }))
        })
        .collect::<Result<_, ConfigError>>()?;
    Ok(results.into_iter().flatten().collect())
}

/// How a campaign runs a model other than the drivetrain: `steps` control periods of the MPC's
/// interval (`period`, the model's time unit) from `[initial] state`, `plant_substeps` RK4
/// steps of the plant per period, with the plant's `noise` (draw `i` uses the seed
/// `noise.seed + i`), exactly the loop of [`super::model_closed_loop`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelRun {
    /// The model.
    pub model: ModelKind,
    /// Control periods per closed loop.
    pub steps: usize,
    /// The control period (`[mpc] horizon / intervals`), in the model's time unit.
    pub period: f64,
    /// RK4 steps of the plant per control period.
    pub plant_substeps: usize,
    /// The plant's noise.
    pub noise: NoiseSpec,
}

impl ModelRun {
    /// `steps` periods of `plant_substeps` with `noise` for the model of `cfg`.
    pub fn new(cfg: &Config, steps: usize, plant_substeps: usize, noise: NoiseSpec) -> Self {
        Self {
            model: cfg.model,
            steps,
            period: cfg.mpc.horizon / cfg.mpc.intervals as f64,
            plant_substeps,
            noise,
        }
    }
}

/// The tracking cost of a model's closed loop: `sum_k sum_s w_s (x_s(t_k) - r_s)^2` over the
/// states after each control period `k = 1..steps`, with `r` the `[mpc] setpoint`s and
/// `w_s = q_s / max(q)` the `[mpc] q_weights` scaled so that the largest is 1 (equal weights
/// where none is positive). For the CSTR (`q = [0, 400, 0, 0]`, `C_b = 0.6`) it is
/// `sum_k (C_b(t_k) - 0.6)^2`, do-mpc's stage cost summed over the run.
pub fn tracking_cost(x: &[Vec<f64>], setpoint: &[f64], q: &[f64]) -> f64 {
    let top = q.iter().copied().fold(0.0f64, f64::max);
    let w = |s: usize| {
        if top > 0.0 {
            q.get(s).copied().unwrap_or(0.0) / top
        } else {
            1.0
        }
    };
    x.iter()
        .map(|x| {
            x.iter()
                .zip(setpoint)
                .enumerate()
                .map(|(s, (v, r))| w(s) * (v - r) * (v - r))
                .sum::<f64>()
        })
        .sum()
}

/// Runs `controller` on every draw of `draws` (in parallel) on the plant of the configured
/// model (any but the drivetrain's start-up scenario, which is [`run_controller_draws`]'s) for
/// `run`; each plant has the configured parameters with the draw's values, each record the
/// tracking cost ([`tracking_cost`]), the constraints of `cfg` measured on the true state after
/// every control period (whichever constraints the controller imposed) and the trajectories. A
/// draw not yet started when `stop()` turns true is skipped.
pub fn run_model_draws(
    cfg: &Config,
    controller: Controller,
    run: &ModelRun,
    draws: DrawSet,
    tick: &(dyn Fn() + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<DrawResult>, ConfigError> {
    match cfg.model {
        ModelKind::Drivetrain => {
            model_draws::<Drivetrain, 2, 1, 2, 3>(cfg, controller, run, draws, tick, stop)
        }
        ModelKind::Cstr => model_draws::<Cstr, 4, 2, 4, 5>(cfg, controller, run, draws, tick, stop),
    }
}

fn model_draws<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>(
    cfg: &Config,
    controller: Controller,
    run: &ModelRun,
    draws: DrawSet,
    tick: &(dyn Fn() + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Vec<DrawResult>, ConfigError>
where
    M: Describe<NX, NU> + FromParameters + Copy,
{
    let measure = cfg.chance_constraints();
    let reference = MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?.reference;
    let results: Vec<Option<DrawResult>> = (0..draws.len())
        .into_par_iter()
        .map(|k| {
            if stop() {
                return Ok(None);
            }
            let i = draws.first + k;
            let named = draws.named(k);
            let mut truth = cfg.parameter_vector();
            for (index, v) in draws.parameters(k) {
                truth[index] = v;
            }
            let (c, mode) = controller.model_config(cfg, &named)?;
            let noise = NoiseSpec {
                seed: run.noise.seed.wrapping_add(i as u64),
                ..run.noise.clone()
            };
            let r = model_loop_at::<M, NX, NU, NW, NG>(
                &c,
                mode,
                &truth,
                run.steps,
                run.plant_substeps,
                &noise,
            )?;
            tick();
            let violation = (!measure.is_empty()).then(|| {
                let mut v = Violation::default();
                for (t, x) in r.t.iter().zip(&r.x) {
                    let x: [f64; NX] = std::array::from_fn(|s| x[s]);
                    v.count_against(&measure, x, *t, &reference);
                }
                v
            });
            let constrained = violation.is_some();
            Ok(Some(DrawResult {
                draw: i,
                rest_angle: None,
                parameters: named,
                cost: tracking_cost(&r.x, &reference.0, &cfg.mpc.q_weights),
                energy: None,
                rotated: None,
                failed_cycles: r.failed_cycles,
                estimate: None,
                violation,
                softened_cycles: constrained.then_some(r.softened_cycles),
                infeasible_cycles: constrained.then_some(r.infeasible_cycles),
                trajectory: Some(Box::new(r)),
            }))
        })
        .collect::<Result<_, ConfigError>>()?;
    Ok(results.into_iter().flatten().collect())
}

/// The criteria for the adaptive MPC, from the same draws of each controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveCriteria {
    /// Median cost of the adaptive MPC over the oracle's (target: at most 1.1).
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub median_ratio_to_oracle: f64,
    /// Median cost of the adaptive over the nominal MPC on the draws in the lowest 10% of the
    /// support (target: at most 0.7), and the draws there.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub low_end_ratio_to_nominal: f64,
    /// The same in the highest 10% of the support.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub high_end_ratio_to_nominal: f64,
    /// The same over both ends together.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub ends_ratio_to_nominal: f64,
    /// Draws in the low and the high end.
    pub end_draws: (usize, usize),
    /// Largest per-draw cost ratio adaptive / robust (target: at most 1.05), and its rest angle.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub worst_ratio_to_robust: f64,
    /// The rest angle of that draw.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub worst_ratio_rest_angle: f64,
    /// Draws on which the adaptive MPC costs more than 1.05 times the robust one.
    pub draws_worse_than_robust_by_5_percent: usize,
    /// Fraction of draws whose 99% interval contains the true rest angle at `t = 0, 1, .., 10` s
    /// (target: at least 0.97 at 5 s).
    #[serde(deserialize_with = "crate::nan_serde::vec_f64_or_nan")]
    pub coverage: Vec<f64>,
    /// Median effective sample size of the posterior at `t = 0, 1, .., 10` s.
    #[serde(deserialize_with = "crate::nan_serde::vec_f64_or_nan")]
    pub ess_median: Vec<f64>,
    /// Median width of the 99% interval at `t = 0, 1, .., 10` s.
    #[serde(deserialize_with = "crate::nan_serde::vec_f64_or_nan")]
    pub width_median: Vec<f64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| !x.is_nan());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The adaptive campaign's criteria from draw-aligned results (`adaptive[i]`, `oracle[i]`, ... share
/// the rest angle); `support` is the prior's support (its outer 10% on each side are the
/// "ends").
pub fn adaptive_criteria(
    adaptive: &[DrawResult],
    oracle: &[DrawResult],
    nominal: &[DrawResult],
    robust: &[DrawResult],
    support: (f64, f64),
) -> AdaptiveCriteria {
    let angle = |d: &DrawResult| d.rest_angle.unwrap_or(f64::NAN);
    let cost = |d: &[DrawResult]| d.iter().map(|r| r.cost).collect::<Vec<_>>();
    let width = support.1 - support.0;
    let (lo_cut, hi_cut) = (support.0 + 0.1 * width, support.1 - 0.1 * width);
    let pick = |d: &[DrawResult], f: &dyn Fn(f64) -> bool| {
        d.iter()
            .filter(|r| f(angle(r)))
            .map(|r| r.cost)
            .collect::<Vec<_>>()
    };
    let low = |x: f64| x < lo_cut;
    let high = |x: f64| x > hi_cut;
    let ends = |x: f64| x < lo_cut || x > hi_cut;
    let ratio = |f: &dyn Fn(f64) -> bool| median(pick(adaptive, f)) / median(pick(nominal, f));
    let (mut worst, mut worst_angle, mut worse) = (f64::NEG_INFINITY, f64::NAN, 0);
    for (a, r) in adaptive.iter().zip(robust) {
        let q = a.cost / r.cost;
        if q > worst {
            worst = q;
            worst_angle = angle(a);
        }
        if q > 1.05 {
            worse += 1;
        }
    }
    let at = |f: &dyn Fn(&EstimateTrace, f64) -> f64| {
        adaptive
            .iter()
            .filter_map(|d| d.estimate.map(|e| f(&e, angle(d))))
            .collect::<Vec<_>>()
    };
    let coverage = (0..ESTIMATE_TIMES)
        .map(|k| {
            let v = at(&|e, x| {
                if e.low99[k].is_nan() {
                    f64::NAN
                } else if e.low99[k] <= x && x <= e.high99[k] {
                    1.0
                } else {
                    0.0
                }
            });
            let v: Vec<f64> = v.into_iter().filter(|x| !x.is_nan()).collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect();
    AdaptiveCriteria {
        median_ratio_to_oracle: median(cost(adaptive)) / median(cost(oracle)),
        low_end_ratio_to_nominal: ratio(&low),
        high_end_ratio_to_nominal: ratio(&high),
        ends_ratio_to_nominal: ratio(&ends),
        end_draws: (
            adaptive.iter().filter(|r| low(angle(r))).count(),
            adaptive.iter().filter(|r| high(angle(r))).count(),
        ),
        worst_ratio_to_robust: worst,
        worst_ratio_rest_angle: worst_angle,
        draws_worse_than_robust_by_5_percent: worse,
        coverage,
        ess_median: (0..ESTIMATE_TIMES)
            .map(|k| median(at(&|e, _| e.ess[k])))
            .collect(),
        width_median: (0..ESTIMATE_TIMES)
            .map(|k| median(at(&|e, _| e.high99[k] - e.low99[k])))
            .collect(),
    }
}

/// The statistics of a set of the drivetrain's draws (empty: NaN statistics).
pub fn summarise(draws: &[DrawResult]) -> CampaignSummary {
    let n = draws.len();
    let mean = |f: &dyn Fn(&DrawResult) -> f64| draws.iter().map(f).sum::<f64>() / n as f64;
    CampaignSummary {
        energy_mean: Some(mean(&|d| d.energy.unwrap_or(f64::NAN))),
        fail_fraction: Some(
            draws.iter().filter(|d| d.rotated != Some(true)).count() as f64 / n as f64,
        ),
        ..summarise_model(draws)
    }
    .without_p95()
}

/// The statistics of a set of another model's draws: the tracking cost's, with its 95th
/// percentile; no energy nor rotation (empty: NaN statistics).
pub fn summarise_model(draws: &[DrawResult]) -> CampaignSummary {
    let n = draws.len();
    let mut costs: Vec<f64> = draws.iter().map(|d| d.cost).collect();
    costs.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        if n == 0 {
            f64::NAN
        } else {
            costs[((q * (n - 1) as f64).round() as usize).min(n - 1)]
        }
    };
    CampaignSummary {
        draws: n,
        cost_mean: draws.iter().map(|d| d.cost).sum::<f64>() / n as f64,
        cost_median: quantile(0.5),
        cost_p90: quantile(0.9),
        cost_max: costs.last().copied().unwrap_or(f64::NAN),
        cost_p95: Some(quantile(0.95)),
        energy_mean: None,
        fail_fraction: None,
        failed_cycles: draws.iter().map(|d| d.failed_cycles).sum(),
    }
}

impl CampaignSummary {
    fn without_p95(self) -> Self {
        Self {
            cost_p95: None,
            ..self
        }
    }
}

/// The control weight `R` of a nominal MPC that spends `energy` (mean `int u^2 dt` over
/// `draws`): bisection on `log R` over `[1e-3, 1e3]`, `steps` halvings. The energy falls as `R`
/// grows, so the bracket is kept on the right side of the target. `None` when `stop()` turned
/// true before the bisection ended.
#[allow(clippy::too_many_arguments)]
pub fn energy_matched_r(
    cfg: &Config,
    energy: f64,
    duration: f64,
    control_hz: f64,
    draws: DrawSet,
    steps: usize,
    tick: &(dyn Fn() + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Option<f64>, ConfigError> {
    let (mut lo, mut hi) = (1e-3f64.ln(), 1e3f64.ln());
    let none = Disturbances::default();
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        let mut c = cfg.clone();
        c.mpc.r_weight = mid.exp();
        let runs = run_controller_draws(
            &c,
            Controller::Nominal,
            duration,
            control_hz,
            draws,
            &none,
            tick,
            stop,
        )?;
        if runs.len() < draws.len() {
            return Ok(None);
        }
        if summarise(&runs).energy_mean.unwrap_or(f64::NAN) > energy {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some((0.5 * (lo + hi)).exp()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_seeded_and_inside_the_support() {
        let cfg = Config::paper();
        let a = draw_rest_angles(&cfg, 200, 7).unwrap();
        assert_eq!(a, draw_rest_angles(&cfg, 200, 7).unwrap());
        assert_ne!(a, draw_rest_angles(&cfg, 200, 8).unwrap());
        let (lo, hi) = (
            std::f64::consts::FRAC_PI_4,
            3.0 * std::f64::consts::FRAC_PI_4,
        );
        assert!(a.iter().all(|x| (lo..=hi).contains(x)));
        // Uniform: the mean is the midpoint within 4 standard errors.
        let mean = a.iter().sum::<f64>() / 200.0;
        let se = (hi - lo) / 12f64.sqrt() / 200f64.sqrt();
        assert!((mean - std::f64::consts::FRAC_PI_2).abs() < 4.0 * se);
    }

    /// Every uncertain parameter is drawn from its own prior, seeded; with the rest angle the
    /// only one, the draws are [`draw_rest_angles`]' (the campaigns before the extension).
    #[test]
    fn every_uncertain_parameter_is_drawn_and_the_one_parameter_draws_are_unchanged() {
        let cfg = Config::paper();
        let d = draw_parameters(&cfg, 50, 7).unwrap();
        assert_eq!(d.rest_angles, draw_rest_angles(&cfg, 50, 7).unwrap());
        assert_eq!(d.indices, vec![REST_ANGLE]);
        let two = Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/two_parameters.toml"
        ))))
        .unwrap();
        let d = draw_parameters(&two, 400, 7).unwrap();
        assert_eq!(d, draw_parameters(&two, 400, 7).unwrap());
        assert_ne!(d, draw_parameters(&two, 400, 8).unwrap());
        let unc = Uncertainty::from_config(&two).unwrap();
        assert_eq!(d.indices, unc.indices);
        for (k, dist) in unc.dists.iter().enumerate() {
            let v: Vec<f64> = d.values.iter().map(|x| x[k]).collect();
            let (lo, hi) = dist.standard_support();
            let (lo, hi) = (dist.to_physical(lo), dist.to_physical(hi));
            assert!(v.iter().all(|x| (lo..=hi).contains(x)), "{k}");
            // Uniform priors: the mean within 4 standard errors of the midpoint.
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let se = (hi - lo) / 12f64.sqrt() / (v.len() as f64).sqrt();
            assert!((mean - 0.5 * (lo + hi)).abs() < 4.0 * se, "{k}: {mean}");
        }
        let rest = unc.indices.iter().position(|&i| i == REST_ANGLE).unwrap();
        assert!(d
            .values
            .iter()
            .zip(&d.rest_angles)
            .all(|(v, a)| v[rest] == *a));
        // Without an uncertain rest angle the plant keeps the configured one.
        let mut damping_only = two.clone();
        damping_only.uncertain.retain(|u| u.parameter == "damping");
        let d = draw_parameters(&damping_only, 5, 1).unwrap();
        assert!(d.rest_angles.iter().all(|a| *a == two.plant.rest_angle));
    }

    /// The plant of the in-process loop takes every drawn value: a robust draw's result is the
    /// closed loop of a plant with both drawn parameters, which differs from a plant with the
    /// drawn rest angle alone; its record names both; the oracle knows both.
    #[test]
    fn the_plant_takes_every_drawn_parameter() {
        let two = Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/two_parameters.toml"
        ))))
        .unwrap();
        let draws = draw_parameters(&two, 2, 3).unwrap();
        let tick = || {};
        let none = Disturbances::default();
        let run = |kind| {
            run_controller_draws(
                &two,
                kind,
                2.0,
                50.0,
                DrawSet::all(&draws),
                &none,
                &tick,
                &never_stop,
            )
            .unwrap()
        };
        let (robust, oracle) = (run(Controller::Robust), run(Controller::Oracle));
        let damping = crate::model::PARAMETER_NAMES
            .iter()
            .position(|n| *n == "damping")
            .unwrap();
        for ((r, o), v) in robust.iter().zip(&oracle).zip(&draws.values) {
            let names: Vec<&str> = r.parameters.keys().map(String::as_str).collect();
            assert_eq!(names, ["damping", "rest_angle"]);
            assert_eq!(
                (r.parameters["rest_angle"], r.parameters["damping"]),
                (v[0], v[1])
            );
            assert_eq!(r.rest_angle, Some(v[0]));
            let spec = ClosedLoopSpec {
                duration: 2.0,
                plant_hz: 1000.0,
                control_hz: 50.0,
                rest_angle: v[0],
            };
            let pairs = [(REST_ANGLE, v[0]), (damping, v[1])];
            let both =
                super::super::closed_loop_with_parameters(&two, Mode::Robust, spec, &none, &pairs)
                    .unwrap();
            let rest_only =
                super::super::closed_loop_with(&two, Mode::Robust, spec, &none).unwrap();
            assert_eq!(r.cost, both.cost);
            assert_ne!(
                r.cost, rest_only.cost,
                "the drawn damping reaches the plant"
            );
            // The oracle: a nominal MPC whose model has both true values.
            let mut truth = two.clone();
            truth.plant.rest_angle = v[0];
            truth.plant.damping = v[1];
            let nominal =
                super::super::closed_loop_with(&truth, Mode::Nominal, spec, &none).unwrap();
            assert_eq!(o.cost, nominal.cost);
        }
    }

    /// The controller statistics of known draws: the fraction of draws with a violation, the
    /// violating steps over all steps of all draws, the largest excess, the cycle counts.
    #[test]
    fn violation_summary_of_known_draws() {
        let d = |steps, violating, excess: f64, softened| DrawResult {
            draw: 0,
            rest_angle: Some(1.0),
            parameters: BTreeMap::new(),
            cost: 1.0,
            energy: Some(1.0),
            rotated: Some(true),
            failed_cycles: 0,
            estimate: None,
            violation: Some(Violation {
                any: violating > 0,
                time_fraction: violating as f64 / steps as f64,
                max_excess: excess,
                steps,
                violating_steps: violating,
            }),
            softened_cycles: Some(softened),
            infeasible_cycles: Some(1),
            trajectory: None,
        };
        let s = summarise_violation(&[d(100, 0, 0.0, 2), d(100, 30, 0.4, 0), d(200, 10, 0.1, 5)])
            .unwrap();
        assert!((s.draws_fraction - 2.0 / 3.0).abs() < 1e-15);
        assert!((s.time_fraction - 40.0 / 400.0).abs() < 1e-15);
        assert_eq!(s.max_excess, 0.4);
        assert_eq!((s.softened_cycles, s.infeasible_cycles), (7, 3));
        assert_eq!(s.draws_interval, clopper_pearson(2.0, 3.0));
        let steps = s.time_interval.unwrap();
        assert!(steps.lower < s.time_fraction && s.time_fraction < steps.upper);
        let mut free = d(1, 0, 0.0, 0);
        free.violation = None;
        assert!(summarise_violation(&[free]).is_none());
    }

    #[test]
    fn summary_of_known_draws() {
        let d = |cost, energy, rotated| DrawResult {
            draw: 0,
            rest_angle: Some(1.0),
            parameters: BTreeMap::new(),
            cost,
            energy: Some(energy),
            rotated: Some(rotated),
            failed_cycles: 0,
            estimate: None,
            violation: None,
            softened_cycles: None,
            infeasible_cycles: None,
            trajectory: None,
        };
        let s = summarise(&[d(3.0, 1.0, true), d(1.0, 2.0, true), d(2.0, 3.0, false)]);
        assert_eq!(s.draws, 3);
        assert_eq!((s.cost_median, s.cost_max), (2.0, 3.0));
        let energy = s.energy_mean.unwrap();
        assert!((s.cost_mean - 2.0).abs() < 1e-15 && (energy - 2.0).abs() < 1e-15);
        assert!((s.fail_fraction.unwrap() - 1.0 / 3.0).abs() < 1e-15);
        assert_eq!(s.cost_p95, None, "the drivetrain's summary has no p95");
        let m = summarise_model(&[d(3.0, 1.0, true), d(1.0, 2.0, true), d(2.0, 3.0, false)]);
        assert_eq!(
            (m.cost_p95, m.energy_mean, m.fail_fraction),
            (Some(3.0), None, None)
        );
        assert_eq!((m.cost_median, m.cost_mean), (s.cost_median, s.cost_mean));
    }

    #[test]
    fn the_energy_matched_nominal_spends_the_target_energy() {
        let cfg = Config::paper();
        let angles = [0.9, 1.6, 2.2];
        let none = |_: ()| {};
        let tick = || none(());
        let draws = PriorDraws::rest_angles(&angles);
        let run = |c: &Config, kind| {
            let set = DrawSet::all(&draws);
            let quiet = Disturbances::default();
            run_controller_draws(c, kind, 6.0, 50.0, set, &quiet, &tick, &never_stop).unwrap()
        };
        let robust = summarise(&run(&cfg, Controller::Robust));
        assert_eq!(robust.fail_fraction, Some(0.0));
        let robust_energy = robust.energy_mean.unwrap();
        let r = energy_matched_r(
            &cfg,
            robust_energy,
            6.0,
            50.0,
            DrawSet::all(&draws),
            12,
            &tick,
            &never_stop,
        )
        .unwrap()
        .expect("not stopped");
        let mut c = cfg.clone();
        c.mpc.r_weight = r;
        let tuned = summarise(&run(&c, Controller::Nominal))
            .energy_mean
            .unwrap();
        assert!(
            (tuned - robust_energy).abs() < 0.02 * robust_energy,
            "R = {r}: {tuned} vs {robust_energy}",
        );
    }

    fn draw(rest_angle: f64, cost: f64, interval: Option<(f64, f64)>) -> DrawResult {
        DrawResult {
            draw: 0,
            rest_angle: Some(rest_angle),
            parameters: BTreeMap::new(),
            cost,
            energy: Some(1.0),
            rotated: Some(true),
            failed_cycles: 0,
            estimate: interval.map(|(lo, hi)| EstimateTrace {
                mean: [0.5 * (lo + hi); ESTIMATE_TIMES],
                low99: [lo; ESTIMATE_TIMES],
                high99: [hi; ESTIMATE_TIMES],
                ess: [10.0; ESTIMATE_TIMES],
            }),
            violation: None,
            softened_cycles: None,
            infeasible_cycles: None,
            trajectory: None,
        }
    }

    #[test]
    fn criteria_of_known_draws() {
        // Support [0, 1]: the ends are below 0.1 and above 0.9.
        let angles = [0.05, 0.5, 0.6, 0.95];
        let adaptive: Vec<_> = angles
            .iter()
            .zip([1.0, 2.0, 3.0, 4.0])
            .map(|(&x, c)| {
                draw(
                    x,
                    c,
                    Some((x - 0.01, if x > 0.9 { x - 0.005 } else { x + 0.01 })),
                )
            })
            .collect();
        let oracle: Vec<_> = angles.iter().map(|&x| draw(x, 2.0, None)).collect();
        let nominal: Vec<_> = angles
            .iter()
            .zip([4.0, 2.0, 3.0, 5.0])
            .map(|(&x, c)| draw(x, c, None))
            .collect();
        let robust: Vec<_> = angles
            .iter()
            .zip([1.0, 1.0, 3.0, 4.0])
            .map(|(&x, c)| draw(x, c, None))
            .collect();
        let c = adaptive_criteria(&adaptive, &oracle, &nominal, &robust, (0.0, 1.0));
        assert_eq!(c.median_ratio_to_oracle, 2.5 / 2.0);
        assert_eq!(c.low_end_ratio_to_nominal, 0.25);
        assert_eq!(c.high_end_ratio_to_nominal, 0.8);
        assert_eq!(c.ends_ratio_to_nominal, 2.5 / 4.5);
        assert_eq!(c.end_draws, (1, 1));
        assert_eq!(
            (c.worst_ratio_to_robust, c.worst_ratio_rest_angle),
            (2.0, 0.5)
        );
        assert_eq!(c.draws_worse_than_robust_by_5_percent, 1);
        // The last draw's interval misses its truth.
        assert!(c.coverage.iter().all(|&v| v == 0.75), "{:?}", c.coverage);
        assert!(c.ess_median.iter().all(|&v| v == 10.0));
    }

    #[test]
    fn a_small_adaptive_campaign_with_noise() {
        let cfg = Config::paper();
        let angles = draw_rest_angles(&cfg, 4, 3).unwrap();
        let d = Disturbances {
            seed: 2,
            angle_noise: 1e-3,
            speed_noise: 1e-2,
            ..Disturbances::default()
        };
        let tick = || {};
        let draws = PriorDraws::rest_angles(&angles);
        let set = DrawSet::all(&draws);
        let run =
            |k| run_controller_draws(&cfg, k, 4.0, 50.0, set, &d, &tick, &never_stop).unwrap();
        let (a, o) = (run(Controller::Adaptive), run(Controller::Oracle));
        assert!(a
            .iter()
            .all(|r| r.estimate.is_some() && r.failed_cycles == 0));
        assert!(o.iter().all(|r| r.estimate.is_none()));
        for (x, y) in a.iter().zip(&o) {
            assert_eq!(x.rest_angle, y.rest_angle);
            assert!(x.cost < 1.25 * y.cost, "{x:?} {y:?}");
        }
        let c = adaptive_criteria(
            &a,
            &o,
            &o,
            &o,
            (
                std::f64::consts::FRAC_PI_4,
                3.0 * std::f64::consts::FRAC_PI_4,
            ),
        );
        assert!(c.coverage[3] == 1.0, "{:?}", c.coverage);
        assert_eq!(Controller::parse("oracle"), Ok(Controller::Oracle));
        assert!(Controller::parse("magic").is_err());
    }

    fn cstr() -> Config {
        Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/cstr.toml"
        ))))
        .unwrap()
    }

    /// The CSTR's draws: both uncertain parameters, by name, inside their supports; a model's
    /// records agree with their own trajectories: the tracking cost is `sum (C_b - 0.6)^2` over
    /// the states after each period, the violation the steps with T_R > 140 (recomputed here
    /// from the trajectory, not by the campaign's counter).
    #[test]
    fn a_cstr_campaign_draws_every_parameter_and_counts_violations_from_its_trajectories() {
        let cfg = cstr();
        let many = draw_parameters(&cfg, 200, 11).unwrap();
        assert_eq!(many.names, ["alpha", "beta"]);
        assert_eq!(many, draw_parameters(&cfg, 200, 11).unwrap());
        for (k, (lo, hi)) in [(0.95, 1.05), (0.9, 1.1)].into_iter().enumerate() {
            let v: Vec<f64> = many.values.iter().map(|x| x[k]).collect();
            assert!(v.iter().all(|x| (lo..=hi).contains(x)), "{k}");
            // Uniform: the mean within 4 standard errors of the midpoint.
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let se = (hi - lo) / 12f64.sqrt() / (v.len() as f64).sqrt();
            assert!((mean - 0.5 * (lo + hi)).abs() < 4.0 * se, "{k}: {mean}");
        }
        // Two drawn plants and the hot corner of the box, where the nominal MPC runs over 140.
        let mut draws = draw_parameters(&cfg, 2, 11).unwrap();
        draws.values.extend([vec![0.95, 0.9], vec![0.96, 1.1]]);
        draws.rest_angles.extend([0.0, 0.0]);
        let run = ModelRun::new(&cfg, 30, 20, NoiseSpec::default());
        assert!((run.period - 0.005).abs() < 1e-15);
        let tick = || {};
        let mut violating_draws = 0;
        for kind in [Controller::Nominal, Controller::RobustUnconstrained] {
            let out = run_model_draws(&cfg, kind, &run, DrawSet::all(&draws), &tick, &never_stop)
                .unwrap();
            assert_eq!(out.len(), 4);
            for (d, v) in out.iter().zip(&draws.values) {
                let (alpha, beta) = (d.parameters["alpha"], d.parameters["beta"]);
                assert_eq!((alpha, beta), (v[0], v[1]));
                assert!((0.95..=1.05).contains(&alpha) && (0.9..=1.1).contains(&beta));
                assert!(d.rest_angle.is_none() && d.rotated.is_none() && d.energy.is_none());
                let r = d.trajectory.as_ref().expect("the model's trajectories");
                assert_eq!(r.x.len(), 30);
                let cost: f64 = r.x.iter().map(|x| (x[1] - 0.6).powi(2)).sum();
                assert!(
                    (d.cost - cost).abs() <= 1e-12 * cost,
                    "{} vs {cost}",
                    d.cost
                );
                let over: Vec<f64> =
                    r.x.iter()
                        .map(|x| x[2] - 140.0)
                        .filter(|e| *e > 0.0)
                        .collect();
                let v = d.violation.expect("measured against T_R <= 140");
                assert_eq!((v.steps, v.violating_steps), (30, over.len()));
                assert_eq!(v.any, !over.is_empty());
                assert_eq!(v.max_excess, over.iter().copied().fold(0.0, f64::max));
                assert!((v.time_fraction - over.len() as f64 / 30.0).abs() < 1e-15);
                violating_draws += usize::from(v.any);
            }
        }
        // The unconstrained robust MPC and the nominal one run hot on some plants.
        assert!(
            violating_draws > 0,
            "no draw violated: the check checks nothing"
        );
        // The oracle's model knows the drawn parameters; the adaptive MPC is refused.
        let one = DrawSet::slice(&draws, 0..1);
        let o = run_model_draws(&cfg, Controller::Oracle, &run, one, &tick, &never_stop).unwrap();
        let mut truth = cfg.clone();
        truth.parameters.insert("alpha".into(), draws.values[0][0]);
        truth.parameters.insert("beta".into(), draws.values[0][1]);
        let direct = super::super::model_loop_at::<Cstr, 4, 2, 4, 5>(
            &truth,
            Mode::Nominal,
            &truth.parameter_vector(),
            30,
            20,
            &NoiseSpec::default(),
        )
        .unwrap();
        let oracle = o[0].trajectory.as_deref().unwrap();
        // The same loop (the wall times aside).
        assert_eq!((&oracle.x, &oracle.u), (&direct.x, &direct.u));
        let e = run_model_draws(&cfg, Controller::Adaptive, &run, one, &tick, &never_stop);
        assert!(e.unwrap_err().to_string().contains("drivetrain only"));
    }

    /// The weights of the tracking cost are the q weights over the largest.
    #[test]
    fn tracking_cost_of_known_states() {
        let x = vec![vec![1.0, 0.5], vec![0.0, 0.8]];
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-15, "{a} vs {b}");
        close(tracking_cost(&x, &[0.0, 0.6], &[0.0, 400.0]), 0.01 + 0.04);
        close(
            tracking_cost(&x, &[0.0, 0.6], &[2.0, 4.0]),
            0.5 + 0.01 + 0.04,
        );
        close(tracking_cost(&x, &[0.0, 0.0], &[0.0, 0.0]), 1.25 + 0.64);
    }
}
