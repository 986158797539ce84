//! The constrained QP by Clarabel: one solver kept alive between solves. Its sparsity pattern
//! is fixed at construction: the full upper triangle of `H` (slack columns empty), and in `A`
//! every entry a row may ever use (a shooting node's state depends on the knots up to its own),
//! whatever the window; groups outside the window get trivially satisfied data instead of
//! leaving the problem. Presolve and zero-dropping are off (the data-updating API needs that),
//! and so are equilibration and iterative refinement ([`cone_settings`]). The method of hard
//! constraints (Clarabel certifies infeasibility) and the dense method's fallback.

use super::constrained::{ConeProblem, ConeSolution, MethodInfo};
use super::{finite, pack_upper_triangle, ClarabelStatus, ConeMethod, ConeQpError, ConeSolver};
use crate::ocp::constraint::{ConstraintRows, GroupKind};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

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

/// Clarabel's solver of the constrained QP and its data in Clarabel's layout.
pub struct ClarabelCone {
    n: usize,
    slacks: usize,
    /// Rows: box (2n), linear rows, slack rows, then the cones.
    lin_rows: usize,
    cones: usize,
    cone_dim: usize,
    solver: Option<DefaultSolver<f64>>,
    p_values: Vec<f64>,
    q_values: Vec<f64>,
    a_values: Vec<f64>,
    entries: Vec<Entry>,
    b: Vec<f64>,
    /// The slacks' scaled penalties.
    penalties: Vec<f64>,
    /// The rows of each group (for the duals): linear `first..first + count` or a cone.
    group_kind: Vec<GroupKind>,
}

impl ClarabelCone {
    /// The solver for the groups of `rows`, each slack entering as `e = scale * e^` with its
    /// scaled penalty. Set up here and solved once on trivial data, so that later solves only
    /// update it (set-up and the first solve allocate).
    pub fn new(
        rows: &ConstraintRows,
        scales: &[f64],
        penalties: &[f64],
    ) -> Result<Self, ConeQpError> {
        let n = rows.knots();
        let groups = rows.groups();
        debug_assert_eq!(scales.len(), rows.slacks());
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
        // The slack columns' entries in the constraint rows carry the scale.
        for col in 0..slacks {
            for k in colptr[n + col]..colptr[n + col + 1] {
                if rowval[k] != slack_row0 + col {
                    entries[k] = Entry::Const(-scales[col]);
                }
            }
        }
        let vars = n + slacks;
        let mut cl = Self {
            n,
            slacks,
            lin_rows,
            cones,
            cone_dim,
            solver: None,
            p_values: vec![0.0; n * (n + 1) / 2],
            q_values: vec![0.0; vars],
            a_values: vec![0.0; entries.len()],
            entries,
            b: vec![0.0; m],
            penalties: penalties.to_vec(),
            group_kind: groups.iter().map(|g| g.kind).collect(),
        };
        // Trivial data: H = I, g = 0, the box [-1, 1], every row `0 <= 1`.
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            h[i * n + i] = 1.0;
        }
        pack_upper_triangle(&h, n, &mut cl.p_values);
        cl.q_values[..n].fill(0.0);
        cl.q_values[n..].copy_from_slice(&cl.penalties);
        cl.b[..2 * n].fill(1.0);
        for r in 0..lin_rows {
            cl.b[2 * n + r] = 1.0;
        }
        cl.b[slack_row0..cone_row0].fill(0.0);
        for k in 0..cones {
            cl.b[cone_row0 + k * cone_dim] = 1.0;
        }
        for (v, e) in cl.a_values.iter_mut().zip(&cl.entries) {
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
            cl.p_values.clone(),
        );
        let a = CscMatrix::new(m, vars, colptr, rowval, cl.a_values.clone());
        let mut cone_list = vec![SupportedConeT::NonnegativeConeT(cone_row0)];
        cone_list.extend((0..cones).map(|_| SupportedConeT::SecondOrderConeT(cone_dim)));
        let mut solver = DefaultSolver::new(
            &p_pattern,
            &cl.q_values,
            &a,
            &cl.b,
            &cone_list,
            cone_settings(),
        )
        .map_err(|_| ConeQpError::Setup)?;
        solver.solve();
        cl.solver = Some(solver);
        Ok(cl)
    }
}

impl ConeMethod for ClarabelCone {
    fn method(&self) -> ConeSolver {
        ConeSolver::Clarabel
    }

    fn solve(
        &mut self,
        qp: &ConeProblem<'_>,
        out: &mut ConeSolution<'_>,
    ) -> Result<MethodInfo, ConeQpError> {
        let ConeProblem { h, g, lo, hi, rows } = *qp;
        let n = self.n;
        pack_upper_triangle(h, n, &mut self.p_values);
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
        out.d.copy_from_slice(&x[..n]);
        // Interior-point iterates sit strictly inside; clip onto the box.
        for ((x, l), u) in out.d.iter_mut().zip(lo).zip(hi) {
            *x = x.clamp(*l, *u);
        }
        out.scaled_slacks.copy_from_slice(&x[n..]);
        let zd = &s.solution.z;
        for (dual, kind) in out.group_dual.iter_mut().zip(&self.group_kind) {
            *dual = match *kind {
                GroupKind::Linear { first, count } => {
                    zd[2 * n + first..2 * n + first + count].iter().sum()
                }
                GroupKind::Cone { index } => zd[cone_row0 + index * self.cone_dim],
            };
        }
        Ok(MethodInfo {
            iterations: s.solution.iterations,
            objective: s.solution.obj_val,
        })
    }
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
