//! Dynamic models `x' = f(x, u, p)` with a scalar control `u` and a parameter vector `p`.
//!
//! Everything downstream (propagation, OCP, MPC) is generic over [`Model`], so a new plant only
//! needs to implement this trait. The state dimension is a const generic so that the integrator's
//! inner loop works on fixed-size arrays.

mod decay;
mod drivetrain;
pub mod lanes;

pub use decay::Decay;
pub use drivetrain::{Drivetrain, DrivetrainParams, PARAMETER_NAMES};
use lanes::{state_lane, Lanes, LinearisationLanes, ParamLanes, LANES};

/// Value and first derivatives of the right-hand side at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearisation<const NX: usize> {
    /// `f(x, u, p)`
    pub f: [f64; NX],
    /// `df/dx`, row-major: `dfdx[i][j] = d f_i / d x_j`
    pub dfdx: [[f64; NX]; NX],
    /// `df/du`
    pub dfdu: [f64; NX],
}

/// A continuous-time model with `NX` states, one control input and named parameters.
pub trait Model<const NX: usize>: Sync {
    /// Names of the entries of the parameter vector, in order.
    fn parameter_names(&self) -> &'static [&'static str];

    /// The nominal parameter vector.
    fn nominal_parameters(&self) -> Vec<f64>;

    /// Right-hand side `f(x, u, p)`.
    fn f(&self, x: &[f64; NX], u: f64, p: &[f64]) -> [f64; NX];

    /// `f` with its Jacobians. The default takes [`Model::df_dx`] and [`Model::df_du`];
    /// models override it to share common subexpressions.
    fn linearise(&self, x: &[f64; NX], u: f64, p: &[f64]) -> Linearisation<NX> {
        Linearisation {
            f: self.f(x, u, p),
            dfdx: self.df_dx(x, u, p),
            dfdu: self.df_du(x, u, p),
        }
    }

    /// [`Model::f`] at a pack of points sharing the control `u` (lane `l`: state
    /// `x[..][l]`, parameters `p.lane(l)`). The default evaluates one lane at a time; models
    /// override it with lane-wise arithmetic that vectorises.
    fn f_lanes(&self, x: &[Lanes; NX], u: f64, p: &ParamLanes) -> [Lanes; NX] {
        let mut out = [Lanes::default(); NX];
        for l in 0..LANES {
            let f = self.f(&state_lane(x, l), u, p.lane(l));
            for i in 0..NX {
                out[i].0[l] = f[i];
            }
        }
        out
    }

    /// [`Model::linearise`] at a pack of points, as [`Model::f_lanes`].
    fn linearise_lanes(&self, x: &[Lanes; NX], u: f64, p: &ParamLanes) -> LinearisationLanes<NX> {
        let mut out = LinearisationLanes::default();
        for l in 0..LANES {
            out.set_lane(l, &self.linearise(&state_lane(x, l), u, p.lane(l)));
        }
        out
    }

    /// Analytic `df/dx`.
    fn df_dx(&self, x: &[f64; NX], u: f64, p: &[f64]) -> [[f64; NX]; NX];

    /// Analytic `df/du`.
    fn df_du(&self, x: &[f64; NX], u: f64, p: &[f64]) -> [f64; NX];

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
    pub fn fd_jacobians<M: Model<NX>, const NX: usize>(
        m: &M,
        x: &[f64; NX],
        u: f64,
        p: &[f64],
    ) -> ([[f64; NX]; NX], [f64; NX]) {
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
        let (fp, fm) = (m.f(x, u + h, p), m.f(x, u - h, p));
        let ju = std::array::from_fn(|i| (fp[i] - fm[i]) / (2.0 * h));
        (jx, ju)
    }
}
