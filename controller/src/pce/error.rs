//! Why a distribution, a basis or a coefficient map cannot be built.

/// An error of the polynomial chaos layer; the message names the offending quantity.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PceError {
    /// Some parameters of a distribution are not finite (`what` lists them).
    #[error("{what} must be finite")]
    NotFinite {
        /// The parameters, as in "low and high".
        what: &'static str,
    },
    /// An interval with `low >= high`.
    #[error("low ({low}) must be < high ({high})")]
    EmptyInterval {
        /// Lower bound.
        low: f64,
        /// Upper bound.
        high: f64,
    },
    /// A normal distribution's standard deviation is not positive.
    #[error("std ({0}) must be > 0")]
    NonPositiveStd(f64),
    /// A beta distribution's shape parameters are not positive.
    #[error("alpha ({alpha}) and beta ({beta}) must be > 0")]
    NonPositiveBetaShape {
        /// `alpha`.
        alpha: f64,
        /// `beta`.
        beta: f64,
    },
    /// A gamma distribution's shape or scale is not positive.
    #[error("shape ({shape}) and scale ({scale}) must be > 0")]
    NonPositiveGamma {
        /// Shape.
        shape: f64,
        /// Scale.
        scale: f64,
    },
    /// A density's support is empty or not a number.
    #[error("invalid support ({lo}, {hi})")]
    InvalidSupport {
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
    /// A density is negative or not finite at a quadrature point.
    #[error("density is {value} at {at}")]
    BadDensity {
        /// The density's value.
        value: f64,
        /// Where.
        at: f64,
    },
    /// A density integrates to zero.
    #[error("density has no mass on its support")]
    NoMass,
    /// A density's weighted tail is not finite.
    #[error("density is not finite at {0}")]
    DensityNotFinite(f64),
    /// A density's tail decays too slowly to truncate its support.
    #[error("density tail does not decay fast enough to truncate")]
    HeavyTail,
    /// Least squares with fewer points than coefficients.
    #[error("{points} collocation points cannot determine {coefficients} coefficients")]
    TooFewPoints {
        /// Collocation points.
        points: usize,
        /// Basis functions.
        coefficients: usize,
    },
    /// A linear system of a coefficient map is singular (`what`: "normal equations" or
    /// "collocation matrix").
    #[error("{what} is singular")]
    Singular {
        /// The system.
        what: &'static str,
    },
    /// The collocation (or Gram) matrix is numerically rank deficient.
    #[error("collocation matrix is rank deficient (singular values {smin:e} / {smax:e})")]
    RankDeficient {
        /// Smallest singular value.
        smin: f64,
        /// Largest singular value.
        smax: f64,
    },
    /// One basis kind is needed per distribution.
    #[error("{distributions} distributions but {kinds} basis kinds")]
    KindCount {
        /// Distributions given.
        distributions: usize,
        /// Basis kinds given.
        kinds: usize,
    },
    /// A Gauss rule of no nodes.
    #[error("nodes_per_dim must be >= 1")]
    NoNodes,
    /// The basis of one uncertain dimension cannot be built.
    #[error("uncertain dimension {dimension}: {error}")]
    Dimension {
        /// The dimension's index.
        dimension: usize,
        /// Why.
        error: Box<PceError>,
    },
}
