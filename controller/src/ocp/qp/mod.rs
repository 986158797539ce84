//! The Gauss-Newton method's QP subproblems and their solvers.
//!
//! Two problems, one trait each:
//!
//! - the **box QP** `min 1/2 d^T H d + g^T d  s.t.  lo <= d <= hi` ([`QpSolver`]): the
//!   warm-started primal active set [`BoxQp`] (the real-time default: exact for this problem,
//!   the fastest) and [`ClarabelQp`] (one Clarabel solver kept alive, its data updated in
//!   place);
//! - the **constrained QP** of the chance constraints, the box plus the rows of a
//!   [`ConstraintRows`](super::ConstraintRows) and one L1-penalised slack per soft group
//!   ([`ConeMethod`]): the dense interior point [`DenseConeIpm`] and [`ClarabelCone`].
//!   [`ConeQp`] chooses its method once, at construction ([`ConeSolver`], as Clarabel chooses
//!   its linear solver from its settings), and keeps Clarabel as the fallback.
//!
//! `dense` (crate-internal) holds the small dense linear algebra both families use (Cholesky
//! factorisations, dot products). The tests of the constrained QP's two methods against each
//! other and against closed forms are in `tests.rs`.

mod active_set;
mod clarabel_box;
mod clarabel_cone;
mod cone_ipm;
mod constrained;
pub(crate) mod dense;
#[cfg(test)]
mod tests;

pub use active_set::BoxQp;
pub use clarabel_box::ClarabelQp;
pub(super) use clarabel_box::{pack_upper_triangle, upper_triangle_csc};
pub use clarabel_cone::ClarabelCone;
pub use cone_ipm::{DenseConeIpm, IpmError, IpmInfo};
pub use constrained::{
    ClarabelStatus, ConeMethod, ConeProblem, ConeQp, ConeQpError, ConeQpInfo, ConeSolution,
    ConeSolver, MethodInfo, SOFTENED,
};

use clarabel::solver::SolverStatus;

/// Why a QP failed. `Copy` and without text: it is made on the real-time path, where nothing
/// may allocate; [`std::fmt::Display`] words it when it is reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum QpError {
    /// Clarabel stopped without a solution; its status says why.
    #[error("QP solver stopped with status {0:?}")]
    Status(SolverStatus),
    /// Clarabel refused the problem or the settings at set-up.
    #[error("QP solver set-up failed")]
    Setup,
    /// Clarabel refused a data update (the sparsity pattern or a dimension changed).
    #[error("QP data update refused")]
    Update,
    /// The Hessian on the free variables is not positive definite (box active set).
    #[error("QP Hessian not positive definite")]
    NotPositiveDefinite,
    /// The active-set iteration limit was reached.
    #[error("QP active-set iteration limit reached")]
    IterationLimit,
    /// Non-finite data.
    #[error("QP data is not finite")]
    NonFinite,
}

/// What a QP solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpInfo {
    /// Solver iterations.
    pub iterations: u32,
}

/// A box-constrained QP solver with buffers sized at construction.
pub trait QpSolver {
    /// Solves for `d` given the row-major symmetric `h` (n x n), `g`, and the bounds; `d` holds
    /// the result (and, for warm-started solvers, may hold a guess on entry).
    fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        d: &mut [f64],
    ) -> Result<QpInfo, QpError>;

    /// Prepares the solver for QPs like this one (at start-up, outside the real-time path; may
    /// allocate). The default does nothing.
    fn prime(&mut self, _h: &[f64], _g: &[f64], _lo: &[f64], _hi: &[f64]) {}
}

/// A boxed solver is a solver: the solver can be chosen at run time (`Box<dyn QpSolver>`), one
/// virtual call per QP.
impl<Q: QpSolver + ?Sized> QpSolver for Box<Q> {
    fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        d: &mut [f64],
    ) -> Result<QpInfo, QpError> {
        (**self).solve(h, g, lo, hi, d)
    }

    fn prime(&mut self, h: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) {
        (**self).prime(h, g, lo, hi)
    }
}

/// Whether every value is finite (the solvers refuse other data).
pub(super) fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Whether a QP's data is finite: every solver refuses it otherwise.
pub(super) fn finite_data(h: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> bool {
    [h, g, lo, hi].iter().all(|v| finite(v))
}
