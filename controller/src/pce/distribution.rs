//! Probability distributions of the uncertain parameters, in physical units, and their affine
//! maps to the standard variables of the Wiener-Askey families.

use super::error::PceError;
use super::family::Family;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution as _, Gamma, StandardNormal};
use serde::{Deserialize, Serialize};

/// A distribution of one uncertain parameter, in physical units.
///
/// Each maps affinely to a standard variable `xi` whose density has a Wiener-Askey family:
///
/// | distribution | standard variable | family |
/// |---|---|---|
/// | `Uniform{low, high}` | `xi ~ U(-1, 1)` | Legendre |
/// | `Normal{mean, std}` | `xi ~ N(0, 1)` | Hermite (probabilists') |
/// | `Beta{alpha, beta, low, high}` | `xi` on `[-1, 1]`, density `~ (1-xi)^(beta-1) (1+xi)^(alpha-1)` | Jacobi |
/// | `Gamma{shape, scale, loc}` | `xi ~ Gamma(shape, 1)` | Laguerre (`alpha = shape - 1`) |
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "distribution", rename_all = "lowercase")]
pub enum Distribution {
    /// Uniform on `[low, high]`.
    Uniform { low: f64, high: f64 },
    /// Normal with the given mean and standard deviation.
    Normal { mean: f64, std: f64 },
    /// Beta(alpha, beta) stretched onto `[low, high]`.
    Beta {
        alpha: f64,
        beta: f64,
        low: f64,
        high: f64,
    },
    /// Gamma with shape and scale, shifted by `loc`.
    Gamma { shape: f64, scale: f64, loc: f64 },
}

impl Distribution {
    /// Checks the parameters; the error names the offending one.
    pub fn validate(&self) -> Result<(), PceError> {
        let all_finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match *self {
            Self::Uniform { low, high } => {
                if !all_finite(&[low, high]) {
                    return Err(PceError::NotFinite {
                        what: "low and high",
                    });
                }
                if low >= high {
                    return Err(PceError::EmptyInterval { low, high });
                }
            }
            Self::Normal { mean, std } => {
                if !all_finite(&[mean, std]) {
                    return Err(PceError::NotFinite {
                        what: "mean and std",
                    });
                }
                if std <= 0.0 {
                    return Err(PceError::NonPositiveStd(std));
                }
            }
            Self::Beta {
                alpha,
                beta,
                low,
                high,
            } => {
                if !all_finite(&[alpha, beta, low, high]) {
                    return Err(PceError::NotFinite {
                        what: "alpha, beta, low and high",
                    });
                }
                if alpha <= 0.0 || beta <= 0.0 {
                    return Err(PceError::NonPositiveBetaShape { alpha, beta });
                }
                if low >= high {
                    return Err(PceError::EmptyInterval { low, high });
                }
            }
            Self::Gamma { shape, scale, loc } => {
                if !all_finite(&[shape, scale, loc]) {
                    return Err(PceError::NotFinite {
                        what: "shape, scale and loc",
                    });
                }
                if shape <= 0.0 || scale <= 0.0 {
                    return Err(PceError::NonPositiveGamma { shape, scale });
                }
            }
        }
        Ok(())
    }

    /// The Wiener-Askey family orthogonal for the standard variable's density.
    pub fn askey_family(&self) -> Family {
        match *self {
            Self::Uniform { .. } => Family::Legendre,
            Self::Normal { .. } => Family::Hermite,
            Self::Beta { alpha, beta, .. } => Family::Jacobi {
                alpha: beta - 1.0,
                beta: alpha - 1.0,
            },
            Self::Gamma { shape, .. } => Family::Laguerre { alpha: shape - 1.0 },
        }
    }

    /// `(offset, scale)` of the affine map `x = offset + scale * xi`.
    fn affine(&self) -> (f64, f64) {
        match *self {
            Self::Uniform { low, high } | Self::Beta { low, high, .. } => {
                (0.5 * (low + high), 0.5 * (high - low))
            }
            Self::Normal { mean, std } => (mean, std),
            Self::Gamma { scale, loc, .. } => (loc, scale),
        }
    }

    /// Physical value of the standard variable `xi`.
    pub fn to_physical(&self, xi: f64) -> f64 {
        let (offset, scale) = self.affine();
        offset + scale * xi
    }

    /// Standard variable of the physical value `x`.
    pub fn to_standard(&self, x: f64) -> f64 {
        let (offset, scale) = self.affine();
        (x - offset) / scale
    }

    /// Support of the standard variable (bounds may be infinite).
    pub fn standard_support(&self) -> (f64, f64) {
        match self {
            Self::Uniform { .. } | Self::Beta { .. } => (-1.0, 1.0),
            Self::Normal { .. } => (f64::NEG_INFINITY, f64::INFINITY),
            Self::Gamma { .. } => (0.0, f64::INFINITY),
        }
    }

