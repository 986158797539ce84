//! Monte Carlo check of a control policy on the true nonlinear model: the sampled estimate of
//! eq. (3)'s `Omega[J]` and the fraction of samples that end up rotating.

use super::control::ControlGrid;
use super::cost::{trapezoid_weight, CostWeights};
use super::reference::Reference;
use crate::model::Model;
use crate::propagate::{simulate, Initial, PiecewiseLinear, TimeGrid};
use rayon::prelude::*;

/// Monte Carlo estimate of a policy's stochastic cost.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PolicyMonteCarlo {
    /// `eps E[J] + (1 - eps) int tr cov[x] dt`, eq. (3) with the trace reading of eq. (32).
    #[serde(rename = "K")]
    pub k: f64,
    /// Fraction of samples whose first state ends above `threshold`.
    pub rotating: f64,
    /// Number of samples.
    pub samples: usize,
}

/// A Monte Carlo check of policies: the true model at sampled parameter vectors, the cost
/// weights, the control grid and the integrator grid.
pub struct PolicyCheck<'a, M, R, const NX: usize> {
    /// The true model.
    pub model: &'a M,
    /// One parameter vector per sample.
    pub params: &'a [Vec<f64>],
    /// Initial state per sample.
    pub initial: Initial<NX>,
    /// The reference.
    pub reference: &'a R,
    /// eq. (25) weights.
    pub weights: CostWeights<NX>,
    /// The control grid of the knots.
    pub grid: ControlGrid,
    /// The integrator grid.
    pub tg: TimeGrid,
    /// A sample "rotates" when its first state ends above this.
    pub threshold: f64,
}

impl<M: Model<NX>, R: Reference<NX>, const NX: usize> PolicyCheck<'_, M, R, NX> {
    /// Simulates `u` (hat-function knots) for every sample and estimates eq. (3) with the
    /// trapezoidal rule on the integrator grid.
    pub fn run(&self, u: &[f64]) -> PolicyMonteCarlo {
        let (model, initial, reference, weights, grid, tg) = (
            self.model,
            self.initial,
            self.reference,
            &self.weights,
            &self.grid,
            self.tg,
        );
        let input = PiecewiseLinear {
            start: 0.0,
            spacing: grid.spacing(),
            knots: u,
        };
        let runs: Vec<Vec<[f64; NX]>> = self
            .params
            .par_iter()
            .map(|p| simulate(model, p, initial.state(model, p), &input, tg))
            .collect();
        let n = runs.len() as f64;
        let mut tracking = 0.0;
        let mut trace_cov = 0.0;
        for k in 0..=tg.steps {
            let c = trapezoid_weight(k, tg.steps, tg.h);
            let r = reference.value(tg.time(k));
            for s in 0..NX {
                let mean = runs.iter().map(|x| x[k][s]).sum::<f64>() / n;
                let second = runs.iter().map(|x| (x[k][s] - r[s]).powi(2)).sum::<f64>() / n;
                let var = runs.iter().map(|x| (x[k][s] - mean).powi(2)).sum::<f64>() / n;
                tracking += c * weights.q[s] * second;
                trace_cov += c * var;
            }
        }
        // The control term is deterministic: exactly U^T M U R (eq. 31).
        let (diag, off) = super::control::mass_matrix(grid);
        let umu: f64 = (0..u.len()).map(|i| diag[i] * u[i] * u[i]).sum::<f64>()
            + 2.0
                * (0..u.len() - 1)
                    .map(|i| off[i] * u[i] * u[i + 1])
                    .sum::<f64>();
        let e_j = tracking + weights.r[0] * umu;
        let rotating = runs
            .iter()
            .filter(|x| x[tg.steps][0] > self.threshold)
            .count() as f64
            / n;
        PolicyMonteCarlo {
            k: weights.epsilon * e_j + (1.0 - weights.epsilon) * trace_cov,
            rotating,
            samples: runs.len(),
        }
    }
}
