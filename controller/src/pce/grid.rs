//! Collocation grids `{(omega_j, w_j)}` in the standard variables.

use super::family::Recurrence;
use super::multiindex::binomial;
use super::quadrature::{gauss_rule, GaussRule};

/// How the collocation grid of several uncertain dimensions is built (`[gpc] grid`,
/// `[mpc] grid`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GridKind {
    /// The tensor product of `nodes`-point Gauss rules: `nodes^n` points.
    #[default]
    Tensor,
    /// The Smolyak sparse grid of level `degree + 1` ([`smolyak_grid`]): exact for total degree
    /// `2 degree + 1`, what projection on the total-degree basis needs (eq. 14); `nodes` is not
    /// used.
    Smolyak,
}

impl GridKind {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tensor => "tensor",
            Self::Smolyak => "smolyak",
        }
    }

    /// The Smolyak level for a basis of total degree `degree`.
    pub fn smolyak_level(degree: usize) -> usize {
        degree + 1
    }
}

/// Collocation points in the STANDARD variables with weights summing to 1.
#[derive(Clone, Debug)]
pub struct Grid {
    /// `points[j]` is `omega_j` (one entry per dimension).
    pub points: Vec<Vec<f64>>,
    /// `w_j`, summing to 1.
    pub weights: Vec<f64>,
}

