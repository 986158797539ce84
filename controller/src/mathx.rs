//! `sin`, `cos` and `exp` for a fixed-width pack of lanes, branch-free so that the compiler
//! vectorises them.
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
//!
//! [`exp_f64x4`] (the CSTR's Arrhenius rates) is fdlibm's `exp` the same way: Cody-Waite
//! reduction by `ln 2`, fdlibm's rational kernel on `[-ln2/2, ln2/2]`, and the scaling by `2^k`
//! built from exponent bits, in two factors so that subnormal results round once. It has no
//! fallback: a clamp of the argument makes overflow and underflow come out as `inf` and `0`,
//! and NaN passes through. Within 1 ulp of libm over the whole range (measured in the tests).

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

/// `1 / ln 2`.
const INV_LN2: f64 = std::f64::consts::LOG2_E;
/// `ln 2` in two parts (fdlibm's `ln2HI`, `ln2LO`): the first has 32 significant bits, so
/// `k * LN2_HI` is exact for the `|k| <= 1076` of the clamped range.
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-01;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
/// fdlibm `exp` coefficients: `r (e^r + 1) / (e^r - 1) ~ 2 + P1 r^2 + ... + P5 r^10` on
/// `[-ln2/2, ln2/2]` (Remez, error below `2^-59`).
const P1: f64 = 1.666_666_666_666_660_190_37e-01;
const P2: f64 = -2.777_777_777_701_559_338_42e-03;
const P3: f64 = 6.613_756_321_437_934_361_17e-05;
const P4: f64 = -1.653_390_220_546_525_153_90e-06;
const P5: f64 = 4.138_136_797_057_238_460_39e-08;
/// The arguments [`exp_f64x4`] clamps to: `e^710` overflows and `e^-746` rounds to zero, so
/// every argument beyond them has the same result as the bound, and `k` stays within the
/// exponent range of the two scale factors.
const EXP_MAX_ARG: f64 = 710.0;
const EXP_MIN_ARG: f64 = -746.0;
/// `ROUND + 1023`: adding it to an integer puts the integer plus the exponent bias in the low
/// mantissa bits.
const ROUND_BIASED: f64 = ROUND + 1023.0;

/// `e^x` of four lanes at once, within 1 ulp of libm (see the module docs): straight-line code
/// without a fallback. Arguments above about 709.78 give `inf`, below about -745.13 give `0`
/// (in between towards the bottom, subnormals rounded once); NaN lanes give NaN.
#[inline(always)]
pub fn exp_f64x4(x: f64x4) -> f64x4 {
    // NaN stays NaN through the clamp ([`f64x4::fast_clamp`]) and every step after it.
    let x = x.fast_clamp(f64x4::splat(EXP_MIN_ARG), f64x4::splat(EXP_MAX_ARG));
    // x = k ln2 + r with k the nearest integer to x / ln2 and |r| <= ln2/2 (a hair more when
    // the product rounds across a half-integer, which the kernel tolerates).
    let k = x.mul_add(f64x4::splat(INV_LN2), f64x4::splat(ROUND)) - f64x4::splat(ROUND);
    // `k * LN2_HI` is exact and `x` cancels against it exactly (Sterbenz), so `hi - lo` is `r`
    // to the rounding of `k * LN2_LO`.
    let hi = (-k).mul_add(f64x4::splat(LN2_HI), x);
    let lo = k * f64x4::splat(LN2_LO);
    let y = kernel_exp(hi, lo);
    // 2^k = 2^k1 2^k2 with k1, k2 about k/2: both factors are normal doubles for every k of the
    // clamped range (-1076..=1024), `y 2^k1` is exact, and the one rounding is the last
    // product's (where the result is subnormal; it overflows to inf where it should).
    let k1_shifted = k.mul_add(f64x4::splat(0.5), f64x4::splat(ROUND));
    let k1 = k1_shifted - f64x4::splat(ROUND);
    let scale1 = exponent_to_power((k1_shifted + f64x4::splat(1023.0)).to_bits());
    let scale2 = exponent_to_power(((k - k1) + f64x4::splat(ROUND_BIASED)).to_bits());
    y * scale1 * scale2
}

/// [`exp_f64x4`] on arrays.
#[inline]
pub fn exp_lanes(x: [f64; 4]) -> [f64; 4] {
    exp_f64x4(f64x4::from_array(x)).to_array()
}

/// `2^(e - 1023)` from the bits of `ROUND + e` with `0 < e < 2047` (`e` in the low mantissa
/// bits): shifting them into the exponent field drops everything above.
#[inline(always)]
fn exponent_to_power(biased: u64x4) -> f64x4 {
    f64x4::from_bits(biased << 52u32)
}

