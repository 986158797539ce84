//! do-mpc's continuous stirred-tank reactor (`examples/CSTR`): the Van de Vusse reactions
//! `A -> B -> C` and `2 A -> D` in a jacketed tank, with two uncertain rate factors.
//!
//! State `x = [C_a, C_b, T_R, T_K]` (concentrations of A and B in mol/l, reactor and jacket
//! temperatures in degC), input `u = [F, Q_dot]` (feed rate in 1/h, heat supplied to the
//! jacket in kJ/h, negative when cooling); time in hours. All values are do-mpc's.
//!
//! Parameter vector, in the order of [`PARAMETER_NAMES`] (the `[plant]` keys): `alpha`, `beta`
//! (do-mpc's uncertain parameters, nominal 1), then every physical constant, so that any of
//! them can be configured or uncertain: `k0_ab`, `k0_bc`, `k0_ad`, `e_a_ab`, `e_a_bc`, `e_a_ad`,
//! `delta_h_ab`, `delta_h_bc`, `delta_h_ad`, `rho`, `cp`, `cp_k`, `a_r`, `v_r`, `m_k`, `t_in`,
//! `k_w`, `c_a0` (indices 0 to 19).
//!
//! [`Model::prepare`] appends eight derived constants (indices 20 to 27): `beta k0_ab`,
//! `alpha E_A_ad`, the three heats of reaction over `-rho Cp`, `K_w A_R / (rho Cp V_R)`,
//! `1 / (m_k Cp_k)` and `K_w A_R / (m_k Cp_k)`. Every method also accepts the plain 20-entry
//! vector and derives them on the fly, with the same operations (so bit for bit the same).
//!
//! The equations, with `T = T_R + 273.15` ([`rates`], [`right_hand_side`]):
//!
//! ```text
//! K1 = beta k0_ab exp(-E_A_ab / T)
//! K2 = k0_bc exp(-E_A_bc / T)
//! K3 = k0_ad exp(-alpha E_A_ad / T)
//! C_a' = F (C_A0 - C_a) - K1 C_a - K3 C_a^2
//! C_b' = -F C_b + K1 C_a - K2 C_b
//! T_R' = (K1 C_a dH_ab + K2 C_b dH_bc + K3 C_a^2 dH_ad) / (-rho Cp) + F (T_in - T_R)
//!        + K_w A_R (T_K - T_R) / (rho Cp V_R)
//! T_K' = (Q_dot + K_w A_R (T_R - T_K)) / (m_k Cp_k)
//! ```

use super::real::{Params, Real};
use super::{Describe, Linearisation, Model, Parameter, Quantity};
use serde::{Deserialize, Serialize};

/// Names of the CSTR parameters, in parameter-vector order (also the `[plant]` config keys).
pub const PARAMETER_NAMES: &[&str] = &[
    "alpha",
    "beta",
    "k0_ab",
    "k0_bc",
    "k0_ad",
    "e_a_ab",
    "e_a_bc",
    "e_a_ad",
    "delta_h_ab",
    "delta_h_bc",
    "delta_h_ad",
    "rho",
    "cp",
    "cp_k",
    "a_r",
    "v_r",
    "m_k",
    "t_in",
    "k_w",
    "c_a0",
];

const ALPHA: usize = 0;
const BETA: usize = 1;
const K0_AB: usize = 2;
const K0_BC: usize = 3;
const K0_AD: usize = 4;
const E_A_AB: usize = 5;
const E_A_BC: usize = 6;
const E_A_AD: usize = 7;
const DELTA_H_AB: usize = 8;
const DELTA_H_BC: usize = 9;
const DELTA_H_AD: usize = 10;
const RHO: usize = 11;
const CP: usize = 12;
const CP_K: usize = 13;
const A_R: usize = 14;
const V_R: usize = 15;
const M_K: usize = 16;
const T_IN: usize = 17;
const K_W: usize = 18;
const C_A0: usize = 19;
/// Length of the plain parameter vector.
const RAW_LEN: usize = 20;
/// Derived constants that [`Model::prepare`] appends after the twenty parameters, in
/// [`derived`]'s order: `beta k0_ab`, `alpha E_A_ad`, `dH_ab / (-rho Cp)`, `dH_bc / (-rho Cp)`,
/// `dH_ad / (-rho Cp)`, `K_w A_R / (rho Cp V_R)`, `1 / (m_k Cp_k)`, `K_w A_R / (m_k Cp_k)`.
const DERIVED: usize = RAW_LEN;
const PREPARED_LEN: usize = DERIVED + 8;

/// Kelvin at 0 degC: do-mpc's `T_R + 273.15`.
const ZERO_CELSIUS: f64 = 273.15;

/// Physical parameters of the CSTR; defaults are do-mpc's (`examples/CSTR/template_model.py`).
/// Time is in hours.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CstrParams {
    /// Factor on the activation energy of `A -> D` (`K3`), uncertain in do-mpc; nominal 1.
    pub alpha: f64,
    /// Factor on the rate of `A -> B` (`K1`), uncertain in do-mpc; nominal 1.
    pub beta: f64,
    /// Collision factor of `A -> B` (1/h).
    pub k0_ab: f64,
    /// Collision factor of `B -> C` (1/h).
    pub k0_bc: f64,
    /// Collision factor of `2 A -> D` (l/(mol h)).
    pub k0_ad: f64,
    /// Activation energy over the gas constant of `A -> B` (K).
    pub e_a_ab: f64,
    /// Activation energy over the gas constant of `B -> C` (K).
    pub e_a_bc: f64,
    /// Activation energy over the gas constant of `2 A -> D` (K).
    pub e_a_ad: f64,
    /// Reaction enthalpy of `A -> B` (kJ/mol).
    pub delta_h_ab: f64,
    /// Reaction enthalpy of `B -> C` (kJ/mol).
    pub delta_h_bc: f64,
    /// Reaction enthalpy of `2 A -> D` (kJ/mol).
    pub delta_h_ad: f64,
    /// Density of the reactor contents (kg/l).
    pub rho: f64,
    /// Heat capacity of the reactor contents (kJ/(kg K)).
    pub cp: f64,
    /// Heat capacity of the coolant (kJ/(kg K)).
    pub cp_k: f64,
    /// Area of the jacket's heat exchange (m^2).
    pub a_r: f64,
    /// Reactor volume (l).
    pub v_r: f64,
    /// Coolant mass (kg).
    pub m_k: f64,
    /// Feed temperature (degC).
    pub t_in: f64,
    /// Heat transfer coefficient of the jacket (kJ/(h m^2 K)).
    pub k_w: f64,
    /// Feed concentration of A (mol/l).
    pub c_a0: f64,
}

