//! Fixed-step classical Runge-Kutta.

use super::Input;
use crate::model::lanes::build;
use crate::model::{Model, Params, Real};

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

/// `x + c k`, pointwise.
#[inline(always)]
pub(crate) fn shifted<T: Real, const NX: usize>(x: &[T; NX], c: f64, k: &[T; NX]) -> [T; NX] {
    build(|i| k[i].mul_add(T::splat(c), x[i]))
}

/// An RK4 stage point `x + c k` and its offset `c k` from `x` (with which a model carries its
/// memo there, [`Model::memo_at`]).
#[inline(always)]
pub(crate) fn stage_point<T: Real, const NX: usize>(
    x: &[T; NX],
    c: f64,
    k: &[T; NX],
) -> ([T; NX], [T; NX]) {
    let d: [T; NX] = build(|i| k[i] * c);
    (build(|i| x[i] + d[i]), d)
}

/// `x + h/6 (k1 + 2 k2 + 2 k3 + k4)`, pointwise.
#[inline(always)]
pub(crate) fn rk4_combine<T: Real, const NX: usize>(
    x: &[T; NX],
    h: f64,
    k: [&[T; NX]; 4],
) -> [T; NX] {
    build(|i| {
        let inner = (k[1][i] + k[2][i]).mul_add(T::splat(2.0), k[0][i] + k[3][i]);
        inner.mul_add(T::splat(h / 6.0), x[i])
    })
}

/// One classical Runge-Kutta step of `x' = f(x, u, p)` from `x` with the stage controls
/// `u = [u(t), u(t + h/2), u(t + h)]`, for one point (`T = f64`) or a pack of points that share
/// the controls (`T =` [`crate::model::lanes::Lanes`]).
#[inline]
pub fn rk4_step_with<M, T, P, const NX: usize, const NU: usize>(
    model: &M,
    x: &[T; NX],
    p: &P,
    h: f64,
    u: [[f64; NU]; 3],
) -> [T; NX]
where
    M: Model<NX, NU>,
    T: Real,
    P: Params<T> + ?Sized,
{
    let m1 = model.memo(x);
    let k1 = model.rhs_memo(x, &m1, u[0], p);
    let (x2, d2) = stage_point(x, 0.5 * h, &k1);
    let k2 = model.rhs_memo(&x2, &model.memo_at(&x2, &m1, &d2), u[1], p);
    let (x3, d3) = stage_point(x, 0.5 * h, &k2);
    let k3 = model.rhs_memo(&x3, &model.memo_at(&x3, &m1, &d3), u[1], p);
    let (x4, d4) = stage_point(x, h, &k3);
    let k4 = model.rhs_memo(&x4, &model.memo_at(&x4, &m1, &d4), u[2], p);
    rk4_combine(x, h, [&k1, &k2, &k3, &k4])
}

/// One RK4 step of `x' = f(x, u(t), p)` from `t` to `t + h`.
pub fn rk4_step<M: Model<NX, NU>, I: Input<NU> + ?Sized, const NX: usize, const NU: usize>(
    model: &M,
    x: &[f64; NX],
    t: f64,
    h: f64,
    input: &I,
    p: &[f64],
) -> [f64; NX] {
    let u = [input.value(t), input.value(t + 0.5 * h), input.value(t + h)];
    rk4_step_with(model, x, p, h, u)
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
