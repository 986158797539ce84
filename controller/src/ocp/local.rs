//! One shooting interval's quadratic model, from the nodes' local sensitivities at its
//! integrator points: the running cost of eq. (25) as a quadratic form in the node values
//! ([`NodeCost`]) pulled back through the tangents.
//!
//! At each point `t` (trapezoid weight `c_t`, reference `r_t`) with node deviations `d_s`,
//! state gains `P_s = d x_s / d x(start)` and input gains `B_s = d x_s / d (u_a, u_{a+1})`:
//! the gradient in the local variables is `c_t [P_s; B_s]^T y_s` with `y_s = G_s d_s + r g1_s`,
//! and the Gauss-Newton blocks are `c_t P_s^T G_s B_s`, `c_t B_s^T G_s B_s` and
//! `c_t P_s^T G_s P_s`. The first three need `G_s` applied to `d_s` and `B_s` (three products a
//! point, [`PointScratch`], with `G_s` dense or through its rank-`p` factors, whichever is
//! cheaper: [`NodeCost::apply_gram`]); the last is `G_s o (sum_t c_t p p^T)` in node
//! coordinates, so the outer products are summed over the interval in registers and weighted by
//! `G_s` once, at its end ([`interval_state_block`]).

use super::condense::IntervalBlock;
use super::cost::{GramForm, NodeCost};
use crate::model::lanes::{Lanes, LANES};
use crate::propagate::{LaneTangent, Tangent};

/// The tangents of every pack after one integrator step.
pub type PointTangents<const NX: usize, const NW: usize = 2> = [Tangent<Lanes, NX, NW>];

/// The per-point work space and the interval's running sums (all but `Qxx`).
#[derive(Clone, Debug)]
pub struct PointScratch<const NX: usize, const NW: usize = 2, const NG: usize = 3> {
    /// Deviation of the node values from the reference, per pack.
    deviation: Vec<[Lanes; NX]>,
    /// `y_s = G_s d_s + r_s g1_s` per pack.
    cost_gradient: Vec<[Lanes; NX]>,
    /// `G_s B_s` per pack: `[s][m]`.
    weighted_input_gain: Vec<[[Lanes; NW]; NX]>,
    /// The scratch of [`NodeCost::apply_gram`] at a point with derivatives.
    gram_scratch: Vec<[[f64; NG]; NX]>,
    /// The scratch of [`NodeCost::value_and_gradient`] at a point without.
    cost_scratch: Vec<[[f64; 1]; NX]>,
    /// `gx` per pack: `[l]`.
    gx: Vec<[Lanes; NX]>,
    /// `Qxw` per pack: `[l][m]`.
    qxw: Vec<[[Lanes; NW]; NX]>,
    gw: [Lanes; NW],
    qww: [[Lanes; NW]; NW],
}

impl<const NX: usize, const NW: usize, const NG: usize> PointScratch<NX, NW, NG> {
    /// Scratch for the nodes of `cost`.
    pub fn new(cost: &NodeCost<NX>) -> Self {
        const {
            assert!(
                NG == NW + 1,
                "NG = NW + 1: the deviation and the input gains"
            )
        };
        let packs = cost.packs();
        let zero = Lanes::default();
        Self {
            deviation: vec![[zero; NX]; packs],
            cost_gradient: vec![[zero; NX]; packs],
            weighted_input_gain: vec![[[zero; NW]; NX]; packs],
            gram_scratch: vec![[[0.0; NG]; NX]; cost.scratch_len()],
            cost_scratch: vec![[[0.0; 1]; NX]; cost.scratch_len()],
            gx: vec![[zero; NX]; packs],
            qxw: vec![[[zero; NW]; NX]; packs],
            gw: [zero; NW],
            qww: [[zero; NW]; NW],
        }
    }

    /// Clears the interval's sums.
    pub fn start_interval(&mut self) {
        let zero = Lanes::default();
        self.gx.fill([zero; NX]);
        self.qxw.fill([[zero; NW]; NX]);
        self.gw = [zero; NW];
        self.qww = [[zero; NW]; NW];
    }

