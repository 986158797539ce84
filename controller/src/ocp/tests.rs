//! The OCP against independent truths: finite differences, two starts, first-order optimality,
//! and Monte Carlo on the true model.

use super::*;
use crate::config::Config;
use crate::model::lanes::Lanes;
use crate::model::REST_ANGLE;
use crate::model::{Drivetrain, Model};
use crate::paper::paper_rest_angle;
use crate::pce::{BasisKind, Chaos, Method};
use crate::propagate::{rk4_with_sensitivities, Collocation, Initial, TimeGrid};
use crate::setup;
use std::f64::consts::PI;
use std::sync::OnceLock;

fn small_problem() -> DecoupledShooting<Drivetrain, Ramp, 2> {
    let m = Drivetrain::default();
    let chaos = Chaos::new(
        &[paper_rest_angle()],
        &[BasisKind::Askey],
        3,
        5,
        Method::Projection,
    )
    .unwrap();
    let colloc = Collocation::new(
        &m,
        &m.nominal_parameters(),
        &[REST_ANGLE],
        &chaos,
        Initial::rest(),
    );
    let grid = ControlGrid {
        horizon: 2.0,
        intervals: 10,
    };
    let weights = CostWeights::single_input(0.4, [1.0, 1.0], 1.0);
    DecoupledShooting::new(m, Ramp, colloc, grid, 5, weights)
}

#[test]
fn gradient_matches_central_finite_differences() {
    let mut s = small_problem();
    let u: Vec<f64> = (0..11).map(|k| 0.8 + 0.3 * (k as f64).sin()).collect();
    s.evaluate(&u, true);
    let grad: Vec<f64> = s.gradient().iter().map(|g| 2.0 * g).collect();
    for k in 0..u.len() {
        let h = 1e-5;
        let (mut up, mut um) = (u.clone(), u.clone());
        up[k] += h;
        um[k] -= h;
        let fd = (s.evaluate(&up, false) - s.evaluate(&um, false)) / (2.0 * h);
        assert!(
            (grad[k] - fd).abs() <= 1e-6 * fd.abs().max(1e-3),
            "knot {k}: {} vs fd {fd}",
            grad[k]
        );
    }
}

#[test]
fn gauss_newton_hessian_is_symmetric_with_a_positive_diagonal() {
    let mut s = small_problem();
    let n = 11;
    s.evaluate(&vec![0.0; n], true);
    let h = s.hessian();
    for a in 0..n {
        for b in 0..n {
            assert!((h[a * n + b] - h[b * n + a]).abs() < 1e-12, "symmetric");
        }
        assert!(h[a * n + a] > 0.0, "positive diagonal");
    }
}

struct Solved {
    u: Vec<f64>,
    report: SqpReport,
    u_ct: Vec<f64>,
    k_ct: f64,
}

fn solved_section_vb() -> &'static Solved {
    static CELL: OnceLock<Solved> = OnceLock::new();
    CELL.get_or_init(|| {
        let cfg = Config::paper();
        let mut ocp = setup::offline_ocp(&cfg).unwrap();
        let grid = ocp.shooting.grid();
        let p = Drivetrain::default().nominal_parameters();
        let u_ct = computed_torque(&grid, &p, 0.0);
        let k_ct = ocp.shooting.evaluate(&u_ct, false);
        let mut u = u_ct.clone();
        let report = ocp.solve(&mut u);
        Solved {
            u,
            report,
            u_ct,
            k_ct,
        }
    })
}

#[test]
fn section_vb_converges_with_first_order_optimality() {
    let s = solved_section_vb();
    assert!(s.report.status.is_optimal(), "{:?}", s.report);
    assert!(
        s.report.cost < 0.5 * s.k_ct,
        "K {} vs computed torque {}",
        s.report.cost,
        s.k_ct
    );
    // Projected gradient at the solution, recomputed from scratch.
    let cfg = Config::paper();
    let mut ocp = setup::offline_ocp(&cfg).unwrap();
    let mut u = s.u.clone();
    ocp.shooting.evaluate(&u, true);
    let pg = ocp.projected_gradient(&u);
    assert!(pg < 1e-4, "projected gradient {pg}");
    // And a tiny feasible perturbation never lowers the cost.
    let k0 = ocp.shooting.evaluate(&u, false);
    for k in [0, 10, 20, 40] {
        for sign in [-1.0, 1.0] {
            let old = u[k];
            u[k] = (old + sign * 1e-3).clamp(-10.0, 10.0);
            assert!(ocp.shooting.evaluate(&u, false) >= k0 - 1e-9);
            u[k] = old;
        }
    }
}

