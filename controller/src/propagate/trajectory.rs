//! Coefficient trajectories and the moments they carry (eq 6).

/// Coefficients `x~_i(t_k)` on a time grid: `coeffs[(k * p + i) * nx + s]`.
#[derive(Clone, Debug)]
pub struct CoeffTrajectory {
    /// Grid times.
    pub t: Vec<f64>,
    /// Number of basis functions.
    pub p: usize,
    /// Number of states.
    pub nx: usize,
    /// Flattened coefficients.
    pub coeffs: Vec<f64>,
    /// `<Psi_i^2>`.
    pub norms: Vec<f64>,
}

impl CoeffTrajectory {
    /// Coefficient `i` of state `s` at time index `k`.
    pub fn coeff(&self, k: usize, i: usize, s: usize) -> f64 {
        self.coeffs[(k * self.p + i) * self.nx + s]
    }

    /// The p coefficients of state `s` at time index `k`.
    pub fn coeffs_of(&self, k: usize, s: usize) -> Vec<f64> {
        (0..self.p).map(|i| self.coeff(k, i, s)).collect()
    }

    /// eq. (6): `mu_1 = x~_1 <Psi_1^2>`.
    pub fn mean(&self, k: usize, s: usize) -> f64 {
        self.coeff(k, 0, s) * self.norms[0]
    }

    /// eq. (6): `mu_2 - mu_1^2`, clamped at zero.
    pub fn variance(&self, k: usize, s: usize) -> f64 {
        let m2: f64 = (0..self.p)
            .map(|i| self.coeff(k, i, s).powi(2) * self.norms[i])
            .sum();
        (m2 - self.mean(k, s).powi(2)).max(0.0)
    }

    /// Standard deviation.
    pub fn std_dev(&self, k: usize, s: usize) -> f64 {
        self.variance(k, s).sqrt()
    }

    /// Mean of state `s` over the whole grid.
    pub fn mean_series(&self, s: usize) -> Vec<f64> {
        (0..self.t.len()).map(|k| self.mean(k, s)).collect()
    }

    /// Standard deviation of state `s` over the whole grid.
    pub fn std_series(&self, s: usize) -> Vec<f64> {
        (0..self.t.len()).map(|k| self.std_dev(k, s)).collect()
    }

    /// The surrogate `x_(d)` of eq. (4) at time index `k`, given the basis values at a point.
    pub fn surrogate(&self, k: usize, s: usize, psi: &[f64]) -> f64 {
        (0..self.p).map(|i| self.coeff(k, i, s) * psi[i]).sum()
    }
}
