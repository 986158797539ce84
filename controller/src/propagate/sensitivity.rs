//! Exact first-order sensitivities of RK4 steps (discrete forward sensitivities), for one point
//! or for a pack of points in lockstep.
//!
//! The shooting OCP needs, per shooting interval and node, only the *local* sensitivity of the
//! state to the interval's start state and to the two control knots that act in it. A
//! [`Tangent`] carries that through the RK4 substeps: each stage's derivative is the stage
//! Jacobian applied to the stage point's tangent, plus the control's effect, so one step costs a
//! few small matrix products on top of the model's linearisation.

use super::rk4::{rk4_combine, shifted, stage_point};
use crate::model::lanes::build;
use crate::model::{Linearisation, Model, Params, Real};

/// A state and its local sensitivities: `dx` to the state at a reference time (`NX x NX`) and
/// `dw` to `NW` control parameters (`NX x NW`), row-major. With `NU` model inputs, control
/// parameter `m` moves input `m % NU` only (the knots of an interval, knot by knot).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tangent<T, const NX: usize, const NW: usize> {
    /// The state.
    pub x: [T; NX],
    /// `dx / dx_ref`.
    pub dx: [[T; NX]; NX],
    /// `dx / dw`.
    pub dw: [[T; NW]; NX],
}

impl<T: Real, const NX: usize, const NW: usize> Tangent<T, NX, NW> {
    /// The start of a reference interval: `dx = I`, `dw = 0`.
    #[inline(always)]
    pub fn start(x: [T; NX]) -> Self {
        Self {
            x,
            dx: build(|i| build(|j| T::splat(if i == j { 1.0 } else { 0.0 }))),
            dw: [[T::splat(0.0); NW]; NX],
        }
    }
}

/// One tangent column's stage derivative: `J c + f_u du`, `du` the column's input and its
/// effect on it; the first `kinematic` rows are unit rows ([`Model::KINEMATIC`]).
#[inline(always)]
fn stage_column<T: Real, const NX: usize, const NU: usize>(
    lin: &Linearisation<NX, T, NU>,
    c: &[T; NX],
    du: Option<(usize, f64)>,
    kinematic: usize,
) -> [T; NX] {
    build(|i| {
        if i < kinematic {
            return c[i + kinematic];
        }
        let mut v = match du {
            Some((input, d)) => lin.dfdu[i][input] * d,
            None => lin.dfdx[i][0] * c[0],
        };
        let first = usize::from(du.is_none());
        for l in first..NX {
            v = lin.dfdx[i][l].mul_add(c[l], v);
        }
        v
    })
}

/// One tangent column through the four stages of an RK4 step (the stage Jacobians `lin`),
/// `du` the column's input and its effect on the stage controls (`None`: a state column, no
/// effect).
#[inline(always)]
fn column<T: Real, const NX: usize, const NU: usize>(
    c: &[T; NX],
    lin: [&Linearisation<NX, T, NU>; 4],
    h: f64,
    du: Option<(usize, [f64; 3])>,
    kinematic: usize,
) -> [T; NX] {
    let d = |i: usize| du.map(|(input, d)| (input, d[i]));
    let k1 = stage_column(lin[0], c, d(0), kinematic);
    let k2 = stage_column(lin[1], &shifted(c, 0.5 * h, &k1), d(1), kinematic);
    let k3 = stage_column(lin[2], &shifted(c, 0.5 * h, &k2), d(1), kinematic);
    let k4 = stage_column(lin[3], &shifted(c, h, &k3), d(2), kinematic);
    rk4_combine(c, h, [&k1, &k2, &k3, &k4])
}

/// One RK4 step of a state and its tangent: `x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)` with the
/// stage controls `u = [u(t), u(t + h/2), u(t + h)]`, and its exact derivatives, where stage
/// control `i` moves by `du[i][m]` per unit of control parameter `m`. The state's four stages
/// come first (each a model linearisation); then each tangent column runs through the same
/// four stage Jacobians on its own, which keeps few values live at a time.
#[inline(always)]
pub fn rk4_tangent_step<M, T, P, const NX: usize, const NU: usize, const NW: usize>(
    model: &M,
    z: &Tangent<T, NX, NW>,
    p: &P,
    h: f64,
    u: [[f64; NU]; 3],
    du: [[f64; NW]; 3],
) -> Tangent<T, NX, NW>
where
    M: Model<NX, NU>,
    T: Real,
    P: Params<T> + ?Sized,
{
    rk4_tangent_step_of_pack(model, z, p, h, u, du, false)
}

