//! The stochastic cost, eq. (25), in the form the Gauss-Newton method uses.
//!
//! With `Psi_1 = 1` (so `<Psi_1^2> = 1`) the integrand of eq. (25) is, as in eq. (33),
//! `sum_i <Psi_i^2> sum_s w_is (x~_is - delta_i1 r_s)^2` with `w_1s = eps Q_s` and
//! `w_is = eps Q_s + (1 - eps)` for `i > 1`: the `(1 - eps)` term is the trace of the state
//! covariance (what eq. (32) computes, though it calls it a Frobenius norm). The running cost is
//! integrated with the composite trapezoidal rule on the integrator's grid, so the states it
//! samples are exactly the RK4 states the dynamics produce.

use crate::model::lanes::{Lanes, LANES};

/// `epsilon`, `Q` (diagonal) and `R` of eq. (25), optionally with each state's variance
/// weighted on its own (in the paper the variance of state `s` weighs `eps Q_s + (1 - eps)`:
/// the tracking error's second moment plus the trace term), and an input-rate weight per input
/// ([`super::ControlCost`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostWeights<const NX: usize, const NU: usize = 1> {
    /// Performance weight `epsilon` in (0, 1).
    pub epsilon: f64,
    /// Diagonal of `Q`.
    pub q: [f64; NX],
    /// The whole weight of each state's variance, in place of the paper's `eps Q_s + (1 - eps)`
    /// (`None`: the paper's). Zero tracks the mean alone, leaving the spread to chance
    /// constraints.
    pub variance: Option<[f64; NX]>,
    /// Control weight `R`, per input.
    pub r: [f64; NU],
    /// Input-rate weight `rho` per input (0 in the paper).
    pub rate: [f64; NU],
}

impl<const NX: usize> CostWeights<NX> {
    /// The paper's weights of eq. (25): one input, every state's variance weighted 1, no rate
    /// penalty.
    pub fn single_input(epsilon: f64, q: [f64; NX], r: f64) -> Self {
        Self {
            epsilon,
            q,
            variance: None,
            r: [r],
            rate: [0.0],
        }
    }
}

impl<const NX: usize, const NU: usize> CostWeights<NX, NU> {
    /// The weight of `(x~_is - delta_i1 r_s)^2` for each coefficient `i` and state `s`,
    /// including `<Psi_i^2>`; row-major `p x NX`: the allocating form of
    /// [`CostWeights::coefficient_weights_into`] (eq. 25).
    pub fn coefficient_weights(&self, norms: &[f64]) -> Vec<f64> {
        let mut w = vec![0.0; norms.len() * NX];
        self.coefficient_weights_into(norms, &mut w);
        w
    }

    /// eq. (25) as eq. (33) rearranges it, into `out` (`norms.len() * NX`, row-major `p x NX`):
    /// `<Psi_i^2> (eps Q_s + (1 - eps) [i > 0])`, or `<Psi_i^2> V_s` for `i > 0` with the
    /// variance weights `V`; allocation-free (the adaptive MPC calls it whenever the basis is
    /// regenerated).
    pub fn coefficient_weights_into(&self, norms: &[f64], out: &mut [f64]) {
        for (i, &d) in norms.iter().enumerate() {
            let variance = if i == 0 { 0.0 } else { 1.0 - self.epsilon };
            for (s, &q) in self.q.iter().enumerate() {
                out[i * NX + s] = match self.variance {
                    Some(v) if i > 0 => d * v[s],
                    _ => d * (self.epsilon * q + variance),
                };
            }
        }
    }

    /// eq. (25), last term: the weight `eps R_j` of `U_j^T M U_j`, per input.
    pub fn control_weights(&self) -> [f64; NU] {
        self.r.map(|r| self.epsilon * r)
    }

    /// The control cost of these weights on `grid`.
    pub fn control_cost(&self, grid: &super::ControlGrid) -> super::control::ControlCost {
        super::control::ControlCost::with_inputs(grid, &self.control_weights(), &self.rate)
    }
}

/// Composite trapezoidal weight of grid point `k` of `steps` steps of length `h`.
#[inline]
pub(crate) fn trapezoid_weight(k: usize, steps: usize, h: f64) -> f64 {
    if k == 0 || k == steps {
        0.5 * h
    } else {
        h
    }
}

