//! The Gauss-Newton QP with chance constraints: the box on the knots, the constraint rows of
//! [`ConstraintRows`] (linear rows and second-order cones) and one L1-penalised slack per soft
//! group,
//!
//! `min 1/2 d^T H d + g^T d + sum_g rho_g e_g`  s.t.  `lo <= d <= hi`, `e >= 0`,
//! `a_r^T d - e_g <= beta_r` (linear rows), `||zc + zs d|| <= beta - s^T d + e_g` (cones),
//!
//! solved by the dense interior-point method of [`super::cone_ipm`] when every group is soft
//! (the default: 5-10 times faster on the MPC's problem, README "Chance constraints"), and by
//! one Clarabel solver kept alive between solves when a group is hard (Clarabel certifies
//! infeasibility) or when the dense method fails. Clarabel's sparsity pattern is fixed at
//! construction: the full upper triangle of `H` (slack columns empty), and in `A` every entry a
//! row may ever use (a shooting node's state depends on the knots up to its own), whatever the
//! window; groups outside the window get trivially satisfied data instead of leaving the
//! problem. Presolve and zero-dropping are off (the data-updating API needs that), and so are
//! equilibration and iterative refinement (`cone_settings`).
//!
//! Each slack enters scaled, `e = e^ / max(rho, 1)`, so that its penalty in the QP is at most 1
//! (an equivalent problem): with the default weight the raw penalty (5000) is far from the
//! problem's other scales and costs the interior-point method about half as many iterations
//! again (measured: 15 against 10 per solve with one speed constraint on 20 nodes).

use super::cone_ipm::DenseConeIpm;
use super::constraint::{ConstraintRows, GroupKind};
use super::qp::{finite, pack_upper_triangle};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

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

/// Where the value of one entry of `A` comes from.
#[derive(Clone, Copy, Debug)]
enum Entry {
    Const(f64),
    /// `sign * a[row][col]` of a linear row.
    Linear {
        row: u32,
        col: u32,
    },
    /// `s[col]` of a cone's first row.
    ConeT {
        cone: u32,
        col: u32,
    },
    /// `-zs[i][col]` of a cone.
    ConeZ {
        cone: u32,
        i: u32,
        col: u32,
    },
}