    /// eq. (25)'s running cost at one point (trapezoid weight `c`, reference `r`) of the node
    /// states `x(pack)`; leaves the deviations and `y` for [`PointScratch::add_point`].
    #[inline(never)]
    pub fn point_cost(
        &mut self,
        cost: &NodeCost<NX>,
        x: impl Fn(usize) -> [Lanes; NX],
        r: [f64; NX],
        c: f64,
    ) -> f64 {
        for (k, d) in self.deviation.iter_mut().enumerate() {
            let xk = x(k);
            *d = std::array::from_fn(|s| xk[s] - r[s]);
        }
        c * cost.value_and_gradient(
            &self.deviation,
            r,
            &mut self.cost_scratch,
            &mut self.cost_gradient,
        )
    }

    /// The running cost at a point with derivatives: `y_s = G_s d_s + r_s g1_s`, `G_s B_s`,
    /// and the point's share of `gx`, `Qxw`, `gw`, `Qww`.
    #[inline(always)]
    pub fn add_point(
        &mut self,
        cost: &NodeCost<NX>,
        tangents: &PointTangents<NX, NW>,
        r: [f64; NX],
        c: f64,
    ) -> f64 {
        if cost.form() == GramForm::Dense {
            match tangents.len() {
                1 => return self.add_point_packs::<1>(cost, tangents, r, c),
                2 => return self.add_point_packs::<2>(cost, tangents, r, c),
                _ => {}
            }
        }
        self.add_point_any(cost, tangents, r, c)
    }

    /// [`PointScratch::add_point`] for any number of packs and either form of `G_s`.
    #[inline(always)]
    fn add_point_any(
        &mut self,
        cost: &NodeCost<NX>,
        tangents: &PointTangents<NX, NW>,
        r: [f64; NX],
        c: f64,
    ) -> f64 {
        for (d, t) in self.deviation.iter_mut().zip(tangents) {
            *d = std::array::from_fn(|s| t.x[s] - r[s]);
        }
        self.apply_gram(cost, tangents, r);
        let value = c * cost.value_at(&self.deviation, &self.cost_gradient, r);
        let cl = Lanes::splat(c);
        for (k, t) in tangents.iter().enumerate() {
            let y: [Lanes; NX] = std::array::from_fn(|s| self.cost_gradient[k][s] * cl);
            let gb: [[Lanes; NW]; NX] = std::array::from_fn(|s| {
                std::array::from_fn(|m| self.weighted_input_gain[k][s][m] * cl)
            });
            let pack = (&mut self.gx[k], &mut self.qxw[k]);
            accumulate(t, y, gb, pack, &mut self.gw, &mut self.qww);
        }
        value
    }

    /// [`PointScratch::add_point`] for exactly `P` packs and the dense `G_s`: the same
    /// arithmetic in the same order, on fixed-size arrays ([`NodeCost::apply_dense_gram`]).
    #[inline(always)]
    fn add_point_packs<const P: usize>(
        &mut self,
        cost: &NodeCost<NX>,
        tangents: &PointTangents<NX, NW>,
        r: [f64; NX],
        c: f64,
    ) -> f64 {
        let tangents: &[Tangent<Lanes, NX, NW>; P] = tangents.try_into().expect("P packs");
        let dev: [[Lanes; NX]; P] =
            std::array::from_fn(|k| std::array::from_fn(|s| tangents[k].x[s] - r[s]));
        let inputs: [[[Lanes; NG]; NX]; P] = std::array::from_fn(|k| {
            std::array::from_fn(|s| gram_inputs(dev[k][s], &tangents[k].dw[s]))
        });
        let products = cost.apply_dense_gram(&inputs, r);
        let y: [[Lanes; NX]; P] =
            std::array::from_fn(|k| std::array::from_fn(|s| products[k][s][0]));
        let value = c * cost.value_at(&dev, &y, r);
        let cl = Lanes::splat(c);
        let gx: &mut [[Lanes; NX]; P] = (&mut self.gx[..P]).try_into().expect("P packs");
        let qxw: &mut [[[Lanes; NW]; NX]; P] = (&mut self.qxw[..P]).try_into().expect("P packs");
        for k in 0..P {
            let y: [Lanes; NX] = std::array::from_fn(|s| y[k][s] * cl);
            let gb: [[Lanes; NW]; NX] =
                std::array::from_fn(|s| std::array::from_fn(|m| products[k][s][m + 1] * cl));
            let pack = (&mut gx[k], &mut qxw[k]);
            accumulate(&tangents[k], y, gb, pack, &mut self.gw, &mut self.qww);
        }
        value
    }

