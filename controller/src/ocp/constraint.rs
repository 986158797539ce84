//! Chance constraints on the uncertain states at the shooting nodes, from the gPC expansion, and
//! their linearisation in the knots for the Gauss-Newton QP.
//!
//! A constraint bounds one state (or its error against the reference) at every shooting node of
//! its plant-time window, to hold with probability `p`:
//!
//! - `moment`: `mean + kappa std <= upper` (and/or `mean - kappa std >= lower`), mean and
//!   variance of eq. (6) from the coefficients of eq. (15). In the QP the coefficients are affine
//!   in the step `d` (`c = c0 + S d`), so the constraint is a second-order cone,
//!   `kappa ||W (c0_1 + S_1 d)|| <= upper - (m0 + s^T d)`, `W = diag(<Psi_i^2>)^(1/2)` over the
//!   non-constant basis functions. `kappa = sqrt(p / (1 - p))` (Cantelli's one-sided inequality:
//!   it holds for every distribution with that mean and variance) or the normal quantile;
//! - `nodes`: the bound at every quadrature node (linear rows): robust over the nodes;
//! - `mean`: on the expected value only (one linear row);
//! - `quantile`: the mean tightened by a back-off, `mean + (q_p - mean) <= upper` (and
//!   `mean - (mean - q_{1-p}) >= lower`), one linear row, where `q_p` is the empirical
//!   `p`-quantile of the expansion over a fixed set of quasi-random germ samples
//!   ([`GermSamples`]), recomputed at every linearisation from the current coefficients. The
//!   back-off is held fixed in the QP (the row is linear in the step); it is what the expansion
//!   itself says the spread costs at `p`, where Cantelli's `kappa` assumes the worst
//!   distribution with that variance.
//!
//! Every (constraint, side, shooting node) is one *group* with one slack (soft constraints): a
//! cone, or one linear row per node (`nodes`), or one row (`mean`, or any method when the
//! expansion is a single point, as the nominal MPC's). Groups outside the window are kept in the
//! QP (its sparsity pattern is fixed) with trivially satisfied data.
//!
//! The rows need the sensitivity of every node state at every shooting node to every knot: the
//! forward recursion `S_{a+1} = Phi_a S_a + Gamma_a [e_a; e_{a+1}]`, `S_0 = 0` (the initial
//! state is measured), on the intervals' transitions and input gains of the last
//! linearisation ([`LocalBlocks`]); `O(N^2 q)`.

use super::condense::LocalBlocks;
use super::control::ControlGrid;
use super::reference::Reference;
use crate::model::lanes::{Lanes, LANES};
use crate::pce::germ::{sample_quantile, GermSamples, SampleQuantile};
pub use crate::pce::normal::{normal_cdf, normal_quantile};
use crate::pce::Chaos;
use crate::propagate::Collocation;
use serde::{Deserialize, Serialize};

/// The state a constraint bounds: a component of the model's state, or its deviation from the
/// reference (`<name>_error` in the configuration).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConstrainedState {
    /// The state component.
    pub component: usize,
    /// Whether the reference is subtracted.
    pub error: bool,
    /// The state's name (the model's, e.g. `angle`, `T_R`).
    pub state: &'static str,
}

impl ConstrainedState {
    /// The drivetrain's angle, rad.
    pub const ANGLE: Self = Self::of(0, "angle", false);
    /// The drivetrain's speed, rad/s.
    pub const SPEED: Self = Self::of(1, "speed", false);
    /// The angle minus the reference angle of eq. (29), rad.
    pub const ANGLE_ERROR: Self = Self::of(0, "angle", true);
    /// The speed minus the reference speed, rad/s.
    pub const SPEED_ERROR: Self = Self::of(1, "speed", true);

    /// State `component`, named `state`, or its error.
    pub const fn of(component: usize, state: &'static str, error: bool) -> Self {
        Self {
            component,
            error,
            state,
        }
    }

    /// Parses a configuration name among `states` (a model's state names): a state's name, or
    /// the name followed by `_error` for its deviation from the reference.
    pub fn parse(name: &str, states: &[&'static str]) -> Option<Self> {
        let find = |n: &str| states.iter().position(|s| *s == n);
        if let Some(k) = find(name) {
            return Some(Self::of(k, states[k], false));
        }
        let k = find(name.strip_suffix("_error")?)?;
        Some(Self::of(k, states[k], true))
    }

    /// The state component.
    pub fn component(self) -> usize {
        self.component
    }

    /// Whether the reference is subtracted.
    pub fn is_error(self) -> bool {
        self.error
    }

    /// The config spelling (`speed`, `angle_error`, `T_R`, ...).
    pub fn name(self) -> String {
        match self.error {
            true => format!("{}_error", self.state),
            false => self.state.to_string(),
        }
    }

    /// The constrained value of a state `x` at plant time `t` against `reference`.
    pub fn value<R: Reference<NX>, const NX: usize>(
        self,
        x: [f64; NX],
        t: f64,
        reference: &R,
    ) -> f64 {
        let s = self.component;
        if self.error {
            x[s] - reference.value(t)[s]
        } else {
            x[s]
        }
    }
}

/// How a constraint is imposed on the expansion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConstraintMethod {
    /// Mean +- kappa std within the bound: a second-order cone in the QP.
    #[default]
    Moment,
    /// The bound at every quadrature node: linear rows, robust over the nodes.
    Nodes,
    /// The bound on the expected value only.
    Mean,
    /// The bound on the mean tightened by the back-off to the expansion's empirical quantile
    /// over quasi-random germ samples: one linear row.
    Quantile,
}

impl ConstraintMethod {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Moment => "moment",
            Self::Nodes => "nodes",
            Self::Mean => "mean",
            Self::Quantile => "quantile",
        }
    }
}

/// How the moment method turns the probability into a multiple of the standard deviation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tightening {
    /// Cantelli's one-sided inequality, `kappa = sqrt(p / (1 - p))`: distribution-free.
    #[default]
    Cantelli,
    /// The normal quantile, `kappa = Phi^-1(p)`: exact for a Gaussian state only.
    Gaussian,
}

impl Tightening {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cantelli => "cantelli",
            Self::Gaussian => "gaussian",
        }
    }

    /// `kappa` for a one-sided probability `p` in (0, 1).
    pub fn kappa(self, p: f64) -> f64 {
        match self {
            Self::Cantelli => cantelli_kappa(p),
            Self::Gaussian => normal_quantile(p),
        }
    }

    /// The probability this tightening assigns to `mean + lambda std <= bound` holding when the
    /// bound is `lambda` standard deviations from the mean: Cantelli's lower bound
    /// `lambda^2 / (1 + lambda^2)` (0 for `lambda <= 0`), or `Phi(lambda)`.
    pub fn probability(self, lambda: f64) -> f64 {
        match self {
            Self::Cantelli if lambda <= 0.0 => 0.0,
            Self::Cantelli => lambda * lambda / (1.0 + lambda * lambda),
            Self::Gaussian => normal_cdf(lambda),
        }
    }
}

/// Cantelli's one-sided inequality `P(X - mu >= k sigma) <= 1 / (1 + k^2)`: the `kappa` with
/// which `mu + kappa sigma <= b` implies `P(X <= b) >= p`, `sqrt(p / (1 - p))`.
pub fn cantelli_kappa(p: f64) -> f64 {
    (p / (1.0 - p)).sqrt()
}

/// The mean and variance of one output from its gPC coefficients, eq. (6): `mean = c_1 <Psi_1^2>`
/// and `variance = sum_{i > 1} c_i^2 <Psi_i^2>` (`Psi_1 = 1`, so `<Psi_1^2> = 1` and the second
/// moment minus the squared mean leaves the non-constant terms).
pub fn moments(coefficients: &[f64], norms: &[f64]) -> (f64, f64) {
    let mean = coefficients[0] * norms[0];
    let var = coefficients[1..]
        .iter()
        .zip(&norms[1..])
        .map(|(c, n)| c * c * n)
        .sum();
    (mean, var)
}

/// One chance constraint as the OCP sees it (the config's `[[constraint]]`, checked).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChanceConstraint {
    /// The bounded state.
    pub state: ConstrainedState,
    /// Upper bound, physical units.
    pub upper: Option<f64>,
    /// Lower bound.
    pub lower: Option<f64>,
    /// Probability that the constraint holds at each shooting node, in (0, 1).
    pub probability: f64,
    /// How it is imposed.
    pub method: ConstraintMethod,
    /// The moment method's tightening.
    pub tightening: Tightening,
    /// Start of the plant-time window, s.
    pub from: f64,
    /// End of the window (exclusive), s.
    pub until: f64,
    /// Penalty per unit of slack added to the cost `K`; `None`: a hard constraint.
    pub slack_weight: Option<f64>,
    /// Germ samples of the `quantile` method's back-off (unused by the others).
    pub samples: usize,
}

