//! A one-dimensional basis, its Gauss rule and the projection map regenerated in place for a
//! discrete measure (a posterior kept on a fixed grid), without allocation: the real-time half of
//! "for arbitrary PDF a basis can be generated" (section III.A).
//!
//! [`BasisRegenerator::regenerate`] runs, on buffers sized once by [`BasisRegenerator::new`]:
//! 1. the discretised Stieltjes procedure on the grid ([`stieltjes_in_place`], the allocation-free
//!    twin of [`super::stieltjes()`]): the monic recurrence of the measure;
//! 2. Golub-Welsch ([`gauss_rule_in_place`]): the `q` Gauss nodes are the eigenvalues of the
//!    Jacobi matrix (implicit QL on the tridiagonal matrix, eigenvalues only), polished by a
//!    Newton step, with Christoffel weights, as [`super::gauss_rule`] computes them;
//! 3. the *orthonormal* polynomials of the measure at the nodes and the projection map of
//!    eq. (9) ([`orthonormal_projection_map`]), where `D = I`.
//!
//! Orthonormal polynomials keep `<Psi_i^2> = 1` whatever the measure, so the weights of the cost
//! (eq. 25) do not change with the basis and `Psi_0 = 1` keeps the first coefficient the mean.

use std::fmt;

/// Why a regeneration was refused (the previous rule stays in use).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RegenerateError {
    /// The measure has no mass, a negative or non-finite weight, or lengths differ.
    BadMeasure,
    /// The measure has fewer support points than the recurrence needs (it collapsed).
    TooFewSupportPoints(usize),
    /// The QL iteration did not converge.
    NoConvergence,
}

impl fmt::Display for RegenerateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadMeasure => write!(f, "the measure has no usable mass"),
            Self::TooFewSupportPoints(k) => {
                write!(f, "the measure has only {k} effective support points")
            }
            Self::NoConvergence => write!(f, "the tridiagonal eigenvalue iteration diverged"),
        }
    }
}

impl std::error::Error for RegenerateError {}

/// Discretised Stieltjes procedure in place: the first `alpha.len()` monic recurrence
/// coefficients of `sum_i weights[i] delta(x - nodes[i])` (normalised to unit mass) into `alpha`
/// and `beta` (`beta[0] = 1`), with orthonormal vectors as [`super::stieltjes()`]. `q`, `q_prev`
/// and `r` are scratch of the grid's length. Allocates nothing.
pub fn stieltjes_in_place(
    nodes: &[f64],
    weights: &[f64],
    alpha: &mut [f64],
    beta: &mut [f64],
    scratch: [&mut [f64]; 3],
) -> Result<(), RegenerateError> {
    let [q, q_prev, r] = scratch;
    let g = nodes.len();
    let n = alpha.len();
    if weights.len() != g || beta.len() != n || q.len() < g || q_prev.len() < g || r.len() < g {
        return Err(RegenerateError::BadMeasure);
    }
    let mut total = 0.0;
    for &w in weights {
        if !(w.is_finite() && w >= 0.0) {
            return Err(RegenerateError::BadMeasure);
        }
        total += w;
    }
    if !(total > 0.0 && total.is_finite()) {
        return Err(RegenerateError::BadMeasure);
    }
    let inv_total = 1.0 / total;
    let (q, q_prev, r) = (&mut q[..g], &mut q_prev[..g], &mut r[..g]);
    q.fill(1.0);
    q_prev.fill(0.0);
    let mut b = 1.0;
    for k in 0..n {
        // alpha_k = <x q_k, q_k>, with r = x q_k for the next step.
        let (mut a, mut xx) = (0.0, 0.0);
        for i in 0..g {
            let xq = nodes[i] * q[i];
            r[i] = xq;
            a += weights[i] * xq * q[i];
            xx += weights[i] * xq * xq;
        }
        a *= inv_total;
        alpha[k] = a;
        beta[k] = b;
        if k + 1 == n {
            break;
        }
        let sb = b.sqrt();
        let mut next = 0.0;
        for i in 0..g {
            r[i] -= a * q[i] + sb * q_prev[i];
            next += weights[i] * r[i] * r[i];
        }
        b = next * inv_total;
        // The relative test of super::stieltjes().
        let scale = (xx * inv_total).max(f64::MIN_POSITIVE);
        if b.is_nan() || b <= 1e-24 * scale {
            return Err(RegenerateError::TooFewSupportPoints(k + 1));
        }
        let inv = 1.0 / b.sqrt();
        for i in 0..g {
            q_prev[i] = q[i];
            q[i] = r[i] * inv;
        }
    }
    Ok(())
}