/// fdlibm's `exp` kernel: `e^r` for `r = hi - lo`, as `1 - ((lo - r c / (2 - c)) - hi)` with
/// `c = r - r^2 P(r^2)`, which keeps `lo` out of the rounding of the leading terms.
#[inline(always)]
fn kernel_exp(hi: f64x4, lo: f64x4) -> f64x4 {
    let r = hi - lo;
    let t = r * r;
    let p = t.mul_add(poly(t, P5, P4), f64x4::splat(P3));
    let p = t.mul_add(p, f64x4::splat(P2));
    let p = t.mul_add(p, f64x4::splat(P1));
    let c = (-t).mul_add(p, r);
    let one = f64x4::splat(1.0);
    one - ((lo - (r * c) / (f64x4::splat(2.0) - c)) - hi)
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

    /// Largest error in ulps of [`exp_lanes`] over `xs`, against libm (finite results only).
    fn max_exp_ulps(xs: &[f64]) -> f64 {
        let mut worst: f64 = 0.0;
        for chunk in xs.chunks(4) {
            let mut x = [0.0; 4];
            x[..chunk.len()].copy_from_slice(chunk);
            let e = exp_lanes(x);
            for l in 0..chunk.len() {
                let reference = x[l].exp();
                assert!(reference.is_finite(), "exp({}) overflows", x[l]);
                worst = worst.max(ulps(e[l], reference));
            }
        }
        worst
    }

    /// Within 1 ulp of libm over [-700, 700], densely: an even grid (step 1e-3) and random
    /// arguments at three scales.
    #[test]
    fn exp_matches_libm_over_the_normal_range() {
        let grid: Vec<f64> = (-700_000..=700_000).map(|i| i as f64 * 1e-3).collect();
        let worst = max_exp_ulps(&grid);
        assert!(worst <= 1.0, "grid: {worst} ulp");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        for range in [1.0, 50.0, 700.0] {
            let xs: Vec<f64> = (0..500_000)
                .map(|_| rng.random_range(-range..range))
                .collect();
            let worst = max_exp_ulps(&xs);
            assert!(worst <= 1.0, "|x| < {range}: {worst} ulp");
        }
    }

    /// The reduction's edges: the doubles next to `(k + 1/2) ln2`, where `k` rounds either way
    /// and `|r|` is largest, and next to `k ln2`, where `r` cancels to almost nothing.
    #[test]
    fn exp_matches_libm_at_the_reduction_edges() {
        let mut xs = Vec::new();
        for k in -1074..=1023 {
            for centre in [k as f64, k as f64 + 0.5] {
                let x = centre * std::f64::consts::LN_2;
                if !(-745.0..=709.0).contains(&x) || x == 0.0 {
                    continue;
                }
                let b = x.to_bits();
                xs.extend((0..9).map(|d| f64::from_bits(b - 4 + d)));
            }
        }
        let worst = max_exp_ulps(&xs);
        assert!(worst <= 1.0, "{worst} ulp");
    }

    /// Subnormal results (arguments below about -708.4) round once: still within 1 ulp of
    /// libm, whose ulp there is the smallest subnormal.
    #[test]
    fn exp_rounds_subnormal_results_once() {
        let xs: Vec<f64> = (0..=370_000).map(|i| -708.0 - i as f64 * 1e-4).collect();
        assert!(max_exp_ulps(&xs) <= 1.0);
        // Arguments whose results round to the smallest subnormal.
        assert_eq!(exp_lanes([-745.13, -745.1332, -700.0, -708.4])[0], 5e-324);
        assert_eq!(
            exp_lanes([-745.1332, 0.0, 0.0, 0.0])[0],
            (-745.1332f64).exp()
        );
    }

    #[test]
    fn exp_small_special_and_non_finite_arguments() {
        let half_ln2 = 0.5 * std::f64::consts::LN_2;
        let special = [
            0.0,
            -0.0,
            1e-300,
            -1e-300,
            5e-324,
            -5e-324,
            1e-17,
            -1e-17,
            1e-8,
            -1e-8,
            half_ln2,
            -half_ln2,
            1.0,
            -1.0,
            std::f64::consts::LN_2,
            709.0,
            709.78,
            // ln(f64::MAX): the largest argument with a finite result.
            709.782_712_893_383_9,
            -708.39,
            -745.0,
        ];
        assert!(max_exp_ulps(&special) <= 1.0);
        let e = exp_lanes([0.0, -0.0, 1e-300, -1e-300]);
        assert_eq!(e, [1.0; 4]);
        assert!(ulps(exp_lanes([1.0; 4])[0], std::f64::consts::E) <= 1.0);
        // Overflow to inf, underflow to +0, NaN through, each lane on its own.
        let e = exp_lanes([709.79, 710.0, 1e300, f64::INFINITY]);
        assert!(e.iter().all(|v| *v == f64::INFINITY), "{e:?}");
        let e = exp_lanes([-745.2, -746.0, -1e300, f64::NEG_INFINITY]);
        assert!(e.iter().all(|v| v.to_bits() == 0), "{e:?}");
        let e = exp_lanes([f64::NAN, 1.0, -f64::NAN, 2.0]);
        assert!(e[0].is_nan() && e[2].is_nan());
        assert!(ulps(e[1], 1f64.exp()) <= 1.0 && ulps(e[3], 2f64.exp()) <= 1.0);
    }

    /// How close to libm the vector exp is, printed for the record (`--nocapture`): the
    /// largest error in ulps and the share of results that are not libm's bit for bit.
    #[test]
    fn exp_agreement_report() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let xs: Vec<f64> = (0..1_000_000)
            .map(|_| rng.random_range(-745.0..709.7))
            .collect();
        let mut differ = 0usize;
        for chunk in xs.chunks(4) {
            let e = exp_lanes(std::array::from_fn(|l| chunk[l]));
            differ += (0..4).filter(|&l| e[l] != chunk[l].exp()).count();
        }
        let worst = max_exp_ulps(&xs);
        println!(
            "exp vs libm on [-745, 709.7]: max {worst} ulp, {:.4}% not bit-identical",
            100.0 * differ as f64 / xs.len() as f64
        );
        assert!(worst <= 1.0);
    }
}
