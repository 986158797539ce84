//! Univariate orthogonal polynomial families (three-term recurrences).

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