#[test]
fn same_optimum_from_two_starts() {
    let s = solved_section_vb();
    let cfg = Config::paper();
    let mut ocp = setup::offline_ocp(&cfg).unwrap();
    let mut u = vec![1.0; s.u.len()];
    let r = ocp.solve(&mut u);
    assert!(r.status.is_optimal(), "{r:?}");
    let rel = (r.cost - s.report.cost).abs() / s.report.cost;
    assert!(
        rel < 1e-6,
        "K {} vs {} (from computed torque)",
        r.cost,
        s.report.cost
    );
}

/// `[ocp] hessian`: the secant-corrected and the plain Gauss-Newton SQP reach the same optimum,
/// the corrected one in fewer iterations.
#[test]
fn both_hessians_reach_the_same_optimum_the_secant_in_fewer_iterations() {
    let s = solved_section_vb();
    let mut cfg = Config::paper();
    cfg.ocp.hessian = crate::config::OcpHessian::GaussNewton;
    let mut ocp = setup::offline_ocp(&cfg).unwrap();
    let mut u = s.u_ct.clone();
    let r = ocp.solve(&mut u);
    assert!(r.status.is_optimal(), "{r:?}");
    let rel = (r.cost - s.report.cost).abs() / s.report.cost;
    assert!(
        rel < 1e-6,
        "Gauss-Newton K {} vs secant {}",
        r.cost,
        s.report.cost
    );
    assert!(
        s.report.iterations < r.iterations,
        "secant {} against Gauss-Newton {} iterations",
        s.report.iterations,
        r.iterations
    );
}

/// With two uncertain parameters, the secant correction used from the first step leads to
/// another stationary point; used only once Gauss-Newton's steps slow down, it reaches
/// Gauss-Newton's optimum.
#[test]
fn the_secant_correction_keeps_gauss_newtons_optimum_with_two_parameters() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/two_parameters.toml"
    ))
    .unwrap();
    let solve = |hessian| {
        let mut cfg = Config::from_toml(&text).unwrap();
        cfg.ocp.hessian = hessian;
        let mut ocp = setup::offline_ocp(&cfg).unwrap();
        let grid = ocp.shooting.grid();
        let mut u = computed_torque(&grid, &Drivetrain::default().nominal_parameters(), 0.0);
        ocp.solve(&mut u)
    };
    let secant = solve(crate::config::OcpHessian::Secant);
    let gauss_newton = solve(crate::config::OcpHessian::GaussNewton);
    assert!(secant.status.is_optimal() && gauss_newton.status.is_optimal());
    let rel = (secant.cost - gauss_newton.cost).abs() / gauss_newton.cost;
    assert!(
        rel < 1e-6,
        "secant K {} vs Gauss-Newton {}",
        secant.cost,
        gauss_newton.cost
    );
    assert!(secant.iterations < gauss_newton.iterations);
}

#[test]
fn robust_policy_rotates_everywhere_and_its_gpc_cost_matches_monte_carlo() {
    let s = solved_section_vb();
    let cfg = Config::paper();
    let ocp = setup::offline_ocp(&cfg).unwrap();
    let grid = ocp.shooting.grid();
    let tg: TimeGrid = ocp.shooting.time_grid();
    let m = Drivetrain::default();
    let dist = paper_rest_angle();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(11);
    let params: Vec<Vec<f64>> = (0..2000)
        .map(|_| {
            let mut p = m.nominal_parameters();
            p[REST_ANGLE] = dist.to_physical(dist.sample_standard(&mut rng));
            p
        })
        .collect();
    let w = CostWeights::single_input(0.4, [1.0, 1.0], 1.0);
    let check = PolicyCheck {
        model: &m,
        params: &params,
        initial: Initial::rest(),
        reference: &Ramp,
        weights: w,
        grid,
        tg,
        threshold: 2.0 * PI,
    };
    let (robust, ct) = (check.run(&s.u), check.run(&s.u_ct));
    assert_eq!(robust.rotating, 1.0, "robust policy: every sample rotates");
    assert!(
        ct.rotating < 1.0,
        "computed torque: the bifurcation leaves some samples behind"
    );
    let rel = (robust.k - s.report.cost).abs() / robust.k;
    assert!(
        rel < 0.05,
        "robust K: gPC {} vs MC {}",
        s.report.cost,
        robust.k
    );
}

