//! `x' = -a x + u`: a linear test model whose moments under an uncertain `a` are known in closed
//! form, used to prove that the machinery is generic over [`Model`].

use super::Model;

/// Exponential decay `x' = -a x + u` with parameters `[a, x0]`; rests at `x0`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Decay;

const NAMES: &[&str] = &["rate", "initial"];

impl Model<1> for Decay {
    type Memo<T: crate::model::Real> = ();
    fn parameter_names(&self) -> &'static [&'static str] {
        NAMES
    }
    fn nominal_parameters(&self) -> Vec<f64> {
        vec![1.0, 1.0]
    }
    fn f(&self, x: &[f64; 1], u: [f64; 1], p: &[f64]) -> [f64; 1] {
        [-p[0] * x[0] + u[0]]
    }
    fn df_dx(&self, _x: &[f64; 1], _u: [f64; 1], p: &[f64]) -> [[f64; 1]; 1] {
        [[-p[0]]]
    }
    fn df_du(&self, _x: &[f64; 1], _u: [f64; 1], _p: &[f64]) -> [[f64; 1]; 1] {
        [[1.0]]
    }
    fn rest_state(&self, p: &[f64]) -> [f64; 1] {
        [p[1]]
    }
}
