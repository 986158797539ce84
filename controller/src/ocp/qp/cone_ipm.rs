//! A dense primal-dual interior-point method for the soft-constrained Gauss-Newton QP of
//! [`super::cone_qp`], written for its structure:
//!
//! `min 1/2 d^T H d + g^T d + rho^T e`  s.t.  `lo <= d <= hi`, `e >= 0`,
//! `a_r^T d - sigma_j e_j <= beta_r`, `||zc + Z d|| <= beta - s^T d + sigma_j e_j`,
//!
//! with few step variables `d` (the knots), one slack `e_j` per constraint group and many rows
//! that each depend on a prefix of the knots (a shooting node's state depends on the knots up
//! to its own). Mehrotra's predictor-corrector with Nesterov-Todd scaling of the second-order
//! cones (Vandenberghe, "The CVXOPT linear and quadratic cone program solvers", 2010), without
//! the homogeneous embedding: a soft problem is always strictly feasible, and hard constraints
//! (whose infeasibility must be certified) stay with Clarabel.
//!
//! The Newton systems are reduced to the knots: the slacks are eliminated in closed form (each
//! couples only with its own group's rows), each cone adds
//! `eta^-2 (2 v v^T - g0 g0^T + Z^T Z)` with `Z^T Z` formed once per solve, and one dense
//! Cholesky factor of order `n` serves both the predictor and the corrector. Every buffer is
//! sized at construction: a solve allocates nothing.

use super::dense::{
    axpy, cholesky_lower, cholesky_lower_solve, dot, norm2, norm_inf, rank_one_lower,
};
use crate::ocp::constraint::{ConstraintRows, GroupKind};

/// Why the dense method stopped without a solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IpmError {
    /// The iteration limit was reached.
    MaxIterations,
    /// A non-finite value or a reduced system that is not positive definite.
    Numerical,
}

/// What a solve gave (the solution itself stays in the solver: [`DenseConeIpm::step`] etc.).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IpmInfo {
    /// Interior-point iterations.
    pub iterations: u32,
    /// The objective at the solution.
    pub objective: f64,
}

/// Relative tolerance on the residuals and the duality gap (Clarabel's default, 1e-8).
const TOL: f64 = 1e-8;
/// Iteration limit.
const MAX_ITER: u32 = 50;
/// Iteration limit of a re-solve from the last solution ([`DenseConeIpm::resolve`]) before it
/// gives up for a warm-started solve.
const RESOLVE_ITER: u32 = 4;
/// Fraction of the distance to the boundary that a step goes.
const STEP_FRACTION: f64 = 0.99;
/// Centring in proportion to the cones' distance from the central path. Mehrotra's
/// `sigma = (gap_aff / gap)^3` alone falls to 1e-9 near the solution and the cones' iterates
/// drift off the path: the duality gap still converges but the step only as its square root
/// (the closed-form projections of the tests were off by 2e-5 at a gap of 5e-9). With
/// `sigma >= 0.1 * off-centre` they agree with Clarabel to 1e-6 in 10 iterations on the MPC's
/// problem (a fixed floor of 0.05 needed 11). Since the convergence test also measures the
/// cones' complementarity ([`CONE_GAP`]) accuracy no longer depends on it, but warm starts do:
/// without it, 18 of 2200 warm-started MPC QPs with `speed <= 1.5` stalled and were repeated
/// cold (none with it), although `speed <= 1.95` took one iteration less.
const CENTRING: f64 = 0.1;

/// How far inside its cone a warm start's `s` and `z` begin. Measured on the MPC's speed
/// limit (`cycle-latency --speed-limit 1.95`, median iterations per QP): 9 at 1e-2, 8 at 3e-3,
/// 7 from 1e-3 to 1e-4, against 10 from the cold start.
const WARM_MARGIN: f64 = 1e-3;
/// The cones' complementarity beyond the gap, `sum_k ||s_k0 z_k1 + z_k0 s_k1||`, must be below
/// this many times the gap's tolerance ([`DenseConeIpm::converged`]). Measured: at 1 the
/// warm-started MPC's QPs stall on it (22 cold restarts in 2200 cycles); from 100 up (and with
/// no such test) a warm start misses the 1e-6 agreement with Clarabel in the windowed case of
/// the tests (step off by 1.2e-6 relative without it); 10 has neither.
const CONE_GAP: f64 = 10.0;

/// The rows of a group: its linear rows, or one cone of dimension `cone_dim`.
fn group_rows(kind: GroupKind, cone_dim: usize) -> usize {
    match kind {
        GroupKind::Linear { count, .. } => count,
        GroupKind::Cone { .. } => cone_dim,
    }
}

/// A constraint row of the current solve: its group's rows start at `first` in the row space.
#[derive(Clone, Copy, Debug)]
struct Block {
    /// Linear row (its index in [`ConstraintRows::linear`]) or cone (its index).
    kind: GroupKind,
    /// The knots the rows depend on, `0..len`.
    len: usize,
    /// The slack and its scale.
    slack: Option<usize>,
    /// First row in the row space (after the box and slack rows).
    first: usize,
    /// Group index.
    group: usize,
}

