//! The bundle used by propagation and the OCP: distributions, basis, grid and map `A`.

use super::basis::PolyBasis;
use super::distribution::Distribution;
use super::error::PceError;
use super::family::{askey_basis, Basis1d};
use super::grid::{smolyak_grid_of, tensor_grid, Grid, GridKind};
use super::maps::{coefficient_map, Method};
use super::moments;
use super::stieltjes::arbitrary_basis;
use nalgebra::{DMatrix, DVectorView, DVectorViewMut};

/// How the univariate basis of one uncertain dimension is obtained (`[[uncertain]] basis`:
/// `askey` | `arbitrary`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BasisKind {
    /// Classical Wiener-Askey polynomials of the distribution's family.
    #[default]
    Askey,
    /// Generated numerically from the density (Stieltjes).
    Arbitrary,
}

/// Distributions, total-degree basis, collocation grid (tensor or Smolyak) and coefficient map
/// `A` (`p x q`).
#[derive(Clone, Debug)]
pub struct Chaos {
    /// One distribution per uncertain dimension.
    pub dists: Vec<Distribution>,
    /// The basis `Psi` (`p` functions).
    pub basis: PolyBasis,
    /// The collocation grid (`q` points, standard variables).
    pub grid: Grid,
    /// `A`, `p x q`: coefficients = `A` * node values.
    pub map: DMatrix<f64>,
    /// How `map` was computed.
    pub method: Method,
}

impl Chaos {
    /// Builds the basis per dimension (Askey or arbitrary), a `nodes_per_dim`-node Gauss rule per
    /// dimension from the same measure's recurrence, their tensor grid and the map of `method`.
    ///
    /// No dimensions gives the deterministic problem: `p = q = 1`, one point of weight 1.
    ///
    /// ```
    /// use controller::pce::{BasisKind, Chaos, Distribution, Method};
    ///
    /// // x ~ U(0, 2) and f(x) = x^2: degree-2 Legendre chaos, 3 Gauss nodes, projection.
    /// let x = Distribution::Uniform { low: 0.0, high: 2.0 };
    /// let chaos = Chaos::new(&[x], &[BasisKind::Askey], 2, 3, Method::Projection)?;
    /// let values: Vec<f64> = (0..chaos.nodes())
    ///     .map(|j| chaos.physical_point(j)[0].powi(2))
    ///     .collect();
    /// let mut coeffs = vec![0.0; chaos.len()];
    /// chaos.coefficients_into(&values, &mut coeffs);
    /// // eq. (6) against the analytic moments: E[x^2] = 4/3, Var[x^2] = 16/5 - 16/9.
    /// assert!((chaos.mean(&coeffs) - 4.0 / 3.0).abs() < 1e-12);
    /// assert!((chaos.std_dev(&coeffs) - (64.0f64 / 45.0).sqrt()).abs() < 1e-12);
    /// # Ok::<(), controller::pce::PceError>(())
    /// ```
    pub fn new(
        dists: &[Distribution],
        kinds: &[BasisKind],
        degree: usize,
        nodes_per_dim: usize,
        method: Method,
    ) -> Result<Self, PceError> {
        Self::with_grid(
            dists,
            kinds,
            degree,
            nodes_per_dim,
            method,
            GridKind::Tensor,
        )
    }

