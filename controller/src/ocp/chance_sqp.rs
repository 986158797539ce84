//! Gauss-Newton iterations of problem (26) with chance constraints: the real-time iteration of
//! the MPC (linearise, condense, the constraint rows, one [`ConeQp`], full step) and an offline
//! SQP with an L1 merit function, both on a [`GaussNewton`]'s shooting problem and bounds.
//!
//! A step whose every constraint group provably holds over the whole box (see
//! [`ConstraintRows::never_active`]) is the unconstrained QP's: it is solved by the
//! [`GaussNewton`]'s own box QP on the same data, so that a bound that never binds gives exactly
//! the unconstrained plan.

use super::constraint::{ChanceConstraint, ConstraintRows};
use super::qp::{ConeQp, ConeQpError, ConeQpInfo};
use super::qp::{QpError, QpSolver};
use super::reference::Reference;
use super::shooting::{DecoupledShooting, Shooting};
use super::sqp::{GaussNewton, SqpOptions, SqpStatus};
use crate::model::Model;
use crate::pce::Chaos;
use std::time::Instant;

/// Where the time of the last constrained real-time iteration went, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ChanceTimes {
    /// The forward pass with sensitivities.
    pub linearise_ns: u64,
    /// The condensing into the knots.
    pub condense_ns: u64,
    /// The node-state sensitivities, the constraint rows and the screening of the box.
    pub constraints_ns: u64,
    /// The QP.
    pub qp_ns: u64,
    /// Taking the step.
    pub update_ns: u64,
}

/// What one constrained real-time iteration did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChanceStep {
    /// The cost at the linearisation point.
    pub cost: f64,
    /// QP solver iterations.
    pub qp_iterations: u32,
    /// The largest slack (0: every soft constraint held in the QP).
    pub max_slack: f64,
    /// Groups (constraint, side, shooting node) whose slack was active.
    pub softened: u32,
    /// No group could bind within the box: the unconstrained QP gave the step.
    pub unconstrained: bool,
}

/// Why a constrained iteration failed.
#[derive(Clone, Debug, PartialEq)]
pub enum ChanceFailure {
    /// The cost is not finite at the linearisation point.
    NonFinite,
    /// The constrained QP failed (infeasible hard constraints among the reasons).
    Qp(ConeQpError),
    /// The box QP of an unconstrained step failed.
    BoxQp(QpError),
}

impl ChanceFailure {
    /// Whether hard constraints were infeasible.
    pub fn is_infeasible(&self) -> bool {
        matches!(self, Self::Qp(ConeQpError::Infeasible))
    }
}

/// How an offline constrained solve ended.
#[derive(Clone, Debug, PartialEq)]
pub struct ChanceReport {
    /// Final cost `K`.
    pub cost: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// QP solver iterations in total.
    pub qp_iterations: u32,
    /// The largest constraint value `max(0, g)` over the groups at the end (0: all hold).
    pub max_violation: f64,
    /// The largest slack of the last QP.
    pub max_slack: f64,
    /// The predicted decrease of the merit function by the last QP step (the stopping measure).
    pub predicted_decrease: f64,
    /// Why it stopped ([`SqpStatus::QpFailed`] is not used: see `qp_error`).
    pub status: SqpStatus,
    /// The constrained QP's failure, if that ended the solve.
    pub qp_error: Option<ConeQpError>,
}

/// The constraint rows and the constrained QP of one OCP, with the step's buffers.
pub struct ChanceConstrained {
    rows: ConstraintRows,
    qp: ConeQp,
    step: Vec<f64>,
    trial: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    times: ChanceTimes,
    last: Option<ConeQpInfo>,
    /// The constrained QP was solved at the prepared linearisation: the feedback re-solves
    /// from its solution.
    primed: bool,
}

fn ns_since(t: Instant) -> u64 {
    t.elapsed().as_nanos() as u64
}

impl ChanceConstrained {
    /// Rows and QP for `constraints` on `shooting`'s grid and expansion, `chaos` (the node count
    /// and basis size are fixed from here on; an adaptive MPC's regenerated map and norms are
    /// read at every linearisation, but the `quantile` method's germ samples stay `chaos`'s).
    pub fn new<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
    >(
        constraints: &[ChanceConstraint],
        shooting: &DecoupledShooting<M, R, NX, NU, NW, NG>,
        chaos: &Chaos,
    ) -> Result<Self, ConeQpError> {
        let colloc = shooting.collocation();
        let rows = ConstraintRows::new(
            constraints,
            shooting.grid(),
            (NX, NU),
            colloc.nodes(),
            colloc.basis_len(),
        )
        .with_germ(chaos);
        let qp = ConeQp::new(&rows)?;
        let n = shooting.controls();
        Ok(Self {
            rows,
            qp,
            step: vec![0.0; n],
            trial: vec![0.0; n],
            lo: vec![0.0; n],
            hi: vec![0.0; n],
            times: ChanceTimes::default(),
            last: None,
            primed: false,
        })
    }