/// The solver, its iterates and its work space, sized for every group of one
/// [`ConstraintRows`].
pub struct DenseConeIpm {
    n: usize,
    slacks: usize,
    cone_dim: usize,
    blocks: Vec<Block>,
    /// The groups of the last converged solve's problem, in its order (empty: none to
    /// resolve from).
    solved_groups: Vec<usize>,
    /// Rows: `n` upper box, `n` lower box, `slacks` slack signs, the active linear rows, then
    /// the active cones (`cone_dim` each).
    nonneg: usize,
    rows: usize,
    /// Primal `x = [d; e^]`, slack `s` and dual `z` of the conic form `G x + s = h`.
    x: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
    h: Vec<f64>,
    q: Vec<f64>,
    /// Residuals, directions and scratch.
    rx: Vec<f64>,
    rz: Vec<f64>,
    dx: Vec<f64>,
    dz: Vec<f64>,
    ds: Vec<f64>,
    dz_aff: Vec<f64>,
    ds_aff: Vec<f64>,
    lambda: Vec<f64>,
    comp: Vec<f64>,
    y: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
    /// Nesterov-Todd scaling: `W^-2` diagonal of the nonnegative rows; per cone `w` and `eta`.
    nn_inv2: Vec<f64>,
    s_inv: Vec<f64>,
    w: Vec<f64>,
    eta: Vec<f64>,
    /// `Z^T Z` per active cone, `n x n` row-major (the `len x len` leading block used).
    ztz: Vec<f64>,
    /// The reduced matrix and its Cholesky factor (lower, row-major), `n x n`.
    kmat: Vec<f64>,
    /// The factor's inverse diagonal.
    kinv: Vec<f64>,
    /// Per slack: its column of the `d`-`e` coupling, `n`, and its diagonal.
    cde: Vec<f64>,
    dee: Vec<f64>,
    /// Slack scales `sigma_j` and penalties `rho_j` (scaled).
    scales: Vec<f64>,
    penalties: Vec<f64>,
    /// The last solution's duals in a layout that does not depend on which groups were in the
    /// problem: the box and slack rows, then each group's rows at [`DenseConeIpm::slot`].
    warm_z: Vec<f64>,
    /// Where each group's rows start in `warm_z`.
    slot: Vec<usize>,
    /// Per group: whether `warm_z` holds its duals from the last solve.
    warm_group: Vec<bool>,
    /// Whether the next solve starts from the last one ([`DenseConeIpm::solve`]).
    warm: bool,
    /// Warm starts that failed and were repeated from the cold start.
    warm_failures: u64,
}

impl DenseConeIpm {
    /// Work space for the groups of `rows`, with each slack's scale and scaled penalty.
    pub fn new(rows: &ConstraintRows, scales: &[f64], penalties: &[f64]) -> Self {
        let n = rows.knots();
        let slacks = rows.slacks();
        let cone_dim = rows.cone_dim();
        let rows_max = 2 * n + slacks + rows.linear_rows() + rows.cones() * cone_dim;
        let vars = n + slacks;
        let v = |len: usize| vec![0.0; len];
        let mut slot = Vec::with_capacity(rows.groups().len());
        let mut at = 2 * n + slacks;
        for g in rows.groups() {
            slot.push(at);
            at += group_rows(g.kind, cone_dim);
        }
        Self {
            n,
            slacks,
            cone_dim,
            blocks: Vec::with_capacity(rows.groups().len()),
            solved_groups: Vec::with_capacity(rows.groups().len()),
            nonneg: 0,
            rows: 0,
            x: v(vars),
            s: v(rows_max),
            z: v(rows_max),
            h: v(rows_max),
            q: v(vars),
            rx: v(vars),
            rz: v(rows_max),
            dx: v(vars),
            dz: v(rows_max),
            ds: v(rows_max),
            dz_aff: v(rows_max),
            ds_aff: v(rows_max),
            lambda: v(rows_max),
            comp: v(rows_max),
            y: v(rows_max),
            t1: v(rows_max.max(vars)),
            t2: v(rows_max.max(vars)),
            nn_inv2: v(rows_max),
            s_inv: v(rows_max),
            w: v(rows.cones() * cone_dim),
            eta: v(rows.cones()),
            ztz: v(rows.cones() * n * n),
            kmat: v(n * n),
            kinv: v(n),
            cde: v(slacks * n),
            dee: v(slacks),
            scales: scales.to_vec(),
            penalties: penalties.to_vec(),
            warm_z: v(at),
            warm_group: vec![false; slot.len()],
            slot,
            warm: false,
            warm_failures: 0,
        }
    }

    /// Warm starts that failed (the solve was repeated from the cold start), since
    /// construction.
    pub fn warm_failures(&self) -> u64 {
        self.warm_failures
    }

    /// The next solve starts cold (from CVXOPT's initial point) instead of from the last
    /// solution's duals: after a plant restart, or to compare the two. Allocates nothing.
    pub fn forget(&mut self) {
        self.warm = false;
        self.solved_groups.clear();
    }

    /// The step `d` of the last solve.
    pub fn step(&self) -> &[f64] {
        &self.x[..self.n]
    }

    /// The scaled slacks `e^` of the last solve.
    pub fn scaled_slacks(&self) -> &[f64] {
        &self.x[self.n..]
    }

    /// The dual of group `g` in the last solve: its cone's first component, or the sum over
    /// its linear rows; 0 for a group outside its window.
    pub fn dual_of(&self, g: usize) -> f64 {
        let Some(b) = self.blocks.iter().find(|b| b.group == g) else {
            return 0.0;
        };
        match b.kind {
            GroupKind::Linear { count, .. } => self.z[b.first..b.first + count].iter().sum(),
            GroupKind::Cone { .. } => self.z[b.first],
        }
    }

    /// Solves the QP with Hessian `hess` (row-major `n x n`), gradient `g`, box `[lo, hi]` and
    /// the groups of `rows` that can bind (inside their windows and not provably slack over the
    /// whole box: [`ConstraintRows::never_active`]); the others leave the problem. After a
    /// solve that converged, the next starts from its duals (moved inside the cones);
    /// if that fails, it is repeated from CVXOPT's cold start (counted in
    /// [`DenseConeIpm::warm_failures`]). Either start meets the same convergence test.
    pub fn solve(
        &mut self,
        hess: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        rows: &ConstraintRows,
    ) -> Result<IpmInfo, IpmError> {
        self.set_up(g, lo, hi, rows);
        self.solve_set_up(hess, rows)
    }