impl Default for CstrParams {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 1.0,
            k0_ab: 1.287e12,
            k0_bc: 1.287e12,
            k0_ad: 9.043e9,
            e_a_ab: 9758.3,
            e_a_bc: 9758.3,
            e_a_ad: 8560.0,
            delta_h_ab: 4.2,
            delta_h_bc: -11.0,
            delta_h_ad: -41.85,
            rho: 0.9342,
            cp: 3.01,
            cp_k: 2.0,
            a_r: 0.215,
            v_r: 10.01,
            m_k: 5.0,
            t_in: 130.0,
            k_w: 4032.0,
            c_a0: 5.1,
        }
    }
}

impl CstrParams {
    /// The parameter vector in [`PARAMETER_NAMES`] order.
    pub fn to_vec(&self) -> Vec<f64> {
        vec![
            self.alpha,
            self.beta,
            self.k0_ab,
            self.k0_bc,
            self.k0_ad,
            self.e_a_ab,
            self.e_a_bc,
            self.e_a_ad,
            self.delta_h_ab,
            self.delta_h_bc,
            self.delta_h_ad,
            self.rho,
            self.cp,
            self.cp_k,
            self.a_r,
            self.v_r,
            self.m_k,
            self.t_in,
            self.k_w,
            self.c_a0,
        ]
    }
}

/// do-mpc's CSTR (`examples/CSTR`). Parameters travel in the parameter vector so that any
/// subset of them can be uncertain; [`Cstr::nominal`] is the vector of the configured plant.
#[derive(Clone, Copy, Debug, Default)]
pub struct Cstr {
    /// Nominal parameters.
    pub nominal: CstrParams,
}

impl Cstr {
    /// do-mpc's initial state `x0 = [C_a, C_b, T_R, T_K] = [0.8, 0.5, 134.14, 130.0]`, which
    /// [`Model::rest_state`] returns.
    pub const INITIAL_STATE: [f64; 4] = [0.8, 0.5, 134.14, 130.0];

    /// A CSTR with the given nominal parameters.
    pub fn new(nominal: CstrParams) -> Self {
        Self { nominal }
    }
}

/// The constants the equations use, read from a prepared parameter vector or derived from a
/// plain one.
struct Constants<T> {
    /// `beta k0_ab`
    k1_factor: T,
    k0_bc: T,
    k0_ad: T,
    e_a_ab: T,
    e_a_bc: T,
    /// `alpha E_A_ad`
    e_a_ad_alpha: T,
    c_a0: T,
    t_in: T,
    /// `dH_ab / (-rho Cp)`, `dH_bc / (-rho Cp)`, `dH_ad / (-rho Cp)`: the reactor's heating per
    /// reacted concentration (K l/mol).
    heat_ab: T,
    heat_bc: T,
    heat_ad: T,
    /// `K_w A_R / (rho Cp V_R)` (1/h): the jacket's exchange as seen by the reactor.
    exchange_reactor: T,
    /// `1 / (m_k Cp_k)` (K/kJ)
    inv_jacket_capacity: T,
    /// `K_w A_R / (m_k Cp_k)` (1/h): the exchange as seen by the jacket.
    exchange_jacket: T,
}

/// The derived constants of a parameter vector (entry `k` is `raw(k)`), in the order that
/// [`Model::prepare`] appends them. One function for both, so that a prepared vector changes
/// nothing bit for bit.
#[inline(always)]
fn derived<T: Real>(raw: impl Fn(usize) -> T) -> [T; PREPARED_LEN - DERIVED] {
    let minus_rho_cp = -(raw(RHO) * raw(CP));
    let k_w_a_r = raw(K_W) * raw(A_R);
    let jacket_capacity = raw(M_K) * raw(CP_K);
    [
        raw(BETA) * raw(K0_AB),
        raw(ALPHA) * raw(E_A_AD),
        raw(DELTA_H_AB) / minus_rho_cp,
        raw(DELTA_H_BC) / minus_rho_cp,
        raw(DELTA_H_AD) / minus_rho_cp,
        k_w_a_r / (-minus_rho_cp * raw(V_R)),
        T::splat(1.0) / jacket_capacity,
        k_w_a_r / jacket_capacity,
    ]
}

#[inline(always)]
fn constants<T: Real, P: Params<T> + ?Sized>(p: &P) -> Constants<T> {
    let d = if p.len() >= PREPARED_LEN {
        super::lanes::build(|k| p.get(DERIVED + k))
    } else {
        derived(|k| p.get(k))
    };
    Constants {
        k1_factor: d[0],
        k0_bc: p.get(K0_BC),
        k0_ad: p.get(K0_AD),
        e_a_ab: p.get(E_A_AB),
        e_a_bc: p.get(E_A_BC),
        e_a_ad_alpha: d[1],
        c_a0: p.get(C_A0),
        t_in: p.get(T_IN),
        heat_ab: d[2],
        heat_bc: d[3],
        heat_ad: d[4],
        exchange_reactor: d[5],
        inv_jacket_capacity: d[6],
        exchange_jacket: d[7],
    }
}