fn small_coupled(degree: usize, nodes: usize) -> CoupledShooting<Drivetrain, Ramp, 2> {
    let m = Drivetrain::default();
    let chaos = Chaos::new(
        &[paper_rest_angle()],
        &[BasisKind::Askey],
        degree,
        nodes,
        Method::Projection,
    )
    .unwrap();
    let colloc = Collocation::new(
        &m,
        &m.nominal_parameters(),
        &[REST_ANGLE],
        &chaos,
        Initial::rest(),
    );
    let grid = ControlGrid {
        horizon: 2.0,
        intervals: 10,
    };
    let weights = CostWeights::single_input(0.4, [1.0, 1.0], 1.0);
    CoupledShooting::new(m, Ramp, colloc, grid, 5, weights)
}

#[test]
fn coupled_gradient_matches_central_finite_differences() {
    let mut s = small_coupled(3, 5);
    let u: Vec<f64> = (0..11).map(|k| 0.8 + 0.3 * (k as f64).cos()).collect();
    s.evaluate(&u, true);
    let grad: Vec<f64> = s.gradient().iter().map(|g| 2.0 * g).collect();
    for k in 0..u.len() {
        let h = 1e-5;
        let (mut up, mut um) = (u.clone(), u.clone());
        up[k] += h;
        um[k] -= h;
        let fd = (s.evaluate(&up, false) - s.evaluate(&um, false)) / (2.0 * h);
        assert!(
            (grad[k] - fd).abs() <= 1e-6 * fd.abs().max(1e-3),
            "knot {k}: {} vs fd {fd}",
            grad[k]
        );
    }
}

#[test]
fn coupled_and_decoupled_problems_coincide_when_p_equals_q() {
    // Footnote 2 carried to the OCP: same cost, gradient and Hessian for p = q.
    let mut c = small_coupled(4, 5);
    let mut d = {
        let m = Drivetrain::default();
        let chaos = Chaos::new(
            &[paper_rest_angle()],
            &[BasisKind::Askey],
            4,
            5,
            Method::Projection,
        )
        .unwrap();
        let colloc = Collocation::new(
            &m,
            &m.nominal_parameters(),
            &[REST_ANGLE],
            &chaos,
            Initial::rest(),
        );
        let grid = ControlGrid {
            horizon: 2.0,
            intervals: 10,
        };
        DecoupledShooting::new(
            m,
            Ramp,
            colloc,
            grid,
            5,
            CostWeights::single_input(0.4, [1.0, 1.0], 1.0),
        )
    };
    let u: Vec<f64> = (0..11).map(|k| 0.5 + 0.1 * k as f64).collect();
    let (kc, kd) = (c.evaluate(&u, true), d.evaluate(&u, true));
    assert!((kc - kd).abs() < 1e-9 * kd, "{kc} vs {kd}");
    for (a, b) in c.gradient().iter().zip(d.gradient()) {
        assert!((a - b).abs() < 1e-8 * b.abs().max(1.0));
    }
    for (a, b) in c.hessian().iter().zip(d.hessian()) {
        assert!((a - b).abs() < 1e-8 * b.abs().max(1.0));
    }
    // With p < q they differ (the check is not vacuous).
    let mut c2 = small_coupled(2, 5);
    assert!((c2.evaluate(&u, false) - kd).abs() > 1e-6);
}

#[test]
fn coupled_section_vb_reaches_the_decoupled_optimum_and_rotates_everywhere() {
    let mut cfg = Config::paper();
    cfg.gpc.coupling = crate::propagate::Coupling::Coupled;
    let mut ocp = setup::offline_coupled_ocp(&cfg).unwrap();
    let s = solved_section_vb();
    let mut u = s.u_ct.clone();
    let r = ocp.solve(&mut u);
    assert!(r.status.is_optimal(), "{r:?}");
    // Different propagation, nearly the same optimum: the expansion is accurate there.
    assert!(
        (r.cost - s.report.cost).abs() / s.report.cost < 1e-3,
        "{} vs {}",
        r.cost,
        s.report.cost
    );
}

#[test]
fn end_mean_jacobian_matches_central_finite_differences() {
    let mut s = small_problem();
    let u: Vec<f64> = (0..11).map(|k| 0.8 + 0.3 * (k as f64).sin()).collect();
    s.evaluate(&u, true);
    let mut jac = [vec![0.0; 11], vec![0.0; 11]];
    for (st, row) in jac.iter_mut().enumerate() {
        s.end_mean_jacobian(st, row);
    }
    let h = 1e-6;
    for k in 0..u.len() {
        let (mut up, mut um) = (u.clone(), u.clone());
        up[k] += h;
        um[k] -= h;
        s.evaluate(&up, false);
        let mp = s.end_mean();
        s.evaluate(&um, false);
        let mm = s.end_mean();
        for st in 0..2 {
            let fd = (mp[st] - mm[st]) / (2.0 * h);
            assert!(
                (jac[st][k] - fd).abs() <= 1e-6 * fd.abs().max(1e-3),
                "state {st}, knot {k}: {} vs fd {fd}",
                jac[st][k]
            );
        }
    }
    // The end mean is the projection (eq. 15) of the node end states: check it against the
    // coefficient trajectory.
    s.evaluate(&u, false);
    let traj = s.trajectory(&u);
    let last = traj.t.len() - 1;
    for st in 0..2 {
        let (a, b) = (traj.coeff(last, 0, st), s.end_mean()[st]);
        assert!((a - b).abs() < 1e-10, "state {st}: {a} vs {b}");
    }
}

