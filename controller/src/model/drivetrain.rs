//! The eccentrically loaded drivetrain of section V, eqs (27)-(28).
//!
//! State `x = [theta, theta']`, control `u` the motor torque. Parameter vector, in the order of
//! [`PARAMETER_NAMES`]: inertia `J`, radius `r`, stiffness `k`, damping `b`, distance `l`,
//! rest angle `theta0`.
//!
//! Eq. (27a) as printed inverts the spring ratio, which makes the rest position unstable. The
//! spring torque here is derived from the potential `V = k/2 (s(theta) - s(theta0))^2` with the
//! spring length `s(theta) = sqrt(r^2 + l^2 - 2 r l cos theta)`, so `T_k = dV/dtheta`.

use super::lanes::{Lanes, LinearisationLanes, ParamLanes};
use super::{Linearisation, Model};
use serde::{Deserialize, Serialize};

/// Names of the drivetrain parameters, in parameter-vector order (also the `[plant]` config keys).
pub const PARAMETER_NAMES: &[&str] = &[
    "inertia",
    "radius",
    "stiffness",
    "damping",
    "distance",
    "rest_angle",
];

const J: usize = 0;
const R: usize = 1;
const K: usize = 2;
const B: usize = 3;
const L: usize = 4;
const THETA0: usize = 5;

/// Physical parameters of the drivetrain; defaults are the paper's (section V).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DrivetrainParams {
    /// Flywheel inertia `J`.
    pub inertia: f64,
    /// Eccentric radius `r`.
    pub radius: f64,
    /// Spring stiffness `k`.
    pub stiffness: f64,
    /// Damper coefficient `b`.
    pub damping: f64,
    /// Distance `l` of the suspension point from the shaft centre.
    pub distance: f64,
    /// Rest angle `theta0` set by the spring's rest length.
    pub rest_angle: f64,
}

impl Default for DrivetrainParams {
    fn default() -> Self {
        Self {
            inertia: 1.0,
            radius: 1.0,
            stiffness: 1.0,
            damping: 0.5,
            distance: 1.5,
            rest_angle: std::f64::consts::FRAC_PI_2,
        }
    }
}

impl DrivetrainParams {
    /// The parameter vector in [`PARAMETER_NAMES`] order.
    pub fn to_vec(&self) -> Vec<f64> {
        vec![
            self.inertia,
            self.radius,
            self.stiffness,
            self.damping,
            self.distance,
            self.rest_angle,
        ]
    }
}

/// The drivetrain model. Parameters travel in the parameter vector so that any subset of them
/// can be uncertain; [`Drivetrain::nominal`] is the vector of the configured plant.
#[derive(Clone, Copy, Debug, Default)]
pub struct Drivetrain {
    /// Nominal parameters.
    pub nominal: DrivetrainParams,
}

/// Spring geometry at one angle: length `s`, lever `s' = ds/dtheta`, and `sin`, `cos`.
struct Geometry {
    s: f64,
    lever: f64,
    sin: f64,
    cos: f64,
    rl: f64,
}

#[inline]
fn spring_length(r: f64, l: f64, cos_theta: f64) -> f64 {
    (r * r + l * l - 2.0 * r * l * cos_theta).sqrt()
}

#[inline]
fn geometry(theta: f64, p: &[f64]) -> Geometry {
    let (sin, cos) = theta.sin_cos();
    let rl = p[R] * p[L];
    let s = spring_length(p[R], p[L], cos);
    Geometry {
        s,
        lever: rl * sin / s,
        sin,
        cos,
        rl,
    }
}

/// The spring's rest length `s(theta0)`: cached by [`Model::prepare`] after the six parameters.
#[inline]
fn rest_length(p: &[f64]) -> f64 {
    match p.get(THETA0 + 1) {
        Some(&s0) => s0,
        None => spring_length(p[R], p[L], p[THETA0].cos()),
    }
}

