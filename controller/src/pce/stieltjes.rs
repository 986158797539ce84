//! Recurrences of arbitrary measures: "for arbitrary PDF a basis can be generated" (III.A).
//!
//! A density is discretised by a fine composite Gauss-Legendre rule and the discretised Stieltjes
//! procedure produces the monic recurrence of that discrete measure, which converges to the
//! density's recurrence as the discretisation is refined.

use super::distribution::Distribution;
use super::error::PceError;
use super::family::{Basis1d, Family, Recurrence};

/// Discretised Stieltjes procedure: the first `n` monic recurrence coefficients of the discrete
/// measure `sum_i weights[i] delta(x - nodes[i])`, weights normalised to sum 1 inside.
///
/// Works with orthonormal vectors (each `pi_k` on the nodes divided by its norm every step) so
/// nothing overflows or underflows for high degrees.
///
/// # Panics
/// If the lengths differ, a weight is negative, or the measure has fewer than `n` support
/// points (then `pi_{n-1}` vanishes on the nodes and `beta` would be 0).
pub fn stieltjes(nodes: &[f64], weights: &[f64], n: usize) -> Recurrence {
    assert_eq!(
        nodes.len(),
        weights.len(),
        "nodes and weights differ in length"
    );
    assert!(weights.iter().all(|w| *w >= 0.0), "negative weight");
    let total: f64 = weights.iter().sum();
    assert!(total > 0.0, "measure has no mass");
    let w: Vec<f64> = weights.iter().map(|x| x / total).collect();
    let inner = |a: &[f64], b: &[f64]| -> f64 {
        a.iter().zip(b).zip(&w).map(|((x, y), wi)| wi * x * y).sum()
    };
    let mut rec = Recurrence {
        alpha: Vec::with_capacity(n),
        beta: Vec::with_capacity(n),
    };
    // q_k: orthonormal polynomial k on the nodes; q_prev = q_{k-1}.
    let mut q = vec![1.0; nodes.len()];
    let mut q_prev = vec![0.0; nodes.len()];
    let mut beta = 1.0;
    for k in 0..n {
        let xq: Vec<f64> = nodes.iter().zip(&q).map(|(x, v)| x * v).collect();
        let alpha = inner(&xq, &q);
        rec.alpha.push(alpha);
        rec.beta.push(beta);
        if k + 1 == n {
            break;
        }
        let sb = beta.sqrt();
        let r: Vec<f64> = (0..nodes.len())
            .map(|i| xq[i] - alpha * q[i] - sb * q_prev[i])
            .collect();
        beta = inner(&r, &r);
        // Relative test: with the orthonormal vectors beta is O(width^2), so rounding leaves
        // ~1e-30 when the support is exhausted.
        let scale = inner(&xq, &xq).max(f64::MIN_POSITIVE);
        assert!(
            beta > 1e-24 * scale,
            "discrete measure has only {} support points, {n} coefficients requested",
            k + 1
        );
        let inv = 1.0 / beta.sqrt();
        q_prev = q;
        q = r.iter().map(|v| v * inv).collect();
    }
    rec
}

/// Gauss-Legendre nodes per subinterval of the composite rule.
const PANEL_POINTS: usize = 20;
/// Uniform panels between the graded end zones.
const UNIFORM_PANELS: usize = 200;
/// Geometrically graded panels at each end (ratio [`GRADING`]), resolving endpoint singularities
/// such as `Beta(0.5, 0.5)`'s.
const GRADED_PANELS: usize = 28;
/// Ratio of successive graded panels.
const GRADING: f64 = 0.3;
/// Relative size of `pdf(x) (1 + |x|)^(2n)` at which an infinite tail is cut.
const TAIL_TOL: f64 = 1e-20;