/// The `quantile` method's least default number of germ samples.
pub const DEFAULT_QUANTILE_SAMPLES: usize = 256;

/// The `quantile` method's default number of germ samples for a side that holds with
/// probability `p`: [`DEFAULT_QUANTILE_SAMPLES`], or the power of two that puts 8 samples
/// beyond the quantile where `p` needs more (1024 at 0.99, 8192 at 0.999).
pub fn default_quantile_samples(p: f64) -> usize {
    let beyond = (8.0 / (1.0 - p)).ceil().min(MAX_QUANTILE_SAMPLES as f64) as usize;
    beyond.next_power_of_two().max(DEFAULT_QUANTILE_SAMPLES)
}

/// The most germ samples a `quantile` constraint may take.
pub const MAX_QUANTILE_SAMPLES: usize = 65_536;

impl ChanceConstraint {
    /// The probability each side must hold with: `p`, or with both bounds `1 - (1 - p) / 2`
    /// per side, so that both together hold with at least `p` (the union bound).
    pub fn side_probability(&self) -> f64 {
        if self.upper.is_some() && self.lower.is_some() {
            1.0 - 0.5 * (1.0 - self.probability)
        } else {
            self.probability
        }
    }

    /// The moment method's `kappa` (per side).
    pub fn kappa(&self) -> f64 {
        self.tightening.kappa(self.side_probability())
    }

    /// Whether plant time `t` lies in the window `[from, until)`.
    pub fn active_at(&self, t: f64) -> bool {
        self.from <= t && t < self.until
    }

    /// How far a value lies outside the bounds (0 inside).
    pub fn excess(&self, v: f64) -> f64 {
        let above = self.upper.map_or(0.0, |u| v - u);
        let below = self.lower.map_or(0.0, |l| l - v);
        above.max(below).max(0.0)
    }

    /// The sides present: `true` for the upper bound, `false` for the lower, with the bound.
    fn sides(&self) -> impl Iterator<Item = (bool, f64)> {
        self.upper
            .map(|u| (true, u))
            .into_iter()
            .chain(self.lower.map(|l| (false, l)))
    }
}

/// What a group of rows is in the QP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GroupKind {
    /// Linear rows `a^T d - e <= beta`, `first..first + count` of the linear rows.
    Linear {
        /// First linear row.
        first: usize,
        /// Rows (nodes for `nodes`, else 1).
        count: usize,
    },
    /// The cone `||zc + zs d|| <= beta - s^T d + e`, cone `index`.
    Cone {
        /// Cone index.
        index: usize,
    },
}

/// One (constraint, side, shooting node): its rows and its slack.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Group {
    /// Index of the constraint.
    pub constraint: usize,
    /// The upper (true) or the lower bound.
    pub upper: bool,
    /// The shooting node `k` in `1..=N` (plan time `k Delta`): its state depends on the knots
    /// `0..=k`.
    pub node: usize,
    /// The rows.
    pub kind: GroupKind,
    /// Its slack variable (soft constraints), an index among the slacks.
    pub slack: Option<usize>,
    /// Slack penalty in the QP's units (the QP models `K / 2`): half the constraint's weight.
    pub penalty: f64,
}

/// The constraint rows of one linearisation, sized at construction: every group's data in the
/// QP's form, its current value and whether it is inside its window.
#[derive(Clone, Debug)]
pub struct ConstraintRows {
    constraints: Vec<ChanceConstraint>,
    groups: Vec<Group>,
    /// Decision variables `n = NU (N + 1)` (every input's knots, knot by knot).
    knots: usize,
    /// Inputs `NU`.
    inputs: usize,
    /// States `NX`.
    states: usize,
    intervals: usize,
    nodes: usize,
    basis: usize,
    /// Whether the expansion is a single point (every method is then the one linear row).
    point: bool,
    /// Linear rows: `a` (row-major, `knots` each) and `beta`.
    lin_a: Vec<f64>,
    lin_beta: Vec<f64>,
    /// Cones: `s` (`knots` each), `beta`, `zc` (`basis - 1` each), `zs` (`(basis - 1) x knots`).
    cone_s: Vec<f64>,
    cone_beta: Vec<f64>,
    cone_zc: Vec<f64>,
    cone_zs: Vec<f64>,
    /// Per group: inside the window, and the constraint's value (`<= 0`: holds) at the
    /// linearisation point.
    active: Vec<bool>,
    value: Vec<f64>,
    /// The columns of the sensitivities: the knots, then (when the rows track the initial
    /// state, [`ConstraintRows::track_initial_state`]) one per component of the initial state.
    cols: usize,
    /// The rows' derivatives in the initial state (empty unless tracked): per linear row, per
    /// cone its `s` and its `zs` (`(basis - 1) x states`), `states` entries each.
    lin_x0: Vec<f64>,
    cone_s_x0: Vec<f64>,
    cone_zs_x0: Vec<f64>,
    /// Sensitivities of the node states at the shooting nodes to the knots (and the initial
    /// state), per pack and state: `[((a * packs + c) * cols + col) * NX + k]`.
    sens: Vec<Lanes>,
    /// Scratch: node values and their sensitivities (`cols` each), coefficients and theirs.
    y: Vec<f64>,
    dy: Vec<f64>,
    coef: Vec<f64>,
    dcoef: Vec<f64>,
    /// Mean and standard deviation of each group's state at the last linearisation (moment
    /// groups and single points; NaN for the others).
    mean: Vec<f64>,
    std: Vec<f64>,
    /// Per cone or quantile group: the group of the same method on the opposite side of the
    /// same state at the same shooting node (the other bound of a band), if there is one.
    partner: Vec<Option<usize>>,
    /// Per constraint: the `quantile` method's germ samples (none for the other methods and
    /// for a single-point expansion).
    germs: Vec<Option<GermSamples>>,
    /// Scratch: the expansion at the germ samples, their order, a row's gradient.
    draws: Vec<f64>,
    order: Vec<usize>,
    grad: Vec<f64>,
    /// Per group: the back-off of the last linearisation (0 but for `quantile` groups).
    backoff: Vec<f64>,
}

/// The share of a band's width that the tightening of both its sides may take at a shooting
/// node: where `(kappa_upper + kappa_lower) std` is wider, both kappas shrink to fit, and the
/// rest of the band is left to the mean.
pub const BAND_SHARE: f64 = 0.8;

/// For each tightened group (a cone, or a `quantile` row), the opposite side's group of the
/// same kind on the same state and shooting node with the tightest bound.
fn band_partners(constraints: &[ChanceConstraint], groups: &[Group]) -> Vec<Option<usize>> {
    let bound = |g: &Group| {
        let c = &constraints[g.constraint];
        if g.upper { c.upper } else { c.lower }.unwrap_or(f64::NAN)
    };
    let tightened = |g: &Group| match g.kind {
        GroupKind::Cone { .. } => Some(ConstraintMethod::Moment),
        _ if constraints[g.constraint].method == ConstraintMethod::Quantile => {
            Some(ConstraintMethod::Quantile)
        }
        _ => None,
    };
    groups
        .iter()
        .map(|g| {
            let state = constraints[g.constraint].state;
            let opposite = groups.iter().enumerate().filter(|(_, h)| {
                tightened(g).is_some()
                    && tightened(g) == tightened(h)
                    && h.upper != g.upper
                    && h.node == g.node
                    && constraints[h.constraint].state == state
            });
            // The tightest opposite bound: the highest lower bound, the lowest upper bound.
            let key = |h: &Group| if h.upper { -bound(h) } else { bound(h) };
            opposite
                .max_by(|a, b| key(a.1).total_cmp(&key(b.1)))
                .map(|(i, _)| i)
        })
        .collect()
}

