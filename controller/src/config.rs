//! The TOML configuration shared by `gpc propagate`, `gpc ocp`, `plant-sim` and the controller.
//!
//! Every key defaults to the paper's value, so an empty file reproduces the paper. Unknown keys,
//! out-of-range values and inconsistent settings are rejected with a message naming the key.

use crate::model::{DrivetrainParams, ModelKind, PARAMETER_NAMES, REST_ANGLE};
use crate::ocp::{
    default_quantile_samples, ChanceConstraint, ConstrainedState, ConstraintMethod, Tightening,
    MAX_QUANTILE_SAMPLES,
};
use crate::paper::paper_rest_angle;
use crate::pce::{BasisKind, Distribution, GridKind, Method};
use crate::propagate::Coupling;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// A configuration error; the message names the offending key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {reason}")]
    Io {
        path: String,
        /// The OS error, in the message only (not also as the error's source, which printed
        /// it twice in an error chain).
        reason: std::io::Error,
    },
    /// The TOML does not parse or has unknown keys.
    #[error("invalid config: {0}")]
    Parse(String),
    /// A value is out of range or inconsistent with another.
    #[error("invalid config: {key}: {message}")]
    Invalid { key: String, message: String },
}

fn invalid(key: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key: key.into(),
        message: message.into(),
    }
}

/// The whole configuration file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// `[plant] model`: the plant model (default `drivetrain`). Read and written with `[plant]`
    /// by [`Config::from_toml`] and [`Config::to_toml`].
    #[serde(skip)]
    pub model: ModelKind,
    /// Drivetrain parameters, eqs (27)-(28) (`[plant]` of the drivetrain).
    pub plant: DrivetrainParams,
    /// Any other model's `[plant]` keys: parameter name to value, each checked against the
    /// model's parameters and their ranges; absent ones take the model's nominal values.
    #[serde(skip)]
    pub parameters: BTreeMap<String, f64>,
    /// Plant parameters made random variables.
    pub uncertain: Vec<UncertainSpec>,
    /// Initial state; default at rest at the (uncertain) rest angle.
    pub initial: InitialSpec,
    /// The constant input of `gpc propagate`.
    pub input: InputSpec,
    /// Expansion settings.
    pub gpc: GpcSpec,
    /// Horizon and integrator step.
    pub time: TimeSpec,
    /// The offline optimal control problem of section V.B.
    pub ocp: OcpSpec,
    /// The receding-horizon controller's real-time settings.
    pub mpc: MpcSpec,
    /// The adaptive MPC's estimator and basis regeneration (`--mode adaptive`).
    pub adaptive: AdaptiveSpec,
    /// Chance constraints on the states, for the MPC and the offline OCP (none by default).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub constraint: Vec<ConstraintSpec>,
}

/// The slack weight when `[[constraint]]` gives none.
pub const DEFAULT_SLACK_WEIGHT: f64 = 1e4;

/// One chance constraint: `[[constraint]]`. At every shooting node inside the plant-time window
/// `[from, until)`, the state must stay within `upper` and/or `lower` with `probability`.
///
/// Two specs are equal when they state the same constraint: an absent key equals its default
/// written out ([`ConstraintSpec::effective`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    /// A state of the model (`angle`, `speed`; `C_a`, `C_b`, `T_R`, `T_K`), or a state's name
    /// followed by `_error` for the state minus its reference (`angle_error`).
    pub state: String,
    /// Upper bound, physical units.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub upper: Option<f64>,
    /// Lower bound.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub lower: Option<f64>,
    /// Probability that it holds at each shooting node, in (0, 1) (default 0.95; with both
    /// bounds, of both together). Used by `moment` and `quantile`; `nodes` and `mean` do not
    /// depend on it.
    #[serde(default = "default_probability")]
    pub probability: f64,
    /// `moment` (default) | `quantile` | `nodes` | `mean`.
    #[serde(default)]
    pub method: ConstraintMethod,
    /// `cantelli` (default) | `gaussian`; `method = "moment"` only.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub tightening: Option<Tightening>,
    /// Quasi-random germ samples from which `method = "quantile"` reads its quantile (default
    /// 256, more where the probability needs it: 8 samples beyond the quantile of a side;
    /// `quantile` only; at least `2 / (1 - p)` for the per-side probability `p`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub samples: Option<usize>,
    /// Start of the plant-time window, s (default: from the start).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub from: Option<f64>,
    /// End of the window (exclusive), s (default: no end).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub until: Option<f64>,
    /// L1 penalty per unit of slack, added to the cost `K` (default 1e4); 0 turns the slack
    /// off: a hard constraint.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub slack_weight: Option<f64>,
}

fn default_probability() -> f64 {
    0.95
}

impl PartialEq for ConstraintSpec {
    fn eq(&self, other: &Self) -> bool {
        let (a, b) = (self.effective(), other.effective());
        a.state == b.state
            && a.upper == b.upper
            && a.lower == b.lower
            && a.probability == b.probability
            && a.method == b.method
            && a.tightening == b.tightening
            && a.samples == b.samples
            && a.from == b.from
            && a.until == b.until
            && a.slack_weight == b.slack_weight
    }
}

impl ConstraintSpec {
    /// This constraint with the keys that have a default written out: `slack_weight`, `until`
    /// (no end: `inf`), `tightening` (`moment` only) and `samples` (`quantile` only), as
    /// [`Config::to_toml`] prints them. `from` stays absent when the window opens at the start
    /// (the file takes finite values only); the bounds are absent when there are none.
    pub fn effective(&self) -> Self {
        let mut c = self.clone();
        c.slack_weight.get_or_insert(DEFAULT_SLACK_WEIGHT);
        c.until.get_or_insert(f64::INFINITY);
        if c.method == ConstraintMethod::Moment {
            c.tightening.get_or_insert_with(Tightening::default);
        }
        if c.method == ConstraintMethod::Quantile && c.samples.is_none() {
            c.samples = Some(self.to_constraint(&[]).samples);
        }
        c
    }

    /// The constraint as the OCP takes it (after [`Config::validate`]).
    /// The constraint as the OCP takes it, for a model with the state names `states` (the
    /// state was checked by [`Config::validate`]).
    pub fn to_constraint(&self, states: &[&'static str]) -> ChanceConstraint {
        let weight = self.slack_weight.unwrap_or(DEFAULT_SLACK_WEIGHT);
        let mut c = ChanceConstraint {
            state: ConstrainedState::parse(&self.state, states).unwrap_or(ConstrainedState::ANGLE),
            upper: self.upper,
            lower: self.lower,
            probability: self.probability,
            method: self.method,
            tightening: self.tightening.unwrap_or_default(),
            from: self.from.unwrap_or(f64::NEG_INFINITY),
            until: self.until.unwrap_or(f64::INFINITY),
            samples: 0,
            slack_weight: (weight > 0.0).then_some(weight),
        };
        c.samples = self
            .samples
            .unwrap_or_else(|| default_quantile_samples(c.side_probability()));
        c
    }

    /// `samples`: `quantile` only, between the count that leaves two samples beyond the
    /// per-side quantile and [`MAX_QUANTILE_SAMPLES`].
    fn validate_samples(&self, key: &str) -> Result<(), ConfigError> {
        let key = format!("{key}.samples");
        let Some(n) = self.samples else {
            return Ok(());
        };
        if self.method != ConstraintMethod::Quantile {
            return Err(invalid(
                key,
                format!(
                    "applies to method = \"quantile\" only (this constraint's method is \"{}\")",
                    self.method.name()
                ),
            ));
        }
        if n > MAX_QUANTILE_SAMPLES {
            return Err(invalid(
                key,
                format!("at most {MAX_QUANTILE_SAMPLES}, got {n}"),
            ));
        }
        self.check_sample_count(&key, n)
    }

    /// Whether `n` samples resolve the per-side quantile: at least two lie beyond it.
    fn check_sample_count(&self, key: &str, n: usize) -> Result<(), ConfigError> {
        let p = self.to_constraint(&[]).side_probability();
        let need = (2.0 / (1.0 - p)).ceil() as usize;
        match n >= need {
            true => Ok(()),
            false => Err(invalid(
                key,
                format!(
                    "{n} samples cannot resolve the {p} quantile of a side: at least {need} \
                     (2 / (1 - p)) are needed"
                ),
            )),
        }
    }

    fn validate(&self, key: &str, states: &[&'static str]) -> Result<(), ConfigError> {
        if ConstrainedState::parse(&self.state, states).is_none() {
            return Err(invalid(
                format!("{key}.state"),
                format!(
                    "unknown state \"{}\" (one of {}, or a name followed by _error)",
                    self.state,
                    states.join(", ")
                ),
            ));
        }
        if self.upper.is_none() && self.lower.is_none() {
            return Err(invalid(key, "needs an upper and/or a lower bound"));
        }
        for (name, v) in [("upper", self.upper), ("lower", self.lower)] {
            if let Some(v) = v {
                finite(&format!("{key}.{name}"), v)?;
            }
        }
        if let (Some(u), Some(l)) = (self.upper, self.lower) {
            if l >= u {
                return Err(invalid(
                    format!("{key}.lower"),
                    format!("must be < {key}.upper ({l} >= {u})"),
                ));
            }
        }
        let p = self.probability;
        if !(p > 0.0 && p < 1.0) {
            return Err(invalid(
                format!("{key}.probability"),
                format!("must lie in (0, 1), got {p}"),
            ));
        }
        if self.tightening.is_some() && self.method != ConstraintMethod::Moment {
            return Err(invalid(
                format!("{key}.tightening"),
                format!(
                    "applies to method = \"moment\" only (this constraint's method is \"{}\")",
                    self.method.name()
                ),
            ));
        }
        self.validate_samples(key)?;
        if let Some(f) = self.from {
            finite(&format!("{key}.from"), f)?;
        }
        if let Some(u) = self.until {
            if u.is_nan() {
                return Err(invalid(format!("{key}.until"), "must be a number, got NaN"));
            }
            if u <= self.from.unwrap_or(f64::NEG_INFINITY) {
                return Err(invalid(
                    format!("{key}.until"),
                    format!("must be > {key}.from ({u} <= {})", self.from.unwrap_or(0.0)),
                ));
            }
        }
        if let Some(w) = self.slack_weight {
            non_negative(&format!("{key}.slack_weight"), w)?;
        }
        Ok(())
    }
}

/// `[adaptive]`: the online estimator of the uncertain parameter and the regeneration of the
/// OCP's basis for its posterior (`--mode adaptive`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveSpec {
    /// Points of the posterior grid over the standard variable (default 512).
    pub grid_points: usize,
    /// Measurement noise standard deviation of the angle, rad (default 0.001).
    pub angle_noise: f64,
    /// Measurement noise standard deviation of the speed, rad/s (default 0.01).
    pub speed_noise: f64,
    /// Process noise standard deviation of the angle per sqrt(s) (default 0).
    pub angle_process: f64,
    /// Process noise standard deviation of the speed per sqrt(s) (default 0.01; 0.05 also
    /// absorbs model error and keeps the posterior honest under a mismatched plant, see the
    /// README).
    pub speed_process: f64,
    /// Floor on the posterior standard deviation of the parameter, in its units (default 0.01).
    pub min_std: f64,
    /// Forgetting factor per update, in [0, 1) (default 0).
    pub forgetting: f64,
    /// Regenerate the basis, Gauss rule and map every this many cycles (default 1).
    pub every: usize,
    /// Longest RK4 step of the estimator's one-step prediction, s (default 0.01).
    pub max_step: f64,
}

impl Default for AdaptiveSpec {
    fn default() -> Self {
        Self {
            grid_points: 512,
            angle_noise: 1e-3,
            speed_noise: 1e-2,
            angle_process: 0.0,
            speed_process: 1e-2,
            min_std: 0.01,
            forgetting: 0.0,
            every: 1,
            max_step: 0.01,
        }
    }
}

/// One uncertain plant parameter: `[[uncertain]]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UncertainSpec {
    /// Any key of `[plant]`.
    pub parameter: String,
    /// `uniform` | `normal` | `beta` | `gamma`.
    pub distribution: DistributionKind,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub low: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub high: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alpha: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub beta: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shape: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loc: Option<f64>,
    /// `askey` (default) | `arbitrary`: a basis generated numerically from the density.
    #[serde(default)]
    pub basis: BasisKind,
}