/// The four stage linearisations of an RK4 step from `x` and the step's end state.
#[inline(always)]
fn stages<M, T, P, const NX: usize, const NU: usize>(
    model: &M,
    x: &[T; NX],
    p: &P,
    h: f64,
    u: [[f64; NU]; 3],
) -> ([T; NX], [Linearisation<NX, T, NU>; 4])
where
    M: Model<NX, NU>,
    T: Real,
    P: Params<T> + ?Sized,
{
    let m1 = model.memo(x);
    let l1 = model.linearisation_memo(x, &m1, u[0], p);
    let (x2, d2) = stage_point(x, 0.5 * h, &l1.f);
    let l2 = model.linearisation_memo(&x2, &model.memo_at(&x2, &m1, &d2), u[1], p);
    let (x3, d3) = stage_point(x, 0.5 * h, &l2.f);
    let l3 = model.linearisation_memo(&x3, &model.memo_at(&x3, &m1, &d3), u[1], p);
    let (x4, d4) = stage_point(x, h, &l3.f);
    let l4 = model.linearisation_memo(&x4, &model.memo_at(&x4, &m1, &d4), u[2], p);
    let end = rk4_combine(x, h, [&l1.f, &l2.f, &l3.f, &l4.f]);
    (end, [l1, l2, l3, l4])
}

/// [`rk4_tangent_step`] of one pack; `one_point` says that its lanes all hold the same point
/// (the nominal MPC's one node, or a node that fills its pack alone). Such a pack's tangent
/// columns run side by side in the lanes of one column, each lane in the order the
/// column-by-column step gives its column: the same result with a quarter of the arithmetic.
#[inline(always)]
pub fn rk4_tangent_step_of_pack<M, T, P, const NX: usize, const NU: usize, const NW: usize>(
    model: &M,
    z: &Tangent<T, NX, NW>,
    p: &P,
    h: f64,
    u: [[f64; NU]; 3],
    du: [[f64; NW]; 3],
    one_point: bool,
) -> Tangent<T, NX, NW>
where
    M: Model<NX, NU>,
    T: Real,
    P: Params<T> + ?Sized,
{
    let (x, lin) = stages(model, &z.x, p, h, u);
    let lin = [&lin[0], &lin[1], &lin[2], &lin[3]];
    pack_columns(z, x, lin, h, du, M::KINEMATIC, one_point)
}

/// [`tangent_columns`], or [`one_point_columns`] for a pack of one point.
#[inline(always)]
fn pack_columns<T: Real, const NX: usize, const NU: usize, const NW: usize>(
    z: &Tangent<T, NX, NW>,
    x: [T; NX],
    lin: [&Linearisation<NX, T, NU>; 4],
    h: f64,
    du: [[f64; NW]; 3],
    kinematic: usize,
    one_point: bool,
) -> Tangent<T, NX, NW> {
    if one_point && NX + NW <= T::WIDTH {
        one_point_columns(z, x, lin, h, du, kinematic)
    } else {
        tangent_columns(z, x, lin, h, du, kinematic)
    }
}

/// [`tangent_columns`] when every lane holds the same point, so that the stage Jacobians are
/// the same in every lane: the tangent's columns gathered into the lanes of one column
/// ([`LaneTangent`]), carried through the four stages once ([`lane_columns`]) and spread back
/// to every lane.
#[inline(always)]
fn one_point_columns<T: Real, const NX: usize, const NU: usize, const NW: usize>(
    z: &Tangent<T, NX, NW>,
    x: [T; NX],
    lin: [&Linearisation<NX, T, NU>; 4],
    h: f64,
    du: [[f64; NW]; 3],
    kinematic: usize,
) -> Tangent<T, NX, NW> {
    let entry = |i: usize, l: usize| {
        if l < NX {
            z.dx[i][l].lane(0)
        } else if l < NX + NW {
            z.dw[i][l - NX].lane(0)
        } else {
            0.0
        }
    };
    let rows: [T; NX] = build(|i| T::from_fn(|l| entry(i, l)));
    LaneTangent {
        x,
        rows: lane_columns(&rows, lin, h, du, kinematic),
    }
    .spread()
}

