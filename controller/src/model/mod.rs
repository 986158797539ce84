//! Dynamic models `x' = f(x, u, p)` with `NU` control inputs `u` and a parameter vector `p`.
//!
//! Everything downstream (propagation, OCP, MPC) is generic over [`Model`], so a new plant only
//! needs to implement this trait. The state and input dimensions are const generics so that the
//! integrator's inner loop works on fixed-size arrays; `NU` defaults to one input.

mod cstr;
mod decay;
mod describe;
mod drivetrain;
pub mod lanes;
pub mod real;
mod registry;

pub use cstr::{Cstr, CstrParams, PARAMETER_NAMES as CSTR_PARAMETER_NAMES};
pub use decay::Decay;
pub use describe::{Describe, FromParameters, Parameter, Quantity};
pub use drivetrain::{Drivetrain, DrivetrainParams, DAMPING, INERTIA, PARAMETER_NAMES, REST_ANGLE};
use real::state_point;
pub use real::{Pair, PairParams, Params, Real};
pub use registry::ModelKind;

/// Value and first derivatives of the right-hand side at one point (`T = f64`) or at a pack of
/// points (`T =` [`lanes::Lanes`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearisation<const NX: usize, T = f64, const NU: usize = 1> {
    /// `f(x, u, p)`
    pub f: [T; NX],
    /// `df/dx`, row-major: `dfdx[i][j] = d f_i / d x_j`
    pub dfdx: [[T; NX]; NX],
    /// `df/du`, row-major: `dfdu[i][j] = d f_i / d u_j`
    pub dfdu: [[T; NU]; NX],
}

impl<const NX: usize, T: Real, const NU: usize> Linearisation<NX, T, NU> {
    /// Point `l` of a pack's linearisation.
    pub fn point(&self, l: usize) -> Linearisation<NX, f64, NU> {
        Linearisation {
            f: self.f.map(|v| v.lane(l)),
            dfdx: self.dfdx.map(|row| row.map(|v| v.lane(l))),
            dfdu: self.dfdu.map(|row| row.map(|v| v.lane(l))),
        }
    }

    /// The pack whose point `l` is `of(l)`.
    pub fn from_points(of: impl Fn(usize) -> Linearisation<NX, f64, NU>) -> Self {
        // Lanes past the type's width are not read.
        let points: [Linearisation<NX, f64, NU>; real::MAX_WIDTH] =
            std::array::from_fn(|l| of(l.min(T::WIDTH - 1)));
        Self {
            f: lanes::build(|i| T::from_fn(|l| points[l].f[i])),
            dfdx: lanes::build(|i| lanes::build(|j| T::from_fn(|l| points[l].dfdx[i][j]))),
            dfdu: lanes::build(|i| lanes::build(|j| T::from_fn(|l| points[l].dfdu[i][j]))),
        }
    }
}

