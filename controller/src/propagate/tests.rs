//! Propagation against independent truths: closed-form moments, Monte Carlo, a converged
//! expansion, exact polynomial responses, and the paper's footnote 2 and eq. (14).

use super::*;
use crate::model::{Decay, Drivetrain, Model};
use crate::pce::{BasisKind, Chaos, Distribution, Method};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

const REST_ANGLE: usize = 5;

fn rest_angle() -> Distribution {
    Distribution::Uniform {
        low: FRAC_PI_2 - FRAC_PI_4,
        high: FRAC_PI_2 + FRAC_PI_4,
    }
}

fn chaos(dist: Distribution, degree: usize, nodes: usize, method: Method) -> Chaos {
    Chaos::new(&[dist], &[BasisKind::Askey], degree, nodes, method).unwrap()
}

fn drivetrain_colloc(degree: usize, nodes: usize, method: Method) -> Collocation<2> {
    let m = Drivetrain::default();
    let c = chaos(rest_angle(), degree, nodes, method);
    Collocation::new(
        &m,
        &m.nominal_parameters(),
        &[REST_ANGLE],
        &c,
        Initial::rest(),
    )
}

#[test]
fn decay_moments_match_closed_form() {
    // x' = -a x, x(0) = 1, a ~ U(0.5, 1.5): E[x] and E[x^2] in closed form.
    let (lo, hi) = (0.5, 1.5);
    let c = chaos(
        Distribution::Uniform { low: lo, high: hi },
        12,
        13,
        Method::Projection,
    );
    let colloc = Collocation::new(&Decay, &[1.0, 1.0], &[0], &c, Initial::rest());
    let grid = TimeGrid::new(2.0, 0.001);
    for coupling in [Coupling::Decoupled, Coupling::Coupled] {
        let traj = propagate(coupling, &Decay, &colloc, &Constant(0.0), grid);
        for k in (100..=grid.steps).step_by(100) {
            let t = grid.time(k);
            let m1 = ((-lo * t).exp() - (-hi * t).exp()) / ((hi - lo) * t);
            let m2 = ((-2.0 * lo * t).exp() - (-2.0 * hi * t).exp()) / (2.0 * (hi - lo) * t);
            assert!(
                (traj.mean(k, 0) - m1).abs() < 1e-8,
                "{coupling:?} mean at t={t}"
            );
            assert!(
                (traj.variance(k, 0) - (m2 - m1 * m1)).abs() < 1e-8,
                "{coupling:?} var at t={t}"
            );
        }
    }
}

#[test]
fn decoupled_equals_coupled_when_p_equals_q() {
    // Footnote 2: with p = q the map A is invertible, so both methods coincide.
    let m = Drivetrain::default();
    let colloc = drivetrain_colloc(4, 5, Method::Projection);
    let grid = TimeGrid::new(10.0, 0.01);
    let a = propagate_decoupled(&m, &colloc, &Constant(0.5), grid);
    let b = propagate_coupled(&m, &colloc, &Constant(0.5), grid);
    let worst = a
        .coeffs
        .iter()
        .zip(&b.coeffs)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "max coefficient difference {worst}");
    // ... and differ when p < q, so the check above is not vacuous.
    let colloc = drivetrain_colloc(2, 5, Method::Projection);
    let a = propagate_decoupled(&m, &colloc, &Constant(0.5), grid);
    let b = propagate_coupled(&m, &colloc, &Constant(0.5), grid);
    let worst = a
        .coeffs
        .iter()
        .zip(&b.coeffs)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst > 1e-3);
}

#[test]
fn projection_equals_weighted_least_squares_for_an_exact_rule() {
    // eq. (14): a q-node Gauss rule is exact to degree 2q - 1 >= 2d.
    let m = Drivetrain::default();
    let grid = TimeGrid::new(10.0, 0.01);
    let pm = propagate_decoupled(
        &m,
        &drivetrain_colloc(4, 7, Method::Projection),
        &Constant(1.0),
        grid,
    );
    let gls = propagate_decoupled(
        &m,
        &drivetrain_colloc(4, 7, Method::WeightedLeastSquares),
        &Constant(1.0),
        grid,
    );
    let worst = pm
        .coeffs
        .iter()
        .zip(&gls.coeffs)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-10, "{worst}");
}

