//! Condensing by backward recursion: the Gauss-Newton Hessian and gradient of problem (26) in
//! the control knots, from one local quadratic model per shooting interval.
//!
//! Shooting interval `a` maps the stacked node states `X_a` (`NX q`) and its two knots
//! `w_a = (u_a, u_{a+1})` to `X_{a+1} = F_a(X_a, w_a)`; the forward pass linearises it,
//! `dX_{a+1} = Phi_a dX_a + Gamma_a dw_a` (block-diagonal: every node moves on its own), and
//! collects the interval's share of the running cost as the quadratic model
//! `1/2 [dX; dw]^T [Qxx Qxw; Qwx Qww] [dX; dw] + [gx; gw]^T [dX; dw]` (half-curvature convention,
//! as the rest of the OCP). With the initial state fixed (`dX_0 = 0`), the condensed problem in
//! the knots follows from the cost-to-go of the states, swept backwards:
//!
//! - `V_N = 0`, `V_a = Qxx_a + Phi_a^T V_{a+1} Phi_a` (`NX q x NX q`, dense: the cost couples the
//!   nodes through the gPC map);
//! - `lambda_N = 0`, `lambda_a = gx_a + Phi_a^T lambda_{a+1}`;
//! - the gradient in `w_a`: `gw_a + Gamma_a^T lambda_{a+1}`;
//! - the diagonal Hessian block: `Qww_a + Gamma_a^T V_{a+1} Gamma_a`;
//! - the block between `w_b` and `w_a`, `b < a`: `Gamma_b^T Phi_{b+1}^T ... Phi_{a-1}^T C_a`
//!   with `C_a = Phi_a^T V_{a+1} Gamma_a + Qxw_a`, one `Phi^T` per step back.
//!
//! - for a split real-time iteration, the block between `w_a` and the initial state (every
//!   node starts from the same `x0`): `C_a` pushed back to `X_0`, summed over the nodes.
//!
//! The cost is `O(N (NX q)^2)` for the `V` sweep and `O(N^2 NX q)` for the off-diagonal blocks,
//! instead of carrying the sensitivities of every state to every knot forwards. Knot `k` belongs
//! to `w_{k-1}` and `w_k`; the blocks are scattered onto the knots at the end.

use crate::model::lanes::{Lanes, LANES};

/// The local quadratic models of all intervals, filled by the forward pass. Node vectors are in
/// packs of [`LANES`] (node `j` in pack `j / LANES`), all state components of a pack together;
/// padding lanes of the cost blocks are zero.
#[derive(Clone, Debug)]
pub struct LocalBlocks<const NX: usize, const NW: usize = 2> {
    intervals: usize,
    nodes: usize,
    packs: usize,
    /// The node states at the end of interval `a` (shooting node `a + 1`) per pack, at
    /// `[a * packs + c]` (padding lanes repeat the last node).
    states: Vec<[Lanes; NX]>,
    /// `Phi_a` per pack at `[a * packs + c]`: `[k][l] = d x_k(end) / d x_l(start)`.
    phi: Vec<[[Lanes; NX]; NX]>,
    /// `Gamma_a` per pack at `[a * packs + c]`: `[k][m] = d x_k(end) / d u_{a+m}`.
    gamma: Vec<[[Lanes; NW]; NX]>,
    /// `Qxx_a` at `[(a * nodes + j) * packs + c]`: `[l][l'] = d^2 / dx_jl dx_j'l'` for the nodes
    /// `j'` of pack `c`.
    qxx: Vec<[[Lanes; NX]; NX]>,
    /// `Qxw_a` per pack: `[l][m]`.
    qxw: Vec<[[Lanes; NW]; NX]>,
    /// `gx_a` per pack: `[l]`.
    gx: Vec<[Lanes; NX]>,
    /// `Qww_a`.
    qww: Vec<[[f64; NW]; NW]>,
    /// `gw_a`.
    gw: Vec<[f64; NW]>,
}

