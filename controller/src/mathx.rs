//! `sin` and `cos` for a fixed-width pack of lanes, branch-free so that the compiler vectorises
//! them.
//!
//! Why this exists: the drivetrain's RK4 with sensitivities spends about half its time in libm's
//! `sincos`, one call per node and stage. libm is scalar and branches on the argument, so it
//! cannot share a vector register across the `q` nodes that advance in lockstep. This is the
//! fdlibm algorithm without its branches: Cody-Waite reduction by `pi/2` (four parts, exact
//! products), the fdlibm kernels on `[-pi/4, pi/4]`, and the quadrant applied by selects and
//! sign flips.
//!
//! Accuracy: within 2 ulp of libm for `|x| <= SIN_COS_LIMIT` (measured in the tests, also at
//! the doubles nearest to multiples of `pi/2`, where the reduction cancels most). Outside that
//! range (and for NaN and infinities) the pack falls back to libm, lane by lane.

// The constants are fdlibm's, digit for digit as published; they round to the intended doubles.
#![allow(clippy::excessive_precision)]

use wide::{f64x4, u64x4};

/// Largest `|x|` the vector path serves; larger or non-finite lanes use libm. Below `2^20 pi/2`
/// the products `k * PIO2_i` are exact, which the reduction's accuracy relies on.
pub const SIN_COS_LIMIT: f64 = 1.0e6;

/// `2 / pi`.
const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
/// `1.5 * 2^52`: adding it rounds to an integer held in the low mantissa bits.
const ROUND: f64 = 6_755_399_441_055_744.0;
/// `pi/2` in four parts (fdlibm's `pio2_1`, `pio2_2`, `pio2_3`, `pio2_3t`): the first three
/// have 33 significant bits, so `k * PIO2_i` is exact for `|k| < 2^20`.
const PIO2_1: f64 = 1.570_796_326_734_125_614_17e+00;
const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11;
const PIO2_3: f64 = 2.022_266_248_711_166_455_80e-21;
const PIO2_4: f64 = 8.478_427_660_368_899_569_97e-32;

/// fdlibm `__kernel_sin` coefficients: `sin r ~ r + S1 r^3 + ... + S6 r^13` on `[-pi/4, pi/4]`.
const S1: f64 = -1.666_666_666_666_663_243_48e-01;
const S2: f64 = 8.333_333_333_322_489_461_24e-03;
const S3: f64 = -1.984_126_982_985_794_931_34e-04;
const S4: f64 = 2.755_731_370_707_006_767_89e-06;
const S5: f64 = -2.505_076_025_340_686_341_95e-08;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;

/// fdlibm `__kernel_cos` coefficients: `cos r ~ 1 - r^2/2 + C1 r^4 + ... + C6 r^14`.
const C1: f64 = 4.166_666_666_666_660_190_37e-02;
const C2: f64 = -1.388_888_888_887_410_957_49e-03;
const C3: f64 = 2.480_158_728_947_672_941_78e-05;
const C4: f64 = -2.755_731_435_139_066_330_35e-07;
const C5: f64 = 2.087_572_321_298_174_827_90e-09;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// `a b + c`, fused where the target has FMA (one rounding, shorter dependency chains) and
/// plain otherwise (where `f64::mul_add` would be a slow software fallback).
#[inline(always)]
pub fn fma(a: f64, b: f64, c: f64) -> f64 {
    #[cfg(target_feature = "fma")]
    {
        a.mul_add(b, c)
    }
    #[cfg(not(target_feature = "fma"))]
    {
        a * b + c
    }
}

/// Largest `|delta|` [`rotate`] serves: there the Taylor series below are exact to below
/// `1e-17` (the first omitted terms, `delta^11 / 11!` and `delta^10 / 10!`).
pub const ROTATE_LIMIT: f64 = 0.1;

/// `(sin(a + delta), cos(a + delta))` from `sin a`, `cos a` by the angle-addition formulas,
/// with `sin delta`, `cos delta` from their Taylor series to degree 9 and 8 (valid for
/// `|delta| <=` [`ROTATE_LIMIT`]). An integrator's stages sit a small step from where the step
/// began, so their angles' sine and cosine are rotations of the start's, at a fifth of the
/// cost of a reduction and the two kernels.
#[inline(always)]
pub fn rotate(sin: f64x4, cos: f64x4, delta: f64x4) -> (f64x4, f64x4) {
    let d2 = delta * delta;
    let s = poly(d2, 1.0 / 362_880.0, -1.0 / 5040.0)
        .mul_add(d2, f64x4::splat(1.0 / 120.0))
        .mul_add(d2, f64x4::splat(-1.0 / 6.0))
        * d2;
    let sin_d = s.mul_add(delta, delta);
    let cos_d = poly(d2, 1.0 / 40_320.0, -1.0 / 720.0)
        .mul_add(d2, f64x4::splat(1.0 / 24.0))
        .mul_add(d2, f64x4::splat(-0.5))
        .mul_add(d2, f64x4::splat(1.0));
    (
        sin.mul_add(cos_d, cos * sin_d),
        cos.mul_add(cos_d, -(sin * sin_d)),
    )
}

