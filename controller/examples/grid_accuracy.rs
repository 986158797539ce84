//! Tensor against Smolyak collocation grids at the same total degree: how many nodes each
//! needs and how accurate its moments are, for two (rest angle, damping) and three (and
//! stiffness) uncertain parameters.
//!
//! The drivetrain from rest under a constant torque of 1 for 10 s; the error is the time RMS
//! of the angle's and speed's mean and standard deviation against a converged tensor expansion
//! (d = 10, 11 Gauss nodes per dimension).
//!
//! `cargo run --release -p controller --example grid_accuracy`

use controller::model::{Drivetrain, Model};
use controller::pce::{BasisKind, Chaos, Distribution, GridKind, Method};
use controller::propagate::{
    propagate_decoupled, CoeffTrajectory, Collocation, Constant, Initial, TimeGrid,
};

fn uncertainty(m: &Drivetrain, dims: usize) -> (Vec<usize>, Vec<Distribution>) {
    let all = [
        (
            "rest_angle",
            std::f64::consts::FRAC_PI_4,
            3.0 * std::f64::consts::FRAC_PI_4,
        ),
        ("damping", 0.3, 0.7),
        ("stiffness", 0.8, 1.2),
    ];
    all[..dims]
        .iter()
        .map(|&(name, low, high)| {
            let index = m.parameter_index(name).expect("a drivetrain parameter");
            (index, Distribution::Uniform { low, high })
        })
        .unzip()
}

fn propagate(dims: usize, degree: usize, nodes: usize, grid: GridKind) -> (usize, CoeffTrajectory) {
    let m = Drivetrain::default();
    let (index, dists) = uncertainty(&m, dims);
    let kinds = vec![BasisKind::Askey; dims];
    let chaos = Chaos::with_grid(&dists, &kinds, degree, nodes, Method::Projection, grid)
        .expect("a valid expansion");
    let colloc = Collocation::new(&m, &m.nominal_parameters(), &index, &chaos, Initial::rest());
    let traj = propagate_decoupled(&m, &colloc, &Constant(1.0), TimeGrid::new(10.0, 0.01));
    (chaos.nodes(), traj)
}

/// Time RMS of `f(a) - f(b)` over the trajectory.
fn rms(
    a: &CoeffTrajectory,
    b: &CoeffTrajectory,
    f: impl Fn(&CoeffTrajectory, usize) -> f64,
) -> f64 {
    let n = a.t.len();
    ((0..n).map(|k| (f(a, k) - f(b, k)).powi(2)).sum::<f64>() / n as f64).sqrt()
}

fn main() {
    println!("| parameters | d | grid | nodes | mean angle | mean speed | std angle | std speed |");
    println!("|---|---|---|---|---|---|---|---|");
    for dims in [2, 3] {
        let (_, truth) = propagate(dims, 10, 11, GridKind::Tensor);
        for degree in 2..=5 {
            for grid in [GridKind::Tensor, GridKind::Smolyak] {
                let (nodes, t) = propagate(dims, degree, degree + 1, grid);
                let e = [
                    rms(&t, &truth, |x, k| x.mean(k, 0)),
                    rms(&t, &truth, |x, k| x.mean(k, 1)),
                    rms(&t, &truth, |x, k| x.std_dev(k, 0)),
                    rms(&t, &truth, |x, k| x.std_dev(k, 1)),
                ];
                println!(
                    "| {dims} | {degree} | {} | {nodes} | {:.1e} | {:.1e} | {:.1e} | {:.1e} |",
                    grid.name(),
                    e[0],
                    e[1],
                    e[2],
                    e[3]
                );
            }
        }
    }
}
