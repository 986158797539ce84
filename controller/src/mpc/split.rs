//! Split real-time iterations (`[mpc] phases = "split"`): a preparation phase after each
//! command, a feedback phase when the state arrives.
//!
//! After a command goes out, the controller predicts the state at the next sample from the
//! last measurement under the plan it sent, shifts the warm start there, and linearises and
//! condenses the OCP at that prediction: everything the QP needs, before the measurement
//! exists. When the state arrives, the feedback phase embeds its deviation `d` from the
//! prediction in the condensed gradient through the Gauss-Newton Hessian's block between the
//! knots and the initial state (`grad + M d`, the initial-value embedding of Diehl's real-time
//! iteration, acados' preparation / feedback split), and in the chance constraints' rows
//! through their derivatives in the initial state (each row's constant moved to first
//! order, [`crate::ocp::ConstraintRows::embed`]), solves the QP and publishes. The
//! linearisation is taken at the prediction instead of the measurement: the step differs
//! from the whole iteration's by second-order terms in `d`.

use super::{CycleOutcome, Mpc, PhaseTimes};
use crate::config::Phases;
use crate::model::Model;
use crate::ocp::{QpSolver, Reference, Shooting};
use crate::propagate::{rk4_step, PiecewiseLinear};

/// The state of split real-time iterations ([`Phases::Split`]).
#[derive(Clone, Debug)]
pub(super) struct Split<const NX: usize> {
    on: bool,
    /// The iteration prepared for the next sample.
    prepared: Option<Prepared<NX>>,
    /// The last measured state and its time.
    measured: Option<(f64, [f64; NX])>,
    /// An adaptive controller's measurement not yet observed by its posterior (observed at
    /// the next preparation, outside the feedback phase).
    pending: Option<(f64, [f64; NX])>,
    /// The plan in force until the pending measurement, and its start.
    applied: Vec<f64>,
    applied_start: Option<f64>,
}

/// A prepared iteration: linearised and condensed at the predicted state `x` at time `t`.
#[derive(Clone, Copy, Debug)]
struct Prepared<const NX: usize> {
    t: f64,
    x: [f64; NX],
    cost: f64,
    /// Full iterations done at the prediction before the prepared one.
    iterations: u32,
    qp_iterations: u32,
}

impl<const NX: usize> Split<NX> {
    /// Off, for a plan of `n` values.
    pub(super) fn new(n: usize) -> Self {
        Self {
            on: false,
            prepared: None,
            measured: None,
            pending: None,
            applied: vec![0.0; n],
            applied_start: None,
        }
    }

    /// Forgets everything but the setting (a reset): `plan` is the new first plan.
    pub(super) fn forget(&mut self, plan: &[f64]) {
        self.prepared = None;
        self.measured = None;
        self.pending = None;
        self.applied.copy_from_slice(plan);
        self.applied_start = None;
    }
}

impl<Q, M, R, const NX: usize, const NU: usize, const NW: usize, const NG: usize>
    Mpc<Q, M, R, NX, NU, NW, NG>