    /// `y_s = G_s d_s + r_s g1_s` and `G_s B_s`: the three right-hand sides `d_s` and `B_s`
    /// (`[s][m]`) in one [`NodeCost::apply_gram`].
    #[inline]
    fn apply_gram(&mut self, cost: &NodeCost<NX>, tangents: &PointTangents<NX, NW>, r: [f64; NX]) {
        let dev = &self.deviation;
        let (y, gb) = (&mut self.cost_gradient, &mut self.weighted_input_gain);
        let inputs = |c: usize| {
            let (d, dw) = (&dev[c], &tangents[c].dw);
            std::array::from_fn(|s| gram_inputs(d[s], &dw[s]))
        };
        cost.apply_gram(inputs, r, &mut self.gram_scratch, |c, a| {
            y[c] = std::array::from_fn(|s| a[s][0]);
            gb[c] = std::array::from_fn(|s| std::array::from_fn(|m| a[s][m + 1]));
        });
    }

    /// The interval's sums into `block` (all but `Qxx`).
    pub fn finish(&self, block: &mut IntervalBlock<'_, NX, NW>) {
        block.gx.copy_from_slice(&self.gx);
        block.qxw.copy_from_slice(&self.qxw);
        *block.gw = self.gw.map(Lanes::sum);
        *block.qww = self.qww.map(|row| row.map(Lanes::sum));
    }
}

/// The interval's sums for one node whose tangent carries its columns in the lanes
/// ([`LaneTangent`]; the nominal MPC): the gradient and the Gauss-Newton Hessian in the local
/// variables `z = (x(start), u_a, u_{a+1})`, lane `l` for `z_l`, summed over the interval's
/// points. With one node `G_s` is a number `g_s`, and each point adds `c_t y_s row_s` to the
/// gradient and `row_s (c_t g_s row_s)^T` to the Hessian, `row_s` the lanes of `d x_s / dz`:
/// all four blocks of the interval's model at once, where [`PointScratch`] and
/// [`interval_state_block`] each fill a quarter of every register. The gradient, `Qxw` and
/// `Qww` round as [`PointScratch::add_point`]'s; `Qxx` sums `g_s` inside the points instead
/// of once at the interval's end.
#[derive(Clone, Copy, Debug, Default)]
pub struct LanePointSums<const NX: usize> {
    gradient: Lanes,
    /// Column `k` of the Hessian: lane `l` is the `(l, k)` entry.
    hessian: [Lanes; LANES],
}

impl<const NX: usize> LanePointSums<NX> {
    /// eq. (25)'s running cost at a point (trapezoid weight `c`, reference `r`) of the one node
    /// of `cost` (dense form), as [`PointScratch::add_point`] computes it, and the point's share
    /// of the sums.
    #[inline(always)]
    pub fn add_point(
        &mut self,
        cost: &NodeCost<NX>,
        tangent: &LaneTangent<Lanes, NX>,
        r: [f64; NX],
        c: f64,
    ) -> f64 {
        debug_assert!(cost.nodes() == 1 && cost.form() == GramForm::Dense);
        let dev: [Lanes; NX] = std::array::from_fn(|s| tangent.x[s] - r[s]);
        let [products] = cost.apply_dense_gram::<1, 1>(&[dev.map(|d| [d])], r);
        let y = products.map(|[v]| v);
        let value = c * cost.value_at(&[dev], &[y], r);
        let g = cost.gram(0, 0);
        for (s, row) in tangent.rows.iter().enumerate() {
            self.gradient = row.mul_add(Lanes::splat(y[s].lane(0) * c), self.gradient);
            let weighted = (*row * g[s].lane(0)) * c;
            for (k, column) in self.hessian.iter_mut().enumerate() {
                *column = row.mul_add(Lanes::splat(weighted.lane(k)), *column);
            }
        }
        value
    }