    /// [`DenseConeIpm::solve`] once the problem is set up.
    fn solve_set_up(&mut self, hess: &[f64], rows: &ConstraintRows) -> Result<IpmInfo, IpmError> {
        if self.warm {
            self.warm_point(rows);
            if let Ok(info) = self.iterate(hess, rows, MAX_ITER) {
                self.keep_duals();
                return Ok(info);
            }
            self.warm_failures += 1;
        }
        self.initial_point(hess, rows)?;
        let info = self.iterate(hess, rows, MAX_ITER);
        if info.is_ok() {
            self.keep_duals();
        } else {
            self.warm = false;
            self.solved_groups.clear();
        }
        info
    }

    /// Solves the last converged problem again after its data moved: the gradient `g` and the
    /// rows' constants, with the same Hessian, box, rows' coefficients and groups (a split
    /// iteration's feedback after the preparation's solve, [`ConstraintRows::embed`]). Where
    /// every group is linear rows it starts from the last solution itself, not from its duals
    /// moved inside the cone: the first Newton step from there is the solution's first-order
    /// sensitivity to the data, and a small change converges in a few iterations or none.
    /// Anything else (cones, which stall when started on their boundary; no converged solve
    /// to start from; another set of groups that can bind; no convergence within
    /// `RESOLVE_ITER`) is a [`DenseConeIpm::solve`], warm-started from the last duals.
    /// Allocates nothing.
    pub fn resolve(
        &mut self,
        hess: &[f64],
        g: &[f64],
        lo: &[f64],
        hi: &[f64],
        rows: &ConstraintRows,
    ) -> Result<IpmInfo, IpmError> {
        let resumable = !self.solved_groups.is_empty();
        self.set_up(g, lo, hi, rows);
        let same = resumable
            && self.blocks.len() == self.solved_groups.len()
            && self
                .blocks
                .iter()
                .zip(&self.solved_groups)
                .all(|(b, g)| b.group == *g);
        if same && self.cones() == 0 {
            if let Ok(info) = self.iterate(hess, rows, RESOLVE_ITER) {
                self.keep_duals();
                return Ok(info);
            }
        }
        self.solve_set_up(hess, rows)
    }

    /// Mehrotra's predictor-corrector iterations from the current point, at most `limit`.
    fn iterate(
        &mut self,
        hess: &[f64],
        rows: &ConstraintRows,
        limit: u32,
    ) -> Result<IpmInfo, IpmError> {
        let mut gap = self.residuals(hess, rows);
        for iteration in 0..limit {
            if !gap.is_finite() {
                return Err(IpmError::Numerical);
            }
            // The residuals shrink by `1 - alpha` per step (the Newton systems are linear in
            // them); a claim of convergence (with the linear part of the objective for its
            // scale) is checked on freshly computed residuals and the objective.
            if self.converged(gap, dot(&self.q, &self.x)) {
                gap = self.residuals(hess, rows);
                let objective = self.objective(hess);
                if !objective.is_finite() {
                    return Err(IpmError::Numerical);
                }
                if self.converged(gap, objective) {
                    return Ok(IpmInfo {
                        iterations: iteration,
                        objective,
                    });
                }
            }
            self.scale();
            self.factor(hess, rows)?;
            let mu = gap / self.degree() as f64;
            // Predictor: the affine direction, `d_s = -lambda o lambda`.
            self.complementarity(0.0, false);
            self.direction(rows);
            let alpha_aff = self.max_step().min(1.0);
            let gap_aff = self.gap_after(alpha_aff);
            std::mem::swap(&mut self.ds, &mut self.ds_aff);
            std::mem::swap(&mut self.dz, &mut self.dz_aff);
            let mehrotra = (gap_aff / gap).clamp(0.0, 1.0).powi(3);
            let sigma = mehrotra.max(CENTRING * self.off_centre());
            // Corrector: `d_s = -lambda o lambda - (W^-1 ds_a) o (W dz_a) + sigma mu e`.
            self.complementarity(sigma * mu, true);
            self.direction(rows);

            let alpha = (STEP_FRACTION * self.max_step()).min(1.0);
            gap = self.take_step(alpha);
        }
        Err(IpmError::MaxIterations)
    }

    /// The problem's data and the rows of the groups inside their windows.
    fn set_up(&mut self, g: &[f64], lo: &[f64], hi: &[f64], rows: &ConstraintRows) {
        let n = self.n;
        self.blocks.clear();
        let mut first = 2 * n + self.slacks;
        // Linear rows first (the nonnegative orthant), then the cones.
        for cones in [false, true] {
            for (group, gr) in rows.groups().iter().enumerate() {
                let is_cone = matches!(gr.kind, GroupKind::Cone { .. });
                // A group that holds over the whole box cannot bind: leaving it out is exact.
                if is_cone != cones || rows.never_active(group, lo, hi) {
                    continue;
                }
                let count = group_rows(gr.kind, self.cone_dim);
                self.blocks.push(Block {
                    kind: gr.kind,
                    len: (gr.node + 1).min(n),
                    slack: gr.slack,
                    first,
                    group,
                });
                first += count;
            }
            if !cones {
                self.nonneg = first;
            }
        }
        self.rows = first;
        self.h[..n].copy_from_slice(hi);
        for (h, l) in self.h[n..2 * n].iter_mut().zip(lo) {
            *h = -l;
        }
        self.h[2 * n..2 * n + self.slacks].fill(0.0);
        let z = self.cone_dim - 1;
        let mut cone = 0;
        for b in &self.blocks {
            match b.kind {
                GroupKind::Linear { first, count } => {
                    for r in 0..count {
                        self.h[b.first + r] = rows.linear(first + r).1;
                    }
                }
                GroupKind::Cone { index } => {
                    let (_, beta, zc, zs) = rows.cone(index);
                    self.h[b.first] = beta;
                    self.h[b.first + 1..b.first + 1 + z].copy_from_slice(zc);
                    // `Z^T Z` on the knots the rows depend on (lower triangle).
                    let ztz = &mut self.ztz[cone * n * n..(cone + 1) * n * n];
                    ztz.fill(0.0);
                    for i in 0..z {
                        let row = &zs[i * n..i * n + b.len];
                        rank_one_lower(ztz, n, 1.0, row);
                    }
                    cone += 1;
                }
            }
        }
        self.q[..n].copy_from_slice(g);
        self.q[n..].copy_from_slice(&self.penalties);
    }

