//! Single shooting of the reformulated problem (26) with exact sensitivities: the forward pass
//! integrates every node with its local sensitivities and collects one quadratic model per
//! shooting interval; [`super::condense`] turns those into the knots' cost, gradient and
//! Gauss-Newton Hessian. Every buffer is sized at construction.

mod single_node;

use super::condense::{Condenser, LocalBlocks};
use super::control::{ControlCost, ControlGrid};
use super::cost::{trapezoid_weight, CostWeights, NodeCost};
use super::local::{interval_state_block, PointScratch, StateBlockScratch};
use super::reference::Reference;
use crate::model::lanes::{Lanes, ParamLanes, LANES};
use crate::model::{Model, Pair, PairParams};
use crate::propagate::{
    propagate_decoupled, rk4_step_with, rk4_tangent_step_of_pack, CoeffTrajectory, Collocation,
    PiecewiseLinear, Tangent, TimeGrid,
};

/// A discretised OCP seen as a function of the control knots `U`.
pub trait Shooting {
    /// Number of control knots.
    fn controls(&self) -> usize;

    /// The cost `K(U)` of eq. (25). With `derivatives`, also fills [`Shooting::gradient`]
    /// (`grad K / 2 = J^T rho + eps R M U`) and [`Shooting::hessian`] (the Gauss-Newton
    /// `J^T J + eps R M`, row-major, symmetric). Must not allocate.
    fn evaluate(&mut self, u: &[f64], derivatives: bool) -> f64;

    /// The first half of an evaluation with derivatives, for timing the two apart: the cost
    /// and whatever [`Shooting::condense`] needs (single shooting: the forward pass with
    /// sensitivities). `linearise` then `condense` is `evaluate(u, true)`.
    fn linearise(&mut self, u: &[f64]) -> f64 {
        self.evaluate(u, true)
    }

    /// The second half: the gradient and Hessian in the knots from the last
    /// [`Shooting::linearise`].
    fn condense(&mut self) {}

    /// Half the gradient of the last [`Shooting::evaluate`] with derivatives.
    fn gradient(&self) -> &[f64];

    /// Gauss-Newton Hessian (half the curvature) of the last evaluation with derivatives.
    fn hessian(&self) -> &[f64];

    /// Makes every later [`Shooting::condense`] also compute
    /// [`Shooting::initial_state_block`]. Returns whether the problem can (at start-up only:
    /// may allocate). The default: it cannot.
    fn track_initial_state(&mut self) -> bool {
        false
    }

