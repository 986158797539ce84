//! The receding-horizon gPC controller ([`AnyMpc`]) of any model as a [`Planner`] of the
//! controller cycle.

use super::planner::{model_tag, Estimate, PlanOutcome, PlanStatus, Planner};
use crate::config::{Config, ConfigError};
use crate::model::{Describe, Drivetrain};
use crate::mpc::{AnyMpc, CycleOutcome, Mode, MpcSettings};
use crate::ocp::{Ramp, Reference, Setpoint};
use shm_types::ModelTag;

/// [`AnyMpc`] behind the [`Planner`] interface: one cycle per state, the whole plan copied into
/// the command. A failed cycle reports [`PlanStatus::Failed`], so that the controller cycle
/// publishes (and counts) the shifted previous plan. The drivetrain's by default, any model's
/// with the const parameters of [`crate::mpc::Mpc`].
pub struct MpcPlanner<
    M = Drivetrain,
    R = Ramp,
    const NX: usize = 2,
    const NU: usize = 1,
    const NW: usize = 2,
    const NG: usize = 3,
> {
    mpc: AnyMpc<M, R, NX, NU, NW, NG>,
    mode: Mode,
    tag: ModelTag,
    last: Option<CycleOutcome>,
}

impl MpcPlanner {
    /// Builds the drivetrain's `[mpc]` controller for `mode` (robust: the configured
    /// uncertainty; nominal: the nominal parameters only). All buffers are sized here.
    pub fn from_config(cfg: &Config, mode: Mode) -> Result<Self, ConfigError> {
        Ok(Self::wrap(AnyMpc::from_config(cfg, mode)?, mode))
    }
}

impl<M, const NX: usize, const NU: usize, const NW: usize, const NG: usize>
    MpcPlanner<M, Setpoint<NX>, NX, NU, NW, NG>
where
    M: Describe<NX, NU> + crate::model::FromParameters + Copy,
{
    /// Builds the `[mpc]` controller of a model that tracks setpoints (`[mpc] setpoint`), from
    /// [`MpcSettings::for_model`].
    pub fn for_model(cfg: &Config, mode: Mode) -> Result<Self, ConfigError> {
        let settings = MpcSettings::<M, Setpoint<NX>, NX, NU>::for_model(cfg)?;
        Ok(Self::wrap(AnyMpc::from_settings(&settings, mode)?, mode))
    }
}

impl<M, R, const NX: usize, const NU: usize, const NW: usize, const NG: usize>
    MpcPlanner<M, R, NX, NU, NW, NG>
where
    M: Describe<NX, NU> + Copy,
    R: Reference<NX> + Copy,
{
    fn wrap(mpc: AnyMpc<M, R, NX, NU, NW, NG>, mode: Mode) -> Self {
        Self {
            mpc,
            mode,
            tag: model_tag::<M, NX, NU>(),
            last: None,
        }
    }

    /// The last cycle's outcome (iterations, cost, where its time went).
    pub fn last_outcome(&self) -> Option<&CycleOutcome> {
        self.last.as_ref()
    }

    /// The controller inside.
    pub fn mpc(&self) -> &AnyMpc<M, R, NX, NU, NW, NG> {
        &self.mpc
    }
}

impl<M, R, const NX: usize, const NU: usize, const NW: usize, const NG: usize> Planner
    for MpcPlanner<M, R, NX, NU, NW, NG>
