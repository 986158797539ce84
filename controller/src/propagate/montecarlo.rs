//! Monte Carlo reference: many deterministic simulations at sampled parameter values.

use super::{rk4_step, Initial, Input, TimeGrid};
use crate::model::Model;
use crate::pce::{standard_draws, Distribution};
use rayon::prelude::*;

/// How the Monte Carlo parameter values are chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum McDesign {
    /// `n` seeded random draws from the distributions.
    Random { n: usize, seed: u64 },
    /// `n` equispaced values of each standard variable over its (bounded) support, endpoints
    /// included; a tensor grid when several parameters are uncertain.
    Equispaced { n: usize },
}

/// Why a Monte Carlo design cannot be laid out.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum McError {
    /// [`McDesign::Equispaced`] over a distribution with an unbounded standard support (normal,
    /// gamma): there are no endpoints to space the values between.
    #[error("an equispaced design needs bounded supports")]
    UnboundedSupport,
}

/// Sampled trajectories: `states[m][k]` is sample `m` at time index `k`.
#[derive(Clone, Debug)]
pub struct McSamples<const NX: usize> {
    /// Grid times.
    pub t: Vec<f64>,
    /// Standard variables of each sample.
    pub xi: Vec<Vec<f64>>,
    /// Trajectories.
    pub states: Vec<Vec<[f64; NX]>>,
}

impl<const NX: usize> McSamples<NX> {
    /// Sample mean of state `s` at time index `k`.
    pub fn mean(&self, k: usize, s: usize) -> f64 {
        self.states.iter().map(|x| x[k][s]).sum::<f64>() / self.states.len() as f64
    }

    /// Sample standard deviation (n - 1 denominator) of state `s` at time index `k`.
    pub fn std_dev(&self, k: usize, s: usize) -> f64 {
        let m = self.mean(k, s);
        let n = self.states.len() as f64;
        let ss: f64 = self.states.iter().map(|x| (x[k][s] - m).powi(2)).sum();
        (ss / (n - 1.0).max(1.0)).sqrt()
    }

    /// Means of state `s` over the grid.
    pub fn mean_series(&self, s: usize) -> Vec<f64> {
        (0..self.t.len()).map(|k| self.mean(k, s)).collect()
    }

    /// Standard deviations of state `s` over the grid.
    pub fn std_series(&self, s: usize) -> Vec<f64> {
        (0..self.t.len()).map(|k| self.std_dev(k, s)).collect()
    }
}

/// One deterministic trajectory on `grid` of a model with `NU` inputs under `input`, including
/// the initial state.
pub fn simulate<M: Model<NX, NU>, I: Input<NU> + ?Sized, const NX: usize, const NU: usize>(
    model: &M,
    p: &[f64],
    x0: [f64; NX],
    input: &I,
    grid: TimeGrid,
) -> Vec<[f64; NX]> {
    let mut out = Vec::with_capacity(grid.steps + 1);
    let mut x = x0;
    out.push(x);
    for k in 0..grid.steps {
        x = rk4_step(model, &x, grid.time(k), grid.h, input, p);
        out.push(x);
    }
    out
}

fn design_points(dists: &[Distribution], design: McDesign) -> Result<Vec<Vec<f64>>, McError> {
    match design {
        McDesign::Random { n, seed } => Ok(standard_draws(dists, n, seed)),
        McDesign::Equispaced { n } => {
            let mut axes = Vec::with_capacity(dists.len());
            for d in dists {
                let (lo, hi) = d.standard_support();
                if !(lo.is_finite() && hi.is_finite()) {
                    return Err(McError::UnboundedSupport);
                }
                let step = if n > 1 {
                    (hi - lo) / (n - 1) as f64
                } else {
                    0.0
                };
                axes.push((0..n).map(|i| lo + step * i as f64).collect::<Vec<_>>());
            }
            let mut points = vec![vec![]];
            for axis in axes {
                points = points
                    .into_iter()
                    .flat_map(|pt: Vec<f64>| {
                        axis.iter().map(move |&v| {
                            let mut q = pt.clone();
                            q.push(v);
                            q
                        })
                    })
                    .collect();
            }
            Ok(points)
        }
    }
}

/// Monte Carlo reference, parallel over the available cores. `uncertain` pairs a parameter
/// index with its distribution. Fails only for an [`McDesign::Equispaced`] design over an
/// unbounded support ([`McError::UnboundedSupport`]). Any model: `NU` inputs under `input`.
pub fn monte_carlo<M: Model<NX, NU>, I: Input<NU>, const NX: usize, const NU: usize>(
    model: &M,
    nominal: &[f64],
    uncertain: &[(usize, Distribution)],
    initial: Initial<NX>,
    input: &I,
    grid: TimeGrid,
    design: McDesign,
) -> Result<McSamples<NX>, McError> {
    let dists: Vec<Distribution> = uncertain.iter().map(|(_, d)| *d).collect();
    let xi = design_points(&dists, design)?;
    let states = xi
        .par_iter()
        .map(|point| {
            let mut p = nominal.to_vec();
            for ((index, dist), &v) in uncertain.iter().zip(point) {
                p[*index] = dist.to_physical(v);
            }
            model.prepare(&mut p);
            simulate(model, &p, initial.state(model, &p), input, grid)
        })
        .collect();
    Ok(McSamples {
        t: grid.times(),
        xi,
        states,
    })
}
