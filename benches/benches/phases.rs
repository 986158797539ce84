//! The real-time iteration phase by phase (linearisation, condensing, QP) at the controller's
//! default (one uncertain parameter, 5 nodes) and over rest angle + damping (5 x 5 tensor,
//! 25 nodes), and the QP with one chance constraint on the speed at every shooting node
//! (`speed <= 1.5` with probability 0.95, moment + Cantelli, soft: the case of
//! `cycle-latency --speed-limit 1.5`) by the dense interior-point method and by Clarabel. `cycle-latency` times the same phases inside full cycles; these benches time each
//! alone, from one fixed plan (computed torque, clipped), so that variants compare cleanly.

use controller::config::Config;
use controller::model::{Drivetrain, Model};
use controller::mpc::{mpc_shooting, Mode};
use controller::ocp::{computed_torque, BoxQp, ClarabelQp, ControlGrid, QpSolver, Shooting};
use controller::ocp::{ConeQp, ConeSolver, ConstraintRows, Ramp};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;

const BOUND: f64 = 3.0;

fn config(name: &str) -> Config {
    match name {
        "default" => Config::paper(),
        _ => {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/two_parameters.toml");
            Config::load(Some(&path)).expect("configs/two_parameters.toml")
        }
    }
}

/// The clipped computed-torque plan, the point every phase is timed at.
fn start_plan(grid: &ControlGrid) -> Vec<f64> {
    let u = computed_torque(grid, &Drivetrain::default().nominal_parameters(), 0.0);
    u.into_iter().map(|u| u.clamp(-BOUND, BOUND)).collect()
}

fn qp_alone<Q: QpSolver>(b: &mut criterion::Bencher, mut qp: Q, h: &[f64], g: &[f64], u: &[f64]) {
    let lo: Vec<f64> = u.iter().map(|u| -BOUND - u).collect();
    let hi: Vec<f64> = u.iter().map(|u| BOUND - u).collect();
    let mut d = vec![0.0; u.len()];
    qp.prime(h, g, &lo, &hi);
    b.iter(|| {
        d.fill(0.0);
        qp.solve(black_box(h), black_box(g), &lo, &hi, &mut d)
            .expect("the QP solves")
    });
}

/// The rows of one speed limit, 1.5 rad/s at every shooting node, linearised at `u`.
fn speed_limit_rows(
    s: &mut controller::ocp::DecoupledShooting<Drivetrain, Ramp, 2>,
    u: &[f64],
) -> ConstraintRows {
    let mut cfg = Config::paper();
    cfg.constraint = Config::from_toml("[[constraint]]\nstate = \"speed\"\nupper = 1.5\n")
        .expect("a speed limit")
        .constraint;
    let constraints = cfg.chance_constraints();
    let c = s.collocation();
    let mut rows = ConstraintRows::new(&constraints, s.grid(), c.nodes(), c.basis_len());
    s.linearise(u);
    rows.build(s.local_blocks(), s.collocation(), s.grid(), &Ramp, 0.0);
    rows
}

fn cone_qp_alone(
    b: &mut criterion::Bencher,
    rows: &ConstraintRows,
    choice: ConeSolver,
    h: &[f64],
    g: &[f64],
    u: &[f64],
) {
    let lo: Vec<f64> = u.iter().map(|u| -BOUND - u).collect();
    let hi: Vec<f64> = u.iter().map(|u| BOUND - u).collect();
    let mut d = vec![0.0; u.len()];
    let mut qp = ConeQp::with_solver(rows, choice).expect("set up");
    b.iter(|| {
        let info = qp
            .solve(black_box(h), black_box(g), &lo, &hi, rows, &mut d)
            .expect("the constrained QP solves");
        assert_eq!(info.solver, choice);
    });
}

fn phases(c: &mut Criterion) {
    for case in ["default", "two_parameters"] {
        let cfg = config(case);
        let mut s = mpc_shooting(&cfg, Mode::Robust).expect("the MPC's shooting");
        s.set_initial_state([1.6, 0.1]);
        let u = start_plan(&s.grid());
        let nodes = s.collocation().nodes();
        let mut g = c.benchmark_group(format!("rti_phases_{case}_q{nodes}"));
        g.bench_function("linearise", |b| b.iter(|| s.linearise(black_box(&u))));
        s.linearise(&u);
        g.bench_function("condense", |b| b.iter(|| s.condense()));
        s.evaluate(&u, true);
        let (h, grad) = (s.hessian().to_vec(), s.gradient().to_vec());
        let n = u.len();
        g.bench_function("qp_box", |b| qp_alone(b, BoxQp::new(n), &h, &grad, &u));
        g.bench_function("qp_clarabel", |b| {
            qp_alone(b, ClarabelQp::new(n), &h, &grad, &u)
        });
        let rows = speed_limit_rows(&mut s, &u);
        for (name, choice) in [
            ("qp_speed_limit_dense", ConeSolver::Dense),
            ("qp_speed_limit_clarabel", ConeSolver::Clarabel),
        ] {
            g.bench_function(name, |b| cone_qp_alone(b, &rows, choice, &h, &grad, &u));
        }
        g.finish();
    }
}

criterion_group!(benches, phases);
criterion_main!(benches);
