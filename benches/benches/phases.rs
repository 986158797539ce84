//! The real-time iteration phase by phase (linearisation, condensing, QP) at the controller's
//! default (one uncertain parameter, 5 nodes), for the nominal MPC (one node) and over rest
//! angle + damping (5 x 5 tensor, 25 nodes), and the QP with one chance constraint on the speed
//! at every shooting node (`speed <= 1.5` with probability 0.95, moment + Cantelli, soft: the
//! case of `cycle-latency --speed-limit 1.5`) by the dense interior-point method (from its cold
//! start, and warm-started as in consecutive MPC cycles) and by Clarabel. `cycle-latency` times
//! the same phases inside full cycles; these benches time each alone, from one fixed plan
//! (computed torque, clipped), so that variants compare cleanly.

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
        "default" | "nominal" => Config::paper(),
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
    let mut rows = ConstraintRows::new(&constraints, s.grid(), (2, 1), c.nodes(), c.basis_len());
    s.linearise(u);
    rows.build(s.local_blocks(), s.collocation(), s.grid(), &Ramp, 0.0);
    rows
}

/// One constrained QP and its box.
struct ConeProblem {
    h: Vec<f64>,
    g: Vec<f64>,
    rows: ConstraintRows,
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl ConeProblem {
    /// The speed-limit QP at `u` from the initial state `x0`.
    fn at(
        s: &mut controller::ocp::DecoupledShooting<Drivetrain, Ramp, 2>,
        x0: [f64; 2],
        u: &[f64],
    ) -> Self {
        s.set_initial_state(x0);
        s.evaluate(u, true);
        let (h, g) = (s.hessian().to_vec(), s.gradient().to_vec());
        let rows = speed_limit_rows(s, u);
        let lo = u.iter().map(|u| -BOUND - u).collect();
        let hi = u.iter().map(|u| BOUND - u).collect();
        Self { h, g, rows, lo, hi }
    }

    fn solve(&self, qp: &mut ConeQp, d: &mut [f64]) -> ConeSolver {
        let (h, g) = (black_box(&self.h), black_box(&self.g));
        qp.solve(h, g, &self.lo, &self.hi, &self.rows, d)
            .expect("the constrained QP solves")
            .solver
    }
}

/// How the timed constrained solves start.
#[derive(Clone, Copy)]
enum Start {
    /// Every solve from the solver's cold start (Clarabel always).
    Cold,
    /// The dense method warm-started from the other problem's solution: the two problems
    /// alternate, as consecutive MPC cycles (the second one's state moved by the measurement
    /// noise) do.
    Alternating,
}

fn cone_qp_alone(
    b: &mut criterion::Bencher,
    problems: &[ConeProblem; 2],
    choice: ConeSolver,
    start: Start,
) {
    let mut d = vec![0.0; problems[0].g.len()];
    let mut qp = ConeQp::with_solver(&problems[0].rows, choice).expect("set up");
    let mut which = 0;
    b.iter(|| {
        let p = match start {
            Start::Cold => {
                qp.forget_warm_start();
                &problems[0]
            }
            Start::Alternating => {
                which = 1 - which;
                &problems[which]
            }
        };
        assert_eq!(p.solve(&mut qp, &mut d), choice);
    });
    assert_eq!(qp.warm_failures(), 0, "a warm start failed");
}

fn phases(c: &mut Criterion) {
    let cases = [
        ("default", Mode::Robust),
        ("nominal", Mode::Nominal),
        ("two_parameters", Mode::Robust),
    ];
    for (case, mode) in cases {
        let cfg = config(case);
        let mut s = mpc_shooting(&cfg, mode).expect("the MPC's shooting");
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
        let problems = [
            ConeProblem::at(&mut s, [1.6, 0.1], &u),
            ConeProblem::at(&mut s, [1.601, 0.11], &u),
        ];
        for (name, choice, start) in [
            ("qp_speed_limit_dense", ConeSolver::Dense, Start::Cold),
            (
                "qp_speed_limit_dense_warm",
                ConeSolver::Dense,
                Start::Alternating,
            ),
            ("qp_speed_limit_clarabel", ConeSolver::Clarabel, Start::Cold),
        ] {
            g.bench_function(name, |b| cone_qp_alone(b, &problems, choice, start));
        }
        g.finish();
    }
}

criterion_group!(benches, phases);
criterion_main!(benches);