/// `(sin x, cos x)` of four lanes at once, within 2 ulp of libm (see the module docs). The
/// arithmetic is `wide::f64x4`, one AVX register per value on an AVX target.
#[inline(always)]
pub fn sin_cos_f64x4(x: f64x4) -> (f64x4, f64x4) {
    let (sin, cos) = sin_cos_reduced(x);
    // One well-predicted branch per pack, never taken in the controller (angles of tens of rad).
    let unserved = x.abs().simd_le(f64x4::splat(SIN_COS_LIMIT));
    if unserved.to_bitmask() != 0b1111 {
        return fall_back_to_libm(x, sin, cos);
    }
    (sin, cos)
}

/// [`sin_cos_f64x4`] on arrays.
#[inline]
pub fn sin_cos_lanes(x: [f64; 4]) -> ([f64; 4], [f64; 4]) {
    let (s, c) = sin_cos_f64x4(f64x4::from_array(x));
    (s.to_array(), c.to_array())
}

/// Whether the vector path serves `x` (false for NaN and infinities).
#[inline(always)]
fn served(x: f64) -> bool {
    x.abs() <= SIN_COS_LIMIT
}

#[cold]
#[inline(never)]
fn fall_back_to_libm(x: f64x4, sin: f64x4, cos: f64x4) -> (f64x4, f64x4) {
    let (x, mut sin, mut cos) = (x.to_array(), sin.to_array(), cos.to_array());
    for l in 0..4 {
        if !served(x[l]) {
            (sin[l], cos[l]) = x[l].sin_cos();
        }
    }
    (f64x4::from_array(sin), f64x4::from_array(cos))
}

/// The vector path: straight-line code, selects instead of branches.
#[inline(always)]
fn sin_cos_reduced(x: f64x4) -> (f64x4, f64x4) {
    // x = k pi/2 + r with k the nearest integer to x 2/pi and |r| <= pi/4 (a hair more when the
    // product rounds across a half-integer, which the kernels tolerate).
    let shifted = x.mul_add(f64x4::splat(FRAC_2_PI), f64x4::splat(ROUND));
    let k = shifted - f64x4::splat(ROUND);
    let quadrant = shifted.to_bits();
    // Each step is exact while it cancels (Sterbenz; the first three products are exact), so
    // `r` keeps full relative precision even for x next to a multiple of pi/2.
    let minus_k = -k;
    let r = minus_k.mul_add(f64x4::splat(PIO2_1), x);
    let r = minus_k.mul_add(f64x4::splat(PIO2_2), r);
    let r = minus_k.mul_add(f64x4::splat(PIO2_3), r);
    let r = minus_k.mul_add(f64x4::splat(PIO2_4), r);
    let (s, c) = (kernel_sin(r), kernel_cos(r));
    // Rotate by k quarter turns: swap for odd k, then flip signs.
    let one = u64x4::splat(1);
    let odd = f64x4::from_bits((quadrant & one).simd_eq(one));
    let (s, c) = (odd.select(c, s), odd.select(s, c));
    let sign = u64x4::splat(1 << 63);
    let sin_sign = (quadrant << 62u32) & sign;
    let cos_sign = ((quadrant + one) << 62u32) & sign;
    (
        f64x4::from_bits(s.to_bits() ^ sin_sign),
        f64x4::from_bits(c.to_bits() ^ cos_sign),
    )
}

/// `a z + b` with splatted constants.
#[inline(always)]
fn poly(z: f64x4, a: f64, b: f64) -> f64x4 {
    z.mul_add(f64x4::splat(a), f64x4::splat(b))
}

/// fdlibm `__kernel_sin(r, 0, 1)`.
#[inline(always)]
fn kernel_sin(r: f64x4) -> f64x4 {
    let z = r * r;
    let w = z * z;
    let p = z.mul_add(poly(z, S4, S3), f64x4::splat(S2)) + z * w * poly(z, S6, S5);
    let v = z * r;
    v.mul_add(z.mul_add(p, f64x4::splat(S1)), r)
}

