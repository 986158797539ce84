//! Drawing from the configured priors: the one home of every seeded draw of the uncertain
//! parameters ([`Prior`]), which the campaign, plant-sim's `--seed`, the soak's plants and the
//! offline OCP's Monte Carlo samples all take, and the one error of a draw the configuration
//! cannot make ([`NotUncertain`]).
//!
//! Every draw is [`physical_draws`]: one ChaCha8 stream seeded with the seed, per draw one
//! sample of each drawn parameter in `[[uncertain]]` order, so that one seed means one set of
//! plants.

use crate::config::{Config, ConfigError};
use crate::pce::{physical_draws, Distribution};
use crate::setup::Uncertainty;

/// A draw the configuration cannot make: it has no uncertain parameter of the kind asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NotUncertain {
    /// There is no `[[uncertain]]` parameter at all.
    #[error("the config has no [[uncertain]] parameter")]
    Nothing,
    /// This parameter is not uncertain.
    #[error("the config has no uncertain {0}")]
    Parameter(&'static str),
}

/// The configured priors of the uncertain parameters, in `[[uncertain]]` order.
#[derive(Clone, Debug)]
pub struct Prior {
    /// Their indices in the model's parameter vector.
    pub indices: Vec<usize>,
    /// Their names.
    pub names: Vec<&'static str>,
    /// Their distributions.
    pub dists: Vec<Distribution>,
}

impl Prior {
    /// The `[[uncertain]]` entries of `cfg`.
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        Ok(Self::new(
            &Uncertainty::from_config(cfg)?,
            &cfg.model.parameter_names(),
        ))
    }

    /// The priors of `unc`, whose indices are into a parameter vector named `parameter_names`.
    pub fn new(unc: &Uncertainty, parameter_names: &[&'static str]) -> Self {
        Self {
            indices: unc.indices.clone(),
            names: unc.indices.iter().map(|&i| parameter_names[i]).collect(),
            dists: unc.dists.clone(),
        }
    }

    /// [`NotUncertain::Nothing`] when there is no uncertain parameter: the check of a caller
    /// that needs one to draw (without any, every draw is the configured plant).
    pub fn require_any(&self) -> Result<&Self, NotUncertain> {
        if self.indices.is_empty() {
            Err(NotUncertain::Nothing)
        } else {
            Ok(self)
        }
    }

    /// The position of parameter `name` in the `[[uncertain]]` order, or
    /// [`NotUncertain::Parameter`] when it is not uncertain.
    pub fn position(&self, name: &'static str) -> Result<usize, NotUncertain> {
        self.names
            .iter()
            .position(|n| *n == name)
            .ok_or(NotUncertain::Parameter(name))
    }

    /// `n` draws (seeded) of every uncertain parameter from its prior: per draw, one value of
    /// each in `[[uncertain]]` order (empty draws when there is none).
    pub fn draws(&self, n: usize, seed: u64) -> Vec<Vec<f64>> {
        physical_draws(&self.dists, n, seed)
    }

    /// The [`draws`](Self::draws) as full parameter vectors: `base` with each draw's uncertain
    /// parameters put in (`base` itself `n` times when there is none).
    pub fn parameter_vectors(&self, base: &[f64], n: usize, seed: u64) -> Vec<Vec<f64>> {
        self.draws(n, seed)
            .into_iter()
            .map(|draw| {
                let mut p = base.to_vec();
                for (&i, v) in self.indices.iter().zip(draw) {
                    p[i] = v;
                }
                p
            })
            .collect()
    }

    /// `n` draws (seeded) of parameter `name` alone from its prior: a stream of its own, so
    /// that with other uncertain parameters these are not the [`draws`](Self::draws)' values
    /// of it (the drivetrain's rest-angle draws, as they were before the other parameters
    /// could be uncertain). [`NotUncertain::Parameter`] when it is not uncertain.
    pub fn draws_of(
        &self,
        name: &'static str,
        n: usize,
        seed: u64,
    ) -> Result<Vec<f64>, NotUncertain> {
        let k = self.position(name)?;
        let draws = physical_draws(&self.dists[k..=k], n, seed);
        Ok(draws.into_iter().map(|v| v[0]).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::REST_ANGLE;

    fn two_parameters() -> Config {
        Config::load(Some(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/two_parameters.toml"
        ))))
        .unwrap()
    }

    /// The draws are the seeded stream's, put into the base vector in `[[uncertain]]` order.
    #[test]
    fn parameter_vectors_are_the_draws_put_into_the_base() {
        let cfg = two_parameters();
        let prior = Prior::from_config(&cfg).unwrap();
        let base = cfg.parameter_vector();
        let dists: Vec<Distribution> = cfg
            .uncertain_parameters()
            .unwrap()
            .into_iter()
            .map(|(_, d)| d)
            .collect();
        let draws = physical_draws(&dists, 20, 5);
        assert_eq!(prior.draws(20, 5), draws);
        let p = prior.parameter_vectors(&base, 20, 5);
        for (p, d) in p.iter().zip(&draws) {
            for (j, v) in p.iter().enumerate() {
                match prior.indices.iter().position(|&i| i == j) {
                    Some(k) => assert_eq!(*v, d[k]),
                    None => assert_eq!(*v, base[j]),
                }
            }
        }
    }

    /// One parameter alone has a stream of its own; a parameter that is not uncertain, or no
    /// uncertain parameter at all, is the one error.
    #[test]
    fn one_parameter_alone_and_the_error() {
        let cfg = two_parameters();
        let prior = Prior::from_config(&cfg).unwrap();
        let k = prior.position("rest_angle").unwrap();
        assert_eq!(prior.indices[k], REST_ANGLE);
        let alone = prior.draws_of("rest_angle", 10, 3).unwrap();
        assert_eq!(
            alone,
            physical_draws(&prior.dists[k..=k], 10, 3)
                .into_iter()
                .map(|v| v[0])
                .collect::<Vec<_>>()
        );
        let mut none = cfg.clone();
        none.uncertain.clear();
        let prior = Prior::from_config(&none).unwrap();
        assert_eq!(prior.require_any().unwrap_err(), NotUncertain::Nothing);
        assert_eq!(
            prior.draws_of("rest_angle", 1, 3).unwrap_err(),
            NotUncertain::Parameter("rest_angle")
        );
        let base = none.parameter_vector();
        assert_eq!(
            prior.parameter_vectors(&base, 2, 3),
            vec![base.clone(), base]
        );
    }
}
