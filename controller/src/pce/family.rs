//! Univariate orthogonal polynomial families (three-term recurrences) and univariate bases.
//!
//! Every measure here is a *probability* measure, so `<phi_0^2> = 1` and the moments of eq. (6)
//! come straight out of the coefficients.

use super::distribution::Distribution;
use super::quadrature::{gauss_rule, GaussRule};

/// A Wiener-Askey family, in its standard variable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Family {
    /// Legendre polynomials, orthogonal for `U(-1, 1)`.
    Legendre,
    /// Probabilists' Hermite polynomials, orthogonal for `N(0, 1)`.
    Hermite,
    /// Generalised Laguerre `L_n^(alpha)`, orthogonal for `Gamma(alpha + 1, 1)`.
    Laguerre { alpha: f64 },
    /// Jacobi `P_n^(alpha, beta)`, orthogonal for `(1-x)^alpha (1+x)^beta` on `[-1, 1]`.
    Jacobi { alpha: f64, beta: f64 },
}

/// Monic three-term recurrence
/// `pi_{n+1}(x) = (x - alpha[n]) pi_n(x) - beta[n] pi_{n-1}(x)`, `pi_0 = 1`, `pi_{-1} = 0`,
/// for a *probability* measure (`beta[0] = 1` = total mass).
///
/// The norm of `pi_n` is `beta[0] * beta[1] * ... * beta[n]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Recurrence {
    /// `alpha[n]`, n = 0, 1, ...
    pub alpha: Vec<f64>,
    /// `beta[n]`, n = 0, 1, ...; `beta[0]` is the total mass.
    pub beta: Vec<f64>,
}

impl Recurrence {
    /// Number of coefficient pairs.
    pub fn len(&self) -> usize {
        self.alpha.len().min(self.beta.len())
    }

    /// `true` when there are no coefficients.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `<pi_n^2> = beta[0] ... beta[n]` for `n = 0..count`. Panics if `count > len()`.
    pub fn monic_norms(&self, count: usize) -> Vec<f64> {
        assert!(
            count <= self.len(),
            "recurrence too short for {count} norms"
        );
        self.beta[..count]
            .iter()
            .scan(1.0, |acc, b| {
                *acc *= b;
                Some(*acc)
            })
            .collect()
    }
}

impl Family {
    /// The first `n` monic recurrence coefficients (`alpha[0..n]`, `beta[0..n]`), in closed form.
    ///
    /// Parameters must satisfy `alpha, beta > -1` (guaranteed for families built from a
    /// validated [`Distribution`]).
    pub fn recurrence(&self, n: usize) -> Recurrence {
        let (alpha, beta) = (0..n).map(|k| self.coefficients(k)).unzip();
        Recurrence { alpha, beta }
    }

    /// `(alpha_k, beta_k)` of the monic recurrence of the probability measure.
    fn coefficients(&self, k: usize) -> (f64, f64) {
        let n = k as f64;
        if k == 0 {
            // beta_0 is the mass of a probability measure; alpha_0 is its mean.
            let mean = match *self {
                Self::Legendre | Self::Hermite => 0.0,
                Self::Laguerre { alpha } => alpha + 1.0,
                Self::Jacobi { alpha, beta } => (beta - alpha) / (alpha + beta + 2.0),
            };
            return (mean, 1.0);
        }
        match *self {
            Self::Legendre => (0.0, n * n / (4.0 * n * n - 1.0)),
            Self::Hermite => (0.0, n),
            Self::Laguerre { alpha } => (2.0 * n + alpha + 1.0, n * (n + alpha)),
            Self::Jacobi { alpha: a, beta: b } => {
                let s = 2.0 * n + a + b;
                let al = (b * b - a * a) / (s * (s + 2.0));
                // n = 1: the general formula has (n+a+b)/(2n+a+b-1) = 0/0 when a+b = -1.
                let be = if k == 1 {
                    4.0 * (1.0 + a) * (1.0 + b) / ((2.0 + a + b).powi(2) * (3.0 + a + b))
                } else {
                    4.0 * n * (n + a) * (n + b) * (n + a + b) / (s * s * (s + 1.0) * (s - 1.0))
                };
                (al, be)
            }
        }
    }

    /// Gauss rule with `q` nodes for this family's probability measure.
    pub fn gauss_rule(&self, q: usize) -> GaussRule {
        gauss_rule(&self.recurrence(q), q)
    }