/// [`Geometry`] of a pack of lanes; the same formulas, so the same rounding except for the
/// vector `sin_cos`.
struct GeometryLanes {
    s: Lanes,
    lever: Lanes,
    sin: Lanes,
    cos: Lanes,
    rl: Lanes,
}

#[inline(always)]
fn geometry_lanes(theta: Lanes, p: &ParamLanes) -> GeometryLanes {
    let (sin, cos) = theta.sin_cos();
    let (r, l) = (p.get(R), p.get(L));
    let rl = r * l;
    let s = (r * r + l * l - 2.0 * r * l * cos).sqrt();
    GeometryLanes {
        s,
        lever: rl * sin / s,
        sin,
        cos,
        rl,
    }
}

/// [`rest_length`] of every lane: cached after the six parameters when prepared.
#[inline(always)]
fn rest_length_lanes(p: &ParamLanes) -> Lanes {
    if p.len() > THETA0 + 1 {
        p.get(THETA0 + 1)
    } else {
        Lanes(std::array::from_fn(|l| rest_length(p.lane(l))))
    }
}

impl Drivetrain {
    /// A drivetrain with the given nominal parameters.
    pub fn new(nominal: DrivetrainParams) -> Self {
        Self { nominal }
    }

    /// Spring torque `T_k(theta)`, eq. (27a) in its potential-derived form
    /// `k (1 - s(theta0)/s(theta)) r l sin(theta)`.
    pub fn spring_torque(theta: f64, p: &[f64]) -> f64 {
        let g = geometry(theta, p);
        p[K] * (1.0 - rest_length(p) / g.s) * g.rl * g.sin
    }

    /// Damper torque `T_b(theta, theta')`, eq. (27b): `b (r l sin theta)^2 / s^2 theta'`.
    pub fn damper_torque(theta: f64, speed: f64, p: &[f64]) -> f64 {
        let g = geometry(theta, p);
        p[B] * g.lever * g.lever * speed
    }

    /// The torque that holds the motion `(theta, theta', theta'')` exactly: eq. (28) solved for `u`
    /// (the computed-torque law).
    pub fn inverse_dynamics(theta: f64, speed: f64, accel: f64, p: &[f64]) -> f64 {
        let g = geometry(theta, p);
        let tk = p[K] * (1.0 - rest_length(p) / g.s) * g.rl * g.sin;
        let tb = p[B] * g.lever * g.lever * speed;
        p[J] * accel + tk + tb
    }
}

