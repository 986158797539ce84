//! The Gauss-Newton QP with chance constraints: the box on the knots, the constraint rows of
//! [`ConstraintRows`] (linear rows and second-order cones) and one L1-penalised slack per soft
//! group,
//!
//! `min 1/2 d^T H d + g^T d + sum_g rho_g e_g`  s.t.  `lo <= d <= hi`, `e >= 0`,
//! `a_r^T d - e_g <= beta_r` (linear rows), `||zc + zs d|| <= beta - s^T d + e_g` (cones),
//!
//! solved by one [`ConeMethod`] chosen at construction ([`ConeSolver`]): the dense
//! interior-point method ([`DenseConeIpm`]) when every group is soft (the default: 5-10 times
//! faster on the MPC's problem), else Clarabel ([`ClarabelCone`]: it certifies infeasibility).
//! Clarabel is set up in either case: it also solves what the dense method fails on.
//!
//! Each slack enters scaled, `e = e^ / max(rho, 1)`, so that its penalty in the QP is at most 1
//! (an equivalent problem): with the default weight the raw penalty (5000) is far from the
//! problem's other scales and costs the interior-point method about half as many iterations
//! again (measured: 15 against 10 per solve with one speed constraint on 20 nodes).

use super::{finite_data, ClarabelCone, DenseConeIpm, IpmError};
use crate::ocp::constraint::{ConstraintRows, Group};

/// Why a cone QP failed. `Copy` and without text, so that the real-time path reports it
/// without allocating.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ConeQpError {
    /// Non-finite data.
    #[error("constrained QP data is not finite")]
    NonFinite,
    /// The constraints cannot hold together within the box (hard constraints): Clarabel found
    /// the QP primal infeasible.
    #[error("the hard constraints are infeasible within the torque bounds")]
    Infeasible,
    /// The solver stopped without a solution (`SolverStatus` as Clarabel names it).
    #[error("constrained QP failed: {0:?}")]
    Failed(ClarabelStatus),
    /// The solver could not be set up.
    #[error("constrained QP could not be set up")]
    Setup,
    /// The dense method stopped without a solution (then [`ConeQp`] asks Clarabel).
    #[error("the dense interior point failed: {0:?}")]
    Dense(IpmError),
}

/// Clarabel's solver statuses other than a solution, without data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClarabelStatus {
    /// Dual infeasible.
    DualInfeasible,
    /// Iteration limit.
    MaxIterations,
    /// Time limit.
    MaxTime,
    /// Numerical error.
    NumericalError,
    /// Insufficient progress.
    InsufficientProgress,
    /// Anything else.
    Other,
}

/// Which method solves the constrained QP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConeSolver {
    /// The dense interior-point method of the soft-constrained QP, with Clarabel as its
    /// fallback.
    Dense,
    /// Clarabel only.
    Clarabel,
}

/// What a cone QP solve gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeQpInfo {
    /// The method that gave the solution.
    pub solver: ConeSolver,
    /// Interior-point iterations.
    pub iterations: u32,
    /// The largest slack (0 for hard constraints): a soft constraint was relaxed by this much.
    pub max_slack: f64,
    /// Groups whose slack exceeded [`SOFTENED`].
    pub softened: u32,
    /// The QP objective at the solution (slack penalty included).
    pub objective: f64,
}

/// A slack above this (in the constrained state's units) counts as a softened constraint.
pub const SOFTENED: f64 = 1e-6;

/// One constrained QP: the Hessian `h` (row-major `n x n`), the gradient `g`, the box
/// `lo <= d <= hi` and the rows of `rows`.
#[derive(Clone, Copy)]
pub struct ConeProblem<'a> {
    /// Hessian, row-major.
    pub h: &'a [f64],
    /// Gradient.
    pub g: &'a [f64],
    /// Lower bounds of the step.
    pub lo: &'a [f64],
    /// Upper bounds of the step.
    pub hi: &'a [f64],
    /// The constraint rows and their groups.
    pub rows: &'a ConstraintRows,
}

/// Where a method writes its solution: the step (clipped onto the box), the scaled slacks
/// `e^` (one per soft group) and each group's dual.
pub struct ConeSolution<'a> {
    /// The step, length `n`.
    pub d: &'a mut [f64],
    /// The scaled slacks, one per soft group.
    pub scaled_slacks: &'a mut [f64],
    /// Per group: its cone's first dual component, or the sum over its linear rows.
    pub group_dual: &'a mut [f64],
}

/// What a method's solve gave besides the solution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MethodInfo {
    /// Interior-point iterations.
    pub iterations: u32,
    /// The QP objective at the solution (slack penalty included).
    pub objective: f64,
}

/// A method for the constrained QP, its buffers sized at construction: a solve allocates
/// nothing of its own.
pub trait ConeMethod {
    /// Which method this is.
    fn method(&self) -> ConeSolver;

