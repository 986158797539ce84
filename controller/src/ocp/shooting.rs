//! Single shooting of the reformulated problem (26) with exact sensitivities: cost, gradient and
//! Gauss-Newton Hessian in one forward sweep, into buffers sized at construction.

use super::control::{mass_matrix, ControlGrid};
use super::cost::{trapezoid_weight, CostWeights};
use super::reference::Reference;
use super::sensitivity::{rk4_step_lanes, rk4_with_sensitivities_lanes};
use crate::model::lanes::{build, Lanes, ParamLanes, LANES};
use crate::model::Model;
use crate::propagate::{
    propagate_decoupled, CoeffTrajectory, Collocation, PiecewiseLinear, TimeGrid,
};

/// Rows of knots are padded to a multiple of the vector width [`LANES`] so that every inner
/// loop runs on whole AVX2 registers.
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

/// `a . b` over equal lengths that are multiples of [`LANES`], in [`LANES`] partial sums.
#[inline]
fn dot_lanes(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; LANES];
    for (a4, b4) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] += a4[l] * b4[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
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
///
/// The sensitivities exploit the hat-function structure: within control interval `a` only the
/// knots `a` and `a + 1` act, so the sensitivity of node `j` at a time `t` in the interval is
/// `dx_j(t)/dU = P_j(t) S_j(a) + B_j(t) [e_a; e_{a+1}]`, with `S_j(a)` the dense sensitivity at
/// the interval's start (columns `0..=a`), `P_j` the state-transition matrix from the start and
/// `B_j` the two input gains. Only `P_j` and `B_j` (`NX x (NX + 2)`) are propagated at every
/// integrator step. Every Jacobian row of the interval is `v^T Z` with
/// `Z = [S_0(a); ...; S_{q-1}(a); e_a^T; e_{a+1}^T]` (`K = q NX + 2` rows), so the interval adds
/// `Z^T G Z` to `J^T J` and `Z^T g` to `J^T rho`, with `G = R^T R`, `g = R^T rho` from the
/// interval's short rows `R` (`K` wide instead of one per knot). `Z` is expanded (condensed)
/// once per interval, and `S_j(a + 1) = P_j S_j(a) + B_j [e_a; e_{a+1}]` advances it.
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
    /// The nodes' parameter vectors in packs of [`LANES`] (node `j` in pack `j / LANES`).
    params: Vec<ParamLanes>,
    x: Vec<[f64; NX]>,
    /// `S_j(a)`: node `j`'s state sensitivities at the start of the current interval, row
    /// `j NX + l` of `stride` knots.
    sens: Vec<f64>,
    /// `P_j`: state-transition matrix of node `j` since the start of the current interval,
    /// packed like `params`: `trans[j / LANES][s][l]` lane `j % LANES`.
    trans: Vec<[[Lanes; NX]; NX]>,
    /// `B_j`: sensitivity of node `j` to knots `a`, `a + 1` since the start of the interval,
    /// packed: `gain[j / LANES][s][m]` lane `j % LANES`.
    gain: Vec<[[Lanes; 2]; NX]>,
    coeffs: Vec<f64>,
    /// `A`, row-major p x q.
    map: Vec<f64>,
    /// Residuals `x~_is - target` of one grid point, `p x NX`.
    wdiff: Vec<f64>,
    /// The square-root-weighted Jacobian rows of the current interval in `Z` coordinates,
    /// column-major (`K` columns of `row_capacity`): row `v` of coefficient `i`, state `s` has
    /// `v[j NX + l] = sqrt(w) A_ij P_j[s][l]`, `v[q NX + m] = sqrt(w) sum_j A_ij B_j[s][m]`.
    zrows: Vec<f64>,
    /// Their square-root-weighted residuals.
    zresid: Vec<f64>,
    /// Rows stored in `zrows` so far this interval.
    n_zrows: usize,
    /// Column length of `zrows`: the most rows of one interval, rounded up to [`LANES`].
    row_capacity: usize,
    /// `sqrt(w_is)` of the coefficient weights, `p x NX`.
    root_weights: Vec<f64>,
    /// `sqrt(w_is) A_ij` at `[(s q + j) p + i]`.
    root_weighted_map: Vec<f64>,
    /// `G` of the current interval assembled, `K x K` row-major.
    gram: Vec<f64>,
    /// `g` of the current interval, `K`.
    gram_rhs: Vec<f64>,
    /// Scratch: `G Z`, `K x stride`.
    gz: Vec<f64>,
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
        let coeff_weights = weights.coefficient_weights(&colloc.norms);
        let map: Vec<f64> = (0..p * q).map(|k| colloc.map[(k / q, k % q)]).collect();
        let packs = q.div_ceil(LANES);
        let big_k = q * NX + 2;
        let row_capacity = round_up(substeps * p * NX);
        let mut shooting = Self {
            coeff_weights,
            mass: mass_matrix(&grid),
            model,
            reference,
            params: ParamLanes::pack_all(&colloc.params),
            x: vec![[0.0; NX]; q],
            sens: vec![0.0; q * NX * stride],
            trans: vec![[[Lanes::default(); NX]; NX]; packs],
            gain: vec![[[Lanes::default(); 2]; NX]; packs],
            coeffs: vec![0.0; p * NX],
            map,
            wdiff: vec![0.0; p * NX],
            zrows: vec![0.0; big_k * row_capacity],
            zresid: vec![0.0; row_capacity],
            n_zrows: 0,
            row_capacity,
            root_weights: vec![0.0; p * NX],
            root_weighted_map: vec![0.0; NX * q * p],
            gram: vec![0.0; big_k * big_k],
            gram_rhs: vec![0.0; big_k],
            gz: vec![0.0; big_k * stride],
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
        };
        shooting.derive_root_weights();
        shooting
    }

    /// `sqrt(w_is)` and `sqrt(w_is) A_ij` from the coefficient weights: whenever those change.
    fn derive_root_weights(&mut self) {
        let (q, p) = (self.colloc.nodes(), self.colloc.basis_len());
        for (r, w) in self.root_weights.iter_mut().zip(&self.coeff_weights) {
            *r = w.sqrt();
        }
        for (k, v) in self.root_weighted_map.iter_mut().enumerate() {
            let (s, j, i) = (k / (q * p), (k / p) % q, k % p);
            *v = self.root_weights[i * NX + s] * self.map[i * q + j];
        }
    }

    /// Replaces the collocation set in place for a regenerated one-dimensional orthonormal basis
    /// (`<Psi_i^2> = 1`): parameter `index` of node `j` becomes `values[j]` (the model's
    /// derived constants are re-prepared), the map `A` (eq. 9) becomes `map` (p x q row-major)
    /// and `Psi` becomes `psi` (q x p row-major); the cost weights of eq. (25) follow the new
    /// norms. The node count and basis size must be the ones this problem was built with.
    /// Allocates nothing (the parameter vectors keep their capacity). Returns `false`, changing
    /// nothing, on a size mismatch.
    pub fn set_nodes(&mut self, index: usize, values: &[f64], map: &[f64], psi: &[f64]) -> bool {
        let (q, p) = (self.colloc.nodes(), self.colloc.basis_len());
        let base = self.model.parameter_names().len();
        if values.len() != q || map.len() != p * q || psi.len() != q * p || index >= base {
            return false;
        }
        for (j, &v) in values.iter().enumerate() {
            let params = &mut self.colloc.params[j];
            params.truncate(base);
            params[index] = v;
            self.model.prepare(params);
            let pack = &mut self.params[j / LANES];
            pack.set_lane(j % LANES, params);
            if j + 1 == q {
                // Unused lanes of the last pack repeat its last node.
                for l in j % LANES + 1..LANES {
                    pack.set_lane(l, params);
                }
            }
        }
        self.map.copy_from_slice(map);
        for i in 0..p {
            for j in 0..q {
                self.colloc.map[(i, j)] = map[i * q + j];
                self.colloc.psi[(j, i)] = psi[j * p + i];
            }
        }
        self.colloc.norms.fill(1.0);
        self.weights
            .coefficient_weights_into(&self.colloc.norms, &mut self.coeff_weights);
        self.derive_root_weights();
        true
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
    /// `derivatives`, adds the point's share of `J^T J` and `J^T rho` to the interval's `G` and
    /// `g` (see the type's docs).
    fn accumulate(&mut self, t: f64, c: f64, derivatives: bool) -> f64 {
        let (p, q) = (self.colloc.basis_len(), self.colloc.nodes());
        // As Collocation::coefficients_into, in the same order of summation.
        self.coeffs.fill(0.0);
        for (j, v) in self.x.iter().enumerate() {
            for (i, out) in self.coeffs.chunks_exact_mut(NX).enumerate() {
                let a = self.map[i * q + j];
                for s in 0..NX {
                    out[s] += a * v[s];
                }
            }
        }
        let r = self.reference.value(self.t0 + t);
        let mut cost = 0.0;
        for i in 0..p {
            for s in 0..NX {
                let target = if i == 0 { r[s] } else { 0.0 };
                let diff = self.coeffs[i * NX + s] - target;
                let wt = c * self.coeff_weights[i * NX + s];
                cost += wt * diff * diff;
                self.wdiff[i * NX + s] = diff;
            }
        }
        if !derivatives {
            return cost;
        }
        let qn = q * NX;
        let Self {
            wdiff,
            zrows,
            zresid,
            n_zrows,
            row_capacity,
            root_weights,
            root_weighted_map,
            trans,
            gain,
            ..
        } = self;
        let cap = *row_capacity;
        let sc = c.sqrt();
        for s in 0..NX {
            // Rows k0 + i, i < p: coefficient i of state s. Column j NX + l is
            // sqrt(c w_is) A_ij P_j[s][l], column q NX + m is sum_j sqrt(c w_is) A_ij B_j[s][m].
            let k0 = *n_zrows;
            let weighted_map = &root_weighted_map[s * q * p..(s + 1) * q * p];
            for m in 0..2 {
                zrows[(qn + m) * cap + k0..][..p].fill(0.0);
            }
            for (j, wa) in weighted_map.chunks_exact(p).enumerate() {
                let (pc, bc, lane) = (&trans[j / LANES], &gain[j / LANES], j % LANES);
                for l in 0..NX {
                    let y = sc * pc[s][l].0[lane];
                    let dst = &mut zrows[(j * NX + l) * cap + k0..][..p];
                    for (d, &w) in dst.iter_mut().zip(wa) {
                        *d = y * w;
                    }
                }
                for m in 0..2 {
                    let b = sc * bc[s][m].0[lane];
                    let dst = &mut zrows[(qn + m) * cap + k0..][..p];
                    for (d, &w) in dst.iter_mut().zip(wa) {
                        *d += b * w;
                    }
                }
            }
            for i in 0..p {
                zresid[k0 + i] = sc * root_weights[i * NX + s] * wdiff[i * NX + s];
            }
            *n_zrows += p;
        }
        cost
    }

    /// Ends control interval `a`: adds `Z^T G Z` to the upper triangle of the Hessian and
    /// `Z^T g` to the gradient, advances `S_j` to the next interval and restarts `P_j`, `B_j`,
    /// `G`, `g`.
    fn condense(&mut self, a: usize) {
        let (n, w) = (self.stride, round_up(a + 2));
        let q = self.colloc.nodes();
        let qn = q * NX;
        let big_k = qn + 2;
        let (e0, e1) = (qn, qn + 1);
        let Self {
            sens,
            trans,
            gain,
            zrows,
            zresid,
            n_zrows,
            row_capacity,
            gram,
            gram_rhs,
            gz,
            old,
            hess_wide,
            grad,
            ..
        } = self;
        // G = R^T R and g = R^T rho from the interval's rows R (columns zero-padded to a
        // multiple of LANES rows).
        let cap = *row_capacity;
        let m = round_up(*n_zrows);
        for col in zrows.chunks_exact_mut(cap) {
            col[*n_zrows..m].fill(0.0);
        }
        zresid[*n_zrows..m].fill(0.0);
        for r in 0..big_k {
            let cr = &zrows[r * cap..r * cap + m];
            gram_rhs[r] = dot_lanes(cr, &zresid[..m]);
            for c in r..big_k {
                let v = dot_lanes(cr, &zrows[c * cap..c * cap + m]);
                gram[r * big_k + c] = v;
                gram[c * big_k + r] = v;
            }
        }
        *n_zrows = 0;
        // G Z, row by row: the S rows over their first w knots, the unit rows at a, a + 1.
        for r in 0..big_k {
            let out = &mut gz[r * n..r * n + w];
            out.fill(0.0);
            let g = &gram[r * big_k..(r + 1) * big_k];
            for (c, &gc) in g[..qn].iter().enumerate() {
                axpy_lanes(out, gc, &sens[c * n..c * n + w]);
            }
            out[a] += g[e0];
            out[a + 1] += g[e1];
        }
        // Z^T (G Z), upper triangle over the knots 0..=a+1, one register at a time.
        for k in 0..a + 2 {
            let mut gk = 0.0;
            for r in 0..qn {
                gk += sens[r * n + k] * gram_rhs[r];
            }
            if k == a {
                gk += gram_rhs[e0];
            }
            if k == a + 1 {
                gk += gram_rhs[e1];
            }
            grad[k] += gk;
            for b in (k / LANES * LANES..w).step_by(LANES) {
                let mut acc = [0.0; LANES];
                for r in 0..qn {
                    let z = sens[r * n + k];
                    let t = &gz[r * n + b..r * n + b + LANES];
                    for l in 0..LANES {
                        acc[l] += z * t[l];
                    }
                }
                if k == a || k == a + 1 {
                    let r = if k == a { e0 } else { e1 };
                    let t = &gz[r * n + b..r * n + b + LANES];
                    for l in 0..LANES {
                        acc[l] += t[l];
                    }
                }
                let h = &mut hess_wide[k * n + b..k * n + b + LANES];
                for l in 0..LANES {
                    h[l] += acc[l];
                }
            }
        }
        // S_j(a + 1) = P_j S_j(a) + B_j [e_a; e_{a+1}].
        for j in 0..q {
            let block = &mut sens[j * NX * n..(j + 1) * NX * n];
            old[..NX * n].copy_from_slice(block);
            let (pc, bc, lane) = (&trans[j / LANES], &gain[j / LANES], j % LANES);
            for s in 0..NX {
                let row = &mut block[s * n..s * n + w];
                row.fill(0.0);
                for l in 0..NX {
                    axpy_lanes(row, pc[s][l].0[lane], &old[l * n..l * n + w]);
                }
                row[a] += bc[s][0].0[lane];
                row[a + 1] += bc[s][1].0[lane];
            }
        }
        self.reset_interval();
    }

    /// `P_j = I`, `B_j = 0`, `G = 0`, `g = 0`: the start of a control interval.
    fn reset_interval(&mut self) {
        let identity = build(|i| build(|j| Lanes::splat(if i == j { 1.0 } else { 0.0 })));
        self.trans.fill(identity);
        self.gain.fill([[Lanes::default(); 2]; NX]);
        self.n_zrows = 0;
    }

    /// Advances every node one RK4 step in interval `a` (substep `sub`), with `P_j` and `B_j`.
    /// The nodes advance [`LANES`] at a time (one pack per vector register); a pack's unused
    /// lanes repeat its last node and are discarded.
    fn step(&mut self, u: &[f64], a: usize, sub: usize, h: f64, derivatives: bool) {
        let ss = self.substeps as f64;
        let w = [
            sub as f64 / ss,
            (sub as f64 + 0.5) / ss,
            (sub as f64 + 1.0) / ss,
        ];
        let uv = w.map(|w| (1.0 - w) * u[a] + w * u[a + 1]);
        let du = w.map(|w| [1.0 - w, w]);
        let Self {
            model,
            params,
            x,
            trans,
            gain,
            ..
        } = self;
        for (c, pc) in params.iter().enumerate() {
            let (base, used) = (c * LANES, pc.used());
            let xl: [Lanes; NX] = build(|s| Lanes(build(|l| x[base + l.min(used - 1)][s])));
            if !derivatives {
                let xn = rk4_step_lanes(model, &xl, pc, h, uv);
                for l in 0..used {
                    x[base + l] = build(|s| xn[s].0[l]);
                }
                continue;
            }
            let st = rk4_with_sensitivities_lanes(model, &xl, pc, h, uv, du);
            for l in 0..used {
                x[base + l] = build(|s| st.x[s].0[l]);
            }
            // P <- Phi P, B <- Phi B + Gamma, lane by lane.
            let (p, b) = (trans[c], gain[c]);
            trans[c] = build(|s| {
                build(|k| {
                    let mut v = st.phi[s][0] * p[0][k];
                    for l in 1..NX {
                        v = v + st.phi[s][l] * p[l][k];
                    }
                    v
                })
            });
            gain[c] = build(|s| {
                build(|m| {
                    let mut v = st.gamma[m][s];
                    for l in 0..NX {
                        v = v + st.phi[s][l] * b[l][m];
                    }
                    v
                })
            });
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
            self.reset_interval();
        }
        let tg = self.time_grid();
        // At t = 0 the states do not depend on the controls: cost only.
        let mut cost = self.accumulate(0.0, trapezoid_weight(0, tg.steps, tg.h), false);
        for a in 0..self.grid.intervals {
            for sub in 0..self.substeps {
                self.step(u, a, sub, tg.h, derivatives);
                let k = a * self.substeps + sub + 1;
                let c = trapezoid_weight(k, tg.steps, tg.h);
                cost += self.accumulate(tg.time(k), c, derivatives);
            }
            if derivatives {
                self.condense(a);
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
        self.derive_root_weights();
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
