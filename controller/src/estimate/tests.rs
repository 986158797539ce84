use super::*;
use crate::model::Drivetrain;
use crate::model::REST_ANGLE;
use crate::paper::paper_rest_angle;
use crate::propagate::{rk4_step, PiecewiseLinear};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution as _, Normal};

/// `x' = -a x + c + u`, parameters `[a, c]`: linear in the state and in `c`.
#[derive(Clone, Copy, Debug)]
struct Drift;

impl Model<1> for Drift {
    type Memo<T: crate::model::Real> = ();
    fn parameter_names(&self) -> &'static [&'static str] {
        &["rate", "offset"]
    }
    fn nominal_parameters(&self) -> Vec<f64> {
        vec![1.0, 0.0]
    }
    fn f(&self, x: &[f64; 1], u: [f64; 1], p: &[f64]) -> [f64; 1] {
        [-p[0] * x[0] + p[1] + u[0]]
    }
    fn df_dx(&self, _x: &[f64; 1], _u: [f64; 1], p: &[f64]) -> [[f64; 1]; 1] {
        [[-p[0]]]
    }
    fn df_du(&self, _x: &[f64; 1], _u: [f64; 1], _p: &[f64]) -> [[f64; 1]; 1] {
        [[1.0]]
    }
    fn rest_state(&self, _p: &[f64]) -> [f64; 1] {
        [0.0]
    }
}

/// One RK4 step of `x' = -a x + c + u(t)` written out by hand (stage inputs `u1, um, u4`), the
/// independent reference of the linear-Gaussian test.
fn rk4_drift(a: f64, x: f64, c: f64, h: f64, u: [f64; 3]) -> f64 {
    let k1 = -a * x + c + u[0];
    let k2 = -a * (x + 0.5 * h * k1) + c + u[1];
    let k3 = -a * (x + 0.5 * h * k2) + c + u[1];
    let k4 = -a * (x + h * k3) + c + u[2];
    x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
}

/// The posterior of a synthetic linear-Gaussian case (Gaussian prior on the offset `c`, linear
/// dynamics, Gaussian process and measurement noise) is Gaussian; an augmented-state Kalman
/// filter on `[x, c]` computes it exactly. The grid posterior must match its mean and variance.
#[test]
fn linear_gaussian_posterior_matches_the_augmented_kalman_filter() {
    let (a, h) = (1.3, 0.01);
    let (m0, s0) = (0.5, 0.3);
    let (r_std, q_std) = (0.05, 0.2);
    let c_true = 0.8;
    let prior = Distribution::Normal { mean: m0, std: s0 };
    let settings = EstimatorSettings {
        grid_points: 801,
        noise: NoiseModel {
            measurement_std: [r_std],
            process_std: [q_std],
        },
        min_std: 0.0,
        forgetting: 0.0,
        max_step: h,
        max_gap: 1.0,
    };
    let mut est = GridPosterior::new(Drift, &[a, m0], 1, prior, settings).unwrap();
    let knots: Vec<f64> = (0..400).map(|k| (0.05 * k as f64).sin()).collect();
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: h,
        knots: &knots,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let noise = Normal::new(0.0, 1.0).unwrap();
    // Augmented filter: z = [x, c], P 2x2.
    let mut x_true = 0.2;
    let y0 = x_true + r_std * noise.sample(&mut rng);
    let mut z = [y0, m0];
    let mut p = [[r_std * r_std, 0.0], [0.0, s0 * s0]];
    est.observe(0.0, [y0], &input);
    for k in 1..300 {
        let t0 = (k - 1) as f64 * h;
        let u = [
            input.scalar(t0),
            input.scalar(t0 + 0.5 * h),
            input.scalar(t0 + h),
        ];
        x_true = rk4_drift(a, x_true, c_true, h, u) + q_std * h.sqrt() * noise.sample(&mut rng);
        let y = x_true + r_std * noise.sample(&mut rng);
        assert!(est.observe(k as f64 * h, [y], &input));
        // Predict: x+ = fx x + fc c + f0 (linear, read off the hand-written step).
        let f0 = rk4_drift(a, 0.0, 0.0, h, u);
        let fx = rk4_drift(a, 1.0, 0.0, h, [0.0; 3]);
        let fc = rk4_drift(a, 0.0, 1.0, h, [0.0; 3]);
        z = [fx * z[0] + fc * z[1] + f0, z[1]];
        let fp = [
            [fx * p[0][0] + fc * p[1][0], fx * p[0][1] + fc * p[1][1]],
            [p[1][0], p[1][1]],
        ];
        p = [
            [fp[0][0] * fx + fp[0][1] * fc + q_std * q_std * h, fp[0][1]],
            [fp[1][0] * fx + fp[1][1] * fc, fp[1][1]],
        ];
        // Update with H = [1, 0].
        let s = p[0][0] + r_std * r_std;
        let gain = [p[0][0] / s, p[1][0] / s];
        let e = y - z[0];
        z = [z[0] + gain[0] * e, z[1] + gain[1] * e];
        p = [
            [p[0][0] - gain[0] * p[0][0], p[0][1] - gain[0] * p[0][1]],
            [p[1][0] - gain[1] * p[0][0], p[1][1] - gain[1] * p[0][1]],
        ];
    }
    let e = est.estimate();
    let (mean, var) = (z[1], p[1][1]);
    assert!(var < 0.2 * s0 * s0, "the data must be informative: {var}");
    assert!(
        (e.mean - mean).abs() < 1e-6 * (1.0 + mean.abs()),
        "mean {} vs {}",
        e.mean,
        mean
    );
    assert!(
        (e.std * e.std - var).abs() < 1e-6 * var,
        "variance {} vs {}",
        e.std * e.std,
        var
    );
    // The 99% interval of a Gaussian: mean +- 2.5758 std (cell-resolution accuracy).
    let half = 2.5758 * var.sqrt();
    assert!((e.low99 - (mean - half)).abs() < 0.02 * half);
    assert!((e.high99 - (mean + half)).abs() < 0.02 * half);
}

