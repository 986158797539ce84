//! The [`Planner`] trait the controller cycle calls, and the computed-torque
//! [`FeedforwardPlanner`].

use super::reference::ramp;
use crate::config::Config;
use crate::model::{Describe, Drivetrain};
use crate::setup::ProblemSettings;
use shm_types::ModelTag;

/// The wire's [`ModelTag`] of model `M` (its name and dimensions).
///
/// # Panics
/// If the model has more states or inputs than the wire carries, or a name longer than
/// [`shm_types::MAX_MODEL_NAME`]: a property of the model's code, checked by its tests.
pub fn model_tag<M: Describe<NX, NU>, const NX: usize, const NU: usize>() -> ModelTag {
    ModelTag::new(M::NAME, NX, NU).unwrap_or_else(|| {
        panic!(
            "model {:?} does not fit the wire ({NX} states, {NU} inputs, at most {} and {})",
            M::NAME,
            shm_types::MAX_STATES,
            shm_types::MAX_INPUTS
        )
    })
}

/// How a plan came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanStatus {
    /// Computed within the planner's own limits.
    Ok,
    /// An iterative planner stopped at its iteration limit; the plan is the last iterate.
    MaxIterations,
    /// A fallback law produced the plan (still a valid plan).
    Fallback,
    /// A valid plan that relaxes a soft chance constraint (its slack is active).
    Softened,
    /// No usable plan: the cycle publishes the shifted previous plan instead.
    Failed,
    /// No usable plan because the hard chance constraints are infeasible: the cycle publishes
    /// the shifted previous plan and says why.
    Infeasible,
}

/// What [`Planner::plan`] produced. The knot values themselves are in the caller's buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanOutcome {
    /// Knots written per input, `2..=knots.len() / inputs`.
    pub n_knots: usize,
    /// Seconds between knots, > 0.
    pub knot_spacing: f64,
    /// Plant time of the first knot (usually the `t` passed in).
    pub plan_start: f64,
    /// How the plan came about.
    pub status: PlanStatus,
}

impl PlanOutcome {
    /// A failed outcome (no knots).
    pub fn failed(t: f64) -> Self {
        Self {
            n_knots: 0,
            knot_spacing: 0.0,
            plan_start: t,
            status: PlanStatus::Failed,
        }
    }
}

/// An estimate of the uncertain parameter, for an adaptive planner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Point estimate.
    pub value: f64,
    /// Lower end of the credible interval.
    pub low: f64,
    /// Upper end of the credible interval.
    pub high: f64,
    /// Effective sample size.
    pub ess: f64,
}

/// A receding-horizon planner of one model. The controller cycle is generic over it, so a
/// planner is called without dynamic dispatch.
pub trait Planner {
    /// Plan from the measured state (the model's state vector) at plant time `t`; writes knot
    /// values into `knots` knot-major (input `j` of knot `k` at `k * inputs + j`; len =
    /// capacity), returns how many knots per input, the knot spacing, the plan start time and
    /// a status. A state of the wrong length fails. Must not allocate.
    fn plan(&mut self, t: f64, state: &[f64], knots: &mut [f64]) -> PlanOutcome;

    /// The model the planner predicts with: its plans have `n_inputs` inputs and it takes
    /// states of `n_states` values; the controller refuses a plant of another model.
    fn model(&self) -> ModelTag;

    /// Short name for logs and reports.
    fn name(&self) -> &'static str;

    /// The current estimate of the uncertain parameter, for planners that estimate one.
    /// The default: none (the command's estimate fields stay NaN).
    fn estimate(&self) -> Option<Estimate> {
        None
    }

    /// The plant restarted (a new plant run id) and its clock starts again at `t`: forget what
    /// belongs to the old run (a warm start, a posterior). The controller cycle decides this
    /// once, where the state arrives, and calls it before the new run's first plan. Must not
    /// allocate. The default: nothing to forget.
    fn reset(&mut self, t: f64) {
        let _ = t;
    }

