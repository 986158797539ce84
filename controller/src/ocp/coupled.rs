//! Single shooting of problem (26) with the coupled propagation, eqs. (18)-(19): the state is the
//! coefficient vector `X~` (p x NX) itself, and its sensitivities to the knots are propagated
//! through each RK4 step exactly.

use super::control::{ControlCost, ControlGrid};
use super::cost::{trapezoid_weight, CostWeights};
use super::normal_equations::{round_up, NormalEquations};
use super::reference::Reference;
use super::shooting::{Shooting, Trajectory};
use crate::model::{Linearisation, Model};
use crate::propagate::{
    propagate_coupled, CoeffTrajectory, Collocation, PiecewiseLinear, TimeGrid,
};

/// The coupled formulation of problem (26): cost (25) on the coefficients of eq. (19).
pub struct CoupledShooting<M, R, const NX: usize> {
    model: M,
    reference: R,
    colloc: Collocation<NX>,
    grid: ControlGrid,
    substeps: usize,
    coeff_weights: Vec<f64>,
    control: ControlCost,
    /// The control cost's half gradient, scratch.
    control_grad: Vec<f64>,
    /// `A`, row-major p x q, and `Psi`, row-major q x p.
    map: Vec<f64>,
    psi: Vec<f64>,
    /// Coefficients `X~`, row-major p x NX, and the RK4 stage scratch.
    x: Vec<f64>,
    stage_x: Vec<f64>,
    k: [Vec<f64>; 4],
    /// Sensitivities `dX~/dU` (m x stride), the stage ones, and their increments.
    sens: Vec<f64>,
    stage_sens: Vec<f64>,
    dk: [Vec<f64>; 4],
    /// Jacobian of the coefficient ODE (m x m) and its control derivative (m).
    jac: Vec<f64>,
    jac_u: Vec<f64>,
    nodes: Vec<[f64; NX]>,
    lin: Vec<Linearisation<NX>>,
    normal: NormalEquations,
    grad: Vec<f64>,
    hess: Vec<f64>,
}

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> CoupledShooting<M, R, NX> {
    /// Sizes every buffer for the problem.
    pub fn new(
        model: M,
        reference: R,
        colloc: Collocation<NX>,
        grid: ControlGrid,
        substeps: usize,
        weights: CostWeights<NX>,
    ) -> Self {
        let (n, p, q) = (grid.knots(), colloc.basis_len(), colloc.nodes());
        let m = p * NX;
        let normal = NormalEquations::new(n, substeps * m);
        let stride = normal.stride();
        let zero_lin = Linearisation {
            f: [0.0; NX],
            dfdx: [[0.0; NX]; NX],
            dfdu: [[0.0]; NX],
        };
        Self {
            coeff_weights: weights.coefficient_weights(&colloc.norms),
            control: weights.control_cost(&grid),
            control_grad: vec![0.0; n],
            map: (0..p * q).map(|k| colloc.map[(k / q, k % q)]).collect(),
            psi: (0..q * p).map(|k| colloc.psi[(k / p, k % p)]).collect(),
            x: vec![0.0; m],
            stage_x: vec![0.0; m],
            k: std::array::from_fn(|_| vec![0.0; m]),
            sens: vec![0.0; m * stride],
            stage_sens: vec![0.0; m * stride],
            dk: std::array::from_fn(|_| vec![0.0; m * stride]),
            jac: vec![0.0; m * m],
            jac_u: vec![0.0; m],
            nodes: vec![[0.0; NX]; q],
            lin: vec![zero_lin; q],
            normal,
            grad: vec![0.0; n],
            hess: vec![0.0; n * n],
            model,
            reference,
            colloc,
            grid,
            substeps,
        }
    }

    /// The control grid.
    pub fn grid(&self) -> ControlGrid {
        self.grid
    }

    /// The integrator grid: `substeps` RK4 steps per control interval.
    pub fn time_grid(&self) -> TimeGrid {
        TimeGrid {
            steps: self.grid.intervals * self.substeps,
            h: self.grid.spacing() / self.substeps as f64,
        }
    }

    /// The coefficient trajectory under controls `u`.
    pub fn trajectory(&self, u: &[f64]) -> CoeffTrajectory {
        let input = PiecewiseLinear {
            start: 0.0,
            spacing: self.grid.spacing(),
            knots: u,
        };
        propagate_coupled(&self.model, &self.colloc, &input, self.time_grid())
    }

    /// eq. (18) at the coefficients `xs`: the right-hand side into `out`; with `derivatives`
    /// also its Jacobian `A diag(df/dx) (Psi (x) I)` and control derivative `A df/du`.
    fn rhs(&mut self, xs: &[f64], u: f64, out: usize, derivatives: bool) {
        let (p, q) = (self.colloc.basis_len(), self.colloc.nodes());
        let m = p * NX;
        for j in 0..q {
            let mut xj = [0.0; NX];
            for i in 0..p {
                for s in 0..NX {
                    xj[s] += self.psi[j * p + i] * xs[i * NX + s];
                }
            }
            self.nodes[j] = xj;
            self.lin[j] = self.model.linearise(&xj, [u], &self.colloc.params[j]);
        }
        let k = &mut self.k[out];
        k.fill(0.0);
        for i in 0..p {
            for j in 0..q {
                let a = self.map[i * q + j];
                for s in 0..NX {
                    k[i * NX + s] += a * self.lin[j].f[s];
                }
            }
        }
        if !derivatives {
            return;
        }
        self.jac.fill(0.0);
        self.jac_u.fill(0.0);
        for i in 0..p {
            for j in 0..q {
                let a = self.map[i * q + j];
                let l = &self.lin[j];
                for s in 0..NX {
                    self.jac_u[i * NX + s] += a * l.dfdu[s][0];
                    for i2 in 0..p {
                        let ap = a * self.psi[j * p + i2];
                        for s2 in 0..NX {
                            self.jac[(i * NX + s) * m + i2 * NX + s2] += ap * l.dfdx[s][s2];
                        }
                    }
                }
            }
        }
    }

    /// `dk[out] = jac * stage_sens + jac_u (x) du` over the first `width` columns, where the
    /// control enters through knots `a` (weight `1 - w`) and `a + 1` (weight `w`).
    fn stage_sensitivity(&mut self, out: usize, a: usize, w: f64, width: usize) {
        let m = self.x.len();
        let n = self.normal.stride();
        let dk = &mut self.dk[out];
        for r in 0..m {
            let row = &mut dk[r * n..r * n + width];
            row.fill(0.0);
            for c in 0..m {
                let jrc = self.jac[r * m + c];
                if jrc != 0.0 {
                    super::normal_equations::axpy_lanes(
                        row,
                        jrc,
                        &self.stage_sens[c * n..c * n + width],
                    );
                }
            }
            row[a] += self.jac_u[r] * (1.0 - w);
            row[a + 1] += self.jac_u[r] * w;
        }
    }

    /// One RK4 step of eq. (19) in interval `a`, substep `sub`, with sensitivities.
    fn step(&mut self, u: &[f64], a: usize, sub: usize, h: f64, derivatives: bool) {
        let m = self.x.len();
        let n = self.normal.stride();
        let width = round_up(a + 2);
        let ss = self.substeps as f64;
        let w = [
            sub as f64 / ss,
            (sub as f64 + 0.5) / ss,
            (sub as f64 + 1.0) / ss,
        ];
        let uv = w.map(|w| (1.0 - w) * u[a] + w * u[a + 1]);
        let stages = [
            (0.0, uv[0], w[0]),
            (0.5, uv[1], w[1]),
            (0.5, uv[1], w[1]),
            (1.0, uv[2], w[2]),
        ];
        for (st, &(frac, us, ws)) in stages.iter().enumerate() {
            let c = frac * h;
            for r in 0..m {
                self.stage_x[r] = self.x[r] + if st == 0 { 0.0 } else { c * self.k[st - 1][r] };
            }
            if derivatives {
                for r in 0..m {
                    for col in 0..width {
                        let prev = if st == 0 {
                            0.0
                        } else {
                            self.dk[st - 1][r * n + col]
                        };
                        self.stage_sens[r * n + col] = self.sens[r * n + col] + c * prev;
                    }
                }
            }
            let xs = std::mem::take(&mut self.stage_x);
            self.rhs(&xs, us, st, derivatives);
            self.stage_x = xs;
            if derivatives {
                self.stage_sensitivity(st, a, ws, width);
            }
        }
        for r in 0..m {
            self.x[r] +=
                h / 6.0 * (self.k[0][r] + 2.0 * self.k[1][r] + 2.0 * self.k[2][r] + self.k[3][r]);
        }
        if derivatives {
            for r in 0..m {
                for col in 0..width {
                    let i = r * n + col;
                    self.sens[i] += h / 6.0
                        * (self.dk[0][i]
                            + 2.0 * self.dk[1][i]
                            + 2.0 * self.dk[2][i]
                            + self.dk[3][i]);
                }
            }
        }
    }

    /// The running cost at the current point; with `derivatives`, pushes its residual rows.
    fn accumulate(&mut self, t: f64, c: f64, active: usize, derivatives: bool) -> f64 {
        let r = self.reference.value(t);
        let n = self.normal.stride();
        let width = round_up(active);
        let mut cost = 0.0;
        for (idx, &xv) in self.x.iter().enumerate() {
            let (i, s) = (idx / NX, idx % NX);
            let diff = xv - if i == 0 { r[s] } else { 0.0 };
            let wt = c * self.coeff_weights[idx];
            cost += wt * diff * diff;
            if derivatives && wt > 0.0 {
                let sw = wt.sqrt();
                let row = self.normal.push(sw * diff, width);
                for (rv, sv) in row.iter_mut().zip(&self.sens[idx * n..idx * n + width]) {
                    *rv = sw * sv;
                }
            }
        }
        cost
    }

    /// eq. (25), last term, and its derivatives.
    fn control_cost(&mut self, u: &[f64], derivatives: bool) -> f64 {
        let cost = self.control.value(u, &mut self.control_grad);
        if derivatives {
            self.control
                .add_derivatives(&self.control_grad, &mut self.grad, &mut self.hess);
        }
        cost
    }
}

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> Shooting for CoupledShooting<M, R, NX> {
    fn controls(&self) -> usize {
        self.grid.knots()
    }

    fn evaluate(&mut self, u: &[f64], derivatives: bool) -> f64 {
        self.colloc.coefficients_into(&self.colloc.x0, &mut self.x);
        if derivatives {
            self.sens.fill(0.0);
            self.normal.reset();
        }
        let tg = self.time_grid();
        let mut cost = self.accumulate(0.0, trapezoid_weight(0, tg.steps, tg.h), 1, false);
        for a in 0..self.grid.intervals {
            for sub in 0..self.substeps {
                self.step(u, a, sub, tg.h, derivatives);
                let k = a * self.substeps + sub + 1;
                let c = trapezoid_weight(k, tg.steps, tg.h);
                cost += self.accumulate(tg.time(k), c, a + 2, derivatives);
            }
            if derivatives {
                self.normal.flush(a + 2);
            }
        }
        if derivatives {
            self.normal.finish();
            self.hess.copy_from_slice(&self.normal.hess);
            self.grad.copy_from_slice(&self.normal.grad);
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

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> Trajectory for CoupledShooting<M, R, NX> {
    fn control_grid(&self) -> ControlGrid {
        self.grid
    }

    fn integrator_grid(&self) -> TimeGrid {
        self.time_grid()
    }

    fn coefficients(&self, u: &[f64]) -> CoeffTrajectory {
        self.trajectory(u)
    }
}
