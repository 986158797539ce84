//! The documents of `gpc`: `table1` ([`Table1Doc`]), `propagate` ([`PropagateDoc`]) and `ocp`
//! (the section V.B problem: [`OcpDoc`]; with `[[constraint]]`: [`ConstrainedOcpDoc`]; a
//! setpoint model: [`SetpointOcpDoc`]). `gpc config` prints TOML ([`crate::config::Config`]),
//! no JSON.
//!
//! Fields are declared in the files' (sorted) key order; see [`super`].

use crate::nan_serde::{f64_or_nan, vec_f64_or_nan};
use crate::paper::Table1Row;
use crate::propagate::Coupling;
use serde::{Deserialize, Deserializer, Serialize};

/// A list of series, each `null` read as NaN.
fn series_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
    let v = Vec::<Vec<Option<f64>>>::deserialize(d)?;
    Ok(v.into_iter()
        .map(|s| s.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
        .collect())
}

/// An optional list of series (with `#[serde(default)]`), each `null` read as NaN.
fn some_series_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<Vec<f64>>>, D::Error> {
    series_or_nan(d).map(Some)
}

/// `gpc table1`: the rows of Table I.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1Doc {
    /// One per scenario, method, coupling, degree and node count.
    pub rows: Vec<Table1Entry>,
}

/// One row of [`Table1Doc`]: a [`Table1Row`] as the file holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1Entry {
    /// `decoupled` or `coupled`.
    pub coupling: String,
    /// Polynomial degree.
    pub d: usize,
    /// Integrated squared error of `x1`.
    #[serde(deserialize_with = "f64_or_nan")]
    pub ise: f64,
    /// `pm` or `ls`.
    pub method: String,
    /// The published value.
    #[serde(deserialize_with = "f64_or_nan")]
    pub paper: f64,
    /// Collocation nodes.
    pub q: usize,
    /// Root mean square error of `x1`.
    #[serde(deserialize_with = "f64_or_nan")]
    pub rmse: f64,
    /// Scenario (1 or 2).
    pub scenario: u8,
}

impl From<&Table1Row> for Table1Entry {
    fn from(r: &Table1Row) -> Self {
        Self {
            coupling: r.coupling.to_string(),
            d: r.d,
            ise: r.ise,
            method: r.method.to_string(),
            paper: r.paper,
            q: r.q,
            rmse: r.rmse,
            scenario: r.scenario,
        }
    }
}

/// `gpc propagate`: the gPC moments of every state over time (states in the model's order),
/// and Monte Carlo's when `--mc` was given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PropagateDoc {
    /// Basis size `p`.
    pub basis_size: usize,
    /// Decoupled or coupled propagation.
    pub coupling: Coupling,
    /// The constant input, one value per input.
    pub input: Vec<f64>,
    /// The model's input names.
    pub inputs: Vec<String>,
    /// Monte Carlo mean, `[state][step]` (with `--mc` only).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "some_series_or_nan"
    )]
    pub mc_mean: Option<Vec<Vec<f64>>>,
    /// Monte Carlo standard deviation, `[state][step]` (with `--mc` only).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "some_series_or_nan"
    )]
    pub mc_std: Option<Vec<Vec<f64>>>,
    /// gPC mean, `[state][step]`.
    #[serde(deserialize_with = "series_or_nan")]
    pub mean: Vec<Vec<f64>>,
    /// The model's name.
    pub model: String,
    /// Collocation nodes `q`.
    pub nodes: usize,
    /// The model's state names.
    pub states: Vec<String>,
    /// gPC standard deviation, `[state][step]`.
    #[serde(deserialize_with = "series_or_nan")]
    pub std: Vec<Vec<f64>>,
    /// The time grid.
    pub t: Vec<f64>,
    /// The model's unit of time.
    pub time_unit: String,
    /// The states' units.
    pub units: Vec<String>,
}

/// A policy's Monte Carlo check in an OCP document: eq. (3)'s cost estimate and the fraction
/// of samples that rotate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyMcDoc {
    /// The sampled stochastic cost.
    #[serde(rename = "K", deserialize_with = "f64_or_nan")]
    pub k: f64,
    /// Fraction of samples that rotate.
    #[serde(deserialize_with = "f64_or_nan")]
    pub rotating: f64,
}

impl From<&crate::ocp::PolicyMonteCarlo> for PolicyMcDoc {
    fn from(m: &crate::ocp::PolicyMonteCarlo) -> Self {
        Self {
            k: m.k,
            rotating: m.rotating,
        }
    }
}

/// Both policies' Monte Carlo checks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OcpMcDoc {
    /// The computed-torque start.
    pub computed_torque: PolicyMcDoc,
    /// The optimum.
    pub optimal: PolicyMcDoc,
    /// Monte Carlo samples.
    pub samples: usize,
}