    /// The last plan went out and the next state is expected at plant time `t_next`: prepare
    /// what can be done before it arrives (a split real-time iteration's linearisation), so
    /// that [`Planner::plan`] has less to do. Returns whether anything was prepared. Must not
    /// allocate. The default: nothing to prepare.
    fn prepare(&mut self, t_next: f64) -> bool {
        let _ = t_next;
        false
    }

    /// Constrained QPs whose warm start failed and were solved again from the cold start,
    /// since construction (the chance-constrained MPC's dense method). The default: none.
    fn qp_cold_restarts(&self) -> u64 {
        0
    }
}

impl<P: Planner + ?Sized> Planner for Box<P> {
    fn plan(&mut self, t: f64, state: &[f64], knots: &mut [f64]) -> PlanOutcome {
        (**self).plan(t, state, knots)
    }
    fn prepare(&mut self, t_next: f64) -> bool {
        (**self).prepare(t_next)
    }
    fn model(&self) -> ModelTag {
        (**self).model()
    }
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn estimate(&self) -> Option<Estimate> {
        (**self).estimate()
    }
    fn reset(&mut self, t: f64) {
        (**self).reset(t)
    }
    fn qp_cold_restarts(&self) -> u64 {
        (**self).qp_cold_restarts()
    }
}

/// Gains and shape of the [`FeedforwardPlanner`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeedforwardGains {
    /// Proportional gain on the angle error, N m / rad.
    pub kp: f64,
    /// Derivative gain on the speed error, N m s / rad.
    pub kd: f64,
    /// Time constant with which the PD correction fades along the plan, seconds: the correction
    /// is exact at the measured state and should not be extrapolated over the whole horizon.
    pub fade: f64,
}

impl Default for FeedforwardGains {
    /// `kp = 25`, `kd = 10` (a critically damped error, natural frequency 5 rad/s, for `J = 1`),
    /// fading over 0.5 s.
    fn default() -> Self {
        Self {
            kp: 25.0,
            kd: 10.0,
            fade: 0.5,
        }
    }
}

/// Computed-torque feed-forward of the reference (eq. 29) through the nominal model's inverse
/// dynamics, plus a PD correction on the measured error, sampled at the MPC knots and clipped to
/// the torque bounds:
///
/// `u_k = clip(ID(r1(t_k), r2(t_k), r2'(t_k); p_nom) + (kp e1 + kd e2) exp(-(t_k - t) / fade))`,
/// `t_k = t + k T/N`, `k = 0..=N`, `e = r(t) - x(t)`.
///
/// It knows the nominal rest angle only, so a plant with another rest angle leaves a small
/// steady error that the PD term holds down; the gPC MPC is what handles that properly.
#[derive(Clone, Debug)]
pub struct FeedforwardPlanner {
    params: Vec<f64>,
    intervals: usize,
    spacing: f64,
    torque_min: f64,
    torque_max: f64,
    gains: FeedforwardGains,
}

impl FeedforwardPlanner {
    /// From the `[plant]` (nominal parameters) and `[mpc]` (horizon, intervals, torque bounds,
    /// read as [`ProblemSettings::real_time`]) sections, with [`FeedforwardGains::default`].
    pub fn from_config(cfg: &Config) -> Self {
        Self::new(cfg, FeedforwardGains::default())
    }

    /// With explicit gains.
    pub fn new(cfg: &Config, gains: FeedforwardGains) -> Self {
        let p = ProblemSettings::real_time(cfg);
        let intervals = p.grid.intervals.max(1);
        let [(torque_min, torque_max)] = p.bounds;
        Self {
            params: cfg.plant.to_vec(),
            intervals,
            spacing: p.grid.horizon / intervals as f64,
            torque_min,
            torque_max,
            gains,
        }
    }

    /// The knots a full plan has: `N + 1`.
    pub fn knots_per_plan(&self) -> usize {
        self.intervals + 1
    }
}

