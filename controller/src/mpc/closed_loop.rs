//! In-process closed loop, faster than real time and without IPC: the plant integrated at its
//! own rate, the controller run at its sampling period, each plan applied as the plant would.

use super::{AnyMpc, Mode};
use crate::config::{Config, ConfigError};
use crate::model::{Drivetrain, Model};
use crate::ocp::Ramp;
use crate::paper::REST_ANGLE;
use crate::propagate::{rk4_step, PiecewiseLinear};

/// Settings of an in-process closed loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedLoopSpec {
    /// Simulated seconds.
    pub duration: f64,
    /// Plant integration rate, Hz.
    pub plant_hz: f64,
    /// Controller sampling rate, Hz.
    pub control_hz: f64,
    /// The plant's true rest angle.
    pub rest_angle: f64,
}

/// What a closed loop did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ClosedLoopResult {
    /// Root mean square angle error against eq. (29).
    pub rms_angle: f64,
    /// Root mean square speed error.
    pub rms_speed: f64,
    /// `int (angle - r1)^2 + (speed - r2)^2 dt`.
    pub cost: f64,
    /// `int u^2 dt`.
    pub energy: f64,
    /// Final angle.
    pub final_angle: f64,
    /// Cycles whose solve failed (the shifted plan was applied).
    pub failed_cycles: usize,
    /// Controller cycles.
    pub cycles: usize,
    /// `[t, angle, speed]` at every controller cycle (the state the controller measured).
    #[serde(skip)]
    pub samples: Vec<[f64; 3]>,
}

/// Runs the loop from rest at the true rest angle.
pub fn closed_loop(
    cfg: &Config,
    mode: Mode,
    spec: ClosedLoopSpec,
) -> Result<ClosedLoopResult, ConfigError> {
    let mut mpc = AnyMpc::from_config(cfg, mode)?;
    let plant = Drivetrain::new(cfg.plant);
    let mut p = plant.nominal_parameters();
    p[REST_ANGLE] = spec.rest_angle;
    let mut x = plant.rest_state(&p);
    let h = 1.0 / spec.plant_hz;
    let steps = (spec.duration * spec.plant_hz).round() as usize;
    let per_cycle = ((spec.plant_hz / spec.control_hz).round() as usize).max(1);
    let spacing = mpc.spacing();
    let mut plan = mpc.plan().to_vec();
    let mut plan_start = 0.0;
    let (mut cost, mut energy, mut e_angle, mut e_speed) = (0.0, 0.0, 0.0, 0.0);
    let (mut failed, mut cycles) = (0, 0);
    let mut samples = Vec::with_capacity(steps / per_cycle + 1);
    for k in 0..steps {
        let t = k as f64 * h;
        if k % per_cycle == 0 {
            let outcome = mpc.cycle(t, x);
            samples.push([t, x[0], x[1]]);
            cycles += 1;
            if !outcome.solved {
                failed += 1;
            }
            plan.copy_from_slice(mpc.plan());
            plan_start = t;
        }
        let input = PiecewiseLinear {
            start: plan_start,
            spacing,
            knots: &plan,
        };
        use crate::propagate::Input;
        let u = input.value(t);
        let (da, ds) = (x[0] - Ramp::angle(t), x[1] - Ramp::speed(t));
        cost += (da * da + ds * ds) * h;
        energy += u * u * h;
        e_angle += da * da;
        e_speed += ds * ds;
        x = rk4_step(&plant, &x, t, h, &input, &p);
    }
    let n = steps.max(1) as f64;
    Ok(ClosedLoopResult {
        rms_angle: (e_angle / n).sqrt(),
        rms_speed: (e_speed / n).sqrt(),
        cost,
        energy,
        final_angle: x[0],
        failed_cycles: failed,
        cycles,
        samples,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn run(mode: Mode, rest_angle: f64) -> ClosedLoopResult {
        let spec = ClosedLoopSpec {
            duration: 10.0,
            plant_hz: 1000.0,
            control_hz: 100.0,
            rest_angle,
        };
        closed_loop(&Config::paper(), mode, spec).unwrap()
    }

    #[test]
    fn robust_mpc_tracks_the_ramp_across_the_support() {
        for theta0 in [PI / 4.0 + 0.01, PI / 2.0, 3.0 * PI / 4.0 - 0.01] {
            let r = run(Mode::Robust, theta0);
            assert_eq!(r.failed_cycles, 0, "theta0 = {theta0}: {r:?}");
            // The ramp reaches 5 pi at t = 10: the drivetrain must have followed it.
            assert!(
                (r.final_angle - Ramp::angle(10.0)).abs() < 0.5,
                "theta0 = {theta0}: {r:?}"
            );
            assert!(r.rms_angle < 0.5, "theta0 = {theta0}: {r:?}");
        }
    }
}
