//! Exact first-order sensitivities of one RK4 step (discrete forward sensitivities).

use crate::model::lanes::{build, Lanes, ParamLanes};
use crate::model::Model;

/// One RK4 step and its derivatives: `x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)`.
#[derive(Clone, Copy, Debug)]
pub struct StepSensitivity<const NX: usize> {
    /// The next state.
    pub x: [f64; NX],
    /// `d x+ / d x`.
    pub phi: [[f64; NX]; NX],
    /// `d x+ / d theta_m` for the two control parameters the step depends on.
    pub gamma: [[f64; NX]; 2],
}

type Mat<const NX: usize> = [[f64; NX]; NX];

#[inline]
fn mat_vec<const NX: usize>(a: &Mat<NX>, v: &[f64; NX]) -> [f64; NX] {
    std::array::from_fn(|i| (0..NX).map(|j| a[i][j] * v[j]).sum())
}

/// `a (I + c b)`
#[inline]
fn mat_times_identity_plus<const NX: usize>(a: &Mat<NX>, c: f64, b: &Mat<NX>) -> Mat<NX> {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| a[i][j] + c * (0..NX).map(|l| a[i][l] * b[l][j]).sum::<f64>())
    })
}

#[inline]
fn shifted<const NX: usize>(x: &[f64; NX], c: f64, k: &[f64; NX]) -> [f64; NX] {
    std::array::from_fn(|i| x[i] + c * k[i])
}

/// RK4 step from `x` with controls `u = [u(t), u(t + h/2), u(t + h)]`, and the sensitivities to
/// two control parameters whose effect on the three stage controls is `du[stage][m]`.
pub fn rk4_with_sensitivities<M: Model<NX>, const NX: usize>(
    model: &M,
    x: &[f64; NX],
    p: &[f64],
    h: f64,
    u: [f64; 3],
    du: [[f64; 2]; 3],
) -> StepSensitivity<NX> {
    let l1 = model.linearise(x, u[0], p);
    let l2 = model.linearise(&shifted(x, 0.5 * h, &l1.f), u[1], p);
    let l3 = model.linearise(&shifted(x, 0.5 * h, &l2.f), u[1], p);
    let l4 = model.linearise(&shifted(x, h, &l3.f), u[2], p);

    let d1 = l1.dfdx;
    let d2 = mat_times_identity_plus(&l2.dfdx, 0.5 * h, &d1);
    let d3 = mat_times_identity_plus(&l3.dfdx, 0.5 * h, &d2);
    let d4 = mat_times_identity_plus(&l4.dfdx, h, &d3);
    let phi = std::array::from_fn(|i| {
        std::array::from_fn(|j| {
            let id = if i == j { 1.0 } else { 0.0 };
            id + h / 6.0 * (d1[i][j] + 2.0 * d2[i][j] + 2.0 * d3[i][j] + d4[i][j])
        })
    });
    let gamma = std::array::from_fn(|m| {
        let g1: [f64; NX] = std::array::from_fn(|i| l1.dfdu[i] * du[0][m]);
        let a2 = mat_vec(&l2.dfdx, &g1);
        let g2: [f64; NX] = std::array::from_fn(|i| 0.5 * h * a2[i] + l2.dfdu[i] * du[1][m]);
        let a3 = mat_vec(&l3.dfdx, &g2);
        let g3: [f64; NX] = std::array::from_fn(|i| 0.5 * h * a3[i] + l3.dfdu[i] * du[1][m]);
        let a4 = mat_vec(&l4.dfdx, &g3);
        let g4: [f64; NX] = std::array::from_fn(|i| h * a4[i] + l4.dfdu[i] * du[2][m]);
        std::array::from_fn(|i| h / 6.0 * (g1[i] + 2.0 * g2[i] + 2.0 * g3[i] + g4[i]))
    });
    let x = std::array::from_fn(|i| {
        x[i] + h / 6.0 * (l1.f[i] + 2.0 * l2.f[i] + 2.0 * l3.f[i] + l4.f[i])
    });
    StepSensitivity { x, phi, gamma }
}