    /// The interval's sums into `block`, in its layout of one pack (padding lanes zero).
    pub fn finish<const NW: usize>(&self, block: &mut IntervalBlock<'_, NX, NW>) {
        // `v` in lane 0, zero in the rest, by a product: built lane by lane, it compiles to a
        // register form of `vmovq` that valgrind 3.19 cannot decode.
        let unit = Lanes::new(std::array::from_fn(|l| if l == 0 { 1.0 } else { 0.0 }));
        let first = |v: f64| unit * v;
        let (g, h) = (&self.gradient, &self.hessian);
        block.gx[0] = std::array::from_fn(|l| first(g.lane(l)));
        *block.gw = std::array::from_fn(|m| g.lane(NX + m));
        block.qxw[0] = std::array::from_fn(|l| std::array::from_fn(|m| first(h[NX + m].lane(l))));
        *block.qww = std::array::from_fn(|m| std::array::from_fn(|n| h[NX + n].lane(NX + m)));
        block.qxx[0] = std::array::from_fn(|l| std::array::from_fn(|k| first(h[k].lane(l))));
    }
}

/// The right-hand sides of one state's row for `G_s`: the deviation, then the input gains.
#[inline(always)]
fn gram_inputs<const NW: usize, const NG: usize>(dev: Lanes, dw: &[Lanes; NW]) -> [Lanes; NG] {
    std::array::from_fn(|c| if c == 0 { dev } else { dw[c - 1] })
}

/// One pack's share of a point in the interval's sums: `gx += P^T y`, `Qxw += P^T (G B)`,
/// `gw += B^T y` and `Qww += B^T (G B)`, with `y` and `G B` already weighted by the point's
/// trapezoid weight.
#[inline(always)]
fn accumulate<const NX: usize, const NW: usize>(
    t: &Tangent<Lanes, NX, NW>,
    y: [Lanes; NX],
    gb: [[Lanes; NW]; NX],
    (gx, qxw): (&mut [Lanes; NX], &mut [[Lanes; NW]; NX]),
    gw: &mut [Lanes; NW],
    qww: &mut [[Lanes; NW]; NW],
) {
    for s in 0..NX {
        for l in 0..NX {
            gx[l] = t.dx[s][l].mul_add(y[s], gx[l]);
            for m in 0..NW {
                qxw[l][m] = t.dx[s][l].mul_add(gb[s][m], qxw[l][m]);
            }
        }
        for m in 0..NW {
            gw[m] = t.dw[s][m].mul_add(y[s], gw[m]);
            for mp in 0..NW {
                qww[m][mp] = t.dw[s][m].mul_add(gb[s][mp], qww[m][mp]);
            }
        }
    }
}

/// The scratch of [`interval_state_block`], sized at construction: the interval's state gains
/// laid out so that its sums over the points run through contiguous memory.
#[derive(Clone, Debug)]
pub struct StateBlockScratch<const NX: usize> {
    /// Integrator points per interval, `T`.
    points: usize,
    /// `c_t` times the state gains of node `j` at point `t`, at `[j * T + t]`, as scalars to
    /// broadcast.
    scaled: Vec<[[f64; NX]; NX]>,
    /// The state gains of pack `c` at point `t`, at `[c * T + t]`.
    gains: Vec<[[Lanes; NX]; NX]>,
}

impl<const NX: usize> StateBlockScratch<NX> {
    /// Scratch for `nodes` nodes and `points` integrator points per interval.
    pub fn new(nodes: usize, points: usize) -> Self {
        let zero = Lanes::default();
        Self {
            points,
            scaled: vec![[[0.0; NX]; NX]; nodes * points],
            gains: vec![[[zero; NX]; NX]; nodes.div_ceil(LANES) * points],
        }
    }
}

/// `Qxx = sum_s G_s o (sum_t c_t p_s p_s^T)` of one interval, from its points' tangents
/// (`points[t * packs + c]`) and trapezoid weights, into `qxx` (`nodes` rows of packs,
/// `[l][l']` blocks). The blocks right of (and on) the diagonal pack are summed over the points
/// with the accumulators in registers; the rest follows by symmetry ([`mirror_lower`]).
///
/// It stays in the dense form of `G_s` also where [`NodeCost::apply_gram`] uses the low-rank
/// one: the factored sum, `sum_t c_t sum_i W_is (a_i o p_s)(a_i o p_s)^T`, is `p NX T` outer
/// products of length `q NX`, `p` times the `T q^2 NX^3 / 2` multiply-adds of the sums here.
pub fn interval_state_block<const NX: usize, const NW: usize>(
    cost: &NodeCost<NX>,
    points: &PointTangents<NX, NW>,
    weights: &[f64],
    scratch: &mut StateBlockScratch<NX>,
    qxx: &mut [[[Lanes; NX]; NX]],
) {
    match cost.packs() {
        1 => state_block_packs::<NX, NW, 1>(cost, points, weights, scratch, qxx),
        2 => state_block_packs::<NX, NW, 2>(cost, points, weights, scratch, qxx),
        _ => state_block_any(cost, points, weights, scratch, qxx),
    }
}