impl ConstraintRows {
    /// The rows of `constraints` on a control grid of `grid.intervals` intervals of `inputs`
    /// inputs, for a model of `states` states, with `nodes` quadrature nodes and `basis` basis
    /// functions. Allocates here only.
    pub fn new(
        constraints: &[ChanceConstraint],
        grid: ControlGrid,
        (states, inputs): (usize, usize),
        nodes: usize,
        basis: usize,
    ) -> Self {
        let (intervals, knots) = (grid.intervals, grid.knots() * inputs);
        let point = nodes == 1 || basis == 1;
        let mut groups = Vec::new();
        let (mut lin, mut cones, mut slacks) = (0, 0, 0);
        for (ci, c) in constraints.iter().enumerate() {
            for (upper, _) in c.sides() {
                for node in 1..=intervals {
                    let kind = match (point, c.method) {
                        (false, ConstraintMethod::Moment) => {
                            cones += 1;
                            GroupKind::Cone { index: cones - 1 }
                        }
                        (false, ConstraintMethod::Nodes) => {
                            lin += nodes;
                            GroupKind::Linear {
                                first: lin - nodes,
                                count: nodes,
                            }
                        }
                        _ => {
                            lin += 1;
                            GroupKind::Linear {
                                first: lin - 1,
                                count: 1,
                            }
                        }
                    };
                    let slack = c.slack_weight.map(|_| {
                        slacks += 1;
                        slacks - 1
                    });
                    groups.push(Group {
                        constraint: ci,
                        upper,
                        node,
                        kind,
                        slack,
                        penalty: 0.5 * c.slack_weight.unwrap_or(0.0),
                    });
                }
            }
        }
        let packs = nodes.div_ceil(LANES);
        let z = basis.saturating_sub(1);
        let g = groups.len();
        Self {
            constraints: constraints.to_vec(),
            knots,
            inputs,
            states,
            intervals,
            nodes,
            basis,
            point,
            lin_a: vec![0.0; lin * knots],
            lin_beta: vec![1.0; lin],
            cone_s: vec![0.0; cones * knots],
            cone_beta: vec![1.0; cones],
            cone_zc: vec![0.0; cones * z],
            cone_zs: vec![0.0; cones * z * knots],
            active: vec![false; g],
            value: vec![f64::NEG_INFINITY; g],
            cols: knots,
            lin_x0: Vec::new(),
            cone_s_x0: Vec::new(),
            cone_zs_x0: Vec::new(),
            sens: vec![Lanes::default(); intervals * packs * knots * states],
            y: vec![0.0; nodes],
            dy: vec![0.0; nodes * knots],
            coef: vec![0.0; basis],
            dcoef: vec![0.0; basis * knots],
            mean: vec![f64::NAN; g],
            std: vec![f64::NAN; g],
            partner: band_partners(constraints, &groups),
            germs: vec![None; constraints.len()],
            draws: Vec::new(),
            order: Vec::new(),
            grad: vec![0.0; knots],
            backoff: vec![0.0; g],
            groups,
        }
    }

    /// The `quantile` constraints' germ samples from `chaos` (the expansion the rows are built
    /// on: its basis size must be the rows'). Without this, or on a single-point expansion,
    /// their back-off is 0 (the `mean` row). Allocates.
    pub fn with_germ(mut self, chaos: &Chaos) -> Self {
        assert_eq!(chaos.len(), self.basis, "the expansion of the rows");
        if self.point {
            return self;
        }
        for (germ, c) in self.germs.iter_mut().zip(&self.constraints) {
            if c.method == ConstraintMethod::Quantile {
                *germ = Some(GermSamples::new(chaos, c.samples));
            }
        }
        let most = self.germs.iter().flatten().map(GermSamples::len).max();
        self.draws = vec![0.0; most.unwrap_or(0)];
        self.order = vec![0; most.unwrap_or(0)];
        self
    }

    /// Carries the node states' sensitivities to the initial state (every node starts from
    /// the same state) beside the knots', so that [`ConstraintRows::embed`] can move the rows
    /// to a measured initial state without a new linearisation (a split real-time
    /// iteration's feedback). At start-up only (allocates).
    pub fn track_initial_state(&mut self) {
        let (n, nx) = (self.knots, self.states);
        if self.cols == n + nx {
            return;
        }
        self.cols = n + nx;
        let (lin, cones, z) = (self.lin_beta.len(), self.cone_beta.len(), self.basis - 1);
        let packs = self.nodes.div_ceil(LANES);
        self.lin_x0 = vec![0.0; lin * nx];
        self.cone_s_x0 = vec![0.0; cones * nx];
        self.cone_zs_x0 = vec![0.0; cones * z * nx];
        self.sens = vec![Lanes::default(); self.intervals * packs * self.cols * nx];
        self.dy = vec![0.0; self.nodes * self.cols];
        self.dcoef = vec![0.0; self.basis * self.cols];
        self.grad = vec![0.0; self.cols];
    }

    /// Whether the rows carry their derivatives in the initial state.
    pub fn tracks_initial_state(&self) -> bool {
        self.cols > self.knots
    }

    /// Moves the rows of the last [`ConstraintRows::build`] from the initial state it was
    /// linearised at to one `dx0` away, to first order (the initial-value embedding of the
    /// constraints, as `GaussNewton::feedback` embeds the gradient): every row's constant
    /// (`beta`, and a cone's `zc`) by its derivative in the initial state times `dx0`, and the
    /// groups' values with them. The rows' coefficients in the knots stay the
    /// linearisation's, and so does a cone's kappa (shrunk on a narrow band, see
    /// `BAND_SHARE`), as in its rows in the knots. Call once per build; needs
    /// [`ConstraintRows::track_initial_state`]. Allocates nothing.
    pub fn embed(&mut self, dx0: &[f64]) {
        let nx = self.states;
        debug_assert!(self.tracks_initial_state() && dx0.len() == nx);
        let dot = |a: &[f64]| a.iter().zip(dx0).map(|(a, d)| a * d).sum::<f64>();
        let z = self.basis - 1;
        for gi in 0..self.groups.len() {
            if !self.active[gi] {
                continue;
            }
            self.value[gi] = match self.groups[gi].kind {
                GroupKind::Linear { first, count } => {
                    let mut worst = f64::NEG_INFINITY;
                    for r in first..first + count {
                        self.lin_beta[r] -= dot(&self.lin_x0[r * nx..(r + 1) * nx]);
                        worst = worst.max(-self.lin_beta[r]);
                    }
                    worst
                }
                GroupKind::Cone { index } => {
                    self.cone_beta[index] -= dot(&self.cone_s_x0[index * nx..(index + 1) * nx]);
                    let mut norm = 0.0;
                    for i in index * z..(index + 1) * z {
                        self.cone_zc[i] += dot(&self.cone_zs_x0[i * nx..(i + 1) * nx]);
                        norm += self.cone_zc[i] * self.cone_zc[i];
                    }
                    norm.sqrt() - self.cone_beta[index]
                }
            };
        }
    }

    /// The constraints.
    pub fn constraints(&self) -> &[ChanceConstraint] {
        &self.constraints
    }

    /// The groups, in the QP's order.
    pub fn groups(&self) -> &[Group] {
        &self.groups
    }

    /// Knots (the QP's step variables).
    pub fn knots(&self) -> usize {
        self.knots
    }

    /// Linear rows.
    pub fn linear_rows(&self) -> usize {
        self.lin_beta.len()
    }

    /// Cones.
    pub fn cones(&self) -> usize {
        self.cone_beta.len()
    }

    /// The dimension of each cone: 1 + (basis - 1).
    pub fn cone_dim(&self) -> usize {
        self.basis
    }

    /// Slack variables.
    pub fn slacks(&self) -> usize {
        self.groups.iter().filter(|g| g.slack.is_some()).count()
    }

    /// Linear row `r`: `a` (one entry per knot) and `beta`.
    pub fn linear(&self, r: usize) -> (&[f64], f64) {
        (
            &self.lin_a[r * self.knots..(r + 1) * self.knots],
            self.lin_beta[r],
        )
    }

    /// Cone `k`: `s`, `beta`, `zc` and `zs` (row-major, `basis - 1` rows of `knots`).
    pub fn cone(&self, k: usize) -> (&[f64], f64, &[f64], &[f64]) {
        let (n, z) = (self.knots, self.basis - 1);
        (
            &self.cone_s[k * n..(k + 1) * n],
            self.cone_beta[k],
            &self.cone_zc[k * z..(k + 1) * z],
            &self.cone_zs[k * z * n..(k + 1) * z * n],
        )
    }

    /// Whether group `g` lies inside its window.
    pub fn is_active(&self, g: usize) -> bool {
        self.active[g]
    }

    /// Group `g`'s constraint value at the linearisation point: `mean + kappa std - upper`
    /// (moment), the largest node value minus the bound (nodes), the mean minus the bound
    /// (mean), the sampled quantile minus the bound (quantile); mirrored for lower bounds; `<= 0` where it holds; `-inf` outside the window.
    pub fn value(&self, g: usize) -> f64 {
        self.value[g]
    }

    /// The largest violation `max(0, value)` over the groups.
    pub fn max_violation(&self) -> f64 {
        self.value.iter().fold(0.0, |m, v| m.max(*v))
    }

    /// The sum of the groups' violations, each weighted by `weight(group)`.
    pub fn weighted_violation(&self, weight: impl Fn(&Group) -> f64) -> f64 {
        self.groups
            .iter()
            .zip(&self.value)
            .map(|(g, v)| weight(g) * v.max(0.0))
            .sum()
    }

    /// Mean and standard deviation of group `g`'s state at its node (NaN unless the group is a
    /// cone, a `mean` or `quantile` row or a single point, or outside the window).
    pub fn moments_of(&self, g: usize) -> (f64, f64) {
        (self.mean[g], self.std[g])
    }

    /// Group `g`'s back-off at the last linearisation: `q_p - mean` for an upper bound,
    /// `mean - q_{1-p}` for a lower one (`quantile` groups; 0 for the others).
    pub fn backoff_of(&self, g: usize) -> f64 {
        self.backoff[g]
    }

