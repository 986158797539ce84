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

/// Width of the vector kernels: rows of knots are padded to a multiple of it so that every
/// inner loop runs on whole AVX2 registers.
const LANES: usize = 4;

#[inline]
fn round_up(x: usize) -> usize {
    x.div_ceil(LANES) * LANES
}

/// `y += a x` on slices whose length is a multiple of [`LANES`].
#[inline]
fn axpy_lanes(y: &mut [f64], a: f64, x: &[f64]) {
    for (y4, x4) in y.chunks_exact_mut(LANES).zip(x.chunks_exact(LANES)) {
        for l in 0..LANES {
            y4[l] += a * x4[l];
        }
    }
}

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

/// A shooting problem on a control grid whose state trajectory can be reported.
pub trait Trajectory: Shooting {
    /// The control grid.
    fn control_grid(&self) -> ControlGrid;

    /// The integrator grid.
    fn integrator_grid(&self) -> TimeGrid;

    /// The coefficient trajectory under controls `u`.
    fn coefficients(&self, u: &[f64]) -> CoeffTrajectory;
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
    /// `A`, row-major p x q.
    map: Vec<f64>,
    /// Jacobian rows of the residuals of one control interval, `stride` wide.
    rows: Vec<f64>,
    /// Square-root-weighted residuals of one control interval.
    resid: Vec<f64>,
    n_rows: usize,
    /// Scratch: the previous sensitivity rows of one node.
    old: Vec<f64>,
    /// Row stride of the padded buffers: the knot count rounded up to [`LANES`].
    stride: usize,
    /// The Gauss-Newton Hessian while it accumulates, `stride` x `stride`.
    hess_wide: Vec<f64>,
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
        let stride = round_up(n);
        let (q, p) = (colloc.nodes(), colloc.basis_len());
        Self {
            coeff_weights: weights.coefficient_weights(&colloc.norms),
            mass: mass_matrix(&grid),
            model,
            reference,
            x: vec![[0.0; NX]; q],
            sens: vec![0.0; q * NX * stride],
            coeffs: vec![0.0; p * NX],
            map: (0..p * q).map(|k| colloc.map[(k / q, k % q)]).collect(),
            rows: vec![0.0; substeps * p * NX * stride],
            resid: vec![0.0; substeps * p * NX],
            n_rows: 0,
            old: vec![0.0; NX * stride],
            stride,
            hess_wide: vec![0.0; stride * stride],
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

    /// Adds the running cost at the current grid point (time `t`, trapezoid weight `c`). With
    /// `derivatives`, stores the square-root-weighted residuals `rho` and their Jacobian rows
    /// over the first `active` knots for [`Self::flush_rows`].
    fn accumulate(&mut self, t: f64, c: f64, active: usize, derivatives: bool) -> f64 {
        let (n, w) = (self.stride, round_up(active));
        let (p, q) = (self.colloc.basis_len(), self.colloc.nodes());
        self.colloc.coefficients_into(&self.x, &mut self.coeffs);
        let r = self.reference.value(self.t0 + t);
        let Self {
            map,
            sens,
            rows,
            resid,
            coeffs,
            coeff_weights,
            n_rows,
            ..
        } = self;
        let mut cost = 0.0;
        for i in 0..p {
            for s in 0..NX {
                let target = if i == 0 { r[s] } else { 0.0 };
                let diff = coeffs[i * NX + s] - target;
                let wt = c * coeff_weights[i * NX + s];
                cost += wt * diff * diff;
                if !derivatives || wt == 0.0 {
                    continue;
                }
                let sw = wt.sqrt();
                resid[*n_rows] = sw * diff;
                let row = &mut rows[*n_rows * n..*n_rows * n + w];
                row.fill(0.0);
                for j in 0..q {
                    let sj = &sens[(j * NX + s) * n..(j * NX + s) * n + w];
                    axpy_lanes(row, sw * map[i * q + j], sj);
                }
                *n_rows += 1;
            }
        }
        cost
    }

    /// Adds the stored rows to the gradient (`J^T rho`) and the upper triangle of the
    /// Gauss-Newton Hessian (`J^T J`) over the first `active` knots, then empties the store.
    /// Batching a whole control interval keeps each Hessian row in cache across its rows.
    fn flush_rows(&mut self, active: usize) {
        let (n, w) = (self.stride, round_up(active));
        let Self {
            rows,
            resid,
            hess_wide,
            grad,
            n_rows,
            ..
        } = self;
        let m = *n_rows;
        for a in 0..active {
            let mut g = 0.0;
            for r in 0..m {
                g += rows[r * n + a] * resid[r];
            }
            grad[a] += g;
            // Upper triangle from the lane block holding the diagonal, one register at a time.
            for b in (a / LANES * LANES..w).step_by(LANES) {
                let mut acc = [0.0; LANES];
                for r in 0..m {
                    let ra = rows[r * n + a];
                    let rb = &rows[r * n + b..r * n + b + LANES];
                    for l in 0..LANES {
                        acc[l] += ra * rb[l];
                    }
                }
                let h = &mut hess_wide[a * n + b..a * n + b + LANES];
                for l in 0..LANES {
                    h[l] += acc[l];
                }
            }
        }
        *n_rows = 0;
    }

    /// Advances every node one RK4 step in interval `a` (substep `sub`), with sensitivities.
    fn step(&mut self, u: &[f64], a: usize, sub: usize, h: f64, derivatives: bool) {
        let n = self.stride;
        let ss = self.substeps as f64;
        let w = [
            sub as f64 / ss,
            (sub as f64 + 0.5) / ss,
            (sub as f64 + 1.0) / ss,
        ];
        let uv = w.map(|w| (1.0 - w) * u[a] + w * u[a + 1]);
        let du = w.map(|w| [1.0 - w, w]);
        if !derivatives {
            let input = crate::propagate::PiecewiseLinear {
                start: 0.0,
                spacing: self.grid.spacing(),
                knots: u,
            };
            let t = self.grid.knot_time(a) + sub as f64 * h;
            for (x, p) in self.x.iter_mut().zip(&self.colloc.params) {
                *x = crate::propagate::rk4_step(&self.model, x, t, h, &input, p);
            }
            return;
        }
        let width = round_up(a + 2);
        let Self {
            model,
            colloc,
            x,
            sens,
            old,
            ..
        } = self;
        for j in 0..colloc.nodes() {
            let st = rk4_with_sensitivities(model, &x[j], &colloc.params[j], h, uv, du);
            x[j] = st.x;
            // S <- Phi S over the active columns, then the direct effect of knots a, a + 1.
            let block = &mut sens[j * NX * n..(j + 1) * NX * n];
            old[..NX * n].copy_from_slice(block);
            for s in 0..NX {
                let row = &mut block[s * n..s * n + width];
                row.fill(0.0);
                for l in 0..NX {
                    axpy_lanes(row, st.phi[s][l], &old[l * n..l * n + width]);
                }
                row[a] += st.gamma[0][s];
                row[a + 1] += st.gamma[1][s];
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
            self.hess_wide.fill(0.0);
            self.grad.fill(0.0);
        }
        let tg = self.time_grid();
        // At t = 0 the states do not depend on the controls: cost only.
        let mut cost = self.accumulate(0.0, trapezoid_weight(0, tg.steps, tg.h), 1, false);
        for a in 0..self.grid.intervals {
            for sub in 0..self.substeps {
                self.step(u, a, sub, tg.h, derivatives);
                let k = a * self.substeps + sub + 1;
                let c = trapezoid_weight(k, tg.steps, tg.h);
                cost += self.accumulate(tg.time(k), c, a + 2, derivatives);
            }
            if derivatives {
                self.flush_rows(a + 2);
            }
        }
        if derivatives {
            // Mirror the upper triangle out of the padded accumulator.
            let w = self.stride;
            for a in 0..n {
                for b in 0..n {
                    let (i, j) = if a <= b { (a, b) } else { (b, a) };
                    self.hess[a * n + b] = self.hess_wide[i * w + j];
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

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> Trajectory for DecoupledShooting<M, R, NX> {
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

/// The expected end state `x~_1(T)` and its Jacobian, for the end-state equality of section
/// IV.B (see [`super::EndConstrainedSqp`]).
pub trait EndMean<const NX: usize>: Shooting {
    /// Section IV.B: `r = x~_1`, so the mean no longer tracks a reference: drop the weights of
    /// the mean coefficients, leaving `||X~||^2_(E (x) eps Q + (1 - eps) I)` and the control term.
    fn free_reference(&mut self);

    /// `x~_1(T)` from the last [`Shooting::evaluate`].
    fn end_mean(&self) -> [f64; NX];

    /// `d x~_1s(T) / dU` into `row` (one entry per knot) from the last evaluation with
    /// derivatives.
    fn end_mean_jacobian(&self, s: usize, row: &mut [f64]);
}

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> EndMean<NX> for DecoupledShooting<M, R, NX> {
    fn free_reference(&mut self) {
        self.coeff_weights[..NX].fill(0.0);
    }

    /// eq. (15) at `T`: the first row of `A` applied to the node states.
    fn end_mean(&self) -> [f64; NX] {
        let mut mean = [0.0; NX];
        for (j, x) in self.x.iter().enumerate() {
            for s in 0..NX {
                mean[s] += self.map[j] * x[s];
            }
        }
        mean
    }

    fn end_mean_jacobian(&self, s: usize, row: &mut [f64]) {
        let n = self.stride;
        row.fill(0.0);
        for j in 0..self.colloc.nodes() {
            let sj = &self.sens[(j * NX + s) * n..(j * NX + s) * n + row.len()];
            for (r, v) in row.iter_mut().zip(sj) {
                *r += self.map[j] * v;
            }
        }
    }
}