where
    Q: QpSolver,
    M: Model<NX, NU> + Copy,
    R: Reference<NX> + Copy,
{
    /// Whole or split real-time iterations: `[mpc] phases`.
    pub fn phases(&self) -> Phases {
        if self.split.on {
            Phases::Split
        } else {
            Phases::Whole
        }
    }

    /// Chooses whole or split real-time iterations ([`Mpc::step`]). Split iterations need a
    /// problem that tracks its initial state (others stay whole); chance constraints' rows
    /// then carry their derivatives in the initial state too. At start-up only (allocates).
    pub fn with_phases(mut self, phases: Phases) -> Self {
        self.split.on = phases == Phases::Split && self.sqp.shooting.track_initial_state();
        if self.split.on {
            if let Some(chance) = self.chance.as_deref_mut() {
                chance.track_initial_state();
            }
        }
        self.split.applied.copy_from_slice(&self.plan);
        self
    }

    /// One cycle as [`Mpc::phases`] says: [`Mpc::cycle`] (whole) or [`Mpc::feedback`]
    /// (split). Allocates nothing.
    pub fn step(&mut self, t: f64, x: [f64; NX]) -> CycleOutcome {
        if self.split.on {
            self.feedback(t, x)
        } else {
            self.cycle(t, x)
        }
    }

    /// The preparation phase of a split iteration for the sample expected at `t_next`, after
    /// the last cycle's command went out: the state predicted from the last measurement under
    /// the plan just sent (the model at its nominal parameters, RK4 at the OCP's integrator
    /// step), the warm start shifted to `t_next`, `[mpc] iterations - 1` full iterations and
    /// the last linearisation and condensing there. An adaptive controller's posterior first
    /// observes the last measurement. Returns where its time went, or `None` when nothing
    /// was prepared (whole iterations, no measurement yet, `t_next` not after it, a failed
    /// iteration): the next cycle is then a whole one. Allocates nothing.
    pub fn prepare(&mut self, t_next: f64) -> Option<PhaseTimes> {
        self.split.prepared = None;
        let (t, x) = self.split.measured.filter(|_| self.split.on)?;
        if !(t_next > t && t_next.is_finite()) {
            return None;
        }
        let mut phases = PhaseTimes::default();
        let clock = std::time::Instant::now();
        self.observe_pending();
        phases.estimate_ns = clock.elapsed().as_nanos() as u64;
        let clock = std::time::Instant::now();
        let x_next = self.predict(t, x, t_next)?;
        self.set_up(t_next, x_next);
        phases.shift_ns = clock.elapsed().as_nanos() as u64;
        let mut outcome = CycleOutcome::started(phases);
        for _ in 1..self.iterations {
            if !self.iterate(&mut outcome, t_next) {
                return None;
            }
        }
        let cost = self.prepare_last(&mut outcome.phases, t_next)?;
        self.split.prepared = Some(Prepared {
            t: t_next,
            x: x_next,
            cost: if outcome.cost.is_nan() {
                cost
            } else {
                outcome.cost
            },
            iterations: outcome.iterations,
            qp_iterations: outcome.qp_iterations,
        });
        Some(outcome.phases)
    }

    /// The feedback phase of a split iteration at plant time `t` from the measured state
    /// `x`: with an iteration prepared for `t`, the measured deviation from its predicted
    /// state moves the prepared gradient (initial-value embedding), one QP is solved and the
    /// full step taken; no linearisation, no condensing. Otherwise (nothing prepared, or
    /// prepared for another time: a skipped sample) a whole cycle. Allocates nothing.
    pub fn feedback(&mut self, t: f64, x: [f64; NX]) -> CycleOutcome {
        let tolerance = 1e-6 * self.spacing();
        let prepared = self.split.prepared.take();
        let Some(p) = prepared.filter(|p| (p.t - t).abs() <= tolerance) else {
            let clock = std::time::Instant::now();
            self.observe_pending();
            self.observe_applied(t, x);
            let phases = PhaseTimes {
                estimate_ns: clock.elapsed().as_nanos() as u64,
                ..PhaseTimes::default()
            };
            let outcome = self.whole_iterations(t, x, phases);
            self.split.measured = Some((t, x));
            self.split.applied.copy_from_slice(&self.plan);
            self.split.applied_start = self.plan_start;
            return outcome;
        };
        let dx: [f64; NX] = std::array::from_fn(|s| x[s] - p.x[s]);
        let mut outcome = CycleOutcome {
            iterations: p.iterations,
            qp_iterations: p.qp_iterations,
            cost: p.cost,
            ..CycleOutcome::started(PhaseTimes::default())
        };
        self.feedback_step(&mut outcome, &dx);
        self.accept_plan(&mut outcome);
        self.split.measured = Some((t, x));
        if self.adaptive.is_some() {
            self.split.pending = Some((t, x));
        }
        outcome
    }

    /// The last iteration's linearisation and condensing (and the chance constraints' rows)
    /// at the prepared state, its times into `phases`; the cost there, `None` if it failed.
    fn prepare_last(&mut self, phases: &mut PhaseTimes, t_next: f64) -> Option<f64> {
        let Some(chance) = self.chance.as_deref_mut() else {
            let cost = self.sqp.prepare(&self.scratch).ok();
            phases.add(self.sqp.iteration_times());
            return cost;
        };
        let reference = *self.sqp.shooting.reference();
        let cost = chance.prepare(&mut self.sqp, &self.scratch, &reference, t_next);
        phases.add_chance(chance.times());
        cost.ok()
    }

    /// The feedback's QP and step from the measured deviation `dx` (with the chance
    /// constraints' rows embedded too, if any), counted into `outcome`.
    fn feedback_step(&mut self, outcome: &mut CycleOutcome, dx: &[f64; NX]) {
        let Some(chance) = self.chance.as_deref_mut() else {
            let result = self.sqp.feedback(&mut self.scratch, dx);
            outcome.phases.add(self.sqp.iteration_times());
            match result {
                Ok(qp) => {
                    outcome.iterations += 1;
                    outcome.qp_iterations += qp;
                }
                Err(_) => outcome.solved = false,
            }
            return;
        };
        let result = chance.feedback(&mut self.sqp, &mut self.scratch, dx, outcome.cost);
        outcome.phases.add_chance(chance.times());
        outcome.count_chance_step(result);
    }

    /// An adaptive controller's posterior observes the pending measurement; the plan sent
    /// after it (the current one: called before the warm start is shifted) becomes the
    /// applied one.
    fn observe_pending(&mut self) {
        if let Some((t, x)) = self.split.pending.take() {
            self.observe_applied(t, x);
            self.split.applied.copy_from_slice(&self.plan);
            self.split.applied_start = self.plan_start;
        }
    }

    /// An adaptive controller's posterior observes `x` at `t` under the applied plan.
    fn observe_applied(&mut self, t: f64, x: [f64; NX]) {
        if let Some(a) = self.adaptive.as_deref_mut() {
            let applied = PiecewiseLinear {
                start: self.split.applied_start.unwrap_or(t),
                spacing: self.sqp.shooting.grid().spacing(),
                knots: &self.split.applied,
            };
            a.observe(t, x, &applied, &mut self.sqp.shooting);
        }
    }

    /// The state at `t_next` from `x` at `t` under the current plan (which starts at `t`):
    /// the model at its nominal parameters, RK4 at the OCP's integrator step or finer. `None`
    /// if not finite or more than a horizon ahead.
    fn predict(&self, t: f64, x: [f64; NX], t_next: f64) -> Option<[f64; NX]> {
        let grid = self.sqp.shooting.time_grid();
        let span = t_next - t;
        if span > grid.h * grid.steps as f64 {
            return None;
        }
        let steps = (span / grid.h).ceil().max(1.0) as usize;
        let h = span / steps as f64;
        let plan = PiecewiseLinear {
            start: self.plan_start.unwrap_or(t),
            spacing: self.spacing(),
            knots: &self.plan,
        };
        let model = self.sqp.shooting.model();
        let mut x = x;
        for k in 0..steps {
            x = rk4_step(model, &x, t + k as f64 * h, h, &plan, &self.nominal);
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::Drivetrain;
    use crate::mpc::{AnyMpc, ClosedLoopSpec, Mode, MpcSettings};
    use crate::ocp::{DecoupledShooting, Setpoint};
    use crate::setup;

    fn config(phases: Phases) -> Config {
        let mut cfg = Config::paper();
        cfg.mpc.phases = phases;
        cfg
    }

    /// At a point where every residual of the cost is zero (the drivetrain at rest at its
    /// rest angle under no torque, tracking that rest state, the damping uncertain so that
    /// the nodes differ but their states do not), the gradient's derivative in the initial
    /// state is the Gauss-Newton cross block exactly: central differences of the gradient
    /// must reproduce the embedding's matrix.
    #[test]
    fn the_initial_state_block_is_the_gradients_derivative_where_the_residuals_vanish() {
        let cfg = Config::from_toml(
            "[[uncertain]]\nparameter = \"damping\"\ndistribution = \"uniform\"\nlow = 0.3\n\
             high = 0.7\n",
        )
        .unwrap();
        let settings = MpcSettings::from_config(&cfg).unwrap();
        let colloc = setup::collocation(
            &settings.model,
            settings.initial,
            &settings.uncertainty,
            settings.problem.expansion,
        )
        .unwrap();
        assert!(colloc.nodes() > 4, "two packs, one padded");
        let rest = [cfg.plant.rest_angle, 0.0];
        let mut shooting: DecoupledShooting<Drivetrain, Setpoint<2>, 2> = settings
            .problem
            .shooting(settings.model, Setpoint(rest), colloc);
        assert!(shooting.track_initial_state());
        let u = vec![0.0; shooting.controls()];
        let mut gradient_at = |x0: [f64; 2]| {
            shooting.set_initial_state(x0);
            let cost = shooting.evaluate(&u, true);
            (
                cost,
                shooting.gradient().to_vec(),
                shooting.initial_state_block().to_vec(),
            )
        };
        let (cost, _, block) = gradient_at(rest);
        assert!(cost.abs() < 1e-20, "residuals vanish: K = {cost}");
        let scale = block.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(scale > 1e-2, "the controls move the state: {scale}");
        let delta = 1e-5;
        for s in 0..2 {
            let shifted = |sign: f64| {
                let mut x = rest;
                x[s] += sign * delta;
                x
            };
            let (_, plus, _) = gradient_at(shifted(1.0));
            let (_, minus, _) = gradient_at(shifted(-1.0));
            for i in 0..u.len() {
                let fd = (plus[i] - minus[i]) / (2.0 * delta);
                let m = block[i * 2 + s];
                assert!(
                    (fd - m).abs() <= 1e-7 * scale,
                    "knot {i}, state {s}: difference {fd}, block {m}"
                );
            }
        }
    }

    /// A speed limit that binds within the first cycles' horizons (the catch-up from rest at
    /// 1.3 rad overshoots 1.2 rad/s), Cantelli's cones or the quantile rows, soft.
    fn speed_limit(method: &str) -> Vec<crate::config::ConstraintSpec> {
        Config::from_toml(&format!(
            "[[constraint]]\nstate = \"speed\"\nupper = 1.2\nprobability = 0.9\n\
             method = \"{method}\"\n"
        ))
        .unwrap()
        .constraint
    }

    /// When the plant is exactly what the preparation predicts, the measured deviation is
    /// zero and the split iteration is the whole one at the same state: the same plans, bit
    /// for bit, cycle after cycle (the bookkeeping of the warm start, the time and the
    /// prepared iteration checked), for the robust and the nominal MPC and both QP solvers,
    /// and with chance constraints (cones and quantile rows) that change the plans (against
    /// an unconstrained MPC fed the same states).
    #[test]
    fn split_iterations_equal_whole_ones_when_the_prediction_is_exact() {
        use crate::config::QpKind;
        let chance = [None, Some("moment"), Some("quantile")];
        let cases = chance
            .into_iter()
            .flat_map(|c| [QpKind::Box, QpKind::Clarabel].map(|qp| (c, qp)))
            .filter(|(c, qp)| c.is_none() || *qp == QpKind::Clarabel);
        for (limit, qp) in cases {
            for mode in [Mode::Robust, Mode::Nominal] {
                let build = |phases| {
                    let mut cfg = config(phases);
                    cfg.mpc.qp = qp;
                    cfg.constraint = limit.map(speed_limit).unwrap_or_default();
                    AnyMpc::from_config(&cfg, mode).unwrap()
                };
                let (mut whole, mut split) = (build(Phases::Whole), build(Phases::Split));
                let mut free = {
                    let mut cfg = config(Phases::Whole);
                    cfg.mpc.qp = qp;
                    AnyMpc::from_config(&cfg, mode).unwrap()
                };
                assert_eq!(split.phases(), Phases::Split);
                let period = 0.01;
                let mut x = [1.3, 0.0];
                let (mut prepared, mut changed) = (0, 0);
                for k in 0..60 {
                    let t = k as f64 * period;
                    let a = whole.cycle(t, x);
                    let b = split.step(t, x);
                    let case = format!("{limit:?} {mode:?} {qp:?} cycle {k}");
                    assert!(a.solved && b.solved, "{case}");
                    assert_eq!(whole.plan(), split.plan(), "{case}");
                    assert_eq!(
                        (a.softened, a.max_slack),
                        (b.softened, b.max_slack),
                        "{case}"
                    );
                    free.cycle(t, x);
                    changed += usize::from(free.plan() != whole.plan());
                    // The next sample's time as the next cycle computes it (a prepared time a
                    // rounding error away is taken too, with its own reference times).
                    let next = (k + 1) as f64 * period;
                    prepared += usize::from(split.prepare(next).is_some());
                    // The plant: the prediction's own arithmetic, from the whole MPC's plan.
                    x = whole.predict(t, x, next).unwrap();
                }
                assert_eq!(prepared, 60, "{mode:?} {qp:?}");
                if limit.is_some() {
                    assert!(
                        changed > 10,
                        "{limit:?} {mode:?}: the limit binds ({changed})"
                    );
                }
            }
        }
    }

    /// The split loop with a chance constraint that binds (the speed limit of
    /// `configs/speed_limit.toml` through the catch-up from rest angle 1.1, below the
    /// nominal pi/2, on a plant whose damping is 30% off, as the unconstrained test above):
    /// its rows embed the measured deviation, and the closed
    /// loop's tracking cost and energy stay within 1% of the whole loop's, its largest speed
    /// over the limit within 0.01 rad/s of it and its share of steps over the limit within
    /// one percentage point (the limit changes the whole loop's cost by more than 1%); for the
    /// robust, the nominal and the adaptive MPC.
    #[test]
    fn the_constrained_split_closed_loop_tracks_as_well_as_the_whole_one() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/speed_limit.toml"
        ))
        .unwrap();
        let spec = ClosedLoopSpec {
            duration: 6.0,
            plant_hz: 1000.0,
            control_hz: 100.0,
            rest_angle: 1.1,
        };
        let disturbed = crate::mpc::Disturbances {
            damping_factor: 1.3,
            ..crate::mpc::Disturbances::default()
        };
        for mode in [Mode::Robust, Mode::Nominal, Mode::Adaptive] {
            let run = |phases| {
                let mut cfg = Config::from_toml(&text).unwrap();
                if mode == Mode::Adaptive {
                    // Its posterior narrows the spread: a lower limit, so that it binds.
                    cfg.constraint[0].upper = Some(1.75);
                }
                cfg.mpc.phases = phases;
                cfg.validate().unwrap();
                crate::mpc::closed_loop_with(&cfg, mode, spec, &disturbed).unwrap()
            };
            let (whole, split) = (run(Phases::Whole), run(Phases::Split));
            let free = crate::mpc::closed_loop_with(&config(Phases::Whole), mode, spec, &disturbed)
                .unwrap();
            assert!(
                (free.cost - whole.cost).abs() > 0.01 * whole.cost,
                "{mode:?}: the limit binds: cost {} free, {} constrained",
                free.cost,
                whole.cost
            );
            assert_tracks_alike(mode, &split, &whole);
            let (a, b) = (split.violation.unwrap(), whole.violation.unwrap());
            assert!(
                (a.max_excess - b.max_excess).abs() <= 0.01,
                "{mode:?}: excess {} split, {} whole",
                a.max_excess,
                b.max_excess
            );
            assert!(
                (a.time_fraction - b.time_fraction).abs() <= 0.01,
                "{mode:?}: share over the limit {} split, {} whole",
                a.time_fraction,
                b.time_fraction
            );
        }
    }

    /// The split loop failed no cycle, and its tracking cost and energy are within 1% of the
    /// whole loop's.
    fn assert_tracks_alike(
        mode: Mode,
        split: &crate::mpc::ClosedLoopResult,
        whole: &crate::mpc::ClosedLoopResult,
    ) {
        assert_eq!(split.failed_cycles, 0, "{mode:?}");
        let rel = |a: f64, b: f64| (a - b).abs() / b;
        assert!(
            rel(split.cost, whole.cost) <= 0.01,
            "{mode:?}: cost {} split against {} whole",
            split.cost,
            whole.cost
        );
        assert!(
            rel(split.energy, whole.energy) <= 0.01,
            "{mode:?}: energy {} split against {} whole",
            split.energy,
            whole.energy
        );
    }

    /// With the plant not what the controller predicts (another rest angle than the nominal,
    /// a damping 30% off), the split iterations linearise at the prediction and embed the
    /// deviation: the closed loop's tracking cost and energy stay within 1% of the whole
    /// iterations'.
    #[test]
    fn the_split_closed_loop_tracks_as_well_as_the_whole_one() {
        let spec = ClosedLoopSpec {
            duration: 6.0,
            plant_hz: 1000.0,
            control_hz: 100.0,
            rest_angle: 1.1,
        };
        let disturbed = crate::mpc::Disturbances {
            damping_factor: 1.3,
            ..crate::mpc::Disturbances::default()
        };
        for mode in [Mode::Robust, Mode::Nominal, Mode::Adaptive] {
            let run = |phases| {
                crate::mpc::closed_loop_with(&config(phases), mode, spec, &disturbed).unwrap()
            };
            let (whole, split) = (run(Phases::Whole), run(Phases::Split));
            assert_tracks_alike(mode, &split, &whole);
        }
    }

    /// The CSTR (four states, two scaled inputs, two uncertain parameters) on a corner of
    /// do-mpc's scenario box, its 50 steps from do-mpc's x0: the split loop's tracking sum and
    /// hottest reactor temperature stay within 1% of the whole loop's, without the chance
    /// constraint on `T_R` and with it (`configs/cstr.toml` as shipped), where the hottest
    /// temperature also stays within 0.2 degC of the whole loop's.
    #[test]
    fn the_cstr_split_closed_loop_tracks_as_well_as_the_whole_one() {
        for constrained in [false, true] {
            cstr_split_against_whole(constrained);
        }
    }

    fn cstr_split_against_whole(constrained: bool) {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/cstr.toml"))
                .unwrap();
        let corner = [("alpha".to_string(), 0.95), ("beta".to_string(), 0.9)];
        let run = |phases| {
            let mut cfg = Config::from_toml(&text).unwrap();
            if !constrained {
                cfg.constraint.clear();
            }
            cfg.mpc.phases = phases;
            cfg.validate().unwrap();
            crate::mpc::model_closed_loop::<crate::model::Cstr, 4, 2, 4, 5>(
                &cfg,
                Mode::Robust,
                &corner,
                50,
                10,
            )
            .unwrap()
        };
        let (whole, split) = (run(Phases::Whole), run(Phases::Split));
        assert_eq!(split.failed_cycles, 0);
        let tracking =
            |r: &crate::mpc::ModelLoopResult| r.x.iter().map(|x| (x[1] - 0.6).powi(2)).sum::<f64>();
        let hottest =
            |r: &crate::mpc::ModelLoopResult| r.x.iter().map(|x| x[2]).fold(f64::MIN, f64::max);
        let (a, b) = (tracking(&split), tracking(&whole));
        assert!(
            (a - b).abs() <= 0.01 * b,
            "constrained {constrained}: sum (C_b - 0.6)^2: {a} split, {b} whole"
        );
        let (a, b) = (hottest(&split), hottest(&whole));
        let tolerance = if constrained { 0.2 } else { 0.01 * b };
        assert!(
            (a - b).abs() <= tolerance,
            "constrained {constrained}: max T_R: {a} split, {b} whole"
        );
    }
}