/// The family of an uncertain parameter's distribution (`[[uncertain]] distribution`); its
/// keys are checked by [`UncertainSpec::to_distribution`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistributionKind {
    /// `low`, `high`.
    Uniform,
    /// `mean`, `std`.
    Normal,
    /// `alpha`, `beta`, `low`, `high`.
    Beta,
    /// `shape`, `scale`, optional `loc`.
    Gamma,
}

impl DistributionKind {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Normal => "normal",
            Self::Beta => "beta",
            Self::Gamma => "gamma",
        }
    }
}

impl UncertainSpec {
    /// The paper's uncertain rest angle ([`crate::paper::paper_rest_angle`]).
    pub fn paper_rest_angle() -> Self {
        Self::new(REST_ANGLE, paper_rest_angle(), BasisKind::Askey)
    }

    /// A model's uncertainty when the file has no `[[uncertain]]`: the drivetrain's uncertain
    /// rest angle (the paper); the CSTR's `alpha ~ U(0.95, 1.05)` and `beta ~ U(0.9, 1.1)`
    /// (the box of do-mpc's robust scenarios).
    pub fn defaults(model: ModelKind) -> Vec<Self> {
        let uniform = |low, high| Distribution::Uniform { low, high };
        match model {
            ModelKind::Drivetrain => vec![Self::paper_rest_angle()],
            ModelKind::Cstr => vec![
                Self::named("alpha", uniform(0.95, 1.05), BasisKind::Askey),
                Self::named("beta", uniform(0.9, 1.1), BasisKind::Askey),
            ],
        }
    }

    /// The entry making drivetrain parameter `index` (in [`PARAMETER_NAMES`] order) a random
    /// variable of distribution `dist`, with the basis `basis`.
    pub fn new(index: usize, dist: Distribution, basis: BasisKind) -> Self {
        Self::named(PARAMETER_NAMES[index], dist, basis)
    }

    /// The entry making the parameter `name` a random variable of distribution `dist`, with
    /// the basis `basis`.
    pub fn named(name: &str, dist: Distribution, basis: BasisKind) -> Self {
        let mut spec = Self {
            parameter: name.into(),
            distribution: DistributionKind::Uniform,
            low: None,
            high: None,
            mean: None,
            std: None,
            alpha: None,
            beta: None,
            shape: None,
            scale: None,
            loc: None,
            basis,
        };
        match dist {
            Distribution::Uniform { low, high } => {
                (spec.low, spec.high) = (Some(low), Some(high));
            }
            Distribution::Normal { mean, std } => {
                spec.distribution = DistributionKind::Normal;
                (spec.mean, spec.std) = (Some(mean), Some(std));
            }
            Distribution::Beta {
                alpha,
                beta,
                low,
                high,
            } => {
                spec.distribution = DistributionKind::Beta;
                (spec.alpha, spec.beta) = (Some(alpha), Some(beta));
                (spec.low, spec.high) = (Some(low), Some(high));
            }
            Distribution::Gamma { shape, scale, loc } => {
                spec.distribution = DistributionKind::Gamma;
                (spec.shape, spec.scale, spec.loc) = (Some(shape), Some(scale), Some(loc));
            }
        }
        spec
    }

    /// The distribution this entry describes; `key` prefixes error messages.
    pub fn to_distribution(&self, key: &str) -> Result<Distribution, ConfigError> {
        let need = |v: Option<f64>, name: &str| {
            v.ok_or_else(|| {
                invalid(
                    format!("{key}.{name}"),
                    format!("required for distribution \"{}\"", self.distribution.name()),
                )
            })
        };
        let d = match self.distribution {
            DistributionKind::Uniform => Distribution::Uniform {
                low: need(self.low, "low")?,
                high: need(self.high, "high")?,
            },
            DistributionKind::Normal => Distribution::Normal {
                mean: need(self.mean, "mean")?,
                std: need(self.std, "std")?,
            },
            DistributionKind::Beta => Distribution::Beta {
                alpha: need(self.alpha, "alpha")?,
                beta: need(self.beta, "beta")?,
                low: need(self.low, "low")?,
                high: need(self.high, "high")?,
            },
            DistributionKind::Gamma => Distribution::Gamma {
                shape: need(self.shape, "shape")?,
                scale: need(self.scale, "scale")?,
                loc: self.loc.unwrap_or(0.0),
            },
        };
        d.validate().map_err(|e| invalid(key, e.to_string()))?;
        Ok(d)
    }
}

/// `[initial]`: a deterministic initial state where given.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialSpec {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    /// The whole initial state of any model, in its state order (default: its rest state).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state: Option<Vec<f64>>,
}

/// `[input]`: the constant input `gpc propagate` holds from t = 0 ([`Config::constant_input`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputSpec {
    /// The drivetrain's constant torque step (N m). Another model refuses the key
    /// ([`Config::from_toml`]) and does not write it ([`Config::to_toml`]).
    pub torque: f64,
    /// Any other model's constant inputs, one per input in its input order, each inside
    /// `[mpc] input_min` and `input_max` (default: `[mpc] initial_input`, else the midpoints of
    /// the bounds). The drivetrain refuses the key: its input is `torque`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<f64>>,
}

impl Default for InputSpec {
    fn default() -> Self {
        Self {
            torque: 1.0,
            values: None,
        }
    }
}

/// `[gpc]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpcSpec {
    /// Total degree `d`.
    pub degree: usize,
    /// Gauss nodes per uncertain dimension.
    pub nodes: usize,
    /// `projection` | `least-squares` | `weighted-least-squares`.
    pub method: Method,
    /// `decoupled` | `coupled`.
    pub coupling: Coupling,
    /// `tensor` (`nodes` per dimension) | `smolyak` (sparse, level `degree + 1`), for `gpc
    /// propagate` and `gpc ocp`.
    pub grid: GridKind,
}

impl Default for GpcSpec {
    fn default() -> Self {
        Self {
            degree: 4,
            nodes: 5,
            method: Method::Projection,
            coupling: Coupling::Decoupled,
            grid: GridKind::Tensor,
        }
    }
}

/// `[time]`: the time grid of `gpc propagate`, in the model's time unit. The defaults are the
/// drivetrain's (10 s in steps of 0.01 s); for another model [`Config::from_toml`] fills an
/// absent key from `[mpc]` instead ([`TimeSpec::model_defaults`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeSpec {
    /// The end time (the drivetrain: seconds; also T of `gpc ocp`).
    pub horizon: f64,
    /// Integrator step and output grid.
    pub step: f64,
}

impl TimeSpec {
    /// The grid of a model other than the drivetrain where `[time]` does not give it, in the
    /// model's own time unit: the MPC's horizon, in the MPC's integrator step (its interval
    /// over its RK4 substeps), so that the propagation covers one prediction as the MPC
    /// integrates it.
    pub fn model_defaults(mpc: &MpcSpec) -> Self {
        let steps = (mpc.intervals * mpc.substeps).max(1);
        Self {
            horizon: mpc.horizon,
            step: mpc.horizon / steps as f64,
        }
    }
}