    /// [`Chaos::new`] on the chosen grid: the tensor grid of `nodes_per_dim`-point rules or the
    /// Smolyak grid of level `degree + 1` built from the same measures' Gauss rules.
    pub fn with_grid(
        dists: &[Distribution],
        kinds: &[BasisKind],
        degree: usize,
        nodes_per_dim: usize,
        method: Method,
        grid: GridKind,
    ) -> Result<Self, PceError> {
        if dists.len() != kinds.len() {
            return Err(PceError::KindCount {
                distributions: dists.len(),
                kinds: kinds.len(),
            });
        }
        if nodes_per_dim == 0 {
            return Err(PceError::NoNodes);
        }
        let univariate = dists
            .iter()
            .zip(kinds)
            .enumerate()
            .map(|(k, (d, kind))| {
                univariate(d, *kind, degree, nodes_per_dim.max(degree + 1)).map_err(|e| {
                    PceError::Dimension {
                        dimension: k,
                        error: Box::new(e),
                    }
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let grid = match grid {
            GridKind::Tensor => {
                let rules: Vec<_> = univariate
                    .iter()
                    .map(|b| b.gauss_rule(nodes_per_dim))
                    .collect();
                tensor_grid(&rules)
            }
            GridKind::Smolyak => {
                smolyak_grid_of(univariate.len(), GridKind::smolyak_level(degree), |k, l| {
                    univariate[k].gauss_rule(l)
                })
            }
        };
        let basis = PolyBasis::total_degree(univariate, degree);
        let map = coefficient_map(method, &basis, &grid)?;
        Ok(Self {
            dists: dists.to_vec(),
            basis,
            grid,
            map,
            method,
        })
    }

    /// Number of basis functions `p`.
    pub fn len(&self) -> usize {
        self.basis.len()
    }

    /// Never true (`p >= 1`); provided for API completeness.
    pub fn is_empty(&self) -> bool {
        self.basis.is_empty()
    }

    /// Number of collocation points `q`.
    pub fn nodes(&self) -> usize {
        self.grid.len()
    }

    /// Grid point `j` in physical units (each coordinate through its `to_physical`).
    pub fn physical_point(&self, j: usize) -> Vec<f64> {
        self.grid.points[j]
            .iter()
            .zip(&self.dists)
            .map(|(xi, d)| d.to_physical(*xi))
            .collect()
    }

    /// `out` (`p`) = `A` * `values` (`q`), allocation-free.
    pub fn coefficients_into(&self, values: &[f64], out: &mut [f64]) {
        let v = DVectorView::from_slice(values, self.nodes());
        let mut o = DVectorViewMut::from_slice(out, self.len());
        o.gemv(1.0, &self.map, &v, 0.0);
    }

    /// eq. (6) mean of the expansion with coefficients `coeffs`.
    pub fn mean(&self, coeffs: &[f64]) -> f64 {
        moments::mean(coeffs, self.basis.norms())
    }

    /// Standard deviation from eq. (6).
    pub fn std_dev(&self, coeffs: &[f64]) -> f64 {
        moments::std_dev(coeffs, self.basis.norms())
    }
}

/// Univariate basis of one dimension; arbitrary bases get a recurrence long enough for the grid
/// (tensor: `nodes`; Smolyak: `degree + 1`, at most `nodes.max(degree + 1)` either way).
fn univariate(
    d: &Distribution,
    kind: BasisKind,
    degree: usize,
    nodes: usize,
) -> Result<Basis1d, PceError> {
    d.validate()?;
    match kind {
        BasisKind::Askey => Ok(askey_basis(d, degree)),
        BasisKind::Arbitrary => arbitrary_basis(d, degree, nodes),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dists() -> Vec<Distribution> {
        vec![
            Distribution::Uniform {
                low: 0.5,
                high: 1.5,
            },
            Distribution::Beta {
                alpha: 2.0,
                beta: 2.0,
                low: -1.0,
                high: 3.0,
            },
        ]
    }

    /// Mean and std of `x = w0 * w1` (independent): E = m0 m1, Var = E0^2 E1^2 - m0^2 m1^2.
    fn check(chaos: &Chaos) {
        let d = &chaos.dists;
        let values: Vec<f64> = (0..chaos.nodes())
            .map(|j| chaos.physical_point(j).iter().product())
            .collect();
        let mut c = vec![0.0; chaos.len()];
        chaos.coefficients_into(&values, &mut c);
        let (m0, m1) = (d[0].mean(), d[1].mean());
        let s0 = d[0].variance() + m0 * m0;
        let s1 = d[1].variance() + m1 * m1;
        assert!((chaos.mean(&c) - m0 * m1).abs() < 1e-10);
        assert!((chaos.std_dev(&c) - (s0 * s1 - (m0 * m1).powi(2)).sqrt()).abs() < 1e-10);
    }

    #[test]
    fn every_method_and_kind_gets_the_moments() {
        for method in [
            Method::Projection,
            Method::LeastSquares,
            Method::WeightedLeastSquares,
        ] {
            for kind in [BasisKind::Askey, BasisKind::Arbitrary] {
                let chaos = Chaos::new(&dists(), &[kind, kind], 3, 4, method).unwrap();
                assert_eq!((chaos.len(), chaos.nodes()), (10, 16));
                check(&chaos);
            }
        }
    }

    #[test]
    fn physical_points_are_mapped() {
        let chaos = Chaos::new(&dists(), &[BasisKind::Askey; 2], 1, 2, Method::Projection).unwrap();
        let s = 1.0 / 3f64.sqrt();
        let p = chaos.physical_point(1);
        assert!((p[0] - (1.0 - 0.5 * s)).abs() < 1e-14);
        assert!(p[1] > 1.0);
    }

    #[test]
    fn no_uncertainty_is_deterministic() {
        let chaos = Chaos::new(&[], &[], 4, 5, Method::LeastSquares).unwrap();
        assert_eq!((chaos.len(), chaos.nodes()), (1, 1));
        assert!(chaos.physical_point(0).is_empty());
        let mut c = [0.0];
        chaos.coefficients_into(&[4.2], &mut c);
        assert!((c[0] - 4.2).abs() < 1e-15);
        assert!((chaos.mean(&c) - 4.2).abs() < 1e-15);
        assert_eq!(chaos.std_dev(&c), 0.0);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(Chaos::new(&dists(), &[BasisKind::Askey], 2, 3, Method::Projection).is_err());
        let bad = [Distribution::Normal {
            mean: 0.0,
            std: -1.0,
        }];
        let e = Chaos::new(&bad, &[BasisKind::Askey], 2, 3, Method::Projection).unwrap_err();
        assert!(e.to_string().contains("std"), "{e}");
        // LS with fewer points than coefficients.
        assert!(Chaos::new(&dists(), &[BasisKind::Askey; 2], 3, 2, Method::LeastSquares).is_err());
        let parse = |s: &str| serde_json::from_value::<BasisKind>(s.into());
        assert_eq!(parse("arbitrary").unwrap(), BasisKind::Arbitrary);
        assert!(parse("x").is_err());
    }
}
