//! The affine maps `A` from node values to coefficients: eqs (9), (11), (13).
//!
//! Every map is `p x q`: coefficients (`p x n`) = `A` * node values (`q x n`).

use super::basis::PolyBasis;
use super::error::PceError;
use super::grid::Grid;
use nalgebra::{DMatrix, DVector, SVD};

/// How coefficients are computed from node values (eqs 9, 11, 13). The config spelling
/// (`[gpc] method`) is the serde one: `projection` (or `pm`) | `least-squares` (`ls`) |
/// `weighted-least-squares` (`gls`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// eq. (9)
    #[serde(alias = "pm")]
    Projection,
    /// eq. (11)
    #[serde(alias = "ls")]
    LeastSquares,
    /// eq. (13)
    #[serde(alias = "gls")]
    WeightedLeastSquares,
}

/// Singular values below this fraction of the largest count as zero (rank deficiency).
const RANK_TOL: f64 = 1e-12;

/// `Psi_ij = Psi_j(omega_i)`, `q x p`.
pub fn collocation_matrix(basis: &PolyBasis, points: &[Vec<f64>]) -> DMatrix<f64> {
    let mut psi = DMatrix::zeros(points.len(), basis.len());
    let mut scratch = vec![0.0; basis.scratch_len()];
    let mut row = vec![0.0; basis.len()];
    for (i, p) in points.iter().enumerate() {
        basis.eval_into(p, &mut scratch, &mut row);
        psi.row_mut(i).copy_from_slice(&row);
    }
    psi
}

/// `W = diag(w_j)`.
fn weight_matrix(grid: &Grid) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_column_slice(&grid.weights))
}

/// eq. (9): `D^{-1} Psi^T W`, the Gauss-quadrature projection (8b) of (8a).
pub fn projection_map(basis: &PolyBasis, grid: &Grid) -> DMatrix<f64> {
    let mut a = collocation_matrix(basis, &grid.points).transpose() * weight_matrix(grid);
    for (mut row, n) in a.row_iter_mut().zip(basis.norms()) {
        row /= *n;
    }
    a
}

/// eq. (11): `(Psi^T Psi)^{-1} Psi^T`, the least-squares solution of (10), computed as the
/// pseudo-inverse `R^{-1} Q^T` of `Psi` by QR (never forming the normal equations).
///
/// Err if there are fewer points than basis functions or `Psi` is numerically rank deficient.
pub fn least_squares_map(basis: &PolyBasis, grid: &Grid) -> Result<DMatrix<f64>, PceError> {
    pseudo_inverse(collocation_matrix(basis, &grid.points))
}

/// eq. (13): `(Psi^T W Psi)^{-1} Psi^T W`, the weighted least-squares solution of (12).
///
/// With non-negative weights this is `pinv(W^(1/2) Psi) W^(1/2)` (QR, well conditioned); a grid
/// with negative weights (sparse grids) falls back to solving the normal equations of (14) by
/// LU. Err if the system is rank deficient.
pub fn weighted_least_squares_map(
    basis: &PolyBasis,
    grid: &Grid,
) -> Result<DMatrix<f64>, PceError> {
    let psi = collocation_matrix(basis, &grid.points);
    if grid.weights.iter().all(|w| *w >= 0.0) {
        let sqrt_w = DVector::from_iterator(grid.len(), grid.weights.iter().map(|w| w.sqrt()));
        let mut scaled = psi;
        for (mut row, s) in scaled.row_iter_mut().zip(sqrt_w.iter()) {
            row *= *s;
        }
        let mut a = pseudo_inverse(scaled)?;
        for (mut col, s) in a.column_iter_mut().zip(sqrt_w.iter()) {
            col *= *s;
        }
        Ok(a)
    } else {
        let gram = gram_matrix(basis, grid);
        check_rank(&gram)?;
        let rhs = psi.transpose() * weight_matrix(grid);
        gram.full_piv_lu().solve(&rhs).ok_or(PceError::Singular {
            what: "normal equations",
        })
    }
}