/// The mutable parts of one interval's model, for the forward pass to fill.
pub struct IntervalBlock<'a, const NX: usize, const NW: usize = 2> {
    /// The node states at the interval's end per pack.
    pub states: &'a mut [[Lanes; NX]],
    /// `Phi_a` per pack.
    pub phi: &'a mut [[[Lanes; NX]; NX]],
    /// `Gamma_a` per pack.
    pub gamma: &'a mut [[[Lanes; NW]; NX]],
    /// `Qxx_a`, `nodes` rows of `packs`.
    pub qxx: &'a mut [[[Lanes; NX]; NX]],
    /// `Qxw_a` per pack.
    pub qxw: &'a mut [[[Lanes; NW]; NX]],
    /// `gx_a` per pack.
    pub gx: &'a mut [[Lanes; NX]],
    /// `Qww_a`.
    pub qww: &'a mut [[f64; NW]; NW],
    /// `gw_a`.
    pub gw: &'a mut [f64; NW],
}

impl<const NX: usize, const NW: usize> LocalBlocks<NX, NW> {
    /// Storage for `intervals` intervals of `nodes` nodes.
    pub fn new(intervals: usize, nodes: usize) -> Self {
        let packs = nodes.div_ceil(LANES);
        let zero = Lanes::default();
        Self {
            intervals,
            nodes,
            packs,
            states: vec![[zero; NX]; intervals * packs],
            phi: vec![[[zero; NX]; NX]; intervals * packs],
            gamma: vec![[[zero; NW]; NX]; intervals * packs],
            qxx: vec![[[zero; NX]; NX]; intervals * nodes * packs],
            qxw: vec![[[zero; NW]; NX]; intervals * packs],
            gx: vec![[zero; NX]; intervals * packs],
            qww: vec![[[0.0; NW]; NW]; intervals],
            gw: vec![[0.0; NW]; intervals],
        }
    }

    /// Number of intervals `N`.
    pub fn intervals(&self) -> usize {
        self.intervals
    }

    /// Packs of nodes.
    pub fn packs(&self) -> usize {
        self.packs
    }

    fn packs_of(&self, a: usize) -> std::ops::Range<usize> {
        a * self.packs..(a + 1) * self.packs
    }

    /// Number of nodes `q`.
    pub fn nodes(&self) -> usize {
        self.nodes
    }

    /// The node states at the end of interval `a` (shooting node `a + 1`), per pack: node `j`
    /// in pack `j / LANES`, lane `j % LANES`.
    pub fn end_states(&self, a: usize) -> &[[Lanes; NX]] {
        &self.states[self.packs_of(a)]
    }

    /// `Phi_a` of every pack.
    pub fn phi(&self, a: usize) -> &[[[Lanes; NX]; NX]] {
        &self.phi[self.packs_of(a)]
    }

    /// `Gamma_a` of every pack.
    pub fn gamma(&self, a: usize) -> &[[[Lanes; NW]; NX]] {
        &self.gamma[self.packs_of(a)]
    }

    /// `Qxx_a`, `nodes` rows of `packs`.
    pub fn qxx(&self, a: usize) -> &[[[Lanes; NX]; NX]] {
        let size = self.nodes * self.packs;
        &self.qxx[a * size..(a + 1) * size]
    }

    /// `Qxw_a` of every pack.
    pub fn qxw(&self, a: usize) -> &[[[Lanes; NW]; NX]] {
        &self.qxw[self.packs_of(a)]
    }

    /// `gx_a` of every pack.
    pub fn gx(&self, a: usize) -> &[[Lanes; NX]] {
        &self.gx[self.packs_of(a)]
    }

    /// `Qww_a`.
    pub fn qww(&self, a: usize) -> &[[f64; NW]; NW] {
        &self.qww[a]
    }

    /// `gw_a`.
    pub fn gw(&self, a: usize) -> &[f64; NW] {
        &self.gw[a]
    }

    /// Interval `a`'s model, to fill.
    pub fn interval_mut(&mut self, a: usize) -> IntervalBlock<'_, NX, NW> {
        let packs = self.packs_of(a);
        let size = self.nodes * self.packs;
        IntervalBlock {
            states: &mut self.states[packs.clone()],
            phi: &mut self.phi[packs.clone()],
            gamma: &mut self.gamma[packs.clone()],
            qxx: &mut self.qxx[a * size..(a + 1) * size],
            qxw: &mut self.qxw[packs.clone()],
            gx: &mut self.gx[packs],
            qww: &mut self.qww[a],
            gw: &mut self.gw[a],
        }
    }
}