/// How [`NodeCost::apply_gram`] multiplies by `G_s = A^T diag(W_s) A` (eq. 25's running cost).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GramForm {
    /// The `q x q` matrices `G_s`: `q` multiply-adds per pack of outputs.
    Dense,
    /// The factors, `G_s v = A^T (W_s (A v))`: `G_s` has rank `p <= q` (the chaos's basis size),
    /// so two thin products replace the square one.
    LowRank,
}

impl GramForm {
    /// The cheaper form for `p` coefficients and `q` nodes, counting the vector multiply-adds
    /// per component and right-hand side: `q ceil(q / LANES)` dense, `q ceil(p / LANES) +
    /// p ceil(q / LANES)` factored (`A v` by packs of coefficients, then `A^T` by packs of
    /// nodes). Dense wins when `p` is close to `q` (one parameter, `q = 5`, `p = 4`).
    pub fn cheaper(coefficients: usize, nodes: usize) -> Self {
        let packs = |n: usize| n.div_ceil(LANES);
        let dense = nodes * packs(nodes);
        let low_rank = nodes * packs(coefficients) + coefficients * packs(nodes);
        if low_rank < dense {
            Self::LowRank
        } else {
            Self::Dense
        }
    }
}

/// The factors of `G_s` for [`GramForm::LowRank`].
#[derive(Clone, Debug)]
struct GramFactors<const NX: usize> {
    /// `A` by rows: `A_ij` at `[i * packs + j / LANES]`, lane `j % LANES` (padding lanes zero,
    /// so padding nodes never count), for [`coefficients_into`].
    map: Vec<Lanes>,
    /// `diag(W_s) A`: `W_is A_ij` at `[i * packs + j / LANES][s]`, lane `j % LANES` (padding
    /// lanes zero), for [`combine_rows`].
    weighted_map: Vec<[Lanes; NX]>,
}

/// eq. (25)'s running cost as a quadratic form in the node values, per state component `s`.
///
/// With the coefficients `x~_s = A v_s` of the node values `v_s` (eq. 15) and the weights
/// `W_is` of [`CostWeights::coefficient_weights`], the integrand
/// `sum_i W_is (x~_is - delta_i0 r_s)^2` is `v^T G v - 2 r w^T v + r^2 e` with
/// `G_s = A^T diag(W_s) A` (`q x q`), `w_s = W_0s A_0` and `e_s = W_0s`. It is evaluated in the
/// deviation `d = v - r 1` from the reference, `d^T G d + 2 r g1^T d + r^2 kappa` with
/// `g1 = G 1 - w` and `kappa = 1^T G 1 - 2 w^T 1 + e` (both vanish, up to rounding, when `A`
/// reproduces constants), so that large angles do not cancel against the reference. Half its
/// gradient in `v` is `y = G d + r g1`, its Hessian `2 G`: the Gauss-Newton blocks need no
/// per-coefficient residual rows.
///
/// Node vectors are stored in packs of [`LANES`] (node `j` in pack `j / LANES`, lane
/// `j % LANES`), all components of a pack together; the padding lanes of `G` and `g1` are
/// zero, so padding nodes never count. `G` is kept dense (the state block of the Hessian weights
/// by its entries); the products at every integrator point ([`NodeCost::apply_gram`]) use
/// whichever [`GramForm`] is cheaper.
#[derive(Clone, Debug)]
pub struct NodeCost<const NX: usize> {
    nodes: usize,
    packs: usize,
    coefficients: usize,
    /// `G_s[j][pack c]` of every component `s` at `[j * packs + c][s]`.
    gram: Vec<[Lanes; NX]>,
    /// `g1_s` of every component at `[c][s]`.
    g1: Vec<[Lanes; NX]>,
    /// `kappa_s`.
    kappa: [f64; NX],
    /// The factors of `G_s` when [`GramForm::LowRank`] is the cheaper product.
    factors: Option<GramFactors<NX>>,
}

impl<const NX: usize> NodeCost<NX> {
    /// The quadratic form of `map` (`A`, `p x q` row-major) and the coefficient weights
    /// (`p x NX` row-major), with the cheaper [`GramForm`] for its sizes.
    pub fn new(map: &[f64], weights: &[f64], nodes: usize) -> Self {
        Self::with_form(
            map,
            weights,
            nodes,
            GramForm::cheaper(map.len() / nodes, nodes),
        )
    }