/// The Arrhenius rates of do-mpc's CSTR (`examples/CSTR`) at the reactor temperature `T_R`:
/// `K1 = beta k0_ab exp(-E_A_ab / T)`, `K2 = k0_bc exp(-E_A_bc / T)`,
/// `K3 = k0_ad exp(-alpha E_A_ad / T)` with `T = T_R + 273.15`.
#[derive(Clone, Copy)]
struct Rates<T> {
    k1: T,
    k2: T,
    k3: T,
}

/// [`Rates`] at `T_R`, and `1 / T^2` (for their derivatives `dK_i/dT_R = K_i E_i / T^2`).
#[inline(always)]
fn rates<T: Real>(t_r: T, c: &Constants<T>) -> (Rates<T>, T) {
    let inv_t = T::splat(1.0) / (t_r + ZERO_CELSIUS);
    let rates = Rates {
        k1: c.k1_factor * (-(c.e_a_ab * inv_t)).exp(),
        k2: c.k0_bc * (-(c.e_a_bc * inv_t)).exp(),
        k3: c.k0_ad * (-(c.e_a_ad_alpha * inv_t)).exp(),
    };
    (rates, inv_t * inv_t)
}

/// The reaction terms of do-mpc's CSTR (`examples/CSTR`): `K1 C_a`, `K2 C_b`, `K3 C_a^2`.
#[inline(always)]
fn reactions<T: Real>(x: &[T; 4], k: &Rates<T>) -> [T; 3] {
    let c_a = x[0];
    [k.k1 * c_a, k.k2 * x[1], k.k3 * (c_a * c_a)]
}

/// The right-hand side of do-mpc's CSTR (`examples/CSTR`, `template_model.py`):
/// `C_a' = F (C_A0 - C_a) - K1 C_a - K3 C_a^2`, `C_b' = -F C_b + K1 C_a - K2 C_b`,
/// `T_R' = (K1 C_a dH_ab + K2 C_b dH_bc + K3 C_a^2 dH_ad) / (-rho Cp) + F (T_in - T_R)
/// + K_w A_R (T_K - T_R) / (rho Cp V_R)` and `T_K' = (Q_dot + K_w A_R (T_R - T_K)) / (m_k Cp_k)`.
#[inline(always)]
fn right_hand_side<T: Real>(x: &[T; 4], u: [f64; 2], c: &Constants<T>, k: &Rates<T>) -> [T; 4] {
    let [c_a, c_b, t_r, t_k] = *x;
    let [feed, q_dot] = u;
    let [r1, r2, r3] = reactions(x, k);
    let heat = c.heat_ab * r1 + c.heat_bc * r2 + c.heat_ad * r3;
    [
        (c.c_a0 - c_a) * feed - r1 - r3,
        r1 - r2 - c_b * feed,
        heat + (c.t_in - t_r) * feed + c.exchange_reactor * (t_k - t_r),
        c.inv_jacket_capacity * q_dot + c.exchange_jacket * (t_r - t_k),
    ]
}

/// do-mpc's CSTR (`examples/CSTR`): [`right_hand_side`] and its Jacobians; the one kernel of
/// the CSTR, for scalars and lanes. The rates depend on the state through `T_R` only:
/// `dK_i/dT_R = K_i E_i / T^2` (with `E_3 = alpha E_A_ad`).
#[inline(always)]
fn linearisation<T: Real, P: Params<T> + ?Sized>(
    x: &[T; 4],
    u: [f64; 2],
    p: &P,
) -> Linearisation<4, T, 2> {
    let c = constants(p);
    let (k, inv_t2) = rates(x[2], &c);
    let [c_a, c_b, t_r, _] = *x;
    let feed = u[0];
    // d/dT_R of K1 C_a, K2 C_b and K3 C_a^2.
    let dr1 = k.k1 * (c.e_a_ab * inv_t2) * c_a;
    let dr2 = k.k2 * (c.e_a_bc * inv_t2) * c_b;
    let dr3 = k.k3 * (c.e_a_ad_alpha * inv_t2) * (c_a * c_a);
    // d/dC_a of K3 C_a^2.
    let dr3_dca = k.k3 * c_a * 2.0;
    let (zero, minus_feed) = (T::splat(0.0), T::splat(-feed));
    let heat_dt = c.heat_ab * dr1 + c.heat_bc * dr2 + c.heat_ad * dr3;
    Linearisation {
        f: right_hand_side(x, u, &c, &k),
        dfdx: [
            [minus_feed - k.k1 - dr3_dca, zero, -(dr1 + dr3), zero],
            [k.k1, minus_feed - k.k2, dr1 - dr2, zero],
            [
                c.heat_ab * k.k1 + c.heat_ad * dr3_dca,
                c.heat_bc * k.k2,
                heat_dt + minus_feed - c.exchange_reactor,
                c.exchange_reactor,
            ],
            [zero, zero, c.exchange_jacket, -c.exchange_jacket],
        ],
        dfdu: [
            [c.c_a0 - c_a, zero],
            [-c_b, zero],
            [c.t_in - t_r, zero],
            [zero, c.inv_jacket_capacity],
        ],
    }
}

/// do-mpc's CSTR (`examples/CSTR`): [`right_hand_side`] without the Jacobians.
#[inline(always)]
fn rhs<T: Real, P: Params<T> + ?Sized>(x: &[T; 4], u: [f64; 2], p: &P) -> [T; 4] {
    let c = constants(p);
    let (k, _) = rates(x[2], &c);
    right_hand_side(x, u, &c, &k)
}

