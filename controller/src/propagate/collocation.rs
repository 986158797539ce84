//! The collocation set of a propagation: parameters and initial state at each node, and the maps
//! between node values and coefficients.

use crate::model::Model;
use crate::pce::{collocation_matrix, Chaos};
use nalgebra::DMatrix;

/// The initial state: each entry fixed, or (`None`) taken from the model's rest state for the
/// node's parameters (the paper's `h(omega)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Initial<const NX: usize>(pub [Option<f64>; NX]);

impl<const NX: usize> Initial<NX> {
    /// At rest for every parameter value (the paper's start).
    pub fn rest() -> Self {
        Self([None; NX])
    }

    /// The initial state for parameters `p`.
    pub fn state<M: Model<NX, NU>, const NU: usize>(&self, model: &M, p: &[f64]) -> [f64; NX] {
        let rest = model.rest_state(p);
        std::array::from_fn(|i| self.0[i].unwrap_or(rest[i]))
    }
}

/// Everything the propagators need from the expansion, in the model's parameter space.
#[derive(Clone, Debug)]
pub struct Collocation<const NX: usize> {
    /// Parameter vector at each node (q of them).
    pub params: Vec<Vec<f64>>,
    /// Initial state at each node: the paper's `H^` of eq. (17).
    pub x0: Vec<[f64; NX]>,
    /// `A`, p x q: coefficients = `A` * node values (eqs 9, 11, 13).
    pub map: DMatrix<f64>,
    /// `Psi`, q x p: node values of the basis (`Psi_ij = Psi_j(omega_i)`).
    pub psi: DMatrix<f64>,
    /// `<Psi_i^2>`, the diagonal of `D`.
    pub norms: Vec<f64>,
}

impl<const NX: usize> Collocation<NX> {
    /// Builds the collocation set: `uncertain[k]` is the index in the parameter vector of the
    /// model that the `k`-th dimension of `chaos` describes.
    pub fn new<M: Model<NX, NU>, const NU: usize>(
        model: &M,
        nominal: &[f64],
        uncertain: &[usize],
        chaos: &Chaos,
        initial: Initial<NX>,
    ) -> Self {
        assert_eq!(
            uncertain.len(),
            chaos.dists.len(),
            "one index per dimension"
        );
        let params: Vec<Vec<f64>> = (0..chaos.nodes())
            .map(|j| {
                let mut p = nominal.to_vec();
                for (&index, value) in uncertain.iter().zip(chaos.physical_point(j)) {
                    p[index] = value;
                }
                model.prepare(&mut p);
                p
            })
            .collect();
        let x0 = params.iter().map(|p| initial.state(model, p)).collect();
        Self {
            params,
            x0,
            map: chaos.map.clone(),
            psi: collocation_matrix(&chaos.basis, &chaos.grid.points),
            norms: chaos.basis.norms().to_vec(),
        }
    }

    /// Number of nodes q.
    pub fn nodes(&self) -> usize {
        self.params.len()
    }

    /// Number of basis functions p.
    pub fn basis_len(&self) -> usize {
        self.norms.len()
    }

    /// eq. (15): coefficients (p x NX, row-major in `out`) of node values (q x NX).
    pub fn coefficients_into(&self, values: &[[f64; NX]], out: &mut [f64]) {
        let p = self.basis_len();
        debug_assert_eq!(out.len(), p * NX);
        out.fill(0.0);
        for (j, v) in values.iter().enumerate() {
            for i in 0..p {
                let a = self.map[(i, j)];
                for s in 0..NX {
                    out[i * NX + s] += a * v[s];
                }
            }
        }
    }
}
