//! The start-up reference of eq. (29) in plant time, as the runtime uses it: angle, speed and
//! acceleration together, from [`crate::ocp::Ramp`] (the one implementation of eq. 29, with
//! `H(0) = 1/2`). Before `t = 0` the reference rests at its initial value.

use crate::ocp::Ramp;

/// Reference angle, speed and acceleration at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    /// `r1`, rad.
    pub angle: f64,
    /// `r2`, rad/s.
    pub speed: f64,
    /// `dr2/dt`, rad/s^2.
    pub accel: f64,
}

/// Eq. (29) and its first two derivatives at plant time `t` (clamped to `t >= 0`).
#[inline]
pub fn ramp(t: f64) -> Reference {
    let t = t.max(0.0);
    Reference {
        angle: Ramp::angle(t),
        speed: Ramp::speed(t),
        accel: Ramp::acceleration(t),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, FRAC_PI_8, PI};

    #[test]
    fn values_on_both_sides_and_on_the_switch() {
        let r = ramp(0.0);
        assert_eq!((r.angle, r.speed, r.accel), (FRAC_PI_2, 0.0, FRAC_PI_4));
        let r = ramp(2.0);
        assert!((r.angle - PI).abs() < 1e-15);
        assert!((r.speed - FRAC_PI_2).abs() < 1e-15);
        assert!((r.accel - FRAC_PI_8).abs() < 1e-15, "H(0) = 1/2");
        let r = ramp(4.0);
        assert!((r.angle - 2.0 * PI).abs() < 1e-15);
        assert_eq!(r.accel, 0.0);
        assert_eq!(ramp(-1.0), ramp(0.0));
    }

    #[test]
    fn speed_is_the_derivative_of_the_angle() {
        for t in [0.3, 1.0, 1.9, 2.5, 7.0] {
            let h = 1e-6;
            let fd = (ramp(t + h).angle - ramp(t - h).angle) / (2.0 * h);
            assert!((fd - ramp(t).speed).abs() < 1e-6, "t = {t}");
        }
    }
}