    /// [`NodeCost::new`] with the products in the given form (to compare the two).
    pub fn with_form(map: &[f64], weights: &[f64], nodes: usize, form: GramForm) -> Self {
        let packs = nodes.div_ceil(LANES);
        let coefficients = map.len() / nodes;
        let zero = [Lanes::default(); NX];
        let factors = (form == GramForm::LowRank).then(|| GramFactors {
            map: vec![Lanes::default(); coefficients * packs],
            weighted_map: vec![zero; coefficients * packs],
        });
        let mut cost = Self {
            nodes,
            packs,
            coefficients,
            gram: vec![zero; nodes * packs],
            g1: vec![zero; packs],
            kappa: [0.0; NX],
            factors,
        };
        cost.update(map, weights);
        cost
    }

    /// Recomputes the form for a new map or new weights of the same sizes; allocates nothing.
    pub fn update(&mut self, map: &[f64], weights: &[f64]) {
        let (q, packs) = (self.nodes, self.packs);
        let p = map.len() / q;
        debug_assert_eq!(p, self.coefficients);
        debug_assert_eq!(weights.len(), p * NX);
        self.g1.fill([Lanes::default(); NX]);
        for s in 0..NX {
            let mut ones_g_ones = 0.0;
            for j in 0..q {
                let mut row_sum = 0.0;
                for jj in 0..packs * LANES {
                    let v: f64 = if jj < q {
                        (0..p)
                            .map(|i| weights[i * NX + s] * map[i * q + j] * map[i * q + jj])
                            .sum()
                    } else {
                        0.0
                    };
                    self.gram[j * packs + jj / LANES][s].set_lane(jj % LANES, v);
                    row_sum += v;
                }
                let w = weights[s] * map[j];
                self.g1[j / LANES][s].set_lane(j % LANES, row_sum - w);
                ones_g_ones += row_sum - 2.0 * w;
            }
            self.kappa[s] = ones_g_ones + weights[s];
        }
        if let Some(f) = &mut self.factors {
            f.map.fill(Lanes::default());
            f.weighted_map.fill([Lanes::default(); NX]);
            for i in 0..p {
                for j in 0..q {
                    let a = map[i * q + j];
                    f.map[i * packs + j / LANES].set_lane(j % LANES, a);
                    for s in 0..NX {
                        f.weighted_map[i * packs + j / LANES][s]
                            .set_lane(j % LANES, weights[i * NX + s] * a);
                    }
                }
            }
        }
    }

    /// The form [`NodeCost::apply_gram`] uses.
    pub fn form(&self) -> GramForm {
        if self.factors.is_some() {
            GramForm::LowRank
        } else {
            GramForm::Dense
        }
    }

    /// Number of coefficients `p` (rows of `A`).
    pub fn coefficients(&self) -> usize {
        self.coefficients
    }

    /// `G_s v_k + [k = 0] r_s g1_s` for `K` right-hand sides `v_k` given per pack of nodes
    /// (`values(c)[s][k]`), handed to `store` one pack of outputs at a time: at an integrator
    /// point, half the gradient of eq. (25)'s running cost (`v_0` the deviations `d`) and `G_s`
    /// times the input gains. Dense: the node values as scalars into `scratch`, then `q^2`
    /// multiply-adds per right-hand side. Low rank: the coefficients `A v_k` into `scratch`, then
    /// `A^T diag(W_s)` of those, `2 p q` ([`GramForm::cheaper`] chose). `scratch` holds
    /// `max(p, q)` entries ([`NodeCost::scratch_len`]).
    #[inline]
    pub fn apply_gram<const K: usize>(
        &self,
        values: impl Fn(usize) -> [[Lanes; K]; NX],
        r: [f64; NX],
        scratch: &mut [[[f64; K]; NX]],
        store: impl FnMut(usize, &[[Lanes; K]; NX]),
    ) {
        let reference_term = |c: usize| {
            let mut init = [[Lanes::default(); K]; NX];
            for s in 0..NX {
                init[s][0] = self.g1[c][s] * r[s];
            }
            init
        };
        match &self.factors {
            None => {
                let nodes = &mut scratch[..self.nodes];
                for (c, four) in nodes.chunks_mut(LANES).enumerate() {
                    let pack = values(c);
                    for (lane, v) in four.iter_mut().enumerate() {
                        *v =
                            std::array::from_fn(|s| std::array::from_fn(|k| pack[s][k].lane(lane)));
                    }
                }
                combine_rows(&self.gram, self.packs, nodes, reference_term, store);
            }
            Some(f) => {
                let coefficients = &mut scratch[..self.coefficients];
                coefficients_into(&f.map, self.packs, &values, coefficients);
                combine_rows(
                    &f.weighted_map,
                    self.packs,
                    coefficients,
                    reference_term,
                    store,
                );
            }
        }
    }