/// First `n` monic recurrence coefficients of the (not necessarily normalised) density `pdf` on
/// `support`: a fine composite Gauss-Legendre discretisation followed by [`stieltjes`].
///
/// The discretisation uses 20-point Gauss-Legendre panels: 200 uniform ones plus 28 geometrically
/// graded ones at each end (ratio 0.3, down to ~1e-15 of the width, the last one with an `u^4`
/// substitution) so integrable endpoint singularities are resolved as far as f64 coordinates
/// allow: smooth densities and singularities at 0 (gamma, shape < 1) ~1e-13, but near `xi = +-1`
/// the spacing of f64 limits `Beta(0.5, 0.5)` to ~2e-9 and `Beta(0.3, 1.5)` to ~3e-6 (use the
/// Askey basis there).
/// **Infinite bounds are truncated**: scanning outward from the finite bound (or 0), the support
/// is cut where `pdf(x) (1 + |x|)^(2n)` — the largest integrand the recurrence needs — has fallen
/// below `1e-20` of its maximum. Suitable for densities whose tails decay faster than any
/// polynomial (normal, gamma, ...); heavy tails have no full recurrence anyway.
///
/// Errors if the density is negative or not finite somewhere on the nodes, has no mass, or
/// its tails do not decay.
pub fn recurrence_for_density(
    pdf: &dyn Fn(f64) -> f64,
    support: (f64, f64),
    n: usize,
) -> Result<Recurrence, PceError> {
    let (lo, hi) = support;
    if lo.is_nan() || hi.is_nan() || lo >= hi {
        return Err(PceError::InvalidSupport { lo, hi });
    }
    let (lo, hi) = truncate(pdf, lo, hi, n)?;
    let (nodes, mut weights) = composite_gauss_legendre(lo, hi);
    for (x, w) in nodes.iter().zip(weights.iter_mut()) {
        let p = pdf(*x);
        if !(p.is_finite() && p >= 0.0) {
            return Err(PceError::BadDensity { value: p, at: *x });
        }
        *w *= p;
    }
    if weights.iter().sum::<f64>() <= 0.0 {
        return Err(PceError::NoMass);
    }
    Ok(stieltjes(&nodes, &weights, n))
}

/// Finite bounds: the given ones, or truncation points of infinite tails.
fn truncate(pdf: &dyn Fn(f64) -> f64, lo: f64, hi: f64, n: usize) -> Result<(f64, f64), PceError> {
    let origin = match (lo.is_finite(), hi.is_finite()) {
        (true, _) => lo,
        (false, true) => hi,
        (false, false) => 0.0,
    };
    let g = |x: f64| pdf(x) * (1.0 + x.abs()).powi(2 * n as i32);
    let cut = |dir: f64| -> Result<f64, PceError> {
        // Steps grow by 5% from 0.01: fine enough near the origin, reaching 1e20 in ~1000 steps.
        // The origin itself is skipped: a finite bound may be an integrable singularity.
        let (mut s, mut peak) = (0.01, 0.0f64);
        while s < 1e20 {
            let v = g(origin + dir * s);
            if !v.is_finite() {
                return Err(PceError::DensityNotFinite(origin + dir * s));
            }
            peak = peak.max(v);
            if peak > 0.0 && v < TAIL_TOL * peak && s > 1.0 {
                return Ok(origin + dir * s);
            }
            s *= 1.05;
        }
        Err(PceError::HeavyTail)
    };
    let lo = if lo.is_finite() { lo } else { cut(-1.0)? };
    let hi = if hi.is_finite() { hi } else { cut(1.0)? };
    Ok((lo, hi))
}