/// [`StepSensitivity`] of a pack of points (one per lane).
#[derive(Clone, Copy, Debug)]
pub struct StepSensitivityLanes<const NX: usize> {
    /// The next states.
    pub x: [Lanes; NX],
    /// `d x+ / d x`.
    pub phi: [[Lanes; NX]; NX],
    /// `d x+ / d theta_m`.
    pub gamma: [[Lanes; NX]; 2],
}

type MatLanes<const NX: usize> = [[Lanes; NX]; NX];

/// `a v`, summed in the order of [`mat_vec`].
#[inline(always)]
fn mat_vec_lanes<const NX: usize>(a: &MatLanes<NX>, v: &[Lanes; NX]) -> [Lanes; NX] {
    build(|i| {
        let mut acc = a[i][0] * v[0];
        for j in 1..NX {
            acc = acc + a[i][j] * v[j];
        }
        acc
    })
}

/// `a (I + c b)`, as [`mat_times_identity_plus`].
#[inline(always)]
fn mat_times_identity_plus_lanes<const NX: usize>(
    a: &MatLanes<NX>,
    c: f64,
    b: &MatLanes<NX>,
) -> MatLanes<NX> {
    build(|i| {
        build(|j| {
            let mut ab = a[i][0] * b[0][j];
            for l in 1..NX {
                ab = ab + a[i][l] * b[l][j];
            }
            a[i][j] + c * ab
        })
    })
}

#[inline(always)]
fn shifted_lanes<const NX: usize>(x: &[Lanes; NX], c: f64, k: &[Lanes; NX]) -> [Lanes; NX] {
    build(|i| x[i] + c * k[i])
}

/// `h/6 (k1 + 2 k2 + 2 k3 + k4)`, lane by lane.
#[inline(always)]
fn rk4_increment<const NX: usize>(h: f64, k: [&[Lanes; NX]; 4]) -> [Lanes; NX] {
    build(|i| h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]))
}

/// `x + h/6 (k1 + 2 k2 + 2 k3 + k4)`.
#[inline(always)]
fn rk4_combine<const NX: usize>(x: &[Lanes; NX], h: f64, k: [&[Lanes; NX]; 4]) -> [Lanes; NX] {
    let inc = rk4_increment(h, k);
    build(|i| x[i] + inc[i])
}

/// [`rk4_with_sensitivities`] for a pack of points that share the controls: the same
/// arithmetic in the same order, lane by lane, with the model evaluated by
/// [`Model::linearise_lanes`].
#[inline]
pub fn rk4_with_sensitivities_lanes<M: Model<NX>, const NX: usize>(
    model: &M,
    x: &[Lanes; NX],
    p: &ParamLanes,
    h: f64,
    u: [f64; 3],
    du: [[f64; 2]; 3],
) -> StepSensitivityLanes<NX> {
    let l1 = model.linearise_lanes(x, u[0], p);
    let l2 = model.linearise_lanes(&shifted_lanes(x, 0.5 * h, &l1.f), u[1], p);
    let l3 = model.linearise_lanes(&shifted_lanes(x, 0.5 * h, &l2.f), u[1], p);
    let l4 = model.linearise_lanes(&shifted_lanes(x, h, &l3.f), u[2], p);

    let d1 = l1.dfdx;
    let d2 = mat_times_identity_plus_lanes(&l2.dfdx, 0.5 * h, &d1);
    let d3 = mat_times_identity_plus_lanes(&l3.dfdx, 0.5 * h, &d2);
    let d4 = mat_times_identity_plus_lanes(&l4.dfdx, h, &d3);
    let phi = build(|i| {
        build(|j| {
            let id = if i == j { 1.0 } else { 0.0 };
            id + h / 6.0 * (d1[i][j] + 2.0 * d2[i][j] + 2.0 * d3[i][j] + d4[i][j])
        })
    });
    let gamma = build(|m| {
        let g1: [Lanes; NX] = build(|i| l1.dfdu[i] * du[0][m]);
        let a2 = mat_vec_lanes(&l2.dfdx, &g1);
        let g2: [Lanes; NX] = build(|i| 0.5 * h * a2[i] + l2.dfdu[i] * du[1][m]);
        let a3 = mat_vec_lanes(&l3.dfdx, &g2);
        let g3: [Lanes; NX] = build(|i| 0.5 * h * a3[i] + l3.dfdu[i] * du[1][m]);
        let a4 = mat_vec_lanes(&l4.dfdx, &g3);
        let g4: [Lanes; NX] = build(|i| h * a4[i] + l4.dfdu[i] * du[2][m]);
        rk4_increment(h, [&g1, &g2, &g3, &g4])
    });
    let x = rk4_combine(x, h, [&l1.f, &l2.f, &l3.f, &l4.f]);
    StepSensitivityLanes { x, phi, gamma }
}