/// Measurements of a drivetrain with rest angle `theta0` under a varying torque: plant RK4 at
/// 1 kHz, seeded noise on the 100 Hz samples. Returns `(t, y)` and the applied torque knots.
fn drivetrain_data(theta0: f64, seconds: f64, seed: u64) -> (Vec<(f64, [f64; 2])>, Vec<f64>) {
    let model = Drivetrain::default();
    let mut p = model.nominal_parameters();
    p[REST_ANGLE] = theta0;
    let knots: Vec<f64> = (0..=(seconds * 100.0) as usize + 1)
        .map(|k| 1.1 + 0.8 * (0.03 * k as f64).sin())
        .collect();
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: 0.01,
        knots: &knots,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0, 1.0).unwrap();
    let mut x = model.rest_state(&p);
    let mut out = vec![];
    let steps = (seconds * 1000.0) as usize;
    for k in 0..=steps {
        let t = k as f64 * 1e-3;
        if k % 10 == 0 {
            out.push((
                t,
                [
                    x[0] + 1e-3 * n.sample(&mut rng),
                    x[1] + 1e-2 * n.sample(&mut rng),
                ],
            ));
        }
        x = rk4_step(&model, &x, t, 1e-3, &input, &p);
    }
    (out, knots)
}

fn drivetrain_estimator(min_std: f64) -> GridPosterior<Drivetrain, 2> {
    let model = Drivetrain::default();
    let settings = EstimatorSettings {
        grid_points: 256,
        noise: NoiseModel {
            measurement_std: [1e-3, 1e-2],
            process_std: [0.0, 0.0],
        },
        min_std,
        forgetting: 0.0,
        max_step: 0.01,
        max_gap: 1.0,
    };
    GridPosterior::new(
        model,
        &model.nominal_parameters(),
        REST_ANGLE,
        paper_rest_angle(),
        settings,
    )
    .unwrap()
}

/// Under a flat prior the posterior is the normalised likelihood: with data from a known rest
/// angle it must peak at the truth (within the noise) and its 99% interval contain it.
#[test]
fn likelihood_of_a_known_parameter_peaks_at_the_truth() {
    for (theta0, seed) in [(1.0, 1), (std::f64::consts::FRAC_PI_2, 2), (2.2, 3)] {
        let (data, knots) = drivetrain_data(theta0, 5.0, seed);
        let input = PiecewiseLinear {
            start: 0.0,
            spacing: 0.01,
            knots: &knots,
        };
        let mut est = drivetrain_estimator(0.0);
        for (t, y) in &data {
            est.observe(*t, *y, &input);
        }
        let e = est.estimate();
        let dist = paper_rest_angle();
        let (i_max, _) = est
            .weights()
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap();
        let peak = dist.to_physical(est.grid()[i_max]);
        let cell = dist.to_physical(est.grid()[1]) - dist.to_physical(est.grid()[0]);
        assert!(e.std < 0.05, "theta0 {theta0}: informative data, {e:?}");
        assert!(
            (peak - theta0).abs() < 3.0 * e.std + cell,
            "theta0 {theta0}: peak {peak}, {e:?}"
        );
        // Without a floor the posterior can be narrower than a grid cell: half a cell of slack.
        assert!(
            e.low99 - 0.5 * cell <= theta0 && theta0 <= e.high99 + 0.5 * cell,
            "theta0 {theta0}: {e:?}"
        );
        assert!(e.ess < 0.5 * 256.0, "{e:?}");
    }
}

#[test]
fn the_floor_keeps_the_posterior_wide_and_reset_restores_the_prior() {
    let (data, knots) = drivetrain_data(1.2, 5.0, 9);
    let input = PiecewiseLinear {
        start: 0.0,
        spacing: 0.01,
        knots: &knots,
    };
    let floor = 0.05;
    let mut est = drivetrain_estimator(floor);
    let prior = est.weights().to_vec();
    for (t, y) in &data {
        est.observe(*t, *y, &input);
        let e = est.estimate();
        assert!(e.std >= 0.95 * floor, "t {t}: {e:?}");
    }
    assert!((est.estimate().mean - 1.2).abs() < 0.1);
    est.reset();
    assert_eq!(est.weights(), &prior[..]);
    assert_eq!(est.updates(), 0);
    // The first measurement after a reset only starts the filters.
    assert!(!est.observe(0.0, data[0].1, &input));
    assert_eq!(est.weights(), &prior[..]);
}

#[test]
fn the_uniform_prior_has_the_prior_moments() {
    let est = drivetrain_estimator(0.0);
    let e = est.estimate();
    let d = paper_rest_angle();
    assert!((e.mean - d.mean()).abs() < 1e-12);
    assert!((e.std - d.variance().sqrt()).abs() < 1e-4);
    assert!((e.ess - 256.0).abs() < 1e-9);
    let (lo, hi) = (d.to_physical(-0.99), d.to_physical(0.99));
    assert!(
        (e.low99 - lo).abs() < 1e-9 && (e.high99 - hi).abs() < 1e-9,
        "{e:?}"
    );
}