    /// The rows of the last linearisation.
    pub fn rows(&self) -> &ConstraintRows {
        &self.rows
    }

    /// The constrained QP (its slacks and duals from the last solve).
    pub fn qp(&self) -> &ConeQp {
        &self.qp
    }

    /// The next QP starts cold, not from the last solution (a plant restart).
    pub fn forget_warm_start(&mut self) {
        self.qp.forget_warm_start();
        self.primed = false;
    }

    /// Where the last real-time iteration's time went.
    pub fn times(&self) -> ChanceTimes {
        self.times
    }

    /// The constraint rows at the last linearisation of `sqp`'s shooting problem (plant time
    /// `t0` at the horizon's start).
    pub fn build_rows<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
        Ref: Reference<NX>,
    >(
        &mut self,
        sqp: &GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        reference: &Ref,
        t0: f64,
    ) {
        let s = &sqp.shooting;
        self.rows
            .build(s.local_blocks(), s.collocation(), s.grid(), reference, t0);
    }

    /// The box of the step at `u`.
    fn step_box<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
    >(
        &mut self,
        sqp: &GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &[f64],
    ) {
        for i in 0..u.len() {
            self.lo[i] = sqp.lower[i] - u[i];
            self.hi[i] = sqp.upper[i] - u[i];
        }
    }

    /// Whether no group can bind anywhere in the current box.
    fn never_active(&self) -> bool {
        (0..self.rows.groups().len()).all(|g| self.rows.never_active(g, &self.lo, &self.hi))
    }