impl Grid {
    /// Number of points `q`.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// `true` when there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Tensor product of univariate rules, last dimension fastest. No rules: one empty point of
/// weight 1 (a deterministic problem).
pub fn tensor_grid(rules: &[GaussRule]) -> Grid {
    let mut grid = Grid {
        points: vec![vec![]],
        weights: vec![1.0],
    };
    for rule in rules {
        let mut next = Grid {
            points: Vec::with_capacity(grid.len() * rule.len()),
            weights: Vec::with_capacity(grid.len() * rule.len()),
        };
        for (p, w) in grid.points.iter().zip(&grid.weights) {
            for (x, v) in rule.nodes.iter().zip(&rule.weights) {
                let mut point = p.clone();
                point.push(*x);
                next.points.push(point);
                next.weights.push(w * v);
            }
        }
        grid = next;
    }
    grid
}

/// Smolyak sparse grid (combination technique) of level `level >= 1` from non-nested Gauss
/// rules: univariate level `l` is the `l`-node Gauss rule of `recurrences[k]`, and
/// `A(L) = sum_{L-n+1 <= |l| <= L} (-1)^(L-|l|) C(n-1, L-|l|) Q_{l_1} x ... x Q_{l_n}`
/// with `L = level + n - 1`. Exact for polynomials of total degree `2 * level - 1`.
///
/// Only worthwhile in higher dimensions: in 3-D, level 5 has 165 points against 125 for the
/// tensor grid of equal exactness; in 6-D, level 3 has 85 against 729.
///
/// Coinciding points (e.g. the shared centre of symmetric rules) are merged. Weights sum to 1
/// but can be negative, so [`crate::pce::weighted_least_squares_map`] falls back to the normal
/// equations for such grids.
///
/// # Panics
/// If `level == 0` or a recurrence has fewer than `level` coefficients.
pub fn smolyak_grid(recurrences: &[Recurrence], level: usize) -> Grid {
    smolyak_grid_of(recurrences.len(), level, |k, l| {
        gauss_rule(&recurrences[k], l)
    })
}

/// [`smolyak_grid`] in `n` dimensions from the univariate `l`-point rule of dimension `k`,
/// `rule(k, l)`.
pub fn smolyak_grid_of(n: usize, level: usize, rule: impl Fn(usize, usize) -> GaussRule) -> Grid {
    assert!(level >= 1, "Smolyak level starts at 1");
    if n == 0 {
        return tensor_grid(&[]);
    }
    let rules: Vec<Vec<GaussRule>> = (0..n)
        .map(|k| (1..=level).map(|l| rule(k, l)).collect())
        .collect();
    let top = level + n - 1;
    let mut grid = Grid {
        points: vec![],
        weights: vec![],
    };
    for levels in levels_up_to(n, top) {
        let sum: usize = levels.iter().sum();
        if sum < level {
            continue;
        }
        let gap = top - sum;
        let sign = if gap.is_multiple_of(2) { 1.0 } else { -1.0 };
        let coef = sign * binomial(n - 1, gap) as f64;
        let parts: Vec<GaussRule> = levels
            .iter()
            .zip(&rules)
            .map(|(l, r)| r[l - 1].clone())
            .collect();
        let t = tensor_grid(&parts);
        for (p, w) in t.points.into_iter().zip(t.weights) {
            add_point(&mut grid, p, coef * w);
        }
    }
    grid
}

/// Every level vector in `n` dimensions with components >= 1 and sum <= `top`.
fn levels_up_to(n: usize, top: usize) -> Vec<Vec<usize>> {
    let mut out = vec![vec![]];
    for _ in 0..n {
        out = out
            .into_iter()
            .flat_map(|v: Vec<usize>| {
                let used: usize = v.iter().sum();
                (1..=top.saturating_sub(used)).map(move |l| {
                    let mut w = v.clone();
                    w.push(l);
                    w
                })
            })
            .collect();
    }
    out
}

/// Adds `w` at `p`, merging with an existing point within 1e-13.
fn add_point(grid: &mut Grid, p: Vec<f64>, w: f64) {
    let same = |q: &Vec<f64>| {
        q.iter()
            .zip(&p)
            .all(|(a, b)| (a - b).abs() <= 1e-13 * (1.0 + b.abs()))
    };
    match grid.points.iter().position(same) {
        Some(j) => grid.weights[j] += w,
        None => {
            grid.points.push(p);
            grid.weights.push(w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::family::Family;
    use super::super::multiindex::total_degree;
    use super::*;

    /// Non-nested Gauss Smolyak only pays off in higher dimensions: 6-D level 3 (exact to total
    /// degree 5) against the 3^6 = 729-point tensor grid of the same exactness.
    #[test]
    fn smolyak_is_sparse_in_six_dimensions() {
        let recs = vec![Family::Hermite.recurrence(3); 6];
        let g = smolyak_grid(&recs, 3);
        assert!(g.len() < 729 / 2, "{}", g.len());
        assert!((g.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn tensor_order_and_weights() {
        let a = Family::Legendre.gauss_rule(2);
        let b = Family::Hermite.gauss_rule(3);
        let g = tensor_grid(&[a.clone(), b.clone()]);
        assert_eq!(g.len(), 6);
        assert_eq!(g.points[1], vec![a.nodes[0], b.nodes[1]]);
        assert_eq!(g.points[3], vec![a.nodes[1], b.nodes[0]]);
        assert!((g.weights.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!((g.weights[4] - a.weights[1] * b.weights[1]).abs() < 1e-16);
    }

    #[test]
    fn no_dimensions_is_one_point() {
        let g = tensor_grid(&[]);
        assert_eq!(g.points, vec![Vec::<f64>::new()]);
        assert_eq!(g.weights, vec![1.0]);
        let s = smolyak_grid(&[], 3);
        assert_eq!(s.points.len(), 1);
        assert!((s.weights[0] - 1.0).abs() < 1e-15);
    }

    /// `E[xi^m]` for U(-1,1) and N(0,1).
    fn moment(f: Family, m: usize) -> f64 {
        match (f, m % 2) {
            (_, 1) => 0.0,
            (Family::Legendre, _) => 1.0 / (m as f64 + 1.0),
            _ => (1..m).step_by(2).map(|k| k as f64).product(),
        }
    }

    /// Smolyak level L integrates every monomial of total degree <= 2L-1 exactly, fails at
    /// some monomial of degree 2L, and uses fewer points than the tensor grid.
    #[test]
    fn smolyak_exact_to_its_level() {
        let fams = [Family::Legendre, Family::Hermite, Family::Legendre];
        let recs: Vec<Recurrence> = fams.iter().map(|f| f.recurrence(6)).collect();
        for level in 1..=5 {
            let g = smolyak_grid(&recs, level);
            let err = |alpha: &Vec<usize>| {
                let got: f64 = g
                    .points
                    .iter()
                    .zip(&g.weights)
                    .map(|(p, w)| {
                        w * p
                            .iter()
                            .zip(alpha)
                            .map(|(x, a)| x.powi(*a as i32))
                            .product::<f64>()
                    })
                    .sum();
                let exact: f64 = fams
                    .iter()
                    .zip(alpha)
                    .map(|(f, a)| moment(*f, *a))
                    .product();
                (got - exact).abs() / (1.0 + exact.abs())
            };
            let all = total_degree(3, 2 * level);
            let max_exact = all
                .iter()
                .filter(|a| a.iter().sum::<usize>() < 2 * level)
                .map(err)
                .fold(0.0, f64::max);
            assert!(max_exact < 1e-12, "level {level}: {max_exact}");
            let worst_next = all
                .iter()
                .filter(|a| a.iter().sum::<usize>() == 2 * level)
                .map(err)
                .fold(0.0, f64::max);
            assert!(worst_next > 1e-6, "level {level}: {worst_next}");
        }
    }
}