    /// Fills every row from the last linearisation of a decoupled shooting problem: `blocks`
    /// (node states, transitions and input gains), the collocation set (map `A`, norms), the
    /// reference (for error states) and the plant time `t0` of the horizon's start. Allocates
    /// nothing.
    pub fn build<R: Reference<NX>, const NX: usize, const NW: usize>(
        &mut self,
        blocks: &LocalBlocks<NX, NW>,
        colloc: &Collocation<NX>,
        grid: ControlGrid,
        reference: &R,
        t0: f64,
    ) {
        debug_assert_eq!(blocks.intervals(), self.intervals);
        debug_assert_eq!(colloc.nodes(), self.nodes);
        debug_assert_eq!((NX, NW), (self.states, 2 * self.inputs));
        self.sensitivities(blocks);
        for gi in 0..self.groups.len() {
            let g = self.groups[gi];
            let c = self.constraints[g.constraint];
            let t = t0 + grid.knot_time(g.node);
            self.active[gi] = c.active_at(t);
            self.mean[gi] = f64::NAN;
            self.std[gi] = f64::NAN;
            self.backoff[gi] = 0.0;
            if !self.active[gi] {
                self.deactivate(g.kind);
                self.value[gi] = f64::NEG_INFINITY;
                continue;
            }
            let offset = if c.state.is_error() {
                reference.value(t)[c.state.component()]
            } else {
                0.0
            };
            self.node_values(blocks, g.node, c.state.component(), offset);
            let bound = if g.upper { c.upper } else { c.lower }.unwrap_or(f64::NAN);
            // Upper: value - bound <= 0; lower: bound - value <= 0.
            let sign = if g.upper { 1.0 } else { -1.0 };
            self.value[gi] = match g.kind {
                GroupKind::Linear { first, count } if count == self.nodes && !self.point => {
                    let mut worst = f64::NEG_INFINITY;
                    let (n, nx, cols) = (self.knots, self.states, self.cols);
                    for j in 0..count {
                        let r = first + j;
                        let dy = &self.dy[j * cols..(j + 1) * cols];
                        let row = &mut self.lin_a[r * n..(r + 1) * n];
                        for (a, dy) in row.iter_mut().zip(&dy[..n]) {
                            *a = sign * dy;
                        }
                        if cols > n {
                            let row = &mut self.lin_x0[r * nx..(r + 1) * nx];
                            for (a, dy) in row.iter_mut().zip(&dy[n..]) {
                                *a = sign * dy;
                            }
                        }
                        self.lin_beta[r] = sign * (bound - self.y[j]);
                        worst = worst.max(-self.lin_beta[r]);
                    }
                    worst
                }
                GroupKind::Linear { first, .. } => {
                    let (mean, std) = self.coefficients(colloc);
                    (self.mean[gi], self.std[gi]) = (mean, std);
                    let (n, nx, cols) = (self.knots, self.states, self.cols);
                    let norm0 = colloc.norms[0];
                    for (d, ds) in self.grad.iter_mut().zip(&self.dcoef[..cols]) {
                        *d = ds * norm0;
                    }
                    // The mean's gradient; a quantile row's becomes the quantile's.
                    let backoff = self.quantile_backoff(gi, mean, t);
                    self.backoff[gi] = backoff;
                    let row = &mut self.lin_a[first * n..(first + 1) * n];
                    for (a, d) in row.iter_mut().zip(&self.grad[..n]) {
                        *a = sign * d;
                    }
                    if cols > n {
                        let row = &mut self.lin_x0[first * nx..(first + 1) * nx];
                        for (a, d) in row.iter_mut().zip(&self.grad[n..]) {
                            *a = sign * d;
                        }
                    }
                    self.lin_beta[first] = sign * (bound - mean) - backoff;
                    -self.lin_beta[first]
                }
                GroupKind::Cone { index } => {
                    let (mean, std) = self.coefficients(colloc);
                    (self.mean[gi], self.std[gi]) = (mean, std);
                    let (n, z) = (self.knots, self.basis - 1);
                    let (nx, cols) = (self.states, self.cols);
                    let kappa = self.cone_kappa(gi, bound, std, t);
                    let norm0 = colloc.norms[0];
                    for (s, ds) in self.cone_s[index * n..(index + 1) * n]
                        .iter_mut()
                        .zip(&self.dcoef[..n])
                    {
                        *s = sign * ds * norm0;
                    }
                    if cols > n {
                        for (s, ds) in self.cone_s_x0[index * nx..(index + 1) * nx]
                            .iter_mut()
                            .zip(&self.dcoef[n..cols])
                        {
                            *s = sign * ds * norm0;
                        }
                    }
                    self.cone_beta[index] = sign * (bound - mean);
                    for i in 0..z {
                        let w = kappa * colloc.norms[i + 1].sqrt();
                        self.cone_zc[index * z + i] = w * self.coef[i + 1];
                        let dcoef = &self.dcoef[(i + 1) * cols..(i + 2) * cols];
                        let zs = &mut self.cone_zs[(index * z + i) * n..(index * z + i + 1) * n];
                        for (v, ds) in zs.iter_mut().zip(&dcoef[..n]) {
                            *v = w * ds;
                        }
                        if cols > n {
                            let at = (index * z + i) * nx;
                            for (v, ds) in self.cone_zs_x0[at..at + nx].iter_mut().zip(&dcoef[n..])
                            {
                                *v = w * ds;
                            }
                        }
                    }
                    kappa * std - self.cone_beta[index]
                }
            };
        }
    }

    /// The tightening of cone group `gi` (its bound `bound`, its state's spread `std` at the
    /// linearisation point, plant time `t`): the constraint's kappa, or, where the group is one
    /// side of a band whose two tightenings would take more than [`BAND_SHARE`] of its width,
    /// that kappa shrunk in proportion, so that the band stays open for the mean. An empty
    /// tightened band would otherwise relax both sides, whose slacks then add up to a penalty on
    /// the spread alone (the mean drops out), and the plan would trade its tracking for a
    /// narrower prediction at the slack's weight.
    fn cone_kappa(&self, gi: usize, bound: f64, std: f64, t: f64) -> f64 {
        let g = self.groups[gi];
        let kappa = self.constraints[g.constraint].kappa();
        let Some(pi) = self.partner[gi] else {
            return kappa;
        };
        let (pg, pc) = {
            let pg = self.groups[pi];
            (pg, self.constraints[pg.constraint])
        };
        if !pc.active_at(t) {
            return kappa;
        }
        let other = if pg.upper { pc.upper } else { pc.lower }.unwrap_or(f64::NAN);
        let width = (bound - other).abs();
        let spread = (kappa + pc.kappa()) * std;
        if spread > BAND_SHARE * width {
            kappa * BAND_SHARE * width / spread
        } else {
            kappa
        }
    }

    /// The back-off of group `gi` (mean `mean` at the linearisation point, plant time `t`) from the current coefficients: `q_p - mean` (upper) or `mean - q_{1-p}`
    /// (lower) over its germ samples, 0 without samples; and the row's gradient in `grad`
    /// turned from the mean's into the quantile's (that of the samples it interpolates), so
    /// that the row is the quantile's linearisation: the step sees what it does to the
    /// spread. As for the cones ([`Self::cone_kappa`]), one side of a band whose two back-offs
    /// would take more than [`BAND_SHARE`] of its width shrinks in proportion (the row then
    /// linearises the shrunk back-off). Allocates nothing.
    fn quantile_backoff(&mut self, gi: usize, mean: f64, t: f64) -> f64 {
        let g = self.groups[gi];
        let c = self.constraints[g.constraint];
        let Some((own, at)) = self.side_quantile(g.constraint, g.upper, c.side_probability(), mean)
        else {
            return 0.0;
        };
        let share = self.band_share(gi, own, mean, t);
        self.quantile_gradient(g.constraint, at, share);
        share * own
    }

    /// The factor (at most 1) by which a band's side with back-off `own` shrinks so that both
    /// its back-offs fit in [`BAND_SHARE`] of its width; 1 without an active partner.
    fn band_share(&mut self, gi: usize, own: f64, mean: f64, t: f64) -> f64 {
        let Some(pi) = self.partner[gi] else {
            return 1.0;
        };
        let (g, pg) = (self.groups[gi], self.groups[pi]);
        let (c, pc) = (
            self.constraints[g.constraint],
            self.constraints[pg.constraint],
        );
        if !pc.active_at(t) {
            return 1.0;
        }
        let other = self
            .side_quantile(pg.constraint, pg.upper, pc.side_probability(), mean)
            .map_or(0.0, |(b, _)| b);
        let bound = |g: &Group, c: &ChanceConstraint| if g.upper { c.upper } else { c.lower };
        let width = (bound(&g, &c).unwrap_or(f64::NAN) - bound(&pg, &pc).unwrap_or(f64::NAN)).abs();
        let total = own + other;
        match total > BAND_SHARE * width {
            true => BAND_SHARE * width / total,
            false => 1.0,
        }
    }

