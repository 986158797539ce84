//! Reference trajectories `r(t)`.

use std::f64::consts::PI;

/// A reference trajectory for all `NX` states.
pub trait Reference<const NX: usize>: Sync {
    /// `r(t)`.
    fn value(&self, t: f64) -> [f64; NX];
}

/// eq. (29): the smoothed ramp `r1 = (pi/8 t^2 + pi/2) H(2 - t) + pi/2 t H(t - 2)` for the angle,
/// and its derivative `r2 = r1'` for the speed. `H(0) = 1/2`, so at `t = 2` the two branches
/// are averaged (they coincide there: both give `pi`).
#[derive(Clone, Copy, Debug, Default)]
pub struct Ramp;

fn heaviside(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        0.0
    } else {
        0.5
    }
}

impl Ramp {
    /// `r1(t)`, eq. (29).
    pub fn angle(t: f64) -> f64 {
        (PI / 8.0 * t * t + PI / 2.0) * heaviside(2.0 - t) + PI / 2.0 * t * heaviside(t - 2.0)
    }

    /// `r1'(t)`.
    pub fn speed(t: f64) -> f64 {
        PI / 4.0 * t * heaviside(2.0 - t) + PI / 2.0 * heaviside(t - 2.0)
    }

    /// `r1''(t)`.
    pub fn acceleration(t: f64) -> f64 {
        PI / 4.0 * heaviside(2.0 - t)
    }
}

impl Reference<2> for Ramp {
    fn value(&self, t: f64) -> [f64; 2] {
        [Self::angle(t), Self::speed(t)]
    }
}

/// Constant setpoints for all `NX` states: eq. (25)'s `r` of a model without a ramp (do-mpc's
/// CSTR: `C_b = 0.6`; a state with no weight in `Q` may hold any value).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint<const NX: usize>(pub [f64; NX]);

impl<const NX: usize> Reference<NX> for Setpoint<NX> {
    fn value(&self, _t: f64) -> [f64; NX] {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_is_continuous_with_its_derivative() {
        for t in [0.5, 1.9, 2.0, 2.1, 7.0] {
            let h = 1e-6;
            let fd = (Ramp::angle(t + h) - Ramp::angle(t - h)) / (2.0 * h);
            assert!((fd - Ramp::speed(t)).abs() < 1e-6, "t = {t}");
        }
        assert!((Ramp::angle(2.0) - PI).abs() < 1e-15);
        assert_eq!(Ramp::angle(0.0), PI / 2.0);
    }
}