    /// The step from the current linearisation and rows into `self.step` (with the shooting
    /// problem's gradient, or with `embedded` the [`GaussNewton::embedded_gradient`]): the
    /// unconstrained QP (exactly as [`GaussNewton::real_time_iteration`] solves it) when no
    /// group can bind, else the constrained one.
    fn qp_step<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        embedded: bool,
    ) -> Result<(u32, Option<ConeQpInfo>), ChanceFailure> {
        let resolve = std::mem::take(&mut self.primed) && embedded;
        let (box_qp, hessian, gradient) = sqp.qp_with_data(embedded);
        if self.never_active() {
            self.step.fill(0.0);
            let info = box_qp
                .solve(hessian, gradient, &self.lo, &self.hi, &mut self.step)
                .map_err(ChanceFailure::BoxQp)?;
            return Ok((info.iterations, None));
        }
        let (lo, hi) = (&self.lo[..], &self.hi[..]);
        let info = if resolve {
            self.qp
                .resolve(hessian, gradient, lo, hi, &self.rows, &mut self.step)
        } else {
            self.qp
                .solve(hessian, gradient, lo, hi, &self.rows, &mut self.step)
        }
        .map_err(ChanceFailure::Qp)?;
        Ok((info.iterations, Some(info)))
    }

    /// A real-time iteration with the constraints: linearise `sqp`'s problem at `u`, condense,
    /// build the rows (plant time `t0` at the horizon's start, `reference` for error states),
    /// solve one QP, take the full step. Allocates nothing (Clarabel's own solve aside).
    pub fn real_time_iteration<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
        Ref: Reference<NX>,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &mut [f64],
        reference: &Ref,
        t0: f64,
    ) -> Result<ChanceStep, ChanceFailure> {
        let cost = self.linearise_with_rows(sqp, u, reference, t0)?;
        self.solve_and_step(sqp, u, cost, false)
    }

    /// Linearises `sqp`'s problem at `u`, condenses, builds the rows (plant time `t0` at the
    /// horizon's start) and the step's box, timed from scratch; returns the cost at `u`.
    fn linearise_with_rows<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
        Ref: Reference<NX>,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &[f64],
        reference: &Ref,
        t0: f64,
    ) -> Result<f64, ChanceFailure> {
        self.times = ChanceTimes::default();
        let t = Instant::now();
        let cost = sqp.shooting.linearise(u);
        self.times.linearise_ns = ns_since(t);
        if !cost.is_finite() {
            return Err(ChanceFailure::NonFinite);
        }
        let t = Instant::now();
        sqp.shooting.condense();
        self.times.condense_ns = ns_since(t);
        let t = Instant::now();
        self.build_rows(sqp, reference, t0);
        self.step_box(sqp, u);
        self.times.constraints_ns = ns_since(t);
        Ok(cost)
    }

    /// The QP of the current rows and box (the embedded gradient or the shooting problem's)
    /// and the full step from `u`, timed.
    fn solve_and_step<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &mut [f64],
        cost: f64,
        embedded: bool,
    ) -> Result<ChanceStep, ChanceFailure> {
        let t = Instant::now();
        let result = self.qp_step(sqp, embedded);
        self.times.qp_ns = ns_since(t);
        let (qp_iterations, info) = result?;
        self.last = info;
        let t = Instant::now();
        for (x, d) in u.iter_mut().zip(&self.step) {
            *x += d;
        }
        self.times.update_ns = ns_since(t);
        Ok(ChanceStep {
            cost,
            qp_iterations,
            max_slack: info.map_or(0.0, |i| i.max_slack),
            softened: info.map_or(0, |i| i.softened),
            unconstrained: info.is_none(),
        })
    }

    /// The rows carry their derivatives in the initial state, for split real-time iterations
    /// ([`ChanceConstrained::prepare`], [`ChanceConstrained::feedback`]). At start-up only
    /// (allocates).
    pub fn track_initial_state(&mut self) {
        self.rows.track_initial_state();
    }

    /// The preparation phase of a split constrained real-time iteration: linearise `sqp`'s
    /// problem at `u` from the initial state it holds (the predicted one), condense, build
    /// the rows with their derivatives in the initial state (plant time `t0` at the
    /// horizon's start) and, where a group of linear rows can bind (no cones), solve the
    /// constrained QP there, so that the feedback may start from its solution ([`ConeQp::resolve`]; its step is not taken,
    /// and a failure here only leaves the feedback to solve afresh). Returns the cost at
    /// `u`. Needs
    /// [`ChanceConstrained::track_initial_state`] and a problem that tracks its initial state.
    /// Allocates nothing.
    pub fn prepare<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
        Ref: Reference<NX>,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &[f64],
        reference: &Ref,
        t0: f64,
    ) -> Result<f64, ChanceFailure> {
        let cost = self.linearise_with_rows(sqp, u, reference, t0)?;
        let t = Instant::now();
        // Cones stall when a solve starts on their boundary: their feedback solves warm from
        // the last duals, as a whole iteration's does, and nothing is solved here.
        self.primed = self.rows.cones() == 0
            && !self.never_active()
            && self
                .qp
                .solve(
                    sqp.shooting.hessian(),
                    sqp.shooting.gradient(),
                    &self.lo,
                    &self.hi,
                    &self.rows,
                    &mut self.step,
                )
                .is_ok();
        self.times.qp_ns = ns_since(t);
        Ok(cost)
    }

    /// The feedback phase: the measured deviation `dx0` from the prepared initial state moves
    /// the prepared gradient ([`GaussNewton::embed`]) and the rows
    /// ([`ConstraintRows::embed`]); the box is screened again, one QP solved (from the
    /// prepared solution where the preparation solved one), the full step taken from `u`. No linearisation, no condensing, no allocation (Clarabel's own solve
    /// aside). `cost` is the prepared cost, reported in the step.
    pub fn feedback<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &mut [f64],
        dx0: &[f64],
        cost: f64,
    ) -> Result<ChanceStep, ChanceFailure> {
        self.times = ChanceTimes::default();
        let t = Instant::now();
        if !self.rows.tracks_initial_state() || dx0.len() != NX {
            return Err(ChanceFailure::NonFinite);
        }
        sqp.embed(dx0).map_err(|_| ChanceFailure::NonFinite)?;
        self.rows.embed(dx0);
        self.step_box(sqp, u);
        self.times.constraints_ns = ns_since(t);
        self.solve_and_step(sqp, u, cost, true)
    }

    /// Linearises at `u` with derivatives and builds the rows; returns `K`.
    fn linearise<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
        Ref: Reference<NX>,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &[f64],
        reference: &Ref,
    ) -> f64 {
        let cost = sqp.shooting.linearise(u);
        self.build_rows(sqp, reference, 0.0);
        cost
    }

    /// The L1 merit `K / 2 + sum_g w_g max(0, g)`: soft groups weighted by their QP penalty
    /// (what the slack costs), hard groups by `mu`.
    fn merit(&self, cost: f64, mu: f64) -> f64 {
        0.5 * cost
            + self
                .rows
                .weighted_violation(|g| if g.slack.is_some() { g.penalty } else { mu })
    }

    /// Solves the constrained problem offline from `u` (projected onto the bounds first; the
    /// horizon starts at plant time 0): SQP with Gauss-Newton Hessians, the constrained QP,
    /// and a backtracking line search on the L1 merit function. Stops when the QP predicts no
    /// decrease of the merit (below `options.gradient_tolerance * max(1, K)`) with every hard
    /// constraint holding, or on a step below `options.step_tolerance`.
    pub fn solve<
        M: Model<NX, NU>,
        R: Reference<NX>,
        const NX: usize,
        const NU: usize,
        const NW: usize,
        const NG: usize,
        Q: QpSolver,
        Ref: Reference<NX>,
    >(
        &mut self,
        sqp: &mut GaussNewton<DecoupledShooting<M, R, NX, NU, NW, NG>, Q>,
        u: &mut [f64],
        reference: &Ref,
        options: SqpOptions,
    ) -> ChanceReport {
        let n = u.len();
        for i in 0..n {
            u[i] = u[i].clamp(sqp.lower[i], sqp.upper[i]);
        }
        let mut cost = self.linearise(sqp, u, reference);
        sqp.shooting.condense();
        let (mut mu, mut qp_iterations, mut pred) = (0.0f64, 0u32, f64::INFINITY);
        let report =
            |cost, iterations, qp_iterations, pred, status, qp_error, s: &Self| ChanceReport {
                cost,
                iterations,
                qp_iterations,
                max_violation: s.rows.max_violation(),
                max_slack: s.last.map_or(0.0, |i| i.max_slack),
                predicted_decrease: pred,
                status,
                qp_error,
            };
        for it in 0..options.max_iterations {
            if !cost.is_finite() {
                return report(
                    cost,
                    it,
                    qp_iterations,
                    pred,
                    SqpStatus::NonFinite,
                    None,
                    self,
                );
            }
            self.step_box(sqp, u);
            let info = match self.qp.solve(
                sqp.shooting.hessian(),
                sqp.shooting.gradient(),
                &self.lo,
                &self.hi,
                &self.rows,
                &mut self.step,
            ) {
                Ok(info) => info,
                Err(e) => {
                    let status = SqpStatus::QpFailed(QpError::NonFinite);
                    return report(cost, it, qp_iterations, pred, status, Some(e), self);
                }
            };
            self.last = Some(info);
            qp_iterations += info.iterations;
            // The penalty of hard groups must exceed their multipliers for the step to descend.
            for (gi, g) in self.rows.groups().iter().enumerate() {
                if g.slack.is_none() {
                    mu = mu.max(1.5 * self.qp.dual_of(gi).abs() + 1e-8);
                }
            }
            let phi = self.merit(cost, mu);
            // The QP's model of the merit after the step: K/2 + its objective (the linearised
            // hard rows hold, the soft ones cost their slack).
            pred = phi - (0.5 * cost + info.objective);
            let hard_ok = self
                .rows
                .groups()
                .iter()
                .enumerate()
                .all(|(gi, g)| g.slack.is_some() || self.rows.value(gi) <= 1e-6);
            if pred <= options.gradient_tolerance * cost.max(1.0) && hard_ok {
                return report(
                    cost,
                    it,
                    qp_iterations,
                    pred,
                    SqpStatus::Converged,
                    None,
                    self,
                );
            }
            let step_norm = self.step.iter().fold(0.0f64, |m, d| m.max(d.abs()));
            if step_norm <= options.step_tolerance {
                return report(
                    cost,
                    it + 1,
                    qp_iterations,
                    pred,
                    SqpStatus::SmallStep,
                    None,
                    self,
                );
            }
            let mut alpha = 1.0;
            let accepted = loop {
                for i in 0..n {
                    self.trial[i] = u[i] + alpha * self.step[i];
                }
                let trial = std::mem::take(&mut self.trial);
                let trial_cost = self.linearise(sqp, &trial, reference);
                self.trial = trial;
                let m = self.merit(trial_cost, mu);
                if trial_cost.is_finite() && m <= phi - options.armijo * alpha * pred.max(0.0) {
                    cost = trial_cost;
                    break true;
                }
                alpha *= 0.5;
                if alpha < options.min_step {
                    break false;
                }
            };
            if !accepted {
                cost = self.linearise(sqp, u, reference);
                sqp.shooting.condense();
                let status = SqpStatus::LineSearchFailed;
                return report(cost, it + 1, qp_iterations, pred, status, None, self);
            }
            u.copy_from_slice(&self.trial);
            sqp.shooting.condense();
        }
        let status = SqpStatus::MaxIterations;
        report(
            cost,
            options.max_iterations,
            qp_iterations,
            pred,
            status,
            None,
            self,
        )
    }
}
