//! The eccentrically loaded drivetrain of section V, eqs (27)-(28).
//!
//! State `x = [theta, theta']`, control `u` the motor torque. Parameter vector, in the order of
//! [`PARAMETER_NAMES`]: inertia `J`, radius `r`, stiffness `k`, damping `b`, distance `l`,
//! rest angle `theta0`.
//!
//! Eq. (27a) as printed inverts the spring ratio, which makes the rest position unstable. The
//! spring torque here is derived from the potential `V = k/2 (s(theta) - s(theta0))^2` with the
//! spring length `s(theta) = sqrt(r^2 + l^2 - 2 r l cos theta)`, so `T_k = dV/dtheta`.

use super::real::{Params, Real};
use super::{Describe, Linearisation, Model, Parameter, Quantity};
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
const B: usize = DAMPING;
const L: usize = 4;
const THETA0: usize = REST_ANGLE;
/// Index of the rest angle `theta0` in the parameter vector ([`PARAMETER_NAMES`] order).
pub const REST_ANGLE: usize = 5;
/// Index of the damping `b` in the parameter vector.
pub const DAMPING: usize = 3;
/// Index of the inertia `J` in the parameter vector.
pub const INERTIA: usize = 0;
/// Derived constants that [`Model::prepare`] appends after the six parameters: the spring's rest
/// length `s(theta0)`, `r^2 + l^2`, `r l`, `1 / J`, `k / J`, `b / J` and `k s(theta0) / J`.
const REST_LENGTH: usize = 6;
const R2_PLUS_L2: usize = 7;
const RL: usize = 8;
const INV_J: usize = 9;
const K_OVER_J: usize = 10;
const B_OVER_J: usize = 11;
const K_S0_OVER_J: usize = 12;
const PREPARED_LEN: usize = 13;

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

/// The constants the equations use, read from a prepared parameter vector or derived from a
/// plain one.
struct Constants<T> {
    stiffness: T,
    damping: T,
    /// `r l`
    rl: T,
    /// `r^2 + l^2`
    r2_plus_l2: T,
    /// The spring's rest length `s(theta0)`.
    rest_length: T,
    /// `1 / J`
    inv_inertia: T,
    /// `k / J`, `b / J` and `k s(theta0) / J` ([`scaled_by_inertia`]).
    k_over_j: T,
    b_over_j: T,
    k_s0_over_j: T,
}

/// `k / J`, `b / J` and `k s(theta0) / J`: the gains of eq. (28)'s acceleration.
#[inline(always)]
fn scaled_by_inertia<T: Real>(stiffness: T, damping: T, rest_length: T, inv_j: T) -> [T; 3] {
    let k_over_j = stiffness * inv_j;
    [k_over_j, damping * inv_j, k_over_j * rest_length]
}

#[inline(always)]
fn constants<T: Real, P: Params<T> + ?Sized>(p: &P) -> Constants<T> {
    let (stiffness, damping) = (p.get(K), p.get(B));
    if p.len() >= PREPARED_LEN {
        return Constants {
            stiffness,
            damping,
            rl: p.get(RL),
            r2_plus_l2: p.get(R2_PLUS_L2),
            rest_length: p.get(REST_LENGTH),
            inv_inertia: p.get(INV_J),
            k_over_j: p.get(K_OVER_J),
            b_over_j: p.get(B_OVER_J),
            k_s0_over_j: p.get(K_S0_OVER_J),
        };
    }
    let (r, l) = (p.get(R), p.get(L));
    let (rl, r2_plus_l2) = (r * l, r * r + l * l);
    let rest_length = spring_length_squared(r2_plus_l2, rl, p.get(THETA0).sin_cos().1).sqrt();
    let inv_inertia = T::splat(1.0) / p.get(J);
    let [k_over_j, b_over_j, k_s0_over_j] =
        scaled_by_inertia(stiffness, damping, rest_length, inv_inertia);
    Constants {
        stiffness,
        damping,
        rl,
        r2_plus_l2,
        rest_length,
        inv_inertia,
        k_over_j,
        b_over_j,
        k_s0_over_j,
    }
}