/// A continuous-time model with `NX` states, `NU` control inputs (one by default) and named
/// parameters.
///
/// A model implements the scalar right-hand side ([`Model::f`], [`Model::df_dx`],
/// [`Model::df_du`]); the generic forms [`Model::rhs`] and [`Model::linearisation`], which the
/// integrators call for scalars and for packs of [`lanes::LANES`] points, then evaluate it point
/// by point. A model that wants the vector speed writes its equations once against [`Real`] and
/// overrides the generic forms (the scalar ones then call them), as the drivetrain does.
pub trait Model<const NX: usize, const NU: usize = 1>: Sync {
    /// Names of the entries of the parameter vector, in order.
    fn parameter_names(&self) -> &'static [&'static str];

    /// The nominal parameter vector.
    fn nominal_parameters(&self) -> Vec<f64>;

    /// Right-hand side `f(x, u, p)`.
    fn f(&self, x: &[f64; NX], u: [f64; NU], p: &[f64]) -> [f64; NX];

    /// Analytic `df/dx`.
    fn df_dx(&self, x: &[f64; NX], u: [f64; NU], p: &[f64]) -> [[f64; NX]; NX];

    /// Analytic `df/du`.
    fn df_du(&self, x: &[f64; NX], u: [f64; NU], p: &[f64]) -> [[f64; NU]; NX];

    /// `f` with its Jacobians at one point.
    fn linearise(&self, x: &[f64; NX], u: [f64; NU], p: &[f64]) -> Linearisation<NX, f64, NU> {
        Linearisation {
            f: self.f(x, u, p),
            dfdx: self.df_dx(x, u, p),
            dfdu: self.df_du(x, u, p),
        }
    }

    /// [`Model::f`] at a point or a pack of points sharing the controls `u`.
    #[inline]
    fn rhs<T: Real, P: Params<T> + ?Sized>(&self, x: &[T; NX], u: [f64; NU], p: &P) -> [T; NX] {
        let points: [[f64; NX]; real::MAX_WIDTH] = std::array::from_fn(|l| {
            let l = l.min(T::WIDTH - 1);
            self.f(&state_point(x, l), u, p.point(l))
        });
        lanes::build(|i| T::from_fn(|l| points[l][i]))
    }

    /// [`Model::linearise`] at a point or a pack of points sharing the controls `u`.
    #[inline]
    fn linearisation<T: Real, P: Params<T> + ?Sized>(
        &self,
        x: &[T; NX],
        u: [f64; NU],
        p: &P,
    ) -> Linearisation<NX, T, NU> {
        Linearisation::from_points(|l| self.linearise(&state_point(x, l), u, p.point(l)))
    }

    /// How many leading state components are positions whose derivatives are the next ones
    /// (`x_i' = x_{i + KINEMATIC}` for `i < KINEMATIC`), as a mechanical system written in first
    /// order has: those Jacobian rows are unit rows without a control derivative, and the
    /// sensitivity propagation copies instead of multiplying them. 0 for a general model.
    const KINEMATIC: usize = 0;

    /// What the right-hand side needs of the state that is costly from scratch but cheap to
    /// carry to a nearby state (the drivetrain: the angle's sine and cosine). An RK4 step
    /// evaluates it once at its start ([`Model::memo`]) and carries it to the three other stage
    /// points ([`Model::memo_at`]). `()` where there is nothing to carry; a model with a memo
    /// overrides the four memo methods together.
    type Memo<T: Real>: Copy + Default;

    /// The memo at `x`.
    #[inline(always)]
    fn memo<T: Real>(&self, _x: &[T; NX]) -> Self::Memo<T> {
        Self::Memo::<T>::default()
    }

    /// The memo at `x = from + dx` given `memo` at `from`.
    #[inline(always)]
    fn memo_at<T: Real>(&self, _x: &[T; NX], memo: &Self::Memo<T>, _dx: &[T; NX]) -> Self::Memo<T> {
        *memo
    }

    /// [`Model::rhs`] given the memo at `x`.
    #[inline(always)]
    fn rhs_memo<T: Real, P: Params<T> + ?Sized>(
        &self,
        x: &[T; NX],
        _memo: &Self::Memo<T>,
        u: [f64; NU],
        p: &P,
    ) -> [T; NX] {
        self.rhs(x, u, p)
    }

    /// [`Model::linearisation`] given the memo at `x`.
    #[inline(always)]
    fn linearisation_memo<T: Real, P: Params<T> + ?Sized>(
        &self,
        x: &[T; NX],
        _memo: &Self::Memo<T>,
        u: [f64; NU],
        p: &P,
    ) -> Linearisation<NX, T, NU> {
        self.linearisation(x, u, p)
    }

    /// The state the system rests in for parameters `p` (the paper's `h(omega)`, eq 1).
    fn rest_state(&self, p: &[f64]) -> [f64; NX];

    /// Appends derived constants to a parameter vector (e.g. the spring's rest length) so that
    /// the right-hand side need not recompute them; called once per parameter vector, never in
    /// the loop. Every method must also accept vectors that were not prepared.
    fn prepare(&self, _p: &mut Vec<f64>) {}

    /// Index of a parameter by name.
    fn parameter_index(&self, name: &str) -> Option<usize> {
        self.parameter_names().iter().position(|n| *n == name)
    }
}

#[cfg(test)]
pub(crate) mod testing {
    use super::Model;

    /// Central finite-difference Jacobians, for checking analytic ones.
    pub fn fd_jacobians<M: Model<NX, NU>, const NX: usize, const NU: usize>(
        m: &M,
        x: &[f64; NX],
        u: [f64; NU],
        p: &[f64],
    ) -> ([[f64; NX]; NX], [[f64; NU]; NX]) {
        let h = 1e-6;
        let mut jx = [[0.0; NX]; NX];
        for j in 0..NX {
            let (mut xp, mut xm) = (*x, *x);
            xp[j] += h;
            xm[j] -= h;
            let (fp, fm) = (m.f(&xp, u, p), m.f(&xm, u, p));
            for i in 0..NX {
                jx[i][j] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
        let mut ju = [[0.0; NU]; NX];
        for j in 0..NU {
            let (mut up, mut um) = (u, u);
            up[j] += h;
            um[j] -= h;
            let (fp, fm) = (m.f(x, up, p), m.f(x, um, p));
            for i in 0..NX {
                ju[i][j] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
        (jx, ju)
    }
}
