//! The coupled method, eqs. (18)-(19): an ODE in coefficient space.

use super::{CoeffTrajectory, Collocation, Input, TimeGrid};
use crate::model::Model;

/// eq. (18): `F~(t, X~) = A [f(t, Psi(omega_j) X~, omega_j)]_j`, into `out` (p x NX, row-major).
/// `nodes` is scratch of length q.
fn coupled_rhs<M: Model<NX, NU>, const NX: usize, const NU: usize>(
    model: &M,
    colloc: &Collocation<NX>,
    coeffs: &[f64],
    u: [f64; NU],
    nodes: &mut [[f64; NX]],
    out: &mut [f64],
) {
    let p = colloc.basis_len();
    for (j, x) in nodes.iter_mut().enumerate() {
        *x = [0.0; NX];
        for i in 0..p {
            let psi = colloc.psi[(j, i)];
            for s in 0..NX {
                x[s] += psi * coeffs[i * NX + s];
            }
        }
        *x = model.f(x, u, &colloc.params[j]);
    }
    colloc.coefficients_into(nodes, out);
}

/// eq. (19): integrates the coefficient ODE from `X~(0) = A H^` with RK4.
pub fn propagate_coupled<M: Model<NX, NU>, I: Input<NU>, const NX: usize, const NU: usize>(
    model: &M,
    colloc: &Collocation<NX>,
    input: &I,
    grid: TimeGrid,
) -> CoeffTrajectory {
    let (p, n) = (colloc.basis_len(), colloc.basis_len() * NX);
    let mut coeffs = vec![0.0; (grid.steps + 1) * n];
    colloc.coefficients_into(&colloc.x0, &mut coeffs[..n]);
    let mut nodes = vec![[0.0; NX]; colloc.nodes()];
    let mut k = vec![vec![0.0; n]; 4];
    let mut stage = vec![0.0; n];
    for step in 0..grid.steps {
        let (t, h) = (grid.time(step), grid.h);
        let (done, rest) = coeffs.split_at_mut((step + 1) * n);
        let x = &done[step * n..];
        let (u0, um, u1) = (input.value(t), input.value(t + 0.5 * h), input.value(t + h));
        coupled_rhs(model, colloc, x, u0, &mut nodes, &mut k[0]);
        for (sv, (xv, kv)) in stage.iter_mut().zip(x.iter().zip(&k[0])) {
            *sv = xv + 0.5 * h * kv;
        }
        coupled_rhs(model, colloc, &stage, um, &mut nodes, &mut k[1]);
        for (sv, (xv, kv)) in stage.iter_mut().zip(x.iter().zip(&k[1])) {
            *sv = xv + 0.5 * h * kv;
        }
        coupled_rhs(model, colloc, &stage, um, &mut nodes, &mut k[2]);
        for (sv, (xv, kv)) in stage.iter_mut().zip(x.iter().zip(&k[2])) {
            *sv = xv + h * kv;
        }
        coupled_rhs(model, colloc, &stage, u1, &mut nodes, &mut k[3]);
        for (m, next) in rest[..n].iter_mut().enumerate() {
            *next = x[m] + h / 6.0 * (k[0][m] + 2.0 * k[1][m] + 2.0 * k[2][m] + k[3][m]);
        }
    }
    CoeffTrajectory {
        t: grid.times(),
        p,
        nx: NX,
        coeffs,
        norms: colloc.norms.clone(),
    }
}