impl Default for TimeSpec {
    fn default() -> Self {
        Self {
            horizon: 10.0,
            step: 0.01,
        }
    }
}

/// `[ocp]`: section V.B.
///
/// The keys it shares with [`MpcSpec`] (`intervals`, `degree`, `nodes`, `substeps`, `epsilon`,
/// `q_weights`, `r_weight`, `torque_min`, `torque_max`) reach the lower layers as one typed
/// value, [`crate::setup::ProblemSettings::offline`] (with `[time] horizon` and `[gpc] method`
/// and `grid`). They are not a struct of their own flattened into both sections: serde's
/// `flatten` cannot deny unknown keys, gives the flattened struct one set of defaults (the two
/// sections' differ), and its errors point at the section header instead of naming the key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OcpSpec {
    /// Control intervals `N`; `N + 1` hat-function knots.
    pub intervals: usize,
    /// Performance weight `epsilon` of eq. (3), in (0, 1).
    pub epsilon: f64,
    /// Diagonal of `Q`.
    pub q_weights: Vec<f64>,
    /// `R`.
    pub r_weight: f64,
    pub torque_min: f64,
    pub torque_max: f64,
    /// `ramp`: track eq. (29); `free`: section IV.B, the reference is a decision variable
    /// (`r = x~_1`) and the expected end state must equal eq. (29) at the horizon.
    pub reference: ReferenceKind,
    /// Chaos degree of the OCP (the paper: 7).
    pub degree: usize,
    /// Gauss nodes of the OCP (the paper: 15).
    pub nodes: usize,
    /// RK4 substeps per control interval.
    pub substeps: usize,
    /// The offline SQP's iteration limit (absent: 400; 200 with `[[constraint]]`). A solve
    /// that stops at it is reported and `gpc ocp` exits 1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<usize>,
    /// The offline SQP's Hessian: Gauss-Newton's, or corrected by the structured secant
    /// update.
    pub hessian: OcpHessian,
}

impl Default for OcpSpec {
    fn default() -> Self {
        Self {
            intervals: 40,
            epsilon: 0.4,
            q_weights: vec![1.0, 1.0],
            r_weight: 1.0,
            torque_min: -10.0,
            torque_max: 10.0,
            reference: ReferenceKind::Ramp,
            degree: 7,
            nodes: 15,
            substeps: 25,
            max_iterations: None,
            hessian: OcpHessian::Secant,
        }
    }
}

/// `[ocp] hessian`: the Hessian of the offline SQP's QPs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OcpHessian {
    /// `J^T J`: converges linearly where the residuals do not vanish at the optimum.
    GaussNewton,
    /// `J^T J` plus a structured secant estimate of the residuals' curvature (Dennis, Gay and
    /// Welsch): superlinear, the same optimum.
    #[default]
    Secant,
}

/// `[ocp] reference`: what the offline OCP's reference is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceKind {
    /// Track the ramp of eq. (29).
    #[default]
    Ramp,
    /// Section IV.B: the reference is a decision variable, the expected end state held at
    /// eq. (29)'s value at the horizon.
    Free,
}

/// `[mpc] phases`: how a real-time iteration is split around the measurement.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Phases {
    /// The whole iteration when the state arrives: linearise and condense at the measured
    /// state, then the QP.
    #[default]
    Whole,
    /// Preparation, then feedback: after a command is sent, the controller predicts the next
    /// sample's state and linearises and condenses there; when the state arrives, it embeds
    /// the measured deviation in the QP's gradient (and in the chance constraints' rows) and
    /// solves the QP alone.
    Split,
}

impl Phases {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Whole => "whole",
            Self::Split => "split",
        }
    }
}

/// `[mpc] qp`: the real-time QP solver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum QpKind {
    /// Clarabel's interior point: takes chance constraints.
    Clarabel,
    /// The warm-started box active set: exact for the box-constrained QP, the fastest; box
    /// bounds only.
    Box,
}

impl QpKind {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Clarabel => "clarabel",
            Self::Box => "box",
        }
    }
}

impl std::fmt::Display for QpKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `[mpc]`: the receding-horizon controller's real-time default.
///
/// Its keys shared with [`OcpSpec`] reach the lower layers as
/// [`crate::setup::ProblemSettings::real_time`] (see [`OcpSpec`] for why they are fields of
/// both sections).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcSpec {
    /// Prediction horizon, seconds.
    pub horizon: f64,
    /// Control intervals over the horizon.
    pub intervals: usize,
    /// Chaos degree.
    pub degree: usize,
    /// Gauss nodes.
    pub nodes: usize,
    /// RK4 substeps per interval.
    pub substeps: usize,
    pub epsilon: f64,
    pub q_weights: Vec<f64>,
    pub r_weight: f64,
    pub torque_min: f64,
    pub torque_max: f64,
    /// Per-input weights `R` of a model with several inputs (instead of `r_weight`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r_weights: Option<Vec<f64>>,
    /// Per-input weights of the change from knot to knot, `rho (U_(k+1) - U_k)^2` (default 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_weights: Option<Vec<f64>>,
    /// Per-state weights of each state's variance in eq. (25), in place of the paper's
    /// `epsilon q_s + (1 - epsilon)`; 0 tracks the mean alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub variance_weights: Option<Vec<f64>>,
    /// Per-input lower bounds of a model with several inputs (instead of `torque_min`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_min: Option<Vec<f64>>,
    /// Per-input upper bounds (instead of `torque_max`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_max: Option<Vec<f64>>,
    /// The first plan's inputs, held over the horizon (default: the bounds' midpoints; the
    /// drivetrain: the computed torque of the ramp).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_input: Option<Vec<f64>>,
    /// Constant setpoints per state name (`C_b = 0.6`), the reference of a model that has no
    /// ramp (states not named track 0: give them no weight).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub setpoint: Option<BTreeMap<String, f64>>,
    /// Gauss-Newton iterations per cycle (at least one).
    pub iterations: usize,
    /// Halvings of a real-time iteration's step allowed when the cost rises along it (each a
    /// cost-only pass; 0, the default: always the full step).
    pub backtracking: usize,
    /// `box` (the warm-started box active set: exact for the box-constrained QP, the fastest) |
    /// `clarabel` (interior point). Absent from a file with `[[constraint]]`: `clarabel`
    /// ([`Config::from_toml`]); `box` with constraints is refused ([`Config::validate`]).
    pub qp: QpKind,
    /// `tensor` (`nodes` per dimension) | `smolyak` (sparse, level `degree + 1`).
    pub grid: GridKind,
    /// `whole` (the default: the whole iteration when the state arrives) | `split`
    /// (preparation after each command, feedback when the state arrives).
    pub phases: Phases,
}

impl Default for MpcSpec {
    fn default() -> Self {
        Self {
            horizon: 2.0,
            intervals: 20,
            degree: 3,
            nodes: 5,
            substeps: 10,
            epsilon: 0.4,
            q_weights: vec![1.0, 1.0],
            r_weight: 1.0,
            torque_min: -3.0,
            torque_max: 3.0,
            r_weights: None,
            rate_weights: None,
            variance_weights: None,
            input_min: None,
            input_max: None,
            initial_input: None,
            setpoint: None,
            iterations: 1,
            backtracking: 0,
            qp: QpKind::Box,
            grid: GridKind::Tensor,
            phases: Phases::Whole,
        }
    }
}

impl Config {
    /// The paper's setting: the default file plus the uncertain rest angle.
    pub fn paper() -> Self {
        Self {
            uncertain: vec![UncertainSpec::paper_rest_angle()],
            ..Self::default()
        }
    }