/// eq. (14): `Psi^T W Psi`, which equals `D` when the rule is exact to degree `2d`.
pub fn gram_matrix(basis: &PolyBasis, grid: &Grid) -> DMatrix<f64> {
    let psi = collocation_matrix(basis, &grid.points);
    psi.transpose() * weight_matrix(grid) * psi
}

/// The map `A` (`p x q`) of `method`: coefficients (`p x n`) = `A` * node values (`q x n`).
pub fn coefficient_map(
    method: Method,
    basis: &PolyBasis,
    grid: &Grid,
) -> Result<DMatrix<f64>, PceError> {
    match method {
        Method::Projection => Ok(projection_map(basis, grid)),
        Method::LeastSquares => least_squares_map(basis, grid),
        Method::WeightedLeastSquares => weighted_least_squares_map(basis, grid),
    }
}

/// Moore-Penrose inverse of a full-column-rank `m` (`q x p`, `q >= p`): rank checked with the
/// singular values, then `R^{-1} Q^T` from a Householder QR (nalgebra's SVD vectors are less
/// accurate than its QR: `A Psi - I` ~ 1e-11 against 1e-15 on a condition-13 example).
fn pseudo_inverse(m: DMatrix<f64>) -> Result<DMatrix<f64>, PceError> {
    let (q, p) = m.shape();
    if q < p {
        return Err(PceError::TooFewPoints {
            points: q,
            coefficients: p,
        });
    }
    check_rank(&m)?;
    let qr = m.qr();
    qr.r()
        .solve_upper_triangular(&qr.q().transpose())
        .ok_or(PceError::Singular {
            what: "collocation matrix",
        })
}

/// Err unless the smallest singular value exceeds [`RANK_TOL`] times the largest.
fn check_rank(m: &DMatrix<f64>) -> Result<(), PceError> {
    let sv = SVD::new(m.clone(), false, false).singular_values;
    let (smin, smax) = (sv.min(), sv.max());
    if smin > RANK_TOL * smax {
        Ok(())
    } else {
        Err(PceError::RankDeficient { smin, smax })
    }
}

#[cfg(test)]
mod tests {
    use super::super::family::askey_basis;
    use super::super::grid::tensor_grid;
    use super::super::Distribution;
    use super::*;

    fn dists() -> Vec<Distribution> {
        vec![
            Distribution::Uniform {
                low: 1.0,
                high: 3.0,
            },
            Distribution::Normal {
                mean: 0.0,
                std: 2.0,
            },
        ]
    }

    fn setup(degree: usize, nodes: usize) -> (PolyBasis, Grid) {
        let uni: Vec<_> = dists().iter().map(|d| askey_basis(d, degree)).collect();
        let grid = tensor_grid(&uni.iter().map(|b| b.gauss_rule(nodes)).collect::<Vec<_>>());
        (PolyBasis::total_degree(uni, degree), grid)
    }

    /// A polynomial of total degree 3 in the standard variables.
    fn poly(x: &[f64]) -> f64 {
        1.5 - 2.0 * x[0] + 0.7 * x[1] * x[1] * x[0] + x[1].powi(3) - 0.25 * x[0] * x[0]
    }

    fn values(grid: &Grid) -> DVector<f64> {
        DVector::from_iterator(grid.len(), grid.points.iter().map(|p| poly(p)))
    }

    #[test]
    fn all_maps_reproduce_degree_d_polynomials() {
        let (basis, grid) = setup(3, 4);
        for m in [
            Method::Projection,
            Method::LeastSquares,
            Method::WeightedLeastSquares,
        ] {
            let a = coefficient_map(m, &basis, &grid).unwrap();
            assert_eq!(a.shape(), (basis.len(), grid.len()));
            let c = &a * values(&grid);
            for xi in [[0.3, -0.8], [-0.95, 2.2], [0.0, 0.0]] {
                let err = (basis.evaluate(c.as_slice(), &xi) - poly(&xi)).abs();
                assert!(err < 1e-11, "{m:?} {err}");
            }
        }
    }