    /// Active cones.
    fn cones(&self) -> usize {
        (self.rows - self.nonneg) / self.cone_dim
    }

    /// The degree of the cone: one per nonnegative row and per second-order cone.
    fn degree(&self) -> usize {
        self.nonneg + self.cones()
    }

    /// `out = G x` (rows).
    fn g_mul(&self, x: &[f64], out: &mut [f64], rows: &ConstraintRows) {
        let n = self.n;
        let (d, e) = x.split_at(n);
        out[..n].copy_from_slice(d);
        for (o, v) in out[n..2 * n].iter_mut().zip(d) {
            *o = -v;
        }
        for (o, v) in out[2 * n..2 * n + self.slacks].iter_mut().zip(e) {
            *o = -v;
        }
        let z = self.cone_dim - 1;
        for b in &self.blocks {
            let se = b.slack.map_or(0.0, |j| self.scales[j] * e[j]);
            match b.kind {
                GroupKind::Linear { first, count } => {
                    for r in 0..count {
                        out[b.first + r] = dot(&rows.linear(first + r).0[..b.len], d) - se;
                    }
                }
                GroupKind::Cone { index } => {
                    let (s, _, _, zs) = rows.cone(index);
                    out[b.first] = dot(&s[..b.len], d) - se;
                    for i in 0..z {
                        out[b.first + 1 + i] = -dot(&zs[i * n..i * n + b.len], d);
                    }
                }
            }
        }
    }

    /// `out = G^T z` (variables).
    fn gt_mul(&self, zv: &[f64], out: &mut [f64], rows: &ConstraintRows) {
        let n = self.n;
        let (od, oe) = out.split_at_mut(n);
        for i in 0..n {
            od[i] = zv[i] - zv[n + i];
        }
        for (o, v) in oe.iter_mut().zip(&zv[2 * n..2 * n + self.slacks]) {
            *o = -v;
        }
        let z = self.cone_dim - 1;
        for b in &self.blocks {
            let mut se = 0.0;
            match b.kind {
                GroupKind::Linear { first, count } => {
                    for r in 0..count {
                        let zr = zv[b.first + r];
                        axpy(zr, &rows.linear(first + r).0[..b.len], od);
                        se += zr;
                    }
                }
                GroupKind::Cone { index } => {
                    let (s, _, _, zs) = rows.cone(index);
                    axpy(zv[b.first], &s[..b.len], od);
                    for i in 0..z {
                        axpy(-zv[b.first + 1 + i], &zs[i * n..i * n + b.len], od);
                    }
                    se = zv[b.first];
                }
            }
            if let Some(j) = b.slack {
                oe[j] -= self.scales[j] * se;
            }
        }
    }

    /// `1/2 d^T H d + g^T d + rho^T e^`.
    fn objective(&self, hess: &[f64]) -> f64 {
        let n = self.n;
        let d = &self.x[..n];
        let mut quad = 0.0;
        for i in 0..n {
            quad += d[i] * dot(&hess[i * n..(i + 1) * n], d);
        }
        0.5 * quad + dot(&self.q, &self.x)
    }

    /// The residuals `rx = P x + q + G^T z`, `rz = G x + s - h`; returns the gap `s^T z`.
    fn residuals(&mut self, hess: &[f64], rows: &ConstraintRows) -> f64 {
        let (n, m) = (self.n, self.rows);
        let mut gtz = std::mem::take(&mut self.t1);
        self.gt_mul(&self.z, &mut gtz, rows);
        for i in 0..self.x.len() {
            let hx = if i < n {
                dot(&hess[i * n..(i + 1) * n], &self.x[..n])
            } else {
                0.0
            };
            self.rx[i] = hx + self.q[i] + gtz[i];
        }
        self.t1 = gtz;
        let mut gx = std::mem::take(&mut self.t2);
        self.g_mul(&self.x, &mut gx, rows);
        for i in 0..m {
            self.rz[i] = gx[i] + self.s[i] - self.h[i];
        }
        self.t2 = gx;
        dot(&self.s[..m], &self.z[..m])
    }

    /// Residuals and gap small relative to the data (the gap relative to `objective`).
    ///
    /// On a second-order cone a small `s^T z` does not make `s o z` small: `s o z`'s vector
    /// part `s0 z1 + z0 s1` can be of the order of `sqrt(s^T z)` when `s` and `z` are near the
    /// boundary but not opposite, and then the solution is only as accurate. So that part is
    /// tested too, against [`CONE_GAP`] times the gap's tolerance.
    fn converged(&self, gap: f64, objective: f64) -> bool {
        let m = self.rows;
        let feas = norm_inf(&self.rz[..m]) <= TOL * (1.0 + norm_inf(&self.h[..m]));
        let dual = norm_inf(&self.rx) <= TOL * (1.0 + norm_inf(&self.q));
        let gap_tol = TOL * (1.0 + objective.abs());
        feas && dual && gap <= gap_tol && self.cone_complementarity() <= CONE_GAP * gap_tol
    }