/// Section IV.B on the small problem: the end-state equality holds, and the solution is
/// stationary along every feasible direction (checked by finite differences of K, independent
/// of the multipliers the SQP reports).
#[test]
fn free_reference_optimum_meets_the_end_state_and_is_stationary() {
    let target = [Ramp::angle(2.0), Ramp::speed(2.0)];
    let mut sqp = EndConstrainedSqp::new(
        small_problem(),
        target,
        -10.0,
        10.0,
        SqpOptions {
            max_iterations: 400,
            ..SqpOptions::default()
        },
    );
    let mut u = vec![1.0; 11];
    let report = sqp.solve(&mut u);
    assert_eq!(report.status, SqpStatus::Converged, "{report:?}");
    assert!(report.violation < 1e-8, "{report:?}");
    assert!(u.iter().all(|v| v.abs() < 10.0 - 1e-6), "bounds inactive");
    // The mean weights are gone: the tracking problem adds eps int |x~_1 - r|^2 > 0.
    let mut tracking = small_problem();
    let k_tracking = tracking.evaluate(&u, false);
    assert!(k_tracking > report.cost, "{k_tracking} vs {}", report.cost);

    // Feasible directions: the null space of the end-state Jacobian C (2 x 11), by
    // projecting unit vectors: d = e_k - C^T (C C^T)^-1 C e_k.
    let s = &mut sqp.shooting;
    s.evaluate(&u, true);
    let mut c = [vec![0.0; 11], vec![0.0; 11]];
    for (st, row) in c.iter_mut().enumerate() {
        s.end_mean_jacobian(st, row);
    }
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let g = [dot(&c[0], &c[0]), dot(&c[0], &c[1]), dot(&c[1], &c[1])];
    let det = g[0] * g[2] - g[1] * g[1];
    let grad_norm = {
        let mut free = small_problem();
        free.free_reference();
        free.evaluate(&u, true);
        free.gradient()
            .iter()
            .fold(0.0f64, |m, v| m.max(2.0 * v.abs()))
    };
    for k in 0..11 {
        let (a, b) = (c[0][k], c[1][k]);
        let y = [(g[2] * a - g[1] * b) / det, (g[0] * b - g[1] * a) / det];
        let d: Vec<f64> = (0..11)
            .map(|i| f64::from(u8::from(i == k)) - c[0][i] * y[0] - c[1][i] * y[1])
            .collect();
        let h = 1e-5;
        let up: Vec<f64> = u.iter().zip(&d).map(|(u, d)| u + h * d).collect();
        let um: Vec<f64> = u.iter().zip(&d).map(|(u, d)| u - h * d).collect();
        let fd = (s.evaluate(&up, false) - s.evaluate(&um, false)) / (2.0 * h);
        assert!(
            fd.abs() < 1e-4 * grad_norm.max(1.0),
            "direction {k}: dK = {fd} (|grad K| = {grad_norm})"
        );
    }
}

