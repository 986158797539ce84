//! The QP solvers against independent truths: projected gradient descent for the box QP, and
//! the constrained QP's two methods against each other (the closed-form projections are with
//! the rows they are built from, in `ocp::constraint`).

use super::*;
use crate::ocp::constraint::tests::{constraint, knots, rows_at, shooting, tracked_rows_at};
use crate::ocp::{ChanceConstraint, ConstraintMethod, ConstraintRows, Shooting};

/// Brute force: projected gradient descent to high accuracy.
fn reference(h: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    let n = g.len();
    let mut x = vec![0.0; n];
    let step = 1.0
        / (0..n)
            .map(|i| (0..n).map(|j| h[i * n + j].abs()).sum::<f64>())
            .fold(0.0, f64::max);
    for _ in 0..200_000 {
        let grad: Vec<f64> = (0..n)
            .map(|i| g[i] + (0..n).map(|j| h[i * n + j] * x[j]).sum::<f64>())
            .collect();
        for i in 0..n {
            x[i] = (x[i] - step * grad[i]).clamp(lo[i], hi[i]);
        }
    }
    x
}

fn problem() -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = 6;
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            h[i * n + j] =
                1.0 / (1.0 + (i as f64 - j as f64).abs()) + if i == j { 1.0 } else { 0.0 };
        }
    }
    let g = vec![3.0, -4.0, 0.5, 2.0, -0.1, -6.0];
    (h, g, vec![-1.0; n], vec![1.5; n])
}

#[test]
fn both_solvers_agree_with_projected_gradient() {
    let (h, g, lo, hi) = problem();
    let want = reference(&h, &g, &lo, &hi);
    let mut d = vec![0.0; 6];
    BoxQp::new(6).solve(&h, &g, &lo, &hi, &mut d).unwrap();
    for (a, b) in d.iter().zip(&want) {
        assert!((a - b).abs() < 1e-8, "box {d:?} vs {want:?}");
    }
    let mut c = vec![0.0; 6];
    let mut qp = ClarabelQp::new(6);
    qp.solve(&h, &g, &lo, &hi, &mut c).unwrap();
    for (a, b) in c.iter().zip(&want) {
        assert!((a - b).abs() < 1e-6, "clarabel {c:?} vs {want:?}");
    }
    // Updated data on the live solver.
    let g2: Vec<f64> = g.iter().map(|v| -v).collect();
    let want2 = reference(&h, &g2, &lo, &hi);
    qp.solve(&h, &g2, &lo, &hi, &mut c).unwrap();
    for (a, b) in c.iter().zip(&want2) {
        assert!((a - b).abs() < 1e-6);
    }
    BoxQp::new(6).solve(&h, &g2, &lo, &hi, &mut d).unwrap();
    for (a, b) in d.iter().zip(&want2) {
        assert!((a - b).abs() < 1e-8);
    }
}

#[test]
fn non_finite_data_is_an_error_not_a_panic() {
    let (h, mut g, lo, hi) = problem();
    g[2] = f64::NAN;
    let mut d = vec![0.0; 6];
    assert_eq!(
        BoxQp::new(6).solve(&h, &g, &lo, &hi, &mut d),
        Err(QpError::NonFinite)
    );
    assert_eq!(
        ClarabelQp::new(6).solve(&h, &g, &lo, &hi, &mut d),
        Err(QpError::NonFinite)
    );
}