    /// Parses TOML text and validates it. An absent `[[uncertain]]` means the paper's uncertain
    /// rest angle; `uncertain = []` makes the problem deterministic. An absent `[mpc] qp` means
    /// `box`, or `clarabel` when the file has `[[constraint]]` (the box QP cannot impose them).
    ///
    /// ```
    /// use controller::config::Config;
    ///
    /// let cfg = Config::from_toml("[mpc]\nhorizon = 1.5\n")?;
    /// assert_eq!(cfg.mpc.horizon, 1.5);
    /// // A bad value is refused with the key it names, before any work.
    /// let err = Config::from_toml("[mpc]\nhorizon = -1.0\n").unwrap_err();
    /// assert!(err.to_string().contains("horizon"), "{err}");
    /// # Ok::<(), controller::config::ConfigError>(())
    /// ```
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string().trim().to_string()))?;
        let (model, parameters) = take_plant(&mut table)?;
        // The rest is read from the text with `[plant]`'s lines that `take_plant` took blanked
        // out, so that errors point at the user's lines; a `[plant]` written otherwise (inline
        // or dotted) is read from the table written out again.
        let rewritten = match model {
            Some(m) => Some(match blank_plant_lines(text, m != ModelKind::Drivetrain) {
                Some(blanked) => blanked,
                None => toml::to_string(&table).map_err(|e| ConfigError::Parse(e.to_string()))?,
            }),
            None => None,
        };
        let text = rewritten.as_deref().unwrap_or(text);
        let has_uncertain = table.contains_key("uncertain");
        let has_qp = table
            .get("mpc")
            .and_then(|m| m.as_table())
            .is_some_and(|m| m.contains_key("qp"));
        let mut cfg: Config = toml::from_str(text).map_err(|e: toml::de::Error| {
            let message = e.to_string().trim().to_string();
            // Serde's error for a bad choice (an unknown variant) names the value, not its key:
            // the key is found from the error's position in the text.
            let key = e.span().and_then(|span| key_at(text, span.start));
            ConfigError::Parse(match key {
                Some(key) if !message.contains(&key) => format!("{key}: {message}"),
                _ => message,
            })
        })?;
        cfg.model = model.unwrap_or_default();
        cfg.parameters = parameters;
        cfg.model_input_and_time(&table)?;
        if cfg.model != ModelKind::Drivetrain {
            // Every parameter present, so that a file and its printed form are equal.
            for p in cfg.model.parameters() {
                cfg.parameters.entry(p.name.into()).or_insert(p.nominal);
            }
        }
        if !has_uncertain {
            cfg.uncertain = UncertainSpec::defaults(cfg.model);
        }
        if !has_qp && !cfg.constraint.is_empty() {
            // The box QP has box bounds only: with constraints the default is the one that can
            // impose them. An explicit `qp = "box"` is refused with them (`validate`).
            cfg.mpc.qp = QpKind::Clarabel;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// The whole configuration as TOML: every section and key with its value, defaults filled
    /// in (a constraint's too: [`ConstraintSpec::effective`]), absent optional keys left out. [`Config::from_toml`] of the text gives `self` back
    /// (every `f64` exactly), and serialising that again gives the same text.
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        let error =
            |e: &dyn std::fmt::Display| invalid("config", format!("cannot write as TOML: {e}"));
        let filled = Config {
            constraint: self
                .constraint
                .iter()
                .map(ConstraintSpec::effective)
                .collect(),
            ..self.clone()
        };
        let mut table = toml::Table::try_from(&filled).map_err(|e| error(&e))?;
        let mut plant = toml::Table::new();
        plant.insert("model".into(), self.model.name().into());
        match self.model {
            ModelKind::Drivetrain => {
                let params = toml::Table::try_from(self.plant).map_err(|e| error(&e))?;
                plant.extend(params);
            }
            other => {
                for (p, v) in other.parameters().iter().zip(self.parameter_vector()) {
                    plant.insert(p.name.into(), v.into());
                }
            }
        }
        if self.model != ModelKind::Drivetrain {
            // The drivetrain's torque step: another model refuses it when read back.
            if let Some(input) = table.get_mut("input").and_then(|i| i.as_table_mut()) {
                input.remove("torque");
            }
        }
        // `[plant]` first, as a reader expects it.
        let mut out = toml::Table::new();
        out.insert("plant".into(), plant.into());
        table.remove("plant");
        out.extend(table);
        toml::to_string(&out).map_err(|e| error(&e))
    }

    /// The model's parameter vector at the configured values (in its parameter order).
    pub fn parameter_vector(&self) -> Vec<f64> {
        match self.model {
            ModelKind::Drivetrain => self.plant.to_vec(),
            other => other
                .parameters()
                .iter()
                .map(|p| self.parameters.get(p.name).copied().unwrap_or(p.nominal))
                .collect(),
        }
    }

    /// Refuses a model other than the drivetrain for `what` (a command or mode that runs the
    /// drivetrain only), naming both.
    pub fn require_drivetrain(&self, what: &str) -> Result<(), ConfigError> {
        match self.model {
            ModelKind::Drivetrain => Ok(()),
            other => Err(invalid(
                "plant.model",
                format!(
                    "{what} runs the drivetrain only, not model \"{}\"",
                    other.name()
                ),
            )),
        }
    }

    /// The constant input of `gpc propagate`, one value per input of the model: the drivetrain's
    /// `[input] torque`; another model's `[input] values`, else `[mpc] initial_input`, else the
    /// midpoints of `[mpc] input_min` and `input_max` (which a validated config of such a model
    /// has).
    pub fn constant_input(&self) -> Vec<f64> {
        if self.model == ModelKind::Drivetrain {
            return vec![self.input.torque];
        }
        let m = &self.mpc;
        if let Some(v) = self.input.values.as_ref().or(m.initial_input.as_ref()) {
            return v.clone();
        }
        match (&m.input_min, &m.input_max) {
            (Some(lo), Some(hi)) => lo.iter().zip(hi).map(|(l, h)| 0.5 * (l + h)).collect(),
            _ => vec![0.0; self.model.inputs().len()],
        }
    }

    /// What [`Config::from_toml`] does for a model other than the drivetrain with `[input]` and
    /// `[time]` (`table`: the file's, to see which keys it gives): refuses the drivetrain's
    /// `input.torque`, and fills an absent `time.horizon` or `time.step` from
    /// [`TimeSpec::model_defaults`].
    fn model_input_and_time(&mut self, table: &toml::Table) -> Result<(), ConfigError> {
        if self.model == ModelKind::Drivetrain {
            return Ok(());
        }
        let gives = |section: &str, key: &str| {
            table
                .get(section)
                .and_then(|s| s.as_table())
                .is_some_and(|s| s.contains_key(key))
        };
        if gives("input", "torque") {
            return Err(invalid(
                "input.torque",
                format!(
                    "is the drivetrain's torque step; model \"{}\" takes input.values = [{}]",
                    self.model.name(),
                    self.input_names()
                ),
            ));
        }
        let defaults = TimeSpec::model_defaults(&self.mpc);
        if !(defaults.horizon.is_finite() && defaults.horizon > 0.0) {
            // A bad `mpc.horizon`, which `validate` names.
            return Ok(());
        }
        if !gives("time", "horizon") {
            self.time.horizon = defaults.horizon;
        }
        if !gives("time", "step") {
            // Not past a shorter horizon given.
            self.time.step = defaults.step.min(self.time.horizon);
        }
        Ok(())
    }

    /// The model's input names, comma-separated (for messages).
    fn input_names(&self) -> String {
        let names: Vec<&str> = self.model.inputs().iter().map(|q| q.name).collect();
        names.join(", ")
    }

    /// `[input]`: the drivetrain's finite `torque` and no `values`; another model's `values`
    /// one finite value per input inside `[mpc] input_min` and `input_max`.
    fn validate_input(&self) -> Result<(), ConfigError> {
        let values = self.input.values.as_deref();
        if self.model == ModelKind::Drivetrain {
            if values.is_some() {
                return Err(invalid(
                    "input.values",
                    "the drivetrain's constant input is input.torque: remove input.values",
                ));
            }
            return finite("input.torque", self.input.torque);
        }
        let Some(values) = values else {
            return Ok(());
        };
        let nu = self.model.inputs().len();
        if values.len() != nu {
            return Err(invalid(
                "input.values",
                format!(
                    "needs {nu} entries ({}) for model \"{}\", got {}",
                    self.input_names(),
                    self.model.name(),
                    values.len()
                ),
            ));
        }
        let (lo, hi) = (self.mpc.input_min.as_deref(), self.mpc.input_max.as_deref());
        for (i, &v) in values.iter().enumerate() {
            let key = format!("input.values[{i}]");
            finite(&key, v)?;
            let (l, h) = (
                lo.map_or(f64::NEG_INFINITY, |b| b[i]),
                hi.map_or(f64::INFINITY, |b| b[i]),
            );
            if v < l || v > h {
                return Err(invalid(
                    key,
                    format!(
                        "{} must lie within mpc.input_min[{i}] and mpc.input_max[{i}], [{l}, {h}], got {v}",
                        self.model.inputs()[i].name
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Reads and validates a file; `None` gives the paper's defaults.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            None => Ok(Self::paper()),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|reason| ConfigError::Io {
                    path: p.display().to_string(),
                    reason,
                })?;
                Self::from_toml(&text)
            }
        }
    }

    /// The distributions of the uncertain parameters, with their parameter indices.
    pub fn uncertain_parameters(&self) -> Result<Vec<(usize, Distribution)>, ConfigError> {
        let mut out = Vec::with_capacity(self.uncertain.len());
        let names = self.model.parameter_names();
        for (i, u) in self.uncertain.iter().enumerate() {
            let key = format!("uncertain[{i}]");
            let index = names
                .iter()
                .position(|n| *n == u.parameter)
                .ok_or_else(|| {
                    invalid(
                        format!("{key}.parameter"),
                        format!(
                            "unknown parameter \"{}\" (one of {})",
                            u.parameter,
                            names.join(", ")
                        ),
                    )
                })?;
            if out.iter().any(|(j, _)| *j == index) {
                return Err(invalid(
                    format!("{key}.parameter"),
                    format!("\"{}\" is uncertain twice", u.parameter),
                ));
            }
            let dist = u.to_distribution(&key)?;
            check_support(&key, &self.model.parameters()[index], &dist)?;
            out.push((index, dist));
        }
        Ok(out)
    }

    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_plant()?;
        self.uncertain_parameters()?;
        for (key, v) in [
            ("initial.angle", self.initial.angle),
            ("initial.speed", self.initial.speed),
        ] {
            if let Some(v) = v {
                finite(key, v)?;
            }
        }
        self.validate_gpc()?;
        positive("time.horizon", self.time.horizon)?;
        positive("time.step", self.time.step)?;
        if self.time.step > self.time.horizon {
            return Err(invalid("time.step", "must not exceed time.horizon"));
        }
        self.validate_ocp()?;
        self.validate_mpc()?;
        // After `[mpc]`: its input bounds are checked.
        self.validate_input()?;
        self.validate_adaptive()?;
        let states = self.model.state_names();
        for (i, c) in self.constraint.iter().enumerate() {
            c.validate(&format!("constraint[{i}]"), &states)?;
        }
        Ok(())
    }

    /// The chance constraints of `[[constraint]]`, as the OCP takes them.
    pub fn chance_constraints(&self) -> Vec<ChanceConstraint> {
        let states = self.model.state_names();
        self.constraint
            .iter()
            .map(|c| c.to_constraint(&states))
            .collect()
    }

    /// The configuration with every constraint imposed by `method` (the campaign's
    /// `robust-mean`, `robust-nodes` and `robust-quantile`); the tightening goes with `moment`
    /// only, the samples with `quantile` only (a changed method takes its defaults).
    pub fn with_constraint_method(&self, method: ConstraintMethod) -> Self {
        let mut c = self.clone();
        for k in &mut c.constraint {
            if k.method != method {
                k.method = method;
                k.tightening = None;
                k.samples = None;
            }
        }
        c
    }

    /// The configuration with every constraint's probability set to `p`.
    pub fn with_constraint_probability(&self, p: f64) -> Self {
        let mut c = self.clone();
        for k in &mut c.constraint {
            k.probability = p;
        }
        c
    }

    fn validate_adaptive(&self) -> Result<(), ConfigError> {
        let a = &self.adaptive;
        if a.grid_points < 8 || a.grid_points > 100_000 {
            return Err(invalid(
                "adaptive.grid_points",
                format!("must lie in [8, 100000], got {}", a.grid_points),
            ));
        }
        if a.grid_points < 2 * self.mpc.nodes {
            return Err(invalid(
                "adaptive.grid_points",
                format!("must be at least 2 * mpc.nodes = {}", 2 * self.mpc.nodes),
            ));
        }
        positive("adaptive.angle_noise", a.angle_noise)?;
        positive("adaptive.speed_noise", a.speed_noise)?;
        non_negative("adaptive.angle_process", a.angle_process)?;
        non_negative("adaptive.speed_process", a.speed_process)?;
        non_negative("adaptive.min_std", a.min_std)?;
        finite("adaptive.forgetting", a.forgetting)?;
        if !(0.0..1.0).contains(&a.forgetting) {
            return Err(invalid(
                "adaptive.forgetting",
                format!("must lie in [0, 1), got {}", a.forgetting),
            ));
        }
        if a.every == 0 {
            return Err(invalid("adaptive.every", "must be at least 1"));
        }
        positive("adaptive.max_step", a.max_step)
    }

    fn validate_plant(&self) -> Result<(), ConfigError> {
        if self.model != ModelKind::Drivetrain {
            return self.validate_model_parameters();
        }
        let p = &self.plant;
        for (name, v) in PARAMETER_NAMES.iter().zip(p.to_vec()) {
            finite(&format!("plant.{name}"), v)?;
        }
        positive("plant.inertia", p.inertia)?;
        positive("plant.radius", p.radius)?;
        positive("plant.distance", p.distance)?;
        non_negative("plant.stiffness", p.stiffness)?;
        non_negative("plant.damping", p.damping)?;
        if (p.radius - p.distance).abs() < 1e-9 {
            return Err(invalid(
                "plant.distance",
                "must differ from plant.radius (the spring length would reach zero)",
            ));
        }
        Ok(())
    }

    fn validate_gpc(&self) -> Result<(), ConfigError> {
        let g = &self.gpc;
        check_nodes(
            "gpc",
            g.degree,
            g.nodes,
            g.method,
            self.uncertain.len(),
            g.grid,
        )
    }

    fn validate_ocp(&self) -> Result<(), ConfigError> {
        let o = &self.ocp;
        if o.intervals == 0 {
            return Err(invalid("ocp.intervals", "must be at least 1"));
        }
        if o.substeps == 0 {
            return Err(invalid("ocp.substeps", "must be at least 1"));
        }
        if o.max_iterations == Some(0) {
            return Err(invalid("ocp.max_iterations", "must be at least 1"));
        }
        check_weights("ocp", o.epsilon, &o.q_weights, o.r_weight)?;
        check_bounds("ocp", o.torque_min, o.torque_max)?;
        if o.reference == ReferenceKind::Free && self.gpc.coupling != Coupling::Decoupled {
            return Err(invalid(
                "ocp.reference",
                "\"free\" (section IV.B) is implemented for gpc.coupling = \"decoupled\" only",
            ));
        }
        check_nodes(
            "ocp",
            o.degree,
            o.nodes,
            self.gpc.method,
            self.uncertain.len(),
            self.gpc.grid,
        )
    }

    fn validate_mpc(&self) -> Result<(), ConfigError> {
        let m = &self.mpc;
        positive("mpc.horizon", m.horizon)?;
        if m.intervals == 0 {
            return Err(invalid("mpc.intervals", "must be at least 1"));
        }
        if m.intervals >= shm_types::MAX_KNOTS {
            return Err(invalid(
                "mpc.intervals",
                format!(
                    "must be at most {} (a command carries at most {} knots), got {}",
                    shm_types::MAX_KNOTS - 1,
                    shm_types::MAX_KNOTS,
                    m.intervals
                ),
            ));
        }
        if m.substeps == 0 {
            return Err(invalid("mpc.substeps", "must be at least 1"));
        }
        if m.iterations == 0 {
            return Err(invalid("mpc.iterations", "must be at least 1"));
        }
        if !self.constraint.is_empty() && m.qp == QpKind::Box {
            return Err(invalid(
                "mpc.qp",
                "the box QP cannot impose [[constraint]] (it has box bounds only): set qp = \
                 \"clarabel\" (the default with constraints: remove the key) or remove the \
                 constraints",
            ));
        }
        if m.phases == Phases::Split && m.backtracking > 0 {
            return Err(invalid(
                "mpc.phases",
                "\"split\" takes the full step in its feedback phase (no cost evaluation \
                 there): set backtracking = 0, or phases = \"whole\"",
            ));
        }
        if self.model == ModelKind::Drivetrain {
            check_weights("mpc", m.epsilon, &m.q_weights, m.r_weight)?;
            check_bounds("mpc", m.torque_min, m.torque_max)?;
            if m.setpoint.is_some() {
                return Err(invalid(
                    "mpc.setpoint",
                    "the drivetrain tracks the ramp of eq. (29): remove the setpoints",
                ));
            }
        }
        self.validate_model_mpc()?;
        check_nodes(
            "mpc",
            m.degree,
            m.nodes,
            Method::Projection,
            self.uncertain.len(),
            m.grid,
        )
    }
}

