//! How many Monte Carlo samples match the accuracy of a low-order expansion, and what they cost.
//!
//! Scenario 2 (torque step 1.0), d = 4, q = 5, decoupled PM. The error of the gPC mean of the
//! angle is measured against a converged d = 20, q = 40 expansion (time RMS); a Monte Carlo mean
//! from N samples has standard error sigma / sqrt(N), so equal accuracy needs
//! N = (sigma / error)^2 samples (sigma: the time RMS of the angle's standard deviation).
//!
//! `cargo run --release -p controller --example gpc_vs_monte_carlo`

use controller::model::REST_ANGLE;
use controller::model::{Drivetrain, Model};
use controller::paper::paper_rest_angle;
use controller::pce::{BasisKind, Chaos, Method};
use controller::propagate::{
    monte_carlo, propagate_decoupled, Collocation, Constant, Initial, McDesign, TimeGrid,
};
use std::time::Instant;

fn main() {
    let m = Drivetrain::default();
    let nominal = m.nominal_parameters();
    let colloc = |d, q| {
        let c = Chaos::new(
            &[paper_rest_angle()],
            &[BasisKind::Askey],
            d,
            q,
            Method::Projection,
        )
        .expect("valid expansion");
        Collocation::new(&m, &nominal, &[REST_ANGLE], &c, Initial::rest())
    };
    let grid = TimeGrid::new(10.0, 0.01);
    let u = Constant(1.0);
    let (low, high) = (colloc(4, 5), colloc(20, 40));
    let reps = 200;
    let start = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(propagate_decoupled(&m, &low, &u, grid));
    }
    let gpc_seconds = start.elapsed().as_secs_f64() / reps as f64;
    let (a, b) = (
        propagate_decoupled(&m, &low, &u, grid),
        propagate_decoupled(&m, &high, &u, grid),
    );
    let n = a.t.len() as f64;
    let err = ((0..a.t.len())
        .map(|k| (a.mean(k, 0) - b.mean(k, 0)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let sigma = ((0..b.t.len()).map(|k| b.variance(k, 0)).sum::<f64>() / n).sqrt();
    let samples = 2000;
    let unc = [(REST_ANGLE, paper_rest_angle())];
    let start = Instant::now();
    let design = McDesign::Random {
        n: samples,
        seed: 1,
    };
    monte_carlo(&m, &nominal, &unc, Initial::rest(), &u, grid, design).expect("bounded");
    let per_sample = start.elapsed().as_secs_f64() / samples as f64;
    let equal = (sigma / err).powi(2);
    println!(
        "gPC d=4 q=5: {:.3} ms, angle-mean error {err:.2e} (time RMS)",
        gpc_seconds * 1e3
    );
    println!(
        "Monte Carlo: {:.1} us per sample (all cores), angle std {sigma:.3}",
        per_sample * 1e6
    );
    println!(
        "equal accuracy needs N = {equal:.3e} samples = {:.1} s: {:.0}x the gPC time",
        equal * per_sample,
        equal * per_sample / gpc_seconds
    );
}