/// The dense interior-point method solves the real-time QP as Clarabel does: on rows
/// linearised from the shooting problem (cones with an upper and a lower bound, a window
/// with groups outside it, node rows, mean rows; bounds that bind and that do not; soft
/// penalties small enough to be used and large), the step, the slacks, the duals and the
/// objective agree with Clarabel's (solved to 1e-8), from the dense method's cold start and
/// from a warm start at another problem's solution.
#[test]
fn the_dense_method_matches_clarabel() {
    let speed = |method, upper, weight| ChanceConstraint {
        slack_weight: Some(weight),
        ..constraint(method, Some(upper), None)
    };
    let windowed = ChanceConstraint {
        from: 1.5,
        until: 2.3,
        lower: Some(0.1),
        ..speed(ConstraintMethod::Moment, 0.8, 50.0)
    };
    let cases: Vec<(&str, Vec<ChanceConstraint>)> = vec![
        (
            "moment, binding",
            vec![speed(ConstraintMethod::Moment, 0.8, 1e4)],
        ),
        (
            "moment, loose",
            vec![speed(ConstraintMethod::Moment, 5.0, 1e4)],
        ),
        (
            "moment, cheap slack",
            vec![speed(ConstraintMethod::Moment, 0.5, 2.0)],
        ),
        ("window, both sides", vec![windowed]),
        ("nodes", vec![speed(ConstraintMethod::Nodes, 0.8, 1e4)]),
        (
            "mean and moment",
            vec![
                speed(ConstraintMethod::Mean, 0.9, 1e3),
                speed(ConstraintMethod::Moment, 1.0, 1e4),
            ],
        ),
    ];
    let u = knots();
    let (lo, hi): (Vec<f64>, Vec<f64>) = u.iter().map(|x| (-3.0 - x, 3.0 - x)).unzip();
    for (name, cs) in cases {
        let mut s = shooting();
        let rows = rows_at(&mut s, &cs, &u, 1.3);
        s.condense();
        let (h, g) = (s.hessian().to_vec(), s.gradient().to_vec());
        let mut solved = Vec::new();
        // The dense method from its cold start, Clarabel, and the dense method warm-started
        // from the solution of a different problem (another gradient, a tighter box).
        for (choice, warm) in [
            (ConeSolver::Dense, false),
            (ConeSolver::Clarabel, false),
            (ConeSolver::Dense, true),
        ] {
            let mut qp = ConeQp::with_solver(&rows, choice).expect("set up");
            let mut d = vec![0.0; u.len()];
            if warm {
                let other: Vec<f64> = g
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v * 0.7 + 0.05 * i as f64)
                    .collect();
                let (l2, h2): (Vec<f64>, Vec<f64>) =
                    lo.iter().zip(&hi).map(|(l, h)| (0.9 * l, 0.9 * h)).unzip();
                qp.solve(&h, &other, &l2, &h2, &rows, &mut d).expect(name);
            }
            let info = qp.solve(&h, &g, &lo, &hi, &rows, &mut d).expect(name);
            assert_eq!(info.solver, choice, "{name}: fell back");
            assert_eq!(qp.warm_failures(), 0, "{name}: the warm start failed");
            let duals: Vec<f64> = (0..rows.groups().len()).map(|g| qp.dual_of(g)).collect();
            solved.push((d, qp.slacks().to_vec(), duals, info.objective));
        }
        for (d, e, y, obj) in [&solved[0], &solved[2]] {
            let (dc, ec, yc, objc) = &solved[1];
            let close = |a: &[f64], b: &[f64], tol: f64, what: &str| {
                let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                for (i, (x, y)) in a.iter().zip(b).enumerate() {
                    assert!(
                        (x - y).abs() <= tol * scale,
                        "{name}: {what}[{i}] {x} vs {y}"
                    );
                }
            };
            close(d, dc, 1e-6, "step");
            close(e, ec, 1e-6, "slack");
            close(y, yc, 1e-5, "dual");
            assert!(
                (obj - objc).abs() <= 1e-7 * (1.0 + objc.abs()),
                "{name}: {obj} vs {objc}"
            );
        }
    }
}

/// A warm start changes how the dense method gets to the solution, not the solution; after
/// `forget_warm_start` the next solve is a fresh solver's, to the last bit.
#[test]
fn forgetting_the_warm_start_gives_the_cold_solve() {
    let cs = [constraint(ConstraintMethod::Moment, Some(0.8), None)];
    let u = knots();
    let (lo, hi): (Vec<f64>, Vec<f64>) = u.iter().map(|x| (-3.0 - x, 3.0 - x)).unzip();
    let mut s = shooting();
    let rows = rows_at(&mut s, &cs, &u, 1.3);
    s.condense();
    let (h, g) = (s.hessian().to_vec(), s.gradient().to_vec());
    let other: Vec<f64> = g.iter().map(|v| 0.5 * v).collect();
    let solve = |qp: &mut ConeQp, g: &[f64]| {
        let mut d = vec![0.0; u.len()];
        let info = qp.solve(&h, g, &lo, &hi, &rows, &mut d).expect("solves");
        assert_eq!(info.solver, crate::ocp::ConeSolver::Dense);
        (d, info.iterations)
    };
    let mut fresh = ConeQp::new(&rows).expect("set up");
    let cold = solve(&mut fresh, &g);
    let mut qp = ConeQp::new(&rows).expect("set up");
    solve(&mut qp, &other);
    let warm = solve(&mut qp, &g);
    assert_eq!(qp.warm_failures(), 0);
    assert_ne!(warm, cold, "the second solve was not warm-started");
    qp.forget_warm_start();
    assert_eq!(solve(&mut qp, &g), cold);
}

