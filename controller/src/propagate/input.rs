//! Control signals `u(t)` fed to the integrator.

/// A scalar control signal.
pub trait Input: Sync {
    /// `u(t)`.
    fn value(&self, t: f64) -> f64;
}

/// A constant torque step `u(t) = c` for `t >= 0` (scenarios 1 and 2 of section V.A).
#[derive(Clone, Copy, Debug)]
pub struct Constant(pub f64);

impl Input for Constant {
    fn value(&self, _t: f64) -> f64 {
        self.0
    }
}

/// The hat-function control of eq. (20): linear interpolation of `knots` spaced `spacing`
/// apart from `start`; held at the end knots outside.
#[derive(Clone, Copy, Debug)]
pub struct PiecewiseLinear<'a> {
    pub start: f64,
    pub spacing: f64,
    pub knots: &'a [f64],
}

impl PiecewiseLinear<'_> {
    /// Interval index `a` and the weight of knot `a + 1` at time `t` (`u = (1-w) U_a + w U_{a+1}`).
    pub fn locate(&self, t: f64) -> (usize, f64) {
        let last = self.knots.len().saturating_sub(1);
        if last == 0 {
            return (0, 0.0);
        }
        let s = ((t - self.start) / self.spacing).clamp(0.0, last as f64);
        let a = (s.floor() as usize).min(last - 1);
        (a, s - a as f64)
    }
}

impl Input for PiecewiseLinear<'_> {
    /// eq. (20): `u(t) = sum_k U_k tri(t/Delta - k)`.
    fn value(&self, t: f64) -> f64 {
        match self.knots.len() {
            0 => 0.0,
            1 => self.knots[0],
            _ => {
                let (a, w) = self.locate(t);
                (1.0 - w) * self.knots[a] + w * self.knots[a + 1]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hat_functions_interpolate_and_hold() {
        let k = [1.0, 3.0, -1.0];
        let u = PiecewiseLinear {
            start: 0.0,
            spacing: 0.5,
            knots: &k,
        };
        assert_eq!(u.value(0.0), 1.0);
        assert_eq!(u.value(0.25), 2.0);
        assert_eq!(u.value(0.5), 3.0);
        assert_eq!(u.value(0.75), 1.0);
        assert_eq!(u.value(1.0), -1.0);
        assert_eq!(u.value(7.0), -1.0);
        assert_eq!(u.value(-1.0), 1.0);
    }
}
