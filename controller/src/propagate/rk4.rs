//! Fixed-step classical Runge-Kutta.

use super::Input;
use crate::model::Model;

/// A uniform time grid `t_k = k h`, `k = 0..=steps`, covering `[0, horizon]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeGrid {
    /// Number of steps.
    pub steps: usize,
    /// Step length.
    pub h: f64,
}

impl TimeGrid {
    /// The grid with the step closest to `step` that divides `horizon` evenly.
    pub fn new(horizon: f64, step: f64) -> Self {
        let steps = ((horizon / step).round() as usize).max(1);
        Self {
            steps,
            h: horizon / steps as f64,
        }
    }

    /// `t_k`.
    pub fn time(&self, k: usize) -> f64 {
        k as f64 * self.h
    }

    /// All grid times.
    pub fn times(&self) -> Vec<f64> {
        (0..=self.steps).map(|k| self.time(k)).collect()
    }
}

#[inline]
fn axpy<const NX: usize>(x: &[f64; NX], a: f64, k: &[f64; NX]) -> [f64; NX] {
    std::array::from_fn(|i| x[i] + a * k[i])
}

/// One RK4 step of `x' = f(x, u(t), p)` from `t` to `t + h`.
pub fn rk4_step<M: Model<NX>, I: Input + ?Sized, const NX: usize>(
    model: &M,
    x: &[f64; NX],
    t: f64,
    h: f64,
    input: &I,
    p: &[f64],
) -> [f64; NX] {
    let (u0, um, u1) = (input.value(t), input.value(t + 0.5 * h), input.value(t + h));
    let k1 = model.f(x, u0, p);
    let k2 = model.f(&axpy(x, 0.5 * h, &k1), um, p);
    let k3 = model.f(&axpy(x, 0.5 * h, &k2), um, p);
    let k4 = model.f(&axpy(x, h, &k3), u1, p);
    std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Decay;
    use crate::propagate::Constant;

    #[test]
    fn rk4_is_fourth_order() {
        // x' = -x, x(0) = 1: error at t = 1 falls 16x when h halves.
        let err = |steps: usize| {
            let g = TimeGrid::new(1.0, 1.0 / steps as f64);
            let mut x = [1.0];
            for k in 0..g.steps {
                x = rk4_step(&Decay, &x, g.time(k), g.h, &Constant(0.0), &[1.0, 1.0]);
            }
            (x[0] - (-1.0f64).exp()).abs()
        };
        let ratio = err(10) / err(20);
        assert!((ratio - 16.0).abs() < 1.0, "ratio {ratio}");
    }
}