/// [`interval_state_block`] for any number of packs.
fn state_block_any<const NX: usize, const NW: usize>(
    cost: &NodeCost<NX>,
    points: &PointTangents<NX, NW>,
    weights: &[f64],
    scratch: &mut StateBlockScratch<NX>,
    qxx: &mut [[[Lanes; NX]; NX]],
) {
    let (q, packs, n) = (cost.nodes(), cost.packs(), scratch.points);
    debug_assert_eq!(points.len(), n * packs);
    for (t, (tangents, &c)) in points.chunks_exact(packs).zip(weights).enumerate() {
        for (k, tangent) in tangents.iter().enumerate() {
            scratch.gains[k * n + t] = tangent.dx;
            for lane in 0..LANES.min(q - k * LANES) {
                scratch.scaled[(k * LANES + lane) * n + t] =
                    tangent.dx.map(|row| row.map(|v| c * v.lane(lane)));
            }
        }
    }
    for (j, left) in scratch.scaled.chunks_exact(n).enumerate() {
        for cc in j / LANES..packs {
            let rights = &scratch.gains[cc * n..(cc + 1) * n];
            qxx[j * packs + cc] = gram_weighted_sum(left, rights.iter(), cost.gram(j, cc));
        }
    }
    mirror_lower(qxx, q, packs);
}

/// [`interval_state_block`] for exactly `P` packs: the same multiply-adds in the same order,
/// the right-hand gains read in place from the points and every loop but those over the nodes
/// and the points unrolled.
#[inline(always)]
fn state_block_packs<const NX: usize, const NW: usize, const P: usize>(
    cost: &NodeCost<NX>,
    points: &PointTangents<NX, NW>,
    weights: &[f64],
    scratch: &mut StateBlockScratch<NX>,
    qxx: &mut [[[Lanes; NX]; NX]],
) {
    let (q, n) = (cost.nodes(), scratch.points);
    debug_assert_eq!(points.len(), n * P);
    let points: &[[Tangent<Lanes, NX, NW>; P]] = points.as_chunks::<P>().0;
    for (t, (tangents, &c)) in points.iter().zip(weights).enumerate() {
        for j in 0..q {
            scratch.scaled[j * n + t] = tangents[j / LANES]
                .dx
                .map(|row| row.map(|v| c * v.lane(j % LANES)));
        }
    }
    for (j, left) in scratch.scaled.chunks_exact(n).enumerate() {
        for cc in j / LANES..P {
            let rights = points.iter().map(|p| &p[cc].dx);
            qxx[j * P + cc] = gram_weighted_sum(left, rights, cost.gram(j, cc));
        }
    }
    mirror_lower(qxx, q, P);
}

/// One block of `Qxx`, `sum_s G_s[j][c] o (sum_t (c_t p_j) p_c^T)`: the outer products of node
/// `j`'s weighted state gains (`left`, scalars) with pack `c`'s (`rights`) summed over the
/// interval's points in registers, then weighted by the entries of `G_s`.
#[inline(always)]
fn gram_weighted_sum<'a, const NX: usize>(
    left: &[[[f64; NX]; NX]],
    rights: impl Iterator<Item = &'a [[Lanes; NX]; NX]>,
    g: &[Lanes; NX],
) -> [[Lanes; NX]; NX] {
    let mut acc = [[[Lanes::default(); NX]; NX]; NX];
    for (left, right) in left.iter().zip(rights) {
        for s in 0..NX {
            for l in 0..NX {
                for lp in 0..NX {
                    acc[s][l][lp] = right[s][lp].mul_add_scalar(left[s][l], acc[s][l][lp]);
                }
            }
        }
    }
    std::array::from_fn(|l| {
        std::array::from_fn(|lp| {
            let mut v = g[0] * acc[0][l][lp];
            for s in 1..NX {
                v = g[s].mul_add(acc[s][l][lp], v);
            }
            v
        })
    })
}

