//! The campaign's draws of the uncertain parameters from their priors ([`draw_parameters`],
//! [`PriorDraws`]), a consecutive run of them ([`DrawSet`]: a slice's, the tuning's), and the
//! priors' supports ([`parameter_support`]).

use crate::config::{Config, ConfigError};
use crate::model::REST_ANGLE;
use crate::prior::Prior;
use crate::setup::Uncertainty;
use std::collections::BTreeMap;

/// The campaign's draws of every uncertain parameter from its prior.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorDraws {
    /// The uncertain parameters' indices in the model's parameter vector, in `[[uncertain]]`
    /// order.
    pub indices: Vec<usize>,
    /// Their names, in that order.
    pub names: Vec<&'static str>,
    /// Per draw, the value of each uncertain parameter (in that order).
    pub values: Vec<Vec<f64>>,
    /// Per draw, the plant's rest angle: drawn, or the configured one when it is not uncertain.
    pub rest_angles: Vec<f64>,
}

impl PriorDraws {
    /// The draws given by their rest angles alone (the rest angle the one uncertain parameter).
    pub fn rest_angles(angles: &[f64]) -> Self {
        Self {
            indices: vec![REST_ANGLE],
            names: vec![crate::model::PARAMETER_NAMES[REST_ANGLE]],
            values: angles.iter().map(|&a| vec![a]).collect(),
            rest_angles: angles.to_vec(),
        }
    }

    /// Number of draws.
    pub fn len(&self) -> usize {
        self.rest_angles.len()
    }

    /// No draw.
    pub fn is_empty(&self) -> bool {
        self.rest_angles.is_empty()
    }
}

/// Consecutive draws of a campaign: draw `first + i` has the rest angle `angles[i]` and the
/// uncertain parameters' values `values[i]`.
#[derive(Clone, Copy, Debug)]
pub struct DrawSet<'a> {
    /// Index of the first draw in the campaign.
    pub first: usize,
    /// The rest angles.
    pub angles: &'a [f64],
    /// The uncertain parameters' values, per draw.
    pub values: &'a [Vec<f64>],
    /// Their indices in the model's parameter vector.
    pub indices: &'a [usize],
    /// Their names.
    pub names: &'a [&'static str],
}

impl<'a> DrawSet<'a> {
    /// All of `draws`, from draw 0.
    pub fn all(draws: &'a PriorDraws) -> Self {
        Self::slice(draws, 0..draws.len())
    }

    /// The draws `range` (campaign indices) of the campaign's `all`.
    pub fn slice(all: &'a PriorDraws, range: std::ops::Range<usize>) -> Self {
        Self {
            first: range.start,
            angles: &all.rest_angles[range.clone()],
            values: &all.values[range],
            indices: &all.indices,
            names: &all.names,
        }
    }

    /// Number of draws.
    pub fn len(&self) -> usize {
        self.angles.len()
    }

    /// No draw at all.
    pub fn is_empty(&self) -> bool {
        self.angles.is_empty()
    }

    /// The `(index, value)` pairs of draw `k` of this set.
    pub(crate) fn parameters(&self, k: usize) -> Vec<(usize, f64)> {
        self.indices
            .iter()
            .copied()
            .zip(self.values[k].iter().copied())
            .collect()
    }

    /// The drawn values of draw `k` by parameter name.
    pub(crate) fn named(&self, k: usize) -> BTreeMap<String, f64> {
        self.names
            .iter()
            .zip(&self.values[k])
            .map(|(n, v)| (n.to_string(), *v))
            .collect()
    }
}

/// `n` draws (seeded) of every uncertain parameter of the configured model from its
/// distribution: per draw, one sample of each in `[[uncertain]]` order from one seeded stream,
/// so that a configuration whose only uncertain parameter is the rest angle draws exactly
/// [`draw_rest_angles`]. The rest angles are the drivetrain's (the configured one where it is
/// not uncertain; unused for another model).
pub fn draw_parameters(cfg: &Config, n: usize, seed: u64) -> Result<PriorDraws, ConfigError> {
    let prior = Prior::from_config(cfg)?;
    prior.require_any().map_err(|_| {
        needs("the campaign draws the uncertain parameters: configure at least one")
    })?;
    let values = prior.draws(n, seed);
    let at = prior.indices.iter().position(|&i| i == REST_ANGLE);
    let rest_angles = values
        .iter()
        .map(|v| at.map_or(cfg.plant.rest_angle, |k| v[k]))
        .collect();
    Ok(PriorDraws {
        indices: prior.indices,
        names: prior.names,
        values,
        rest_angles,
    })
}

/// `n` rest angles drawn (seeded) from the configured rest-angle distribution.
pub fn draw_rest_angles(cfg: &Config, n: usize, seed: u64) -> Result<Vec<f64>, ConfigError> {
    Prior::from_config(cfg)?
        .draws_of("rest_angle", n, seed)
        .map_err(|_| needs("the campaign needs an uncertain rest_angle"))
}