/// `gpc ocp` on the section V.B problem (decoupled or coupled Gauss-Newton SQP, or the
/// end-constrained SQP of section IV.B): both policies and their Monte Carlo checks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OcpDoc {
    /// The optimum's cost.
    #[serde(rename = "K", deserialize_with = "f64_or_nan")]
    pub k: f64,
    /// The computed-torque start's cost.
    #[serde(rename = "K_computed_torque", deserialize_with = "f64_or_nan")]
    pub k_computed_torque: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// The Monte Carlo checks.
    pub mc: OcpMcDoc,
    /// The solve and both policies' knots (merged into the document's object).
    #[serde(flatten)]
    pub solve: OcpSolveDoc,
    /// The solver's own keys (merged into the document's object).
    #[serde(flatten)]
    pub solver: OcpSolverDoc,
}

/// The keys that [`OcpDoc`] and [`ConstrainedOcpDoc`] share: how the solve went and both
/// policies' knots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OcpSolveDoc {
    /// Wall time of the solve, s.
    #[serde(deserialize_with = "f64_or_nan")]
    pub solve_seconds: f64,
    /// Why the SQP stopped (`Debug` of [`crate::ocp::SqpStatus`]).
    pub status: String,
    /// The optimal knots.
    #[serde(deserialize_with = "vec_f64_or_nan")]
    pub u: Vec<f64>,
    /// The computed-torque knots.
    #[serde(deserialize_with = "vec_f64_or_nan")]
    pub u_computed_torque: Vec<f64>,
}

/// The keys of an [`OcpDoc`] that are its solver's own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum OcpSolverDoc {
    /// The end-constrained SQP of section IV.B (`[ocp] reference = "free"`).
    FreeReference {
        /// The expected end state `x_T`.
        end_state: [f64; 2],
        /// Infinity norm of the end-state residual.
        #[serde(deserialize_with = "f64_or_nan")]
        end_state_violation: f64,
        /// First-order optimality measure of the Lagrangian.
        #[serde(deserialize_with = "f64_or_nan")]
        kkt: f64,
        /// Multipliers of the end-state equality.
        #[serde(deserialize_with = "vec_f64_or_nan")]
        multipliers: Vec<f64>,
        /// Always `free`.
        reference: String,
    },
    /// The Gauss-Newton SQP of section V.B.
    GaussNewton {
        /// Infinity norm of the projected gradient at the end.
        #[serde(deserialize_with = "f64_or_nan")]
        projected_gradient: f64,
        /// QP solver iterations in total.
        qp_iterations: u32,
    },
}

/// `gpc ocp` with `[[constraint]]`: the chance-constrained SQP's optimum, every constraint's
/// check at its shooting nodes, and both policies' Monte Carlo checks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConstrainedOcpDoc {
    /// The optimum's cost.
    #[serde(rename = "K", deserialize_with = "f64_or_nan")]
    pub k: f64,
    /// The computed-torque start's cost.
    #[serde(rename = "K_computed_torque", deserialize_with = "f64_or_nan")]
    pub k_computed_torque: f64,
    /// One per `[[constraint]]`.
    pub constraints: Vec<ConstraintDoc>,
    /// SQP iterations.
    pub iterations: usize,
    /// The largest slack of the last QP.
    #[serde(deserialize_with = "f64_or_nan")]
    pub max_slack: f64,
    /// The largest constraint value at the end.
    #[serde(deserialize_with = "f64_or_nan")]
    pub max_violation: f64,
    /// The Monte Carlo checks.
    pub mc: OcpMcDoc,
    /// The merit function's predicted decrease by the last step.
    #[serde(deserialize_with = "f64_or_nan")]
    pub predicted_decrease: f64,
    /// The constrained QP's failure that ended the solve, if any (`null`: none).
    pub qp_error: Option<String>,
    /// QP solver iterations in total.
    pub qp_iterations: u32,
    /// The solve and both policies' knots (merged into the document's object).
    #[serde(flatten)]
    pub solve: OcpSolveDoc,
}

/// One chance constraint of a [`ConstrainedOcpDoc`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConstraintDoc {
    /// The largest constraint value over its nodes (`null`: no active node).
    #[serde(deserialize_with = "f64_or_nan")]
    pub largest_value: f64,
    /// The lowest Monte Carlo fraction satisfied at a node.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_lowest_fraction_satisfied: f64,
    /// `moment` or `quantile`.
    pub method: String,
    /// Its active bounds at the shooting nodes.
    pub nodes: Vec<ConstraintNodeDoc>,
    /// The required probability.
    #[serde(deserialize_with = "f64_or_nan")]
    pub probability: f64,
    /// The constrained quantity's name.
    pub state: String,
}

