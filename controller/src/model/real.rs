//! One set of model equations for scalars and for packs of lanes.
//!
//! [`Real`] is the handful of operations the model kernels use, implemented for `f64` (one
//! point, libm's `sin_cos` and `exp`) and for [`Lanes`] (four points in lockstep, the
//! branch-free vector `sin_cos` and `exp` of [`crate::mathx`]): the pattern of simba's
//! `SimdRealField`, which lets nalgebra write a Cholesky once for scalars and SIMD lanes, cut
//! down to what a right-hand side needs.
//! [`Params`] reads a parameter vector as the same number type. A model written against both
//! (see [`super::Drivetrain`]) has one kernel that the plant, the Monte Carlo reference and the
//! vectorised OCP all evaluate.

use super::lanes::{Lanes, ParamLanes, LANES};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// The widest [`Real`] of this module: a [`Pair`] of [`Lanes`].
pub const MAX_WIDTH: usize = 2 * LANES;

/// A real number, or a pack of them operated on lane by lane.
pub trait Real:
    Copy
    + Default
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// Points held: 1 for `f64`, [`LANES`] for [`Lanes`].
    const WIDTH: usize;

    /// `v` in every lane.
    fn splat(v: f64) -> Self;

    /// Lane `l`.
    fn lane(self, l: usize) -> f64;

    /// The value whose lane `l` is `f(l)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;

    /// Square root.
    fn sqrt(self) -> Self;

    /// `(sin, cos)`.
    fn sin_cos(self) -> (Self, Self);

    /// `e^self`: libm's for a point (`f64`), [`crate::mathx::exp_f64x4`] for packs (within
    /// 1 ulp of libm; `inf` on overflow, `0` on underflow, NaN through).
    fn exp(self) -> Self;

    /// `self a + b`, fused where the target has FMA ([`crate::mathx::fma`]).
    fn mul_add(self, a: Self, b: Self) -> Self;

    /// `(sin, cos)` of `self = a + delta` given `near = (sin a, cos a)`. A point (`f64`): libm's
    /// `sin_cos(self)`, as [`Real::sin_cos`]. Packs: the rotation of `near` by `delta`
    /// ([`crate::mathx::rotate`]), a handful of operations instead of a full reduction, where
    /// every `|delta| <= 0.1`, else `sin_cos(self)`.
    #[inline(always)]
    fn sin_cos_near(self, _near: (Self, Self), _delta: Self) -> (Self, Self) {
        self.sin_cos()
    }
}

impl Real for f64 {
    const WIDTH: usize = 1;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }

    #[inline(always)]
    fn lane(self, _l: usize) -> f64 {
        self
    }

    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }

    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }

    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }

    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        crate::mathx::fma(self, a, b)
    }
}

impl Real for Lanes {
    const WIDTH: usize = LANES;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        Lanes::splat(v)
    }

    #[inline(always)]
    fn lane(self, l: usize) -> f64 {
        Lanes::lane(&self, l)
    }

    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        Lanes::new(super::lanes::build(f))
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        Lanes::sqrt(self)
    }

    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        Lanes::sin_cos(self)
    }

    #[inline(always)]
    fn exp(self) -> Self {
        Lanes::exp(self)
    }

    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        Lanes::mul_add(self, a, b)
    }

    #[inline(always)]
    fn sin_cos_near(self, near: (Self, Self), delta: Self) -> (Self, Self) {
        Lanes::sin_cos_near(self, near, delta)
    }
}

/// Two packs side by side, operated on together: their independent dependency chains
/// interleave in one instruction stream, so a long chain (an RK4 stage's `sin_cos`, square root
/// and division) of one pack overlaps with the other's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pair<T>(pub T, pub T);

macro_rules! pair_op {
    ($trait:ident, $method:ident) => {
        impl<T: $trait<Output = T>> $trait for Pair<T> {
            type Output = Pair<T>;
            #[inline(always)]
            fn $method(self, b: Pair<T>) -> Pair<T> {
                Pair(self.0.$method(b.0), self.1.$method(b.1))
            }
        }
        impl<T: $trait<f64, Output = T>> $trait<f64> for Pair<T> {
            type Output = Pair<T>;
            #[inline(always)]
            fn $method(self, b: f64) -> Pair<T> {
                Pair(self.0.$method(b), self.1.$method(b))
            }
        }
    };
}
pair_op!(Add, add);
pair_op!(Sub, sub);
pair_op!(Mul, mul);
pair_op!(Div, div);

