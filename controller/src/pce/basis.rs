//! Multivariate total-degree bases `Psi_i(xi) = prod_k phi^(k)_{i_k}(xi_k)` (footnote 1).

use super::family::Basis1d;
use super::multiindex::total_degree;
use nalgebra::DMatrix;

/// Multivariate total-degree basis `Psi_i(xi) = prod_k phi^(k)_{i_k}(xi_k)` (paper footnote 1),
/// in the standard variables; `Psi_0 = 1`.
#[derive(Clone, Debug)]
pub struct PolyBasis {
    univariate: Vec<Basis1d>,
    degree: usize,
    indices: Vec<Vec<usize>>,
    norms: Vec<f64>,
}

impl PolyBasis {
    /// Total-degree basis of degree `degree` from one univariate basis per dimension.
    ///
    /// Panics if a univariate basis has degree below `degree`.
    pub fn total_degree(univariate: Vec<Basis1d>, degree: usize) -> Self {
        assert!(
            univariate.iter().all(|b| b.degree() >= degree),
            "every univariate basis needs degree >= {degree}"
        );
        let indices = total_degree(univariate.len(), degree);
        // Independence of the xi_k: <Psi_i^2> = prod_k <phi_{i_k}^2>.
        let norms = indices
            .iter()
            .map(|idx| {
                idx.iter()
                    .zip(&univariate)
                    .map(|(i, b)| b.norms()[*i])
                    .product()
            })
            .collect();
        Self {
            univariate,
            degree,
            indices,
            norms,
        }
    }

    /// Number of basis functions `p = C(dims + degree, dims)`.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Never true (`Psi_0 = 1` always exists); provided for API completeness.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// Number of uncertain dimensions `n_omega`.
    pub fn dims(&self) -> usize {
        self.univariate.len()
    }

    /// Total degree `d`.
    pub fn degree(&self) -> usize {
        self.degree
    }

    /// Multi-indices, in [`total_degree`] order.
    pub fn indices(&self) -> &[Vec<usize>] {
        &self.indices
    }

    /// Univariate bases, one per dimension.
    pub fn univariate(&self) -> &[Basis1d] {
        &self.univariate
    }

    /// `<Psi_i^2>`, the diagonal of `D`.
    pub fn norms(&self) -> &[f64] {
        &self.norms
    }

    /// `D = diag(<Psi_i^2>)`, `D_ij = <Psi_i, Psi_j>` (eq. 9).
    pub fn norm_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&self.norms))
    }

    /// Length of the scratch slice [`PolyBasis::eval_into`] needs: `dims * (degree + 1)`.
    pub fn scratch_len(&self) -> usize {
        self.dims() * (self.degree + 1)
    }

    /// `[Psi_0(xi), ..., Psi_{p-1}(xi)]` (allocating).
    pub fn eval(&self, xi: &[f64]) -> Vec<f64> {
        let mut scratch = vec![0.0; self.scratch_len()];
        let mut out = vec![0.0; self.len()];
        self.eval_into(xi, &mut scratch, &mut out);
        out
    }

    /// `out[i] = Psi_i(xi)` without allocating; `scratch` has length `dims * (degree + 1)`
    /// and `out` length `p`.
    pub fn eval_into(&self, xi: &[f64], scratch: &mut [f64], out: &mut [f64]) {
        let stride = self.degree + 1;
        assert_eq!(xi.len(), self.dims(), "point dimension");
        assert_eq!(scratch.len(), self.scratch_len(), "scratch length");
        assert_eq!(out.len(), self.len(), "output length");
        for ((b, x), s) in self
            .univariate
            .iter()
            .zip(xi)
            .zip(scratch.chunks_mut(stride))
        {
            b.eval_into(*x, s);
        }
        for (o, idx) in out.iter_mut().zip(&self.indices) {
            *o = idx
                .iter()
                .enumerate()
                .map(|(k, i)| scratch[k * stride + i])
                .product();
        }
    }

    /// eq. (4): the truncated expansion `x_(d)(xi) = sum_i coeffs[i] Psi_i(xi)`.
    pub fn evaluate(&self, coeffs: &[f64], xi: &[f64]) -> f64 {
        assert_eq!(coeffs.len(), self.len(), "coefficient count");
        self.eval(xi).iter().zip(coeffs).map(|(p, c)| p * c).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::super::family::{askey_basis, Family};
    use super::super::grid::tensor_grid;
    use super::super::Distribution;
    use super::*;

    fn mixed(degree: usize) -> PolyBasis {
        let dists = [
            Distribution::Uniform {
                low: 0.0,
                high: 1.0,
            },
            Distribution::Normal {
                mean: 0.0,
                std: 1.0,
            },
            Distribution::Gamma {
                shape: 2.0,
                scale: 1.0,
                loc: 0.0,
            },
        ];
        PolyBasis::total_degree(
            dists.iter().map(|d| askey_basis(d, degree)).collect(),
            degree,
        )
    }

    #[test]
    fn products_of_univariate_values() {
        let b = mixed(3);
        let xi = [0.3, -1.2, 2.5];
        let v = b.eval(&xi);
        assert_eq!(v.len(), 20);
        assert_eq!(v[0], 1.0);
        // Index [1,1,1] is P_1 He_1 L_1^(1) = x * y * (2 - z).
        let i = b.indices().iter().position(|i| i == &[1, 1, 1]).unwrap();
        assert!((v[i] - 0.3 * -1.2 * (2.0 - 2.5)).abs() < 1e-14);
        let j = b.indices().iter().position(|i| i == &[0, 3, 0]).unwrap();
        assert!((v[j] - ((-1.2f64).powi(3) + 3.6)).abs() < 1e-13);
    }

    /// Psi^T W Psi = D on a tensor Gauss grid with more nodes than the degree.
    #[test]
    fn orthogonal_under_tensor_grid() {
        let d = 3;
        let b = mixed(d);
        let rules: Vec<_> = b.univariate().iter().map(|u| u.gauss_rule(d + 1)).collect();
        let grid = tensor_grid(&rules);
        let mut gram = DMatrix::zeros(b.len(), b.len());
        for (pt, w) in grid.points.iter().zip(&grid.weights) {
            let v = nalgebra::DVector::from_vec(b.eval(pt));
            gram += *w * &v * v.transpose();
        }
        let diff = (gram - b.norm_matrix()).abs().max();
        assert!(diff < 1e-12, "{diff}");
    }

    #[test]
    fn zero_dimensions_is_the_constant() {
        let b = PolyBasis::total_degree(vec![], 4);
        assert_eq!(b.len(), 1);
        assert_eq!(b.eval(&[]), vec![1.0]);
        assert_eq!(b.norms(), &[1.0]);
    }

    #[test]
    #[should_panic(expected = "degree")]
    fn low_degree_univariate_rejected() {
        PolyBasis::total_degree(vec![Basis1d::classical(Family::Hermite, 1)], 2);
    }
}