    /// [`NodeCost::apply_gram`] in the dense form for exactly `P` packs of nodes (`P` =
    /// [`NodeCost::packs`]), the right-hand sides given and returned per pack
    /// (`values[c][s][k]`): the same multiply-adds in the same order, with every loop but the
    /// one over the nodes unrolled and the accumulators in registers. Few nodes (the nominal
    /// and the default robust MPC) leave little work per integrator point, and the generic
    /// loops' bookkeeping cost several times the arithmetic.
    #[inline(always)]
    pub fn apply_dense_gram<const P: usize, const K: usize>(
        &self,
        values: &[[[Lanes; K]; NX]; P],
        r: [f64; NX],
    ) -> [[[Lanes; K]; NX]; P] {
        debug_assert!(self.factors.is_none() && self.packs == P);
        let mut acc: [[[Lanes; K]; NX]; P] = std::array::from_fn(|c| {
            let mut init = [[Lanes::default(); K]; NX];
            for s in 0..NX {
                init[s][0] = self.g1[c][s] * r[s];
            }
            init
        });
        for (j, row) in self.gram.chunks_exact(P).enumerate() {
            let row: &[[Lanes; NX]; P] = row.try_into().expect("P packs");
            let node = &values[j / LANES];
            for s in 0..NX {
                for k in 0..K {
                    let v = node[s][k].lane(j % LANES);
                    for (a, g) in acc.iter_mut().zip(row) {
                        a[s][k] = g[s].mul_add_scalar(v, a[s][k]);
                    }
                }
            }
        }
        acc
    }

    /// The entries of [`NodeCost::apply_gram`]'s scratch, `max(p, q)`.
    pub fn scratch_len(&self) -> usize {
        self.coefficients.max(self.nodes)
    }

    /// Number of nodes `q`.
    pub fn nodes(&self) -> usize {
        self.nodes
    }

    /// Packs of [`LANES`] nodes.
    pub fn packs(&self) -> usize {
        self.packs
    }

    /// Row `j` of every `G_s`, one entry per pack.
    #[inline(always)]
    pub fn gram_row(&self, j: usize) -> &[[Lanes; NX]] {
        &self.gram[j * self.packs..(j + 1) * self.packs]
    }

    /// The entry `(j, pack c)` of every `G_s`.
    #[inline(always)]
    pub fn gram(&self, j: usize, c: usize) -> &[Lanes; NX] {
        &self.gram[j * self.packs + c]
    }

    /// `g1_s` of pack `c`.
    #[inline(always)]
    pub fn g1(&self, c: usize) -> &[Lanes; NX] {
        &self.g1[c]
    }

    /// eq. (25)'s running cost, summed over the components, at the node deviations `dev`
    /// (`d_s = v_s - r_s`, per pack) from the reference `r`, given `y_s = G_s d_s + r_s g1_s`
    /// (per pack, [`NodeCost::apply_gram`]): `d^T G d + 2 r g1^T d + r^2 kappa` as
    /// `d . (y + r g1) + r^2 kappa`.
    #[inline]
    pub fn value_at(&self, dev: &[[Lanes; NX]], y: &[[Lanes; NX]], r: [f64; NX]) -> f64 {
        let mut acc = Lanes::default();
        let mut kappa = 0.0;
        for s in 0..NX {
            for ((yc, dc), g1) in y.iter().zip(dev).zip(&self.g1) {
                acc = dc[s].mul_add(g1[s].mul_add_scalar(r[s], yc[s]), acc);
            }
            kappa += r[s] * r[s] * self.kappa[s];
        }
        acc.sum() + kappa
    }

    /// eq. (25)'s running cost at the node deviations `dev` from the reference `r`, summed over
    /// the components, and half its gradient, `y_s = G_s d_s + r_s g1_s`, into `y` (per pack):
    /// [`NodeCost::apply_gram`] with the one right-hand side `d` (so the same arithmetic as at the
    /// points with derivatives), then [`NodeCost::value_at`]. `scratch`: as
    /// [`NodeCost::apply_gram`]'s.
    #[inline]
    pub fn value_and_gradient(
        &self,
        dev: &[[Lanes; NX]],
        r: [f64; NX],
        scratch: &mut [[[f64; 1]; NX]],
        y: &mut [[Lanes; NX]],
    ) -> f64 {
        self.apply_gram(
            |c| dev[c].map(|d| [d]),
            r,
            scratch,
            |c, a| {
                y[c] = a.map(|[v]| v);
            },
        );
        self.value_at(dev, y, r)
    }
}

