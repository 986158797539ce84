//! Gauss quadrature rules from three-term recurrences (Golub-Welsch).

use super::family::Recurrence;
use nalgebra::{DMatrix, SymmetricEigen};

/// A univariate quadrature rule for a probability measure: ascending nodes, weights summing to 1.
#[derive(Clone, Debug, PartialEq)]
pub struct GaussRule {
    /// Ascending nodes.
    pub nodes: Vec<f64>,
    /// Positive weights, summing to 1.
    pub weights: Vec<f64>,
}

impl GaussRule {
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// `true` for the empty rule.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// `sum_j w_j f(x_j)`.
    pub fn integrate(&self, f: impl Fn(f64) -> f64) -> f64 {
        self.nodes
            .iter()
            .zip(&self.weights)
            .map(|(x, w)| w * f(*x))
            .sum()
    }
}

/// `q`-node Gauss rule of the measure with recurrence `rec` (Golub-Welsch): the nodes are the
/// eigenvalues of the `q x q` Jacobi matrix (diagonal `alpha`, off-diagonal `sqrt(beta[1..])`).
/// Exact to degree `2q - 1`.
///
/// Each eigenvalue is polished by a Newton step on `pi_q`, and the weights are the Christoffel
/// numbers `1 / sum_{k<q} p_k(x_j)^2` (orthonormal `p_k`) rather than squared eigenvector
/// components: those are only accurate to ~1e-16 *absolute*, which ruins tiny tail weights
/// (Hermite, Laguerre) that multiply huge polynomial values. Weights are normalised to sum 1.
///
/// # Panics
/// If `rec` has fewer than `q` coefficients.
pub fn gauss_rule(rec: &Recurrence, q: usize) -> GaussRule {
    assert!(
        rec.len() >= q,
        "a {q}-node Gauss rule needs {q} recurrence coefficients, got {}",
        rec.len()
    );
    if q == 0 {
        return GaussRule {
            nodes: vec![],
            weights: vec![],
        };
    }
    let jacobi = DMatrix::from_fn(q, q, |i, j| match i.abs_diff(j) {
        0 => rec.alpha[i],
        1 => rec.beta[i.max(j)].sqrt(),
        _ => 0.0,
    });
    let mut nodes: Vec<f64> = SymmetricEigen::new(jacobi)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    nodes.sort_by(f64::total_cmp);
    let spacing = nodes
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    for x in nodes.iter_mut() {
        let (p, dp) = monic_and_derivative(rec, q, *x);
        let step = p / dp;
        // Newton only polishes: a large step would mean a wrong basin, keep the eigenvalue.
        if step.is_finite() && step.abs() < 1e-3 * spacing.min(1.0) {
            *x -= step;
        }
    }
    let mut weights: Vec<f64> = nodes.iter().map(|x| christoffel(rec, q, *x)).collect();
    let total: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= total);
    GaussRule { nodes, weights }
}

/// `(pi_q(x), pi_q'(x))` of the monic recurrence.
fn monic_and_derivative(rec: &Recurrence, q: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1, mut d0, mut d1) = (0.0, 1.0, 0.0, 0.0);
    for k in 0..q {
        let p2 = (x - rec.alpha[k]) * p1 - rec.beta[k] * p0;
        let d2 = p1 + (x - rec.alpha[k]) * d1 - rec.beta[k] * d0;
        (p0, p1, d0, d1) = (p1, p2, d1, d2);
    }
    (p1, d1)
}

/// `1 / sum_{k<q} p_k(x)^2` with the orthonormal polynomials of the (unit-mass) measure.
fn christoffel(rec: &Recurrence, q: usize, x: f64) -> f64 {
    let (mut prev, mut cur, mut sum) = (0.0, 1.0, 1.0);
    for k in 0..q - 1 {
        let next = ((x - rec.alpha[k]) * cur - rec.beta[k].sqrt() * prev) / rec.beta[k + 1].sqrt();
        (prev, cur) = (cur, next);
        sum += cur * cur;
    }
    1.0 / sum
}

#[cfg(test)]
mod tests {
    use super::super::family::Family;
    use super::*;