    /// Probability density of the standard variable at `xi`.
    pub fn standard_pdf(&self, xi: f64) -> f64 {
        let (lo, hi) = self.standard_support();
        if xi < lo || xi > hi {
            return 0.0;
        }
        match *self {
            Self::Uniform { .. } => 0.5,
            Self::Normal { .. } => (-0.5 * xi * xi).exp() / (2.0 * std::f64::consts::PI).sqrt(),
            Self::Beta { alpha, beta, .. } => {
                // Beta(alpha, beta) on [0, 1] at t = (1 + xi)/2, times dt/dxi = 1/2.
                // 1 - t is formed as (1 - xi)/2, not 1 - t, so it keeps full precision near xi = 1.
                let (t, s) = (0.5 * (1.0 + xi), 0.5 * (1.0 - xi));
                let log_b = ln_gamma(alpha) + ln_gamma(beta) - ln_gamma(alpha + beta);
                0.5 * ((alpha - 1.0) * t.ln() + (beta - 1.0) * s.ln() - log_b).exp()
            }
            Self::Gamma { shape, .. } => ((shape - 1.0) * xi.ln() - xi - ln_gamma(shape)).exp(),
        }
    }

    /// One sample of the standard variable.
    pub fn sample_standard<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match *self {
            Self::Uniform { .. } => rng.random_range(-1.0..=1.0),
            Self::Normal { .. } => StandardNormal.sample(rng),
            Self::Beta { alpha, beta, .. } => {
                // Beta from two gammas; both shapes validated > 0.
                let ga = Gamma::new(alpha, 1.0).expect("validated").sample(rng);
                let gb = Gamma::new(beta, 1.0).expect("validated").sample(rng);
                2.0 * ga / (ga + gb) - 1.0
            }
            Self::Gamma { shape, .. } => Gamma::new(shape, 1.0).expect("validated").sample(rng),
        }
    }

    /// Mean in physical units.
    pub fn mean(&self) -> f64 {
        match *self {
            Self::Uniform { low, high } => 0.5 * (low + high),
            Self::Normal { mean, .. } => mean,
            Self::Beta {
                alpha,
                beta,
                low,
                high,
            } => low + (high - low) * alpha / (alpha + beta),
            Self::Gamma { shape, scale, loc } => loc + shape * scale,
        }
    }

    /// Variance in physical units.
    pub fn variance(&self) -> f64 {
        match *self {
            Self::Uniform { low, high } => (high - low).powi(2) / 12.0,
            Self::Normal { std, .. } => std * std,
            Self::Beta {
                alpha,
                beta,
                low,
                high,
            } => {
                let s = alpha + beta;
                (high - low).powi(2) * alpha * beta / (s * s * (s + 1.0))
            }
            Self::Gamma { shape, scale, .. } => shape * scale * scale,
        }
    }
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, n = 9; relative error below 1e-14).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Gamma(x) Gamma(1-x) = pi / sin(pi x).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// `n` seeded draws of the standard variables of `dists`: per draw one sample of each, in
/// order, from one ChaCha8 stream seeded with `seed`. The one place that draws from a prior:
/// the Monte Carlo references, the campaigns' plants, plant-sim's `--seed` and the offline
/// OCP's samples all take their draws from here, so that one seed means one set of plants.
pub fn standard_draws(dists: &[Distribution], n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| dists.iter().map(|d| d.sample_standard(&mut rng)).collect())
        .collect()
}

/// [`standard_draws`] in physical units.
pub fn physical_draws(dists: &[Distribution], n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut draws = standard_draws(dists, n, seed);
    for draw in &mut draws {
        for (v, d) in draw.iter_mut().zip(dists) {
            *v = d.to_physical(*v);
        }
    }
    draws
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_factorials() {
        let mut fact = 1.0f64;
        for n in 1..20 {
            assert!((ln_gamma(n as f64) - fact.ln()).abs() < 1e-12 * fact.ln().max(1.0));
            fact *= n as f64;
        }
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-13);
    }

    #[test]
    fn affine_maps_round_trip() {
        let d = Distribution::Uniform {
            low: std::f64::consts::FRAC_PI_4,
            high: 3.0 * std::f64::consts::FRAC_PI_4,
        };
        assert!((d.to_physical(0.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((d.to_standard(d.to_physical(0.3)) - 0.3).abs() < 1e-15);
    }

    #[test]
    fn validation_names_the_problem() {
        let bad = Distribution::Uniform {
            low: 1.0,
            high: 1.0,
        };
        assert!(bad.validate().unwrap_err().to_string().contains("low"));
        let bad = Distribution::Normal {
            mean: 0.0,
            std: 0.0,
        };
        assert!(bad.validate().unwrap_err().to_string().contains("std"));
    }
}