    /// `sum_k ||s0 z1 + z0 s1||` over the cones: what `s^T z` leaves out of `s o z`.
    fn cone_complementarity(&self) -> f64 {
        let p = self.cone_dim;
        let (s, z) = (
            &self.s[self.nonneg..self.rows],
            &self.z[self.nonneg..self.rows],
        );
        s.chunks_exact(p)
            .zip(z.chunks_exact(p))
            .map(|(s, z)| {
                let v: f64 = (1..p).map(|i| (s[0] * z[i] + z[0] * s[i]).powi(2)).sum();
                v.sqrt()
            })
            .sum()
    }

    /// The Nesterov-Todd scaling at `(s, z)` and `lambda = W z`.
    fn scale(&mut self) {
        for i in 0..self.nonneg {
            self.s_inv[i] = 1.0 / self.s[i];
            self.nn_inv2[i] = self.z[i] * self.s_inv[i];
            self.lambda[i] = (self.s[i] * self.z[i]).sqrt();
        }
        let p = self.cone_dim;
        for k in 0..self.cones() {
            let at = self.nonneg + k * p;
            let (s, z) = (&self.s[at..at + p], &self.z[at..at + p]);
            let eta = nt_scaling(s, z, &mut self.w[k * p..(k + 1) * p]);
            self.eta[k] = eta;
            let w = &self.w[k * p..(k + 1) * p];
            soc_w_mul(w, eta, z, &mut self.lambda[at..at + p]);
        }
    }

    /// The identity scaling (for the initial point).
    fn unit_scale(&mut self) {
        self.nn_inv2[..self.nonneg].fill(1.0);
        self.s_inv[..self.nonneg].fill(1.0);
        self.lambda[..self.nonneg].fill(1.0);
        let p = self.cone_dim;
        for k in 0..self.cones() {
            let w = &mut self.w[k * p..(k + 1) * p];
            w.fill(0.0);
            w[0] = 1.0;
            self.eta[k] = 1.0;
            let at = self.nonneg + k * p;
            self.lambda[at..at + p].fill(0.0);
            self.lambda[at] = 1.0;
        }
    }

    /// Forms the reduced matrix `H + G^T W^-2 G` on the knots (the slacks eliminated) and
    /// factors it.
    fn factor(&mut self, hess: &[f64], rows: &ConstraintRows) -> Result<(), IpmError> {
        let n = self.n;
        let k = &mut self.kmat;
        for i in 0..n {
            k[i * n..i * n + i + 1].copy_from_slice(&hess[i * n..i * n + i + 1]);
            k[i * n + i] += self.nn_inv2[i] + self.nn_inv2[n + i];
        }
        for j in 0..self.slacks {
            self.dee[j] = self.nn_inv2[2 * n + j];
        }
        let (p, z) = (self.cone_dim, self.cone_dim - 1);
        let mut cone = 0;
        for b in &self.blocks {
            let len = b.len;
            let sigma = b.slack.map_or(0.0, |j| self.scales[j]);
            let col = match b.slack {
                Some(j) => &mut self.cde[j * n..j * n + len],
                None => &mut self.t2[..len],
            };
            col.fill(0.0);
            match b.kind {
                GroupKind::Linear { first, count } => {
                    for r in 0..count {
                        let wr = self.nn_inv2[b.first + r];
                        let a = &rows.linear(first + r).0[..len];
                        rank_one_lower(k, n, wr, a);
                        if let Some(j) = b.slack {
                            axpy(-sigma * wr, a, col);
                            self.dee[j] += sigma * sigma * wr;
                        }
                    }
                    if let Some(j) = b.slack {
                        rank_one_lower(k, n, -1.0 / self.dee[j], col);
                    }
                }
                GroupKind::Cone { index } => {
                    let (s, _, _, zs) = rows.cone(index);
                    let s = &s[..len];
                    let w = &self.w[cone * p..(cone + 1) * p];
                    let inv = 1.0 / (self.eta[cone] * self.eta[cone]);
                    // v = G^T J w on the knots: w0 s + sum_i w1_i Z_i.
                    let v = &mut self.t1[..len];
                    for (v, s) in v.iter_mut().zip(s) {
                        *v = w[0] * s;
                    }
                    for i in 0..z {
                        axpy(w[1 + i], &zs[i * n..i * n + len], v);
                    }
                    let mut schur = 0.0;
                    if let Some(j) = b.slack {
                        let ve = -sigma * w[0];
                        axpy(2.0 * inv * ve, v, col);
                        axpy(inv * sigma, s, col);
                        self.dee[j] += inv * (2.0 * ve * ve - sigma * sigma);
                        schur = -1.0 / self.dee[j];
                    }
                    // K += inv (2 v v^T - s s^T + Z^T Z) - c c^T / D, in one pass.
                    let ztz = &self.ztz[cone * n * n..(cone + 1) * n * n];
                    for i in 0..len {
                        let (a, bs, c) = (2.0 * inv * v[i], -inv * s[i], schur * col[i]);
                        let row = &mut k[i * n..i * n + i + 1];
                        let zr = &ztz[i * n..i * n + i + 1];
                        for ((((kk, zz), vj), sj), cj) in
                            row.iter_mut().zip(zr).zip(&*v).zip(s).zip(&*col)
                        {
                            *kk += a * vj + bs * sj + inv * zz + c * cj;
                        }
                    }
                    cone += 1;
                }
            }
        }
        cholesky_lower(k, n, &mut self.kinv).ok_or(IpmError::Numerical)
    }

    /// How far the cones are from the central path: the largest `||(l o l)_1|| / (l o l)_0`
    /// (0 on it, below 1 inside the cone).
    fn off_centre(&self) -> f64 {
        let p = self.cone_dim;
        let mut worst = 0.0f64;
        for k in 0..self.cones() {
            let l = &self.lambda[self.nonneg + k * p..self.nonneg + (k + 1) * p];
            // l o l = (||l||^2, 2 l0 l1).
            worst = worst.max(2.0 * l[0] * norm2(&l[1..]) / dot(l, l));
        }
        worst
    }