    /// Solves `qp` into `out`; after an error, `out` holds nothing of it.
    fn solve(
        &mut self,
        qp: &ConeProblem<'_>,
        out: &mut ConeSolution<'_>,
    ) -> Result<MethodInfo, ConeQpError>;

    /// The next solve starts cold instead of from the last solution.
    /// Solves `qp` after the last solve's problem moved only in its gradient and its rows'
    /// constants (the same Hessian, box and rows' coefficients), from the last solution
    /// where the method can (a split iteration's feedback); by default a [`ConeMethod::solve`].
    fn resolve(
        &mut self,
        qp: &ConeProblem<'_>,
        out: &mut ConeSolution<'_>,
    ) -> Result<MethodInfo, ConeQpError> {
        self.solve(qp, out)
    }

    fn forget_warm_start(&mut self) {}

    /// Warm starts that failed and were repeated from the cold start.
    fn warm_failures(&self) -> u64 {
        0
    }
}

/// The constrained QP: its method, chosen once, and Clarabel as the fallback.
pub struct ConeQp {
    n: usize,
    /// The method chosen at construction, unless that is Clarabel.
    primary: Option<Box<dyn ConeMethod + Send>>,
    clarabel: ClarabelCone,
    /// Slack index of each group, and the slacks' scales (`e = scale * e^`).
    group_slack: Vec<Option<usize>>,
    scales: Vec<f64>,
    /// The last solve's scaled and unscaled slacks.
    scaled_slacks: Vec<f64>,
    slack_values: Vec<f64>,
    /// Duals of the last solve, per group (the cone's first component, or the sum over the
    /// group's linear rows).
    group_dual: Vec<f64>,
}

/// Each slack's scale `1 / max(rho, 1)` and scaled penalty `rho * scale`.
fn slack_scaling(groups: &[Group], slacks: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut scales, mut penalties) = (vec![1.0; slacks], vec![0.0; slacks]);
    for g in groups {
        if let Some(s) = g.slack {
            scales[s] = 1.0 / g.penalty.max(1.0);
            penalties[s] = g.penalty * scales[s];
        }
    }
    (scales, penalties)
}

impl ConeQp {
    /// The QP for the groups of `rows` on `rows.knots()` step variables: the dense method when
    /// every group is soft, else Clarabel (see [`ConeQp::with_solver`]).
    pub fn new(rows: &ConstraintRows) -> Result<Self, ConeQpError> {
        let soft = rows.groups().iter().all(|g| g.slack.is_some());
        Self::with_solver(
            rows,
            if soft {
                ConeSolver::Dense
            } else {
                ConeSolver::Clarabel
            },
        )
    }

    /// The QP for the groups of `rows` with the method `choice`. Clarabel is set up here in
    /// either case (as the dense method's fallback) and solved once on trivial data, so that
    /// later solves only update it (set-up and the first solve allocate).
    pub fn with_solver(rows: &ConstraintRows, choice: ConeSolver) -> Result<Self, ConeQpError> {
        let (groups, slacks) = (rows.groups(), rows.slacks());
        let (scales, penalties) = slack_scaling(groups, slacks);
        let clarabel = ClarabelCone::new(rows, &scales, &penalties)?;
        let primary: Option<Box<dyn ConeMethod + Send>> = match choice {
            ConeSolver::Dense => Some(Box::new(DenseConeIpm::new(rows, &scales, &penalties))),
            ConeSolver::Clarabel => None,
        };
        Ok(Self {
            n: rows.knots(),
            primary,
            clarabel,
            group_slack: groups.iter().map(|g| g.slack).collect(),
            scales,
            scaled_slacks: vec![0.0; slacks],
            slack_values: vec![0.0; slacks],
            group_dual: vec![0.0; groups.len()],
        })
    }

    /// Step variables.
    pub fn knots(&self) -> usize {
        self.n
    }

    /// The slacks of the last solve, one per soft group in order.
    pub fn slacks(&self) -> &[f64] {
        &self.slack_values
    }

    /// The slack of group `g` in the last solve (0 for a hard group).
    pub fn slack_of(&self, g: usize) -> f64 {
        self.group_slack[g].map_or(0.0, |s| self.slack_values[s])
    }

    /// The dual of group `g` in the last solve: the multiplier of its cone's first component, or
    /// the sum over its linear rows (for an L1 merit function's penalty).
    pub fn dual_of(&self, g: usize) -> f64 {
        self.group_dual[g]
    }