/// A plain RK4 step (no sensitivities) of a pack of points with stage controls
/// `u = [u(t), u(t + h/2), u(t + h)]`, by [`Model::f_lanes`]; the arithmetic of
/// [`crate::propagate::rk4_step`].
#[inline]
pub fn rk4_step_lanes<M: Model<NX>, const NX: usize>(
    model: &M,
    x: &[Lanes; NX],
    p: &ParamLanes,
    h: f64,
    u: [f64; 3],
) -> [Lanes; NX] {
    let k1 = model.f_lanes(x, u[0], p);
    let k2 = model.f_lanes(&shifted_lanes(x, 0.5 * h, &k1), u[1], p);
    let k3 = model.f_lanes(&shifted_lanes(x, 0.5 * h, &k2), u[1], p);
    let k4 = model.f_lanes(&shifted_lanes(x, h, &k3), u[2], p);
    rk4_combine(x, h, [&k1, &k2, &k3, &k4])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Drivetrain, Model};

    fn step(x: [f64; 2], ua: f64, ub: f64) -> [f64; 2] {
        let m = Drivetrain::default();
        let p = m.nominal_parameters();
        let w = [0.25, 0.375, 0.5];
        let u = w.map(|w| (1.0 - w) * ua + w * ub);
        let du = w.map(|w| [1.0 - w, w]);
        rk4_with_sensitivities(&m, &x, &p, 0.05, u, du).x
    }

    #[test]
    fn step_sensitivities_match_central_differences() {
        let m = Drivetrain::default();
        let p = m.nominal_parameters();
        let (x, ua, ub) = ([0.9, 0.4], 0.7, -0.3);
        let w = [0.25, 0.375, 0.5];
        let u = w.map(|w| (1.0 - w) * ua + w * ub);
        let du = w.map(|w| [1.0 - w, w]);
        let s = rk4_with_sensitivities(&m, &x, &p, 0.05, u, du);
        let h = 1e-6;
        for j in 0..2 {
            let (mut xp, mut xm) = (x, x);
            xp[j] += h;
            xm[j] -= h;
            let (fp, fm) = (step(xp, ua, ub), step(xm, ua, ub));
            for i in 0..2 {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                assert!((s.phi[i][j] - fd).abs() < 1e-8 * fd.abs().max(1.0));
            }
        }
        let fd_a = step(x, ua + h, ub).map(|v| v / (2.0 * h));
        let fd_am = step(x, ua - h, ub).map(|v| v / (2.0 * h));
        let fd_b = step(x, ua, ub + h).map(|v| v / (2.0 * h));
        let fd_bm = step(x, ua, ub - h).map(|v| v / (2.0 * h));
        for i in 0..2 {
            assert!((s.gamma[0][i] - (fd_a[i] - fd_am[i])).abs() < 1e-8);
            assert!((s.gamma[1][i] - (fd_b[i] - fd_bm[i])).abs() < 1e-8);
        }
    }
}