/// Eigenvalues of the symmetric tridiagonal matrix with diagonal `d` and off-diagonal `e`
/// (`e[i]` couples `i` and `i + 1`; `e[n - 1]` is scratch), by the implicit QL method with
/// Wilkinson shifts; `d` is overwritten by the eigenvalues (unsorted). Allocates nothing.
fn tridiagonal_eigenvalues(d: &mut [f64], e: &mut [f64]) -> Result<(), RegenerateError> {
    let n = d.len();
    if n == 0 {
        return Ok(());
    }
    e[n - 1] = 0.0;
    for l in 0..n {
        let mut iterations = 0;
        loop {
            let mut m = l;
            while m + 1 < n {
                let dd = d[m].abs() + d[m + 1].abs();
                if e[m].abs() <= f64::EPSILON * dd {
                    break;
                }
                m += 1;
            }
            if m == l {
                break;
            }
            iterations += 1;
            if iterations > 60 {
                return Err(RegenerateError::NoConvergence);
            }
            let mut g = (d[l + 1] - d[l]) / (2.0 * e[l]);
            let mut r = g.hypot(1.0);
            g = d[m] - d[l] + e[l] / (g + r.copysign(g));
            let (mut s, mut c, mut p) = (1.0, 1.0, 0.0);
            let mut i = m;
            let mut deflated = false;
            while i > l {
                i -= 1;
                let f = s * e[i];
                let b = c * e[i];
                r = f.hypot(g);
                e[i + 1] = r;
                if r == 0.0 {
                    d[i + 1] -= p;
                    e[m] = 0.0;
                    deflated = true;
                    break;
                }
                s = f / r;
                c = g / r;
                g = d[i + 1] - p;
                r = (d[i] - g) * s + 2.0 * c * b;
                p = s * r;
                d[i + 1] = g + p;
                g = c * r - b;
            }
            if deflated {
                continue;
            }
            d[l] -= p;
            e[l] = g;
            e[m] = 0.0;
        }
    }
    if d.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(RegenerateError::NoConvergence)
    }
}

/// Golub-Welsch in place: the `nodes.len()`-point Gauss rule of the measure with monic recurrence
/// `(alpha, beta)` (at least as long as the rule) into `nodes` (ascending) and `weights` (sum 1).
/// As [`super::gauss_rule`]: eigenvalues of the Jacobi matrix, one Newton polish on `pi_q`,
/// Christoffel weights. `offdiag` is scratch of the rule's length. Allocates nothing.
pub fn gauss_rule_in_place(
    alpha: &[f64],
    beta: &[f64],
    nodes: &mut [f64],
    weights: &mut [f64],
    offdiag: &mut [f64],
) -> Result<(), RegenerateError> {
    let q = nodes.len();
    if q == 0 {
        return Ok(());
    }
    if alpha.len() < q || beta.len() < q || weights.len() != q || offdiag.len() < q {
        return Err(RegenerateError::BadMeasure);
    }
    nodes.copy_from_slice(&alpha[..q]);
    for i in 0..q - 1 {
        offdiag[i] = beta[i + 1].sqrt();
    }
    tridiagonal_eigenvalues(nodes, &mut offdiag[..q])?;
    // Insertion sort: q is small and this allocates nothing.
    for i in 1..q {
        let mut j = i;
        while j > 0 && nodes[j - 1] > nodes[j] {
            nodes.swap(j - 1, j);
            j -= 1;
        }
    }
    let mut spacing = f64::INFINITY;
    for i in 1..q {
        spacing = spacing.min(nodes[i] - nodes[i - 1]);
    }
    for x in nodes.iter_mut() {
        let (mut p0, mut p1, mut d0, mut d1) = (0.0, 1.0, 0.0, 0.0);
        for k in 0..q {
            let p2 = (*x - alpha[k]) * p1 - beta[k] * p0;
            let d2 = p1 + (*x - alpha[k]) * d1 - beta[k] * d0;
            (p0, p1, d0, d1) = (p1, p2, d1, d2);
        }
        let step = p1 / d1;
        if step.is_finite() && step.abs() < 1e-3 * spacing.min(1.0) {
            *x -= step;
        }
    }
    let mut total = 0.0;
    for (w, &x) in weights.iter_mut().zip(nodes.iter()) {
        let (mut prev, mut cur, mut sum) = (0.0, 1.0, 1.0);
        for k in 0..q - 1 {
            let next = ((x - alpha[k]) * cur - beta[k].sqrt() * prev) / beta[k + 1].sqrt();
            (prev, cur) = (cur, next);
            sum += cur * cur;
        }
        *w = 1.0 / sum;
        total += *w;
    }
    weights.iter_mut().for_each(|w| *w /= total);
    Ok(())
}