/// Fills the blocks left of the diagonal pack from their mirror images,
/// `Qxx[(j,l),(j',l')] = Qxx[(j',l'),(j,l)]`, a pack of rows at a time: the block of the rows of
/// pack `C` in pack `J < C` is, for each `(l, l')`, the transpose of the block of the rows of
/// pack `J` in pack `C`.
fn mirror_lower<const NX: usize>(qxx: &mut [[[Lanes; NX]; NX]], q: usize, packs: usize) {
    for big in 1..packs {
        let rows = big * LANES..q.min((big + 1) * LANES);
        for small in 0..big {
            for l in 0..NX {
                for lp in 0..NX {
                    let mirror: [Lanes; LANES] =
                        std::array::from_fn(|i| qxx[(small * LANES + i) * packs + big][lp][l]);
                    let block = Lanes::transpose(mirror);
                    for (j, row) in rows.clone().zip(block) {
                        qxx[j * packs + small][l][lp] = row;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn lanes(rng: &mut impl Rng) -> Lanes {
        Lanes::new(std::array::from_fn(|_| rng.random_range(-1.5..1.5)))
    }

    /// A cost of `q` nodes with a random map (`p = q - 1` coefficients) and `T` points of random
    /// tangents.
    fn case(q: usize, points: usize, seed: u64) -> (NodeCost<2>, Vec<Tangent<Lanes, 2, 2>>) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let p = (q - 1).max(1);
        let map: Vec<f64> = (0..p * q).map(|_| rng.random_range(-1.0..1.0)).collect();
        let weights: Vec<f64> = (0..p * 2).map(|_| rng.random_range(0.1..2.0)).collect();
        let cost = NodeCost::with_form(&map, &weights, q, GramForm::Dense);
        let tangents = (0..points * cost.packs())
            .map(|_| Tangent {
                x: std::array::from_fn(|_| lanes(&mut rng)),
                dx: std::array::from_fn(|_| std::array::from_fn(|_| lanes(&mut rng))),
                dw: std::array::from_fn(|_| std::array::from_fn(|_| lanes(&mut rng))),
            })
            .collect();
        (cost, tangents)
    }

    /// The fixed-size kernels for one and two packs do the general loops' arithmetic in the
    /// same order: the point sums and the state block are equal bit for bit, at node counts
    /// that fill a pack, leave it part-empty and need two.
    #[test]
    fn the_fixed_size_kernels_equal_the_general_ones() {
        for (q, seed) in [(1, 1), (3, 2), (4, 3), (5, 4), (8, 5)] {
            let (n, r) = (4, [0.7, -0.2]);
            let (cost, points) = case(q, n, seed);
            let packs = cost.packs();
            let (mut fast, mut any): (PointScratch<2>, PointScratch<2>) =
                (PointScratch::new(&cost), PointScratch::new(&cost));
            for (t, tangents) in points.chunks_exact(packs).enumerate() {
                let c = 0.01 * (t + 1) as f64;
                let a = fast.add_point(&cost, tangents, r, c);
                let b = any.add_point_any(&cost, tangents, r, c);
                assert_eq!(a.to_bits(), b.to_bits(), "q = {q}: value");
            }
            assert_eq!(fast.gx, any.gx, "q = {q}: gx");
            assert_eq!(fast.qxw, any.qxw, "q = {q}: Qxw");
            assert_eq!((fast.gw, fast.qww), (any.gw, any.qww), "q = {q}: gw, Qww");
            let weights: Vec<f64> = (0..n).map(|t| 0.5 + 0.1 * t as f64).collect();
            let zero = [[Lanes::default(); 2]; 2];
            let (mut a, mut b) = (vec![zero; q * packs], vec![zero; q * packs]);
            let mut scratch = StateBlockScratch::new(q, n);
            interval_state_block(&cost, &points, &weights, &mut scratch, &mut a);
            state_block_any(&cost, &points, &weights, &mut scratch, &mut b);
            assert_eq!(a, b, "q = {q}: Qxx");
        }
    }
}