impl Planner for FeedforwardPlanner {
    fn plan(&mut self, t: f64, state: &[f64], knots: &mut [f64]) -> PlanOutcome {
        let n = self.knots_per_plan().min(knots.len());
        let &[angle, speed] = state else {
            return PlanOutcome::failed(t);
        };
        if n < 2 || !t.is_finite() || !angle.is_finite() || !speed.is_finite() {
            return PlanOutcome::failed(t);
        }
        let state = [angle, speed];
        let r = ramp(t);
        let correction =
            self.gains.kp * (r.angle - state[0]) + self.gains.kd * (r.speed - state[1]);
        for (k, u) in knots[..n].iter_mut().enumerate() {
            let dt = k as f64 * self.spacing;
            let rk = ramp(t + dt);
            let ff = Drivetrain::inverse_dynamics(rk.angle, rk.speed, rk.accel, &self.params);
            let fade = if self.gains.fade > 0.0 {
                (-dt / self.gains.fade).exp()
            } else {
                1.0
            };
            *u = (ff + correction * fade).clamp(self.torque_min, self.torque_max);
        }
        PlanOutcome {
            n_knots: n,
            knot_spacing: self.spacing,
            plan_start: t,
            status: PlanStatus::Ok,
        }
    }

    fn name(&self) -> &'static str {
        "feedforward"
    }

    fn model(&self) -> ModelTag {
        model_tag::<Drivetrain, 2, 1>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_the_reference_the_plan_is_the_clipped_computed_torque() {
        let cfg = Config::paper();
        let mut p = FeedforwardPlanner::from_config(&cfg);
        let mut knots = [0.0; 64];
        let r = ramp(0.7);
        let out = p.plan(0.7, &[r.angle, r.speed], &mut knots);
        assert_eq!(out.status, PlanStatus::Ok);
        assert_eq!(out.n_knots, 21);
        assert!((out.knot_spacing - 0.1).abs() < 1e-15);
        assert_eq!(out.plan_start, 0.7);
        let params = cfg.plant.to_vec();
        for (k, u) in knots[..21].iter().enumerate() {
            let rk = ramp(0.7 + k as f64 * 0.1);
            let ff = Drivetrain::inverse_dynamics(rk.angle, rk.speed, rk.accel, &params);
            assert!((u - ff.clamp(-3.0, 3.0)).abs() < 1e-12);
        }
    }

    #[test]
    fn errors_are_corrected_and_clipped() {
        let cfg = Config::paper();
        let mut p = FeedforwardPlanner::from_config(&cfg);
        let mut knots = [0.0; 64];
        // Far behind the reference: full positive torque at first.
        p.plan(0.0, &[0.0, 0.0], &mut knots);
        assert_eq!(knots[0], 3.0);
        // Far ahead: full negative torque.
        p.plan(0.0, &[3.0, 0.0], &mut knots);
        assert_eq!(knots[0], -3.0);
        assert!(knots[..21].iter().all(|u| (-3.0..=3.0).contains(u)));
    }

    #[test]
    fn bad_input_or_no_room_fails() {
        let mut p = FeedforwardPlanner::from_config(&Config::paper());
        let mut knots = [0.0; 64];
        assert_eq!(
            p.plan(0.0, &[f64::NAN, 0.0], &mut knots).status,
            PlanStatus::Failed
        );
        assert_eq!(
            p.plan(f64::INFINITY, &[0.0, 0.0], &mut knots).status,
            PlanStatus::Failed
        );
        assert_eq!(
            p.plan(0.0, &[0.0, 0.0], &mut knots[..1]).status,
            PlanStatus::Failed
        );
        assert_eq!(
            p.plan(0.0, &[0.0, 0.0, 0.0], &mut knots).status,
            PlanStatus::Failed,
            "a state of another model"
        );
        // A short buffer truncates the plan.
        assert_eq!(p.plan(0.0, &[0.0, 0.0], &mut knots[..5]).n_knots, 5);
    }
}
