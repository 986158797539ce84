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
/// mass matrix of eq. (23) held as its bands, input by input (`U` knot by knot: input `j` of
/// knot `k` at `k * NU + j`), plus an optional penalty `rho_j sum_k (U_(k+1) j - U_kj)^2` on
/// each input's change from knot to knot (the input-rate term of do-mpc and acados), and, once
/// [`ControlCost::set_previous`] gives the input applied before the plan starts, on the first
/// knot's change from it, `rho_j (U_0j - u_prev j)^2` (do-mpc's `rterm` penalises the first move
/// from the last applied input too). One home for what both shootings add to their state cost.
#[derive(Clone, Debug)]
pub struct ControlCost {
    diag: Vec<f64>,
    off: Vec<f64>,
    /// `eps R_j` per input.
    weights: Vec<f64>,
    /// `rho_j` per input.
    rates: Vec<f64>,
    /// The input applied before the plan starts, per input (empty: none, the first knot's
    /// change is free).
    previous: Vec<f64>,
}

impl ControlCost {
    /// The control cost on `grid` with weight `eps R` of one input, no rate penalty.
    pub fn new(grid: &ControlGrid, weight: f64) -> Self {
        Self::with_inputs(grid, &[weight], &[0.0])
    }

    /// The control cost of `weights.len()` inputs with weights `eps R_j` and rate weights
    /// `rho_j` (`rates`, as many).
    pub fn with_inputs(grid: &ControlGrid, weights: &[f64], rates: &[f64]) -> Self {
        assert_eq!(weights.len(), rates.len(), "one rate weight per input");
        let (diag, off) = mass_matrix(grid);
        Self {
            diag,
            off,
            weights: weights.to_vec(),
            rates: rates.to_vec(),
            previous: Vec::with_capacity(rates.len()),
        }
    }

