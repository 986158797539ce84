//! The full section V.B problem from computed torque, and one Gauss-Newton
//! iteration (sensitivities + QP) at the controller's real-time default.

use controller::config::Config;
use controller::model::{Drivetrain, Model};
use controller::mpc::{mpc_shooting, Mode};
use controller::ocp::{
    computed_torque, BoxQp, ClarabelQp, GaussNewton, QpSolver, Shooting, SqpOptions,
};
use controller::setup;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::time::Duration;

fn section_vb(c: &mut Criterion) {
    let cfg = Config::paper();
    let mut ocp = setup::offline_ocp(&cfg).unwrap();
    let u0 = computed_torque(
        &ocp.shooting.grid(),
        &Drivetrain::default().nominal_parameters(),
        0.0,
    );
    let mut g = c.benchmark_group("section_vb");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    // `[ocp] hessian`: the default (secant-corrected) and plain Gauss-Newton, in one run.
    for (name, secant) in [("", true), ("_gauss_newton", false)] {
        ocp.options.secant = secant;
        g.bench_function(format!("solve_from_computed_torque{name}"), |b| {
            b.iter(|| {
                let mut u = u0.clone();
                ocp.solve(&mut u)
            })
        });
    }
    g.bench_function("evaluate_with_sensitivities", |b| {
        b.iter(|| ocp.shooting.evaluate(black_box(&u0), true))
    });
    g.finish();
}

fn rti<Q: QpSolver>(c: &mut Criterion, name: &str, qp: Q) {
    let cfg = Config::paper();
    let shooting = mpc_shooting(&cfg, Mode::Robust).unwrap();
    let n = shooting.grid().knots();
    let mut sqp = GaussNewton::new(shooting, qp, -3.0, 3.0, SqpOptions::default());
    let u0 = computed_torque(
        &sqp.shooting.grid(),
        &Drivetrain::default().nominal_parameters(),
        0.0,
    )
    .into_iter()
    .map(|u| u.clamp(-3.0, 3.0))
    .collect::<Vec<_>>();
    sqp.shooting.set_initial_state([1.6, 0.1]);
    let mut g = c.benchmark_group("rti_default");
    g.bench_function(format!("iteration_{name}"), |b| {
        b.iter(|| {
            let mut u = u0.clone();
            sqp.real_time_iteration(&mut u).unwrap()
        })
    });
    if name == "clarabel" {
        g.bench_function("sensitivities", |b| {
            b.iter(|| sqp.shooting.evaluate(black_box(&u0), true))
        });
        g.bench_function("cost_only", |b| {
            b.iter(|| sqp.shooting.evaluate(black_box(&u0), false))
        });
    }
    let _ = n;
    g.finish();
}

fn rti_default(c: &mut Criterion) {
    rti(c, "clarabel", ClarabelQp::new(21));
    rti(c, "box", BoxQp::new(21));
}

criterion_group!(benches, section_vb, rti_default);
criterion_main!(benches);
