//! Packs of [`LANES`] evaluation points that advance in lockstep (structure of arrays).
//!
//! The `q` collocation nodes of the decoupled propagation are independent: one RK4 stage can
//! evaluate the model at all of them at once. [`Lanes`] holds one scalar per node and applies
//! every operation lane by lane, so code written on it reads like the scalar code. It is a
//! `wide::f64x4`: one AVX register on an AVX target, so the vector code does not depend on the
//! optimiser's choices (left to itself, it split four-lane arrays into halves).

use crate::mathx::{exp_f64x4, sin_cos_f64x4};
use std::ops::{Add, Div, Mul, Neg, Sub};
use wide::f64x4;

/// Points per pack: one AVX2 register of `f64`.
pub const LANES: usize = 4;

/// `[f(0), f(1), ..]` for `N >= 1`: a plain loop that inlines (the lane kernels' small arrays).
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
#[derive(Clone, Copy, Default, PartialEq)]
#[repr(transparent)]
pub struct Lanes(f64x4);

/// A slice of `B x A` blocks of packs seen as its `f64` lanes (row-major blocks, lane `i` of
/// entry `[b][a]` of block `k` at `((k B + b) A + a) LANES + i`).
#[inline(always)]
pub fn flat_blocks_mut<const A: usize, const B: usize>(
    blocks: &mut [[[Lanes; A]; B]],
) -> &mut [f64] {
    let len = blocks.len() * A * B * LANES;
    // SAFETY: `Lanes` is `repr(transparent)` over `f64x4`, four `f64` without padding, and
    // arrays of it have no padding either; the slice covers exactly the blocks' memory.
    unsafe { std::slice::from_raw_parts_mut(blocks.as_mut_ptr().cast::<f64>(), len) }
}

impl std::fmt::Debug for Lanes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Lanes({:?})", self.to_array())
    }
}

impl Lanes {
    /// The lanes `v`.
    #[inline(always)]
    pub fn new(v: [f64; LANES]) -> Self {
        Self(f64x4::from_array(v))
    }

    /// The same value in every lane.
    #[inline(always)]
    pub fn splat(v: f64) -> Self {
        Self(f64x4::splat(v))
    }

    /// The lanes as an array.
    #[inline(always)]
    pub fn to_array(self) -> [f64; LANES] {
        self.0.to_array()
    }

    /// Lane `l`, read in place (by reference, so that a pack in memory is read with one scalar
    /// load instead of a copy to the stack and back).
    #[inline(always)]
    pub fn lane(&self, l: usize) -> f64 {
        self.0.as_array()[l]
    }

    /// Sets lane `l`.
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, v: f64) {
        let mut a = self.0.to_array();
        a[l] = v;
        self.0 = f64x4::from_array(a);
    }

    /// `f(a_l)` in every lane.
    #[inline(always)]
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let a = self.to_array();
        Self::new(build(|l| f(a[l])))
    }

    /// Square root per lane.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        Self(self.0.sqrt())
    }

    /// `self a + b` per lane for a scalar `a`, fused where the target has FMA.
    #[inline(always)]
    pub fn mul_add_scalar(self, a: f64, b: Self) -> Self {
        Self(self.0.mul_add(f64x4::splat(a), b.0))
    }

    /// `self a + b` per lane, fused where the target has FMA.
    #[inline(always)]
    pub fn mul_add(self, a: Self, b: Self) -> Self {
        Self(self.0.mul_add(a.0, b.0))
    }

    /// `(sin, cos)` of `self = a + delta` from `near = (sin a, cos a)`: the rotation
    /// [`crate::mathx::rotate`] where every `|delta| <= 0.1`, else [`Lanes::sin_cos`] of `self`.
    #[inline(always)]
    pub fn sin_cos_near(self, near: (Self, Self), delta: Self) -> (Self, Self) {
        let small = delta
            .0
            .abs()
            .simd_le(f64x4::splat(crate::mathx::ROTATE_LIMIT));
        if small.to_bitmask() != 0b1111 {
            return self.sin_cos();
        }
        let (s, c) = crate::mathx::rotate(near.0 .0, near.1 .0, delta.0);
        (Self(s), Self(c))
    }

    /// The transpose of four packs seen as a `4 x 4` matrix (pack `i`, lane `l` to pack `l`,
    /// lane `i`).
    #[inline(always)]
    pub fn transpose(rows: [Self; LANES]) -> [Self; LANES] {
        f64x4::transpose(rows.map(|r| r.0)).map(Self)
    }

    /// The sum of the lanes, pairwise.
    #[inline(always)]
    pub fn sum(self) -> f64 {
        let a = self.to_array();
        (a[0] + a[1]) + (a[2] + a[3])
    }

    /// `(sin, cos)` per lane, within 2 ulp of libm (see [`crate::mathx`]).
    #[inline(always)]
    pub fn sin_cos(self) -> (Self, Self) {
        let (s, c) = sin_cos_f64x4(self.0);
        (Self(s), Self(c))
    }

    /// `e^x` per lane, within 1 ulp of libm (see [`crate::mathx::exp_f64x4`]).
    #[inline(always)]
    pub fn exp(self) -> Self {
        Self(exp_f64x4(self.0))
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl $trait for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, b: Lanes) -> Lanes {
                Lanes(self.0 $op b.0)
            }
        }
        impl $trait<f64> for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, b: f64) -> Lanes {
                Lanes(self.0 $op f64x4::splat(b))
            }
        }
        impl $trait<Lanes> for f64 {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, b: Lanes) -> Lanes {
                Lanes(f64x4::splat(self) $op b.0)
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
        Lanes(-self.0)
    }
}