impl Model<4, 2> for Cstr {
    fn parameter_names(&self) -> &'static [&'static str] {
        PARAMETER_NAMES
    }

    fn nominal_parameters(&self) -> Vec<f64> {
        self.nominal.to_vec()
    }

    /// do-mpc's CSTR (`examples/CSTR`): the equations of the module docs.
    fn f(&self, x: &[f64; 4], u: [f64; 2], p: &[f64]) -> [f64; 4] {
        rhs(x, u, p)
    }

    fn df_dx(&self, x: &[f64; 4], u: [f64; 2], p: &[f64]) -> [[f64; 4]; 4] {
        self.linearise(x, u, p).dfdx
    }

    fn df_du(&self, x: &[f64; 4], u: [f64; 2], p: &[f64]) -> [[f64; 2]; 4] {
        self.linearise(x, u, p).dfdu
    }

    fn linearise(&self, x: &[f64; 4], u: [f64; 2], p: &[f64]) -> Linearisation<4, f64, 2> {
        linearisation(x, u, p)
    }

    #[inline(always)]
    fn rhs<T: Real, P: Params<T> + ?Sized>(&self, x: &[T; 4], u: [f64; 2], p: &P) -> [T; 4] {
        rhs(x, u, p)
    }

    #[inline(always)]
    fn linearisation<T: Real, P: Params<T> + ?Sized>(
        &self,
        x: &[T; 4],
        u: [f64; 2],
        p: &P,
    ) -> Linearisation<4, T, 2> {
        linearisation(x, u, p)
    }

    /// No state is the derivative of another.
    const KINEMATIC: usize = 0;

    /// Nothing to carry between stages: the rates' exponentials depend on `T_R` nonlinearly.
    type Memo<T: Real> = ();

    fn prepare(&self, p: &mut Vec<f64>) {
        p.truncate(RAW_LEN);
        let d = derived(|k| p[k]);
        p.extend(d);
        debug_assert_eq!(p.len(), PREPARED_LEN);
    }

    /// do-mpc's initial state [`Cstr::INITIAL_STATE`] for every `p`. The CSTR has no
    /// input-free rest state (without feed and cooling the reactions run the tank down to
    /// pure products); do-mpc's example starts here, near its steady operation.
    fn rest_state(&self, _p: &[f64]) -> [f64; 4] {
        Self::INITIAL_STATE
    }
}

/// The smallest positive value, for parameters that must be strictly positive.
const POSITIVE: f64 = f64::MIN_POSITIVE;

/// A strictly positive parameter.
const fn positive(name: &'static str, unit: &'static str, nominal: f64) -> Parameter {
    Parameter {
        name,
        unit,
        nominal,
        min: POSITIVE,
        max: f64::INFINITY,
    }
}

/// A parameter of either sign.
const fn any_sign(name: &'static str, unit: &'static str, nominal: f64) -> Parameter {
    Parameter {
        name,
        unit,
        nominal,
        min: f64::NEG_INFINITY,
        max: f64::INFINITY,
    }
}

