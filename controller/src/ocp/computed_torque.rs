//! The computed-torque baseline of the paper's Fig. 4.

use super::control::ControlGrid;
use super::reference::Ramp;
use crate::model::Drivetrain;

/// Computed torque at the knots: `u_k = J r1''(t_k) + T_k(r1(t_k)) + T_b(r1(t_k), r2(t_k))`
/// from the nominal parameters `p` (eq. 28 solved for `u` along the reference (29)).
pub fn computed_torque(grid: &ControlGrid, p: &[f64], t0: f64) -> Vec<f64> {
    (0..grid.knots())
        .map(|k| {
            let t = t0 + grid.knot_time(k);
            Drivetrain::inverse_dynamics(Ramp::angle(t), Ramp::speed(t), Ramp::acceleration(t), p)
        })
        .collect()
}
