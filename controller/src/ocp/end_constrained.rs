//! Section IV.B: the reference as a decision variable. With `r = x~_1` the mean no longer
//! tracks anything, the cost (25) reduces to `int ||X~||^2_(E (x) eps Q + (1 - eps) I) + eps
//! ||U||^2_(M (x) R)`, and an equality on the expected end state, `x~_1(T) = x_T`, says where
//! the system must go. The optimal mean `x~_1*` is then the reference `r*` that is easiest to
//! track under the uncertainty.
//!
//! Solved with the same machinery as problem (26): Gauss-Newton, exact sensitivities, Clarabel
//! (the end-state rows as a zero cone beside the box), plus an l1 merit function for the line
//! search.

use super::qp::{pack_upper_triangle, upper_triangle_csc, QpError};
use super::shooting::EndMean;
use super::sqp::{SqpOptions, SqpStatus};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// What an end-constrained solve did.
#[derive(Clone, Debug, PartialEq)]
pub struct EndConstrainedReport {
    /// Final cost `K` (with the mean weights dropped).
    pub cost: f64,
    /// Infinity norm of `x~_1(T) - x_T` at the end.
    pub violation: f64,
    /// Infinity norm of `P(U - grad L) - U`, the first-order optimality measure of the
    /// Lagrangian `L = K/2 + lambda^T c` under the bounds.
    pub kkt: f64,
    /// Multipliers of the end-state equality (for `K/2`).
    pub multipliers: Vec<f64>,
    /// SQP iterations.
    pub iterations: usize,
    /// Why it stopped.
    pub status: SqpStatus,
}

/// `min K(U)` s.t. `x~_1(T; U) = x_T`, `lower <= U <= upper`, by SQP with Gauss-Newton Hessians.
pub struct EndConstrainedSqp<S, const NX: usize> {
    /// The shooting problem, with its mean weights dropped ([`EndMean::free_reference`]).
    pub shooting: S,
    /// The expected end state `x_T`.
    pub target: [f64; NX],
    /// Lower control bound per knot.
    pub lower: Vec<f64>,
    /// Upper control bound per knot.
    pub upper: Vec<f64>,
    /// Settings; `gradient_tolerance` bounds the KKT measure and, times `max(1, |x_T|)`, the
    /// end-state violation.
    pub options: SqpOptions,
    jac: Vec<f64>,
    step: Vec<f64>,
    trial: Vec<f64>,
    lambda: [f64; NX],
    penalty: f64,
}

impl<S: EndMean<NX>, const NX: usize> EndConstrainedSqp<S, NX> {
    /// Takes the shooting problem and drops its mean weights (section IV.B).
    pub fn new(
        mut shooting: S,
        target: [f64; NX],
        lower: f64,
        upper: f64,
        options: SqpOptions,
    ) -> Self {
        shooting.free_reference();
        let n = shooting.controls();
        Self {
            shooting,
            target,
            lower: vec![lower; n],
            upper: vec![upper; n],
            options,
            jac: vec![0.0; NX * n],
            step: vec![0.0; n],
            trial: vec![0.0; n],
            lambda: [0.0; NX],
            penalty: 0.0,
        }
    }

    /// `c(U) = x~_1(T) - x_T` from the last evaluation.
    fn constraint(&self) -> [f64; NX] {
        let m = self.shooting.end_mean();
        std::array::from_fn(|s| m[s] - self.target[s])
    }

    /// The l1 merit `K/2 + mu |c|_1` at `u` (cost only).
    fn merit(&mut self, u: &[f64]) -> f64 {
        let k = self.shooting.evaluate(u, false);
        let c = self.constraint();
        0.5 * k + self.penalty * c.iter().map(|v| v.abs()).sum::<f64>()
    }

    /// Evaluates at `u` with derivatives; fills the constraint Jacobian. Returns `K`.
    fn linearise(&mut self, u: &[f64]) -> f64 {
        let n = u.len();
        let k = self.shooting.evaluate(u, true);
        for s in 0..NX {
            self.shooting
                .end_mean_jacobian(s, &mut self.jac[s * n..(s + 1) * n]);
        }
        k
    }

    /// `|P(U - grad L) - U|_inf` with `grad L = g + C^T lambda` (`g` = grad K / 2).
    fn kkt(&self, u: &[f64]) -> f64 {
        let (g, n) = (self.shooting.gradient(), u.len());
        (0..n)
            .map(|i| {
                let gl = g[i]
                    + (0..NX)
                        .map(|s| self.jac[s * n + i] * self.lambda[s])
                        .sum::<f64>();
                ((u[i] - gl).clamp(self.lower[i], self.upper[i]) - u[i]).abs()
            })
            .fold(0.0, f64::max)
    }