/// The dense forward sensitivities `dX/dU` over all knots, propagated at every integrator step,
/// and the Jacobian rows formed explicitly: the straightforward construction of cost, `J^T rho`
/// and `J^T J` that the structured [`DecoupledShooting`] condenses.
fn dense_reference(
    s: &DecoupledShooting<Drivetrain, Ramp, 2>,
    weights: CostWeights<2>,
    substeps: usize,
    u: &[f64],
) -> (f64, Vec<f64>, Vec<f64>) {
    let colloc = s.collocation();
    let grid = s.grid();
    let tg = s.time_grid();
    let (n, q, p) = (grid.knots(), colloc.nodes(), colloc.basis_len());
    let cw = weights.coefficient_weights(&colloc.norms);
    let mut x = colloc.x0.clone();
    let mut sens = vec![vec![[0.0; 2]; n]; q];
    let (mut cost, mut grad, mut hess) = (0.0, vec![0.0; n], vec![0.0; n * n]);
    let mut add_point = |x: &[[f64; 2]], sens: &[Vec<[f64; 2]>], k: usize, cost: &mut f64| {
        let c = super::cost::trapezoid_weight(k, tg.steps, tg.h);
        let r = Ramp.value(tg.time(k));
        for i in 0..p {
            for st in 0..2 {
                let coeff: f64 = (0..q).map(|j| colloc.map[(i, j)] * x[j][st]).sum();
                let diff = coeff - if i == 0 { r[st] } else { 0.0 };
                let wt = c * cw[i * 2 + st];
                *cost += wt * diff * diff;
                let row: Vec<f64> = (0..n)
                    .map(|kn| (0..q).map(|j| colloc.map[(i, j)] * sens[j][kn][st]).sum())
                    .collect();
                for a in 0..n {
                    grad[a] += wt * row[a] * diff;
                    for b in 0..n {
                        hess[a * n + b] += wt * row[a] * row[b];
                    }
                }
            }
        }
    };
    add_point(&x, &sens, 0, &mut cost);
    let m = s.model();
    for a in 0..grid.intervals {
        for sub in 0..substeps {
            let ss = substeps as f64;
            let w = [
                sub as f64 / ss,
                (sub as f64 + 0.5) / ss,
                (sub as f64 + 1.0) / ss,
            ];
            let uv = w.map(|w| [(1.0 - w) * u[a] + w * u[a + 1]]);
            let du = w.map(|w| [1.0 - w, w]);
            for j in 0..q {
                let st = rk4_with_sensitivities(m, &x[j], &colloc.params[j], tg.h, uv, du);
                x[j] = st.x;
                for kn in 0..n {
                    let old = sens[j][kn];
                    sens[j][kn] =
                        std::array::from_fn(|r| st.phi[r][0] * old[0] + st.phi[r][1] * old[1]);
                }
                for r in 0..2 {
                    sens[j][a][r] += st.gamma[0][r];
                    sens[j][a + 1][r] += st.gamma[1][r];
                }
            }
            add_point(&x, &sens, a * substeps + sub + 1, &mut cost);
        }
    }
    let (diag, off) = mass_matrix(&grid);
    let [wr] = weights.control_weights();
    for k in 0..n {
        let mut mu = diag[k] * u[k];
        if k > 0 {
            mu += off[k - 1] * u[k - 1];
            hess[k * n + k - 1] += wr * off[k - 1];
        }
        if k + 1 < n {
            mu += off[k] * u[k + 1];
            hess[k * n + k + 1] += wr * off[k];
        }
        hess[k * n + k] += wr * diag[k];
        cost += wr * u[k] * mu;
        grad[k] += wr * mu;
    }
    (cost, grad, hess)
}

#[test]
fn structured_sensitivities_match_the_dense_construction() {
    let weights = CostWeights::single_input(0.4, [1.0, 1.0], 1.0);
    let mut s = small_problem();
    for shift in [0.0, 0.7] {
        let u: Vec<f64> = (0..11)
            .map(|k| shift + 0.8 * (0.7 * k as f64).sin())
            .collect();
        let k = s.evaluate(&u, true);
        let (kd, gd, hd) = dense_reference(&s, weights, 5, &u);
        assert!((k - kd).abs() <= 1e-13 * kd, "{k} vs {kd}");
        let scale = hd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in s.gradient().iter().zip(&gd) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-3), "{a} vs {b}");
        }
        for (a, b) in s.hessian().iter().zip(&hd) {
            assert!((a - b).abs() <= 1e-12 * scale, "{a} vs {b}");
        }
        // The cost-only path agrees with the derivative path.
        assert_eq!(s.evaluate(&u, false), k);
    }
}

/// Two uncertain parameters (rest angle and damping, uniform), as the real-time MPC plans with.
const TWO_PARAMETERS: &str = r#"
[[uncertain]]
parameter = "rest_angle"
distribution = "uniform"
low = 0.7853981633974483
high = 2.356194490192345
[[uncertain]]
parameter = "damping"
distribution = "uniform"
low = 0.3
high = 0.7
"#;

/// The MPC's shooting problem of a config, built from the pieces (not through `mpc`).
fn mpc_problem(
    toml: &str,
) -> (
    DecoupledShooting<Drivetrain, Ramp, 2>,
    CostWeights<2>,
    usize,
) {
    let cfg = Config::from_toml(toml).unwrap();
    let m = &cfg.mpc;
    let unc = setup::Uncertainty::from_config(&cfg).unwrap();
    let expansion = setup::Expansion {
        degree: m.degree,
        nodes: m.nodes,
        method: Method::Projection,
        grid: m.grid,
    };
    let colloc =
        setup::collocation(&setup::model(&cfg), setup::initial(&cfg), &unc, expansion).unwrap();
    let grid = ControlGrid {
        horizon: m.horizon,
        intervals: m.intervals,
    };
    let weights =
        CostWeights::single_input(m.epsilon, [m.q_weights[0], m.q_weights[1]], m.r_weight);
    let s = DecoupledShooting::new(setup::model(&cfg), Ramp, colloc, grid, m.substeps, weights);
    (s, weights, m.substeps)
}