    #[test]
    fn legendre_three_point_known_values() {
        let r = Family::Legendre.gauss_rule(3);
        let s = (0.6f64).sqrt();
        let nodes = [-s, 0.0, s];
        let weights = [5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0];
        for k in 0..3 {
            assert!((r.nodes[k] - nodes[k]).abs() < 1e-14);
            assert!((r.weights[k] - weights[k]).abs() < 1e-14);
        }
    }

    /// `E[xi^m]` of each family's probability measure, in closed form.
    fn moment(f: Family, m: usize) -> f64 {
        let double_fact = |m: usize| (1..m).step_by(2).map(|k| k as f64).product::<f64>();
        match f {
            Family::Legendre => {
                if m % 2 == 1 {
                    0.0
                } else {
                    1.0 / (m as f64 + 1.0)
                }
            }
            Family::Hermite => {
                if m % 2 == 1 {
                    0.0
                } else {
                    double_fact(m)
                }
            }
            // Gamma(a+1, 1): E[x^m] = (a+1)_m.
            Family::Laguerre { alpha } => (0..m).map(|i| alpha + 1.0 + i as f64).product(),
            // xi = 2t - 1 with t ~ Beta(b+1, a+1): binomial sum of Beta moments.
            Family::Jacobi { alpha, beta } => {
                let (p, q) = (beta + 1.0, alpha + 1.0);
                let tm = |j: usize| {
                    (0..j)
                        .map(|i| (p + i as f64) / (p + q + i as f64))
                        .product::<f64>()
                };
                let mut binom = 1.0;
                let mut sum = 0.0;
                for j in 0..=m {
                    let sign = if (m - j).is_multiple_of(2) { 1.0 } else { -1.0 };
                    sum += binom * 2f64.powi(j as i32) * tm(j) * sign;
                    binom *= (m - j) as f64 / (j as f64 + 1.0);
                }
                sum
            }
        }
    }

    fn families() -> [Family; 5] {
        [
            Family::Legendre,
            Family::Hermite,
            Family::Laguerre { alpha: 0.0 },
            Family::Laguerre { alpha: 1.7 },
            Family::Jacobi {
                alpha: 1.5,
                beta: -0.5,
            },
        ]
    }

    #[test]
    fn exact_to_degree_2q_minus_1() {
        for f in families() {
            for q in 1..=7 {
                let r = f.gauss_rule(q);
                assert!((r.weights.iter().sum::<f64>() - 1.0).abs() < 1e-14);
                assert!(r.nodes.windows(2).all(|w| w[0] < w[1]));
                for m in 0..2 * q {
                    let got = r.integrate(|x| x.powi(m as i32));
                    let exact = moment(f, m);
                    // Rounding scales with E|x|^m, not with E[x^m] (0 for odd Hermite moments).
                    let scale = r.integrate(|x| x.abs().powi(m as i32));
                    assert!(
                        (got - exact).abs() <= 1e-13 * (1.0 + scale),
                        "{f:?} q={q} m={m}: {got} vs {exact}"
                    );
                }
            }
        }
    }

    /// `prod_j (x - x_j)^2` vanishes on every node but has a positive integral: degree 2q fails.
    #[test]
    fn not_exact_at_degree_2q() {
        for f in families() {
            for q in 1..=6 {
                let r = f.gauss_rule(q);
                let node_poly = |x: f64| r.nodes.iter().map(|n| (x - n).powi(2)).product::<f64>();
                assert!(r.integrate(node_poly).abs() < 1e-10);
                // Its exact integral from the monomial expansion of prod (x - x_j)^2.
                let mut coeffs = vec![1.0];
                for n in &r.nodes {
                    for _ in 0..2 {
                        let mut next = vec![0.0; coeffs.len() + 1];
                        for (i, c) in coeffs.iter().enumerate() {
                            next[i + 1] += c;
                            next[i] -= n * c;
                        }
                        coeffs = next;
                    }
                }
                let exact: f64 = coeffs
                    .iter()
                    .enumerate()
                    .map(|(m, c)| c * moment(f, m))
                    .sum();
                assert!(exact > 1e-6, "{f:?} q={q}: {exact}");
            }
        }
    }

    #[test]
    #[should_panic(expected = "recurrence coefficients")]
    fn short_recurrence_panics() {
        gauss_rule(&Family::Hermite.recurrence(2), 3);
    }
}