impl<T: Neg<Output = T>> Neg for Pair<T> {
    type Output = Pair<T>;
    #[inline(always)]
    fn neg(self) -> Pair<T> {
        Pair(-self.0, -self.1)
    }
}

impl<T: Real> Real for Pair<T> {
    const WIDTH: usize = 2 * T::WIDTH;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        Pair(T::splat(v), T::splat(v))
    }

    #[inline(always)]
    fn lane(self, l: usize) -> f64 {
        if l < T::WIDTH {
            self.0.lane(l)
        } else {
            self.1.lane(l - T::WIDTH)
        }
    }

    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        let first = T::from_fn(&mut f);
        Pair(first, T::from_fn(|l| f(l + T::WIDTH)))
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        Pair(self.0.sqrt(), self.1.sqrt())
    }

    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s0, c0) = self.0.sin_cos();
        let (s1, c1) = self.1.sin_cos();
        (Pair(s0, s1), Pair(c0, c1))
    }

    #[inline(always)]
    fn exp(self) -> Self {
        Pair(self.0.exp(), self.1.exp())
    }

    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        Pair(self.0.mul_add(a.0, b.0), self.1.mul_add(a.1, b.1))
    }

    #[inline(always)]
    fn sin_cos_near(self, near: (Self, Self), delta: Self) -> (Self, Self) {
        let (s0, c0) = self.0.sin_cos_near((near.0 .0, near.1 .0), delta.0);
        let (s1, c1) = self.1.sin_cos_near((near.0 .1, near.1 .1), delta.1);
        (Pair(s0, s1), Pair(c0, c1))
    }
}

/// A parameter vector read as numbers of type `T`: `get(k)` is parameter `k` of every point.
pub trait Params<T> {
    /// Parameter `k`.
    fn get(&self, k: usize) -> T;

    /// Length of the vector.
    fn len(&self) -> usize;

    /// Whether the vector is empty.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The parameter vector of point `l` (for models evaluated point by point).
    fn point(&self, l: usize) -> &[f64];
}

impl Params<f64> for [f64] {
    #[inline(always)]
    fn get(&self, k: usize) -> f64 {
        self[k]
    }

    #[inline(always)]
    fn len(&self) -> usize {
        <[f64]>::len(self)
    }

    #[inline(always)]
    fn point(&self, _l: usize) -> &[f64] {
        self
    }
}

impl Params<Lanes> for ParamLanes {
    #[inline(always)]
    fn get(&self, k: usize) -> Lanes {
        ParamLanes::get(self, k)
    }

    #[inline(always)]
    fn len(&self) -> usize {
        ParamLanes::len(self)
    }

    #[inline(always)]
    fn point(&self, l: usize) -> &[f64] {
        ParamLanes::lane(self, l)
    }
}

/// The parameters of two packs read as a [`Pair`].
#[derive(Clone, Copy, Debug)]
pub struct PairParams<'a, P: ?Sized>(pub &'a P, pub &'a P);

impl<T: Real, P: Params<T> + ?Sized> Params<Pair<T>> for PairParams<'_, P> {
    #[inline(always)]
    fn get(&self, k: usize) -> Pair<T> {
        Pair(self.0.get(k), self.1.get(k))
    }

    #[inline(always)]
    fn len(&self) -> usize {
        self.0.len()
    }

    #[inline(always)]
    fn point(&self, l: usize) -> &[f64] {
        if l < T::WIDTH {
            self.0.point(l)
        } else {
            self.1.point(l - T::WIDTH)
        }
    }
}

/// Point `l` of a state of [`Real`]s.
#[inline(always)]
pub fn state_point<T: Real, const NX: usize>(x: &[T; NX], l: usize) -> [f64; NX] {
    super::lanes::build(|i| x[i].lane(l))
}