/// One point's state and its local sensitivities with the tangent's `NX + NW` columns side by
/// side in the lanes (state columns first): lane `l` of `rows[i]` is `d x_i / d z_l`, `z` the
/// state at the reference time followed by the `NW` control parameters. Every lane of `x` holds
/// the state. A quarter of [`Tangent`]'s storage and arithmetic for one point in four lanes
/// (the nominal MPC's one gPC node).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaneTangent<T, const NX: usize> {
    /// The state, in every lane.
    pub x: [T; NX],
    /// The tangent's rows, its columns in the lanes.
    pub rows: [T; NX],
}

impl<T: Real, const NX: usize> LaneTangent<T, NX> {
    /// The start of a reference interval: `d x / d x_ref = I`, `d x / d w = 0`.
    #[inline(always)]
    pub fn start(x: [T; NX]) -> Self {
        Self {
            x,
            rows: build(|i| T::from_fn(|l| if l == i { 1.0 } else { 0.0 })),
        }
    }

    /// The same tangent as a [`Tangent`], every entry in every lane.
    #[inline(always)]
    pub fn spread<const NW: usize>(&self) -> Tangent<T, NX, NW> {
        Tangent {
            x: self.x,
            dx: build(|i| build(|j| T::splat(self.rows[i].lane(j)))),
            dw: std::array::from_fn(|i| {
                std::array::from_fn(|m| T::splat(self.rows[i].lane(NX + m)))
            }),
        }
    }
}

/// [`rk4_tangent_step`] of a [`LaneTangent`]: the state's four stages, then the tangent's
/// columns through them side by side in the lanes, with the stage controls moving by
/// `du[stage][m]` per unit of control parameter `m`. The same result, lane for lane, as the
/// column-by-column step. Needs `NX + NW` lanes.
#[inline(always)]
pub fn rk4_lane_tangent_step<M, T, P, const NX: usize, const NU: usize, const NW: usize>(
    model: &M,
    z: &LaneTangent<T, NX>,
    p: &P,
    h: f64,
    u: [[f64; NU]; 3],
    du: [[f64; NW]; 3],
) -> LaneTangent<T, NX>
where
    M: Model<NX, NU>,
    T: Real,
    P: Params<T> + ?Sized,
{
    debug_assert!(NX + NW <= T::WIDTH);
    let (x, lin) = stages(model, &z.x, p, h, u);
    let lin = [&lin[0], &lin[1], &lin[2], &lin[3]];
    LaneTangent {
        x,
        rows: lane_columns(&z.rows, lin, h, du, M::KINEMATIC),
    }
}

/// Tangent columns side by side in the lanes (`rows`, see [`LaneTangent`]) through the four
/// stage Jacobians `lin` of an RK4 step, each lane with the operations in the order [`column`]
/// gives its column.
#[inline(always)]
fn lane_columns<T: Real, const NX: usize, const NU: usize, const NW: usize>(
    rows: &[T; NX],
    lin: [&Linearisation<NX, T, NU>; 4],
    h: f64,
    du: [[f64; NW]; 3],
    kinematic: usize,
) -> [T; NX] {
    // Per input `j`: the effect of each lane's column on it (zero in the state columns' lanes
    // and in those of the other inputs' knots).
    let effect = |stage: usize| -> [T; NU] {
        build(|j| {
            T::from_fn(|l| {
                if (NX..NX + NW).contains(&l) && (l - NX) % NU == j {
                    du[stage][l - NX]
                } else {
                    0.0
                }
            })
        })
    };
    let (d1, d2, d3) = (effect(0), effect(1), effect(2));
    let c = rows;
    let k1 = lane_stage_column(lin[0], c, d1, kinematic);
    let k2 = lane_stage_column(lin[1], &shifted(c, 0.5 * h, &k1), d2, kinematic);
    let k3 = lane_stage_column(lin[2], &shifted(c, 0.5 * h, &k2), d2, kinematic);
    let k4 = lane_stage_column(lin[3], &shifted(c, h, &k3), d3, kinematic);
    rk4_combine(c, h, [&k1, &k2, &k3, &k4])
}

/// [`stage_column`] of columns side by side in the lanes, `d` their effect on the stage
/// controls (zero in the state columns' lanes), one per input: `J c + f_u d`, the product first, as
/// [`stage_column`] does for a control column; for a state column `f_u 0 = 0`, and the
/// first multiply-add onto zero rounds as the product alone.
#[inline(always)]
fn lane_stage_column<T: Real, const NX: usize, const NU: usize>(
    lin: &Linearisation<NX, T, NU>,
    c: &[T; NX],
    d: [T; NU],
    kinematic: usize,
) -> [T; NX] {
    build(|i| {
        if i < kinematic {
            return c[i + kinematic];
        }
        let mut v = lin.dfdu[i][0] * d[0];
        for j in 1..NU {
            v = lin.dfdu[i][j].mul_add(d[j], v);
        }
        for l in 0..NX {
            v = lin.dfdx[i][l].mul_add(c[l], v);
        }
        v
    })
}