/// `out[k] = p_k(x)`, the orthonormal polynomials of the measure with monic recurrence
/// `(alpha, beta)`: `p_{k+1} = ((x - alpha_k) p_k - sqrt(beta_k) p_{k-1}) / sqrt(beta_{k+1})`,
/// `p_0 = 1` (unit mass). Needs `beta.len() >= out.len()`.
#[inline]
pub fn orthonormal_values(alpha: &[f64], beta: &[f64], x: f64, out: &mut [f64]) {
    let Some(first) = out.first_mut() else {
        return;
    };
    *first = 1.0;
    let (mut prev, mut cur) = (0.0, 1.0);
    for k in 1..out.len() {
        let next = ((x - alpha[k - 1]) * cur - beta[k - 1].sqrt() * prev) / beta[k].sqrt();
        (prev, cur) = (cur, next);
        out[k] = next;
    }
}

/// eq. (9) with an orthonormal basis: `A = D^-1 Psi^T W` with `D = I` (eq. 14: the Gauss rule is
/// exact to degree `2q - 1 >= 2d`), i.e. `A_ij = Psi_i(omega_j) w_j`. `psi` is `q x p`
/// row-major (`psi[j p + i] = Psi_i(omega_j)`), `map` is `p x q` row-major.
pub fn orthonormal_projection_map(psi: &[f64], weights: &[f64], map: &mut [f64]) {
    let q = weights.len();
    let p = map.len() / q.max(1);
    for i in 0..p {
        for j in 0..q {
            map[i * q + j] = psi[j * p + i] * weights[j];
        }
    }
}

/// Buffers and results of an in-place regeneration: degree `d` (`p = d + 1` orthonormal
/// polynomials), a `q`-node Gauss rule, the map `A` (p x q) and `Psi` (q x p).
#[derive(Clone, Debug)]
pub struct BasisRegenerator {
    alpha: Vec<f64>,
    beta: Vec<f64>,
    scratch: [Vec<f64>; 3],
    offdiag: Vec<f64>,
    nodes: Vec<f64>,
    weights: Vec<f64>,
    psi: Vec<f64>,
    map: Vec<f64>,
    degree: usize,
}

impl BasisRegenerator {
    /// Sizes every buffer: a grid of `grid_len` points, degree `degree`, `nodes` Gauss nodes
    /// (`nodes > degree` for the projection of eq. 9 to be exact, eq. 14).
    pub fn new(grid_len: usize, degree: usize, nodes: usize) -> Self {
        let n = (degree + 1).max(nodes);
        let p = degree + 1;
        Self {
            alpha: vec![0.0; n],
            beta: vec![0.0; n],
            scratch: std::array::from_fn(|_| vec![0.0; grid_len.max(2 * nodes)]),
            offdiag: vec![0.0; nodes],
            nodes: vec![0.0; nodes],
            weights: vec![0.0; nodes],
            psi: vec![0.0; nodes * p],
            map: vec![0.0; p * nodes],
            degree,
        }
    }

    /// Regenerates recurrence, Gauss rule, `Psi` and `A` for the discrete measure `weights` on
    /// `grid` (the grid this was sized for). On error the previous rule, `Psi` and `A` are kept
    /// (the recurrence may be partly overwritten).
    /// Allocates nothing.
    pub fn regenerate(&mut self, grid: &[f64], weights: &[f64]) -> Result<(), RegenerateError> {
        let [s0, s1, s2] = &mut self.scratch;
        if grid.len() > s0.len() {
            return Err(RegenerateError::BadMeasure);
        }
        // Work on copies of the recurrence so that a failure leaves the old rule intact: the
        // rule's nodes and weights are only overwritten after the recurrence succeeded, and
        // the eigenvalue step writes into the scratch first.
        stieltjes_in_place(
            grid,
            weights,
            &mut self.alpha,
            &mut self.beta,
            [&mut s0[..], &mut s1[..], &mut s2[..]],
        )?;
        let q = self.nodes.len();
        let (new_nodes, rest) = s0.split_at_mut(q);
        let new_weights = &mut rest[..q];
        gauss_rule_in_place(
            &self.alpha,
            &self.beta,
            new_nodes,
            new_weights,
            &mut self.offdiag,
        )?;
        self.nodes.copy_from_slice(new_nodes);
        self.weights.copy_from_slice(new_weights);
        let p = self.degree + 1;
        for j in 0..q {
            orthonormal_values(
                &self.alpha,
                &self.beta,
                self.nodes[j],
                &mut self.psi[j * p..(j + 1) * p],
            );
        }
        orthonormal_projection_map(&self.psi, &self.weights, &mut self.map);
        Ok(())
    }

    /// The Gauss nodes (standard variable), ascending.
    pub fn nodes(&self) -> &[f64] {
        &self.nodes
    }

    /// The Gauss weights (sum 1).
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// `A`, p x q row-major (eq. 9).
    pub fn map(&self) -> &[f64] {
        &self.map
    }

    /// `Psi`, q x p row-major.
    pub fn psi(&self) -> &[f64] {
        &self.psi
    }

