//! The stochastic optimal control problem on the gPC coefficients (section IV): hat-function
//! controls (eq 20), the stochastic cost (eq 25), shooting with exact sensitivities and
//! condensing, and a Gauss-Newton SQP (eq 26) whose QPs the solvers of [`qp`] solve (the box QP
//! by a warm-started active set or Clarabel; with chance constraints, the constrained QP by a
//! dense interior point or Clarabel); and section IV.B's variant with the reference as a
//! decision variable and an equality on the expected end state.

mod chance_sqp;
mod computed_torque;
mod condense;
mod constraint;
mod control;
mod cost;
mod coupled;
mod end_constrained;
mod local;
mod montecarlo;
mod normal_equations;
pub mod qp;
mod reference;
mod secant;
mod shooting;
mod sqp;

pub use chance_sqp::{ChanceConstrained, ChanceFailure, ChanceReport, ChanceStep, ChanceTimes};
pub use computed_torque::computed_torque;
pub use condense::{Condenser, LocalBlocks};
pub use constraint::{
    cantelli_kappa, default_quantile_samples, moments, normal_cdf, normal_quantile,
    ChanceConstraint, ConstrainedState, ConstraintMethod, ConstraintRows, Group, GroupKind,
    Tightening, DEFAULT_QUANTILE_SAMPLES, MAX_QUANTILE_SAMPLES,
};
pub use control::{mass_matrix, ControlCost, ControlGrid};
pub use cost::{CostWeights, GramForm, NodeCost};
pub use coupled::CoupledShooting;
pub use end_constrained::{EndConstrainedReport, EndConstrainedSqp};
pub use montecarlo::{PolicyCheck, PolicyMonteCarlo};
pub use qp::{
    BoxQp, ClarabelCone, ClarabelQp, ClarabelStatus, ConeMethod, ConeProblem, ConeQp, ConeQpError,
    ConeQpInfo, ConeSolution, ConeSolver, DenseConeIpm, IpmError, IpmInfo, MethodInfo, QpError,
    QpInfo, QpSolver, SOFTENED,
};
pub use reference::{Ramp, Reference, Setpoint};
pub use shooting::{DecoupledShooting, EndMean, Shooting, Trajectory};
pub use sqp::{GaussNewton, IterationTimes, SqpOptions, SqpReport, SqpStatus};

#[cfg(test)]
mod tests;
