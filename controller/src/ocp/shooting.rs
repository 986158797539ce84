//! Single shooting of the reformulated problem (26) with exact sensitivities: cost, gradient and
//! Gauss-Newton Hessian in one forward sweep, into buffers sized at construction.

use super::control::{mass_matrix, ControlGrid};
use super::cost::{trapezoid_weight, CostWeights};
use super::reference::Reference;
use super::sensitivity::rk4_with_sensitivities;
use crate::model::Model;
use crate::propagate::{
    propagate_decoupled, CoeffTrajectory, Collocation, PiecewiseLinear, TimeGrid,
};

/// A discretised OCP seen as a function of the control knots `U`.
pub trait Shooting {
    /// Number of control knots.
    fn controls(&self) -> usize;

    /// The cost `K(U)` of eq. (25). With `derivatives`, also fills [`Shooting::gradient`]
    /// (`grad K / 2 = J^T rho + eps R M U`) and [`Shooting::hessian`] (the Gauss-Newton
    /// `J^T J + eps R M`, row-major, symmetric). Must not allocate.
    fn evaluate(&mut self, u: &[f64], derivatives: bool) -> f64;

    /// Half the gradient of the last [`Shooting::evaluate`] with derivatives.
    fn gradient(&self) -> &[f64];

    /// Gauss-Newton Hessian (half the curvature) of the last evaluation with derivatives.
    fn hessian(&self) -> &[f64];
}