/// eq. (27) geometry: the squared spring length `s(theta)^2 = r^2 + l^2 - 2 r l cos theta`.
#[inline(always)]
fn spring_length_squared<T: Real>(r2_plus_l2: T, rl: T, cos: T) -> T {
    (rl * -2.0).mul_add(cos, r2_plus_l2)
}

/// The spring geometry at one angle, which both torques of eq. (27) and their derivatives use.
struct Geometry<T> {
    cos: T,
    /// `r l sin(theta)`
    rl_sin: T,
    /// `s(theta) = sqrt(s^2)`
    s: T,
    /// `1 / s^2`
    inv_s2: T,
    /// `s(theta0) / s(theta)`
    ratio: T,
    /// `s'^2 = (r l sin(theta) / s)^2`
    lever2: T,
}

/// eq. (27)'s geometry. `1/s` is `sqrt(s^2) / s^2`: the square root and the division run side
/// by side, which shortens the integrator's dependency chain.
#[inline(always)]
fn geometry<T: Real>(trig: (T, T), c: &Constants<T>) -> Geometry<T> {
    let (sin, cos) = trig;
    let s2 = spring_length_squared(c.r2_plus_l2, c.rl, cos);
    let inv_s2 = T::splat(1.0) / s2;
    let s = s2.sqrt();
    let rl_sin = c.rl * sin;
    Geometry {
        cos,
        rl_sin,
        s,
        inv_s2,
        ratio: c.rest_length * (s * inv_s2),
        lever2: rl_sin * rl_sin * inv_s2,
    }
}

/// eq. (27a), the spring torque in its potential-derived form (27a as printed inverts the
/// ratio), `T_k = k (1 - s(theta0)/s(theta)) r l sin(theta)`, and eq. (27b), the damper torque
/// `T_b = b s'^2 theta'`.
#[inline(always)]
fn torques<T: Real>(g: &Geometry<T>, speed: T, c: &Constants<T>) -> (T, T) {
    let k_rl_sin = c.stiffness * g.rl_sin;
    (
        (-k_rl_sin).mul_add(g.ratio, k_rl_sin),
        c.damping * g.lever2 * speed,
    )
}

/// eq. (28), `theta'' = (u - T_k - T_b) / J`, grouped for a short dependency chain: with
/// `T_k = k r l sin (1 - s0 s / s^2)` and `T_b = b (r l sin)^2 theta' / s^2`,
/// `theta'' = (u - k r l sin) / J + (k s0 r l sin s - b (r l sin)^2 theta') / (J s^2)`. The
/// square root and the reciprocal of `s^2` run side by side and two multiply-adds follow,
/// where the plain form waits for both before four more operations: the integrator's stages
/// are a chain of these.
#[inline(always)]
fn acceleration<T: Real>(g: &Geometry<T>, speed: T, u: [f64; 1], c: &Constants<T>) -> T {
    let direct = (-c.k_over_j).mul_add(g.rl_sin, c.inv_inertia * u[0]);
    let spring_gain = c.k_s0_over_j * g.rl_sin;
    let damper_gain = c.b_over_j * (g.rl_sin * g.rl_sin);
    let over_s2 = spring_gain.mul_add(g.s, -(damper_gain * speed));
    g.inv_s2.mul_add(over_s2, direct)
}

