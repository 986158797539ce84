//! The affine maps `A` from node values to coefficients: eqs (9), (11), (13).

/// How coefficients are computed from node values (eqs 9, 11, 13).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// eq. (9)
    Projection,
    /// eq. (11)
    LeastSquares,
    /// eq. (13)
    WeightedLeastSquares,
}

impl Method {
    /// Parses the config spelling.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "projection" | "pm" => Ok(Self::Projection),
            "least-squares" | "ls" => Ok(Self::LeastSquares),
            "weighted-least-squares" | "gls" => Ok(Self::WeightedLeastSquares),
            other => Err(format!(
                "unknown method \"{other}\" (projection | least-squares | weighted-least-squares)"
            )),
        }
    }
}