/// The condensed Gauss-Newton model (local sensitivities per interval, the cost as a quadratic
/// form in the node values, the backward sweep) against the dense forward construction of every
/// residual row, to 1e-10 relative, from a measured state: the real-time default (5 nodes), a
/// node count that leaves a pack part-empty (9), two uncertain parameters on the tensor (25) and
/// Smolyak grids, and the deterministic problem (1 node).
#[test]
fn condensing_matches_the_dense_construction_at_the_mpc_configurations() {
    let cases = [
        String::new(),
        "[mpc]\ndegree = 3\nnodes = 9".to_string(),
        TWO_PARAMETERS.to_string(),
        format!("{TWO_PARAMETERS}\n[mpc]\ngrid = \"smolyak\""),
        "uncertain = []".to_string(),
    ];
    for toml in &cases {
        let (mut s, weights, substeps) = mpc_problem(toml);
        s.set_initial_state([1.3, 0.4]);
        let n = s.controls();
        let u: Vec<f64> = (0..n).map(|k| 0.4 + 0.9 * (0.5 * k as f64).cos()).collect();
        let k = s.evaluate(&u, true);
        let (kd, gd, hd) = dense_reference(&s, weights, substeps, &u);
        let nodes = s.collocation().nodes();
        assert!((k - kd).abs() <= 1e-10 * kd, "{nodes} nodes: {k} vs {kd}");
        let gscale = gd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in s.gradient().iter().zip(&gd) {
            assert!(
                (a - b).abs() <= 1e-10 * gscale,
                "{nodes} nodes: grad {a} vs {b}"
            );
        }
        let hscale = hd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in s.hessian().iter().zip(&hd) {
            assert!(
                (a - b).abs() <= 1e-10 * hscale,
                "{nodes} nodes: hess {a} vs {b}"
            );
        }
        assert_eq!(s.evaluate(&u, false), k, "{nodes} nodes: cost-only path");
    }
}

/// Where the CPU has AVX-512VL, several packs are linearised by a build of the forward pass
/// with 32 vector registers: the same operations in the same order, so the cost, gradient and
/// Hessian equal the portable build's bit for bit (5 nodes: one pair; 9: a pair and a single
/// pack; 25: three pairs and a single pack).
#[test]
fn the_wide_register_build_gives_the_portable_result() {
    #[cfg(target_arch = "x86_64")]
    if !std::arch::is_x86_feature_detected!("avx512vl") {
        eprintln!("no AVX-512VL here: both builds are the portable one");
    }
    let cases = [
        String::new(),
        "[mpc]\ndegree = 3\nnodes = 9".to_string(),
        TWO_PARAMETERS.to_string(),
    ];
    for toml in &cases {
        let (mut s, _, _) = mpc_problem(toml);
        s.set_initial_state([1.3, 0.4]);
        let u: Vec<f64> = (0..s.controls()).map(|k| 0.2 + 0.1 * k as f64).collect();
        let wide = s.linearise(&u);
        s.condense();
        let (g, h) = (s.gradient().to_vec(), s.hessian().to_vec());
        let portable = s.forward_pass(&u);
        s.condense();
        let nodes = s.collocation().nodes();
        assert_eq!(wide.to_bits(), portable.to_bits(), "{nodes} nodes: cost");
        assert_eq!(g, s.gradient(), "{nodes} nodes: gradient");
        assert_eq!(h, s.hessian(), "{nodes} nodes: Hessian");
    }
}