/// eq. (28): `theta'' = (u - T_k - T_b) / J`, and its Jacobians; the one kernel of the
/// drivetrain, for scalars and lanes.
#[inline(always)]
fn linearisation<T: Real, P: Params<T> + ?Sized>(
    x: &[T; 2],
    trig: (T, T),
    u: [f64; 1],
    p: &P,
) -> Linearisation<2, T> {
    let c = constants(p);
    let speed = x[1];
    let g = geometry(trig, &c);
    // d/dtheta of (1 - s0/s) r l sin is s0 s'/s^2 r l sin = ratio s'^2, of r l sin it is r l cos;
    // d/dtheta of s'^2 is 2 (r l sin / s^2) (r l cos - s'^2).
    let rl_cos = c.rl * g.cos;
    let dspring = c.k_over_j
        * g.ratio
            .mul_add(g.lever2, (T::splat(1.0) - g.ratio) * rl_cos);
    let dlever2 = g.rl_sin * g.inv_s2 * (rl_cos - g.lever2) * 2.0;
    let ddamper = c.b_over_j * dlever2 * speed;
    let (zero, one) = (T::splat(0.0), T::splat(1.0));
    Linearisation {
        f: [speed, acceleration(&g, speed, u, &c)],
        dfdx: [
            [zero, one],
            [-(dspring + ddamper), -(c.b_over_j * g.lever2)],
        ],
        dfdu: [[zero], [c.inv_inertia]],
    }
}

/// eq. (28) without the Jacobians.
#[inline(always)]
fn rhs<T: Real, P: Params<T> + ?Sized>(x: &[T; 2], trig: (T, T), u: [f64; 1], p: &P) -> [T; 2] {
    let c = constants(p);
    [x[1], acceleration(&geometry(trig, &c), x[1], u, &c)]
}

impl Drivetrain {
    /// A drivetrain with the given nominal parameters.
    pub fn new(nominal: DrivetrainParams) -> Self {
        Self { nominal }
    }

    /// Spring torque `T_k(theta)`, eq. (27a) in its potential-derived form
    /// `k (1 - s(theta0)/s(theta)) r l sin(theta)`.
    pub fn spring_torque(theta: f64, p: &[f64]) -> f64 {
        let c = constants(p);
        torques(&geometry(theta.sin_cos(), &c), 0.0, &c).0
    }

    /// Damper torque `T_b(theta, theta')`, eq. (27b): `b (r l sin theta)^2 / s^2 theta'`.
    pub fn damper_torque(theta: f64, speed: f64, p: &[f64]) -> f64 {
        let c = constants(p);
        torques(&geometry(theta.sin_cos(), &c), speed, &c).1
    }