    /// The block of the Gauss-Newton Hessian between the controls and the initial state of
    /// the last condensing, `controls() x NX` row-major: the half gradient at initial state
    /// `x0 + d` is `gradient() + M d` in the Gauss-Newton model (the initial-value embedding).
    /// Empty unless tracked.
    fn initial_state_block(&self) -> &[f64] {
        &[]
    }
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
/// Forward pass: in control interval `a` only the knots `a`, `a + 1` act, so every node carries
/// the *local* sensitivity of its state to its own state at the interval's start and to those two
/// knots (a [`Tangent`], `NX x (NX + 2)`), the nodes advancing [`LANES`] at a time in lockstep.
/// At each integrator point the running cost is a quadratic form in the node values
/// ([`NodeCost`]), so its gradient and Gauss-Newton Hessian in the local variables follow from
/// the tangents directly: `G_s` applied to the deviations and input gains, and the outer
/// products of the state sensitivities summed over the interval and weighted by `G_s` at its
/// end. [`LocalBlocks`] keeps the interval's transition, input gain and quadratic model;
/// [`Condenser`] sweeps them backwards into the knots.
pub struct DecoupledShooting<
    M,
    R,
    const NX: usize,
    const NU: usize = 1,
    const NW: usize = 2,
    const NG: usize = 3,
> {
    model: M,
    reference: R,
    colloc: Collocation<NX>,
    grid: ControlGrid,
    substeps: usize,
    weights: CostWeights<NX, NU>,
    coeff_weights: Vec<f64>,
    control: ControlCost,
    /// The time of the reference at the start of the horizon.
    t0: f64,
    /// The nodes' parameter vectors in packs of [`LANES`] (node `j` in pack `j / LANES`).
    params: Vec<ParamLanes>,
    /// `A`, row-major p x q.
    map: Vec<f64>,
    node_cost: NodeCost<NX>,
    /// Node states at the current point, per pack (padding lanes repeat the last node).
    states: Vec<[Lanes; NX]>,
    /// Node states and local sensitivities inside the current interval, per pack.
    tangents: Vec<Tangent<Lanes, NX, NW>>,
    /// The tangents after each integrator step of the last two intervals (`2 x substeps x
    /// packs`): a point's work runs after the next step is issued, so that it overlaps the
    /// integrator's dependency chain, and `Qxx` is summed over an interval at its end.
    record: Vec<Tangent<Lanes, NX, NW>>,
    /// Trapezoid weight of each step of the interval.
    point_weights: Vec<f64>,
    /// The hat functions' weights of the right knots at each substep's three RK4 stage times
    /// (no division in the loop: the divider also serves the model's square roots).
    stage_weights: Vec<[f64; 3]>,
    point: PointScratch<NX, NW, NG>,
    /// Scratch of [`interval_state_block`].
    state_block: StateBlockScratch<NX>,
    blocks: LocalBlocks<NX, NW>,
    condenser: Condenser<NX, NW>,
    hess: Vec<f64>,
    grad: Vec<f64>,
    /// `eps R M U` of the last evaluation.
    control_grad: Vec<f64>,
}

/// One RK4 step of every pack of states, two packs at a time (see [`Pair`]).
#[inline]
fn step_states<M: Model<NX, NU>, const NX: usize, const NU: usize>(
    model: &M,
    states: &mut [[Lanes; NX]],
    params: &[ParamLanes],
    h: f64,
    u: [[f64; NU]; 3],
) {
    let mut xs = states.chunks_exact_mut(2);
    let mut ps = params.chunks_exact(2);
    for (x, p) in (&mut xs).zip(&mut ps) {
        let pair: [Pair<Lanes>; NX] = std::array::from_fn(|s| Pair(x[0][s], x[1][s]));
        let next = rk4_step_with(model, &pair, &PairParams(&p[0], &p[1]), h, u);
        for s in 0..NX {
            (x[0][s], x[1][s]) = (next[s].0, next[s].1);
        }
    }
    for (x, p) in xs.into_remainder().iter_mut().zip(ps.remainder()) {
        *x = rk4_step_with(model, x, p, h, u);
    }
}

/// One RK4 step of every pack's state and local sensitivities from `from` into `to`, pack by
/// pack.
#[inline(always)]
fn step_tangents<M: Model<NX, NU>, const NX: usize, const NU: usize, const NW: usize>(
    model: &M,
    from: &[Tangent<Lanes, NX, NW>],
    to: &mut [Tangent<Lanes, NX, NW>],
    params: &[ParamLanes],
    h: f64,
    u: [[f64; NU]; 3],
    du: [[f64; NW]; 3],
) {
    for ((t, f), p) in to.iter_mut().zip(from).zip(params) {
        *t = tangent_step_of_pack(model, f, p, h, u, du);
    }
}

/// [`rk4_tangent_step_of_pack`] compiled on its own: its register allocation then does not
/// depend on the forward pass it is called from. Inlined into the pass and paired with the next
/// pack (so that two packs' stages interleave), the same instructions ran up to 20% slower or
/// faster from one build to the next as unrelated code moved; on its own, one pack at a time,
/// the pass is faster than the pair was (docs/performance.md, "Models with several inputs").
#[inline(never)]
fn tangent_step_of_pack<M: Model<NX, NU>, const NX: usize, const NU: usize, const NW: usize>(
    model: &M,
    from: &Tangent<Lanes, NX, NW>,
    p: &ParamLanes,
    h: f64,
    u: [[f64; NU]; 3],
    du: [[f64; NW]; 3],
) -> Tangent<Lanes, NX, NW> {
    // A pack that holds one node (its padding lanes repeat it) carries its tangent's columns
    // in its lanes.
    rk4_tangent_step_of_pack(model, from, p, h, u, du, p.used() == 1)
}

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> DecoupledShooting<M, R, NX> {
    /// Sizes every buffer for a problem of one input ([`DecoupledShooting::with_inputs`]).
    pub fn new(
        model: M,
        reference: R,
        colloc: Collocation<NX>,
        grid: ControlGrid,
        substeps: usize,
        weights: CostWeights<NX>,
    ) -> Self {
        Self::with_inputs(model, reference, colloc, grid, substeps, weights)
    }
}

impl<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
    > DecoupledShooting<M, R, NX, NU, NW, NG>
{
    /// Sizes every buffer for a problem of `NU` inputs. `NW = 2 NU` (an interval's two knots
    /// of every input) and `NG = NW + 1` follow from `NU` (Rust's const generics cannot
    /// compute them, so the type names them; a model's alias does once, e.g.
    /// `DecoupledShooting<Cstr, Setpoint<4>, 4, 2, 4, 5>`). One input: [`DecoupledShooting::new`].
    pub fn with_inputs(
        model: M,
        reference: R,
        colloc: Collocation<NX>,
        grid: ControlGrid,
        substeps: usize,
        weights: CostWeights<NX, NU>,
    ) -> Self {
        const { assert!(NW == 2 * NU && NG == NW + 1, "NW = 2 NU, NG = NW + 1") };
        let n = grid.knots() * NU;
        let (q, p) = (colloc.nodes(), colloc.basis_len());
        let coeff_weights = weights.coefficient_weights(&colloc.norms);
        let map: Vec<f64> = (0..p * q).map(|k| colloc.map[(k / q, k % q)]).collect();
        let packs = q.div_ceil(LANES);
        let zero = [Lanes::default(); NX];
        let node_cost = NodeCost::new(&map, &coeff_weights, q);
        Self {
            point: PointScratch::new(&node_cost),
            node_cost,
            coeff_weights,
            control: weights.control_cost(&grid),
            model,
            reference,
            params: ParamLanes::pack_all(&colloc.params),
            map,
            states: vec![zero; packs],
            tangents: vec![Tangent::start(zero); packs],
            record: vec![Tangent::start(zero); 2 * substeps * packs],
            point_weights: vec![0.0; substeps],
            stage_weights: (0..substeps)
                .map(|sub| {
                    let ss = substeps as f64;
                    [
                        sub as f64 / ss,
                        (sub as f64 + 0.5) / ss,
                        (sub as f64 + 1.0) / ss,
                    ]
                })
                .collect(),
            state_block: StateBlockScratch::new(q, substeps),
            blocks: LocalBlocks::new(grid.intervals, q),
            condenser: Condenser::new(q),
            hess: vec![0.0; n * n],
            grad: vec![0.0; n],
            control_grad: vec![0.0; n],
            colloc,
            grid,
            substeps,
            weights,
            t0: 0.0,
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
        self.node_cost.update(&self.map, &self.coeff_weights);
        true
    }

    /// The intervals' local models of the last [`Shooting::linearise`]: the node states at every
    /// shooting node, the transitions `Phi_a` and input gains `Gamma_a` (with which any function
    /// of the node states at the shooting nodes can be linearised in the knots), and the cost's
    /// quadratic blocks.
    pub fn local_blocks(&self) -> &LocalBlocks<NX, NW> {
        &self.blocks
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

    /// What the cost tracks.
    pub fn reference(&self) -> &R {
        &self.reference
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

    /// The input applied just before the horizon starts (one per input), from which the rate
    /// penalty weighs the first knot's change ([`ControlCost::set_previous`]); `None`: none.
    pub fn set_previous_input(&mut self, u: Option<&[f64]>) {
        self.control.set_previous(u);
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

    /// The nodes' initial states, per pack (padding lanes repeat the last node).
    fn load_initial_states(&mut self) {
        let q = self.colloc.nodes();
        for (k, x) in self.states.iter_mut().enumerate() {
            *x = std::array::from_fn(|s| {
                Lanes::new(std::array::from_fn(|l| {
                    self.colloc.x0[(k * LANES + l).min(q - 1)][s]
                }))
            });
        }
    }

    /// The stage controls of substep `sub` of interval `a` (hat functions, eq. 20) and their
    /// derivatives in the interval's two knots of every input (`w_a`, knot by knot: control
    /// parameter `m` is input `m % NU` at knot `a + m / NU`).
    #[inline(always)]
    fn stage_controls(&self, u: &[f64], a: usize, sub: usize) -> ([[f64; NU]; 3], [[f64; NW]; 3]) {
        let w = self.stage_weights[sub];
        let (left, right) = (&u[a * NU..(a + 1) * NU], &u[(a + 1) * NU..(a + 2) * NU]);
        (
            w.map(|w| std::array::from_fn(|j| (1.0 - w) * left[j] + w * right[j])),
            w.map(|w| std::array::from_fn(|m| if m < NU { 1.0 - w } else { w })),
        )
    }

    /// The reference and the trapezoid weight of integrator point `k` on the grid `tg`.
    #[inline(always)]
    fn point_reference_and_weight(&self, k: usize, tg: TimeGrid) -> ([f64; NX], f64) {
        (
            self.reference.value(self.t0 + tg.time(k)),
            trapezoid_weight(k, tg.steps, tg.h),
        )
    }

    /// The running cost at integrator point `k` of the states in `states`.
    fn cost_at_states(&mut self, k: usize) -> f64 {
        let (r, c) = self.point_reference_and_weight(k, self.time_grid());
        let states = &self.states;
        self.point.point_cost(&self.node_cost, |p| states[p], r, c)
    }

    /// The record of step `t` of interval `a`.
    fn record_slot(&self, a: usize, t: usize) -> std::ops::Range<usize> {
        let packs = self.states.len();
        let start = ((a % 2) * self.substeps + t) * packs;
        start..start + packs
    }

    /// The work of integrator point `k + 1` (after step `k`): its running cost and share of the
    /// interval's model; after an interval's last point, the interval's blocks.
    #[inline(always)]
    fn point_work(&mut self, k: usize, tg: TimeGrid) -> f64 {
        let (a, t) = (k / self.substeps, k % self.substeps);
        if t == 0 {
            self.point.start_interval();
        }
        let (r, c) = self.point_reference_and_weight(k + 1, tg);
        self.point_weights[t] = c;
        let at = self.record_slot(a, t);
        let value = self
            .point
            .add_point(&self.node_cost, &self.record[at], r, c);
        if t + 1 == self.substeps {
            self.finish_interval(a);
        }
        value
    }

    /// Interval `a`'s transitions, `Qxx` and sums into the local blocks.
    fn finish_interval(&mut self, a: usize) {
        let packs = self.states.len();
        let first = self.record_slot(a, 0).start;
        let points = &self.record[first..first + self.substeps * packs];
        let mut block = self.blocks.interval_mut(a);
        let last = &points[(self.substeps - 1) * packs..];
        for (k, tan) in last.iter().enumerate() {
            (block.states[k], block.phi[k], block.gamma[k]) = (tan.x, tan.dx, tan.dw);
            self.states[k] = tan.x;
        }
        interval_state_block(
            &self.node_cost,
            points,
            &self.point_weights,
            &mut self.state_block,
            block.qxx,
        );
        self.point.finish(&mut block);
    }

    /// eq. (25), last term; keeps its half gradient for
    /// [`DecoupledShooting::add_control_derivatives`].
    fn control_cost(&mut self, u: &[f64]) -> f64 {
        self.control.value(u, &mut self.control_grad)
    }

    fn add_control_derivatives(&mut self) {
        self.control
            .add_derivatives(&self.control_grad, &mut self.grad, &mut self.hess);
    }
}

impl<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
    > DecoupledShooting<M, R, NX, NU, NW, NG>
{
    /// [`Shooting::linearise`] compiled with AVX-512VL: the same four-lane arithmetic, with the
    /// 32 vector registers that EVEX encoding reaches instead of 16, so that the pair of packs'
    /// RK4 stages and tangents do not spill to the stack.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512vl")]
    fn linearise_wide_registers(&mut self, u: &[f64]) -> f64 {
        self.forward_pass(u)
    }

    /// The forward pass with local sensitivities and the points' share of the interval models:
    /// [`Shooting::linearise`] as the portable build compiles it.
    #[inline(always)]
    pub(crate) fn forward_pass(&mut self, u: &[f64]) -> f64 {
        debug_assert_eq!(u.len(), self.grid.knots() * NU);
        self.load_initial_states();
        // At t = 0 the states do not depend on the controls: cost only.
        let mut cost = self.cost_at_states(0);
        let (intervals, substeps) = (self.grid.intervals, self.substeps);
        let tg = self.time_grid();
        for k in 0..intervals * substeps {
            let (a, t) = (k / substeps, k % substeps);
            if t == 0 {
                // The interval starts where the last one ended (its last record), or at x0.
                let previous = (a > 0).then(|| self.record_slot(a - 1, substeps - 1));
                for (k, tan) in self.tangents.iter_mut().enumerate() {
                    let x = match &previous {
                        Some(r) => self.record[r.start + k].x,
                        None => self.states[k],
                    };
                    *tan = Tangent::start(x);
                }
            }
            let (uv, du) = self.stage_controls(u, a, t);
            // Step from the interval's start (t = 0) or the previous record into this one.
            let at = self.record_slot(a, t);
            let (before, rest) = self.record.split_at_mut(at.start);
            let from = if t == 0 {
                &self.tangents[..]
            } else {
                &before[at.start - at.len()..]
            };
            step_tangents(
                &self.model,
                from,
                &mut rest[..at.len()],
                &self.params,
                tg.h,
                uv,
                du,
            );
            // The previous point's work, independent of the step just issued.
            if k > 0 {
                cost += self.point_work(k - 1, tg);
            }
        }
        cost += self.point_work(intervals * substeps - 1, tg);
        cost + self.control_cost(u)
    }
}

impl<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
    > Shooting for DecoupledShooting<M, R, NX, NU, NW, NG>
{
    fn controls(&self) -> usize {
        self.grid.knots() * NU
    }

    fn evaluate(&mut self, u: &[f64], derivatives: bool) -> f64 {
        if derivatives {
            let cost = self.linearise(u);
            self.condense();
            return cost;
        }
        debug_assert_eq!(u.len(), self.grid.knots() * NU);
        self.load_initial_states();
        let h = self.time_grid().h;
        let mut cost = self.cost_at_states(0);
        for a in 0..self.grid.intervals {
            for sub in 0..self.substeps {
                let (uv, _) = self.stage_controls(u, a, sub);
                step_states(&self.model, &mut self.states, &self.params, h, uv);
                cost += self.cost_at_states(a * self.substeps + sub + 1);
            }
        }
        cost + self.control_cost(u)
    }

    fn linearise(&mut self, u: &[f64]) -> f64 {
        if self.has_single_node() {
            return self.single_node_pass(u);
        }
        // Several packs run as pairs, whose working set outgrows 16 registers; one pack's fits
        // (measured: one pack is faster without).
        #[cfg(target_arch = "x86_64")]
        if self.states.len() > 1 && std::arch::is_x86_feature_detected!("avx512vl") {
            // SAFETY: the CPU has the features the function is compiled for.
            return unsafe { self.linearise_wide_registers(u) };
        }
        self.forward_pass(u)
    }

    fn condense(&mut self) {
        self.condenser
            .condense(&self.blocks, &mut self.hess, &mut self.grad);
        self.add_control_derivatives();
    }

    fn gradient(&self) -> &[f64] {
        &self.grad
    }

    fn hessian(&self) -> &[f64] {
        &self.hess
    }

    fn track_initial_state(&mut self) -> bool {
        self.condenser.track_initial_state(self.grid.knots());
        true
    }

    fn initial_state_block(&self) -> &[f64] {
        self.condenser.initial_state_block()
    }
}

impl<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
    > Trajectory for DecoupledShooting<M, R, NX, NU, NW, NG>
{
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

    /// `d x~_1s(T) / dU` into `row` (one entry per decision variable) from the last evaluation with
    /// derivatives.
    fn end_mean_jacobian(&self, s: usize, row: &mut [f64]);
}

impl<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
    > EndMean<NX> for DecoupledShooting<M, R, NX, NU, NW, NG>
{
    fn free_reference(&mut self) {
        self.coeff_weights[..NX].fill(0.0);
        self.node_cost.update(&self.map, &self.coeff_weights);
    }

    /// eq. (15) at `T`: the first row of `A` applied to the node states.
    fn end_mean(&self) -> [f64; NX] {
        let mut mean = [0.0; NX];
        for j in 0..self.colloc.nodes() {
            let x = &self.states[j / LANES];
            for s in 0..NX {
                mean[s] += self.map[j] * x[s].lane(j % LANES);
            }
        }
        mean
    }

    /// The first row of `A` on the nodes' end-state sensitivities, swept back through the
    /// intervals' transitions (as [`Condenser`] sweeps the cost).
    fn end_mean_jacobian(&self, s: usize, row: &mut [f64]) {
        let packs = self.blocks.packs();
        let q = self.colloc.nodes();
        row.fill(0.0);
        // adjoint[k][pack]: d x~_1s(T) / d x_k(start of the interval) per node.
        // Offline only (section IV.B), so a small allocation is fine here.
        let mut adjoint = vec![[Lanes::default(); NX]; packs];
        for j in 0..q {
            adjoint[j / LANES][s].set_lane(j % LANES, self.map[j]);
        }
        for a in (0..self.grid.intervals).rev() {
            let (phi, gamma) = (self.blocks.phi(a), self.blocks.gamma(a));
            for m in 0..NW {
                let mut acc = Lanes::default();
                for c in 0..packs {
                    for k in 0..NX {
                        acc = acc + gamma[c][k][m] * adjoint[c][k];
                    }
                }
                row[a * NU + m] += acc.sum();
            }
            for c in 0..packs {
                let old = adjoint[c];
                for l in 0..NX {
                    let mut v = phi[c][0][l] * old[0];
                    for k in 1..NX {
                        v = v + phi[c][k][l] * old[k];
                    }
                    adjoint[c][l] = v;
                }
            }
        }
    }
}