    /// Classical three-term recurrence `phi_{k+1} = (a_k x + b_k) phi_k - c_k phi_{k-1}`.
    fn classical_step(&self, k: usize) -> Step {
        let n = k as f64;
        match *self {
            Self::Legendre => Step {
                a: (2.0 * n + 1.0) / (n + 1.0),
                b: 0.0,
                c: n / (n + 1.0),
            },
            Self::Hermite => Step {
                a: 1.0,
                b: 0.0,
                c: n,
            },
            Self::Laguerre { alpha } => Step {
                a: -1.0 / (n + 1.0),
                b: (2.0 * n + 1.0 + alpha) / (n + 1.0),
                c: (n + alpha) / (n + 1.0),
            },
            Self::Jacobi { alpha: a, beta: b } if k == 0 => Step {
                // P_1 = ((a+b+2) x + (a-b)) / 2; the general step divides by a+b, possibly 0.
                a: 0.5 * (a + b + 2.0),
                b: 0.5 * (a - b),
                c: 0.0,
            },
            Self::Jacobi { alpha: a, beta: b } => {
                let s = 2.0 * n + a + b;
                let den = 2.0 * (n + 1.0) * (n + a + b + 1.0) * s;
                Step {
                    a: (s + 1.0) * (s + 2.0) * s / den,
                    b: (s + 1.0) * (a * a - b * b) / den,
                    c: 2.0 * (n + a) * (n + b) * (s + 2.0) / den,
                }
            }
        }
    }

    /// Closed-form `<phi_n^2>` of the classical polynomial under the probability measure.
    fn classical_norm(&self, k: usize) -> f64 {
        let n = k as f64;
        // Pochhammer (x)_k = x (x+1) ... (x+k-1); keeps the norms rational in the parameters.
        let rising = |x: f64, k: usize| (0..k).map(|i| x + i as f64).product::<f64>();
        let factorial = rising(1.0, k);
        match *self {
            Self::Legendre => 1.0 / (2.0 * n + 1.0),
            Self::Hermite => factorial,
            // Gamma(n+a+1) / (n! Gamma(a+1)).
            Self::Laguerre { alpha } => rising(alpha + 1.0, k) / factorial,
            Self::Jacobi { .. } if k == 0 => 1.0,
            // h_n / h_0 with h_n = 2^(a+b+1) Gamma(n+a+1) Gamma(n+b+1)
            //                     / ((2n+a+b+1) n! Gamma(n+a+b+1)).
            Self::Jacobi { alpha: a, beta: b } => {
                rising(a + 1.0, k) * rising(b + 1.0, k)
                    / ((2.0 * n + a + b + 1.0) * factorial * rising(a + b + 2.0, k - 1))
            }
        }
    }
}

/// One step `phi_{k+1} = (a x + b) phi_k - c phi_{k-1}`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Step {
    a: f64,
    b: f64,
    c: f64,
}

/// One univariate basis `phi_0..phi_degree` with `phi_0 = 1` and exact norms `<phi_k^2>` under a
/// probability measure.
#[derive(Clone, Debug)]
pub struct Basis1d {
    steps: Vec<Step>,
    norms: Vec<f64>,
    rec: Recurrence,
    family: Option<Family>,
}

impl Basis1d {
    /// Classical normalisation of `family`: Legendre `P_n` (norm `1/(2n+1)` under `U(-1,1)`),
    /// probabilists' Hermite `He_n` (norm `n!`), Laguerre `L_n^(alpha)` (norm
    /// `Gamma(n+alpha+1)/(n! Gamma(alpha+1))`), Jacobi `P_n^(a,b)` (norm under the normalised
    /// Jacobi probability measure). Norms are exact closed forms.
    pub fn classical(family: Family, degree: usize) -> Self {
        Self {
            steps: (0..degree).map(|k| family.classical_step(k)).collect(),
            norms: (0..=degree).map(|k| family.classical_norm(k)).collect(),
            rec: family.recurrence(degree + 1),
            family: Some(family),
        }
    }

    /// Monic polynomials of an arbitrary probability measure given by its recurrence; norms are
    /// products of `beta`.
    ///
    /// Panics if `rec` has fewer than `degree + 1` coefficients (the norm of `pi_degree` needs
    /// `beta[degree]`). Longer recurrences are kept for [`Basis1d::gauss_rule`].
    pub fn from_recurrence(rec: Recurrence, degree: usize) -> Self {
        assert!(
            rec.len() > degree,
            "recurrence has {} coefficients, degree {degree} needs {}",
            rec.len(),
            degree + 1
        );
        Self {
            steps: (0..degree)
                .map(|k| Step {
                    a: 1.0,
                    b: -rec.alpha[k],
                    c: rec.beta[k],
                })
                .collect(),
            norms: rec.monic_norms(degree + 1),
            rec,
            family: None,
        }
    }

