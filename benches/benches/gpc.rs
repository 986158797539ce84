//! Propagation of scenario 2 (d = 4, q = 5, 10 s at 0.01), Monte Carlo with 500
//! samples on the same grid, and building a Gauss rule and the PM map for d = 7, q = 15.

use controller::model::REST_ANGLE;
use controller::model::{Drivetrain, Model};
use controller::paper::paper_rest_angle;
use controller::pce::{BasisKind, Chaos, Method};
use controller::propagate::{
    monte_carlo, propagate_coupled, propagate_decoupled, Collocation, Constant, Initial, McDesign,
    TimeGrid,
};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn propagation(c: &mut Criterion) {
    let m = Drivetrain::default();
    let nominal = m.nominal_parameters();
    let chaos = Chaos::new(
        &[paper_rest_angle()],
        &[BasisKind::Askey],
        4,
        5,
        Method::Projection,
    )
    .unwrap();
    let colloc = Collocation::new(&m, &nominal, &[REST_ANGLE], &chaos, Initial::rest());
    let grid = TimeGrid::new(10.0, 0.01);
    let u = Constant(1.0);
    let mut g = c.benchmark_group("scenario2_d4_q5");
    g.bench_function("decoupled", |b| {
        b.iter(|| propagate_decoupled(&m, black_box(&colloc), &u, grid))
    });
    g.bench_function("coupled", |b| {
        b.iter(|| propagate_coupled(&m, black_box(&colloc), &u, grid))
    });
    g.sample_size(20);
    let unc = [(REST_ANGLE, paper_rest_angle())];
    g.bench_function("monte_carlo_500", |b| {
        b.iter(|| {
            monte_carlo(
                &m,
                &nominal,
                &unc,
                Initial::rest(),
                &u,
                grid,
                McDesign::Random { n: 500, seed: 1 },
            )
            .unwrap()
        })
    });
    g.finish();
}

fn setup(c: &mut Criterion) {
    c.bench_function("chaos_build_d7_q15", |b| {
        b.iter(|| {
            Chaos::new(
                black_box(&[paper_rest_angle()]),
                &[BasisKind::Askey],
                7,
                15,
                Method::Projection,
            )
            .unwrap()
        })
    });
    c.bench_function("chaos_build_arbitrary_d7_q15", |b| {
        b.iter(|| {
            Chaos::new(
                black_box(&[paper_rest_angle()]),
                &[BasisKind::Arbitrary],
                7,
                15,
                Method::Projection,
            )
            .unwrap()
        })
    });
}

criterion_group!(benches, propagation, setup);
criterion_main!(benches);