/// Lane `l` of a state pack.
#[inline(always)]
pub fn state_lane<const NX: usize>(x: &[Lanes; NX], l: usize) -> [f64; NX] {
    build(|i| x[i].lane(l))
}

/// The longest parameter vector a [`ParamLanes`] holds (the drivetrain's prepared vector has
/// thirteen entries, the CSTR's twenty-eight).
pub const MAX_PARAMETERS: usize = 32;

/// The parameter vectors of a pack's points, both as given (for per-point fallbacks) and
/// transposed (`get(k)` is parameter `k` of every lane). Built once, outside any loop. The
/// transposed vectors live in a fixed-size array, so that a model kernel's reads of its
/// constants (fixed indices, in every RK4 stage) need no bounds check and no pointer chase.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamLanes {
    by_lane: [Vec<f64>; LANES],
    by_index: [Lanes; MAX_PARAMETERS],
    len: usize,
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
        assert!(
            len <= MAX_PARAMETERS,
            "a pack holds parameter vectors of at most {MAX_PARAMETERS} entries"
        );
        let by_lane: [Vec<f64>; LANES] =
            std::array::from_fn(|l| vectors[l.min(vectors.len() - 1)].clone());
        let mut by_index = [Lanes::default(); MAX_PARAMETERS];
        for (k, v) in by_index.iter_mut().take(len).enumerate() {
            *v = Lanes::new(std::array::from_fn(|l| by_lane[l][k]));
        }
        Self {
            by_lane,
            by_index,
            len,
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
        if l >= LANES || values.len() != self.len {
            return false;
        }
        self.by_lane[l].copy_from_slice(values);
        for (k, v) in values.iter().enumerate() {
            self.by_index[k].set_lane(l, *v);
        }
        true
    }

    /// The parameter vector of lane `l`.
    #[inline]
    pub fn lane(&self, l: usize) -> &[f64] {
        &self.by_lane[l]
    }

    /// Parameter `k` in every lane (`k <` [`ParamLanes::len`]).
    #[inline(always)]
    pub fn get(&self, k: usize) -> Lanes {
        debug_assert!(k < self.len, "parameter {k} of {}", self.len);
        self.by_index[k]
    }

    /// Length of each parameter vector.
    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the parameter vectors are empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Number of lanes that hold real points.
    #[inline]
    pub fn used(&self) -> usize {
        self.used
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pack reads each lane's parameters back, and refuses vectors longer than its array.
    #[test]
    fn packs_hold_up_to_max_parameters() {
        let vectors: Vec<Vec<f64>> = (0..3)
            .map(|l| (0..MAX_PARAMETERS).map(|k| (10 * l + k) as f64).collect())
            .collect();
        let pack = ParamLanes::new(&vectors);
        assert_eq!(pack.len(), MAX_PARAMETERS);
        for k in 0..MAX_PARAMETERS {
            // The unused fourth lane repeats the last vector.
            assert_eq!(
                pack.get(k).to_array(),
                [k, 10 + k, 20 + k, 20 + k].map(|v| v as f64)
            );
        }
        let too_long = vec![vec![0.0; MAX_PARAMETERS + 1]];
        assert!(std::panic::catch_unwind(|| ParamLanes::new(&too_long)).is_err());
    }
}