/// `x' = p^3`, `x(0) = 0`: the response `t p^3` is a cubic in the standard variable.
struct Cubic;
impl Model<1> for Cubic {
    type Memo<T: crate::model::Real> = ();
    fn parameter_names(&self) -> &'static [&'static str] {
        &["p"]
    }
    fn nominal_parameters(&self) -> Vec<f64> {
        vec![1.0]
    }
    fn f(&self, _x: &[f64; 1], _u: [f64; 1], p: &[f64]) -> [f64; 1] {
        [p[0].powi(3)]
    }
    fn df_dx(&self, _x: &[f64; 1], _u: [f64; 1], _p: &[f64]) -> [[f64; 1]; 1] {
        [[0.0]]
    }
    fn df_du(&self, _x: &[f64; 1], _u: [f64; 1], _p: &[f64]) -> [[f64; 1]; 1] {
        [[0.0]]
    }
    fn rest_state(&self, _p: &[f64]) -> [f64; 1] {
        [0.0]
    }
}

#[test]
fn polynomial_responses_are_reproduced_exactly() {
    let dists = [
        Distribution::Uniform {
            low: 1.0,
            high: 3.0,
        },
        Distribution::Normal {
            mean: 1.0,
            std: 0.5,
        },
        Distribution::Beta {
            alpha: 2.0,
            beta: 3.0,
            low: 0.0,
            high: 2.0,
        },
        Distribution::Gamma {
            shape: 2.0,
            scale: 0.5,
            loc: 0.5,
        },
    ];
    for dist in dists {
        for method in [
            Method::Projection,
            Method::LeastSquares,
            Method::WeightedLeastSquares,
        ] {
            let c = chaos(dist, 3, 5, method);
            let colloc = Collocation::new(&Cubic, &[1.0], &[0], &c, Initial::rest());
            let grid = TimeGrid::new(1.0, 0.1);
            for coupling in [Coupling::Decoupled, Coupling::Coupled] {
                let traj = propagate(coupling, &Cubic, &colloc, &Constant(0.0), grid);
                for xi in [-0.9, -0.2, 0.4, 0.95, 1.7] {
                    let psi = c.basis.eval(&[xi]);
                    let want = dist.to_physical(xi).powi(3);
                    let got = traj.surrogate(grid.steps, 0, &psi);
                    assert!(
                        (got - want).abs() < 1e-9 * want.abs().max(1.0),
                        "{dist:?} {method:?} {coupling:?} xi={xi}: {got} vs {want}"
                    );
                }
            }
        }
    }
}

fn final_angles(torque: f64, n: usize) -> Vec<f64> {
    let m = Drivetrain::default();
    let grid = TimeGrid::new(10.0, 0.01);
    let mc = monte_carlo(
        &m,
        &m.nominal_parameters(),
        &[(REST_ANGLE, rest_angle())],
        Initial::rest(),
        &Constant(torque),
        grid,
        McDesign::Equispaced { n },
    )
    .unwrap();
    mc.states.iter().map(|x| x[grid.steps][0]).collect()
}

#[test]
fn half_torque_step_bifurcates_and_full_step_always_rotates() {
    let half = final_angles(0.5, 101);
    let rotating = half.iter().filter(|&&a| a > 2.0 * PI).count();
    assert!(
        rotating > 5 && rotating < 96,
        "scenario 1: {rotating} of 101 rotate"
    );
    // Those that settle stay near their rest position (below one turn).
    assert!(half.iter().any(|&a| a < PI));
    let full = final_angles(1.0, 101);
    assert!(full.iter().all(|&a| a > 2.0 * PI), "scenario 2: all rotate");
}

/// Largest and time-RMS differences of the mean and std of state `s` between two expansions.
fn moment_gaps(a: &CoeffTrajectory, b: &CoeffTrajectory, s: usize) -> [f64; 4] {
    let n = a.t.len() as f64;
    let dm: Vec<f64> = (0..a.t.len())
        .map(|k| (a.mean(k, s) - b.mean(k, s)).abs())
        .collect();
    let ds: Vec<f64> = (0..a.t.len())
        .map(|k| (a.std_dev(k, s) - b.std_dev(k, s)).abs())
        .collect();
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    [max(&dm), max(&ds), rms(&dm), rms(&ds)]
}

#[test]
fn scenario_two_converges_to_a_high_order_reference() {
    let m = Drivetrain::default();
    let grid = TimeGrid::new(10.0, 0.01);
    let u = Constant(1.0);
    let run =
        |d, q| propagate_decoupled(&m, &drivetrain_colloc(d, q, Method::Projection), &u, grid);
    let (d4, d8, reference) = (run(4, 5), run(8, 9), run(20, 40));
    // The angle (the state Table I reports): time-RMS gaps of mean and std below 1e-3 at d = 4.
    let angle = moment_gaps(&d4, &reference, 0);
    assert!(
        angle[2] < 1e-3 && angle[3] < 1e-3,
        "angle gaps at d=4: {angle:?}"
    );
    // Spectral convergence: doubling the degree cuts every gap of both states by 4x or more.
    for s in 0..2 {
        let (g4, g8) = (
            moment_gaps(&d4, &reference, s),
            moment_gaps(&d8, &reference, s),
        );
        for (a, b) in g4.iter().zip(&g8) {
            assert!(*b < 0.25 * a, "state {s}: d=4 gaps {g4:?}, d=8 gaps {g8:?}");
        }
    }
}

