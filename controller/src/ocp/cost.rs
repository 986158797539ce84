//! The stochastic cost, eq. (25), in the form the Gauss-Newton method uses.
//!
//! With `Psi_1 = 1` (so `<Psi_1^2> = 1`) the integrand of eq. (25) is, as in eq. (33),
//! `sum_i <Psi_i^2> sum_s w_is (x~_is - delta_i1 r_s)^2` with `w_1s = eps Q_s` and
//! `w_is = eps Q_s + (1 - eps)` for `i > 1`: the `(1 - eps)` term is the trace of the state
//! covariance (what eq. (32) computes, though it calls it a Frobenius norm). The running cost is
//! integrated with the composite trapezoidal rule on the integrator's grid, so the states it
//! samples are exactly the RK4 states the dynamics produce.

/// `epsilon`, `Q` (diagonal) and `R` of eq. (25).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostWeights<const NX: usize> {
    /// Performance weight `epsilon` in (0, 1).
    pub epsilon: f64,
    /// Diagonal of `Q`.
    pub q: [f64; NX],
    /// Control weight `R`.
    pub r: f64,
}

impl<const NX: usize> CostWeights<NX> {
    /// The weight of `(x~_is - delta_i1 r_s)^2` for each coefficient `i` and state `s`,
    /// including `<Psi_i^2>`; row-major `p x NX`: the allocating form of
    /// [`CostWeights::coefficient_weights_into`] (eq. 25).
    pub fn coefficient_weights(&self, norms: &[f64]) -> Vec<f64> {
        let mut w = vec![0.0; norms.len() * NX];
        self.coefficient_weights_into(norms, &mut w);
        w
    }

    /// eq. (25) as eq. (33) rearranges it, into `out` (`norms.len() * NX`, row-major `p x NX`):
    /// `<Psi_i^2> (eps Q_s + (1 - eps) [i > 0])`; allocation-free (the adaptive MPC calls it
    /// whenever the basis is regenerated).
    pub fn coefficient_weights_into(&self, norms: &[f64], out: &mut [f64]) {
        for (i, &d) in norms.iter().enumerate() {
            let variance = if i == 0 { 0.0 } else { 1.0 - self.epsilon };
            for (s, &q) in self.q.iter().enumerate() {
                out[i * NX + s] = d * (self.epsilon * q + variance);
            }
        }
    }

    /// eq. (25), last term: the weight `eps R` of `U^T M U`.
    pub fn control_weight(&self) -> f64 {
        self.epsilon * self.r
    }
}

/// Composite trapezoidal weight of grid point `k` of `steps` steps of length `h`.
#[inline]
pub(crate) fn trapezoid_weight(k: usize, steps: usize, h: f64) -> f64 {
    if k == 0 || k == steps {
        0.5 * h
    } else {
        h
    }
}