    /// Highest polynomial degree.
    pub fn degree(&self) -> usize {
        self.steps.len()
    }

    /// `out[k] = phi_k(x)` for `k < out.len()`; allocation-free (real-time path).
    ///
    /// `out.len()` is normally `degree + 1`; shorter slices get the leading polynomials only.
    /// Panics if `out.len() > degree + 1`.
    pub fn eval_into(&self, x: f64, out: &mut [f64]) {
        assert!(out.len() <= self.degree() + 1, "output longer than basis");
        let Some(first) = out.first_mut() else {
            return;
        };
        *first = 1.0;
        let (mut prev, mut cur) = (0.0, 1.0);
        for (slot, s) in out[1..].iter_mut().zip(&self.steps) {
            let next = (s.a * x + s.b) * cur - s.c * prev;
            (prev, cur) = (cur, next);
            *slot = next;
        }
    }

    /// `phi_k(x)` for `k = 0..=degree` (allocating convenience).
    pub fn eval(&self, x: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.degree() + 1];
        self.eval_into(x, &mut out);
        out
    }

    /// `<phi_k^2>`, k = 0..=degree.
    pub fn norms(&self) -> &[f64] {
        &self.norms
    }

    /// Monic recurrence of the measure: at least `degree + 1` coefficients, more for an
    /// arbitrary basis built for larger Gauss rules.
    pub fn recurrence(&self) -> &Recurrence {
        &self.rec
    }

    /// The Askey family, for a classical basis.
    pub fn family(&self) -> Option<Family> {
        self.family
    }

    /// Gauss rule with `q` nodes for this basis's measure: any `q` for a classical basis (closed
    /// form recurrence), otherwise from the stored recurrence. Panics if that is shorter than `q`.
    pub fn gauss_rule(&self, q: usize) -> GaussRule {
        match self.family {
            Some(f) => f.gauss_rule(q),
            None => gauss_rule(&self.rec, q),
        }
    }
}