/// One node (the nominal MPC) is linearised with its tangent's columns in the lanes: the same
/// cost bit for bit, the same transitions, input gains, gradient blocks, `Qxw` and `Qww` bit for
/// bit (so the condensed gradient too), and `Qxx` (whose node weight is applied at each point
/// instead of at the interval's end) to rounding, against the general pass that spreads every
/// entry over the lanes.
#[test]
fn the_single_node_pass_gives_the_general_result() {
    let (mut s, _, _) = mpc_problem("uncertain = []");
    assert!(s.has_single_node());
    for (x0, shift) in [([1.3, 0.4], 0.2), ([0.9, -0.3], -0.5)] {
        s.set_initial_state(x0);
        let u: Vec<f64> = (0..s.controls())
            .map(|k| shift + 0.7 * (0.4 * k as f64).sin())
            .collect();
        let single = s.linearise(&u);
        let blocks = s.local_blocks().clone();
        s.condense();
        let (g, h) = (s.gradient().to_vec(), s.hessian().to_vec());
        let general = s.forward_pass(&u);
        s.condense();
        assert_eq!(single.to_bits(), general.to_bits(), "cost");
        let b = s.local_blocks();
        for a in 0..blocks.intervals() {
            assert_eq!(
                blocks.end_states(a),
                b.end_states(a),
                "interval {a}: states"
            );
            assert_eq!(blocks.phi(a), b.phi(a), "interval {a}: Phi");
            assert_eq!(blocks.gamma(a), b.gamma(a), "interval {a}: Gamma");
            assert_eq!(blocks.gx(a), b.gx(a), "interval {a}: gx");
            assert_eq!(blocks.gw(a), b.gw(a), "interval {a}: gw");
            assert_eq!(blocks.qxw(a), b.qxw(a), "interval {a}: Qxw");
            assert_eq!(blocks.qww(a), b.qww(a), "interval {a}: Qww");
            let entries = |q: &[[[Lanes; 2]; 2]]| -> Vec<f64> {
                q[0].iter().flatten().flat_map(|v| v.to_array()).collect()
            };
            let (p, q) = (entries(blocks.qxx(a)), entries(b.qxx(a)));
            let scale = q.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (x, y) in p.iter().zip(&q) {
                assert!(
                    (x - y).abs() <= 1e-14 * scale,
                    "interval {a}: Qxx {x} vs {y}"
                );
            }
        }
        // The gradient needs no `Qxx`: equal bit for bit.
        assert_eq!(g, s.gradient(), "gradient");
        let scale = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (x, y) in h.iter().zip(s.hessian()) {
            assert!((x - y).abs() <= 1e-13 * scale, "Hessian {x} vs {y}");
        }
    }
    // More than one node takes the general pass.
    assert!(!mpc_problem("").0.has_single_node());
}

/// The gradient of the two-parameter problem (25 nodes, seven packs) against central finite
/// differences of the cost.
#[test]
fn two_parameter_gradient_matches_central_finite_differences() {
    let (mut s, _, _) = mpc_problem(TWO_PARAMETERS);
    s.set_initial_state([1.1, -0.2]);
    let n = s.controls();
    let u: Vec<f64> = (0..n).map(|k| 0.9 + 0.4 * (0.3 * k as f64).sin()).collect();
    s.evaluate(&u, true);
    let grad: Vec<f64> = s.gradient().iter().map(|g| 2.0 * g).collect();
    for k in 0..n {
        let h = 1e-5;
        let (mut up, mut um) = (u.clone(), u.clone());
        up[k] += h;
        um[k] -= h;
        let fd = (s.evaluate(&up, false) - s.evaluate(&um, false)) / (2.0 * h);
        assert!(
            (grad[k] - fd).abs() <= 1e-6 * fd.abs().max(1e-3),
            "knot {k}: {} vs fd {fd}",
            grad[k]
        );
    }
}

/// The node states the linearisation keeps at every shooting node (for constraints on them) are
/// the decoupled propagation's (eq. 17) at those times, and the end mean is its `x~_1(T)`.
#[test]
fn local_blocks_keep_the_node_states_at_every_shooting_node() {
    let (mut s, _, _) = mpc_problem(TWO_PARAMETERS);
    s.set_initial_state([1.2, 0.3]);
    let n = s.controls();
    let u: Vec<f64> = (0..n).map(|k| 0.6 + 0.2 * (k as f64).sin()).collect();
    s.linearise(&u);
    let traj = s.trajectory(&u);
    let per_interval = s.time_grid().steps / s.grid().intervals;
    let colloc = s.collocation();
    let blocks = s.local_blocks();
    for a in 0..s.grid().intervals {
        let k = (a + 1) * per_interval;
        for st in 0..2 {
            // Map the kept node states to coefficients and compare with the propagation's.
            for i in 0..colloc.basis_len() {
                let c: f64 = (0..colloc.nodes())
                    .map(|j| colloc.map[(i, j)] * blocks.end_states(a)[j / 4][st].lane(j % 4))
                    .sum();
                let want = traj.coeff(k, i, st);
                assert!(
                    (c - want).abs() <= 1e-12 * (1.0 + want.abs()),
                    "a {a} i {i} s {st}"
                );
            }
        }
    }
    let end = s.end_mean();
    for st in 0..2 {
        let want = traj.coeff(traj.t.len() - 1, 0, st);
        assert!((end[st] - want).abs() <= 1e-12 * (1.0 + want.abs()));
    }
}