/// The scratch of the backward sweep, sized at construction.
#[derive(Clone, Debug)]
pub struct Condenser<const NX: usize, const NW: usize = 2> {
    nodes: usize,
    packs: usize,
    /// `V_{a+1}` as [`LocalBlocks`]' `Qxx`: `[j * packs + c][k][k']`.
    v: Vec<[[Lanes; NX]; NX]>,
    /// `V_{a+1} Gamma_a` per pack: `[k][m]`.
    v_gamma: Vec<[[Lanes; NW]; NX]>,
    /// `C_a` pushed back towards earlier intervals, per pack: `[l][m]`.
    reach: Vec<[[Lanes; NW]; NX]>,
    /// `lambda_{a+1}` per pack.
    lambda: Vec<[Lanes; NX]>,
    /// The cross block between the knots and the initial state, `n x NX` row-major (empty
    /// unless [`Condenser::track_initial_state`] was called).
    initial: Vec<f64>,
}

/// `Phi^T z` for one pack: `out[l] = sum_k phi[k][l] z[k]`, for each of `W` columns.
#[inline(always)]
fn transposed_times<const NX: usize, const W: usize>(
    phi: &[[Lanes; NX]; NX],
    z: &[[Lanes; W]; NX],
) -> [[Lanes; W]; NX] {
    std::array::from_fn(|l| {
        std::array::from_fn(|m| {
            let mut v = phi[0][l] * z[0][m];
            for k in 1..NX {
                v = phi[k][l].mul_add(z[k][m], v);
            }
            v
        })
    })
}

/// The sums of the lanes of an `NW x NW` block of packs, each in [`Lanes::sum`]'s order; a
/// 2 x 2 block (one input) by one transpose and two rounds of adds instead of four reductions.
#[inline(always)]
fn lane_sums<const NW: usize>(h: [[Lanes; NW]; NW]) -> [[f64; NW]; NW] {
    if NW != 2 {
        return h.map(|row| row.map(Lanes::sum));
    }
    let t = Lanes::transpose([h[0][0], h[0][1], h[1][0], h[1][1]]);
    let s = ((t[0] + t[1]) + (t[2] + t[3])).to_array();
    std::array::from_fn(|m| std::array::from_fn(|mp| s[m * 2 + mp]))
}

/// `hess[at..at + 2] += v`.
#[inline(always)]
fn add_to_pair(hess: &mut [f64], at: usize, v: [f64; 2]) {
    let pair = &mut hess[at..at + 2];
    pair[0] += v[0];
    pair[1] += v[1];
}

/// The block between `w_b` and `w_a` and its mirror image onto the `n x n` Hessian: `v[mp][m]`
/// onto `(b NU + mp, a NU + m)` and `(a NU + m, b NU + mp)` (where the two meet, on the
/// diagonal, the same value twice). One input: a row pair at a time, each entry receiving what
/// the scalar loop adds, in the same order.
#[inline(always)]
fn add_mirrored_block<const NW: usize>(
    hess: &mut [f64],
    n: usize,
    b: usize,
    a: usize,
    v: [[f64; NW]; NW],
) {
    if NW == 2 {
        add_to_pair(hess, b * n + a, [v[0][0], v[0][1]]);
        add_to_pair(hess, (b + 1) * n + a, [v[1][0], v[1][1]]);
        add_to_pair(hess, a * n + b, [v[0][0], v[1][0]]);
        add_to_pair(hess, (a + 1) * n + b, [v[0][1], v[1][1]]);
        return;
    }
    let (row, col) = (b * (NW / 2), a * (NW / 2));
    for (mp, v) in v.iter().enumerate() {
        for (m, &v) in v.iter().enumerate() {
            hess[(row + mp) * n + col + m] += v;
            hess[(col + m) * n + row + mp] += v;
        }
    }
}

impl<const NX: usize, const NW: usize> Condenser<NX, NW> {
    /// Scratch for `nodes` nodes.
    pub fn new(nodes: usize) -> Self {
        let packs = nodes.div_ceil(LANES);
        let zero = Lanes::default();
        Self {
            nodes,
            packs,
            v: vec![[[zero; NX]; NX]; nodes * packs],
            v_gamma: vec![[[zero; NW]; NX]; packs],
            reach: vec![[[zero; NW]; NX]; packs],
            lambda: vec![[zero; NX]; packs],
            initial: Vec::new(),
        }
    }