/// Classical basis of `dist.askey_family()`, in the standard variable.
pub fn askey_basis(dist: &Distribution, degree: usize) -> Basis1d {
    Basis1d::classical(dist.askey_family(), degree)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    const XS: [f64; 6] = [-0.9, -0.31, 0.0, 0.27, 0.66, 1.7];

    #[test]
    fn legendre_p3_closed_form() {
        let b = Basis1d::classical(Family::Legendre, 4);
        for x in XS {
            let p = b.eval(x);
            assert!(close(p[3], 0.5 * (5.0 * x.powi(3) - 3.0 * x), 1e-14));
            let p4 = (35.0 * x.powi(4) - 30.0 * x * x + 3.0) / 8.0;
            assert!(close(p[4], p4, 1e-14));
        }
    }

    #[test]
    fn hermite_he4_closed_form() {
        let b = Basis1d::classical(Family::Hermite, 5);
        for x in XS {
            let p = b.eval(x);
            assert!(close(p[4], x.powi(4) - 6.0 * x * x + 3.0, 1e-14));
            assert!(close(p[5], x.powi(5) - 10.0 * x.powi(3) + 15.0 * x, 1e-14));
        }
    }

    #[test]
    fn laguerre_l2_closed_form() {
        let a = 1.5;
        let b = Basis1d::classical(Family::Laguerre { alpha: a }, 3);
        for x in [0.0, 0.4, 1.3, 4.0, 9.5] {
            let p = b.eval(x);
            assert!(close(p[1], 1.0 + a - x, 1e-14));
            let l2 = 0.5 * x * x - (a + 2.0) * x + 0.5 * (a + 1.0) * (a + 2.0);
            assert!(close(p[2], l2, 1e-14));
        }
    }

    #[test]
    fn jacobi_p2_closed_form() {
        let (a, b) = (0.7, -0.4);
        let basis = Basis1d::classical(Family::Jacobi { alpha: a, beta: b }, 2);
        for x in XS {
            let p = basis.eval(x);
            assert!(close(p[1], 0.5 * (a - b) + 0.5 * (a + b + 2.0) * x, 1e-14));
            // P_2 = (a+1)(a+2)/2 + (a+2)(a+b+3)(x-1)/2 + (a+b+3)(a+b+4)(x-1)^2/8.
            let y = x - 1.0;
            let p2 = 0.5 * (a + 1.0) * (a + 2.0)
                + 0.5 * (a + 2.0) * (a + b + 3.0) * y
                + (a + b + 3.0) * (a + b + 4.0) * y * y / 8.0;
            assert!(close(p[2], p2, 1e-14));
        }
    }

    #[test]
    fn jacobi_reduces_to_legendre() {
        let j = Family::Jacobi {
            alpha: 0.0,
            beta: 0.0,
        }
        .recurrence(8);
        let l = Family::Legendre.recurrence(8);
        for k in 0..8 {
            assert!(close(j.alpha[k], l.alpha[k], 1e-15));
            assert!(close(j.beta[k], l.beta[k], 1e-15));
        }
    }

    /// Every family tested on the measure of a distribution with that family.
    fn cases() -> Vec<Distribution> {
        vec![
            Distribution::Uniform {
                low: -1.0,
                high: 1.0,
            },
            Distribution::Normal {
                mean: 0.0,
                std: 1.0,
            },
            Distribution::Gamma {
                shape: 2.5,
                scale: 1.0,
                loc: 0.0,
            },
            Distribution::Beta {
                alpha: 2.0,
                beta: 3.5,
                low: -1.0,
                high: 1.0,
            },
        ]
    }

    /// Norms (and orthogonality) against a high-order Gauss rule of the same family.
    #[test]
    fn norms_match_high_order_gauss() {
        let d = 8;
        for dist in cases() {
            let basis = askey_basis(&dist, d);
            let rule = dist.askey_family().gauss_rule(30);
            let gram = |i: usize, j: usize| rule.integrate(|x| basis.eval(x)[i] * basis.eval(x)[j]);
            for i in 0..=d {
                let scale = (basis.norms()[i]).sqrt();
                for j in 0..=d {
                    let expect = if i == j { basis.norms()[i] } else { 0.0 };
                    let tol = 1e-11 * scale * basis.norms()[j].sqrt();
                    assert!((gram(i, j) - expect).abs() <= tol, "{dist:?} {i} {j}");
                }
            }
        }
    }

    /// Composite Simpson on `[lo, hi]` with `n` (even) panels.
    fn simpson(f: impl Fn(f64) -> f64, lo: f64, hi: f64, n: usize) -> f64 {
        let h = (hi - lo) / n as f64;
        let inner: f64 = (1..n)
            .map(|i| f(lo + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 })
            .sum();
        (f(lo) + f(hi) + inner) * h / 3.0
    }

    /// Norms against Simpson integration of the standard pdf (independent of the recurrences'
    /// quadrature); infinite supports truncated where `pdf * phi^2` is below 1e-20.
    #[test]
    fn norms_match_simpson_on_pdf() {
        let d = 5;
        for dist in cases() {
            let basis = askey_basis(&dist, d);
            let (lo, hi) = match dist.standard_support() {
                (a, b) if a.is_finite() && b.is_finite() => (a, b),
                (a, _) if a.is_finite() => (a, 80.0),
                _ => (-14.0, 14.0),
            };
            for k in 0..=d {
                let f = |x: f64| dist.standard_pdf(x) * basis.eval(x)[k].powi(2);
                let got = simpson(f, lo, hi, 200_000);
                assert!(close(got, basis.norms()[k], 1e-8), "{dist:?} {k} {got}");
            }
        }
    }

    #[test]
    fn monic_basis_matches_scaled_classical() {
        // He_n is monic: from_recurrence(Hermite) must give the same values and norms n!.
        let rec = Family::Hermite.recurrence(7);
        let monic = Basis1d::from_recurrence(rec, 6);
        let classical = Basis1d::classical(Family::Hermite, 6);
        for x in XS {
            for (m, c) in monic.eval(x).iter().zip(classical.eval(x)) {
                assert!(close(*m, c, 1e-13));
            }
        }
        for (m, c) in monic.norms().iter().zip(classical.norms()) {
            assert!(close(*m, *c, 1e-13));
        }
    }

    #[test]
    #[should_panic]
    fn from_recurrence_rejects_short_recurrence() {
        Basis1d::from_recurrence(Family::Legendre.recurrence(3), 3);
    }

    #[test]
    fn short_output_gets_leading_polynomials() {
        let b = Basis1d::classical(Family::Legendre, 5);
        let mut out = [0.0; 3];
        b.eval_into(0.5, &mut out);
        assert_eq!(out, [1.0, 0.5, -0.125]);
    }
}