/// One active bound of a chance constraint at one shooting node.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConstraintNodeDoc {
    /// The bound (`null`: none on this side).
    #[serde(deserialize_with = "f64_or_nan")]
    pub bound: f64,
    /// The fraction of Monte Carlo samples that satisfy it.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_fraction_satisfied: f64,
    /// gPC mean of the quantity.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean: f64,
    /// `upper` or `lower`.
    pub side: String,
    /// The slack of the last QP.
    #[serde(deserialize_with = "f64_or_nan")]
    pub slack: f64,
    /// gPC standard deviation of the quantity.
    #[serde(deserialize_with = "f64_or_nan")]
    pub std: f64,
    /// The node's time.
    #[serde(deserialize_with = "f64_or_nan")]
    pub t: f64,
    /// The constraint value `g` (positive: violated).
    #[serde(deserialize_with = "f64_or_nan")]
    pub value: f64,
}

/// `gpc ocp` on a setpoint model: the robust and the nominal MPC's plans from `x0`, both
/// checked by Monte Carlo over the prior.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetpointOcpDoc {
    /// The horizon.
    #[serde(deserialize_with = "f64_or_nan")]
    pub horizon: f64,
    /// The model's input names.
    pub inputs: Vec<String>,
    /// Control intervals.
    pub intervals: usize,
    /// The Monte Carlo design.
    pub mc: SetpointMcDoc,
    /// The model's name.
    pub model: String,
    /// The nominal MPC's plan.
    pub nominal: PlanDoc,
    /// The setpoint weights `q`.
    #[serde(deserialize_with = "vec_f64_or_nan")]
    pub q_weights: Vec<f64>,
    /// The robust MPC's plan.
    pub robust: PlanDoc,
    /// The setpoint.
    #[serde(deserialize_with = "vec_f64_or_nan")]
    pub setpoint: Vec<f64>,
    /// Knot spacing.
    #[serde(deserialize_with = "f64_or_nan")]
    pub spacing: f64,
    /// The model's state names.
    pub states: Vec<String>,
    /// The model's unit of time.
    pub time_unit: String,
    /// The initial state.
    #[serde(deserialize_with = "vec_f64_or_nan")]
    pub x0: Vec<f64>,
}

/// The Monte Carlo design of a [`SetpointOcpDoc`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetpointMcDoc {
    /// Prior draws.
    pub samples: usize,
    /// Their seed.
    pub seed: u64,
    /// Integrator steps over the horizon.
    pub steps: usize,
}

/// One open-loop plan of a [`SetpointOcpDoc`] and its Monte Carlo check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanDoc {
    /// The first cycle whose next plan was extrapolated (Anderson acceleration) instead of
    /// the full step (`null`: every step full).
    pub accelerated_from: Option<usize>,
    /// Every bound's check.
    pub constraints: Vec<BoundDoc>,
    /// Whether the plan converged.
    pub converged: bool,
    /// The last cycle's cost.
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost: f64,
    /// Cycles run.
    pub cycles: usize,
    /// The last cycle's change relative to the inputs' ranges.
    #[serde(deserialize_with = "f64_or_nan")]
    pub last_change: f64,
    /// Mean Monte Carlo setpoint cost.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_cost_mean: f64,
    /// Standard deviation of the Monte Carlo setpoint cost.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_cost_std: f64,
    /// The setpoint cost at the nominal parameters.
    #[serde(deserialize_with = "f64_or_nan")]
    pub nominal_parameters_cost: f64,
    /// Whether the last cycle relaxed a soft constraint.
    pub softened: bool,
    /// Wall time of all cycles, s.
    #[serde(deserialize_with = "f64_or_nan")]
    pub solve_seconds: f64,
    /// Whether the last cycle solved.
    pub solved: bool,
    /// Whether the iteration ended in a two-cycle.
    pub two_cycle: bool,
    /// The knots, input by input.
    #[serde(deserialize_with = "vec_f64_or_nan")]
    pub u: Vec<f64>,
}

/// One constraint bound's Monte Carlo check in a [`PlanDoc`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundDoc {
    /// The bound.
    #[serde(deserialize_with = "f64_or_nan")]
    pub bound: f64,
    /// Fraction of samples that break it at some step of its window.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_sample_fraction_violated: f64,
    /// Fraction of (sample, step) pairs in its window that break it.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_step_fraction_violated: f64,
    /// The worst value over samples and steps.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mc_worst: f64,
    /// `upper` or `lower`.
    pub side: String,
    /// The constrained quantity's name.
    pub state: String,
}