/// Nodes and weights of the composite rule on `[lo, hi]`: graded at both ends, uniform inside.
/// The two panels touching the bounds use `x = bound +- len * u^4`, which turns an endpoint
/// behaviour `(x - lo)^g` into the milder `u^(4g + 3)`.
fn composite_gauss_legendre(lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    let width = hi - lo;
    let zone = width / 8.0;
    let inner = width - 2.0 * zone;
    let mut breaks: Vec<f64> = (0..GRADED_PANELS)
        .rev()
        .map(|k| lo + zone * GRADING.powi(k as i32))
        .collect();
    breaks
        .extend((1..UNIFORM_PANELS).map(|k| lo + zone + inner * k as f64 / UNIFORM_PANELS as f64));
    breaks.extend((0..GRADED_PANELS).map(|k| hi - zone * GRADING.powi(k as i32)));
    let rule = Family::Legendre.gauss_rule(PANEL_POINTS);
    let mut nodes = Vec::with_capacity((breaks.len() + 1) * PANEL_POINTS);
    let mut weights = Vec::with_capacity(nodes.capacity());
    let mut push = |x: f64, w: f64| {
        // A node that rounds onto a bound would sample a possible singularity; its share of
        // the mass is below the resolution of f64 there anyway.
        if x > lo && x < hi {
            nodes.push(x);
            weights.push(w);
        }
    };
    let end_len = (breaks[0] - lo, hi - breaks[breaks.len() - 1]);
    for (x, wt) in rule.nodes.iter().zip(&rule.weights) {
        // u in (0, 1); the rule's weights sum to 1 over [-1, 1], i.e. du-weights on [0, 1].
        let u = 0.5 * (1.0 + x);
        let jac = 4.0 * u.powi(3) * wt;
        push(lo + end_len.0 * u.powi(4), end_len.0 * jac);
        push(hi - end_len.1 * u.powi(4), end_len.1 * jac);
    }
    for w in breaks.windows(2) {
        let (mid, half) = (0.5 * (w[0] + w[1]), 0.5 * (w[1] - w[0]));
        for (x, wt) in rule.nodes.iter().zip(&rule.weights) {
            // Rule weights sum to 1 on [-1, 1]; the panel has length 2 * half.
            push(mid + half * x, 2.0 * half * wt);
        }
    }
    (nodes, weights)
}

/// First `n` monic recurrence coefficients of the empirical measure of `samples` (equal weights).
///
/// # Panics
/// If there are fewer than `n` distinct samples.
pub fn recurrence_from_samples(samples: &[f64], n: usize) -> Recurrence {
    stieltjes(samples, &vec![1.0; samples.len()], n)
}

/// Basis of degree `degree` generated numerically from `dist.standard_pdf` on
/// `dist.standard_support` (monic polynomials, see [`recurrence_for_density`]).
///
/// The recurrence is `max(degree + 1, max_nodes)` long, so [`Basis1d::gauss_rule`] can build
/// rules with up to `max_nodes` nodes from the same measure.
pub fn arbitrary_basis(
    dist: &Distribution,
    degree: usize,
    max_nodes: usize,
) -> Result<Basis1d, PceError> {
    dist.validate()?;
    let pdf = |x: f64| dist.standard_pdf(x);
    let rec = recurrence_for_density(&pdf, dist.standard_support(), (degree + 1).max(max_nodes))?;
    Ok(Basis1d::from_recurrence(rec, degree))
}

#[cfg(test)]
mod tests {
    use super::super::quadrature::gauss_rule;
    use super::*;

    fn assert_rec_close(got: &Recurrence, want: &Recurrence, tol: f64, what: &str) {
        assert_eq!(got.len(), want.len());
        for k in 0..got.len() {
            let (a, b) = (got.alpha[k], want.alpha[k]);
            assert!(
                (a - b).abs() <= tol * (1.0 + b.abs()),
                "{what} alpha[{k}] {a} {b}"
            );
            let (a, b) = (got.beta[k], want.beta[k]);
            assert!(
                (a - b).abs() <= tol * (1.0 + b.abs()),
                "{what} beta[{k}] {a} {b}"
            );
        }
    }

    #[test]
    fn stieltjes_of_a_gauss_rule_recovers_its_recurrence() {
        // A q-point Gauss rule reproduces the first q coefficients exactly.
        let want = Family::Hermite.recurrence(12);
        let r = gauss_rule(&want, 12);
        assert_rec_close(
            &stieltjes(&r.nodes, &r.weights, 12),
            &want,
            1e-11,
            "hermite",
        );
    }