/// The persistent Clarabel solver of the constrained QP.
pub struct ConeQp {
    n: usize,
    slacks: usize,
    /// Rows: box (2n), linear rows, slack rows, then the cones.
    lin_rows: usize,
    cones: usize,
    cone_dim: usize,
    /// The linear rows' groups' slack (for the pattern and the penalties), per linear row.
    solver: Option<DefaultSolver<f64>>,
    dense: Option<DenseConeIpm>,
    p_values: Vec<f64>,
    q_values: Vec<f64>,
    a_values: Vec<f64>,
    entries: Vec<Entry>,
    b: Vec<f64>,
    /// Slack index of each group, its penalty and its scale (`e = scale * e^`).
    group_slack: Vec<Option<usize>>,
    penalties: Vec<f64>,
    scales: Vec<f64>,
    slack_values: Vec<f64>,
    /// Duals of the last solve, per group (the cone's first component, or the sum over the
    /// group's linear rows).
    group_dual: Vec<f64>,
    /// The rows of each group (for the duals): linear `first..first + count` or a cone.
    group_kind: Vec<GroupKind>,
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
        let n = rows.knots();
        let groups = rows.groups();
        let slacks = rows.slacks();
        let (lin_rows, cones, cone_dim) = (rows.linear_rows(), rows.cones(), rows.cone_dim());
        // Each linear row's slack and the shooting node it depends up to.
        let mut lin_info: Vec<(Option<usize>, usize)> = vec![(None, 0); lin_rows];
        let mut cone_info: Vec<(Option<usize>, usize)> = vec![(None, 0); cones];
        for g in groups {
            match g.kind {
                GroupKind::Linear { first, count } => {
                    for r in first..first + count {
                        lin_info[r] = (g.slack, g.node);
                    }
                }
                GroupKind::Cone { index } => cone_info[index] = (g.slack, g.node),
            }
        }
        let slack_row0 = 2 * n + lin_rows;
        let cone_row0 = slack_row0 + slacks;
        let z = cone_dim.saturating_sub(1);
        // Column by column, rows ascending.
        let mut colptr = Vec::with_capacity(n + slacks + 1);
        let mut rowval = Vec::new();
        let mut entries = Vec::new();
        colptr.push(0);
        for col in 0..n {
            rowval.push(col);
            entries.push(Entry::Const(1.0));
            rowval.push(n + col);
            entries.push(Entry::Const(-1.0));
            for (r, &(_, node)) in lin_info.iter().enumerate() {
                if col <= node {
                    rowval.push(2 * n + r);
                    entries.push(Entry::Linear {
                        row: r as u32,
                        col: col as u32,
                    });
                }
            }
            for (k, &(_, node)) in cone_info.iter().enumerate() {
                if col <= node {
                    let first = cone_row0 + k * cone_dim;
                    rowval.push(first);
                    entries.push(Entry::ConeT {
                        cone: k as u32,
                        col: col as u32,
                    });
                    for i in 0..z {
                        rowval.push(first + 1 + i);
                        entries.push(Entry::ConeZ {
                            cone: k as u32,
                            i: i as u32,
                            col: col as u32,
                        });
                    }
                }
            }
            colptr.push(rowval.len());
        }
        for s in 0..slacks {
            for (r, &(slack, _)) in lin_info.iter().enumerate() {
                if slack == Some(s) {
                    rowval.push(2 * n + r);
                    entries.push(Entry::Const(-1.0));
                }
            }
            rowval.push(slack_row0 + s);
            entries.push(Entry::Const(-1.0));
            for (k, &(slack, _)) in cone_info.iter().enumerate() {
                if slack == Some(s) {
                    rowval.push(cone_row0 + k * cone_dim);
                    entries.push(Entry::Const(-1.0));
                }
            }
            colptr.push(rowval.len());
        }
        let m = cone_row0 + cones * cone_dim;
        let (mut penalties, mut scales) = (vec![0.0; slacks], vec![1.0; slacks]);
        let mut group_slack = Vec::with_capacity(groups.len());
        for g in groups {
            if let Some(s) = g.slack {
                scales[s] = 1.0 / g.penalty.max(1.0);
                penalties[s] = g.penalty * scales[s];
            }
            group_slack.push(g.slack);
        }
        // The slack columns' entries in the constraint rows carry the scale.
        for col in 0..slacks {
            for k in colptr[n + col]..colptr[n + col + 1] {
                if rowval[k] != slack_row0 + col {
                    entries[k] = Entry::Const(-scales[col]);
                }
            }
        }
        let vars = n + slacks;
        let mut qp = Self {
            n,
            slacks,
            lin_rows,
            cones,
            cone_dim,
            solver: None,
            dense: None,
            p_values: vec![0.0; n * (n + 1) / 2],
            q_values: vec![0.0; vars],
            a_values: vec![0.0; entries.len()],
            entries,
            b: vec![0.0; m],
            group_slack,
            penalties,
            scales,
            slack_values: vec![0.0; slacks],
            group_dual: vec![0.0; groups.len()],
            group_kind: groups.iter().map(|g| g.kind).collect(),
        };
        // Trivial data: H = I, g = 0, the box [-1, 1], every row `0 <= 1`.
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            h[i * n + i] = 1.0;
        }
        qp.pack_upper(&h);
        qp.q_values[..n].fill(0.0);
        qp.q_values[n..].copy_from_slice(&qp.penalties);
        qp.b[..2 * n].fill(1.0);
        for r in 0..lin_rows {
            qp.b[2 * n + r] = 1.0;
        }
        qp.b[slack_row0..cone_row0].fill(0.0);
        for k in 0..cones {
            qp.b[cone_row0 + k * cone_dim] = 1.0;
        }
        for (v, e) in qp.a_values.iter_mut().zip(&qp.entries) {
            *v = match e {
                Entry::Const(c) => *c,
                _ => 0.0,
            };
        }
        let p_pattern = CscMatrix::new(
            vars,
            vars,
            (0..=vars).map(|c| c.min(n) * (c.min(n) + 1) / 2).collect(),
            (0..n).flat_map(|c| 0..=c).collect(),
            qp.p_values.clone(),
        );
        let a = CscMatrix::new(m, vars, colptr, rowval, qp.a_values.clone());
        let mut cone_list = vec![SupportedConeT::NonnegativeConeT(cone_row0)];
        cone_list.extend((0..cones).map(|_| SupportedConeT::SecondOrderConeT(cone_dim)));
        let mut solver = DefaultSolver::new(
            &p_pattern,
            &qp.q_values,
            &a,
            &qp.b,
            &cone_list,
            cone_settings(),
        )
        .map_err(|_| ConeQpError::Setup)?;
        solver.solve();
        qp.solver = Some(solver);
        if choice == ConeSolver::Dense {
            qp.dense = Some(DenseConeIpm::new(rows, &qp.scales, &qp.penalties));
        }
        Ok(qp)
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

    /// The full upper triangle of the knots' block of `h` in CSC order.
    fn pack_upper(&mut self, h: &[f64]) {
        pack_upper_triangle(h, self.n, &mut self.p_values);
    }

    /// Solves for the step `d` (length `knots`) with the Hessian `h` (row-major), gradient `g`,
    /// box `lo <= d <= hi` and the rows of `rows`. Allocates nothing of its own (Clarabel's one
    /// timer map per solve aside).
    pub fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        rows: &ConstraintRows,
        d: &mut [f64],
    ) -> Result<ConeQpInfo, ConeQpError> {
        if !(finite(h) && finite(g) && finite(lo) && finite(hi)) {
            return Err(ConeQpError::NonFinite);
        }
        if let Some(info) = self.solve_dense(h, g, lo, hi, rows, d) {
            return Ok(info);
        }
        self.solve_clarabel(h, g, lo, hi, rows, d)
    }

    /// The next solve of the dense method starts cold instead of from the last solution's
    /// duals (after a plant restart). Allocates nothing.
    pub fn forget_warm_start(&mut self) {
        if let Some(ipm) = self.dense.as_mut() {
            ipm.forget();
        }
    }

    /// Warm starts of the dense method that failed and were repeated from its cold start.
    pub fn warm_failures(&self) -> u64 {
        self.dense.as_ref().map_or(0, DenseConeIpm::warm_failures)
    }

    /// The dense method's solution, if it has one (`None`: not chosen, or it failed).
    fn solve_dense(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        rows: &ConstraintRows,
        d: &mut [f64],
    ) -> Option<ConeQpInfo> {
        let ipm = self.dense.as_mut()?;
        let info = ipm.solve(h, g, lo, hi, rows).ok()?;
        for (((x, v), l), u) in d.iter_mut().zip(ipm.step()).zip(lo).zip(hi) {
            *x = v.clamp(*l, *u);
        }
        let (max_slack, softened) =
            unscale_slacks(ipm.scaled_slacks(), &self.scales, &mut self.slack_values);
        for (g, dual) in self.group_dual.iter_mut().enumerate() {
            *dual = ipm.dual_of(g);
        }
        Some(ConeQpInfo {
            solver: ConeSolver::Dense,
            iterations: info.iterations,
            max_slack,
            softened,
            objective: info.objective,
        })
    }

    /// Clarabel's solution.
    fn solve_clarabel(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        rows: &ConstraintRows,
        d: &mut [f64],
    ) -> Result<ConeQpInfo, ConeQpError> {
        let n = self.n;
        self.pack_upper(h);
        self.q_values[..n].copy_from_slice(g);
        for (q, p) in self.q_values[n..].iter_mut().zip(&self.penalties) {
            *q = *p;
        }
        for (v, e) in self.a_values.iter_mut().zip(&self.entries) {
            *v = match *e {
                Entry::Const(c) => c,
                Entry::Linear { row, col } => rows.linear(row as usize).0[col as usize],
                Entry::ConeT { cone, col } => rows.cone(cone as usize).0[col as usize],
                Entry::ConeZ { cone, i, col } => {
                    -rows.cone(cone as usize).3[i as usize * n + col as usize]
                }
            };
        }
        self.b[..n].copy_from_slice(hi);
        for (b, l) in self.b[n..2 * n].iter_mut().zip(lo) {
            *b = -l;
        }
        for r in 0..self.lin_rows {
            self.b[2 * n + r] = rows.linear(r).1;
        }
        let cone_row0 = 2 * n + self.lin_rows + self.slacks;
        self.b[2 * n + self.lin_rows..cone_row0].fill(0.0);
        let z = self.cone_dim.saturating_sub(1);
        for k in 0..self.cones {
            let (_, beta, zc, _) = rows.cone(k);
            let at = cone_row0 + k * self.cone_dim;
            self.b[at] = beta;
            self.b[at + 1..at + 1 + z].copy_from_slice(zc);
        }
        if !(finite(&self.a_values) && finite(&self.b)) {
            return Err(ConeQpError::NonFinite);
        }
        let Some(s) = self.solver.as_mut() else {
            return Err(ConeQpError::Setup);
        };
        let updated = s.update_P(&self.p_values).is_ok()
            && s.update_q(&self.q_values).is_ok()
            && s.update_A(&self.a_values).is_ok()
            && s.update_b(&self.b).is_ok();
        if !updated {
            return Err(ConeQpError::Setup);
        }
        s.solve();
        let status = s.solution.status;
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(ConeQpError::Infeasible)
            }
            other => {
                return Err(ConeQpError::Failed(match other {
                    SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                        ClarabelStatus::DualInfeasible
                    }
                    SolverStatus::MaxIterations => ClarabelStatus::MaxIterations,
                    SolverStatus::MaxTime => ClarabelStatus::MaxTime,
                    SolverStatus::NumericalError => ClarabelStatus::NumericalError,
                    SolverStatus::InsufficientProgress => ClarabelStatus::InsufficientProgress,
                    _ => ClarabelStatus::Other,
                }))
            }
        }
        let x = &s.solution.x;
        d.copy_from_slice(&x[..n]);
        // Interior-point iterates sit strictly inside; clip onto the box.
        for ((x, l), u) in d.iter_mut().zip(lo).zip(hi) {
            *x = x.clamp(*l, *u);
        }
        let (max_slack, softened) = unscale_slacks(&x[n..], &self.scales, &mut self.slack_values);
        let zd = &s.solution.z;
        for (dual, kind) in self.group_dual.iter_mut().zip(&self.group_kind) {
            *dual = match *kind {
                GroupKind::Linear { first, count } => {
                    zd[2 * n + first..2 * n + first + count].iter().sum()
                }
                GroupKind::Cone { index } => zd[cone_row0 + index * self.cone_dim],
            };
        }
        Ok(ConeQpInfo {
            solver: ConeSolver::Clarabel,
            iterations: s.solution.iterations,
            max_slack,
            softened,
            objective: s.solution.obj_val,
        })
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

/// Clarabel's settings for the persistent cone QP: presolve and zero-dropping off (the data-
/// updating API keeps the sparsity pattern), no equilibration (the solver is set up on zero
/// data, whose scaling would be none) and no iterative refinement.
fn cone_settings() -> DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .equilibrate_enable(false)
        .iterative_refinement_enable(false)
        .max_iter(100)
        .build()
        .expect("valid Clarabel settings")
}