/// A re-solve after the data moved as a split iteration's feedback moves them (the rows
/// embedded at another initial state, the gradient moved) gives Clarabel's solution of the
/// moved problem to 1e-6, for linear rows (node, mean and quantile rows: from the last
/// solution, in fewer iterations than a solve warm-started from its duals, which agrees to
/// 1e-5) and for cones (a warm-started solve).
#[test]
fn a_resolve_solves_the_moved_problem() {
    let cases = [
        ("nodes", ConstraintMethod::Nodes, 0.8),
        ("mean", ConstraintMethod::Mean, 0.9),
        ("quantile", ConstraintMethod::Quantile, 0.8),
        ("moment", ConstraintMethod::Moment, 0.8),
    ];
    let u = knots();
    let (lo, hi): (Vec<f64>, Vec<f64>) = u.iter().map(|x| (-3.0 - x, 3.0 - x)).unzip();
    for (name, method, upper) in cases {
        let cs = [constraint(method, Some(upper), None)];
        let mut s = shooting();
        let mut rows = tracked_rows_at(&mut s, &cs, &u, 1.3);
        s.condense();
        let (h, g) = (s.hessian().to_vec(), s.gradient().to_vec());
        let moved: Vec<f64> = g
            .iter()
            .enumerate()
            .map(|(i, v)| v + 2e-4 * (i as f64 - 5.0))
            .collect();
        let solve = |qp: &mut ConeQp, rows: &ConstraintRows, g: &[f64], again: bool| {
            let mut d = vec![0.0; u.len()];
            let info = if again {
                qp.resolve(&h, g, &lo, &hi, rows, &mut d)
            } else {
                qp.solve(&h, g, &lo, &hi, rows, &mut d)
            }
            .expect(name);
            (d, info)
        };
        let mut resolved = ConeQp::with_solver(&rows, ConeSolver::Dense).unwrap();
        let mut warm = ConeQp::with_solver(&rows, ConeSolver::Dense).unwrap();
        solve(&mut resolved, &rows, &g, false);
        solve(&mut warm, &rows, &g, false);
        let before = rows.clone();
        rows.embed(&[2e-3, -1e-3]);
        let values = |r: &ConstraintRows| {
            (0..r.groups().len())
                .map(|g| r.value(g))
                .collect::<Vec<_>>()
        };
        assert_ne!(values(&rows), values(&before), "{name}: the rows moved");
        let (d, info) = solve(&mut resolved, &rows, &moved, true);
        let (dw, warm_info) = solve(&mut warm, &rows, &moved, false);
        let mut clarabel = ConeQp::with_solver(&rows, ConeSolver::Clarabel).unwrap();
        let (dc, _) = solve(&mut clarabel, &rows, &moved, false);
        assert_eq!(info.solver, ConeSolver::Dense, "{name}");
        let scale = dc.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (i, ((a, b), c)) in d.iter().zip(&dc).zip(&dw).enumerate() {
            assert!(
                (a - b).abs() <= 1e-6 * scale,
                "{name}: step[{i}] {a} vs {b}"
            );
            assert!(
                (c - b).abs() <= 1e-5 * scale,
                "{name}: warm step[{i}] {c} vs {b}"
            );
        }
        if method != ConstraintMethod::Moment {
            assert!(
                info.iterations < warm_info.iterations,
                "{name}: {} iterations from the solution, {} warm-started",
                info.iterations,
                warm_info.iterations
            );
        } else {
            assert_eq!(
                info.iterations, warm_info.iterations,
                "{name}: cones solve warm"
            );
        }
    }
}