/// The campaign's error for a configuration without the uncertain parameters it draws.
fn needs(message: &str) -> ConfigError {
    ConfigError::Invalid {
        key: "uncertain".into(),
        message: message.into(),
    }
}

/// The support of the configured prior of parameter `name` (a bounded prior's; otherwise its
/// mean +- 3 standard deviations); `None` when `name` is not uncertain.
pub fn parameter_support(cfg: &Config, name: &str) -> Result<Option<(f64, f64)>, ConfigError> {
    let unc = Uncertainty::from_config(cfg)?;
    let names = cfg.model.parameter_names();
    let Some(k) = unc.indices.iter().position(|&i| names[i] == name) else {
        return Ok(None);
    };
    let d = &unc.dists[k];
    let (lo, hi) = d.standard_support();
    if lo.is_finite() && hi.is_finite() {
        Ok(Some((d.to_physical(lo), d.to_physical(hi))))
    } else {
        let (m, s) = (d.mean(), d.variance().sqrt());
        Ok(Some((m - 3.0 * s, m + 3.0 * s)))
    }
}

/// The support of the configured rest-angle prior ([`parameter_support`] of `rest_angle`, an
/// error when the rest angle is not uncertain): its outer 10% on each side are the adaptive
/// criteria's "ends".
pub fn prior_support(cfg: &Config) -> Result<(f64, f64), ConfigError> {
    parameter_support(cfg, "rest_angle")?.ok_or_else(|| ConfigError::Invalid {
        key: "uncertain".into(),
        message: "the adaptive MPC's criteria need an uncertain rest_angle".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_seeded_and_inside_the_support() {
        let cfg = Config::paper();
        let a = draw_rest_angles(&cfg, 200, 7).unwrap();
        assert_eq!(a, draw_rest_angles(&cfg, 200, 7).unwrap());
        assert_ne!(a, draw_rest_angles(&cfg, 200, 8).unwrap());
        let (lo, hi) = (
            std::f64::consts::FRAC_PI_4,
            3.0 * std::f64::consts::FRAC_PI_4,
        );
        assert!(a.iter().all(|x| (lo..=hi).contains(x)));
        // Uniform: the mean is the midpoint within 4 standard errors.
        let mean = a.iter().sum::<f64>() / 200.0;
        let se = (hi - lo) / 12f64.sqrt() / 200f64.sqrt();
        assert!((mean - std::f64::consts::FRAC_PI_2).abs() < 4.0 * se);
    }

    /// Every uncertain parameter is drawn from its own prior, seeded; with the rest angle the
    /// only one, the draws are [`draw_rest_angles`]' (the campaigns before the extension).
    #[test]
    fn every_uncertain_parameter_is_drawn_and_the_one_parameter_draws_are_unchanged() {
        let cfg = Config::paper();
        let d = draw_parameters(&cfg, 50, 7).unwrap();
        assert_eq!(d.rest_angles, draw_rest_angles(&cfg, 50, 7).unwrap());
        assert_eq!(d.indices, vec![REST_ANGLE]);
        let two = Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/two_parameters.toml"
        ))))
        .unwrap();
        let d = draw_parameters(&two, 400, 7).unwrap();
        assert_eq!(d, draw_parameters(&two, 400, 7).unwrap());
        assert_ne!(d, draw_parameters(&two, 400, 8).unwrap());
        let unc = Uncertainty::from_config(&two).unwrap();
        assert_eq!(d.indices, unc.indices);
        for (k, dist) in unc.dists.iter().enumerate() {
            let v: Vec<f64> = d.values.iter().map(|x| x[k]).collect();
            let (lo, hi) = dist.standard_support();
            let (lo, hi) = (dist.to_physical(lo), dist.to_physical(hi));
            assert!(v.iter().all(|x| (lo..=hi).contains(x)), "{k}");
            // Uniform priors: the mean within 4 standard errors of the midpoint.
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let se = (hi - lo) / 12f64.sqrt() / (v.len() as f64).sqrt();
            assert!((mean - 0.5 * (lo + hi)).abs() < 4.0 * se, "{k}: {mean}");
        }
        let rest = unc.indices.iter().position(|&i| i == REST_ANGLE).unwrap();
        assert!(d
            .values
            .iter()
            .zip(&d.rest_angles)
            .all(|(v, a)| v[rest] == *a));
        // Without an uncertain rest angle the plant keeps the configured one.
        let mut damping_only = two.clone();
        damping_only.uncertain.retain(|u| u.parameter == "damping");
        let d = draw_parameters(&damping_only, 5, 1).unwrap();
        assert!(d.rest_angles.iter().all(|a| *a == two.plant.rest_angle));
    }
}