    /// One side's back-off from the expansion in `coef` over constraint `ci`'s germ samples
    /// at the side's probability `p`, and the quantile's samples; `None` without samples (or
    /// with a non-finite expansion).
    fn side_quantile(
        &mut self,
        ci: usize,
        upper: bool,
        p: f64,
        mean: f64,
    ) -> Option<(f64, SampleQuantile)> {
        let germ = self.germs[ci].as_ref()?;
        let draws = &mut self.draws[..germ.len()];
        germ.values_into(&self.coef, draws);
        let level = if upper { p } else { 1.0 - p };
        let q = sample_quantile(draws, &mut self.order, level)?;
        Some((
            if upper {
                q.value - mean
            } else {
                mean - q.value
            },
            q,
        ))
    }

    /// `grad` (the mean's gradient) moved by `share` towards the gradient of the quantile `at`
    /// of constraint `ci`'s samples: `(1 - w) dv_lower + w dv_upper`, `dv_m = sum_i Psi_i(m)
    /// dcoef_i`.
    fn quantile_gradient(&mut self, ci: usize, at: SampleQuantile, share: f64) {
        let Some(germ) = self.germs[ci].as_ref() else {
            return;
        };
        let n = self.cols;
        for (col, d) in self.grad.iter_mut().enumerate() {
            let mut dq = 0.0;
            for i in 0..self.basis {
                let psi =
                    (1.0 - at.weight) * germ.psi(at.lower, i) + at.weight * germ.psi(at.upper, i);
                dq += psi * self.dcoef[i * n + col];
            }
            *d += share * (dq - *d);
        }
    }

    /// Trivially satisfied data for a group outside its window: `0 <= 1`, `||0|| <= 1`.
    fn deactivate(&mut self, kind: GroupKind) {
        let n = self.knots;
        match kind {
            GroupKind::Linear { first, count } => {
                self.lin_a[first * n..(first + count) * n].fill(0.0);
                self.lin_beta[first..first + count].fill(1.0);
            }
            GroupKind::Cone { index } => {
                let z = self.basis - 1;
                self.cone_s[index * n..(index + 1) * n].fill(0.0);
                self.cone_beta[index] = 1.0;
                self.cone_zc[index * z..(index + 1) * z].fill(0.0);
                self.cone_zs[index * z * n..(index + 1) * z * n].fill(0.0);
            }
        }
    }

    /// The forward recursion of the node states' sensitivities to the knots, every shooting
    /// node: `S_{a+1} = Phi_a S_a + Gamma_a [e_a; e_{a+1}]` with `S_0 = 0` (`e_a` the interval's
    /// knots of every input); and, when tracked, to the initial state: `T_{a+1} = Phi_a T_a`
    /// with `T_0 = I`.
    fn sensitivities<const NX: usize, const NW: usize>(&mut self, blocks: &LocalBlocks<NX, NW>) {
        let (n, cols, packs, nu) = (self.knots, self.cols, blocks.packs(), self.inputs);
        let zero = [Lanes::default(); NX];
        let unit = |l: usize| std::array::from_fn(|k| Lanes::splat(f64::from(k == l)));
        for a in 0..self.intervals {
            let (phi, gamma) = (blocks.phi(a), blocks.gamma(a));
            for c in 0..packs {
                let at = (a * packs + c) * cols;
                for col in 0..cols {
                    let prev: [Lanes; NX] = if a == 0 && col >= n {
                        unit(col - n)
                    } else if a == 0 || (col < n && col / nu > a) {
                        zero
                    } else {
                        let from = (((a - 1) * packs + c) * cols + col) * NX;
                        std::array::from_fn(|k| self.sens[from + k])
                    };
                    let (f, g) = (&phi[c], &gamma[c]);
                    let mut next: [Lanes; NX] = std::array::from_fn(|k| {
                        let mut v = f[k][0] * prev[0];
                        for l in 1..NX {
                            v = f[k][l].mul_add(prev[l], v);
                        }
                        v
                    });
                    if (a * nu..(a + 2) * nu).contains(&col) {
                        let m = col - a * nu;
                        for k in 0..NX {
                            next[k] = next[k] + g[k][m];
                        }
                    }
                    self.sens[(at + col) * NX..(at + col + 1) * NX].copy_from_slice(&next);
                }
            }
        }
    }

    /// Node values (minus `offset`) of component `s` at shooting node `node` into `y`, and
    /// their sensitivities to the knots (and the initial state) into `dy` (`nodes x cols`).
    fn node_values<const NX: usize, const NW: usize>(
        &mut self,
        blocks: &LocalBlocks<NX, NW>,
        node: usize,
        s: usize,
        offset: f64,
    ) {
        let (n, packs, a) = (self.cols, blocks.packs(), node - 1);
        let states = blocks.end_states(a);
        for j in 0..self.nodes {
            let (c, l) = (j / LANES, j % LANES);
            self.y[j] = states[c][s].lane(l) - offset;
            let base = (a * packs + c) * n;
            for col in 0..n {
                self.dy[j * n + col] = self.sens[(base + col) * NX + s].lane(l);
            }
        }
    }

    /// eq. (15) on the node values: coefficients `coef = A y` and their sensitivities
    /// `dcoef = A dy`; returns the mean and standard deviation of eq. (6).
    fn coefficients<const NX: usize>(&mut self, colloc: &Collocation<NX>) -> (f64, f64) {
        let n = self.cols;
        self.coef.fill(0.0);
        self.dcoef.fill(0.0);
        for i in 0..self.basis {
            for j in 0..self.nodes {
                let a = colloc.map[(i, j)];
                self.coef[i] += a * self.y[j];
                let (out, dy) = (
                    &mut self.dcoef[i * n..(i + 1) * n],
                    &self.dy[j * n..(j + 1) * n],
                );
                for (o, d) in out.iter_mut().zip(dy) {
                    *o += a * d;
                }
            }
        }
        let (mean, var) = moments(&self.coef, &colloc.norms);
        (mean, var.max(0.0).sqrt())
    }

