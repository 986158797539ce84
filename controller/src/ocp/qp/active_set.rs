//! The box QP by a primal active-set method, warm-started from the previous active set: exact
//! for this box-only problem and the fastest on the MPC's QPs.

use super::dense::cholesky_solve_serial;
use super::{finite_data, QpError, QpInfo, QpSolver};

/// Primal active-set method for box constraints, warm-started from the previous active set.
///
/// Each iteration solves the equality-constrained problem on the free variables by Cholesky,
/// steps to the first blocking bound, or releases the bound with the most negative multiplier.
///
/// ```
/// use controller::ocp::{BoxQp, QpSolver};
///
/// // min 1/2 |d|^2 - 2 d1 + d2 over [-1, 1]^2: the free minimiser (2, -1) lands on the corner.
/// let (h, g) = ([1.0, 0.0, 0.0, 1.0], [-2.0, 1.0]);
/// let mut d = [0.0; 2];
/// let info = BoxQp::new(2).solve(&h, &g, &[-1.0; 2], &[1.0; 2], &mut d)?;
/// assert_eq!(d, [1.0, -1.0]);
/// assert!(info.iterations >= 1);
/// # Ok::<(), controller::ocp::QpError>(())
/// ```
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
        cholesky_solve_serial(&mut self.chol[..m * m], &mut self.rhs[..m], m)
            .ok_or(QpError::NotPositiveDefinite)?;
        self.trial.copy_from_slice(d);
        for (a, &i) in self.free.iter().enumerate() {
            self.trial[i] = self.rhs[a];
        }
        Ok(())
    }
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
        if !finite_data(h, g, lo, hi) {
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