    /// LS on scattered (non-Gauss) points still reproduces a degree-d polynomial exactly.
    #[test]
    fn least_squares_on_scattered_points() {
        let (basis, _) = setup(3, 4);
        let points: Vec<Vec<f64>> = (0..25)
            .map(|k| {
                let t = k as f64;
                vec![(0.37 * t).sin(), 2.0 * (0.91 * t + 0.3).cos()]
            })
            .collect();
        let grid = Grid {
            weights: vec![1.0 / 25.0; 25],
            points,
        };
        let a = least_squares_map(&basis, &grid).unwrap();
        let c = &a * values(&grid);
        let xi = [0.41, -1.3];
        assert!((basis.evaluate(c.as_slice(), &xi) - poly(&xi)).abs() < 1e-10);
    }

    /// eq. (14): with a rule exact to degree 2d, Psi^T W Psi = D and PM = gLS.
    #[test]
    fn projection_equals_weighted_least_squares_when_exact() {
        let (basis, grid) = setup(3, 4);
        assert!(
            (gram_matrix(&basis, &grid) - basis.norm_matrix())
                .abs()
                .max()
                < 1e-12
        );
        let pm = projection_map(&basis, &grid);
        let gls = weighted_least_squares_map(&basis, &grid).unwrap();
        assert!((pm - gls).abs().max() < 1e-11);
    }

    /// On a rule that is not exact to degree 2d (equal weights on a uniform grid) PM no longer
    /// equals gLS: gLS still reproduces the polynomial, PM does not.
    #[test]
    fn projection_differs_from_gls_when_inexact() {
        let (basis, _) = setup(3, 4);
        let mut points = vec![];
        for i in 0..5 {
            for j in 0..5 {
                points.push(vec![-1.0 + 0.5 * i as f64, -3.0 + 1.5 * j as f64]);
            }
        }
        let grid = Grid {
            weights: vec![1.0 / 25.0; 25],
            points,
        };
        let pm = projection_map(&basis, &grid);
        let gls = weighted_least_squares_map(&basis, &grid).unwrap();
        assert!((&pm - &gls).abs().max() > 1e-3);
        let xi = [0.2, 0.9];
        let fit = |a: &DMatrix<f64>| basis.evaluate((a * values(&grid)).as_slice(), &xi);
        assert!((fit(&gls) - poly(&xi)).abs() < 1e-10);
        assert!((fit(&pm) - poly(&xi)).abs() > 1e-3);
    }

    #[test]
    fn too_few_points_is_an_error() {
        let (basis, grid) = setup(3, 2);
        assert!(least_squares_map(&basis, &grid)
            .unwrap_err()
            .to_string()
            .contains("4 collocation"));
        // 16 >= 15 points, but P_4(xi_0) vanishes on the 4-node Gauss rule: rank deficient.
        let (basis, grid) = setup(4, 4);
        assert!(least_squares_map(&basis, &grid)
            .unwrap_err()
            .to_string()
            .contains("rank"));
    }

    #[test]
    fn projection_of_a_basis_function_is_a_unit_vector() {
        let (basis, grid) = setup(2, 3);
        let a = projection_map(&basis, &grid);
        for j in 0..basis.len() {
            let v =
                DVector::from_iterator(grid.len(), grid.points.iter().map(|p| basis.eval(p)[j]));
            let c = &a * v;
            for i in 0..basis.len() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((c[i] - want).abs() < 1e-12);
            }
        }
    }

    proptest::proptest! {
        /// Random coefficients -> values on the grid -> each map gives the coefficients back.
        #[test]
        fn round_trip_random_coefficients(c in proptest::collection::vec(-10.0f64..10.0, 10)) {
            let (basis, grid) = setup(3, 4);
            let psi = collocation_matrix(&basis, &grid.points);
            let v = &psi * DVector::from_column_slice(&c);
            for m in [Method::Projection, Method::LeastSquares, Method::WeightedLeastSquares] {
                let back = coefficient_map(m, &basis, &grid).unwrap() * &v;
                for (b, want) in back.iter().zip(&c) {
                    proptest::prop_assert!((b - want).abs() < 1e-11, "{:?}", m);
                }
            }
        }
    }
}