/// The coefficients `out[i][s][k] = sum_j A_ij v_j[s][k]` of right-hand sides given per pack of
/// nodes (`values(c)`), from `A` by rows (`map[i * packs + c]`): multiply-adds along the row's
/// packs, then one sum across the lanes per coefficient, no broadcasts.
#[inline(always)]
fn coefficients_into<const NX: usize, const K: usize>(
    map: &[Lanes],
    packs: usize,
    values: &impl Fn(usize) -> [[Lanes; K]; NX],
    out: &mut [[[f64; K]; NX]],
) {
    for (row, o) in map.chunks_exact(packs).zip(out) {
        let mut acc = [[Lanes::default(); K]; NX];
        for (c, a) in row.iter().enumerate() {
            let v = values(c);
            for s in 0..NX {
                for k in 0..K {
                    acc[s][k] = v[s][k].mul_add(*a, acc[s][k]);
                }
            }
        }
        *o = acc.map(|a| a.map(Lanes::sum));
    }
}

/// The row combinations `init(c) + sum_j m[j * packs + c][s] values[j][s][k]` for every output
/// pack `c < packs`, each handed to `store`: the one kernel of [`NodeCost::apply_gram`]'s
/// products. Two output packs at a time ([`combine_rows_at`]).
#[inline(always)]
fn combine_rows<const NX: usize, const K: usize>(
    m: &[[Lanes; NX]],
    packs: usize,
    values: &[[[f64; K]; NX]],
    init: impl Fn(usize) -> [[Lanes; K]; NX],
    mut store: impl FnMut(usize, &[[Lanes; K]; NX]),
) {
    let mut c = 0;
    while c + 2 <= packs {
        combine_rows_at::<NX, K, 2>(m, packs, c, values, &init, &mut store);
        c += 2;
    }
    if c < packs {
        combine_rows_at::<NX, K, 1>(m, packs, c, values, &init, &mut store);
    }
}