    #[test]
    fn uniform_density_gives_legendre() {
        let d = Distribution::Uniform {
            low: 2.0,
            high: 5.0,
        };
        let b = arbitrary_basis(&d, 6, 15).unwrap();
        let want = Family::Legendre.recurrence(15);
        assert_rec_close(b.recurrence(), &want, 1e-10, "uniform");
        let got = b.gauss_rule(15);
        let exact = Family::Legendre.gauss_rule(15);
        for k in 0..15 {
            assert!((got.nodes[k] - exact.nodes[k]).abs() < 1e-10);
            assert!((got.weights[k] - exact.weights[k]).abs() < 1e-10);
        }
    }

    #[test]
    fn beta_density_gives_jacobi() {
        for (a, b) in [(2.0, 3.5), (0.5, 0.5)] {
            let d = Distribution::Beta {
                alpha: a,
                beta: b,
                low: 0.0,
                high: 1.0,
            };
            let basis = arbitrary_basis(&d, 8, 10).unwrap();
            let want = d.askey_family().recurrence(10);
            // The (0.5, 0.5) density has inverse square-root endpoint singularities; the graded
            // panels resolve them to about 1e-9.
            let tol = if a < 1.0 { 1e-8 } else { 1e-10 };
            assert_rec_close(basis.recurrence(), &want, tol, "beta");
        }
    }

    #[test]
    fn normal_density_gives_hermite() {
        let d = Distribution::Normal {
            mean: 3.0,
            std: 0.2,
        };
        let basis = arbitrary_basis(&d, 7, 15).unwrap();
        // The infinite support is cut where pdf * (1+|x|)^30 < 1e-20 of its peak, far below
        // 1e-10 of any integral the recurrence needs.
        assert_rec_close(
            basis.recurrence(),
            &Family::Hermite.recurrence(15),
            1e-10,
            "normal",
        );
    }

    #[test]
    fn gamma_density_gives_laguerre() {
        for shape in [3.0, 0.6] {
            let d = Distribution::Gamma {
                shape,
                scale: 2.0,
                loc: 1.0,
            };
            let basis = arbitrary_basis(&d, 6, 8).unwrap();
            let want = d.askey_family().recurrence(8);
            assert_rec_close(basis.recurrence(), &want, 1e-8, "gamma");
        }
    }

    /// An unnormalised density on a non-standard interval: `x` on `(0, 2)` is Jacobi(0, 1)
    /// moved from `[-1, 1]` by `x = 1 + xi`, so alpha shifts by 1 and beta is unchanged.
    #[test]
    fn unnormalised_density_on_shifted_support() {
        let pdf = |x: f64| 5.0 * x;
        let got = recurrence_for_density(&pdf, (0.0, 2.0), 9).unwrap();
        let mut want = Family::Jacobi {
            alpha: 0.0,
            beta: 1.0,
        }
        .recurrence(9);
        want.alpha.iter_mut().for_each(|a| *a += 1.0);
        assert_rec_close(&got, &want, 1e-12, "triangle");
    }

    #[test]
    fn samples_give_their_empirical_moments() {
        let s = [0.0, 1.0, 2.0, 6.0];
        let r = recurrence_from_samples(&s, 2);
        // alpha_0 = mean, beta_1 = variance (population).
        assert!((r.alpha[0] - 2.25).abs() < 1e-14);
        let var = s.iter().map(|x| (x - 2.25f64).powi(2)).sum::<f64>() / 4.0;
        assert!((r.beta[1] - var).abs() < 1e-13);
    }

    #[test]
    #[should_panic(expected = "support points")]
    fn too_few_samples_panic() {
        recurrence_from_samples(&[1.0, 2.0, 2.0, 1.0], 3);
    }

    #[test]
    fn bad_density_is_an_error() {
        let neg = |x: f64| x;
        assert!(recurrence_for_density(&neg, (-1.0, 1.0), 3).is_err());
        let heavy = |x: f64| 1.0 / (1.0 + x * x);
        assert!(recurrence_for_density(&heavy, (f64::NEG_INFINITY, f64::INFINITY), 3).is_err());
        assert!(recurrence_for_density(&heavy, (1.0, 1.0), 3).is_err());
    }
}