impl Describe<4, 2> for Cstr {
    const NAME: &'static str = "cstr";
    const TIME_UNIT: &'static str = "h";
    const STATES: [Quantity; 4] = [
        Quantity {
            name: "C_a",
            unit: "mol/l",
        },
        Quantity {
            name: "C_b",
            unit: "mol/l",
        },
        Quantity {
            name: "T_R",
            unit: "degC",
        },
        Quantity {
            name: "T_K",
            unit: "degC",
        },
    ];
    const INPUTS: [Quantity; 2] = [
        Quantity {
            name: "F",
            unit: "1/h",
        },
        Quantity {
            name: "Q_dot",
            unit: "kJ/h",
        },
    ];
    /// do-mpc's values and units. `alpha` and `beta` are factors in `(0, 10]`; the reaction
    /// enthalpies may have either sign; the feed temperature is above absolute zero; every
    /// other constant is strictly positive.
    const PARAMETERS: &'static [Parameter] = &[
        Parameter {
            name: "alpha",
            unit: "1",
            nominal: 1.0,
            min: POSITIVE,
            max: 10.0,
        },
        Parameter {
            name: "beta",
            unit: "1",
            nominal: 1.0,
            min: POSITIVE,
            max: 10.0,
        },
        positive("k0_ab", "1/h", 1.287e12),
        positive("k0_bc", "1/h", 1.287e12),
        positive("k0_ad", "l/(mol h)", 9.043e9),
        positive("e_a_ab", "K", 9758.3),
        positive("e_a_bc", "K", 9758.3),
        positive("e_a_ad", "K", 8560.0),
        any_sign("delta_h_ab", "kJ/mol", 4.2),
        any_sign("delta_h_bc", "kJ/mol", -11.0),
        any_sign("delta_h_ad", "kJ/mol", -41.85),
        positive("rho", "kg/l", 0.9342),
        positive("cp", "kJ/(kg K)", 3.01),
        positive("cp_k", "kJ/(kg K)", 2.0),
        positive("a_r", "m^2", 0.215),
        positive("v_r", "l", 10.01),
        positive("m_k", "kg", 5.0),
        Parameter {
            name: "t_in",
            unit: "degC",
            nominal: 130.0,
            min: -ZERO_CELSIUS,
            max: f64::INFINITY,
        },
        positive("k_w", "kJ/(h m^2 K)", 4032.0),
        positive("c_a0", "mol/l", 5.1),
    ];
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::lanes::{Lanes, ParamLanes, LANES};
    use crate::model::testing::fd_jacobians;
    use crate::model::{Pair, PairParams};
    use crate::propagate::rk4_step;
    use rand::{Rng, SeedableRng};

    const X0: [f64; 4] = Cstr::INITIAL_STATE;
    /// The kind of steady inputs do-mpc's closed loop settles to, and a second, hotter pair.
    const U_STEADY: [f64; 2] = [18.83, -4495.7];
    const U_OTHER: [f64; 2] = [60.0, -1200.0];

    fn params(alpha: f64, beta: f64) -> Vec<f64> {
        CstrParams {
            alpha,
            beta,
            ..Default::default()
        }
        .to_vec()
    }

    fn prepared(mut p: Vec<f64>) -> Vec<f64> {
        Cstr::default().prepare(&mut p);
        p
    }

    /// The nominal value and the alpha/beta corners of do-mpc's robust example and wider ones.
    const CORNERS: [(f64, f64); 9] = [
        (1.0, 1.0),
        (0.95, 0.9),
        (0.95, 1.1),
        (1.05, 0.9),
        (1.05, 1.1),
        (0.9, 0.9),
        (0.9, 1.1),
        (1.1, 0.9),
        (1.1, 1.1),
    ];

    /// States and inputs in the operating range: `C_a, C_b` in [0.1, 2], `T_R, T_K` in
    /// [50, 140], `F` in [5, 100], `Q_dot` in [-8500, 0]; do-mpc's `x0` first.
    fn operating_points(n: usize, seed: u64) -> Vec<([f64; 4], [f64; 2])> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut points = vec![
            (X0, U_STEADY),
            (X0, U_OTHER),
            ([2.0, 0.1, 140.0, 50.0], [5.0, 0.0]),
        ];
        points.extend((0..n).map(|_| {
            (
                [
                    rng.random_range(0.1..2.0),
                    rng.random_range(0.1..2.0),
                    rng.random_range(50.0..140.0),
                    rng.random_range(50.0..140.0),
                ],
                [rng.random_range(5.0..100.0), rng.random_range(-8500.0..0.0)],
            )
        }));
        points
    }

    /// The CSTR in scaled coordinates `x = S_x z`, `u = S_u v`, so that the `1e-6` steps of
    /// [`fd_jacobians`] are steps of `1e-6 S` in the CSTR's units: 1e-3 K for the temperatures
    /// around 130 degC (the Arrhenius terms' truncation error is then about 1e-9 relative), and
    /// 1e-2 for the concentrations and inputs, in which `f` is a polynomial of degree at most 2
    /// (central differences are exact but for rounding, which a large step keeps small next to
    /// `f_3`'s terms of several thousand K/h).
    struct Scaled {
        sx: [f64; 4],
        su: [f64; 2],
    }

    impl Model<4, 2> for Scaled {
        fn parameter_names(&self) -> &'static [&'static str] {
            PARAMETER_NAMES
        }
        fn nominal_parameters(&self) -> Vec<f64> {
            CstrParams::default().to_vec()
        }
        fn f(&self, z: &[f64; 4], v: [f64; 2], p: &[f64]) -> [f64; 4] {
            let x = std::array::from_fn(|i| z[i] * self.sx[i]);
            Cstr::default().f(&x, [v[0] * self.su[0], v[1] * self.su[1]], p)
        }
        fn df_dx(&self, _: &[f64; 4], _: [f64; 2], _: &[f64]) -> [[f64; 4]; 4] {
            unreachable!("finite differences only")
        }
        fn df_du(&self, _: &[f64; 4], _: [f64; 2], _: &[f64]) -> [[f64; 2]; 4] {
            unreachable!("finite differences only")
        }
        type Memo<T: Real> = ();
        fn rest_state(&self, _: &[f64]) -> [f64; 4] {
            unreachable!("finite differences only")
        }
    }

    /// (a) The analytic `df/dx` and `df/du` agree with central finite differences to 1e-7
    /// relative per entry (measured: 6.4e-9), at `x0` and 200 random points of the
    /// operating range, for each alpha/beta corner; where an entry is analytically zero the
    /// difference is zero exactly. Entries are compared relative to the largest magnitude of
    /// the terms they sum (`dK1 C_a - dK2 C_b` may cancel), bounded below by 1e-6 of the row's
    /// largest scaled entry.
    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let m = Cstr::default();
        let scaled = Scaled {
            sx: [1e4, 1e4, 1e3, 1e3],
            su: [1e4, 1e4],
        };
        let mut worst: f64 = 0.0;
        for (alpha, beta) in CORNERS {
            let raw = params(alpha, beta);
            for p in [raw.clone(), prepared(raw)] {
                for (x, u) in operating_points(200, 3) {
                    let lin = m.linearise(&x, u, &p);
                    let z = std::array::from_fn(|i| x[i] / scaled.sx[i]);
                    let v = [u[0] / scaled.su[0], u[1] / scaled.su[1]];
                    let (jz, jv) = fd_jacobians(&scaled, &z, v, &p);
                    // Back to the CSTR's coordinates: columns divided by the scales.
                    let jx: [[f64; 4]; 4] =
                        std::array::from_fn(|i| std::array::from_fn(|j| jz[i][j] / scaled.sx[j]));
                    let ju: [[f64; 2]; 4] =
                        std::array::from_fn(|i| std::array::from_fn(|j| jv[i][j] / scaled.su[j]));
                    let terms = term_magnitudes(&m, &x, u, &p);
                    for i in 0..4 {
                        let row = (0..4)
                            .map(|j| (lin.dfdx[i][j] * scaled.sx[j]).abs())
                            .chain((0..2).map(|j| (lin.dfdu[i][j] * scaled.su[j]).abs()))
                            .fold(0.0, f64::max);
                        let mut check = |a: f64, fd: f64, term: f64, s: f64, what: &str| {
                            if a == 0.0 {
                                assert_eq!(fd, 0.0, "{what}: fd {fd} where analytic is 0");
                                return;
                            }
                            let scale = term.max(1e-6 * row / s);
                            let e = (a - fd).abs() / scale;
                            worst = worst.max(e);
                            assert!(
                                e <= 1e-7,
                                "{what} at x {x:?} u {u:?} ({alpha}, {beta}): {a} vs fd {fd}"
                            );
                        };
                        for j in 0..4 {
                            let what = format!("dfdx[{i}][{j}]");
                            check(lin.dfdx[i][j], jx[i][j], terms[i][j], scaled.sx[j], &what);
                        }
                        for j in 0..2 {
                            let what = format!("dfdu[{i}][{j}]");
                            check(
                                lin.dfdu[i][j],
                                ju[i][j],
                                lin.dfdu[i][j].abs(),
                                scaled.su[j],
                                &what,
                            );
                        }
                    }
                }
            }
        }
        println!("Jacobians vs central differences: worst relative error {worst:.2e}");
    }

    /// The largest magnitude of the terms each `df/dx` entry sums (for a cancellation-aware
    /// relative comparison).
    fn term_magnitudes(m: &Cstr, x: &[f64; 4], u: [f64; 2], p: &[f64]) -> [[f64; 4]; 4] {
        let c = constants(p);
        let (k, inv_t2) = rates(x[2], &c);
        let lin = m.linearise(x, u, p);
        let dr1 = (k.k1 * c.e_a_ab * inv_t2 * x[0]).abs();
        let dr2 = (k.k2 * c.e_a_bc * inv_t2 * x[1]).abs();
        let mut t: [[f64; 4]; 4] =
            std::array::from_fn(|i| std::array::from_fn(|j| lin.dfdx[i][j].abs()));
        t[2][0] = (c.heat_ab * k.k1)
            .abs()
            .max((c.heat_ad * k.k3 * 2.0 * x[0]).abs());
        t[0][2] = t[0][2].max(dr1);
        t[1][2] = dr1.max(dr2);
        t[2][2] = t[2][2]
            .max((c.heat_ab * dr1).abs())
            .max((c.heat_bc * dr2).abs())
            .max(u[0] + c.exchange_reactor);
        t
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(f64::MIN_POSITIVE)
    }

    /// (b) The lane kernel, four different parameter vectors and states at a time (and a pair
    /// of packs), agrees with the scalar model lane by lane to 1e-13 relative (the vector exp
    /// is within 1 ulp of libm's; measured: 2.6e-15).
    #[test]
    fn lane_kernels_match_the_scalar_model() {
        let m = Cstr::default();
        let mut worst: f64 = 0.0;
        for prepare in [false, true] {
            for round in 0..CORNERS.len() {
                let ps: Vec<Vec<f64>> = (0..2 * LANES)
                    .map(|l| {
                        let (a, b) = CORNERS[(round + l) % CORNERS.len()];
                        let mut p = params(a, b);
                        p[K_W] *= 1.0 + 0.01 * l as f64;
                        if prepare {
                            m.prepare(&mut p);
                        }
                        p
                    })
                    .collect();
                let points = operating_points(2 * LANES, 100 + round as u64);
                let xs: Vec<[f64; 4]> = points.iter().map(|pt| pt.0).collect();
                let u = points[round % points.len()].1;
                let (first, second) =
                    (ParamLanes::new(&ps[..LANES]), ParamLanes::new(&ps[LANES..]));
                let x: [Lanes; 4] =
                    std::array::from_fn(|i| Lanes::new(std::array::from_fn(|l| xs[l][i])));
                let x2: [Pair<Lanes>; 4] = std::array::from_fn(|i| {
                    Pair(x[i], Lanes::new(std::array::from_fn(|l| xs[LANES + l][i])))
                });
                let pair = PairParams(&first, &second);
                let (f, lin) = (m.rhs(&x, u, &first), m.linearisation(&x, u, &first));
                let (f2, lin2) = (m.rhs(&x2, u, &pair), m.linearisation(&x2, u, &pair));
                for l in 0..2 * LANES {
                    let (fs, ls) = (m.f(&xs[l], u, &ps[l]), m.linearise(&xs[l], u, &ps[l]));
                    let mut packs = vec![(f2.map(|v| v.lane(l)), lin2.point(l))];
                    if l < LANES {
                        packs.push((f.map(|v| v.lane(l)), lin.point(l)));
                    }
                    for (fl, ll) in packs {
                        let mut compare = |a: f64, b: f64, what: &str| {
                            if a != b {
                                worst = worst.max((a - b).abs() / a.abs().max(b.abs()));
                            }
                            assert!(close(a, b, 1e-13), "{what} lane {l}: {a} vs {b}");
                        };
                        for i in 0..4 {
                            compare(fl[i], fs[i], "f");
                            compare(ll.f[i], fs[i], "linearisation f");
                            for j in 0..4 {
                                compare(ll.dfdx[i][j], ls.dfdx[i][j], "dfdx");
                            }
                            for j in 0..2 {
                                compare(ll.dfdu[i][j], ls.dfdu[i][j], "dfdu");
                            }
                        }
                    }
                }
            }
        }
        println!("lanes vs scalar: worst relative difference {worst:.2e}");
    }

    /// (c) A prepared parameter vector changes nothing, bit for bit: the derived constants are
    /// computed by the same function either way (scalars and lanes). Preparing is idempotent.
    #[test]
    fn prepared_parameters_change_nothing() {
        let m = Cstr::default();
        for (alpha, beta) in CORNERS {
            let raw = params(alpha, beta);
            let mut p = raw.clone();
            m.prepare(&mut p);
            assert_eq!(p.len(), PREPARED_LEN);
            assert_eq!(p[..RAW_LEN], raw[..]);
            let again = prepared(p.clone());
            assert_eq!(again, p);
            for (x, u) in operating_points(20, 5) {
                assert_eq!(m.f(&x, u, &raw), m.f(&x, u, &p));
                assert_eq!(m.linearise(&x, u, &raw), m.linearise(&x, u, &p));
                assert_eq!(m.linearise(&x, u, &p).f, m.f(&x, u, &p));
            }
            let x = X0.map(Lanes::splat);
            let (raw_lanes, lanes) = (
                ParamLanes::new(&[raw.clone(), raw.clone()]),
                ParamLanes::new(&[p.clone(), p.clone()]),
            );
            assert_eq!(m.rhs(&x, U_STEADY, &raw_lanes), m.rhs(&x, U_STEADY, &lanes));
            assert_eq!(
                m.linearisation(&x, U_STEADY, &raw_lanes),
                m.linearisation(&x, U_STEADY, &lanes)
            );
        }
    }

    /// (d) `f` at do-mpc's `x0` for alpha = beta = 1, `F = 18.83`, `Q_dot = -4495.7`, from
    /// the formula written out with do-mpc's numbers, and from a 40-digit decimal evaluation
    /// of it (Python `decimal`, rounded to the nearest doubles).
    #[test]
    fn f_at_x0_is_do_mpcs_formula() {
        let (c_a, c_b, t_r, t_k) = (0.8, 0.5, 134.14, 130.0);
        let (feed, q_dot) = (18.83, -4495.7);
        let t = t_r + 273.15;
        let (alpha, beta) = (1.0, 1.0);
        let k1 = beta * 1.287e12 * f64::exp(-9758.3 / t);
        let k2 = 1.287e12 * f64::exp(-9758.3 / t);
        let k3 = 9.043e9 * f64::exp(-alpha * 8560.0 / t);
        let by_hand = [
            feed * (5.1 - c_a) - k1 * c_a - k3 * c_a * c_a,
            -feed * c_b + k1 * c_a - k2 * c_b,
            (k1 * c_a * 4.2 + k2 * c_b * -11.0 + k3 * c_a * c_a * -41.85) / (-0.9342 * 3.01)
                + feed * (130.0 - t_r)
                + 4032.0 * 0.215 * (t_k - t_r) / (0.9342 * 3.01 * 10.01),
            (q_dot + 4032.0 * 0.215 * (t_r - t_k)) / (5.0 * 2.0),
        ];
        let decimal = [
            36.162_743_799_518_786,
            5.769_372_218_446_929,
            -102.725_103_237_243_35,
            -90.681_68,
        ];
        let m = Cstr::default();
        for p in [params(1.0, 1.0), prepared(params(1.0, 1.0))] {
            let f = m.f(&X0, U_STEADY, &p);
            for i in 0..4 {
                assert!(
                    close(f[i], by_hand[i], 1e-14),
                    "f[{i}] {} vs {}",
                    f[i],
                    by_hand[i]
                );
                assert!(
                    close(f[i], decimal[i], 1e-13),
                    "f[{i}] {} vs {}",
                    f[i],
                    decimal[i]
                );
            }
        }
    }

    /// An independent reference: Dormand-Prince 5(4) with local error control at `rtol` and
    /// `atol`, on [`Model::f`] only, from `x` over `[0, t_end]`.
    fn dopri5(m: &Cstr, x: [f64; 4], u: [f64; 2], p: &[f64], t_end: f64, tol: f64) -> [f64; 4] {
        const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
        const A: [[f64; 6]; 7] = [
            [0.0; 6],
            [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
            [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
            [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
            [
                19372.0 / 6561.0,
                -25360.0 / 2187.0,
                64448.0 / 6561.0,
                -212.0 / 729.0,
                0.0,
                0.0,
            ],
            [
                9017.0 / 3168.0,
                -355.0 / 33.0,
                46732.0 / 5247.0,
                49.0 / 176.0,
                -5103.0 / 18656.0,
                0.0,
            ],
            [
                35.0 / 384.0,
                0.0,
                500.0 / 1113.0,
                125.0 / 192.0,
                -2187.0 / 6784.0,
                11.0 / 84.0,
            ],
        ];
        const B: [f64; 7] = [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
            0.0,
        ];
        const B4: [f64; 7] = [
            5179.0 / 57600.0,
            0.0,
            7571.0 / 16695.0,
            393.0 / 640.0,
            -92097.0 / 339200.0,
            187.0 / 2100.0,
            1.0 / 40.0,
        ];
        let _ = C; // autonomous in time: the stage times only document the tableau
        let (mut t, mut x, mut h) = (0.0, x, 1e-5_f64);
        let mut steps = 0;
        while t < t_end {
            h = h.min(t_end - t);
            let mut k = [[0.0; 4]; 7];
            for s in 0..7 {
                let xs: [f64; 4] = std::array::from_fn(|i| {
                    x[i] + h * (0..s).map(|r| A[s][r] * k[r][i]).sum::<f64>()
                });
                k[s] = m.f(&xs, u, p);
            }
            let x5: [f64; 4] =
                std::array::from_fn(|i| x[i] + h * (0..7).map(|s| B[s] * k[s][i]).sum::<f64>());
            let err = (0..4)
                .map(|i| {
                    let e = h * (0..7).map(|s| (B[s] - B4[s]) * k[s][i]).sum::<f64>();
                    e.abs() / (tol + tol * x[i].abs().max(x5[i].abs()))
                })
                .fold(0.0, f64::max);
            if err <= 1.0 {
                t += h;
                x = x5;
            }
            h *= (0.9 * err.max(1e-10).powf(-0.2)).clamp(0.2, 5.0);
            steps += 1;
            assert!(steps < 1_000_000, "dopri5 does not converge");
        }
        x
    }

    /// Fixed-step RK4 ([`rk4_step`], constant input) over `steps` steps of `h` from `x`.
    fn rk4(m: &Cstr, x: [f64; 4], u: [f64; 2], p: &[f64], h: f64, steps: usize) -> [f64; 4] {
        (0..steps).fold(x, |x, k| rk4_step(m, &x, k as f64 * h, h, &u, p))
    }

    /// Largest difference of two states, relative to the states' scales (1 mol/l, 100 K).
    fn state_error(a: &[f64; 4], b: &[f64; 4]) -> f64 {
        let scale = [1.0, 1.0, 100.0, 100.0];
        (0..4)
            .map(|i| (a[i] - b[i]).abs() / scale[i])
            .fold(0.0, f64::max)
    }

    /// (d) The open-loop trajectory from `x0` under constant inputs over 0.1 h, by this crate's
    /// RK4 at do-mpc's step 0.005 h split in 20 (2.5e-4 h), matches Dormand-Prince 5(4) at
    /// tolerance 1e-13 at every 0.005 h sample to 2e-8 (relative to 1 mol/l and 100 K; measured
    /// 2.4e-10 to 3.3e-10 at the steady inputs, 3.4e-9 to 9.4e-9 at `F = 60`,
    /// `Q_dot = -1200`); halving the RK4 step divides the error by 16.2 (fourth order), and the
    /// reference agrees with itself at tolerance 1e-12 to 1e-11.
    #[test]
    fn rk4_trajectory_matches_an_adaptive_reference() {
        let m = Cstr::default();
        let h = 0.005 / 20.0;
        for (alpha, beta) in [(1.0, 1.0), (1.05, 0.9), (0.95, 1.1)] {
            let p = prepared(params(alpha, beta));
            for u in [U_STEADY, U_OTHER] {
                let (mut x, mut x_half) = (X0, X0);
                let (mut worst, mut worst_half): (f64, f64) = (0.0, 0.0);
                for sample in 1..=20 {
                    x = rk4(&m, x, u, &p, h, 20);
                    x_half = rk4(&m, x_half, u, &p, 0.5 * h, 40);
                    let reference = dopri5(&m, X0, u, &p, sample as f64 * 0.005, 1e-13);
                    assert!(reference.iter().all(|v| v.is_finite()));
                    worst = worst.max(state_error(&x, &reference));
                    worst_half = worst_half.max(state_error(&x_half, &reference));
                }
                let (end, looser) = (
                    dopri5(&m, X0, u, &p, 0.1, 1e-13),
                    dopri5(&m, X0, u, &p, 0.1, 1e-12),
                );
                assert!(state_error(&end, &looser) <= 1e-11);
                println!(
                    "alpha {alpha} beta {beta} u {u:?}: RK4 h {h:e} error {worst:.2e}, h/2 {worst_half:.2e} (ratio {:.1}), x(0.1) = {x:?}",
                    worst / worst_half
                );
                assert!(worst <= 2e-8, "RK4 error {worst:e}");
                let ratio = worst / worst_half;
                assert!((12.0..=20.0).contains(&ratio), "convergence ratio {ratio}");
            }
        }
    }

    /// (e) The description: names and units, and the nominal parameters in parameter-vector
    /// order equal to [`Model::nominal_parameters`].
    #[test]
    fn the_description_matches_the_parameter_vector() {
        let m = Cstr::default();
        assert_eq!(Cstr::NAME, "cstr");
        let states: Vec<(&str, &str)> = Cstr::STATES.iter().map(|q| (q.name, q.unit)).collect();
        assert_eq!(
            states,
            [
                ("C_a", "mol/l"),
                ("C_b", "mol/l"),
                ("T_R", "degC"),
                ("T_K", "degC")
            ]
        );
        let inputs: Vec<(&str, &str)> = Cstr::INPUTS.iter().map(|q| (q.name, q.unit)).collect();
        assert_eq!(inputs, [("F", "1/h"), ("Q_dot", "kJ/h")]);
        let names: Vec<&str> = Cstr::PARAMETERS.iter().map(|p| p.name).collect();
        assert_eq!(names, PARAMETER_NAMES);
        assert_eq!(m.parameter_names(), PARAMETER_NAMES);
        let nominal: Vec<f64> = Cstr::PARAMETERS.iter().map(|p| p.nominal).collect();
        assert_eq!(nominal, m.nominal_parameters());
        assert_eq!(nominal, CstrParams::default().to_vec());
        assert!(Cstr::PARAMETERS
            .iter()
            .all(|p| p.accepts(p.nominal) && !p.unit.is_empty()));
        assert_eq!(Cstr::state_index("T_R"), Some(2));
        assert_eq!(Cstr::input_index("Q_dot"), Some(1));
        assert_eq!(m.parameter_index("beta"), Some(BETA));
        assert_eq!(m.parameter_index("c_a0"), Some(C_A0));
        let alpha = &Cstr::PARAMETERS[ALPHA];
        assert!(alpha.accepts(10.0) && !alpha.accepts(0.0) && !alpha.accepts(10.5));
        // Every strictly positive constant refuses 0; the enthalpies take either sign.
        for (k, p) in Cstr::PARAMETERS.iter().enumerate() {
            let signed = [DELTA_H_AB, DELTA_H_BC, DELTA_H_AD, T_IN].contains(&k);
            assert_eq!(p.accepts(0.0), signed, "{}", p.name);
        }
        assert_eq!(
            m.rest_state(&m.nominal_parameters()),
            [0.8, 0.5, 134.14, 130.0]
        );
        assert_eq!(Cstr::new(CstrParams::default()).nominal, m.nominal);
    }

    /// The `[plant]` table: every parameter is a key, missing keys take do-mpc's values and
    /// unknown keys are refused.
    #[test]
    fn parameters_deserialise_with_defaults() {
        let p: CstrParams = toml::from_str("alpha = 1.05\nk_w = 4000.0").unwrap();
        assert_eq!(p.alpha, 1.05);
        assert_eq!(p.k_w, 4000.0);
        assert_eq!(p.beta, 1.0);
        assert_eq!(p.c_a0, 5.1);
        assert!(toml::from_str::<CstrParams>("gamma = 1.0").is_err());
        let all = toml::to_string(&CstrParams::default()).unwrap();
        for name in PARAMETER_NAMES {
            assert!(all.contains(&format!("{name} = ")), "{name}");
        }
        assert_eq!(
            toml::from_str::<CstrParams>(&all).unwrap(),
            CstrParams::default()
        );
    }
}