/// The tangent of `z` carried through an RK4 step with the stage Jacobians `lin`, at the
/// step's end state `x`.
#[inline(always)]
fn tangent_columns<T: Real, const NX: usize, const NU: usize, const NW: usize>(
    z: &Tangent<T, NX, NW>,
    x: [T; NX],
    lin: [&Linearisation<NX, T, NU>; 4],
    h: f64,
    du: [[f64; NW]; 3],
    kinematic: usize,
) -> Tangent<T, NX, NW> {
    let mut out = Tangent {
        x,
        dx: z.dx,
        dw: z.dw,
    };
    for j in 0..NX {
        let c = column(&build(|i| z.dx[i][j]), lin, h, None, kinematic);
        for i in 0..NX {
            out.dx[i][j] = c[i];
        }
    }
    for m in 0..NW {
        let c = column(
            &build(|i| z.dw[i][m]),
            lin,
            h,
            Some((m % NU, [du[0][m], du[1][m], du[2][m]])),
            kinematic,
        );
        for i in 0..NX {
            out.dw[i][m] = c[i];
        }
    }
    out
}

/// One RK4 step and its derivatives at one point: `x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)`.
#[derive(Clone, Copy, Debug)]
pub struct StepSensitivity<const NX: usize> {
    /// The next state.
    pub x: [f64; NX],
    /// `d x+ / d x`.
    pub phi: [[f64; NX]; NX],
    /// `d x+ / d theta_m` for the two control parameters the step depends on.
    pub gamma: [[f64; NX]; 2],
}

