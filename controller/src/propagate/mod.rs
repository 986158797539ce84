//! Uncertainty propagation through ODEs (section III.C).

/// Decoupled (eq 17) or coupled (eqs 18-19) propagation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Coupling {
    /// eq. (17)
    Decoupled,
    /// eqs. (18)-(19)
    Coupled,
}

impl Coupling {
    /// Parses the config spelling.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "decoupled" => Ok(Self::Decoupled),
            "coupled" => Ok(Self::Coupled),
            other => Err(format!("unknown coupling \"{other}\" (decoupled | coupled)")),
        }
    }
}

