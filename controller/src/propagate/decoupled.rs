//! The decoupled method, eq. (17): q independent ODEs, then the map A of eq. (15).

use super::{rk4_step, CoeffTrajectory, Collocation, Input, TimeGrid};
use crate::model::Model;

/// eq. (17): integrates each node's ODE, then maps node values to coefficients (eq. 15) on
/// every grid point.
pub fn propagate_decoupled<M: Model<NX, NU>, I: Input<NU>, const NX: usize, const NU: usize>(
    model: &M,
    colloc: &Collocation<NX>,
    input: &I,
    grid: TimeGrid,
) -> CoeffTrajectory {
    let p = colloc.basis_len();
    let mut nodes = colloc.x0.clone();
    let mut coeffs = vec![0.0; (grid.steps + 1) * p * NX];
    colloc.coefficients_into(&nodes, &mut coeffs[..p * NX]);
    for k in 0..grid.steps {
        let t = grid.time(k);
        for (x, params) in nodes.iter_mut().zip(&colloc.params) {
            *x = rk4_step(model, x, t, grid.h, input, params);
        }
        let block = (k + 1) * p * NX;
        colloc.coefficients_into(&nodes, &mut coeffs[block..block + p * NX]);
    }
    CoeffTrajectory {
        t: grid.times(),
        p,
        nx: NX,
        coeffs,
        norms: colloc.norms.clone(),
    }
}