/// fdlibm `__kernel_cos(r, 0)`: `1 - z/2` is formed so that its rounding error is recovered.
#[inline(always)]
fn kernel_cos(r: f64x4) -> f64x4 {
    let z = r * r;
    let w = z * z;
    let p = z * z.mul_add(poly(z, C3, C2), f64x4::splat(C1))
        + w * w * z.mul_add(poly(z, C6, C5), f64x4::splat(C4));
    let one = f64x4::splat(1.0);
    let hz = z * f64x4::splat(0.5);
    let one_minus_hz = one - hz;
    one_minus_hz + z.mul_add(p, (one - one_minus_hz) - hz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::FRAC_PI_2;

    /// Distance in units of the last place of `reference`.
    fn ulps(value: f64, reference: f64) -> f64 {
        let ulp = if reference == 0.0 {
            f64::MIN_POSITIVE
        } else {
            let b = reference.abs().to_bits();
            f64::from_bits(b + 1) - f64::from_bits(b)
        };
        (value - reference).abs() / ulp
    }

    /// Largest error in ulps of the vector path over `xs`, against libm.
    fn max_ulps(xs: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        for chunk in xs.chunks(4) {
            let mut x = [0.0; 4];
            x[..chunk.len()].copy_from_slice(chunk);
            let (s, c) = sin_cos_lanes(x);
            for l in 0..chunk.len() {
                let (rs, rc) = x[l].sin_cos();
                worst = worst.max(ulps(s[l], rs)).max(ulps(c[l], rc));
            }
        }
        worst
    }

    #[test]
    fn matches_libm_on_random_arguments() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for range in [1.0, 30.0, 1e3, 1e4, SIN_COS_LIMIT] {
            let xs: Vec<f64> = (0..200_000)
                .map(|_| rng.random_range(-range..range))
                .collect();
            let worst = max_ulps(&xs);
            assert!(worst <= 2.0, "|x| < {range}: {worst} ulp");
        }
    }

    #[test]
    fn matches_libm_next_to_multiples_of_half_pi() {
        // The doubles nearest to k pi/2 (and their neighbours) are where the reduction cancels
        // most: sin or cos there is tiny and needs every bit of r.
        let limit = (SIN_COS_LIMIT / FRAC_PI_2) as i64;
        let mut xs = Vec::new();
        let mut k = 1;
        while k < limit {
            let x = k as f64 * FRAC_PI_2;
            let b = x.to_bits();
            for d in 0..7 {
                xs.push(f64::from_bits(b - 3 + d));
                xs.push(-f64::from_bits(b - 3 + d));
            }
            // Every k up to 1e5, then a sparser sweep up to the limit.
            k += if k < 100_000 { 1 } else { 37 };
        }
        let worst = max_ulps(&xs);
        assert!(worst <= 2.0, "{worst} ulp");
    }

    /// The rotation of `(sin a, cos a)` by small angles agrees with libm at `a + delta` to
    /// 4e-16 (the rounding of the few operations), up to the limit it serves.
    #[test]
    fn rotation_matches_libm() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut worst: f64 = 0.0;
        for _ in 0..200_000 {
            let a: [f64; 4] = std::array::from_fn(|_| rng.random_range(-30.0..30.0));
            let d: [f64; 4] =
                std::array::from_fn(|_| rng.random_range(-ROTATE_LIMIT..ROTATE_LIMIT));
            let (s, c) = (a.map(f64::sin), a.map(f64::cos));
            let (rs, rc) = rotate(f64x4::from(s), f64x4::from(c), f64x4::from(d));
            let (rs, rc) = (rs.to_array(), rc.to_array());
            for l in 0..4 {
                let (ws, wc) = (a[l] + d[l]).sin_cos();
                // The angle a + d itself rounds: compare at the exact sum's neighbourhood.
                let slack = (a[l] + d[l]).abs() * f64::EPSILON;
                worst = worst.max(((rs[l] - ws).abs() - slack).max(0.0));
                worst = worst.max(((rc[l] - wc).abs() - slack).max(0.0));
            }
        }
        assert!(worst <= 4e-16, "{worst:e}");
    }

    /// The bound the model kernels rely on: an absolute error of at most 1e-15 against libm
    /// (sin and cos lie in [-1, 1], so 2 ulp is at most 4.4e-16), over the angles a drivetrain
    /// reaches and far beyond.
    #[test]
    fn absolute_error_is_below_1e_15() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut worst: f64 = 0.0;
        for range in [4.0, 100.0, SIN_COS_LIMIT] {
            for _ in 0..100_000 {
                let x: [f64; 4] = std::array::from_fn(|_| rng.random_range(-range..range));
                let (s, c) = sin_cos_lanes(x);
                for l in 0..4 {
                    let (rs, rc) = x[l].sin_cos();
                    worst = worst.max((s[l] - rs).abs()).max((c[l] - rc).abs());
                }
            }
        }
        assert!(worst <= 1e-15, "{worst:e}");
    }

    #[test]
    fn small_and_special_arguments() {
        let tiny = [
            0.0,
            -0.0,
            1e-300,
            -1e-300,
            5e-324,
            1e-8,
            -1e-8,
            std::f64::consts::FRAC_PI_4,
        ];
        assert!(max_ulps(&tiny) <= 1.0);
        let (s, c) = sin_cos_lanes([0.0, -0.0, 1e-300, 1e-8]);
        assert_eq!(s[0].to_bits(), 0.0f64.to_bits());
        assert_eq!(c[0], 1.0);
        assert_eq!(s[2], 1e-300);
        // Out of range and non-finite lanes take libm's answer, the others are unaffected.
        let x = [2e6, f64::NAN, f64::INFINITY, 1.0];
        let (s, c) = sin_cos_lanes(x);
        assert_eq!((s[0], c[0]), 2e6f64.sin_cos());
        assert!(s[1].is_nan() && c[1].is_nan() && s[2].is_nan() && c[2].is_nan());
        assert!(ulps(s[3], 1f64.sin()) <= 1.0 && ulps(c[3], 1f64.cos()) <= 1.0);
        let big = [1.5e6, -3e7, 1e300, -1e18];
        assert_eq!(sin_cos_lanes(big).0, big.map(f64::sin));
    }
}