    /// `comp = -lambda o lambda + target e`, less `(W^-1 ds_a) o (W dz_a)` when `corrector`.
    fn complementarity(&mut self, target: f64, corrector: bool) {
        let m0 = self.nonneg;
        for i in 0..m0 {
            let mut c = -self.lambda[i] * self.lambda[i] + target;
            if corrector {
                // (W^-1 ds) o (W dz) = ds dz on the orthant.
                c -= self.ds_aff[i] * self.dz_aff[i];
            }
            self.comp[i] = c;
        }
        let p = self.cone_dim;
        for k in 0..self.cones() {
            let at = m0 + k * p;
            let lam = &self.lambda[at..at + p];
            let comp = &mut self.comp[at..at + p];
            jordan_product(lam, lam, comp);
            for c in comp.iter_mut() {
                *c = -*c;
            }
            comp[0] += target;
            if corrector {
                let (w, eta) = (&self.w[k * p..(k + 1) * p], self.eta[k]);
                let (a, b) = (&mut self.t1[..p], &mut self.t2[..p]);
                soc_w_inv_mul(w, eta, &self.ds_aff[at..at + p], a);
                soc_w_mul(w, eta, &self.dz_aff[at..at + p], b);
                let (a0, b0) = (a[0], b[0]);
                comp[0] -= dot(a, b);
                for i in 1..p {
                    comp[i] -= a0 * b[i] + b0 * a[i];
                }
            }
        }
    }

    /// The Newton direction `(dx, ds, dz)` for the right-hand sides `-rx`, `-rz` and the
    /// complementarity `comp`, with the current scaling and factor.
    fn direction(&mut self, rows: &ConstraintRows) {
        let (n, m0, m) = (self.n, self.nonneg, self.rows);
        let p = self.cone_dim;
        // y = W^-2 b_z - W^-1 (lambda \ comp), with b_z = -rz.
        for i in 0..m0 {
            // W^-1 (lambda \ c) = c / s on the orthant.
            self.y[i] = -self.nn_inv2[i] * self.rz[i] - self.comp[i] * self.s_inv[i];
        }
        for k in 0..self.cones() {
            let at = m0 + k * p;
            let (w, eta) = (&self.w[k * p..(k + 1) * p], self.eta[k]);
            let (a, b) = (&mut self.t1[..p], &mut self.t2[..p]);
            jordan_divide(&self.lambda[at..at + p], &self.comp[at..at + p], a);
            soc_w_inv_mul(w, eta, a, b);
            soc_w_inv2_mul(w, eta, &self.rz[at..at + p], a);
            for i in 0..p {
                self.y[at + i] = -a[i] - b[i];
            }
        }
        // r = b_x + G^T y, with b_x = -rx.
        let mut r = std::mem::take(&mut self.dx);
        self.gt_mul(&self.y, &mut r, rows);
        for (ri, rx) in r.iter_mut().zip(&self.rx) {
            *ri -= rx;
        }
        // Eliminate the slacks, solve on the knots, back-substitute.
        let (rd, re) = r.split_at_mut(n);
        for b in &self.blocks {
            if let Some(j) = b.slack {
                axpy(-re[j] / self.dee[j], &self.cde[j * n..j * n + b.len], rd);
            }
        }
        cholesky_lower_solve(&self.kmat, &self.kinv, n, rd);
        for j in 0..self.slacks {
            re[j] /= self.dee[j];
        }
        for b in &self.blocks {
            if let Some(j) = b.slack {
                re[j] -= dot(&self.cde[j * n..j * n + b.len], rd) / self.dee[j];
            }
        }
        self.dx = r;
        // dz = W^-2 G dx - y, ds = b_z - G dx.
        let mut gdx = std::mem::take(&mut self.ds);
        self.g_mul(&self.dx, &mut gdx, rows);
        for i in 0..m0 {
            self.dz[i] = self.nn_inv2[i] * gdx[i] - self.y[i];
        }
        for k in 0..self.cones() {
            let at = m0 + k * p;
            let (w, eta) = (&self.w[k * p..(k + 1) * p], self.eta[k]);
            soc_w_inv2_mul(w, eta, &gdx[at..at + p], &mut self.dz[at..at + p]);
            for i in at..at + p {
                self.dz[i] -= self.y[i];
            }
        }
        for i in 0..m {
            gdx[i] = -self.rz[i] - gdx[i];
        }
        self.ds = gdx;
    }

    /// The largest step in `(0, inf)` that keeps `s + a ds` and `z + a dz` in the cone.
    fn max_step(&self) -> f64 {
        let m0 = self.nonneg;
        let mut alpha = f64::INFINITY;
        for i in 0..m0 {
            for (v, dv) in [(self.s[i], self.ds[i]), (self.z[i], self.dz[i])] {
                if dv < 0.0 {
                    alpha = alpha.min(-v / dv);
                }
            }
        }
        let p = self.cone_dim;
        for k in 0..self.cones() {
            let r = m0 + k * p..m0 + (k + 1) * p;
            alpha = alpha.min(soc_step(&self.s[r.clone()], &self.ds[r.clone()]));
            alpha = alpha.min(soc_step(&self.z[r.clone()], &self.dz[r]));
        }
        alpha
    }

    /// `(s + a ds)^T (z + a dz)`.
    fn gap_after(&self, a: f64) -> f64 {
        (0..self.rows)
            .map(|i| (self.s[i] + a * self.ds[i]) * (self.z[i] + a * self.dz[i]))
            .sum()
    }