impl Config {
    /// `[mpc]` of a model other than the drivetrain: every per-state and per-input array sized
    /// to the model, weights non-negative, bounds ordered, setpoints on its states.
    fn validate_model_mpc(&self) -> Result<(), ConfigError> {
        let m = &self.mpc;
        // The drivetrain's torque keys bound nothing here, but what is given must read back.
        finite("mpc.torque_min", m.torque_min)?;
        finite("mpc.torque_max", m.torque_max)?;
        let (states, inputs) = (self.model.state_names(), self.model.inputs());
        let (nx, nu) = (states.len(), inputs.len());
        let names = |q: &[crate::model::Quantity]| -> String {
            q.iter().map(|q| q.name).collect::<Vec<_>>().join(", ")
        };
        let sized = |key: &str, v: &[f64], n: usize, what: &str| -> Result<(), ConfigError> {
            if v.len() != n {
                return Err(invalid(
                    format!("mpc.{key}"),
                    format!("needs {n} entries ({what}), got {}", v.len()),
                ));
            }
            for (i, &w) in v.iter().enumerate() {
                finite(&format!("mpc.{key}[{i}]"), w)?;
            }
            Ok(())
        };
        let state_list = states.join(", ");
        let input_list = names(inputs);
        let eps = m.epsilon;
        if !(eps > 0.0 && eps < 1.0) {
            return Err(invalid(
                "mpc.epsilon",
                format!("must lie in (0, 1), got {eps}"),
            ));
        }
        sized("q_weights", &m.q_weights, nx, &state_list)?;
        let non_negative_all = |key: &str, v: &[f64]| {
            v.iter()
                .enumerate()
                .try_for_each(|(i, &w)| non_negative(&format!("mpc.{key}[{i}]"), w))
        };
        non_negative_all("q_weights", &m.q_weights)?;
        for (key, v, n, what) in [
            ("r_weights", &m.r_weights, nu, &input_list),
            ("rate_weights", &m.rate_weights, nu, &input_list),
            ("variance_weights", &m.variance_weights, nx, &state_list),
        ] {
            if let Some(v) = v {
                sized(key, v, n, what)?;
                non_negative_all(key, v)?;
            }
        }
        let drivetrain = self.model == ModelKind::Drivetrain;
        let torque = (vec![m.torque_min], vec![m.torque_max]);
        let (lo, hi) = match (&m.input_min, &m.input_max) {
            (Some(lo), Some(hi)) => (lo, hi),
            (None, None) if drivetrain => (&torque.0, &torque.1),
            _ => {
                return Err(invalid(
                    "mpc.input_min",
                    format!(
                        "model \"{}\" needs input_min and input_max ({input_list})",
                        self.model.name()
                    ),
                ))
            }
        };
        sized("input_min", lo, nu, &input_list)?;
        sized("input_max", hi, nu, &input_list)?;
        for (i, (l, h)) in lo.iter().zip(hi).enumerate() {
            if l >= h {
                return Err(invalid(
                    format!("mpc.input_min[{i}]"),
                    format!("must be < mpc.input_max[{i}] ({l} >= {h})"),
                ));
            }
        }
        if let Some(u) = &m.initial_input {
            sized("initial_input", u, nu, &input_list)?;
        }
        for (name, &v) in m.setpoint.iter().flatten() {
            if !states.contains(&name.as_str()) {
                return Err(invalid(
                    format!("mpc.setpoint.{name}"),
                    format!("unknown state (one of {state_list})"),
                ));
            }
            finite(&format!("mpc.setpoint.{name}"), v)?;
        }
        if let Some(x) = &self.initial.state {
            if x.len() != nx {
                return Err(invalid(
                    "initial.state",
                    format!("needs {nx} entries ({state_list}), got {}", x.len()),
                ));
            }
            for (i, &v) in x.iter().enumerate() {
                finite(&format!("initial.state[{i}]"), v)?;
            }
        }
        Ok(())
    }