impl Model<2> for Drivetrain {
    fn parameter_names(&self) -> &'static [&'static str] {
        PARAMETER_NAMES
    }

    fn nominal_parameters(&self) -> Vec<f64> {
        self.nominal.to_vec()
    }

    /// eq. (28): `J theta'' + T_k(theta) + T_b(theta, theta') = u`.
    fn f(&self, x: &[f64; 2], u: f64, p: &[f64]) -> [f64; 2] {
        [
            x[1],
            (u - Self::inverse_dynamics(x[0], x[1], 0.0, p)) / p[J],
        ]
    }

    fn linearise(&self, x: &[f64; 2], u: f64, p: &[f64]) -> Linearisation<2> {
        let (theta, speed) = (x[0], x[1]);
        let g = geometry(theta, p);
        let s0 = rest_length(p);
        let (k, b, inv_j) = (p[K], p[B], 1.0 / p[J]);
        let ratio = s0 / g.s;
        let tk = k * (1.0 - ratio) * g.rl * g.sin;
        let lever2 = g.lever * g.lever;
        let tb = b * lever2 * speed;
        // d/dtheta of (1 - s0/s) is s0 s' / s^2; of s'^2 is 2 s' (r l cos - s'^2) / s.
        let dtk = k * (ratio * g.lever / g.s * g.rl * g.sin + (1.0 - ratio) * g.rl * g.cos);
        let dlever2 = 2.0 * g.lever * (g.rl * g.cos - lever2) / g.s;
        let dtb_dtheta = b * dlever2 * speed;
        Linearisation {
            f: [speed, (u - tk - tb) * inv_j],
            dfdx: [
                [0.0, 1.0],
                [-(dtk + dtb_dtheta) * inv_j, -b * lever2 * inv_j],
            ],
            dfdu: [0.0, inv_j],
        }
    }

    /// [`Model::f`] on lanes, term by term as the scalar version.
    fn f_lanes(&self, x: &[Lanes; 2], u: f64, p: &ParamLanes) -> [Lanes; 2] {
        let (theta, speed) = (x[0], x[1]);
        let g = geometry_lanes(theta, p);
        let tk = p.get(K) * (1.0 - rest_length_lanes(p) / g.s) * g.rl * g.sin;
        let tb = p.get(B) * g.lever * g.lever * speed;
        [speed, (u - (tk + tb)) / p.get(J)]
    }

    /// [`Model::linearise`] on lanes, term by term as the scalar version.
    fn linearise_lanes(&self, x: &[Lanes; 2], u: f64, p: &ParamLanes) -> LinearisationLanes<2> {
        let (theta, speed) = (x[0], x[1]);
        let g = geometry_lanes(theta, p);
        let s0 = rest_length_lanes(p);
        let (k, b, inv_j) = (p.get(K), p.get(B), 1.0 / p.get(J));
        let ratio = s0 / g.s;
        let tk = k * (1.0 - ratio) * g.rl * g.sin;
        let lever2 = g.lever * g.lever;
        let tb = b * lever2 * speed;
        let dtk = k * (ratio * g.lever / g.s * g.rl * g.sin + (1.0 - ratio) * g.rl * g.cos);
        let dlever2 = 2.0 * g.lever * (g.rl * g.cos - lever2) / g.s;
        let dtb_dtheta = b * dlever2 * speed;
        let (zero, one) = (Lanes::splat(0.0), Lanes::splat(1.0));
        LinearisationLanes {
            f: [speed, (u - tk - tb) * inv_j],
            dfdx: [
                [zero, one],
                [-(dtk + dtb_dtheta) * inv_j, -b * lever2 * inv_j],
            ],
            dfdu: [zero, inv_j],
        }
    }

    fn df_dx(&self, x: &[f64; 2], u: f64, p: &[f64]) -> [[f64; 2]; 2] {
        self.linearise(x, u, p).dfdx
    }

    fn df_du(&self, _x: &[f64; 2], _u: f64, p: &[f64]) -> [f64; 2] {
        [0.0, 1.0 / p[J]]
    }

    fn prepare(&self, p: &mut Vec<f64>) {
        p.truncate(THETA0 + 1);
        p.push(spring_length(p[R], p[L], p[THETA0].cos()));
    }

    /// At rest at the rest angle (the paper's `h(omega)`).
    fn rest_state(&self, p: &[f64]) -> [f64; 2] {
        [p[THETA0], 0.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::testing::fd_jacobians;
    use std::f64::consts::PI;

    fn params(theta0: f64) -> Vec<f64> {
        DrivetrainParams {
            rest_angle: theta0,
            ..Default::default()
        }
        .to_vec()
    }

    #[test]
    fn spring_torque_is_the_derivative_of_the_potential() {
        let p = params(1.1);
        let potential = |t: f64| {
            let s = spring_length(1.0, 1.5, t.cos());
            let s0 = spring_length(1.0, 1.5, 1.1f64.cos());
            0.5 * (s - s0).powi(2)
        };
        for theta in [-2.0, 0.3, 1.1, 2.5, 4.0] {
            let h = 1e-5;
            let fd = (potential(theta + h) - potential(theta - h)) / (2.0 * h);
            assert!((Drivetrain::spring_torque(theta, &p) - fd).abs() < 1e-8);
        }
    }

    #[test]
    fn rest_position_is_a_stable_equilibrium() {
        let m = Drivetrain::default();
        for theta0 in [PI / 4.0, PI / 2.0, 3.0 * PI / 4.0] {
            let p = params(theta0);
            let x = m.rest_state(&p);
            let lin = m.linearise(&x, 0.0, &p);
            assert!(lin.f[0].abs() < 1e-14 && lin.f[1].abs() < 1e-14);
            // Restoring stiffness: d(theta'')/d(theta) < 0.
            assert!(lin.dfdx[1][0] < 0.0, "theta0 = {theta0}");
        }
    }

    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let m = Drivetrain::default();
        let p = params(2.0);
        for (theta, speed, u) in [(0.4, 0.7, 0.3), (1.9, -1.2, 1.0), (5.0, 3.0, -2.0)] {
            let x = [theta, speed];
            let (jx, ju) = fd_jacobians(&m, &x, u, &p);
            let lin = m.linearise(&x, u, &p);
            assert_eq!(lin.f, m.f(&x, u, &p));
            for i in 0..2 {
                assert!((lin.dfdu[i] - ju[i]).abs() < 1e-7);
                for j in 0..2 {
                    assert!(
                        (lin.dfdx[i][j] - jx[i][j]).abs() < 1e-6,
                        "dfdx[{i}][{j}] = {} vs fd {}",
                        lin.dfdx[i][j],
                        jx[i][j]
                    );
                }
            }
        }
    }

    #[test]
    fn prepared_parameters_change_nothing() {
        let m = Drivetrain::default();
        let raw = params(2.1);
        let mut prepared = raw.clone();
        m.prepare(&mut prepared);
        assert_eq!(prepared.len(), 7);
        let x = [0.3, -0.8];
        assert_eq!(m.f(&x, 0.4, &raw), m.f(&x, 0.4, &prepared));
        assert_eq!(m.linearise(&x, 0.4, &raw), m.linearise(&x, 0.4, &prepared));
        // Preparing twice is idempotent.
        m.prepare(&mut prepared);
        assert_eq!(prepared.len(), 7);
    }

    #[test]
    fn inverse_dynamics_inverts_f() {
        let m = Drivetrain::default();
        let p = params(1.3);
        let x = [0.8, 0.4];
        let u = Drivetrain::inverse_dynamics(x[0], x[1], 0.25, &p);
        assert!((m.f(&x, u, &p)[1] - 0.25).abs() < 1e-14);
    }

    /// The lane kernels are the scalar equations four nodes at a time: each lane agrees with the
    /// scalar model at that lane's state and parameters (to the vector sin/cos's 2 ulp).
    #[test]
    fn lane_kernels_match_the_scalar_model() {
        use crate::model::lanes::{Lanes, ParamLanes, LANES};
        let m = Drivetrain::default();
        let ps: Vec<Vec<f64>> = (0..LANES).map(|l| params(0.8 + 0.4 * l as f64)).collect();
        let pl = ParamLanes::new(&ps);
        for k in 0..50 {
            let x = [
                Lanes(std::array::from_fn(|l| {
                    -7.0 + 0.37 * (k * LANES + l) as f64
                })),
                Lanes(std::array::from_fn(|l| 2.0 * ((k + l) as f64).sin())),
            ];
            let u = 0.1 * k as f64 - 2.0;
            let (f, lin) = (m.f_lanes(&x, u, &pl), m.linearise_lanes(&x, u, &pl));
            for l in 0..LANES {
                let xl = [x[0].0[l], x[1].0[l]];
                let (fs, ls) = (m.f(&xl, u, &ps[l]), m.linearise(&xl, u, &ps[l]));
                let lane = lin.lane(l);
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * (1.0 + b.abs());
                for i in 0..2 {
                    assert!(
                        close(f[i].0[l], fs[i]) && close(lane.f[i], ls.f[i]),
                        "f {k} {l} {i}"
                    );
                    assert!(close(lane.dfdu[i], ls.dfdu[i]));
                    for j in 0..2 {
                        assert!(
                            close(lane.dfdx[i][j], ls.dfdx[i][j]),
                            "dfdx {k} {l} {i} {j}"
                        );
                    }
                }
            }
        }
    }
}
