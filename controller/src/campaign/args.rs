//! The campaign's flag values that parse on their own (the controller list aside, which is
//! [`super::kind::Selection`]'s): a scenario `CONTROL_HZ:TORQUE_BOUND`, and the errors of
//! those and of a shard `K/N` ([`CampaignArgError`]).

use super::kind::ListError;

/// A campaign flag that does not parse (the message names what was expected).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CampaignArgError {
    /// A controller list that does not parse.
    #[error(transparent)]
    Controllers(#[from] ListError),
    /// A scenario without its `:`.
    #[error("{0:?}: expected CONTROL_HZ:TORQUE_BOUND")]
    ScenarioShape(String),
    /// A scenario's rate or bound that is not a positive number.
    #[error("{input:?}: {what} must be a positive number")]
    NotPositive {
        /// The scenario as given.
        input: String,
        /// Which of its two numbers.
        what: &'static str,
    },
    /// A control rate above the plant's.
    #[error("{0:?}: the control rate cannot exceed the plant's 1000 Hz")]
    RateTooHigh(String),
    /// A shard that is not `K/N` with `1 <= K <= N`.
    #[error("expected K/N with 1 <= K <= N (e.g. 3/8), got {0:?}")]
    Shard(String),
}

/// Parses a scenario `CONTROL_HZ:TORQUE_BOUND` (the control rate at most the plant's 1000 Hz).
pub fn parse_scenario(s: &str) -> Result<(f64, f64), CampaignArgError> {
    let (hz, bound) = s
        .split_once(':')
        .ok_or_else(|| CampaignArgError::ScenarioShape(s.into()))?;
    let parse = |v: &str, what: &'static str| -> Result<f64, CampaignArgError> {
        match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
            _ => Err(CampaignArgError::NotPositive {
                input: s.into(),
                what,
            }),
        }
    };
    let hz = parse(hz, "the control rate")?;
    if hz > 1000.0 {
        return Err(CampaignArgError::RateTooHigh(s.into()));
    }
    Ok((hz, parse(bound, "the torque bound")?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::kind::{Kind, Selection};

    #[test]
    fn lists_and_scenarios_parse_or_name_the_problem() {
        let s = Selection::parse("robust, oracle").unwrap();
        assert!(s.contains(Kind::Robust) && s.contains(Kind::Oracle) && !s.contains(Kind::Nominal));
        assert!(Selection::parse("robust,magic")
            .unwrap_err()
            .to_string()
            .contains("magic"));
        assert!(Selection::parse(" , ").is_err());
        assert_eq!(parse_scenario("50:1.5"), Ok((50.0, 1.5)));
        assert!(parse_scenario("2000:3")
            .unwrap_err()
            .to_string()
            .contains("1000 Hz"));
        assert!(parse_scenario("100").is_err());
        assert!(parse_scenario("100:-1")
            .unwrap_err()
            .to_string()
            .contains("torque bound"));
    }
}
