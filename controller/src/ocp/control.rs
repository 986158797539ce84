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

#[cfg(test)]
mod tests {
    use super::*;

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