    /// The input applied before the plan starts (one per input), from which the rate penalty
    /// also weighs the first knot's change; `None`: no such term (the default). Allocates nothing.
    pub fn set_previous(&mut self, previous: Option<&[f64]>) {
        self.previous.clear();
        if let Some(u) = previous {
            assert_eq!(u.len(), self.rates.len(), "one previous input per input");
            self.previous.extend_from_slice(u);
        }
    }

    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.weights.len()
    }

    /// `eps R U^T M U` plus the rate penalty; writes its half gradient into `half_gradient`.
    pub fn value(&self, u: &[f64], half_gradient: &mut [f64]) -> f64 {
        let nu = self.inputs();
        let n = u.len() / nu;
        let mut cost = 0.0;
        for k in 0..n {
            for (j, &weight) in self.weights.iter().enumerate() {
                let at = k * nu + j;
                let mut mu = self.diag[k] * u[at];
                if k > 0 {
                    mu += self.off[k - 1] * u[at - nu];
                }
                if k + 1 < n {
                    mu += self.off[k] * u[at + nu];
                }
                cost += weight * u[at] * mu;
                half_gradient[at] = weight * mu;
            }
        }
        for (j, &rate) in self.rates.iter().enumerate().filter(|(_, r)| **r != 0.0) {
            for k in 0..n.saturating_sub(1) {
                let (at, next) = (k * nu + j, (k + 1) * nu + j);
                let change = u[next] - u[at];
                cost += rate * change * change;
                half_gradient[at] -= rate * change;
                half_gradient[next] += rate * change;
            }
            if let Some(&previous) = self.previous.get(j) {
                let change = u[j] - previous;
                cost += rate * change * change;
                half_gradient[j] += rate * change;
            }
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

    /// Adds its half curvature `eps R M` (and the rate penalty's) to the row-major `n x n`
    /// `hessian`, `n` the number of decision variables.
    pub fn add_hessian(&self, hessian: &mut [f64]) {
        let nu = self.inputs();
        let knots = self.diag.len();
        let n = knots * nu;
        for k in 0..knots {
            for (j, &weight) in self.weights.iter().enumerate() {
                let at = k * nu + j;
                hessian[at * n + at] += weight * self.diag[k];
                if k + 1 < knots {
                    let next = at + nu;
                    hessian[at * n + next] += weight * self.off[k];
                    hessian[next * n + at] += weight * self.off[k];
                }
            }
        }
        for (j, &rate) in self.rates.iter().enumerate().filter(|(_, r)| **r != 0.0) {
            for k in 0..knots.saturating_sub(1) {
                let (at, next) = (k * nu + j, (k + 1) * nu + j);
                hessian[at * n + at] += rate;
                hessian[next * n + next] += rate;
                hessian[at * n + next] -= rate;
                hessian[next * n + at] -= rate;
            }
            if !self.previous.is_empty() {
                hessian[j * n + j] += rate;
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

    /// Two inputs with rate penalties: the value, half gradient and half curvature against
    /// the dense quadratic form `U^T (M (x) diag(eps R) + D^T diag(rho) D) U` written out, and
    /// the gradient against central differences of the value.
    #[test]
    fn two_inputs_with_rates_are_the_dense_quadratic_form() {
        let grid = ControlGrid {
            horizon: 1.5,
            intervals: 3,
        };
        let (w, rho) = ([0.3, 2.0], [0.7, 1e-3]);
        let c = ControlCost::with_inputs(&grid, &w, &rho);
        let (knots, nu) = (grid.knots(), 2);
        let n = knots * nu;
        let (diag, off) = mass_matrix(&grid);
        let mut h = vec![0.0; n * n];
        for k in 0..knots {
            for j in 0..nu {
                let at = k * nu + j;
                h[at * n + at] += w[j] * diag[k];
                if k + 1 < knots {
                    h[at * n + at + nu] += w[j] * off[k];
                    h[(at + nu) * n + at] += w[j] * off[k];
                    // (u_next - u_at)^2 = u_at^2 - 2 u_at u_next + u_next^2
                    h[at * n + at] += rho[j];
                    h[(at + nu) * n + at + nu] += rho[j];
                    h[at * n + at + nu] -= rho[j];
                    h[(at + nu) * n + at] -= rho[j];
                }
            }
        }
        let u: Vec<f64> = (0..n).map(|k| (1.3 * k as f64).cos() * 3.0).collect();
        let hu: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| h[i * n + j] * u[j]).sum())
            .collect();
        let dense: f64 = u.iter().zip(&hu).map(|(a, b)| a * b).sum();
        let mut half = vec![0.0; n];
        let value = c.value(&u, &mut half);
        assert!(
            (value - dense).abs() < 1e-12 * dense.abs(),
            "{value} {dense}"
        );
        for k in 0..n {
            assert!((half[k] - hu[k]).abs() < 1e-12, "half gradient {k}");
            let step = 1e-6;
            let (mut up, mut um) = (u.clone(), u.clone());
            up[k] += step;
            um[k] -= step;
            let mut scratch = vec![0.0; n];
            let fd = (c.value(&up, &mut scratch) - c.value(&um, &mut scratch)) / (2.0 * step);
            assert!((fd - 2.0 * half[k]).abs() < 1e-6, "gradient {k}: {fd}");
        }
        let mut got = vec![0.0; n * n];
        c.add_hessian(&mut got);
        for (a, b) in got.iter().zip(&h) {
            assert!((a - b).abs() < 1e-14);
        }
    }

    /// The first knot's change from the previous input: `rho_j (U_0j - u_prev j)^2` added to
    /// the value, its half gradient on knot 0 and `rho_j` on knot 0's diagonal; `None` removes it.
    #[test]
    fn previous_input_weighs_the_first_change() {
        let grid = ControlGrid {
            horizon: 1.0,
            intervals: 2,
        };
        let (w, rho) = ([0.2, 0.0], [0.5, 3.0]);
        let mut c = ControlCost::with_inputs(&grid, &w, &rho);
        let n = grid.knots() * 2;
        let u: Vec<f64> = (0..n).map(|k| 0.3 * k as f64 - 0.4).collect();
        let mut half = vec![0.0; n];
        let free = c.value(&u, &mut half);
        let mut free_h = vec![0.0; n * n];
        c.add_hessian(&mut free_h);
        let prev = [1.5, -2.0];
        c.set_previous(Some(&prev));
        let mut anchored_half = vec![0.0; n];
        let anchored = c.value(&u, &mut anchored_half);
        let extra: f64 = (0..2).map(|j| rho[j] * (u[j] - prev[j]).powi(2)).sum();
        assert!((anchored - free - extra).abs() < 1e-12);
        for k in 0..n {
            let want = half[k]
                + if k < 2 {
                    rho[k] * (u[k] - prev[k])
                } else {
                    0.0
                };
            assert!((anchored_half[k] - want).abs() < 1e-12, "half gradient {k}");
        }
        let mut h = vec![0.0; n * n];
        c.add_hessian(&mut h);
        for i in 0..n * n {
            let want = free_h[i]
                + if i == 0 || i == n + 1 {
                    rho[i / n]
                } else {
                    0.0
                };
            assert!((h[i] - want).abs() < 1e-14, "hessian {i}");
        }
        c.set_previous(None);
        assert_eq!(c.value(&u, &mut half), free);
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