    /// The torque that holds the motion `(theta, theta', theta'')` exactly: eq. (28) solved for `u`
    /// (the computed-torque law).
    pub fn inverse_dynamics(theta: f64, speed: f64, accel: f64, p: &[f64]) -> f64 {
        let c = constants(p);
        let (spring, damper) = torques(&geometry(theta.sin_cos(), &c), speed, &c);
        p[J] * accel + spring + damper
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
    fn f(&self, x: &[f64; 2], u: [f64; 1], p: &[f64]) -> [f64; 2] {
        rhs(x, x[0].sin_cos(), u, p)
    }

    fn df_dx(&self, x: &[f64; 2], u: [f64; 1], p: &[f64]) -> [[f64; 2]; 2] {
        self.linearise(x, u, p).dfdx
    }

    fn df_du(&self, x: &[f64; 2], u: [f64; 1], p: &[f64]) -> [[f64; 1]; 2] {
        self.linearise(x, u, p).dfdu
    }

    fn linearise(&self, x: &[f64; 2], u: [f64; 1], p: &[f64]) -> Linearisation<2> {
        linearisation(x, x[0].sin_cos(), u, p)
    }

    #[inline(always)]
    fn rhs<T: Real, P: Params<T> + ?Sized>(&self, x: &[T; 2], u: [f64; 1], p: &P) -> [T; 2] {
        rhs(x, x[0].sin_cos(), u, p)
    }

    #[inline(always)]
    fn linearisation<T: Real, P: Params<T> + ?Sized>(
        &self,
        x: &[T; 2],
        u: [f64; 1],
        p: &P,
    ) -> Linearisation<2, T> {
        linearisation(x, x[0].sin_cos(), u, p)
    }

    /// `theta' = theta'`: the angle's derivative is the speed.
    const KINEMATIC: usize = 1;

    /// The angle's sine and cosine.
    type Memo<T: Real> = (T, T);

    #[inline(always)]
    fn memo<T: Real>(&self, x: &[T; 2]) -> (T, T) {
        x[0].sin_cos()
    }

    /// Rotated by the angle's change ([`Real::sin_cos_near`]).
    #[inline(always)]
    fn memo_at<T: Real>(&self, x: &[T; 2], memo: &(T, T), dx: &[T; 2]) -> (T, T) {
        x[0].sin_cos_near(*memo, dx[0])
    }

    #[inline(always)]
    fn rhs_memo<T: Real, P: Params<T> + ?Sized>(
        &self,
        x: &[T; 2],
        memo: &(T, T),
        u: [f64; 1],
        p: &P,
    ) -> [T; 2] {
        rhs(x, *memo, u, p)
    }

    #[inline(always)]
    fn linearisation_memo<T: Real, P: Params<T> + ?Sized>(
        &self,
        x: &[T; 2],
        memo: &(T, T),
        u: [f64; 1],
        p: &P,
    ) -> Linearisation<2, T> {
        linearisation(x, *memo, u, p)
    }

    fn prepare(&self, p: &mut Vec<f64>) {
        p.truncate(THETA0 + 1);
        let (r, l) = (p[R], p[L]);
        let (rl, r2_plus_l2) = (r * l, r * r + l * l);
        let rest_length = spring_length_squared(r2_plus_l2, rl, p[THETA0].cos()).sqrt();
        let inv_j = 1.0 / p[J];
        let scaled = scaled_by_inertia(p[K], p[B], rest_length, inv_j);
        p.extend([rest_length, r2_plus_l2, rl, inv_j]);
        p.extend(scaled);
        debug_assert_eq!(p.len(), PREPARED_LEN);
    }

    /// At rest at the rest angle (the paper's `h(omega)`).
    fn rest_state(&self, p: &[f64]) -> [f64; 2] {
        [p[THETA0], 0.0]
    }
}

/// The smallest positive value, for parameters that must be strictly positive.
const POSITIVE: f64 = f64::MIN_POSITIVE;

impl Describe<2> for Drivetrain {
    const NAME: &'static str = "drivetrain";
    const STATES: [Quantity; 2] = [
        Quantity {
            name: "angle",
            unit: "rad",
        },
        Quantity {
            name: "speed",
            unit: "rad/s",
        },
    ];
    const INPUTS: [Quantity; 1] = [Quantity {
        name: "torque",
        unit: "N m",
    }];
    /// Units as the paper's (normalised) example; ranges where eqs (27)-(28) are defined.
    const PARAMETERS: &'static [Parameter] = &[
        Parameter {
            name: "inertia",
            unit: "kg m^2",
            nominal: 1.0,
            min: POSITIVE,
            max: f64::INFINITY,
        },
        Parameter {
            name: "radius",
            unit: "m",
            nominal: 1.0,
            min: POSITIVE,
            max: f64::INFINITY,
        },
        Parameter {
            name: "stiffness",
            unit: "N/m",
            nominal: 1.0,
            min: 0.0,
            max: f64::INFINITY,
        },
        Parameter {
            name: "damping",
            unit: "N s/m",
            nominal: 0.5,
            min: 0.0,
            max: f64::INFINITY,
        },
        Parameter {
            name: "distance",
            unit: "m",
            nominal: 1.5,
            min: POSITIVE,
            max: f64::INFINITY,
        },
        Parameter {
            name: "rest_angle",
            unit: "rad",
            nominal: std::f64::consts::FRAC_PI_2,
            min: f64::NEG_INFINITY,
            max: f64::INFINITY,
        },
    ];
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

    /// The description lists the parameters in [`PARAMETER_NAMES`] order with the defaults of
    /// [`DrivetrainParams`].
    #[test]
    fn the_description_matches_the_parameter_vector() {
        let names: Vec<&str> = Drivetrain::PARAMETERS.iter().map(|p| p.name).collect();
        assert_eq!(names, PARAMETER_NAMES);
        let nominal: Vec<f64> = Drivetrain::PARAMETERS.iter().map(|p| p.nominal).collect();
        assert_eq!(nominal, DrivetrainParams::default().to_vec());
        assert_eq!(Drivetrain::state_index("speed"), Some(1));
        assert_eq!(Drivetrain::input_index("torque"), Some(0));
        assert!(!Drivetrain::PARAMETERS[3].accepts(-0.5));
    }