    /// From now on, every [`Condenser::condense`] also computes the block of the Gauss-Newton
    /// Hessian between the knots and the initial state shared by every node
    /// ([`Condenser::initial_state_block`]), for `knots` knots of `NW / 2` inputs. At start-up
    /// only (allocates).
    pub fn track_initial_state(&mut self, knots: usize) {
        self.initial = vec![0.0; knots * (NW / 2) * NX];
    }

    /// `d grad / d x0` of the last [`Condenser::condense`]: row `i` (decision variable `i`)
    /// holds, at `i * NX + s`, how the half gradient moves per unit of initial state `s` when
    /// every node starts from it (the initial-value embedding of a split real-time iteration:
    /// `grad(x0 + d) = grad + M d` in the Gauss-Newton model). Empty unless tracked.
    pub fn initial_state_block(&self) -> &[f64] {
        &self.initial
    }

    /// The knots' Gauss-Newton Hessian (`hess`, `(NU (N + 1))^2` row-major, overwritten) and
    /// half gradient (`grad`, overwritten) of the cost collected in `blocks`, `NU = NW / 2`
    /// inputs stored knot by knot (interval `a`'s `w_a` are the variables `a NU .. (a + 2) NU`).
    pub fn condense(&mut self, blocks: &LocalBlocks<NX, NW>, hess: &mut [f64], grad: &mut [f64]) {
        let n = (blocks.intervals() + 1) * (NW / 2);
        hess.fill(0.0);
        grad.fill(0.0);
        let zero = Lanes::default();
        self.v.fill([[zero; NX]; NX]);
        self.lambda.fill([zero; NX]);
        self.initial.fill(0.0);
        for a in (0..blocks.intervals()).rev() {
            self.times_gamma(blocks.gamma(a));
            self.diagonal_block(blocks, a, &mut hess[..], grad, n);
            self.reach_back(blocks, a, hess, n);
            if a > 0 {
                self.update_lambda(blocks, a);
                self.update_v(blocks, a);
            }
        }
    }

    /// `v_gamma = V_{a+1} Gamma_a`, through the symmetry of `V`
    /// (`V[(j,k),(j',k')] = V[(j',k'),(j,k)]`): rows of `V` scaled and summed, one output pack at
    /// a time with its accumulators in registers, no horizontal sums.
    fn times_gamma(&mut self, gamma: &[[[Lanes; NW]; NX]]) {
        let (packs, q) = (self.packs, self.nodes);
        for (c, out) in self.v_gamma.iter_mut().enumerate() {
            let mut acc = [[Lanes::default(); NW]; NX];
            for jp in 0..q {
                let (g, lane) = (&gamma[jp / LANES], jp % LANES);
                let v = &self.v[jp * packs + c];
                for kp in 0..NX {
                    for m in 0..NW {
                        let gs = g[kp][m].lane(lane);
                        for k in 0..NX {
                            acc[k][m] = v[kp][k].mul_add_scalar(gs, acc[k][m]);
                        }
                    }
                }
            }
            *out = acc;
        }
    }

    /// `Qww_a + Gamma_a^T V_{a+1} Gamma_a` and `gw_a + Gamma_a^T lambda_{a+1}` onto knots `a`,
    /// `a + 1`.
    fn diagonal_block(
        &self,
        blocks: &LocalBlocks<NX, NW>,
        a: usize,
        hess: &mut [f64],
        grad: &mut [f64],
        n: usize,
    ) {
        let gamma = blocks.gamma(a);
        let mut g = [Lanes::default(); NW];
        let mut h = [[Lanes::default(); NW]; NW];
        for ((gc, vg), lam) in gamma.iter().zip(&self.v_gamma).zip(&self.lambda) {
            for k in 0..NX {
                for m in 0..NW {
                    g[m] = gc[k][m].mul_add(lam[k], g[m]);
                    for mp in 0..NW {
                        h[m][mp] = gc[k][m].mul_add(vg[k][mp], h[m][mp]);
                    }
                }
            }
        }
        let (qww, gw) = (blocks.qww[a], blocks.gw[a]);
        let h = lane_sums(h);
        let at = a * (NW / 2);
        for m in 0..NW {
            grad[at + m] += gw[m] + g[m].sum();
            for mp in 0..NW {
                hess[(at + m) * n + at + mp] += qww[m][mp] + h[m][mp];
            }
        }
    }

