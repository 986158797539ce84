//! The box QP by Clarabel: one interior-point solver kept alive between solves, its data
//! updated in place (fixed sparsity pattern, presolve and zero-dropping off, as the
//! data-updating API requires).

use super::{finite_data, QpError, QpInfo, QpSolver};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// The full upper triangle of the row-major `n x n` block of `h` in CSC order (column by
/// column) into the front of `values`: Clarabel's `P` values for the pattern of
/// [`upper_triangle_csc`]. Allocation-free, for the solvers' data updates.
pub(in crate::ocp) fn pack_upper_triangle(h: &[f64], n: usize, values: &mut [f64]) {
    let mut k = 0;
    for col in 0..n {
        for row in 0..=col {
            values[k] = h[row * n + col];
            k += 1;
        }
    }
}

/// The dense upper-triangular `n x n` CSC matrix with `values` in the order of
/// [`pack_upper_triangle`].
pub(in crate::ocp) fn upper_triangle_csc(n: usize, values: Vec<f64>) -> CscMatrix<f64> {
    let colptr = (0..=n).map(|c| c * (c + 1) / 2).collect();
    let rowval = (0..n).flat_map(|c| 0..=c).collect();
    CscMatrix::new(n, n, colptr, rowval, values)
}

/// Clarabel interior-point QP, kept alive between solves.
pub struct ClarabelQp {
    n: usize,
    /// Whether the solver was set up on representative data with equilibration.
    equilibrate: bool,
    solver: Option<DefaultSolver<f64>>,
    p_values: Vec<f64>,
    q_values: Vec<f64>,
    b: Vec<f64>,
}

impl ClarabelQp {
    /// A solver for `n` variables. Clarabel's solver is set up here (with zero data and the
    /// fixed sparsity pattern), so that the first cycle only updates it: its set-up allocates.
    pub fn new(n: usize) -> Self {
        let mut qp = Self {
            n,
            equilibrate: false,
            solver: None,
            p_values: vec![0.0; n * (n + 1) / 2],
            q_values: vec![0.0; n],
            b: vec![0.0; 2 * n],
        };
        // Zero data set up fine; if it ever did not, the first solve builds the solver. One
        // solve of that trivial QP creates Clarabel's timers, so that the first real solve
        // allocates no more than any later one.
        qp.solver = qp.build(&vec![0.0; n]).ok();
        if let Some(s) = qp.solver.as_mut() {
            s.solve();
        }
        qp
    }

    /// Clarabel's settings for a solver kept alive and updated: presolve and zero-dropping off
    /// (the sparsity pattern must not change), no iterative refinement (it costs half again
    /// per iteration and changes nothing at these sizes), equilibration only when set up on
    /// representative data ([`QpSolver::prime`]: updates reuse the scaling of the set-up, and
    /// that of zero data is none), steps to 0.999 of the distance to the cone's boundary (0.99
    /// by default; 4 iterations instead of 5 on the MPC's QP, none failed in closed loops with
    /// bounds of +-3, +-1.2 and +-0.8 that the plan rides), and the default tolerances (1e-8):
    /// the closed loop's tracking cost is then that of an exact QP to 5e-8, where 1e-6 would save
    /// an iteration and move it by up to 3e-6 (README).
    fn settings(equilibrate: bool) -> DefaultSettings<f64> {
        DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .equilibrate_enable(equilibrate)
            .iterative_refinement_enable(false)
            .max_iter(100)
            .max_step_fraction(0.999)
            .build()
            .expect("valid Clarabel settings")
    }

    fn pack_upper(&mut self, h: &[f64]) {
        pack_upper_triangle(h, self.n, &mut self.p_values);
    }

    fn pack_bounds(&mut self, lo: &[f64], hi: &[f64]) {
        let n = self.n;
        self.b[..n].copy_from_slice(hi);
        for (b, l) in self.b[n..].iter_mut().zip(lo) {
            *b = -l;
        }
    }

    fn build(&self, g: &[f64]) -> Result<DefaultSolver<f64>, QpError> {
        let n = self.n;
        let p = upper_triangle_csc(n, self.p_values.clone());
        // A = [I; -I]: x <= hi and -x <= -lo.
        let a = CscMatrix::new(
            2 * n,
            n,
            (0..=n).map(|c| 2 * c).collect(),
            (0..n).flat_map(|c| [c, n + c]).collect(),
            (0..n).flat_map(|_| [1.0, -1.0]).collect(),
        );
        let cones = [SupportedConeT::NonnegativeConeT(2 * n)];
        DefaultSolver::new(&p, g, &a, &self.b, &cones, Self::settings(self.equilibrate))
            .map_err(|_| QpError::Setup)
    }
}

impl QpSolver for ClarabelQp {
    fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        d: &mut [f64],
    ) -> Result<QpInfo, QpError> {
        if !finite_data(h, g, lo, hi) {
            return Err(QpError::NonFinite);
        }
        self.pack_upper(h);
        self.pack_bounds(lo, hi);
        self.q_values.copy_from_slice(g);
        match self.solver.as_mut() {
            Some(s) => {
                let update = |_: clarabel::solver::DataUpdateError| QpError::Update;
                s.update_P(&self.p_values).map_err(update)?;
                s.update_q(&self.q_values).map_err(update)?;
                s.update_b(&self.b).map_err(update)?;
            }
            None => self.solver = Some(self.build(g)?),
        }
        let s = self.solver.as_mut().expect("built above");
        s.solve();
        match s.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                d.copy_from_slice(&s.solution.x);
                // Interior-point iterates sit strictly inside; clip onto the box.
                for ((x, l), u) in d.iter_mut().zip(lo).zip(hi) {
                    *x = x.clamp(*l, *u);
                }
                Ok(QpInfo {
                    iterations: s.solution.iterations,
                })
            }
            status => Err(QpError::Status(status)),
        }
    }

    /// Sets Clarabel up again on this data with its equilibration on (then solves it once, so
    /// that its timers exist before the first real solve): the scaling, computed once and
    /// reused by every update, then fits the problem; from zero data the interior point needs
    /// one more iteration (6 against 5 on the MPC's QP). Keeps the previous solver if the data
    /// is unusable.
    fn prime(&mut self, h: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) {
        if !finite_data(h, g, lo, hi) {
            return;
        }
        self.pack_upper(h);
        self.pack_bounds(lo, hi);
        self.equilibrate = true;
        match self.build(g) {
            Ok(mut s) => {
                s.solve();
                self.solver = Some(s);
            }
            Err(_) => self.equilibrate = false,
        }
    }
}