/// Largest gap, in Monte Carlo standard errors, between the expansion's mean (and std) of
/// state `s` and the sample's, over every 50th grid point. The standard error of the std comes
/// from the fourth central moment, so no normality is assumed.
fn gaps_in_standard_errors(traj: &CoeffTrajectory, mc: &McSamples<2>, s: usize) -> (f64, f64) {
    let n = mc.states.len() as f64;
    let (mut worst_mean, mut worst_std) = (0.0f64, 0.0f64);
    for k in (0..traj.t.len()).step_by(50) {
        let (mean, std) = (mc.mean(k, s), mc.std_dev(k, s));
        if std == 0.0 {
            assert!((traj.mean(k, s) - mean).abs() < 1e-12 && traj.std_dev(k, s) < 1e-9);
            continue;
        }
        let m4 = mc
            .states
            .iter()
            .map(|x| (x[k][s] - mean).powi(4))
            .sum::<f64>()
            / n;
        let se_mean = std / n.sqrt();
        let se_std = ((m4 - std.powi(4)) / n).sqrt() / (2.0 * std);
        worst_mean = worst_mean.max((traj.mean(k, s) - mean).abs() / se_mean);
        worst_std = worst_std.max((traj.std_dev(k, s) - std).abs() / se_std);
    }
    (worst_mean, worst_std)
}

#[test]
fn scenario_two_matches_monte_carlo_within_its_standard_error() {
    let m = Drivetrain::default();
    let grid = TimeGrid::new(10.0, 0.01);
    let u = Constant(1.0);
    let run =
        |d, q| propagate_decoupled(&m, &drivetrain_colloc(d, q, Method::Projection), &u, grid);
    let mc = monte_carlo(
        &m,
        &m.nominal_parameters(),
        &[(REST_ANGLE, rest_angle())],
        Initial::rest(),
        &u,
        grid,
        McDesign::Random { n: 4000, seed: 7 },
    )
    .unwrap();
    // d = 4, q = 5: the angle's mean and std are within 4 standard errors everywhere.
    let (gm, gs) = gaps_in_standard_errors(&run(4, 5), &mc, 0);
    assert!(
        gm < 4.0 && gs < 4.0,
        "angle at d=4: {gm:.2} / {gs:.2} standard errors"
    );
    // The speed needs a higher degree: 4000 samples resolve the d = 4 error (about 20 standard
    // errors where the speed spread is narrow), while the converged expansion agrees.
    let (gm, gs) = gaps_in_standard_errors(&run(20, 40), &mc, 1);
    assert!(
        gm < 4.0 && gs < 4.0,
        "speed at d=20: {gm:.2} / {gs:.2} standard errors"
    );
    let (gm, _) = gaps_in_standard_errors(&run(4, 5), &mc, 1);
    assert!(
        gm > 4.0,
        "the d = 4 speed error is visible to Monte Carlo ({gm:.2})"
    );
}

/// An equispaced design has no endpoints over a normal or gamma variable: refused (whichever
/// dimension it is), the message unchanged; random draws over the same distributions run.
#[test]
fn an_equispaced_design_over_an_unbounded_support_is_refused() {
    let m = Drivetrain::default();
    let grid = TimeGrid::new(0.1, 0.01);
    let normal = Distribution::Normal {
        mean: FRAC_PI_2,
        std: 0.1,
    };
    let gamma = Distribution::Gamma {
        shape: 2.0,
        scale: 0.1,
        loc: 0.0,
    };
    let damping = Distribution::Normal {
        mean: m.nominal_parameters()[3],
        std: 0.01,
    };
    let run = |unc: &[(usize, Distribution)], design| {
        monte_carlo(
            &m,
            &m.nominal_parameters(),
            unc,
            Initial::rest(),
            &Constant(1.0),
            grid,
            design,
        )
    };
    for unc in [
        vec![(REST_ANGLE, normal)],
        vec![(REST_ANGLE, gamma)],
        vec![(REST_ANGLE, rest_angle()), (3, damping)],
    ] {
        let e = run(&unc, McDesign::Equispaced { n: 3 }).unwrap_err();
        assert_eq!(e, McError::UnboundedSupport);
        assert_eq!(e.to_string(), "an equispaced design needs bounded supports");
        let s = run(&unc, McDesign::Random { n: 3, seed: 1 }).unwrap();
        assert_eq!(s.states.len(), 3);
    }
}
