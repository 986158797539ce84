//! The real-time iteration phase by phase (linearisation, condensing, QP) at the controller's
//! default (one uncertain parameter, 5 nodes) and over rest angle + damping (5 x 5 tensor,
//! 25 nodes). `cycle-latency` times the same phases inside full cycles; these benches time each
//! alone, from one fixed plan (computed torque, clipped), so that variants compare cleanly.

use controller::config::Config;
use controller::model::{Drivetrain, Model};
use controller::mpc::{mpc_shooting, Mode};
use controller::ocp::{computed_torque, BoxQp, ClarabelQp, ControlGrid, QpSolver, Shooting};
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
        g.finish();
    }
}

criterion_group!(benches, phases);
criterion_main!(benches);