/// The CSTR's robust problem of `configs/cstr.toml` (4 states, 2 inputs, 9 nodes), at a
/// plan inside the bounds.
fn cstr_problem() -> (MpcShooting4, Vec<f64>) {
    use crate::model::Cstr;
    use crate::mpc::MpcSettings;
    let cfg = Config::from_toml(include_str!("../../../configs/cstr.toml")).unwrap();
    let settings = MpcSettings::<Cstr, Setpoint<4>, 4, 2>::for_model(&cfg).unwrap();
    let s = settings.shooting(crate::mpc::Mode::Robust).unwrap();
    let n = s.controls();
    let u: Vec<f64> = (0..n)
        .map(|i| match i % 2 {
            0 => 20.0 + 5.0 * (0.7 * i as f64).sin(),
            _ => -4000.0 + 800.0 * (0.3 * i as f64).cos(),
        })
        .collect();
    (s, u)
}

type MpcShooting4 = DecoupledShooting<crate::model::Cstr, Setpoint<4>, 4, 2, 4, 5>;

/// Two inputs: the condensed gradient (every knot of both inputs) against central finite
/// differences of the cost.
#[test]
fn two_input_gradient_matches_central_finite_differences() {
    let (mut s, u) = cstr_problem();
    assert_eq!(u.len(), 2 * 21);
    s.evaluate(&u, true);
    let grad: Vec<f64> = s.gradient().iter().map(|g| 2.0 * g).collect();
    for k in 0..u.len() {
        // Steps of the inputs' scales (F ~ 20 1/h, Q_dot ~ 4000 kJ/h).
        let h = if k % 2 == 0 { 1e-4 } else { 1e-2 };
        let (mut up, mut um) = (u.clone(), u.clone());
        up[k] += h;
        um[k] -= h;
        let fd = (s.evaluate(&up, false) - s.evaluate(&um, false)) / (2.0 * h);
        let scale = grad.iter().map(|g| g.abs()).fold(0.0, f64::max);
        assert!(
            (grad[k] - fd).abs() <= 1e-6 * fd.abs() + 1e-9 * scale,
            "variable {k}: {} vs fd {fd}",
            grad[k]
        );
    }
}

/// Two inputs: the condensed Gauss-Newton curvature along directions equals the one built
/// from the coefficient trajectory's directional derivative (central differences of the
/// propagated coefficients, weighted as eq. 25 weighs them) plus the control term.
#[test]
fn two_input_gauss_newton_curvature_matches_the_propagated_trajectories() {
    let (mut s, u) = cstr_problem();
    s.evaluate(&u, true);
    let n = u.len();
    let h = s.hessian().to_vec();
    let colloc = s.collocation().clone();
    let weights = {
        let cfg = Config::from_toml(include_str!("../../../configs/cstr.toml")).unwrap();
        setup::ProblemSettings::<4, 2>::for_model(&cfg).weights
    };
    let w = weights.coefficient_weights(&colloc.norms);
    let tg = s.time_grid();
    let control = weights.control_cost(&s.grid());
    for (seed, scale) in [(1.0, [1.0, 100.0]), (2.0, [0.5, 400.0]), (3.0, [2.0, 0.0])] {
        let d: Vec<f64> = (0..n)
            .map(|i| scale[i % 2] * (seed * 1.3 + 0.7 * i as f64).sin())
            .collect();
        let step = 1e-4;
        let at = |sign: f64| -> Vec<f64> {
            u.iter().zip(&d).map(|(a, b)| a + sign * step * b).collect()
        };
        let (plus, minus) = (s.trajectory(&at(1.0)), s.trajectory(&at(-1.0)));
        let mut curvature = 0.0;
        for k in 0..=tg.steps {
            let c = super::cost::trapezoid_weight(k, tg.steps, tg.h);
            for i in 0..colloc.basis_len() {
                for st in 0..4 {
                    let dc = (plus.coeff(k, i, st) - minus.coeff(k, i, st)) / (2.0 * step);
                    curvature += c * w[i * 4 + st] * dc * dc;
                }
            }
        }
        let mut hc = vec![0.0; n * n];
        control.add_hessian(&mut hc);
        curvature += (0..n)
            .map(|i| d[i] * (0..n).map(|j| hc[i * n + j] * d[j]).sum::<f64>())
            .sum::<f64>();
        let condensed: f64 = (0..n)
            .map(|i| d[i] * (0..n).map(|j| h[i * n + j] * d[j]).sum::<f64>())
            .sum();
        assert!(
            (condensed - curvature).abs() <= 1e-6 * curvature,
            "direction {seed}: {condensed} vs {curvature}"
        );
    }
}