    /// The monic recurrence `(alpha, beta)` of the last measure.
    pub fn recurrence(&self) -> (&[f64], &[f64]) {
        (&self.alpha, &self.beta)
    }

    /// Basis functions `p = d + 1`.
    pub fn basis_len(&self) -> usize {
        self.degree + 1
    }
}

#[cfg(test)]
mod tests {
    use super::super::family::Family;
    use super::super::quadrature::gauss_rule;
    use super::super::stieltjes::stieltjes;
    use super::*;

    fn midpoint_grid(g: usize) -> Vec<f64> {
        (0..g)
            .map(|i| -1.0 + (i as f64 + 0.5) * 2.0 / g as f64)
            .collect()
    }

    #[test]
    fn matches_the_allocating_stieltjes_and_golub_welsch() {
        // A skewed, narrow bump like a posterior.
        let grid = midpoint_grid(300);
        let w: Vec<f64> = grid
            .iter()
            .map(|x| (-0.5 * ((x - 0.4) / 0.07f64).powi(2)).exp() * (1.0 + x))
            .collect();
        let mut r = BasisRegenerator::new(grid.len(), 3, 5);
        r.regenerate(&grid, &w).unwrap();
        let rec = stieltjes(&grid, &w, 5);
        let (a, b) = r.recurrence();
        for k in 0..5 {
            assert!((a[k] - rec.alpha[k]).abs() < 1e-13, "alpha {k}");
            assert!(
                (b[k] - rec.beta[k]).abs() < 1e-13 * (1.0 + rec.beta[k]),
                "beta {k}"
            );
        }
        // nalgebra's symmetric eigen-solver behind super::gauss_rule is the independent check.
        let rule = gauss_rule(&rec, 5);
        for j in 0..5 {
            assert!((r.nodes()[j] - rule.nodes[j]).abs() < 1e-12, "node {j}");
            assert!(
                (r.weights()[j] - rule.weights[j]).abs() < 1e-12,
                "weight {j}"
            );
        }
    }

    #[test]
    fn uniform_grid_gives_the_legendre_rule() {
        let grid = midpoint_grid(4000);
        let w = vec![1.0; grid.len()];
        let mut r = BasisRegenerator::new(grid.len(), 3, 5);
        r.regenerate(&grid, &w).unwrap();
        let exact = Family::Legendre.gauss_rule(5);
        for j in 0..5 {
            // The midpoint rule's moments are off by O(1/G^2).
            assert!((r.nodes()[j] - exact.nodes[j]).abs() < 1e-6);
            assert!((r.weights()[j] - exact.weights[j]).abs() < 1e-6);
        }
    }

    #[test]
    fn the_map_projects_the_basis_onto_itself() {
        // A Psi = I when the rule is exact to degree 2d (eq. 14).
        let grid = midpoint_grid(500);
        let w: Vec<f64> = grid.iter().map(|x| (3.0 * x).exp()).collect();
        let mut r = BasisRegenerator::new(grid.len(), 3, 5);
        r.regenerate(&grid, &w).unwrap();
        let (p, q) = (4, 5);
        for i in 0..p {
            for k in 0..p {
                let v: f64 = (0..q)
                    .map(|j| r.map()[i * q + j] * r.psi()[j * p + k])
                    .sum();
                let want = if i == k { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-11, "({i},{k}) {v}");
            }
        }
        // And the orthonormality on the discrete measure itself.
        let total: f64 = w.iter().sum();
        let (a, b) = r.recurrence();
        let mut vals = [0.0; 4];
        let mut gram = [[0.0; 4]; 4];
        for (x, wi) in grid.iter().zip(&w) {
            orthonormal_values(a, b, *x, &mut vals);
            for i in 0..4 {
                for k in 0..4 {
                    gram[i][k] += wi / total * vals[i] * vals[k];
                }
            }
        }
        for i in 0..4 {
            for k in 0..4 {
                let want = if i == k { 1.0 } else { 0.0 };
                assert!((gram[i][k] - want).abs() < 1e-11);
            }
        }
    }

    #[test]
    fn a_collapsed_measure_is_refused_and_the_old_rule_kept() {
        let grid = midpoint_grid(100);
        let mut r = BasisRegenerator::new(grid.len(), 3, 5);
        r.regenerate(&grid, &vec![1.0; 100]).unwrap();
        let before = (r.nodes().to_vec(), r.map().to_vec());
        let mut w = vec![0.0; 100];
        w[40] = 1.0;
        w[41] = 1.0;
        assert!(matches!(
            r.regenerate(&grid, &w),
            Err(RegenerateError::TooFewSupportPoints(_))
        ));
        assert_eq!((r.nodes().to_vec(), r.map().to_vec()), before);
        assert_eq!(
            r.regenerate(&grid, &vec![0.0; 100]),
            Err(RegenerateError::BadMeasure)
        );
    }
}