    /// The blocks between `w_a` and every earlier `w_b`: `C_a = Phi_a^T V Gamma_a + Qxw_a` pushed
    /// back one `Phi_b^T` at a time, each meeting `Gamma_b`.
    fn reach_back(&mut self, blocks: &LocalBlocks<NX, NW>, a: usize, hess: &mut [f64], n: usize) {
        for ((r, (phi, qxw)), vg) in self
            .reach
            .iter_mut()
            .zip(blocks.phi(a).iter().zip(blocks.qxw(a)))
            .zip(&self.v_gamma)
        {
            let pushed = transposed_times(phi, vg);
            *r = std::array::from_fn(|l| std::array::from_fn(|m| pushed[l][m] + qxw[l][m]));
        }
        for b in (0..a).rev() {
            let mut h = [[Lanes::default(); NW]; NW];
            for (gc, r) in blocks.gamma(b).iter().zip(&self.reach) {
                for l in 0..NX {
                    for mp in 0..NW {
                        for m in 0..NW {
                            h[mp][m] = gc[l][mp].mul_add(r[l][m], h[mp][m]);
                        }
                    }
                }
            }
            add_mirrored_block(hess, n, b, a, lane_sums(h));
            if b == 0 {
                break;
            }
            for (r, phi) in self.reach.iter_mut().zip(blocks.phi(b)) {
                *r = transposed_times(phi, r);
            }
        }
        if !self.initial.is_empty() {
            self.initial_block(blocks, a);
        }
    }

    /// The block between `w_a` and the initial state: `reach` (here `C_a` pushed back to
    /// `X_1`, or `C_0` itself) through `Phi_0^T` once more, summed over the nodes, which all
    /// start from the same state (padding lanes of `reach` are zero).
    fn initial_block(&mut self, blocks: &LocalBlocks<NX, NW>, a: usize) {
        if a > 0 {
            for (r, phi) in self.reach.iter_mut().zip(blocks.phi(0)) {
                *r = transposed_times(phi, r);
            }
        }
        let at = a * (NW / 2);
        for r in &self.reach {
            for (l, row) in r.iter().enumerate() {
                for (m, v) in row.iter().enumerate() {
                    self.initial[(at + m) * NX + l] += v.sum();
                }
            }
        }
    }

    /// `lambda_a = gx_a + Phi_a^T lambda_{a+1}`.
    fn update_lambda(&mut self, blocks: &LocalBlocks<NX, NW>, a: usize) {
        for ((lam, phi), gx) in self.lambda.iter_mut().zip(blocks.phi(a)).zip(blocks.gx(a)) {
            let pushed = transposed_times(phi, &lam.map(|v| [v]));
            *lam = std::array::from_fn(|l| pushed[l][0] + gx[l]);
        }
    }

    /// `V_a = Qxx_a + Phi_a^T V_{a+1} Phi_a`, block by block in place: each `(node j, pack c)`
    /// block of `V` is multiplied by `Phi` of the pack's nodes on the right and of node `j` on the
    /// left, and `Qxx` added.
    fn update_v(&mut self, blocks: &LocalBlocks<NX, NW>, a: usize) {
        let (packs, q) = (self.packs, self.nodes);
        let (phi, qxx) = (blocks.phi(a), blocks.qxx(a));
        for j in 0..q {
            let (node, lane) = (&phi[j / LANES], j % LANES);
            let left: [[f64; NX]; NX] =
                std::array::from_fn(|k| std::array::from_fn(|l| node[k][l].lane(lane)));
            let rows = j * packs..(j + 1) * packs;
            for ((v, qx), ph) in self.v[rows.clone()].iter_mut().zip(&qxx[rows]).zip(phi) {
                let right: [[Lanes; NX]; NX] = std::array::from_fn(|k| {
                    std::array::from_fn(|lp| {
                        let mut acc = v[k][0] * ph[0][lp];
                        for kp in 1..NX {
                            acc = v[k][kp].mul_add(ph[kp][lp], acc);
                        }
                        acc
                    })
                });
                *v = std::array::from_fn(|l| {
                    std::array::from_fn(|lp| {
                        let mut acc = qx[l][lp];
                        for k in 0..NX {
                            acc = right[k][lp].mul_add_scalar(left[k][l], acc);
                        }
                        acc
                    })
                });
            }
        }
    }
}
