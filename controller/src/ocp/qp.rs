//! Box-constrained QP subproblems `min 1/2 d^T H d + g^T d  s.t.  lo <= d <= hi`.
//!
//! [`ClarabelQp`] keeps one Clarabel solver alive and updates its data in place (fixed sparsity
//! pattern, presolve and zero-dropping off, as the data-updating API requires). [`BoxQp`] is a
//! warm-started primal active-set method for this box-only case.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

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

/// The full upper triangle of the row-major `n x n` block of `h` in CSC order (column by
/// column) into the front of `values`: Clarabel's `P` values for the pattern of
/// [`upper_triangle_csc`]. Allocation-free, for the solvers' data updates.
pub(super) fn pack_upper_triangle(h: &[f64], n: usize, values: &mut [f64]) {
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
pub(super) fn upper_triangle_csc(n: usize, values: Vec<f64>) -> CscMatrix<f64> {
    let colptr = (0..=n).map(|c| c * (c + 1) / 2).collect();
    let rowval = (0..n).flat_map(|c| 0..=c).collect();
    CscMatrix::new(n, n, colptr, rowval, values)
}

pub(super) fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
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
        if !(finite(h) && finite(g) && finite(lo) && finite(hi)) {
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
        if !(finite(h) && finite(g) && finite(lo) && finite(hi)) {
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

/// Primal active-set method for box constraints, warm-started from the previous active set.
///
/// Each iteration solves the equality-constrained problem on the free variables by Cholesky,
/// steps to the first blocking bound, or releases the bound with the most negative multiplier.
pub struct BoxQp {
    n: usize,
    /// -1 at lower bound, +1 at upper bound, 0 free.
    state: Vec<i8>,
    chol: Vec<f64>,
    rhs: Vec<f64>,
    free: Vec<usize>,
    trial: Vec<f64>,
    max_iter: usize,
}

impl BoxQp {
    /// A solver for `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            state: vec![0; n],
            chol: vec![0.0; n * n],
            rhs: vec![0.0; n],
            free: Vec::with_capacity(n),
            trial: vec![0.0; n],
            max_iter: 10 * n + 20,
        }
    }

    /// Minimiser over the free set with the fixed variables at their bounds, into `trial`.
    fn subspace_minimiser(&mut self, h: &[f64], g: &[f64], d: &[f64]) -> Result<(), QpError> {
        let n = self.n;
        self.free.clear();
        self.free.extend((0..n).filter(|&i| self.state[i] == 0));
        let m = self.free.len();
        for (a, &i) in self.free.iter().enumerate() {
            let mut r = -g[i];
            for j in 0..n {
                if self.state[j] != 0 {
                    r -= h[i * n + j] * d[j];
                }
            }
            self.rhs[a] = r;
            for (b, &j) in self.free.iter().enumerate() {
                self.chol[a * m + b] = h[i * n + j];
            }
        }
        cholesky_solve(&mut self.chol[..m * m], &mut self.rhs[..m], m)?;
        self.trial.copy_from_slice(d);
        for (a, &i) in self.free.iter().enumerate() {
            self.trial[i] = self.rhs[a];
        }
        Ok(())
    }
}

/// In-place Cholesky factorisation of the m x m row-major `a` and solve of `a x = b`.
fn cholesky_solve(a: &mut [f64], b: &mut [f64], m: usize) -> Result<(), QpError> {
    for j in 0..m {
        let mut diag = a[j * m + j];
        for k in 0..j {
            diag -= a[j * m + k] * a[j * m + k];
        }
        if diag.is_nan() || diag <= 1e-14 * (1.0 + a[j * m + j].abs()) {
            return Err(QpError::NotPositiveDefinite);
        }
        let l = diag.sqrt();
        a[j * m + j] = l;
        for i in j + 1..m {
            let mut v = a[i * m + j];
            for k in 0..j {
                v -= a[i * m + k] * a[j * m + k];
            }
            a[i * m + j] = v / l;
        }
    }
    for i in 0..m {
        let mut v = b[i];
        for k in 0..i {
            v -= a[i * m + k] * b[k];
        }
        b[i] = v / a[i * m + i];
    }
    for i in (0..m).rev() {
        let mut v = b[i];
        for k in i + 1..m {
            v -= a[k * m + i] * b[k];
        }
        b[i] = v / a[i * m + i];
    }
    Ok(())
}

impl QpSolver for BoxQp {
    fn solve(
        &mut self,
        h: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        d: &mut [f64],
    ) -> Result<QpInfo, QpError> {
        if !(finite(h) && finite(g) && finite(lo) && finite(hi)) {
            return Err(QpError::NonFinite);
        }
        let n = self.n;
        // Warm start: keep the previous active set where its bound is still meaningful.
        for i in 0..n {
            d[i] = match self.state[i] {
                -1 => lo[i],
                1 => hi[i],
                _ => 0.0f64.clamp(lo[i], hi[i]),
            };
        }
        for it in 0..self.max_iter {
            self.subspace_minimiser(h, g, d)?;
            // Longest feasible step towards the subspace minimiser.
            let (mut alpha, mut blocking) = (1.0, None);
            for i in 0..n {
                if self.state[i] != 0 {
                    continue;
                }
                let step = self.trial[i] - d[i];
                let room = if step > 0.0 {
                    hi[i] - d[i]
                } else {
                    lo[i] - d[i]
                };
                if step != 0.0 && step.abs() > room.abs() && room.abs() / step.abs() < alpha {
                    alpha = room.abs() / step.abs();
                    blocking = Some((i, if step > 0.0 { 1 } else { -1 }));
                }
            }
            for i in 0..n {
                d[i] += alpha * (self.trial[i] - d[i]);
            }
            if let Some((i, side)) = blocking {
                d[i] = if side > 0 { hi[i] } else { lo[i] };
                self.state[i] = side;
                continue;
            }
            // At the subspace minimiser: release the worst-signed multiplier, if any.
            let mut worst = (0.0, None);
            for i in 0..n {
                if self.state[i] == 0 {
                    continue;
                }
                let grad: f64 = g[i] + (0..n).map(|j| h[i * n + j] * d[j]).sum::<f64>();
                // At a lower bound the gradient must be >= 0, at an upper bound <= 0.
                let violation = -grad * self.state[i] as f64;
                if violation < worst.0 {
                    worst = (violation, Some(i));
                }
            }
            match worst.1 {
                Some(i) => self.state[i] = 0,
                None => {
                    return Ok(QpInfo {
                        iterations: it as u32 + 1,
                    })
                }
            }
        }
        Err(QpError::IterationLimit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: projected gradient descent to high accuracy.
    fn reference(h: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
        let n = g.len();
        let mut x = vec![0.0; n];
        let step = 1.0
            / (0..n)
                .map(|i| (0..n).map(|j| h[i * n + j].abs()).sum::<f64>())
                .fold(0.0, f64::max);
        for _ in 0..200_000 {
            let grad: Vec<f64> = (0..n)
                .map(|i| g[i] + (0..n).map(|j| h[i * n + j] * x[j]).sum::<f64>())
                .collect();
            for i in 0..n {
                x[i] = (x[i] - step * grad[i]).clamp(lo[i], hi[i]);
            }
        }
        x
    }

    fn problem() -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let n = 6;
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                h[i * n + j] =
                    1.0 / (1.0 + (i as f64 - j as f64).abs()) + if i == j { 1.0 } else { 0.0 };
            }
        }
        let g = vec![3.0, -4.0, 0.5, 2.0, -0.1, -6.0];
        (h, g, vec![-1.0; n], vec![1.5; n])
    }

    #[test]
    fn both_solvers_agree_with_projected_gradient() {
        let (h, g, lo, hi) = problem();
        let want = reference(&h, &g, &lo, &hi);
        let mut d = vec![0.0; 6];
        BoxQp::new(6).solve(&h, &g, &lo, &hi, &mut d).unwrap();
        for (a, b) in d.iter().zip(&want) {
            assert!((a - b).abs() < 1e-8, "box {d:?} vs {want:?}");
        }
        let mut c = vec![0.0; 6];
        let mut qp = ClarabelQp::new(6);
        qp.solve(&h, &g, &lo, &hi, &mut c).unwrap();
        for (a, b) in c.iter().zip(&want) {
            assert!((a - b).abs() < 1e-6, "clarabel {c:?} vs {want:?}");
        }
        // Updated data on the live solver.
        let g2: Vec<f64> = g.iter().map(|v| -v).collect();
        let want2 = reference(&h, &g2, &lo, &hi);
        qp.solve(&h, &g2, &lo, &hi, &mut c).unwrap();
        for (a, b) in c.iter().zip(&want2) {
            assert!((a - b).abs() < 1e-6);
        }
        BoxQp::new(6).solve(&h, &g2, &lo, &hi, &mut d).unwrap();
        for (a, b) in d.iter().zip(&want2) {
            assert!((a - b).abs() < 1e-8);
        }
    }

    #[test]
    fn non_finite_data_is_an_error_not_a_panic() {
        let (h, mut g, lo, hi) = problem();
        g[2] = f64::NAN;
        let mut d = vec![0.0; 6];
        assert_eq!(
            BoxQp::new(6).solve(&h, &g, &lo, &hi, &mut d),
            Err(QpError::NonFinite)
        );
        assert_eq!(
            ClarabelQp::new(6).solve(&h, &g, &lo, &hi, &mut d),
            Err(QpError::NonFinite)
        );
    }
}
