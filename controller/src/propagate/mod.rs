//! Uncertainty propagation through ODEs (section III.C): the decoupled method (eq 17), the
//! coupled method (eqs 18-19), and a Monte Carlo reference. Fixed-step RK4 throughout, with the
//! exact sensitivities of its steps for the optimal control problem.

mod collocation;
mod coupled;
mod decoupled;
mod input;
mod montecarlo;
mod rk4;
mod sensitivity;
mod trajectory;

pub use collocation::{Collocation, Initial};
pub use coupled::propagate_coupled;
pub use decoupled::propagate_decoupled;
pub use input::{Constant, Input, PiecewiseLinear};
pub use montecarlo::{monte_carlo, simulate, McDesign, McError, McSamples};
pub use rk4::{rk4_step, rk4_step_with, TimeGrid};
pub use sensitivity::{
    rk4_lane_tangent_step, rk4_tangent_step, rk4_tangent_step_of_pack, rk4_with_sensitivities,
    LaneTangent, StepSensitivity, Tangent,
};
pub use trajectory::CoeffTrajectory;

/// Decoupled (eq 17) or coupled (eqs 18-19) propagation (`[gpc] coupling`: `decoupled` |
/// `coupled`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Coupling {
    /// eq. (17)
    Decoupled,
    /// eqs. (18)-(19)
    Coupled,
}

/// Propagates with the chosen coupling.
pub fn propagate<M: crate::model::Model<NX, NU>, I: Input<NU>, const NX: usize, const NU: usize>(
    coupling: Coupling,
    model: &M,
    colloc: &Collocation<NX>,
    input: &I,
    grid: TimeGrid,
) -> CoeffTrajectory {
    match coupling {
        Coupling::Decoupled => propagate_decoupled(model, colloc, input, grid),
        Coupling::Coupled => propagate_coupled(model, colloc, input, grid),
    }
}
#[cfg(test)]
mod tests;