    /// A model's `[plant]` keys: each one of its parameters, within its range.
    fn validate_model_parameters(&self) -> Result<(), ConfigError> {
        let params = self.model.parameters();
        for (name, &v) in &self.parameters {
            let key = format!("plant.{name}");
            let Some(p) = params.iter().find(|p| p.name == name) else {
                return Err(invalid(
                    key,
                    format!(
                        "unknown parameter of model \"{}\" (one of {})",
                        self.model.name(),
                        self.model.parameter_names().join(", ")
                    ),
                ));
            };
            if !p.accepts(v) {
                return Err(invalid(key, range_message(p, v)));
            }
        }
        Ok(())
    }
}

/// Why `v` is not a valid value of `p`.
fn range_message(p: &crate::model::Parameter, v: f64) -> String {
    format!("must be finite and {}, got {v}", range_text(p))
}

/// A parameter's valid range in words (`> 0` for a strictly positive one).
fn range_text(p: &crate::model::Parameter) -> String {
    let low = match p.min {
        m if m == f64::MIN_POSITIVE => "> 0".to_string(),
        m if m == f64::NEG_INFINITY => String::new(),
        m => format!(">= {m}"),
    };
    let high = match p.max {
        m if m == f64::INFINITY => String::new(),
        m => format!("<= {m}"),
    };
    match (low.is_empty(), high.is_empty()) {
        (true, true) => "any value".into(),
        (false, true) => low,
        (true, false) => high,
        (false, false) => format!("{low} and {high}"),
    }
}

/// An uncertain parameter's distribution must stay where the model is valid: a support that
/// reaches past the parameter's range would draw invalid plants.
fn check_support(
    key: &str,
    p: &crate::model::Parameter,
    dist: &Distribution,
) -> Result<(), ConfigError> {
    let (lo, hi) = dist.standard_support();
    let (a, b) = (dist.to_physical(lo), dist.to_physical(hi));
    let (low, high) = (a.min(b), a.max(b));
    if low < p.min || high > p.max {
        return Err(invalid(
            format!("{key}.distribution"),
            format!(
                "its support [{low}, {high}] reaches outside where \"{}\" is valid ({}): \
                 choose a bounded distribution (uniform or beta) inside it",
                p.name,
                range_text(p)
            ),
        ));
    }
    Ok(())
}

/// `text` with the lines of its `[plant]` section blanked (`whole`) or only its `model = ` line;
/// `None` if the section is not a plain `[plant]` table with one `model = ` line.
fn blank_plant_lines(text: &str, whole: bool) -> Option<String> {
    let mut in_plant = false;
    let mut found = false;
    let mut out = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if trimmed.starts_with('[') {
            in_plant = trimmed.starts_with("[plant]");
        }
        let is_model = in_plant && trimmed.split('=').next().map(str::trim) == Some("model");
        found |= is_model;
        if in_plant && (whole || is_model) {
            out.push_str(if line.ends_with('\n') { "\n" } else { "" });
        } else {
            out.push_str(line);
        }
    }
    found.then_some(out)
}

/// `[plant]` of a TOML table: removes `model` (if given) and, for a model other than the
/// drivetrain, the whole section, returned as its parameter map (the drivetrain's keys stay for
/// [`DrivetrainParams`]). `None`: no `model` key.
fn take_plant(
    table: &mut toml::Table,
) -> Result<(Option<ModelKind>, BTreeMap<String, f64>), ConfigError> {
    let Some(plant) = table.get_mut("plant").and_then(|p| p.as_table_mut()) else {
        return Ok((None, BTreeMap::new()));
    };
    let Some(name) = plant.remove("model") else {
        return Ok((None, BTreeMap::new()));
    };
    let model = name.as_str().and_then(ModelKind::parse).ok_or_else(|| {
        let all: Vec<&str> = ModelKind::ALL.iter().map(|k| k.name()).collect();
        invalid(
            "plant.model",
            format!("unknown model {name} (one of {})", all.join(", ")),
        )
    })?;
    if model == ModelKind::Drivetrain {
        return Ok((Some(model), BTreeMap::new()));
    }
    let mut parameters = BTreeMap::new();
    for (key, v) in std::mem::take(plant) {
        let value = v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or_else(|| invalid(format!("plant.{key}"), format!("must be a number, got {v}")))?;
        parameters.insert(key, value);
    }
    table.remove("plant");
    Ok((Some(model), parameters))
}

/// The dotted key whose value is at byte `offset` of the TOML `text`: the key before the `=` on
/// that line, after the last table header above it (`[a]` gives `a.key`, the `i`-th `[[a]]`
/// gives `a[i].key`). `None` where the line has no `key =`.
fn key_at(text: &str, offset: usize) -> Option<String> {
    let before = text.get(..offset)?;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = &text[line_start..];
    let line = &line[..line.find('\n').unwrap_or(line.len())];
    let key = line.split_once('=')?.0.trim().trim_matches('"');
    if key.is_empty() || key.starts_with('[') {
        return None;
    }
    let headers: Vec<&str> = text[..line_start].lines().map(str::trim).collect();
    let Some(header) = headers.iter().rev().find(|l| l.starts_with('[')) else {
        return Some(key.to_string());
    };
    let section = match header.strip_prefix("[[") {
        Some(rest) => {
            let name = rest.split("]]").next().unwrap_or_default().trim();
            let count = headers
                .iter()
                .filter(|l| {
                    l.strip_prefix("[[")
                        .and_then(|r| r.split("]]").next())
                        .map(str::trim)
                        == Some(name)
                })
                .count();
            format!("{name}[{}]", count - 1)
        }
        None => header
            .trim_start_matches('[')
            .split(']')
            .next()
            .unwrap_or_default()
            .trim()
            .to_string(),
    };
    Some(format!("{section}.{key}"))
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(key, format!("must be finite, got {v}")))
    }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be > 0, got {v}")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be >= 0, got {v}")))
    }
}

fn check_weights(section: &str, eps: f64, q: &[f64], r: f64) -> Result<(), ConfigError> {
    finite(&format!("{section}.epsilon"), eps)?;
    if !(eps > 0.0 && eps < 1.0) {
        return Err(invalid(
            format!("{section}.epsilon"),
            format!("must lie in (0, 1), got {eps}"),
        ));
    }
    if q.len() != 2 {
        return Err(invalid(
            format!("{section}.q_weights"),
            format!("needs 2 entries (angle, speed), got {}", q.len()),
        ));
    }
    for (i, &w) in q.iter().enumerate() {
        non_negative(&format!("{section}.q_weights[{i}]"), w)?;
    }
    positive(&format!("{section}.r_weight"), r)
}

fn check_bounds(section: &str, lo: f64, hi: f64) -> Result<(), ConfigError> {
    finite(&format!("{section}.torque_min"), lo)?;
    finite(&format!("{section}.torque_max"), hi)?;
    if lo >= hi {
        return Err(invalid(
            format!("{section}.torque_min"),
            format!("must be < {section}.torque_max ({lo} >= {hi})"),
        ));
    }
    if lo > 0.0 || hi < 0.0 {
        return Err(invalid(
            format!("{section}.torque_min"),
            format!("the bounds [{lo}, {hi}] must contain zero (the safe torque)"),
        ));
    }
    Ok(())
}

/// The node count must support the basis: PM and gLS need a rule exact to degree 2d
/// (`q >= d + 1` nodes per dimension); LS needs at least as many points as basis functions. A
/// Smolyak grid has its level set from the degree (exact to `2 d + 1`) and does not use
/// `nodes`; least squares on it is checked for rank when the map is built.
fn check_nodes(
    section: &str,
    degree: usize,
    nodes: usize,
    method: Method,
    dims: usize,
    grid: GridKind,
) -> Result<(), ConfigError> {
    if nodes == 0 {
        return Err(invalid(format!("{section}.nodes"), "must be at least 1"));
    }
    if dims == 0 || grid == GridKind::Smolyak {
        return Ok(());
    }
    let points = (nodes as f64).powi(dims as i32);
    let basis = binomial(dims + degree, dims);
    let ok = match method {
        Method::Projection | Method::WeightedLeastSquares => nodes > degree,
        Method::LeastSquares => points >= basis,
    };
    if ok {
        Ok(())
    } else {
        Err(invalid(
            format!("{section}.nodes"),
            format!(
                "{nodes} nodes per dimension are too few for degree {degree} with {method:?} \
                 (need nodes >= degree + 1 for projection and weighted least squares, \
                 nodes^dims >= basis size {basis} for least squares)"
            ),
        ))
    }
}