    /// The QP `min 1/2 d^T H d + g^T d` s.t. `C d = -c`, `lower - u <= d <= upper - u`, by
    /// Clarabel; the step goes to `self.step`, the equality multipliers to `self.lambda`.
    fn qp_step(&mut self, u: &[f64], c: &[f64; NX]) -> Result<(), QpError> {
        let n = u.len();
        let (h, g) = (self.shooting.hessian(), self.shooting.gradient());
        if !(h.iter().chain(g).chain(&self.jac).all(|v| v.is_finite())) {
            return Err(QpError::NonFinite);
        }
        let mut pval = vec![0.0; n * (n + 1) / 2];
        pack_upper_triangle(h, n, &mut pval);
        let p = upper_triangle_csc(n, pval);
        // A = [C; I; -I], b = [-c; upper - u; u - lower]: C d = -c (zero cone) and the box.
        let m = NX + 2 * n;
        let a = CscMatrix::new(
            m,
            n,
            (0..=n).map(|col| col * (NX + 2)).collect(),
            (0..n)
                .flat_map(|col| (0..NX).chain([NX + col, NX + n + col]))
                .collect(),
            (0..n)
                .flat_map(|col| {
                    let jac = &self.jac;
                    (0..NX).map(move |s| jac[s * n + col]).chain([1.0, -1.0])
                })
                .collect(),
        );
        let b: Vec<f64> = c
            .iter()
            .map(|v| -v)
            .chain((0..n).map(|i| self.upper[i] - u[i]))
            .chain((0..n).map(|i| u[i] - self.lower[i]))
            .collect();
        let cones = [
            SupportedConeT::ZeroConeT(NX),
            SupportedConeT::NonnegativeConeT(2 * n),
        ];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(100)
            .build()
            .map_err(|_| QpError::Setup)?;
        let mut solver =
            DefaultSolver::new(&p, g, &a, &b, &cones, settings).map_err(|_| QpError::Setup)?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                self.step.copy_from_slice(&solver.solution.x);
                for i in 0..n {
                    self.step[i] = self.step[i].clamp(self.lower[i] - u[i], self.upper[i] - u[i]);
                }
                self.lambda.copy_from_slice(&solver.solution.z[..NX]);
                Ok(())
            }
            status => Err(QpError::Status(status)),
        }
    }

    /// Solves from `u` (projected onto the bounds first); `u` holds the solution on return.
    /// Offline use: each QP builds a Clarabel solver (the equality rows change every iteration).
    pub fn solve(&mut self, u: &mut [f64]) -> EndConstrainedReport {
        let n = u.len();
        for i in 0..n {
            u[i] = u[i].clamp(self.lower[i], self.upper[i]);
        }
        let scale = self.target.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let mut cost = self.linearise(u);
        let mut status = SqpStatus::MaxIterations;
        let mut iterations = self.options.max_iterations;
        for it in 0..self.options.max_iterations {
            if !cost.is_finite() {
                status = SqpStatus::NonFinite;
                iterations = it;
                break;
            }
            let c = self.constraint();
            let violation = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if let Err(e) = self.qp_step(u, &c) {
                status = SqpStatus::QpFailed(e);
                iterations = it;
                break;
            }
            let tol = self.options.gradient_tolerance;
            if violation <= tol * scale && self.kkt(u) <= tol * cost.max(1.0) {
                status = SqpStatus::Converged;
                iterations = it;
                break;
            }
            let step_norm = self.step.iter().fold(0.0f64, |m, d| m.max(d.abs()));
            if step_norm <= self.options.step_tolerance {
                status = SqpStatus::SmallStep;
                iterations = it + 1;
                break;
            }
            // The l1 penalty must exceed the multipliers for the QP step to descend on it.
            let lmax = self.lambda.iter().fold(0.0f64, |m, l| m.max(l.abs()));
            self.penalty = self.penalty.max(1.5 * lmax + 1e-8);
            let c1: f64 = c.iter().map(|v| v.abs()).sum();
            let g = self.shooting.gradient();
            let slope =
                g.iter().zip(&self.step).map(|(g, d)| g * d).sum::<f64>() - self.penalty * c1;
            let phi = 0.5 * cost + self.penalty * c1;
            let mut alpha = 1.0;
            let accepted = loop {
                for i in 0..n {
                    self.trial[i] = u[i] + alpha * self.step[i];
                }
                let trial = std::mem::take(&mut self.trial);
                let m = self.merit(&trial);
                self.trial = trial;
                if m.is_finite() && m <= phi + self.options.armijo * alpha * slope.min(0.0) {
                    break true;
                }
                alpha *= 0.5;
                if alpha < self.options.min_step {
                    break false;
                }
            };
            if !accepted {
                self.linearise(u);
                status = SqpStatus::LineSearchFailed;
                iterations = it + 1;
                break;
            }
            u.copy_from_slice(&self.trial);
            cost = self.linearise(u);
        }
        let c = self.constraint();
        EndConstrainedReport {
            cost,
            violation: c.iter().fold(0.0f64, |m, v| m.max(v.abs())),
            kkt: self.kkt(u),
            multipliers: self.lambda.to_vec(),
            iterations,
            status,
        }
    }
}