    /// Steps by `alpha`, scales the residuals by `1 - alpha`; returns the new gap.
    fn take_step(&mut self, alpha: f64) -> f64 {
        axpy(alpha, &self.dx, &mut self.x);
        let m = self.rows;
        axpy(alpha, &self.ds[..m], &mut self.s[..m]);
        axpy(alpha, &self.dz[..m], &mut self.z[..m]);
        for r in self.rx.iter_mut().chain(&mut self.rz[..m]) {
            *r *= 1.0 - alpha;
        }
        dot(&self.s[..m], &self.z[..m])
    }

    /// A warm start: the step `d = 0` (the plan the last step updated), the last scaled
    /// slacks, `s = h - G x` (no primal residual) and the last duals, both moved at least
    /// [`WARM_MARGIN`] inside their cones. A group that was not in the last problem starts at
    /// the cone's centre scaled by the margin. Consecutive MPC cycles differ by one re-timing
    /// and one measurement, so the last duals are close to the new ones; the margin keeps the
    /// start away from the boundary, where an interior point stalls.
    fn warm_point(&mut self, rows: &ConstraintRows) {
        let (n, m, p) = (self.n, self.rows, self.cone_dim);
        self.x[..n].fill(0.0);
        for e in &mut self.x[n..] {
            *e = e.max(0.0);
        }
        let mut gx = std::mem::take(&mut self.t2);
        self.g_mul(&self.x, &mut gx, rows);
        for i in 0..m {
            self.s[i] = self.h[i] - gx[i];
        }
        self.t2 = gx;
        let head = 2 * n + self.slacks;
        self.z[..head].copy_from_slice(&self.warm_z[..head]);
        for b in &self.blocks {
            let count = group_rows(b.kind, p);
            let z = &mut self.z[b.first..b.first + count];
            if self.warm_group[b.group] {
                let at = self.slot[b.group];
                z.copy_from_slice(&self.warm_z[at..at + count]);
            } else {
                z.fill(0.0);
            }
        }
        for v in [&mut self.s, &mut self.z] {
            for x in &mut v[..self.nonneg] {
                *x = x.max(WARM_MARGIN);
            }
            for c in v[self.nonneg..m].chunks_exact_mut(p) {
                c[0] = c[0].max(norm2(&c[1..]) + WARM_MARGIN);
            }
        }
    }

    /// Keeps the solution's duals for the next solve's warm start, and its groups for a
    /// re-solve from it.
    fn keep_duals(&mut self) {
        self.solved_groups.clear();
        self.solved_groups
            .extend(self.blocks.iter().map(|b| b.group));
        let head = 2 * self.n + self.slacks;
        self.warm_z[..head].copy_from_slice(&self.z[..head]);
        self.warm_group.fill(false);
        for b in &self.blocks {
            let count = group_rows(b.kind, self.cone_dim);
            let at = self.slot[b.group];
            self.warm_z[at..at + count].copy_from_slice(&self.z[b.first..b.first + count]);
            self.warm_group[b.group] = true;
        }
        self.warm = true;
    }

    /// CVXOPT's initial point: the least-squares point of the KKT system with `W = I`, then
    /// `s` and `z` shifted into the cone's interior.
    fn initial_point(&mut self, hess: &[f64], rows: &ConstraintRows) -> Result<(), IpmError> {
        let m = self.rows;
        self.x.fill(0.0);
        self.s[..m].fill(0.0);
        self.z[..m].fill(0.0);
        self.unit_scale();
        self.factor(hess, rows)?;
        // b_x = -q, b_z = h: rx = q, rz = -h.
        self.rx.copy_from_slice(&self.q);
        for i in 0..m {
            self.rz[i] = -self.h[i];
        }
        self.comp[..m].fill(0.0);
        self.direction(rows);
        self.x.copy_from_slice(&self.dx);
        self.s[..m].copy_from_slice(&self.ds[..m]);
        self.z[..m].copy_from_slice(&self.dz[..m]);
        self.shift_into_cone(true);
        self.shift_into_cone(false);
        if self.x.iter().chain(&self.s[..m]).all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(IpmError::Numerical)
        }
    }

    /// Adds `(1 + t) e` to `s` (or `z`) when `t`, the most negative "eigenvalue", is not
    /// negative enough.
    fn shift_into_cone(&mut self, primal: bool) {
        let (m0, m, p) = (self.nonneg, self.rows, self.cone_dim);
        let v = if primal { &mut self.s } else { &mut self.z };
        let mut t = f64::NEG_INFINITY;
        for x in &v[..m0] {
            t = t.max(-x);
        }
        for k in 0..(m - m0) / p {
            let c = &v[m0 + k * p..m0 + (k + 1) * p];
            t = t.max(norm2(&c[1..]) - c[0]);
        }
        if t >= -1e-8 {
            let add = 1.0 + t;
            for x in &mut v[..m0] {
                *x += add;
            }
            for k in 0..(m - m0) / p {
                v[m0 + k * p] += add;
            }
        }
    }
}

/// The Nesterov-Todd scaling point of a second-order cone at interior `(s, z)`: writes the
/// normalised `w` (`w^T J w = 1`) and returns `eta`, so that
/// `W = eta [w0, w1^T; w1, I + w1 w1^T / (1 + w0)]` maps `z` to `W^-1 s`.
fn nt_scaling(s: &[f64], z: &[f64], w: &mut [f64]) -> f64 {
    let sn = soc_residual(s).max(f64::MIN_POSITIVE).sqrt();
    let zn = soc_residual(z).max(f64::MIN_POSITIVE).sqrt();
    let sz = dot(s, z) / (sn * zn);
    let gamma = ((1.0 + sz) / 2.0).sqrt();
    w[0] = (s[0] / sn + z[0] / zn) / (2.0 * gamma);
    for i in 1..s.len() {
        w[i] = (s[i] / sn - z[i] / zn) / (2.0 * gamma);
    }
    (sn / zn).sqrt()
}

