//! Polynomial chaos maths (section III): no ODEs here.
//!
//! - [`family`]: Wiener-Askey families, monic recurrences, univariate bases
//! - [`quadrature`]: Gauss rules (Golub-Welsch)
//! - [`mod@stieltjes`]: bases of arbitrary densities ("for arbitrary PDF a basis can be generated")
//! - [`multiindex`], [`basis`]: total-degree multivariate bases (eq. 4, footnote 1)
//! - [`grid`]: tensor and Smolyak collocation grids
//! - [`regenerate`]: basis, Gauss rule and map regenerated in place for a discrete measure
//! - [`maps`]: coefficient maps, eqs (9), (11), (13), (14)
//! - [`moments`]: eq. (6), bands, sampled quantiles
//! - [`germ`]: quasi-random germ samples and the basis at them (quantiles of an expansion)
//! - [`normal`]: the standard normal distribution and quantile functions
//! - [`chaos`]: the bundle used by propagation and the OCP
//! - [`error`]: why one of them cannot be built

pub mod basis;
pub mod chaos;
pub mod distribution;
pub mod error;
pub mod family;
pub mod germ;
pub mod grid;
pub mod maps;
pub mod moments;
pub mod multiindex;
pub mod normal;
pub mod quadrature;
pub mod regenerate;
pub mod stieltjes;

pub use basis::PolyBasis;
pub use chaos::{BasisKind, Chaos};
pub use distribution::{physical_draws, standard_draws, Distribution};
pub use error::PceError;
pub use family::{askey_basis, Basis1d, Family, Recurrence};
pub use germ::{
    germ_samples, halton, sample_quantile, standard_quantile, GermSamples, SampleQuantile,
};
pub use grid::{smolyak_grid, smolyak_grid_of, tensor_grid, Grid, GridKind};
pub use maps::{
    coefficient_map, collocation_matrix, gram_matrix, least_squares_map, projection_map,
    weighted_least_squares_map, Method,
};
pub use moments::{
    band99, covariance, mean, quantiles_by_sampling, second_moment, std_dev, variance, Z99,
};
pub use multiindex::total_degree;
pub use normal::{normal_cdf, normal_quantile};
pub use quadrature::{gauss_rule, GaussRule};
pub use regenerate::{BasisRegenerator, RegenerateError};
pub use stieltjes::{arbitrary_basis, recurrence_for_density, recurrence_from_samples, stieltjes};