    #[test]
    fn spring_torque_is_the_derivative_of_the_potential() {
        let p = params(1.1);
        let potential = |t: f64| {
            let s = (3.25 - 3.0 * t.cos()).sqrt();
            let s0 = (3.25 - 3.0 * 1.1f64.cos()).sqrt();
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
            let lin = m.linearise(&x, [0.0], &p);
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
            let (jx, ju) = fd_jacobians(&m, &x, [u], &p);
            let lin = m.linearise(&x, [u], &p);
            assert_eq!(lin.f, m.f(&x, [u], &p));
            for i in 0..2 {
                assert!((lin.dfdu[i][0] - ju[i][0]).abs() < 1e-7);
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
        assert_eq!(prepared.len(), PREPARED_LEN);
        let x = [0.3, -0.8];
        assert_eq!(m.f(&x, [0.4], &raw), m.f(&x, [0.4], &prepared));
        assert_eq!(
            m.linearise(&x, [0.4], &raw),
            m.linearise(&x, [0.4], &prepared)
        );
        // Preparing twice is idempotent.
        m.prepare(&mut prepared);
        assert_eq!(prepared.len(), PREPARED_LEN);
    }

    /// The acceleration, grouped for a short dependency chain, is eq. (28) written with the two
    /// torques of eq. (27), to rounding, over angles around the circle, both signs of the speed
    /// and torque, and plain and prepared parameter vectors.
    #[test]
    fn the_grouped_acceleration_is_eq_28() {
        let m = Drivetrain::default();
        for theta0 in [0.6, PI / 2.0, 2.4] {
            let raw = params(theta0);
            let mut prepared = raw.clone();
            m.prepare(&mut prepared);
            for k in 0..200 {
                let (theta, speed, u) = (
                    -6.0 + 0.07 * k as f64,
                    3.0 * (0.3 * k as f64).sin(),
                    2.5 * (0.11 * k as f64).cos(),
                );
                let torques = Drivetrain::spring_torque(theta, &raw)
                    + Drivetrain::damper_torque(theta, speed, &raw);
                let plain = (u - torques) / raw[J];
                for p in [&raw, &prepared] {
                    let accel = m.f(&[theta, speed], [u], p)[1];
                    assert!(
                        (accel - plain).abs() <= 1e-14 * (1.0 + plain.abs()),
                        "theta {theta}, speed {speed}, u {u}: {accel} vs {plain}"
                    );
                }
            }
        }
    }

    #[test]
    fn inverse_dynamics_inverts_f() {
        let m = Drivetrain::default();
        let p = params(1.3);
        let x = [0.8, 0.4];
        let u = Drivetrain::inverse_dynamics(x[0], x[1], 0.25, &p);
        assert!((m.f(&x, [u], &p)[1] - 0.25).abs() < 1e-14);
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
                Lanes::new(std::array::from_fn(|l| {
                    -7.0 + 0.37 * (k * LANES + l) as f64
                })),
                Lanes::new(std::array::from_fn(|l| 2.0 * ((k + l) as f64).sin())),
            ];
            let u = [0.1 * k as f64 - 2.0];
            let (f, lin) = (m.rhs(&x, u, &pl), m.linearisation(&x, u, &pl));
            for l in 0..LANES {
                let xl = [x[0].lane(l), x[1].lane(l)];
                let (fs, ls) = (m.f(&xl, u, &ps[l]), m.linearise(&xl, u, &ps[l]));
                let lane = lin.point(l);
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * (1.0 + b.abs());
                for i in 0..2 {
                    assert!(
                        close(f[i].lane(l), fs[i]) && close(lane.f[i], ls.f[i]),
                        "f {k} {l} {i}"
                    );
                    assert!(close(lane.dfdu[i][0], ls.dfdu[i][0]));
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