/// `x0^2 - ||x1||^2`.
fn soc_residual(x: &[f64]) -> f64 {
    x[0] * x[0] - dot(&x[1..], &x[1..])
}

/// `out = W v`.
fn soc_w_mul(w: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let w1v1 = dot(&w[1..], &v[1..]);
    out[0] = eta * (w[0] * v[0] + w1v1);
    let c = v[0] + w1v1 / (1.0 + w[0]);
    for i in 1..v.len() {
        out[i] = eta * (v[i] + c * w[i]);
    }
}

/// `out = W^-1 v`.
fn soc_w_inv_mul(w: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let w1v1 = dot(&w[1..], &v[1..]);
    out[0] = (w[0] * v[0] - w1v1) / eta;
    let c = -v[0] + w1v1 / (1.0 + w[0]);
    for i in 1..v.len() {
        out[i] = (v[i] + c * w[i]) / eta;
    }
}

/// `out = W^-2 v = eta^-2 (2 u u^T - J) v` with `u = J w`.
fn soc_w_inv2_mul(w: &[f64], eta: f64, v: &[f64], out: &mut [f64]) {
    let uv = w[0] * v[0] - dot(&w[1..], &v[1..]);
    let inv = 1.0 / (eta * eta);
    out[0] = inv * (2.0 * uv * w[0] - v[0]);
    for i in 1..v.len() {
        out[i] = inv * (-2.0 * uv * w[i] + v[i]);
    }
}

/// The Jordan product `x o y = (x^T y, x0 y1 + y0 x1)`.
fn jordan_product(x: &[f64], y: &[f64], out: &mut [f64]) {
    out[0] = dot(x, y);
    for i in 1..x.len() {
        out[i] = x[0] * y[i] + y[0] * x[i];
    }
}

/// `out = lambda \ v`, the solution of `lambda o out = v`.
fn jordan_divide(lambda: &[f64], v: &[f64], out: &mut [f64]) {
    let l1v1 = dot(&lambda[1..], &v[1..]);
    let u0 = (lambda[0] * v[0] - l1v1) / soc_residual(lambda);
    out[0] = u0;
    for i in 1..v.len() {
        out[i] = (v[i] - u0 * lambda[i]) / lambda[0];
    }
}

/// The largest `a > 0` with `x + a d` in the second-order cone (`x` interior).
fn soc_step(x: &[f64], d: &[f64]) -> f64 {
    let a = soc_residual(d);
    let b = 2.0 * (x[0] * d[0] - dot(&x[1..], &d[1..]));
    let c = soc_residual(x).max(0.0);
    let disc = b * b - 4.0 * a * c;
    if (a > 0.0 && b > 0.0) || disc < 0.0 {
        return f64::INFINITY;
    }
    if a == 0.0 {
        return if b >= 0.0 { f64::INFINITY } else { -c / b };
    }
    if c == 0.0 {
        return if a >= 0.0 { f64::INFINITY } else { 0.0 };
    }
    let t = -(b + b.signum() * disc.sqrt());
    let positive = |r: f64| if r > 0.0 { r } else { f64::INFINITY };
    positive(2.0 * c / t).min(positive(t / (2.0 * a)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn interior(seed: u64, p: usize) -> Vec<f64> {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut v: Vec<f64> = (0..p).map(|_| next()).collect();
        v[0] = norm2(&v[1..]) + 0.1 + next().abs();
        v
    }

    /// The Nesterov-Todd point: `W z = W^-1 s` (= lambda), `W W^-1 = I`, `W^-2 W W = I`, and
    /// the Jordan division inverts the product.
    #[test]
    fn the_scaling_maps_z_and_s_to_the_same_point() {
        for seed in 0..20 {
            let p = 2 + (seed as usize % 5);
            let (s, z) = (interior(seed, p), interior(seed + 100, p));
            let mut w = vec![0.0; p];
            let eta = nt_scaling(&s, &z, &mut w);
            assert!((soc_residual(&w) - 1.0).abs() < 1e-12);
            let (mut a, mut b, mut c) = (vec![0.0; p], vec![0.0; p], vec![0.0; p]);
            soc_w_mul(&w, eta, &z, &mut a);
            soc_w_inv_mul(&w, eta, &s, &mut b);
            for i in 0..p {
                assert!((a[i] - b[i]).abs() < 1e-12, "seed {seed}: {a:?} vs {b:?}");
            }
            let v = interior(seed + 200, p);
            soc_w_mul(&w, eta, &v, &mut a);
            soc_w_inv_mul(&w, eta, &a, &mut b);
            soc_w_mul(&w, eta, &a, &mut c);
            soc_w_inv2_mul(&w, eta, &c, &mut a);
            for i in 0..p {
                assert!((b[i] - v[i]).abs() < 1e-12 && (a[i] - v[i]).abs() < 1e-12);
            }
            jordan_product(&s, &v, &mut a);
            jordan_divide(&s, &a, &mut b);
            for i in 0..p {
                assert!((b[i] - v[i]).abs() < 1e-12);
            }
        }
    }

    /// The step to the boundary of the cone lands on it.
    #[test]
    fn the_cone_step_reaches_the_boundary() {
        for seed in 0..20 {
            let p = 2 + (seed as usize % 5);
            let x = interior(seed, p);
            let mut d = interior(seed + 300, p);
            d[0] *= -3.0;
            let a = soc_step(&x, &d);
            let y: Vec<f64> = x.iter().zip(&d).map(|(x, d)| x + a * d).collect();
            assert!(a.is_finite() && a > 0.0);
            assert!(soc_residual(&y).abs() < 1e-10 && y[0] >= -1e-12, "{y:?}");
        }
    }
}