/// RK4 step from `x` with controls `u = [u(t), u(t + h/2), u(t + h)]`, and the sensitivities to
/// two control parameters whose effect on the three stage controls is `du[stage][m]`: the
/// tangent of [`rk4_tangent_step`] started at the identity.
pub fn rk4_with_sensitivities<M: Model<NX>, const NX: usize>(
    model: &M,
    x: &[f64; NX],
    p: &[f64],
    h: f64,
    u: [[f64; 1]; 3],
    du: [[f64; 2]; 3],
) -> StepSensitivity<NX> {
    let t = rk4_tangent_step(model, &Tangent::start(*x), p, h, u, du);
    StepSensitivity {
        x: t.x,
        phi: t.dx,
        gamma: build(|m| build(|i| t.dw[i][m])),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::lanes::{Lanes, ParamLanes, LANES};
    use crate::model::{Drivetrain, Model};

    fn step(x: [f64; 2], ua: f64, ub: f64) -> [f64; 2] {
        let m = Drivetrain::default();
        let p = m.nominal_parameters();
        let w = [0.25, 0.375, 0.5];
        let u = w.map(|w| [(1.0 - w) * ua + w * ub]);
        let du = w.map(|w| [1.0 - w, w]);
        rk4_with_sensitivities(&m, &x, &p, 0.05, u, du).x
    }

    #[test]
    fn step_sensitivities_match_central_differences() {
        let m = Drivetrain::default();
        let p = m.nominal_parameters();
        let (x, ua, ub) = ([0.9, 0.4], 0.7, -0.3);
        let w = [0.25, 0.375, 0.5];
        let u = w.map(|w| [(1.0 - w) * ua + w * ub]);
        let du = w.map(|w| [1.0 - w, w]);
        let s = rk4_with_sensitivities(&m, &x, &p, 0.05, u, du);
        let h = 1e-6;
        for j in 0..2 {
            let (mut xp, mut xm) = (x, x);
            xp[j] += h;
            xm[j] -= h;
            let (fp, fm) = (step(xp, ua, ub), step(xm, ua, ub));
            for i in 0..2 {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                assert!((s.phi[i][j] - fd).abs() < 1e-8 * fd.abs().max(1.0));
            }
        }
        let fd_a = step(x, ua + h, ub).map(|v| v / (2.0 * h));
        let fd_am = step(x, ua - h, ub).map(|v| v / (2.0 * h));
        let fd_b = step(x, ua, ub + h).map(|v| v / (2.0 * h));
        let fd_bm = step(x, ua, ub - h).map(|v| v / (2.0 * h));
        for i in 0..2 {
            assert!((s.gamma[0][i] - (fd_a[i] - fd_am[i])).abs() < 1e-8);
            assert!((s.gamma[1][i] - (fd_b[i] - fd_bm[i])).abs() < 1e-8);
        }
    }

    /// A pack of one point carries its tangent's columns in its lanes: the same result as the
    /// column-by-column step, bit for bit, through steps from a general tangent and from the
    /// identity.
    #[test]
    fn one_point_packs_step_their_columns_in_lanes() {
        let m = Drivetrain::default();
        let mut p = m.nominal_parameters();
        p[5] = 1.2;
        m.prepare(&mut p);
        let pack = ParamLanes::new(&[p]);
        let du = [[0.9, 0.1], [0.85, 0.15], [0.8, 0.2]];
        let general: Tangent<Lanes, 2, 2> = Tangent {
            x: [Lanes::splat(0.7), Lanes::splat(-0.4)],
            dx: [[0.9, -0.2], [0.3, 1.1]].map(|r| r.map(Lanes::splat)),
            dw: [[0.05, -0.01], [0.4, 0.3]].map(|r| r.map(Lanes::splat)),
        };
        for start in [general, Tangent::start(general.x)] {
            let (mut a, mut b) = (start, start);
            for k in 0..12 {
                let u = [0.5, 0.6, 0.7].map(|v| [v + 0.1 * k as f64]);
                a = rk4_tangent_step(&m, &a, &pack, 0.01, u, du);
                b = rk4_tangent_step_of_pack(&m, &b, &pack, 0.01, u, du, true);
                assert_eq!(a, b, "step {k}");
            }
        }
    }

    /// A tangent carried through several steps is the product of the steps' sensitivities (the
    /// chain rule the shooting relies on), and a pack of lanes gives each lane's scalar result.
    #[test]
    fn tangents_chain_and_lanes_match_points() {
        let m = Drivetrain::default();
        let ps: Vec<Vec<f64>> = (0..LANES)
            .map(|l| {
                let mut p = m.nominal_parameters();
                p[5] = 0.9 + 0.3 * l as f64;
                m.prepare(&mut p);
                p
            })
            .collect();
        let pack = ParamLanes::new(&ps);
        let x0 = [
            Lanes::new([0.8, 1.2, 1.9, 2.3]),
            Lanes::new([0.1, -0.2, 0.3, 0.0]),
        ];
        let du = [[0.9, 0.1], [0.85, 0.15], [0.8, 0.2]];
        let mut z: Tangent<Lanes, 2, 2> = Tangent::start(x0);
        for k in 0..5 {
            let u = [
                [0.5 + 0.1 * k as f64],
                [0.55 + 0.1 * k as f64],
                [0.6 + 0.1 * k as f64],
            ];
            z = rk4_tangent_step(&m, &z, &pack, 0.01, u, du);
        }
        for l in 0..LANES {
            let mut x = [x0[0].lane(l), x0[1].lane(l)];
            let mut phi = [[1.0, 0.0], [0.0, 1.0]];
            let mut gamma = [[0.0; 2]; 2]; // [i][m]
            for k in 0..5 {
                let u = [
                    [0.5 + 0.1 * k as f64],
                    [0.55 + 0.1 * k as f64],
                    [0.6 + 0.1 * k as f64],
                ];
                let s = rk4_with_sensitivities(&m, &x, &ps[l], 0.01, u, du);
                x = s.x;
                let old = (phi, gamma);
                for i in 0..2 {
                    for j in 0..2 {
                        phi[i][j] = s.phi[i][0] * old.0[0][j] + s.phi[i][1] * old.0[1][j];
                        gamma[i][j] =
                            s.phi[i][0] * old.1[0][j] + s.phi[i][1] * old.1[1][j] + s.gamma[j][i];
                    }
                }
            }
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-13 * (1.0 + b.abs());
            for i in 0..2 {
                assert!(close(z.x[i].lane(l), x[i]), "x lane {l}");
                for j in 0..2 {
                    assert!(close(z.dx[i][j].lane(l), phi[i][j]), "dx lane {l}");
                    assert!(close(z.dw[i][j].lane(l), gamma[i][j]), "dw lane {l}");
                }
            }
        }
    }
}
