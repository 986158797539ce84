//! Control parameterisation, eq. (20), and its cost matrix, eq. (23).

/// `N` intervals of length `Delta = T / N` over `[0, T]`; `N + 1` hat-function knots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlGrid {
    /// Horizon `T`.
    pub horizon: f64,
    /// Number of intervals `N`.
    pub intervals: usize,
}

impl ControlGrid {
    /// Knot spacing `Delta`.
    pub fn spacing(&self) -> f64 {
        self.horizon / self.intervals as f64
    }

    /// Number of knots `N + 1`.
    pub fn knots(&self) -> usize {
        self.intervals + 1
    }

    /// Time of knot `k`.
    pub fn knot_time(&self, k: usize) -> f64 {
        k as f64 * self.spacing()
    }
}

/// eq. (23): the hat-function mass matrix `M_ij = int tri(t/Delta - i) tri(t/Delta - j) dt`,
/// `Delta/6 * [2 1; 1 4 1; ...; 1 2]`, as its (diagonal, off-diagonal) bands.
pub fn mass_matrix(grid: &ControlGrid) -> (Vec<f64>, Vec<f64>) {
    let n = grid.knots();
    let d = grid.spacing() / 6.0;
    let diag = (0..n)
        .map(|k| {
            if k == 0 || k == n - 1 {
                2.0 * d
            } else {
                4.0 * d
            }
        })
        .collect();
    (diag, vec![d; n - 1])
}

/// eq. (25), last term: the control cost `eps R U^T M U` of the hat-function plan, with the
/// mass matrix of eq. (23) held as its bands. One home for what both shootings add to their
/// state cost.
#[derive(Clone, Debug)]
pub struct ControlCost {
    diag: Vec<f64>,
    off: Vec<f64>,
    /// `eps R`.
    weight: f64,
}

impl ControlCost {
    /// The control cost on `grid` with weight `eps R`.
    pub fn new(grid: &ControlGrid, weight: f64) -> Self {
        let (diag, off) = mass_matrix(grid);
        Self { diag, off, weight }
    }

    /// `eps R U^T M U`; writes its half gradient `eps R M U` into `half_gradient`.
    pub fn value(&self, u: &[f64], half_gradient: &mut [f64]) -> f64 {
        let n = u.len();
        let mut cost = 0.0;
        for k in 0..n {
            let mut mu = self.diag[k] * u[k];
            if k > 0 {
                mu += self.off[k - 1] * u[k - 1];
            }
            if k + 1 < n {
                mu += self.off[k] * u[k + 1];
            }
            cost += self.weight * u[k] * mu;
            half_gradient[k] = self.weight * mu;
        }
        cost
    }

    /// Adds the half gradient of [`ControlCost::value`] to `gradient` and its half curvature
    /// to `hessian`: the Gauss-Newton model's share of the control cost.
    pub fn add_derivatives(
        &self,
        half_gradient: &[f64],
        gradient: &mut [f64],
        hessian: &mut [f64],
    ) {
        for (g, c) in gradient.iter_mut().zip(half_gradient) {
            *g += c;
        }
        self.add_hessian(hessian);
    }

    /// Adds its half curvature `eps R M` to the row-major `n x n` `hessian`.
    pub fn add_hessian(&self, hessian: &mut [f64]) {
        let n = self.diag.len();
        for k in 0..n {
            hessian[k * n + k] += self.weight * self.diag[k];
            if k + 1 < n {
                hessian[k * n + k + 1] += self.weight * self.off[k];
                hessian[(k + 1) * n + k] += self.weight * self.off[k];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the dense `eps R U^T M U`, its gradient and Hessian written out from the bands.
    #[test]
    fn control_cost_is_the_dense_quadratic_form() {
        let grid = ControlGrid {
            horizon: 2.0,
            intervals: 5,
        };
        let (diag, off) = mass_matrix(&grid);
        let n = diag.len();
        let mut m = vec![0.0; n * n];
        for k in 0..n {
            m[k * n + k] = diag[k];
            if k + 1 < n {
                m[k * n + k + 1] = off[k];
                m[(k + 1) * n + k] = off[k];
            }
        }
        let w = 0.4;
        let u: Vec<f64> = (0..n).map(|k| (k as f64 * 0.7).sin()).collect();
        let c = ControlCost::new(&grid, w);
        let mut half = vec![0.0; n];
        let value = c.value(&u, &mut half);
        let mu: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| m[i * n + j] * u[j]).sum())
            .collect();
        let dense: f64 = w * u.iter().zip(&mu).map(|(a, b)| a * b).sum::<f64>();
        assert!((value - dense).abs() < 1e-14, "{value} {dense}");
        for k in 0..n {
            assert!((half[k] - w * mu[k]).abs() < 1e-14);
        }
        let mut h = vec![1.0; n * n];
        c.add_hessian(&mut h);
        for (hv, mv) in h.iter().zip(&m) {
            assert!((hv - (1.0 + w * mv)).abs() < 1e-14);
        }
    }

    #[test]
    fn mass_matrix_integrates_piecewise_linear_squares() {
        let g = ControlGrid {
            horizon: 2.0,
            intervals: 4,
        };
        let u = [1.0, -2.0, 0.5, 3.0, 1.0];
        let (diag, off) = mass_matrix(&g);
        let quad: f64 = (0..5).map(|i| diag[i] * u[i] * u[i]).sum::<f64>()
            + 2.0 * (0..4).map(|i| off[i] * u[i] * u[i + 1]).sum::<f64>();
        // Fine midpoint rule of the interpolant squared.
        let n = 200_000;
        let h = 2.0 / n as f64;
        let direct: f64 = (0..n)
            .map(|k| {
                let t = (k as f64 + 0.5) * h;
                let s = t / g.spacing();
                let a = (s.floor() as usize).min(3);
                let w = s - a as f64;
                ((1.0 - w) * u[a] + w * u[a + 1]).powi(2) * h
            })
            .sum();
        assert!((quad - direct).abs() < 1e-8, "{quad} vs {direct}");
    }
}