/// [`combine_rows`] for the `W` output packs from `c`, with their `W NX K` accumulators in
/// registers (a fixed `W`, so that they stay there), each value broadcast once for all `W`.
#[inline(always)]
fn combine_rows_at<const NX: usize, const K: usize, const W: usize>(
    m: &[[Lanes; NX]],
    packs: usize,
    c: usize,
    values: &[[[f64; K]; NX]],
    init: &impl Fn(usize) -> [[Lanes; K]; NX],
    store: &mut impl FnMut(usize, &[[Lanes; K]; NX]),
) {
    let mut acc: [[[Lanes; K]; NX]; W] = std::array::from_fn(|w| init(c + w));
    for (row, v) in m.chunks_exact(packs).zip(values) {
        let g: &[[Lanes; NX]; W] = row[c..c + W].try_into().expect("W packs");
        for (a, g) in acc.iter_mut().zip(g) {
            for s in 0..NX {
                for k in 0..K {
                    a[s][k] = g[s].mul_add_scalar(v[s][k], a[s][k]);
                }
            }
        }
    }
    for (w, a) in acc.iter().enumerate() {
        store(c + w, a);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The quadratic form in the node values equals eq. (25)'s coefficient form
    /// `sum_i W_is (x~_is - delta_i0 r_s)^2` with `x~ = A v`, for maps that do and do not
    /// reproduce constants, and its gradient is the coefficient form's `A^T W (A v - r e_0)`.
    #[test]
    fn node_form_equals_the_coefficient_form() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (p, q) in [(1, 1), (4, 5), (8, 15), (10, 25)] {
            let map: Vec<f64> = (0..p * q).map(|_| rng.random_range(-1.0..1.0)).collect();
            let weights: Vec<f64> = (0..p * 2).map(|_| rng.random_range(0.1..2.0)).collect();
            let cost = NodeCost::<2>::new(&map, &weights, q);
            let packs = q.div_ceil(LANES);
            for _ in 0..20 {
                let v: Vec<[f64; 2]> = (0..q)
                    .map(|_| [rng.random_range(5.0..15.0), rng.random_range(-3.0..3.0)])
                    .collect();
                let r = [rng.random_range(5.0..15.0), rng.random_range(-3.0..3.0)];
                let mut want = 0.0;
                let mut grad = vec![[0.0; 2]; q];
                for s in 0..2 {
                    for i in 0..p {
                        let c: f64 = (0..q).map(|j| map[i * q + j] * v[j][s]).sum();
                        let diff = c - if i == 0 { r[s] } else { 0.0 };
                        want += weights[i * 2 + s] * diff * diff;
                        for j in 0..q {
                            grad[j][s] += weights[i * 2 + s] * map[i * q + j] * diff;
                        }
                    }
                }
                let dev: Vec<[Lanes; 2]> = (0..packs)
                    .map(|c| {
                        std::array::from_fn(|s| {
                            Lanes::new(std::array::from_fn(|l| {
                                v[(c * LANES + l).min(q - 1)][s] - r[s]
                            }))
                        })
                    })
                    .collect();
                let mut y = vec![[Lanes::default(); 2]; packs];
                let mut scratch = vec![[[0.0; 1]; 2]; cost.scratch_len()];
                let got = cost.value_and_gradient(&dev, r, &mut scratch, &mut y);
                assert!(
                    (got - want).abs() <= 1e-12 * want,
                    "{p}x{q}: {got} vs {want}"
                );
                let scale = grad.iter().flatten().fold(0.0f64, |m, g| m.max(g.abs()));
                for j in 0..q {
                    for s in 0..2 {
                        let g = y[j / LANES][s].lane(j % LANES);
                        assert!((g - grad[j][s]).abs() <= 1e-12 * scale, "{p}x{q} grad");
                    }
                }
            }
        }
    }

    /// [`GramForm::LowRank`]'s `A^T (W_s (A v))` equals the dense `G_s v` (to 1e-12 of the
    /// largest output) at the sizes where [`GramForm::cheaper`] chooses it, and both leave the
    /// padding lanes zero; at `q = 5`, `p = 4` the dense form is the cheaper.
    #[test]
    fn low_rank_form_equals_the_dense_form() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        assert_eq!(GramForm::cheaper(4, 5), GramForm::Dense);
        for (p, q) in [(4, 9), (4, 15), (4, 25), (10, 21), (10, 25), (20, 69)] {
            assert_eq!(GramForm::cheaper(p, q), GramForm::LowRank, "{p}x{q}");
            let map: Vec<f64> = (0..p * q).map(|_| rng.random_range(-1.0..1.0)).collect();
            let weights: Vec<f64> = (0..p * 2).map(|_| rng.random_range(0.1..2.0)).collect();
            let dense = NodeCost::<2>::with_form(&map, &weights, q, GramForm::Dense);
            let low_rank = NodeCost::<2>::new(&map, &weights, q);
            assert_eq!(low_rank.form(), GramForm::LowRank);
            let packs = q.div_ceil(LANES);
            let mut scratch = vec![[[0.0; 3]; 2]; q];
            for _ in 0..20 {
                let values: Vec<[[Lanes; 3]; 2]> = (0..packs)
                    .map(|_| {
                        std::array::from_fn(|_| {
                            std::array::from_fn(|_| {
                                Lanes::new(std::array::from_fn(|_| rng.random_range(-3.0..3.0)))
                            })
                        })
                    })
                    .collect();
                let r = [rng.random_range(5.0..15.0), rng.random_range(-3.0..3.0)];
                let mut products = [
                    vec![[[Lanes::default(); 3]; 2]; packs],
                    vec![[[Lanes::default(); 3]; 2]; packs],
                ];
                for (cost, out) in [&dense, &low_rank].into_iter().zip(&mut products) {
                    cost.apply_gram(|c| values[c], r, &mut scratch, |c, a| out[c] = *a);
                }
                let lanes = |v: &[[[Lanes; 3]; 2]]| -> Vec<f64> {
                    v.iter()
                        .flatten()
                        .flatten()
                        .flat_map(|l| l.to_array())
                        .collect()
                };
                let (want, got) = (lanes(&products[0]), lanes(&products[1]));
                let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                for (k, (w, g)) in want.iter().zip(&got).enumerate() {
                    assert!(
                        (w - g).abs() <= 1e-12 * scale,
                        "{p}x{q} entry {k}: {g} vs {w}"
                    );
                    if (k / 3 / 2 / LANES) * LANES + k % LANES >= q {
                        assert!(*w == 0.0 && *g == 0.0, "{p}x{q} padding");
                    }
                }
            }
        }
    }
}
