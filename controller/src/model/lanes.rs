//! Packs of [`LANES`] evaluation points that advance in lockstep (structure of arrays).
//!
//! The `q` collocation nodes of the decoupled propagation are independent: one RK4 stage can
//! evaluate the model at all of them at once. [`Lanes`] holds one scalar per node and applies
//! every operation lane by lane, so code written on it reads like the scalar code, rounds
//! exactly like it, and compiles to vector instructions.

use crate::mathx::sin_cos_lanes;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Points per pack: one AVX2 register of `f64`.
pub const LANES: usize = 4;

/// `[f(0), f(1), ..]` for `N >= 1`. Unlike `std::array::from_fn`, whose per-element closure
/// call the optimiser left out of line in the lane kernels (scalar code), this is a plain loop
/// that inlines and vectorises.
#[inline(always)]
pub fn build<T: Copy, const N: usize>(mut f: impl FnMut(usize) -> T) -> [T; N] {
    const { assert!(N > 0) };
    let mut out = [f(0); N];
    for (i, o) in out.iter_mut().enumerate().skip(1) {
        *o = f(i);
    }
    out
}

/// One `f64` per lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct Lanes(pub [f64; LANES]);

impl Lanes {
    /// The same value in every lane.
    #[inline(always)]
    pub fn splat(v: f64) -> Self {
        Self([v; LANES])
    }

    /// `f(a_l)` in every lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self(build(|l| f(self.0[l])))
    }

    /// `f(a_l, b_l)` in every lane.
    #[inline(always)]
    pub fn zip(self, b: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Self(build(|l| f(self.0[l], b.0[l])))
    }

    /// Square root per lane.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    /// `(sin, cos)` per lane, within 2 ulp of libm (see [`crate::mathx`]).
    #[inline(always)]
    pub fn sin_cos(self) -> (Self, Self) {
        let (s, c) = sin_cos_lanes(self.0);
        (Self(s), Self(c))
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, b: Lanes) -> Lanes {
                self.zip(b, |x, y| x $op y)
            }
        }
        impl $trait<f64> for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, b: f64) -> Lanes {
                self.map(|x| x $op b)
            }
        }
        impl $trait<Lanes> for f64 {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, b: Lanes) -> Lanes {
                b.map(|y| self $op y)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl Neg for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn neg(self) -> Lanes {
        self.map(|x| -x)
    }
}

/// [`Linearisation`](super::Linearisation) of a pack of points: the same fields, one lane per
/// point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearisationLanes<const NX: usize> {
    /// `f(x, u, p)`
    pub f: [Lanes; NX],
    /// `df/dx`, row-major
    pub dfdx: [[Lanes; NX]; NX],
    /// `df/du`
    pub dfdu: [Lanes; NX],
}

impl<const NX: usize> Default for LinearisationLanes<NX> {
    fn default() -> Self {
        let zero = Lanes::default();
        Self {
            f: [zero; NX],
            dfdx: [[zero; NX]; NX],
            dfdu: [zero; NX],
        }
    }
}

impl<const NX: usize> LinearisationLanes<NX> {
    /// Stores the linearisation of one point in lane `l`.
    #[inline]
    pub fn set_lane(&mut self, l: usize, lin: &super::Linearisation<NX>) {
        for i in 0..NX {
            self.f[i].0[l] = lin.f[i];
            self.dfdu[i].0[l] = lin.dfdu[i];
            for j in 0..NX {
                self.dfdx[i][j].0[l] = lin.dfdx[i][j];
            }
        }
    }

    /// The linearisation in lane `l`.
    pub fn lane(&self, l: usize) -> super::Linearisation<NX> {
        super::Linearisation {
            f: self.f.map(|v| v.0[l]),
            dfdx: self.dfdx.map(|row| row.map(|v| v.0[l])),
            dfdu: self.dfdu.map(|v| v.0[l]),
        }
    }
}

/// Lane `l` of a state pack.
#[inline(always)]
pub fn state_lane<const NX: usize>(x: &[Lanes; NX], l: usize) -> [f64; NX] {
    build(|i| x[i].0[l])
}

/// The parameter vectors of a pack's points, both as given (for per-point fallbacks) and
/// transposed (`get(k)` is parameter `k` of every lane). Built once, outside any loop.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamLanes {
    by_lane: [Vec<f64>; LANES],
    by_index: Vec<Lanes>,
    /// Lanes that hold real points; the rest repeat the last one.
    used: usize,
}

impl ParamLanes {
    /// Packs one to [`LANES`] parameter vectors of equal length. Unused lanes repeat the last
    /// vector, so that they compute something finite (their results are ignored).
    pub fn new(vectors: &[Vec<f64>]) -> Self {
        assert!(
            (1..=LANES).contains(&vectors.len()),
            "a pack holds 1 to {LANES} points"
        );
        let len = vectors[0].len();
        assert!(
            vectors.iter().all(|v| v.len() == len),
            "parameter vectors of a pack must have equal lengths"
        );
        let by_lane: [Vec<f64>; LANES] =
            std::array::from_fn(|l| vectors[l.min(vectors.len() - 1)].clone());
        let by_index = (0..len)
            .map(|k| Lanes(std::array::from_fn(|l| by_lane[l][k])))
            .collect();
        Self {
            by_lane,
            by_index,
            used: vectors.len(),
        }
    }

    /// Packs any number of parameter vectors, [`LANES`] at a time.
    pub fn pack_all(vectors: &[Vec<f64>]) -> Vec<Self> {
        vectors.chunks(LANES).map(Self::new).collect()
    }

    /// Overwrites the parameter vector of lane `l` (same length as before; allocates nothing).
    /// Returns `false`, changing nothing, if the length differs or `l` is out of range.
    pub fn set_lane(&mut self, l: usize, values: &[f64]) -> bool {
        if l >= LANES || values.len() != self.by_index.len() {
            return false;
        }
        self.by_lane[l].copy_from_slice(values);
        for (k, v) in values.iter().enumerate() {
            self.by_index[k].0[l] = *v;
        }
        true
    }

    /// The parameter vector of lane `l`.
    #[inline]
    pub fn lane(&self, l: usize) -> &[f64] {
        &self.by_lane[l]
    }

    /// Parameter `k` in every lane.
    #[inline(always)]
    pub fn get(&self, k: usize) -> Lanes {
        self.by_index[k]
    }

    /// Length of each parameter vector.
    #[inline]
    pub fn len(&self) -> usize {
        self.by_index.len()
    }

    /// Whether the parameter vectors are empty.
    pub fn is_empty(&self) -> bool {
        self.by_index.is_empty()
    }

    /// Number of lanes that hold real points.
    #[inline]
    pub fn used(&self) -> usize {
        self.used
    }
}