fn binomial(n: usize, k: usize) -> f64 {
    (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_paper() {
        let c = Config::from_toml("").unwrap();
        assert_eq!(c, Config::paper());
        let u = c.uncertain_parameters().unwrap();
        assert_eq!(u.len(), 1);
        assert_eq!(u[0].0, 5);
    }

    #[test]
    fn explicit_empty_uncertain_list_is_deterministic() {
        let c = Config::from_toml("uncertain = []").unwrap();
        assert!(c.uncertain.is_empty());
    }

    fn err(text: &str) -> String {
        Config::from_toml(text).unwrap_err().to_string()
    }

    #[test]
    fn bad_values_name_their_key() {
        assert!(err("[plant]\nfoo = 1").contains("foo"));
        assert!(err(
            "[[uncertain]]\nparameter = \"mass\"\ndistribution = \"uniform\"\nlow = 0\nhigh = 1"
        )
        .contains("uncertain[0].parameter"));
        assert!(err(
            "[[uncertain]]\nparameter = \"damping\"\ndistribution = \"uniform\"\nlow = 1\nhigh = 0"
        )
        .contains("low"));
        assert!(err(
            "[[uncertain]]\nparameter = \"damping\"\ndistribution = \"normal\"\nmean = 1\nstd = 0"
        )
        .contains("std"));
        assert!(err("[gpc]\ndegree = 6\nnodes = 5").contains("gpc.nodes"));
        assert!(err("[ocp]\nepsilon = 1.5").contains("ocp.epsilon"));
        assert!(err("[ocp]\ntorque_min = 1\ntorque_max = 2").contains("ocp.torque_min"));
        let cstr =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml"))
                .unwrap();
        let nan = Config::from_toml(&cstr.replace("[mpc]\n", "[mpc]\ntorque_max = nan\n"));
        assert!(nan.unwrap_err().to_string().contains("mpc.torque_max"));
        assert!(err("[ocp]\ntorque_min = 3\ntorque_max = 2").contains("ocp.torque_min"));
        assert!(err("[ocp]\nintervals = 0").contains("ocp.intervals"));
        assert!(Config::from_toml("[mpc]\nintervals = 63").is_ok());
        assert!(err("[mpc]\nintervals = 64").contains("mpc.intervals"));
        assert!(err("[time]\nhorizon = -1").contains("time.horizon"));
        assert!(err("[plant]\ninertia = nan").contains("plant.inertia"));
        assert!(err("[gpc]\nmethod = \"magic\"").contains("gpc.method"));
        assert!(err("[adaptive]\nevery = 0").contains("adaptive.every"));
        assert!(err("[adaptive]\nspeed_noise = 0").contains("adaptive.speed_noise"));
        assert!(err("[adaptive]\nforgetting = 1").contains("adaptive.forgetting"));
        assert!(err("[adaptive]\ngrid_points = 4").contains("adaptive.grid_points"));
        assert!(err("[adaptive]\nmin_std = -1").contains("adaptive.min_std"));
        assert!(err("[adaptive]\nfoo = 1").contains("foo"));
    }

    const CSTR: &str = "[plant]\nmodel = \"cstr\"\n[mpc]\nq_weights = [0.0, 1.0, 0.0, 0.0]\n\
                        input_min = [5.0, -8500.0]\ninput_max = [100.0, 0.0]\n\
                        horizon = 0.1\nintervals = 20\nsubsteps = 5\n";

    /// Another model's `[time]` defaults to one MPC horizon in the MPC's integrator step, a key
    /// given is kept (and the step not past a shorter horizon); the drivetrain keeps 10 s in
    /// steps of 0.01 s.
    #[test]
    fn another_models_time_grid_defaults_to_its_mpc_horizon() {
        let c = Config::from_toml(CSTR).unwrap();
        assert_eq!((c.time.horizon, c.time.step), (0.1, 0.1 / 100.0));
        let c = Config::from_toml(&format!("{CSTR}[time]\nhorizon = 0.5\n")).unwrap();
        assert_eq!((c.time.horizon, c.time.step), (0.5, 0.001));
        let c = Config::from_toml(&format!("{CSTR}[time]\nhorizon = 0.0005\n")).unwrap();
        assert_eq!((c.time.horizon, c.time.step), (0.0005, 0.0005));
        let c = Config::from_toml(&format!("{CSTR}[time]\nstep = 0.01\n")).unwrap();
        assert_eq!((c.time.horizon, c.time.step), (0.1, 0.01));
        assert_eq!(Config::from_toml("").unwrap().time, TimeSpec::default());
        assert!(err(&format!("{CSTR}[time]\nstep = 0.2\n")).contains("time.step"));
        round_trips(&Config::from_toml(CSTR).unwrap());
    }

    /// The constant input: the drivetrain's torque; another model's `values`, else
    /// `[mpc] initial_input`, else the bounds' midpoints. Each key refused where it is not the
    /// model's, `values` sized and within the bounds, every error naming its key.
    #[test]
    fn the_constant_input_is_the_models_and_its_keys_are_checked() {
        assert_eq!(Config::paper().constant_input(), [1.0]);
        let c = Config::from_toml("[input]\ntorque = 0.5").unwrap();
        assert_eq!(c.constant_input(), [0.5]);
        assert_eq!(
            Config::from_toml(CSTR).unwrap().constant_input(),
            [52.5, -4250.0]
        );
        let c = Config::from_toml(&format!("{CSTR}initial_input = [5.0, 0.0]\n")).unwrap();
        assert_eq!(c.constant_input(), [5.0, 0.0]);
        let text = format!("{CSTR}initial_input = [5.0, 0.0]\n[input]\nvalues = [10, -1]\n");
        let c = Config::from_toml(&text).unwrap();
        assert_eq!(c.constant_input(), [10.0, -1.0]);
        let printed = round_trips(&c);
        assert!(!printed.contains("torque ="), "{printed}");
        assert!(err("[input]\nvalues = [1.0]").contains("input.values"));
        assert!(err(&format!("{CSTR}[input]\ntorque = 1.0")).contains("input.torque"));
        assert!(err(&format!("{CSTR}[input]\nvalues = [5.0]")).contains("input.values"));
        assert!(err(&format!("{CSTR}[input]\nvalues = [5.0, inf]")).contains("input.values[1]"));
        assert!(err(&format!("{CSTR}[input]\nvalues = [4.0, 0.0]")).contains("input.values[0]"));
        assert!(err(&format!("{CSTR}[input]\nvalues = [5.0, 1.0]")).contains("input.values[1]"));
        assert!(err("[input]\ntorque = nan").contains("input.torque"));
    }

    /// `to_toml` reads back to the same `Config` (every f64 bit for bit) and prints the same text
    /// again.
    fn round_trips(cfg: &Config) -> String {
        let text = cfg.to_toml().unwrap();
        let back = Config::from_toml(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(&back, cfg, "{text}");
        assert_eq!(back.to_toml().unwrap(), text);
        text
    }

    #[test]
    fn the_toml_form_round_trips() {
        let paper = round_trips(&Config::paper());
        // Every section is written out, the paper's uncertain rest angle included, with pi/4
        // and 3 pi/4 exact.
        for section in [
            "[plant]",
            "[[uncertain]]",
            "[initial]",
            "[input]",
            "[gpc]",
            "[time]",
            "[ocp]",
            "[mpc]",
            "[adaptive]",
        ] {
            assert!(paper.contains(section), "{section} missing:\n{paper}");
        }
        assert!(paper.contains("parameter = \"rest_angle\""), "{paper}");
        assert!(
            !paper.contains("mean ="),
            "absent keys are left out:\n{paper}"
        );
        assert_eq!(Config::from_toml("").unwrap().to_toml().unwrap(), paper);

        // No uncertainty: stays deterministic (an absent list would mean the paper's).
        let det = Config::from_toml("uncertain = []").unwrap();
        let text = round_trips(&det);
        assert!(Config::from_toml(&text).unwrap().uncertain.is_empty());

        // Optional keys, several parameters and families, values that are not short decimals.
        let cfg = Config::from_toml(
            "[initial]\nangle = 0.1\nspeed = -0.30000000000000004\n\
             [[uncertain]]\nparameter = \"damping\"\ndistribution = \"gamma\"\n\
             shape = 3.0\nscale = 0.1\nbasis = \"arbitrary\"\n\
             [[uncertain]]\nparameter = \"rest_angle\"\ndistribution = \"normal\"\n\
             mean = 1.5707963267948966\nstd = 1e-7\n\
             [ocp]\nq_weights = [0.1, 3.0]\ntorque_min = -2.5e-3\n\
             [time]\nhorizon = 12.345678901234567\n",
        )
        .unwrap();
        let text = round_trips(&cfg);
        assert!(text.contains("[[uncertain]]"), "{text}");
        assert_eq!(Config::from_toml(&text).unwrap().uncertain.len(), 2);
    }

    #[test]
    fn constraint_keys_are_checked_and_named() {
        let c = |body: &str| format!("[[constraint]]\nstate = \"speed\"\n{body}");
        assert!(err(&c("probability = 0.9")).contains("constraint[0]"));
        assert!(err(&c("upper = 1\nprobability = 1.0")).contains("constraint[0].probability"));
        assert!(err(&c("upper = 1\nprobability = 0")).contains("constraint[0].probability"));
        assert!(err(&c("upper = 1\nlower = 2")).contains("constraint[0].lower"));
        assert!(err(&c("upper = nan")).contains("constraint[0].upper"));
        assert!(err(&c(
            "upper = 1\nmethod = \"nodes\"\ntightening = \"gaussian\""
        ))
        .contains("constraint[0].tightening"));
        assert!(err(&c("upper = 1\nfrom = 2\nuntil = 1")).contains("constraint[0].until"));
        assert!(err(&c("upper = 1\nfrom = inf")).contains("constraint[0].from"));
        assert!(err(&c("upper = 1\nslack_weight = -1")).contains("constraint[0].slack_weight"));
        // Serde names the key of a bad choice and of an unknown key.
        assert!(err("[[constraint]]\nstate = \"torque\"\nupper = 1").contains("state"));
        assert!(err(&c("upper = 1\nmethod = \"magic\"")).contains("method"));
        assert!(err(&c("upper = 1\nbound = 2")).contains("bound"));
        assert!(err("[[constraint]]\nupper = 1").contains("state"));
        // The second entry is named by its index.
        let two = format!("{}\nupper = 1\n{}", c(""), c("upper = 1\nprobability = 2"));
        assert!(err(&two).contains("constraint[1].probability"));
        // Defaults: moment, Cantelli, the whole run, soft with weight 1e4; 0 is hard.
        let k = Config::from_toml(&c("upper = 2"))
            .unwrap()
            .chance_constraints()[0];
        assert_eq!(
            (k.method, k.tightening),
            (ConstraintMethod::Moment, Tightening::Cantelli)
        );
        assert_eq!((k.from, k.until), (f64::NEG_INFINITY, f64::INFINITY));
        assert_eq!(
            (k.probability, k.slack_weight),
            (0.95, Some(DEFAULT_SLACK_WEIGHT))
        );
        let hard = Config::from_toml(&c("upper = 2\nslack_weight = 0")).unwrap();
        assert_eq!(hard.chance_constraints()[0].slack_weight, None);
    }

    /// `samples` belongs to `quantile`, within bounds, and must leave two samples beyond the
    /// per-side quantile (a band's sides hold with `1 - (1 - p) / 2` each).
    #[test]
    fn quantile_samples_are_checked() {
        let c = |body: &str| format!("[[constraint]]\nstate = \"speed\"\nupper = 1\n{body}");
        let q = |body: &str| c(&format!("method = \"quantile\"\n{body}"));
        assert!(err(&c("samples = 100")).contains("constraint[0].samples"));
        assert!(err(&q("samples = 100000")).contains("at most 65536"));
        // p = 0.99: 2 / 0.01 = 200 samples at least.
        assert!(Config::from_toml(&q("probability = 0.99\nsamples = 200")).is_ok());
        assert!(err(&q("probability = 0.99\nsamples = 199")).contains("at least 200"));
        // A band at p = 0.99: each side at 0.995, 400 samples.
        let band = "lower = -1\nprobability = 0.99";
        assert!(err(&q(&format!("{band}\nsamples = 256"))).contains("at least 400"));
        let k = Config::from_toml(&q("samples = 1024"))
            .unwrap()
            .chance_constraints()[0];
        assert_eq!((k.method, k.samples), (ConstraintMethod::Quantile, 1024));
        // Defaults: 256, or 8 samples beyond a side's quantile in a power of two.
        let default = |body: &str| Config::from_toml(&q(body)).unwrap().chance_constraints()[0];
        assert_eq!(default("").samples, 256);
        assert_eq!(default("probability = 0.99").samples, 1024);
        assert_eq!(default(band).samples, 2048);
        assert_eq!(default("probability = 0.999").samples, 8192);
        // Another method drops the samples (and a tightening) for its own defaults.
        let moved = Config::from_toml(&q("samples = 1024"))
            .unwrap()
            .with_constraint_method(ConstraintMethod::Moment);
        assert!(moved.validate().is_ok());
    }

    /// The `[mpc] qp` default depends on the constraints: the box QP without, Clarabel with
    /// (the box QP cannot impose them, and an explicit `box` with them is refused); the
    /// resolved choice is what the file round-trips to.
    #[test]
    fn the_qp_default_is_clarabel_with_constraints() {
        let limit = "[[constraint]]\nstate = \"speed\"\nupper = 2\n";
        let qp = |text: &str| Config::from_toml(text).unwrap().mpc.qp.name();
        assert_eq!(qp(""), "box");
        assert_eq!(qp("[mpc]\nhorizon = 2.0\n"), "box");
        assert_eq!(qp(limit), "clarabel");
        assert_eq!(qp(&format!("[mpc]\nhorizon = 2.0\n{limit}")), "clarabel");
        let e = Config::from_toml(&format!("[mpc]\nqp = \"box\"\n{limit}")).unwrap_err();
        assert!(e.to_string().contains("mpc.qp"), "{e}");
        assert_eq!(qp("[mpc]\nqp = \"clarabel\"\n"), "clarabel");
        let cfg = Config::from_toml(limit).unwrap();
        let text = cfg.to_toml().unwrap();
        assert!(text.contains("qp = \"clarabel\""), "{text}");
        assert_eq!(Config::from_toml(&text).unwrap(), cfg);
    }

    /// The printed form writes out what an absent key means (`gpc config` promises every key):
    /// the slack weight, the open window's end, Cantelli for `moment`, the sample count for
    /// `quantile`; and reads back to the same constraints.
    #[test]
    fn a_constraint_prints_its_defaults() {
        let cfg = Config::from_toml(
            "[[constraint]]\nstate = \"speed\"\nupper = 1.9\n[[constraint]]\nstate = \"speed\"\n\
             upper = 1.9\nmethod = \"quantile\"\nprobability = 0.9\n",
        )
        .unwrap();
        let text = round_trips(&cfg);
        let back = Config::from_toml(&text).unwrap();
        let (moment, quantile) = (&back.constraint[0], &back.constraint[1]);
        assert_eq!(moment.slack_weight, Some(DEFAULT_SLACK_WEIGHT), "{text}");
        assert_eq!(moment.until, Some(f64::INFINITY), "{text}");
        assert_eq!(moment.tightening, Some(Tightening::Cantelli), "{text}");
        assert_eq!((moment.samples, moment.from), (None, None), "{text}");
        assert_eq!(quantile.tightening, None, "{text}");
        let states = ["angle", "speed"];
        assert_eq!(
            quantile.samples,
            Some(cfg.constraint[1].to_constraint(&states).samples),
            "{text}"
        );
        assert!(text.contains("until = inf"), "{text}");
    }

    #[test]
    fn constraints_round_trip_and_absent_ones_are_not_written() {
        assert!(!round_trips(&Config::paper()).contains("constraint"));
        let cfg = Config::from_toml(
            "[[constraint]]\nstate = \"speed_error\"\nupper = 0.3\nlower = -0.25\n\
             probability = 0.9\ntightening = \"gaussian\"\nfrom = 1.5\nuntil = 1e9\n\
             slack_weight = 0\n[[constraint]]\nstate = \"angle\"\nlower = 0.5\n\
             method = \"nodes\"\n",
        )
        .unwrap();
        let text = round_trips(&cfg);
        assert_eq!(text.matches("[[constraint]]").count(), 2, "{text}");
        assert!(text.contains("state = \"speed_error\""), "{text}");
        let k = cfg.with_constraint_method(ConstraintMethod::Mean);
        assert!(k
            .constraint
            .iter()
            .all(|c| c.method == ConstraintMethod::Mean));
        assert!(k.constraint.iter().all(|c| c.tightening.is_none()));
        k.validate().unwrap();
    }

    /// A bad choice is refused by parsing, the error naming its key (found from the error's
    /// position), the i-th `[[table]]` by its index; the aliases of `gpc.method` still parse.
    #[test]
    fn bad_choices_name_their_key() {
        assert!(err("[mpc]\nqp = \"osqp\"").contains("mpc.qp"));
        assert!(err("[ocp]\nreference = \"wavy\"").contains("ocp.reference"));
        assert!(err("[gpc]\ncoupling = \"loose\"").contains("gpc.coupling"));
        let two = "[[uncertain]]\nparameter = \"damping\"\ndistribution = \"uniform\"\n\
                   low = 0.1\nhigh = 1\n[[uncertain]]\nparameter = \"stiffness\"\n\
                   distribution = \"uniform\"\nlow = 0.5\nhigh = 1\nbasis = \"magic\"\n";
        assert!(err(two).contains("uncertain[1].basis"), "{}", err(two));
        assert!(
            err(&two.replace("\"uniform\"\nlow = 0.1", "\"cauchy\"\nlow = 0.1"))
                .contains("uncertain[0].distribution")
        );
        for (alias, method) in [
            ("pm", Method::Projection),
            ("ls", Method::LeastSquares),
            ("gls", Method::WeightedLeastSquares),
        ] {
            let c = Config::from_toml(&format!("[gpc]\nmethod = \"{alias}\"")).unwrap();
            assert_eq!(c.gpc.method, method);
        }
    }

    /// The keys `[ocp]` and `[mpc]` share keep each section's defaults, and an unknown key or a
    /// value of the wrong type in either is named with its section (what a struct flattened
    /// into both would lose, see [`OcpSpec`]).
    #[test]
    fn the_shared_problem_keys_are_named_in_both_sections() {
        let c = Config::default();
        assert_eq!((c.ocp.intervals, c.mpc.intervals), (40, 20));
        assert_eq!((c.ocp.torque_max, c.mpc.torque_max), (10.0, 3.0));
        for section in ["ocp", "mpc"] {
            let e = err(&format!("[{section}]\nhorizn = 2"));
            assert!(e.contains("unknown field `horizn`"), "{e}");
            for key in ["intervals", "degree", "substeps", "r_weight", "torque_min"] {
                let e = err(&format!("[{section}]\n{key} = \"x\""));
                assert!(e.contains(&format!("{section}.{key}")), "{e}");
            }
        }
    }

    #[test]
    fn least_squares_needs_enough_points() {
        assert!(
            Config::from_toml("[gpc]\nmethod = \"least-squares\"\ndegree = 4\nnodes = 5").is_ok()
        );
        assert!(
            err("[gpc]\nmethod = \"least-squares\"\ndegree = 5\nnodes = 5").contains("gpc.nodes")
        );
    }
}