where
    M: Describe<NX, NU> + Copy,
    R: Reference<NX> + Copy,
{
    fn plan(&mut self, t: f64, state: &[f64], knots: &mut [f64]) -> PlanOutcome {
        let Ok(state) = <[f64; NX]>::try_from(state) else {
            return PlanOutcome::failed(t);
        };
        if !t.is_finite() || !state.iter().all(|v| v.is_finite()) {
            return PlanOutcome::failed(t);
        }
        let outcome = self.mpc.step(t, state);
        self.last = Some(outcome);
        let plan = self.mpc.plan();
        if outcome.infeasible {
            return PlanOutcome {
                status: PlanStatus::Infeasible,
                ..PlanOutcome::failed(t)
            };
        }
        if !outcome.solved || plan.len() > knots.len() {
            return PlanOutcome::failed(t);
        }
        knots[..plan.len()].copy_from_slice(plan);
        PlanOutcome {
            n_knots: plan.len() / NU,
            knot_spacing: self.mpc.spacing(),
            plan_start: t,
            status: if outcome.softened > 0 {
                PlanStatus::Softened
            } else {
                PlanStatus::Ok
            },
        }
    }

    /// Split iterations (`[mpc] phases = "split"`): linearise and condense for the state
    /// expected at `t_next`.
    fn prepare(&mut self, t_next: f64) -> bool {
        self.mpc.prepare(t_next).is_some()
    }

    fn qp_cold_restarts(&self) -> u64 {
        self.mpc.constraints().map_or(0, |c| c.qp().warm_failures())
    }

    /// The adaptive MPC's posterior: mean, 99% credible interval, effective sample size.
    fn estimate(&self) -> Option<Estimate> {
        self.mpc.estimate().map(|e| Estimate {
            value: e.mean,
            low: e.low99,
            high: e.high99,
            ess: e.ess,
        })
    }

    /// A new plant run restarted its clock: the old warm start is in the old time, and the
    /// adaptive MPC's posterior returns to the prior.
    fn reset(&mut self, t: f64) {
        self.mpc.reset(t);
    }

    fn model(&self) -> ModelTag {
        self.tag
    }

    fn name(&self) -> &'static str {
        match self.mode {
            Mode::Robust => "robust-mpc",
            Mode::Nominal => "nominal-mpc",
            Mode::Adaptive => "adaptive-mpc",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::reference::ramp;
    use std::f64::consts::FRAC_PI_2;

    fn planner(mode: Mode) -> MpcPlanner {
        MpcPlanner::from_config(&Config::paper(), mode).unwrap()
    }

    #[test]
    fn a_plan_spans_the_horizon_within_the_bounds() {
        for mode in [Mode::Robust, Mode::Nominal, Mode::Adaptive] {
            let mut p = planner(mode);
            let mut knots = [f64::NAN; 64];
            let out = p.plan(0.0, &[std::f64::consts::FRAC_PI_2, 0.0], &mut knots);
            assert_eq!(out.status, PlanStatus::Ok, "{mode:?}");
            assert_eq!(out.n_knots, 21);
            assert!((out.knot_spacing - 0.1).abs() < 1e-15);
            assert!(knots[..21].iter().all(|u| (-3.0..=3.0).contains(u)));
            // Behind the ramp's start (angle pi/2 at rest, the ramp climbs): push forwards.
            assert!(knots[5] > 0.0, "{mode:?}: {:?}", &knots[..21]);
        }
    }

    #[test]
    fn bad_states_fail_without_touching_the_warm_start() {
        let mut p = planner(Mode::Robust);
        let mut knots = [0.0; 64];
        let r = ramp(1.0);
        p.plan(1.0, &[r.angle, r.speed], &mut knots);
        let before = p.mpc().plan().to_vec();
        let out = p.plan(1.01, &[f64::NAN, 0.0], &mut knots);
        assert_eq!(out.status, PlanStatus::Failed);
        assert_eq!(p.mpc().plan(), &before[..]);
        // Too small a buffer for the whole plan: failed, not truncated.
        assert_eq!(
            p.plan(1.02, &[r.angle, r.speed], &mut knots[..10]).status,
            PlanStatus::Failed
        );
    }

    #[test]
    fn only_the_adaptive_planner_estimates_and_a_restart_returns_it_to_the_prior() {
        let mut knots = [0.0; 64];
        let x0 = |theta0: f64| [theta0, 0.0];
        for mode in [Mode::Robust, Mode::Nominal] {
            let mut p = planner(mode);
            p.plan(0.0, &x0(FRAC_PI_2), &mut knots);
            assert!(p.estimate().is_none(), "{mode:?}");
        }
        // The drivetrain at rest at theta0 = 1.0 (not the nominal pi/2): the measured states of
        // the plant under the planner's own plans narrow the posterior around the truth.
        let theta0 = 1.0;
        let cfg = Config::paper();
        let mut p = planner(Mode::Adaptive);
        let prior = {
            p.plan(0.0, &x0(theta0), &mut knots);
            p.estimate().unwrap()
        };
        assert!(prior.low < 0.8 && prior.high > 2.3, "{prior:?}");
        let model = crate::model::Drivetrain::new(cfg.plant);
        let mut params = cfg.plant;
        params.rest_angle = theta0;
        let params = params.to_vec();
        let mut x = x0(theta0);
        for i in 0..100 {
            let t = 0.01 * f64::from(i);
            let out = p.plan(t, &x, &mut knots);
            let plan = crate::propagate::PiecewiseLinear {
                start: t,
                spacing: out.knot_spacing,
                knots: &knots[..out.n_knots],
            };
            for k in 0..10 {
                let s = t + 0.001 * f64::from(k);
                x = crate::propagate::rk4_step(&model, &x, s, 0.001, &plan, &params);
            }
        }
        let e = p.estimate().unwrap();
        assert!(e.low <= theta0 && theta0 <= e.high, "{e:?}");
        assert!(e.high - e.low < 0.3, "{e:?}");
        assert!(e.ess < prior.ess, "{e:?} vs {prior:?}");
        // A plant restart (the clock goes back): the prior again.
        p.reset(0.0);
        p.plan(0.0, &x0(theta0), &mut knots);
        let again = p.estimate().unwrap();
        assert!(again.high - again.low > 1.0, "{again:?}");
    }

    #[test]
    fn a_restart_starts_again_from_computed_torque() {
        let cfg = Config::paper();
        let mut fresh = planner(Mode::Robust);
        let mut used = planner(Mode::Robust);
        let mut a = [0.0; 64];
        let mut b = [0.0; 64];
        for i in 0..50 {
            let t = 3.0 + 0.01 * f64::from(i);
            let r = ramp(t);
            used.plan(t, &[r.angle + 0.3, r.speed], &mut b);
        }
        let x0 = [cfg.plant.rest_angle, 0.0];
        fresh.plan(0.0, &x0, &mut a);
        // A new plant run whose clock starts again at 0.
        used.reset(0.0);
        used.plan(0.0, &x0, &mut b);
        for k in 0..21 {
            assert!((a[k] - b[k]).abs() < 1e-9, "knot {k}: {} vs {}", a[k], b[k]);
        }
    }
}