    /// Whether every row of group `g` holds for every step in the box `lo <= d <= hi` (then
    /// the group cannot be active in the QP). Conservative: bounds the linear parts by the box
    /// corners and the cone's norm by the triangle inequality.
    pub fn never_active(&self, g: usize, lo: &[f64], hi: &[f64]) -> bool {
        if !self.active[g] {
            return true;
        }
        let max_dot = |a: &[f64]| -> f64 {
            a.iter()
                .zip(lo.iter().zip(hi))
                .map(|(a, (l, h))| (a * l).max(a * h))
                .sum()
        };
        match self.groups[g].kind {
            GroupKind::Linear { first, count } => (first..first + count).all(|r| {
                let (a, beta) = self.linear(r);
                max_dot(a) < beta
            }),
            GroupKind::Cone { index } => {
                let (s, beta, zc, zs) = self.cone(index);
                let n = self.knots;
                let mut norm = zc.iter().map(|v| v * v).sum::<f64>().sqrt();
                for col in 0..n {
                    let reach = lo[col].abs().max(hi[col].abs());
                    let column = (0..zc.len())
                        .map(|i| zs[i * n + col].powi(2))
                        .sum::<f64>()
                        .sqrt();
                    norm += reach * column;
                }
                norm < beta - max_dot(s)
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::model::REST_ANGLE;
    use crate::model::{Drivetrain, Model};
    use crate::ocp::{ConeQp, ConeQpError, CostWeights, DecoupledShooting, Ramp, Shooting};
    use crate::paper::paper_rest_angle;
    use crate::pce::{BasisKind, Chaos, Method};
    use crate::propagate::{simulate, Initial, PiecewiseLinear};

    fn test_chaos() -> Chaos {
        Chaos::new(
            &[paper_rest_angle()],
            &[BasisKind::Askey],
            3,
            5,
            Method::Projection,
        )
        .unwrap()
    }

    pub(crate) fn shooting() -> DecoupledShooting<Drivetrain, Ramp, 2> {
        let m = Drivetrain::default();
        let chaos = test_chaos();
        let colloc = Collocation::new(
            &m,
            &m.nominal_parameters(),
            &[REST_ANGLE],
            &chaos,
            Initial([Some(1.0), Some(0.2)]),
        );
        let grid = ControlGrid {
            horizon: 2.0,
            intervals: 10,
        };
        let weights = CostWeights::single_input(0.4, [1.0, 1.0], 1.0);
        DecoupledShooting::new(m, Ramp, colloc, grid, 5, weights)
    }

    pub(crate) fn constraint(
        method: ConstraintMethod,
        upper: Option<f64>,
        lower: Option<f64>,
    ) -> ChanceConstraint {
        ChanceConstraint {
            state: ConstrainedState::SPEED,
            upper,
            lower,
            probability: 0.9,
            method,
            tightening: Tightening::Cantelli,
            from: f64::NEG_INFINITY,
            until: f64::INFINITY,
            samples: DEFAULT_QUANTILE_SAMPLES,
            slack_weight: Some(100.0),
        }
    }

    pub(crate) fn knots() -> Vec<f64> {
        (0..11)
            .map(|k| 0.9 + 0.4 * (0.7 * k as f64).sin())
            .collect()
    }

    /// The rows of `constraints` linearised at `u` on `s` (horizon starting at plant time `t0`).
    pub(crate) fn rows_at(
        s: &mut DecoupledShooting<Drivetrain, Ramp, 2>,
        constraints: &[ChanceConstraint],
        u: &[f64],
        t0: f64,
    ) -> ConstraintRows {
        built_rows(s, constraints, u, t0, false)
    }

    /// [`rows_at`] with the rows' derivatives in the initial state
    /// ([`ConstraintRows::track_initial_state`]).
    pub(crate) fn tracked_rows_at(
        s: &mut DecoupledShooting<Drivetrain, Ramp, 2>,
        constraints: &[ChanceConstraint],
        u: &[f64],
        t0: f64,
    ) -> ConstraintRows {
        built_rows(s, constraints, u, t0, true)
    }

    /// The rows of `constraints` linearised at `u` on `s` from plant time `t0`, with their
    /// derivatives in the initial state when `track`.
    fn built_rows(
        s: &mut DecoupledShooting<Drivetrain, Ramp, 2>,
        constraints: &[ChanceConstraint],
        u: &[f64],
        t0: f64,
        track: bool,
    ) -> ConstraintRows {
        let c = s.collocation();
        let mut rows = ConstraintRows::new(constraints, s.grid(), (2, 1), c.nodes(), c.basis_len())
            .with_germ(&test_chaos());
        if track {
            rows.track_initial_state();
        }
        s.set_time_offset(t0);
        s.linearise(u);
        rows.build(s.local_blocks(), s.collocation(), s.grid(), &Ramp, t0);
        rows
    }

    /// Every node's state at every shooting node, by plain RK4 on the same grid.
    fn propagated(s: &DecoupledShooting<Drivetrain, Ramp, 2>, u: &[f64]) -> Vec<Vec<[f64; 2]>> {
        let c = s.collocation();
        let input = PiecewiseLinear {
            start: 0.0,
            spacing: s.grid().spacing(),
            knots: u,
        };
        (0..c.nodes())
            .map(|j| simulate(s.model(), &c.params[j], c.x0[j], &input, s.time_grid()))
            .collect()
    }

    /// The node-state rows (`nodes`, upper bound `b`): `beta = b - y`, `a = dy/du`. The node
    /// values equal plain RK4 of every node to 1e-12, their sensitivities central finite
    /// differences to 1e-6.
    #[test]
    fn node_states_and_sensitivities_match_propagation_and_finite_differences() {
        let mut s = shooting();
        let b = 3.0;
        let cs = [constraint(ConstraintMethod::Nodes, Some(b), None)];
        let u = knots();
        let rows = rows_at(&mut s, &cs, &u, 0.0);
        let truth = propagated(&s, &u);
        let per = s.time_grid().steps / s.grid().intervals;
        let q = s.collocation().nodes();
        assert_eq!(rows.groups().len(), 10);
        for (gi, g) in rows.groups().iter().enumerate() {
            let GroupKind::Linear { first, count } = g.kind else {
                panic!("nodes gives linear rows")
            };
            assert_eq!(count, q);
            let mut worst = f64::NEG_INFINITY;
            for j in 0..q {
                let (_, beta) = rows.linear(first + j);
                let y = truth[j][g.node * per][1];
                assert!(
                    (b - beta - y).abs() < 1e-12,
                    "node {} {j}: {}",
                    g.node,
                    b - beta
                );
                worst = worst.max(y - b);
            }
            assert!((rows.value(gi) - worst).abs() < 1e-12);
        }
        let h = 1e-6;
        for m in 0..u.len() {
            let (mut up, mut um) = (u.clone(), u.clone());
            up[m] += h;
            um[m] -= h;
            let (tp, tm) = (propagated(&s, &up), propagated(&s, &um));
            for g in rows.groups() {
                let GroupKind::Linear { first, .. } = g.kind else {
                    unreachable!()
                };
                for j in 0..q {
                    let fd = (tp[j][g.node * per][1] - tm[j][g.node * per][1]) / (2.0 * h);
                    let a = rows.linear(first + j).0[m];
                    assert!(
                        (a - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                        "node {} {j}, knot {m}: {a} vs fd {fd}",
                        g.node
                    );
                    if m > g.node {
                        assert_eq!(a, 0.0, "a shooting node does not depend on later knots");
                    }
                }
            }
        }
    }

    /// The `quantile` rows: each back-off is the expansion's quantile (of the propagated
    /// coefficients, by 200 000 Monte Carlo draws of the germ) minus its mean, for the speed's
    /// upper bound and the angle error's lower bound (the sampled quantile of the germ set lies
    /// within 1% of the spread of Monte Carlo's), and the row's linear part is the derivative of
    /// the sampled quantile (central finite differences).
    #[test]
    fn quantile_rows_back_off_to_the_monte_carlo_quantile() {
        use crate::pce::quantiles_by_sampling;
        let mut s = shooting();
        let t0 = 1.3;
        let speed = ChanceConstraint {
            probability: 0.95,
            ..constraint(ConstraintMethod::Quantile, Some(2.5), None)
        };
        let error = ChanceConstraint {
            state: ConstrainedState::ANGLE_ERROR,
            probability: 0.8,
            ..constraint(ConstraintMethod::Quantile, None, Some(-0.8))
        };
        let mean_speed = constraint(ConstraintMethod::Mean, Some(2.5), None);
        let mean_error = ChanceConstraint {
            state: ConstrainedState::ANGLE_ERROR,
            ..constraint(ConstraintMethod::Mean, None, Some(-0.8))
        };
        let cs = [speed, error, mean_speed, mean_error];
        let u = knots();
        let rows = rows_at(&mut s, &cs, &u, t0);
        let truth = s.trajectory(&u);
        let per = s.time_grid().steps / s.grid().intervals;
        let chaos = test_chaos();
        let groups = rows.groups();
        let mut checked = 0;
        for (gi, g) in groups.iter().enumerate().filter(|(_, g)| g.constraint < 2) {
            let c = cs[g.constraint];
            let t = t0 + s.grid().knot_time(g.node);
            let mut coef = truth.coeffs_of(g.node * per, c.state.component());
            if c.state.is_error() {
                coef[0] -= Ramp.value(t)[0];
            }
            let (mean, var) = moments(&coef, chaos.basis.norms());
            let level = if g.upper {
                c.probability
            } else {
                1.0 - c.probability
            };
            let q =
                quantiles_by_sampling(&chaos.basis, &coef, &chaos.dists, 200_000, 3, &[level])[0];
            let want = if g.upper { q - mean } else { mean - q };
            let got = rows.backoff_of(gi);
            assert!(
                (got - want).abs() < 0.01 * var.sqrt() + 1e-9,
                "node {}: back-off {got} vs Monte Carlo {want} (std {})",
                g.node,
                var.sqrt()
            );
            assert!(
                got > 0.0 && got < c.kappa() * var.sqrt(),
                "inside Cantelli's"
            );
            let bound = if g.upper { c.upper } else { c.lower }.unwrap();
            let value = if g.upper { q - bound } else { bound - q };
            assert!((rows.value(gi) - value).abs() < 0.01 * var.sqrt() + 1e-9);
            // Its beta is the twin mean row's (same state and side) less the back-off.
            let twin = groups
                .iter()
                .position(|h| h.constraint == g.constraint + 2 && h.node == g.node)
                .unwrap();
            let (GroupKind::Linear { first: a, .. }, GroupKind::Linear { first: b, .. }) =
                (g.kind, groups[twin].kind)
            else {
                panic!("quantile and mean groups are linear rows")
            };
            assert!((rows.linear(b).1 - rows.linear(a).1 - got).abs() < 1e-12);
            checked += 1;
        }
        assert_eq!(checked, 20);
        // The row's `a` is the sampled quantile's derivative: central differences of the
        // rebuilt values.
        let h = 1e-6;
        for m in 0..u.len() {
            let (mut up, mut um) = (u.clone(), u.clone());
            up[m] += h;
            um[m] -= h;
            let (rp, rm) = (rows_at(&mut s, &cs, &up, t0), rows_at(&mut s, &cs, &um, t0));
            for (gi, g) in groups.iter().enumerate().filter(|(_, g)| g.constraint < 2) {
                let GroupKind::Linear { first, .. } = g.kind else {
                    unreachable!()
                };
                let fd = (rp.value(gi) - rm.value(gi)) / (2.0 * h);
                let a = rows.linear(first).0[m];
                assert!(
                    (a - fd).abs() <= 1e-5 * (1.0 + fd.abs()),
                    "node {} knot {m}: {a} vs fd {fd}",
                    g.node
                );
            }
        }
    }

    /// A narrow two-sided `quantile` band: both back-offs together take at most
    /// [`BAND_SHARE`] of its width, in proportion to their own sizes.
    #[test]
    fn a_narrow_quantile_band_leaves_the_mean_room() {
        let mut s = shooting();
        let wide = constraint(ConstraintMethod::Quantile, Some(1e3), Some(-1e3));
        let narrow = constraint(ConstraintMethod::Quantile, Some(0.01), Some(-0.01));
        let u = knots();
        let (w, n) = (
            rows_at(&mut s, &[wide], &u, 0.0),
            rows_at(&mut s, &[narrow], &u, 0.0),
        );
        let nodes = w.groups().len() / 2;
        let mut shrunk = 0;
        for k in 0..nodes {
            let (up, lo) = (k, k + nodes);
            let (bu, bl) = (w.backoff_of(up), w.backoff_of(lo));
            let (nu, nl) = (n.backoff_of(up), n.backoff_of(lo));
            if bu + bl > BAND_SHARE * 0.02 {
                shrunk += 1;
                assert!((nu + nl - BAND_SHARE * 0.02).abs() < 1e-12, "{nu} + {nl}");
                assert!((nu / nl - bu / bl).abs() < 1e-9 * (bu / bl));
            } else {
                assert_eq!((nu, nl), (bu, bl));
            }
        }
        assert!(
            shrunk > 5,
            "the band is narrower than the spread at most nodes"
        );
    }

    /// The cone of the moment method and the mean row: their data at `u` against eq. (6) on the
    /// propagated coefficients, and their linear parts against central finite differences of
    /// the rebuilt data (`zs = d zc / du`, `s = -d beta / du` for an upper bound, `+` for a
    /// lower), for the speed's upper bound and the angle error's lower bound, inside a window.
    #[test]
    fn the_cone_linearisation_matches_finite_differences() {
        let mut s = shooting();
        let t0 = 1.3;
        let speed = ChanceConstraint {
            from: 1.5,
            until: 3.0,
            ..constraint(ConstraintMethod::Moment, Some(2.5), None)
        };
        let error = ChanceConstraint {
            state: ConstrainedState::ANGLE_ERROR,
            tightening: Tightening::Gaussian,
            ..constraint(ConstraintMethod::Moment, None, Some(-0.8))
        };
        let mean = constraint(ConstraintMethod::Mean, Some(2.5), Some(-1.0));
        let cs = [speed, error, mean];
        let u = knots();
        let rows = rows_at(&mut s, &cs, &u, t0);
        // Window: plan times 0.2..1.6 lie at plant times 1.5..2.9 for the speed constraint.
        let active: Vec<usize> = rows
            .groups()
            .iter()
            .enumerate()
            .filter(|(gi, g)| g.constraint == 0 && rows.is_active(*gi))
            .map(|(_, g)| g.node)
            .collect();
        assert_eq!(
            active,
            (1..=8).collect::<Vec<_>>(),
            "t0 + k 0.2 in [1.5, 3)"
        );
        let truth = s.trajectory(&u);
        let per = s.time_grid().steps / s.grid().intervals;
        let norms = s.collocation().norms.clone();
        for (gi, g) in rows.groups().iter().enumerate() {
            if !rows.is_active(gi) {
                assert_eq!(rows.value(gi), f64::NEG_INFINITY);
                continue;
            }
            let c = cs[g.constraint];
            let k = g.node * per;
            let t = t0 + s.grid().knot_time(g.node);
            let mut coef = truth.coeffs_of(k, c.state.component());
            if c.state.is_error() {
                coef[0] -= Ramp.value(t)[0];
            }
            let (m, var) = moments(&coef, &norms);
            let bound = if g.upper { c.upper } else { c.lower }.unwrap();
            let want = match c.method {
                ConstraintMethod::Moment if g.upper => m + c.kappa() * var.sqrt() - bound,
                ConstraintMethod::Moment => bound - m + c.kappa() * var.sqrt(),
                _ if g.upper => m - bound,
                _ => bound - m,
            };
            assert!(
                (rows.value(gi) - want).abs() < 1e-10,
                "{gi}: {} vs {want}",
                rows.value(gi)
            );
        }
        let h = 1e-6;
        for j in 0..u.len() {
            let (mut up, mut um) = (u.clone(), u.clone());
            up[j] += h;
            um[j] -= h;
            let (rp, rm) = (rows_at(&mut s, &cs, &up, t0), rows_at(&mut s, &cs, &um, t0));
            for (gi, g) in rows.groups().iter().enumerate() {
                if !rows.is_active(gi) {
                    continue;
                }
                let close = |a: f64, fd: f64, what: &str| {
                    assert!(
                        (a - fd).abs() <= 2e-6 * (1.0 + fd.abs()),
                        "group {gi} ({what}), knot {j}: {a} vs fd {fd}"
                    )
                };
                match g.kind {
                    GroupKind::Cone { index } => {
                        let (sv, _, _, zs) = rows.cone(index);
                        let (_, bp, zp, _) = rp.cone(index);
                        let (_, bm, zm, _) = rm.cone(index);
                        close(sv[j], -(bp - bm) / (2.0 * h), "s");
                        for i in 0..zp.len() {
                            close(zs[i * u.len() + j], (zp[i] - zm[i]) / (2.0 * h), "zs");
                        }
                    }
                    GroupKind::Linear { first, .. } => {
                        let fd = -(rp.linear(first).1 - rm.linear(first).1) / (2.0 * h);
                        close(rows.linear(first).0[j], fd, "a");
                    }
                }
            }
        }
    }

    /// The rows' derivatives in the initial state ([`ConstraintRows::embed`]) against central
    /// differences of rows rebuilt from a moved initial state, for every method (cones on
    /// both sides of a band, node rows, a mean row, a quantile row, an error state): the
    /// embedded rows' constants (`beta`, a cone's `zc`) and values move as the rebuilt ones,
    /// to 1e-6; the rows' coefficients in the knots stay the linearisation's; a zero
    /// deviation changes nothing, bit for bit. (The band is wide enough that its kappas are
    /// not shrunk: a shrunk kappa, which depends on the spread, is held at the
    /// linearisation's in the initial state as in the knots.)
    #[test]
    fn embedded_rows_move_with_the_initial_state_as_rebuilt_ones() {
        let speed = ChanceConstraint {
            until: 1.5,
            ..constraint(ConstraintMethod::Moment, Some(4.0), Some(-2.0))
        };
        let error = ChanceConstraint {
            state: ConstrainedState::ANGLE_ERROR,
            tightening: Tightening::Gaussian,
            ..constraint(ConstraintMethod::Moment, None, Some(-0.8))
        };
        let cs = [
            speed,
            error,
            constraint(ConstraintMethod::Nodes, Some(2.0), None),
            constraint(ConstraintMethod::Mean, None, Some(0.1)),
            constraint(ConstraintMethod::Quantile, Some(2.0), None),
        ];
        let (u, t0, x0) = (knots(), 0.4, [1.0, 0.2]);
        let mut s = shooting();
        let rows_from = |s: &mut DecoupledShooting<Drivetrain, Ramp, 2>, x: [f64; 2]| {
            s.set_initial_state(x);
            tracked_rows_at(s, &cs, &u, t0)
        };
        let at = rows_from(&mut s, x0);
        assert!(at.tracks_initial_state());
        // The knots' rows are those of untracked rows, bit for bit.
        let plain = rows_at(&mut s, &cs, &u, t0);
        assert_eq!(
            (plain.lin_a.clone(), plain.lin_beta.clone()),
            (at.lin_a.clone(), at.lin_beta.clone())
        );
        assert_eq!(
            (plain.cone_zs.clone(), plain.cone_zc.clone()),
            (at.cone_zs.clone(), at.cone_zc.clone())
        );
        let mut unmoved = at.clone();
        unmoved.embed(&[0.0, 0.0]);
        assert_eq!(
            (unmoved.lin_beta.clone(), unmoved.cone_beta.clone()),
            (at.lin_beta.clone(), at.cone_beta.clone())
        );
        assert_eq!(unmoved.cone_zc, at.cone_zc);
        let h = 1e-5;
        let mut moved_any = 0.0f64;
        for l in 0..2 {
            let dx = |sign: f64| {
                std::array::from_fn::<f64, 2, _>(|k| if k == l { sign * h } else { 0.0 })
            };
            let (plus, minus) = (
                rows_from(&mut s, {
                    let d = dx(1.0);
                    [x0[0] + d[0], x0[1] + d[1]]
                }),
                rows_from(&mut s, {
                    let d = dx(-1.0);
                    [x0[0] + d[0], x0[1] + d[1]]
                }),
            );
            let (mut ep, mut em) = (at.clone(), at.clone());
            ep.embed(&dx(1.0));
            em.embed(&dx(-1.0));
            let close = |e: f64, r: f64, what: &str| {
                assert!(
                    (e - r).abs() <= 1e-6 * (1.0 + r.abs()),
                    "state {l}, {what}: embedded {e}, rebuilt {r}"
                );
            };
            let slope = |p: &[f64], m: &[f64], i: usize| (p[i] - m[i]) / (2.0 * h);
            for i in 0..at.lin_beta.len() {
                let r = slope(&plus.lin_beta, &minus.lin_beta, i);
                moved_any = moved_any.max(r.abs());
                close(
                    slope(&ep.lin_beta, &em.lin_beta, i),
                    r,
                    &format!("linear row {i}"),
                );
            }
            for i in 0..at.cone_beta.len() {
                let r = slope(&plus.cone_beta, &minus.cone_beta, i);
                close(
                    slope(&ep.cone_beta, &em.cone_beta, i),
                    r,
                    &format!("cone {i} beta"),
                );
            }
            for i in 0..at.cone_zc.len() {
                let r = slope(&plus.cone_zc, &minus.cone_zc, i);
                close(
                    slope(&ep.cone_zc, &em.cone_zc, i),
                    r,
                    &format!("cone zc {i}"),
                );
            }
            for gi in 0..at.groups().len() {
                if !at.is_active(gi) {
                    continue;
                }
                let r = slope(&plus.value, &minus.value, gi);
                close(
                    slope(&ep.value, &em.value, gi),
                    r,
                    &format!("group {gi}'s value"),
                );
            }
            assert_eq!(ep.lin_a, at.lin_a, "the knots' coefficients stay");
            assert_eq!(ep.cone_zs, at.cone_zs);
        }
        assert!(
            moved_any > 0.1,
            "the initial state moves the rows: {moved_any}"
        );
        let windows = at
            .groups()
            .iter()
            .enumerate()
            .filter(|(gi, _)| !at.is_active(*gi));
        assert!(
            windows.count() > 0,
            "the speed band's window closes inside the horizon"
        );
    }

    /// One group's data set by hand (1 interval, 2 knots, basis 3: a cone in R^3).
    fn one_group(method: ConstraintMethod, slack: Option<f64>) -> ConstraintRows {
        let c = ChanceConstraint {
            slack_weight: slack,
            ..constraint(method, Some(1.0), None)
        };
        let grid = ControlGrid {
            horizon: 1.0,
            intervals: 1,
        };
        let mut rows = ConstraintRows::new(&[c], grid, (2, 1), 3, 3);
        rows.active[0] = true;
        rows
    }

    fn solve(rows: &ConstraintRows, d0: [f64; 2]) -> Result<([f64; 2], f64), ConeQpError> {
        let mut qp = ConeQp::new(rows).expect("set up");
        let h = [1.0, 0.0, 0.0, 1.0];
        let g = [-d0[0], -d0[1]];
        let mut d = [0.0; 2];
        qp.solve(&h, &g, &[-10.0; 2], &[10.0; 2], rows, &mut d)?;
        Ok((d, qp.slack_of(0)))
    }

    /// `min 1/2 |d - d0|^2` over the ball `|d| <= 1` (the cone with `zs = I`): the projection
    /// `d0 / |d0|`; soft with penalty `rho`: the radius `max(1, |d0| - rho)` and that excess as
    /// slack; over the half plane `d1 + d2 <= 1` (a linear row): `d0 - (d1 + d2 - 1)/2 (1, 1)`;
    /// an empty ball (hard): infeasible, not a panic.
    #[test]
    fn the_cone_qp_solves_projections_in_closed_form() {
        let d0 = [3.0, 4.0];
        let mut ball = one_group(ConstraintMethod::Moment, None);
        ball.cone_zs.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
        let (d, e) = solve(&ball, d0).unwrap();
        assert!(
            (d[0] - 0.6).abs() < 1e-6 && (d[1] - 0.8).abs() < 1e-6,
            "{d:?}"
        );
        assert_eq!(e, 0.0);
        // Soft: weight 4 is a QP penalty of 2 (the QP models K / 2).
        let mut soft = one_group(ConstraintMethod::Moment, Some(4.0));
        soft.cone_zs.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
        let (d, e) = solve(&soft, d0).unwrap();
        assert!(
            (d[0] - 1.8).abs() < 1e-6 && (d[1] - 2.4).abs() < 1e-6,
            "{d:?}"
        );
        assert!((e - 2.0).abs() < 1e-6, "{e}");
        // A large penalty: the ball again, no slack.
        let mut stiff = one_group(ConstraintMethod::Moment, Some(1e4));
        stiff.cone_zs.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
        let (d, e) = solve(&stiff, d0).unwrap();
        assert!(
            (d[0] - 0.6).abs() < 1e-6 && (d[1] - 0.8).abs() < 1e-6,
            "{d:?}"
        );
        assert!(e < 1e-7, "{e}");
        // Half plane.
        let mut plane = one_group(ConstraintMethod::Mean, None);
        plane.lin_a.copy_from_slice(&[1.0, 1.0]);
        let (d, _) = solve(&plane, d0).unwrap();
        assert!(
            (d[0] - 0.0).abs() < 1e-6 && (d[1] - 1.0).abs() < 1e-6,
            "{d:?}"
        );
        // An empty ball.
        let mut empty = one_group(ConstraintMethod::Moment, None);
        empty.cone_zs.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
        empty.cone_beta[0] = -1.0;
        assert_eq!(solve(&empty, d0), Err(ConeQpError::Infeasible));
        // Non-finite data.
        let mut nan = one_group(ConstraintMethod::Moment, None);
        nan.cone_zc[0] = f64::NAN;
        assert_eq!(solve(&nan, d0), Err(ConeQpError::NonFinite));
    }

    /// The screening bound: a group far inside its bound cannot bind in the box, one close to it
    /// can, one outside its window never does.
    #[test]
    fn screening_is_conservative() {
        let mut ball = one_group(ConstraintMethod::Moment, None);
        ball.cone_zs.copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
        let (lo, hi) = ([-1.0; 2], [1.0; 2]);
        ball.cone_beta[0] = 2.5; // |d| <= sqrt 2 in the box, bounded by 2 (triangle inequality)
        assert!(ball.never_active(0, &lo, &hi));
        ball.cone_beta[0] = 1.9;
        assert!(!ball.never_active(0, &lo, &hi));
        ball.active[0] = false;
        assert!(ball.never_active(0, &lo, &hi));
    }

    #[test]
    fn the_tightenings_have_their_closed_forms() {
        // Cantelli at p = 0.95: sqrt(19); its probability inverts it.
        assert!((cantelli_kappa(0.95) - 19f64.sqrt()).abs() < 1e-12);
        let k = Tightening::Cantelli.kappa(0.9);
        assert!((Tightening::Cantelli.probability(k) - 0.9).abs() < 1e-14);
        // Normal quantiles to 1e-12 (reference values to 16 digits).
        for (p, x) in [
            (0.5, 0.0),
            (0.9, 1.2815515655446004),
            (0.95, 1.6448536269514722),
            (0.99, 2.3263478740408408),
            (0.999, 3.090232306167813),
            (0.01, -2.3263478740408408),
        ] {
            assert!(
                (normal_quantile(p) - x).abs() < 1e-12,
                "{p}: {}",
                normal_quantile(p)
            );
            assert!((normal_cdf(x) - p).abs() < 1e-14, "{x}: {}", normal_cdf(x));
        }
        // The tails: Phi(-6) = 9.865876450377e-10, Phi(-3) = 1.349898031630095e-3.
        assert!((normal_cdf(-6.0) / 9.865876450376946e-10 - 1.0).abs() < 1e-12);
        assert!((normal_cdf(-3.0) / 1.3498980316300946e-3 - 1.0).abs() < 1e-13);
    }

    #[test]
    fn both_sides_split_the_probability_and_the_window_is_half_open() {
        let c = ChanceConstraint {
            state: ConstrainedState::SPEED,
            upper: Some(2.0),
            lower: Some(-1.0),
            probability: 0.9,
            method: ConstraintMethod::Moment,
            tightening: Tightening::Cantelli,
            from: 1.0,
            until: 2.0,
            samples: 0,
            slack_weight: None,
        };
        assert!((c.side_probability() - 0.95).abs() < 1e-15);
        assert!((c.kappa() - 19f64.sqrt()).abs() < 1e-12);
        assert!(c.active_at(1.0) && c.active_at(1.999) && !c.active_at(2.0) && !c.active_at(0.5));
        assert_eq!(c.excess(2.5), 0.5);
        assert_eq!(c.excess(-1.25), 0.25);
        assert_eq!(c.excess(0.0), 0.0);
    }
}