    /// Solves for the step `d` (length `knots`) with the Hessian `h` (row-major), gradient `g`,
    /// box `lo <= d <= hi` and the rows of `rows`: by the chosen method, and by Clarabel if that
    /// fails. Allocates nothing of its own (Clarabel's one timer map per solve aside).
    pub fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        rows: &ConstraintRows,
        d: &mut [f64],
    ) -> Result<ConeQpInfo, ConeQpError> {
        self.solve_with(ConeProblem { h, g, lo, hi, rows }, d, false)
    }

    /// [`ConeQp::solve`] after the last solve's problem moved only in its gradient and its
    /// rows' constants (the same Hessian, box and rows' coefficients: a split iteration's
    /// feedback after the preparation's solve, [`ConstraintRows::embed`]): the dense method
    /// may start from the last solution ([`DenseConeIpm::resolve`]), Clarabel solves afresh.
    pub fn resolve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        rows: &ConstraintRows,
        d: &mut [f64],
    ) -> Result<ConeQpInfo, ConeQpError> {
        self.solve_with(ConeProblem { h, g, lo, hi, rows }, d, true)
    }

    /// The primary method's solve (or, with `resolve`, its re-solve), Clarabel if it fails.
    fn solve_with(
        &mut self,
        qp: ConeProblem<'_>,
        d: &mut [f64],
        resolve: bool,
    ) -> Result<ConeQpInfo, ConeQpError> {
        if !finite_data(qp.h, qp.g, qp.lo, qp.hi) {
            return Err(ConeQpError::NonFinite);
        }
        let mut out = ConeSolution {
            d,
            scaled_slacks: &mut self.scaled_slacks,
            group_dual: &mut self.group_dual,
        };
        if let Some(primary) = self.primary.as_mut() {
            let result = if resolve {
                primary.resolve(&qp, &mut out)
            } else {
                primary.solve(&qp, &mut out)
            };
            if let Ok(info) = result {
                let method = primary.method();
                return Ok(self.finish(method, info));
            }
        }
        let info = self.clarabel.solve(&qp, &mut out)?;
        Ok(self.finish(ConeSolver::Clarabel, info))
    }

    /// The slacks unscaled, and the solve's summary.
    fn finish(&mut self, solver: ConeSolver, info: MethodInfo) -> ConeQpInfo {
        let (max_slack, softened) =
            unscale_slacks(&self.scaled_slacks, &self.scales, &mut self.slack_values);
        ConeQpInfo {
            solver,
            iterations: info.iterations,
            max_slack,
            softened,
            objective: info.objective,
        }
    }

    /// The next solve of the dense method starts cold instead of from the last solution's
    /// duals (after a plant restart). Allocates nothing.
    pub fn forget_warm_start(&mut self) {
        if let Some(m) = self.primary.as_mut() {
            m.forget_warm_start();
        }
    }

    /// Warm starts of the dense method that failed and were repeated from its cold start.
    pub fn warm_failures(&self) -> u64 {
        self.primary.as_ref().map_or(0, |m| m.warm_failures())
    }
}

impl ConeMethod for DenseConeIpm {
    fn method(&self) -> ConeSolver {
        ConeSolver::Dense
    }

    fn solve(
        &mut self,
        qp: &ConeProblem<'_>,
        out: &mut ConeSolution<'_>,
    ) -> Result<MethodInfo, ConeQpError> {
        let info = DenseConeIpm::solve(self, qp.h, qp.g, qp.lo, qp.hi, qp.rows)
            .map_err(ConeQpError::Dense)?;
        Ok(self.write_solution(qp, out, info))
    }

    fn resolve(
        &mut self,
        qp: &ConeProblem<'_>,
        out: &mut ConeSolution<'_>,
    ) -> Result<MethodInfo, ConeQpError> {
        let info = DenseConeIpm::resolve(self, qp.h, qp.g, qp.lo, qp.hi, qp.rows)
            .map_err(ConeQpError::Dense)?;
        Ok(self.write_solution(qp, out, info))
    }

    fn forget_warm_start(&mut self) {
        self.forget();
    }

    fn warm_failures(&self) -> u64 {
        DenseConeIpm::warm_failures(self)
    }
}

impl DenseConeIpm {
    /// The solution (the step clipped to the box, the scaled slacks, the groups' duals)
    /// into `out`.
    fn write_solution(
        &self,
        qp: &ConeProblem<'_>,
        out: &mut ConeSolution<'_>,
        info: super::cone_ipm::IpmInfo,
    ) -> MethodInfo {
        for (((x, v), l), u) in out.d.iter_mut().zip(self.step()).zip(qp.lo).zip(qp.hi) {
            *x = v.clamp(*l, *u);
        }
        out.scaled_slacks.copy_from_slice(self.scaled_slacks());
        for (g, dual) in out.group_dual.iter_mut().enumerate() {
            *dual = self.dual_of(g);
        }
        MethodInfo {
            iterations: info.iterations,
            objective: info.objective,
        }
    }
}

/// The slacks `e = scale * e^` (clipped at 0) into `values`; returns the largest and how many
/// exceed [`SOFTENED`].
fn unscale_slacks(scaled: &[f64], scales: &[f64], values: &mut [f64]) -> (f64, u32) {
    let (mut max_slack, mut softened) = (0.0f64, 0u32);
    for ((v, x), scale) in values.iter_mut().zip(scaled).zip(scales) {
        *v = (scale * x).max(0.0);
        max_slack = max_slack.max(*v);
        softened += u32::from(*v > SOFTENED);
    }
    (max_slack, softened)
}
