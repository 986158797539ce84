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
/// `Z^T G Z` to `J^T J` and `Z^T g` to `J^T rho`, where the small `K x K` matrix `G` and the
/// `K`-vector `g` accumulate over the interval's steps. `Z` is expanded (condensed) once per
/// interval, and `S_j(a + 1) = P_j S_j(a) + B_j [e_a; e_{a+1}]` advances it.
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
    /// `P_j`: state-transition matrix of node `j` since the start of the current interval.
    trans: Vec<[[f64; NX]; NX]>,
    /// `B_j`: sensitivity of node `j` to knots `a`, `a + 1` since the start of the interval,
    /// `gain[j][s][m]`.
    gain: Vec<[[f64; 2]; NX]>,
    coeffs: Vec<f64>,
    /// `A`, row-major p x q.
    map: Vec<f64>,
    /// `M_s = A^T W_s A` per state `s`, row-major `q x q` each: the weight of the products of
    /// node sensitivities in `J^T J`.
    node_weights: Vec<f64>,
    /// Trapezoid-weighted residuals `c w_is (x~_is - target)` of one grid point, `p x NX`.
    wdiff: Vec<f64>,
    /// Scratch: `sum_i A_ij wdiff_is` for one state, per node.
    node_resid: Vec<f64>,
    /// Scratch: `sum_j' c M_s[j][j'] B_j'[s]` for one state, per node.
    gain_weighted: Vec<[f64; 2]>,
    /// The blocks of `G` of the current interval while it accumulates: node-node blocks
    /// `gss[j q + k]` (`j <= k`), node-knot blocks `gse[j]`, the knot-knot block `gee` (upper).
    gss: Vec<[[f64; NX]; NX]>,
    gse: Vec<[[f64; 2]; NX]>,
    gee: [[f64; 2]; 2],
    /// The blocks of `g` of the current interval while it accumulates.
    rhs_s: Vec<[f64; NX]>,
    rhs_e: [f64; 2],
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
        let mut node_weights = vec![0.0; NX * q * q];
        for s in 0..NX {
            for j in 0..q {
                for k in 0..q {
                    node_weights[(s * q + j) * q + k] = (0..p)
                        .map(|i| map[i * q + j] * coeff_weights[i * NX + s] * map[i * q + k])
                        .sum();
                }
            }
        }
        let big_k = q * NX + 2;
        Self {
            coeff_weights,
            mass: mass_matrix(&grid),
            model,
            reference,
            params: ParamLanes::pack_all(&colloc.params),
            x: vec![[0.0; NX]; q],
            sens: vec![0.0; q * NX * stride],
            trans: vec![[[0.0; NX]; NX]; q],
            gain: vec![[[0.0; 2]; NX]; q],
            coeffs: vec![0.0; p * NX],
            map,
            node_weights,
            wdiff: vec![0.0; p * NX],
            node_resid: vec![0.0; q],
            gain_weighted: vec![[0.0; 2]; q],
            gss: vec![[[0.0; NX]; NX]; q * q],
            gse: vec![[[0.0; 2]; NX]; q],
            gee: [[0.0; 2]; 2],
            rhs_s: vec![[0.0; NX]; q],
            rhs_e: [0.0; 2],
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
                self.wdiff[i * NX + s] = wt * diff;
            }
        }
        if !derivatives {
            return cost;
        }
        let Self {
            map,
            node_weights,
            wdiff,
            node_resid,
            gain_weighted,
            gss,
            gse,
            gee,
            rhs_s,
            rhs_e,
            trans,
            gain,
            ..
        } = self;
        for s in 0..NX {
            // Gradient: sum_j dx_js/dU^T sum_i A_ij c w_is diff_is.
            node_resid.fill(0.0);
            for (arow, wd) in map.chunks_exact(q).zip(wdiff.chunks_exact(NX)) {
                let d = wd[s];
                for (e, &aij) in node_resid.iter_mut().zip(arow) {
                    *e += aij * d;
                }
            }
            let mw = &node_weights[s * q * q..(s + 1) * q * q];
            for (((e, rs), (pj, bj)), (bw, mrow)) in node_resid
                .iter()
                .zip(rhs_s.iter_mut())
                .zip(trans.iter().zip(gain.iter()))
                .zip(gain_weighted.iter_mut().zip(mw.chunks_exact(q)))
            {
                for l in 0..NX {
                    rs[l] += pj[s][l] * e;
                }
                rhs_e[0] += bj[s][0] * e;
                rhs_e[1] += bj[s][1] * e;
                let mut acc = [0.0; 2];
                for (&m, bk) in mrow.iter().zip(gain.iter()) {
                    let cm = c * m;
                    acc[0] += cm * bk[s][0];
                    acc[1] += cm * bk[s][1];
                }
                *bw = acc;
            }
            // G: the upper triangle of sum_jk c M_s[j][k] v_js v_ks^T, with
            // v_js = [.. P_j[s] at block j ..; B_j[s]].
            for (j, ((pj, bj), (bw, se))) in trans
                .iter()
                .zip(gain.iter())
                .zip(gain_weighted.iter().zip(gse.iter_mut()))
                .enumerate()
            {
                let pj = pj[s];
                let blocks = &mut gss[j * q + j..(j + 1) * q];
                for ((blk, pk), &m) in blocks
                    .iter_mut()
                    .zip(&trans[j..])
                    .zip(&mw[j * q + j..(j + 1) * q])
                {
                    let cm = c * m;
                    let pk = pk[s];
                    for l in 0..NX {
                        let a = cm * pj[l];
                        for m in 0..NX {
                            blk[l][m] += a * pk[m];
                        }
                    }
                }
                for l in 0..NX {
                    se[l][0] += pj[l] * bw[0];
                    se[l][1] += pj[l] * bw[1];
                }
                let bj = bj[s];
                gee[0][0] += bj[0] * bw[0];
                gee[0][1] += bj[0] * bw[1];
                gee[1][1] += bj[1] * bw[1];
            }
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
            gss,
            gse,
            gee,
            rhs_s,
            rhs_e,
            gram,
            gram_rhs,
            gz,
            old,
            hess_wide,
            grad,
            ..
        } = self;
        // Assemble G (symmetric) and g from their blocks.
        for j in 0..q {
            for k in j..q {
                let blk = &gss[j * q + k];
                for l in 0..NX {
                    for m in 0..NX {
                        let (r, c) = (j * NX + l, k * NX + m);
                        let v = if j == k && m < l {
                            blk[m][l]
                        } else {
                            blk[l][m]
                        };
                        gram[r * big_k + c] = v;
                        gram[c * big_k + r] = v;
                    }
                }
            }
            for l in 0..NX {
                let r = j * NX + l;
                for m in 0..2 {
                    gram[r * big_k + qn + m] = gse[j][l][m];
                    gram[(qn + m) * big_k + r] = gse[j][l][m];
                }
                gram_rhs[r] = rhs_s[j][l];
            }
        }
        gram[e0 * big_k + e0] = gee[0][0];
        gram[e0 * big_k + e1] = gee[0][1];
        gram[e1 * big_k + e0] = gee[0][1];
        gram[e1 * big_k + e1] = gee[1][1];
        gram_rhs[e0] = rhs_e[0];
        gram_rhs[e1] = rhs_e[1];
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
            let (pj, bj) = (&trans[j], &gain[j]);
            for s in 0..NX {
                let row = &mut block[s * n..s * n + w];
                row.fill(0.0);
                for l in 0..NX {
                    axpy_lanes(row, pj[s][l], &old[l * n..l * n + w]);
                }
                row[a] += bj[s][0];
                row[a + 1] += bj[s][1];
            }
        }
        self.reset_interval();
    }

    /// `P_j = I`, `B_j = 0`, `G = 0`, `g = 0`: the start of a control interval.
    fn reset_interval(&mut self) {
        for p in self.trans.iter_mut() {
            *p = std::array::from_fn(|i| std::array::from_fn(|j| if i == j { 1.0 } else { 0.0 }));
        }
        self.gain.iter_mut().for_each(|b| *b = [[0.0; 2]; NX]);
        self.gss.fill([[0.0; NX]; NX]);
        self.gse.fill([[0.0; 2]; NX]);
        self.gee = [[0.0; 2]; 2];
        self.rhs_s.fill([0.0; NX]);
        self.rhs_e = [0.0; 2];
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
                let j = base + l;
                x[j] = build(|s| st.x[s].0[l]);
                let (p, b) = (trans[j], gain[j]);
                for s in 0..NX {
                    for c in 0..NX {
                        let mut v = 0.0;
                        for k in 0..NX {
                            v += st.phi[s][k].0[l] * p[k][c];
                        }
                        trans[j][s][c] = v;
                    }
                    for m in 0..2 {
                        let mut v = st.gamma[m][s].0[l];
                        for k in 0..NX {
                            v += st.phi[s][k].0[l] * b[k][m];
                        }
                        gain[j][s][m] = v;
                    }
                }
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
