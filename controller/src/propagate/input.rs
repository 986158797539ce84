//! Control signals `u(t)` fed to the integrator.

/// A control signal of `NU` inputs (one by default).
pub trait Input<const NU: usize = 1>: Sync {
    /// `u(t)`.
    fn value(&self, t: f64) -> [f64; NU];
}

/// A constant vector of inputs.
impl<const NU: usize> Input<NU> for [f64; NU] {
    fn value(&self, _t: f64) -> [f64; NU] {
        *self
    }
}

/// A constant torque step `u(t) = c` for `t >= 0` (scenarios 1 and 2 of section V.A).
#[derive(Clone, Copy, Debug)]
pub struct Constant(pub f64);

impl Input for Constant {
    fn value(&self, _t: f64) -> [f64; 1] {
        [self.0]
    }
}

/// The hat-function control of eq. (20): linear interpolation of `knots` spaced `spacing`
/// apart from `start`; held at the end knots outside. With `NU` inputs the knots are stored
/// knot by knot: input `j` at knot `k` is `knots[k * NU + j]`.
#[derive(Clone, Copy, Debug)]
pub struct PiecewiseLinear<'a> {
    pub start: f64,
    pub spacing: f64,
    pub knots: &'a [f64],
}

impl PiecewiseLinear<'_> {
    /// Interval index `a` and the weight of knot `a + 1` at time `t` (`u = (1-w) U_a + w U_{a+1}`).
    pub fn locate(&self, t: f64) -> (usize, f64) {
        self.locate_among(t, self.knots.len())
    }

    /// [`PiecewiseLinear::locate`] on a plan of `count` knots.
    fn locate_among(&self, t: f64, count: usize) -> (usize, f64) {
        let last = count.saturating_sub(1);
        if last == 0 {
            return (0, 0.0);
        }
        let s = ((t - self.start) / self.spacing).clamp(0.0, last as f64);
        let a = (s.floor() as usize).min(last - 1);
        (a, s - a as f64)
    }
}

impl PiecewiseLinear<'_> {
    /// The one input of a single-input plan at `t` (eq. 20).
    pub fn scalar(&self, t: f64) -> f64 {
        Input::<1>::value(self, t)[0]
    }
}

impl<const NU: usize> Input<NU> for PiecewiseLinear<'_> {
    /// eq. (20): `u(t) = sum_k U_k tri(t/Delta - k)`, input by input.
    fn value(&self, t: f64) -> [f64; NU] {
        let k = &self.knots;
        match k.len() / NU {
            0 => [0.0; NU],
            1 => std::array::from_fn(|j| k[j]),
            count => {
                let (a, w) = self.locate_among(t, count);
                std::array::from_fn(|j| (1.0 - w) * k[a * NU + j] + w * k[(a + 1) * NU + j])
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
        assert_eq!(u.scalar(0.0), 1.0);
        assert_eq!(u.scalar(0.25), 2.0);
        assert_eq!(u.scalar(0.5), 3.0);
        assert_eq!(u.scalar(0.75), 1.0);
        assert_eq!(u.scalar(1.0), -1.0);
        assert_eq!(u.scalar(7.0), -1.0);
        assert_eq!(u.scalar(-1.0), 1.0);
    }

    /// Two inputs stored knot by knot interpolate each on its own, as two one-input plans.
    #[test]
    fn several_inputs_interpolate_input_by_input() {
        let (a, b) = ([1.0, 3.0, -1.0], [10.0, -4.0, 2.0]);
        let both = [1.0, 10.0, 3.0, -4.0, -1.0, 2.0];
        let plan = |knots| PiecewiseLinear {
            start: 0.5,
            spacing: 0.5,
            knots,
        };
        for t in [0.0, 0.6, 0.75, 1.0, 1.3, 4.0] {
            let v: [f64; 2] = plan(&both).value(t);
            assert_eq!(v, [plan(&a).scalar(t), plan(&b).scalar(t)], "t = {t}");
        }
    }
}