/// The decoupled formulation: `q` node trajectories (eq 17) mapped to coefficients by `A`
/// (eq 15) at every integrator step, then the cost (25).
pub struct DecoupledShooting<M, R, const NX: usize> {
    model: M,
    reference: R,
    colloc: Collocation<NX>,
    grid: ControlGrid,
    substeps: usize,
    weights: CostWeights<NX>,
    coeff_weights: Vec<f64>,
    mass: (Vec<f64>, Vec<f64>),
    /// The time of the reference at the start of the horizon.
    t0: f64,
    x: Vec<[f64; NX]>,
    sens: Vec<f64>,
    coeffs: Vec<f64>,
    row: Vec<f64>,
    hess: Vec<f64>,
    grad: Vec<f64>,
}

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> DecoupledShooting<M, R, NX> {
    /// Sizes every buffer for the problem.
    pub fn new(
        model: M,
        reference: R,
        colloc: Collocation<NX>,
        grid: ControlGrid,
        substeps: usize,
        weights: CostWeights<NX>,
    ) -> Self {
        let n = grid.knots();
        let (q, p) = (colloc.nodes(), colloc.basis_len());
        Self {
            coeff_weights: weights.coefficient_weights(&colloc.norms),
            mass: mass_matrix(&grid),
            model,
            reference,
            x: vec![[0.0; NX]; q],
            sens: vec![0.0; q * NX * n],
            coeffs: vec![0.0; p * NX],
            row: vec![0.0; n],
            hess: vec![0.0; n * n],
            grad: vec![0.0; n],
            colloc,
            grid,
            substeps,
            weights,
            t0: 0.0,
        }
    }

    /// The collocation set.
    pub fn collocation(&self) -> &Collocation<NX> {
        &self.colloc
    }

    /// The control grid.
    pub fn grid(&self) -> ControlGrid {
        self.grid
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The integrator grid: `substeps` RK4 steps per control interval.
    pub fn time_grid(&self) -> TimeGrid {
        TimeGrid {
            steps: self.grid.intervals * self.substeps,
            h: self.grid.spacing() / self.substeps as f64,
        }
    }

    /// Starts every node from the same measured state (receding horizon).
    pub fn set_initial_state(&mut self, x0: [f64; NX]) {
        self.colloc.x0.iter_mut().for_each(|x| *x = x0);
    }

    /// Shifts the reference: the horizon starts at reference time `t0`.
    pub fn set_time_offset(&mut self, t0: f64) {
        self.t0 = t0;
    }

    /// The coefficient trajectory under controls `u` (for reports and plots).
    pub fn trajectory(&self, u: &[f64]) -> CoeffTrajectory {
        let input = PiecewiseLinear {
            start: 0.0,
            spacing: self.grid.spacing(),
            knots: u,
        };
        propagate_decoupled(&self.model, &self.colloc, &input, self.time_grid())
    }

    /// eq. (25), last term: `eps R U^T M U`; with `derivatives` adds `eps R M` to the Hessian
    /// and `eps R M U` to the gradient.
    fn control_cost(&mut self, u: &[f64], derivatives: bool) -> f64 {
        let (diag, off) = &self.mass;
        let w = self.weights.control_weight();
        let n = u.len();
        let mut cost = 0.0;
        for k in 0..n {
            let mut mu = diag[k] * u[k];
            if k > 0 {
                mu += off[k - 1] * u[k - 1];
            }
            if k + 1 < n {
                mu += off[k] * u[k + 1];
            }
            cost += w * u[k] * mu;
            if derivatives {
                self.grad[k] += w * mu;
                self.hess[k * n + k] += w * diag[k];
                if k + 1 < n {
                    self.hess[k * n + k + 1] += w * off[k];
                    self.hess[(k + 1) * n + k] += w * off[k];
                }
            }
        }
        cost
    }

    /// Adds the running cost at the current grid point (time `t`, trapezoid weight `c`), with
    /// its derivatives over the first `active` knots.
    fn accumulate(&mut self, t: f64, c: f64, active: usize, derivatives: bool) -> f64 {
        let n = self.grid.knots();
        let p = self.colloc.basis_len();
        self.colloc.coefficients_into(&self.x, &mut self.coeffs);
        let r = self.reference.value(self.t0 + t);
        let mut cost = 0.0;
        for i in 0..p {
            for s in 0..NX {
                let target = if i == 0 { r[s] } else { 0.0 };
                let diff = self.coeffs[i * NX + s] - target;
                let wt = c * self.coeff_weights[i * NX + s];
                cost += wt * diff * diff;
                if !derivatives || wt == 0.0 {
                    continue;
                }
                let row = &mut self.row[..active];
                row.fill(0.0);
                for j in 0..self.colloc.nodes() {
                    let a = self.colloc.map[(i, j)];
                    let sj = &self.sens[(j * NX + s) * n..][..active];
                    row.iter_mut().zip(sj).for_each(|(r, v)| *r += a * v);
                }
                for a in 0..active {
                    let ra = wt * row[a];
                    self.grad[a] += ra * diff;
                    let h = &mut self.hess[a * n + a..a * n + active];
                    h.iter_mut()
                        .zip(&row[a..])
                        .for_each(|(h, rb)| *h += ra * rb);
                }
            }
        }
        cost
    }

    /// Advances every node one RK4 step in interval `a` (substep `sub`), with sensitivities.
    fn step(&mut self, u: &[f64], a: usize, sub: usize, h: f64, derivatives: bool) {
        let n = self.grid.knots();
        let ss = self.substeps as f64;
        let w = [
            sub as f64 / ss,
            (sub as f64 + 0.5) / ss,
            (sub as f64 + 1.0) / ss,
        ];
        let uv = w.map(|w| (1.0 - w) * u[a] + w * u[a + 1]);
        let du = w.map(|w| [1.0 - w, w]);
        for j in 0..self.colloc.nodes() {
            let st =
                rk4_with_sensitivities(&self.model, &self.x[j], &self.colloc.params[j], h, uv, du);
            self.x[j] = st.x;
            if !derivatives {
                continue;
            }
            let block = &mut self.sens[j * NX * n..(j + 1) * NX * n];
            for col in 0..=a + 1 {
                let old: [f64; NX] = std::array::from_fn(|l| block[l * n + col]);
                for s in 0..NX {
                    block[s * n + col] = (0..NX).map(|l| st.phi[s][l] * old[l]).sum();
                }
            }
            for s in 0..NX {
                block[s * n + a] += st.gamma[0][s];
                block[s * n + a + 1] += st.gamma[1][s];
            }
        }
    }
}

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> Shooting for DecoupledShooting<M, R, NX> {
    fn controls(&self) -> usize {
        self.grid.knots()
    }

    fn evaluate(&mut self, u: &[f64], derivatives: bool) -> f64 {
        let n = self.grid.knots();
        debug_assert_eq!(u.len(), n);
        self.x.copy_from_slice(&self.colloc.x0);
        if derivatives {
            self.sens.fill(0.0);
            self.hess.fill(0.0);
            self.grad.fill(0.0);
        }
        let tg = self.time_grid();
        let mut cost = self.accumulate(0.0, trapezoid_weight(0, tg.steps, tg.h), 1, derivatives);
        for a in 0..self.grid.intervals {
            for sub in 0..self.substeps {
                self.step(u, a, sub, tg.h, derivatives);
                let k = a * self.substeps + sub + 1;
                let c = trapezoid_weight(k, tg.steps, tg.h);
                cost += self.accumulate(tg.time(k), c, a + 2, derivatives);
            }
        }
        if derivatives {
            for a in 0..n {
                for b in 0..a {
                    self.hess[a * n + b] = self.hess[b * n + a];
                }
            }
        }
        cost + self.control_cost(u, derivatives)
    }

    fn gradient(&self) -> &[f64] {
        &self.grad
    }

    fn hessian(&self) -> &[f64] {
        &self.hess
    }
}
