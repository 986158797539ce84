//! A closed-loop Monte Carlo campaign: many rest angles drawn from the prior, each run through
//! the exact in-process loop ([`closed_loop`]), in parallel over the cores. It compares
//! controllers fairly: same draws, same plant, same duration.

use super::{closed_loop, ClosedLoopSpec, Mode};
use crate::config::{Config, ConfigError};
use crate::paper::REST_ANGLE;
use crate::setup::Uncertainty;
use rand::SeedableRng;
use rayon::prelude::*;
use serde::Serialize;

/// A run "fails to rotate" when its final angle stays below this (one revolution from the
/// start of the ramp, as in the paper's Monte Carlo check).
pub const ROTATION_THRESHOLD: f64 = 2.0 * std::f64::consts::PI;

/// One draw of a campaign.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DrawResult {
    /// The plant's rest angle.
    pub rest_angle: f64,
    /// `int |x - r|^2 dt`.
    pub cost: f64,
    /// `int u^2 dt`.
    pub energy: f64,
    /// Whether the final angle passed [`ROTATION_THRESHOLD`].
    pub rotated: bool,
    /// Controller cycles whose solve failed.
    pub failed_cycles: usize,
}

/// Statistics over the draws of one controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CampaignSummary {
    /// Draws.
    pub draws: usize,
    /// Mean tracking cost.
    pub cost_mean: f64,
    /// Median tracking cost.
    pub cost_median: f64,
    /// 90th percentile of the tracking cost.
    pub cost_p90: f64,
    /// Largest tracking cost.
    pub cost_max: f64,
    /// Mean control energy.
    pub energy_mean: f64,
    /// Fraction of draws that fail to rotate.
    pub fail_fraction: f64,
    /// Failed solves over all draws.
    pub failed_cycles: usize,
}

/// `n` rest angles drawn (seeded) from the configured rest-angle distribution.
pub fn draw_rest_angles(cfg: &Config, n: usize, seed: u64) -> Result<Vec<f64>, ConfigError> {
    let unc = Uncertainty::from_config(cfg)?;
    let k = unc
        .indices
        .iter()
        .position(|&i| i == REST_ANGLE)
        .ok_or_else(|| ConfigError::Invalid {
            key: "uncertain".into(),
            message: "the campaign needs an uncertain rest_angle".into(),
        })?;
    let d = unc.dists[k];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    Ok((0..n)
        .map(|_| d.to_physical(d.sample_standard(&mut rng)))
        .collect())
}

/// Runs the controller `mode` of `cfg` on every rest angle (in parallel); `tick` is called once
/// per finished draw (for a progress bar).
pub fn run_draws(
    cfg: &Config,
    mode: Mode,
    duration: f64,
    control_hz: f64,
    angles: &[f64],
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<DrawResult>, ConfigError> {
    angles
        .par_iter()
        .map(|&rest_angle| {
            let spec = ClosedLoopSpec {
                duration,
                plant_hz: 1000.0,
                control_hz,
                rest_angle,
            };
            let r = closed_loop(cfg, mode, spec)?;
            tick();
            Ok(DrawResult {
                rest_angle,
                cost: r.cost,
                energy: r.energy,
                rotated: r.final_angle > ROTATION_THRESHOLD,
                failed_cycles: r.failed_cycles,
            })
        })
        .collect()
}

/// The statistics of a set of draws (empty: NaN statistics).
pub fn summarise(draws: &[DrawResult]) -> CampaignSummary {
    let n = draws.len();
    let mut costs: Vec<f64> = draws.iter().map(|d| d.cost).collect();
    costs.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        if n == 0 {
            f64::NAN
        } else {
            costs[((q * (n - 1) as f64).round() as usize).min(n - 1)]
        }
    };
    let mean = |f: &dyn Fn(&DrawResult) -> f64| draws.iter().map(f).sum::<f64>() / n as f64;
    CampaignSummary {
        draws: n,
        cost_mean: mean(&|d| d.cost),
        cost_median: quantile(0.5),
        cost_p90: quantile(0.9),
        cost_max: costs.last().copied().unwrap_or(f64::NAN),
        energy_mean: mean(&|d| d.energy),
        fail_fraction: draws.iter().filter(|d| !d.rotated).count() as f64 / n as f64,
        failed_cycles: draws.iter().map(|d| d.failed_cycles).sum(),
    }
}

/// The control weight `R` of a nominal MPC that spends `energy` (mean `int u^2 dt` over
/// `angles`): bisection on `log R` over `[1e-3, 1e3]`, `steps` halvings. The energy falls as `R`
/// grows, so the bracket is kept on the right side of the target.
pub fn energy_matched_r(
    cfg: &Config,
    energy: f64,
    duration: f64,
    control_hz: f64,
    angles: &[f64],
    steps: usize,
    tick: &(dyn Fn() + Sync),
) -> Result<f64, ConfigError> {
    let (mut lo, mut hi) = (1e-3f64.ln(), 1e3f64.ln());
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        let mut c = cfg.clone();
        c.mpc.r_weight = mid.exp();
        let e = summarise(&run_draws(
            &c,
            Mode::Nominal,
            duration,
            control_hz,
            angles,
            tick,
        )?)
        .energy_mean;
        if e > energy {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok((0.5 * (lo + hi)).exp())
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

    #[test]
    fn summary_of_known_draws() {
        let d = |cost, energy, rotated| DrawResult {
            rest_angle: 1.0,
            cost,
            energy,
            rotated,
            failed_cycles: 0,
        };
        let s = summarise(&[d(3.0, 1.0, true), d(1.0, 2.0, true), d(2.0, 3.0, false)]);
        assert_eq!(s.draws, 3);
        assert_eq!((s.cost_median, s.cost_max), (2.0, 3.0));
        assert!((s.cost_mean - 2.0).abs() < 1e-15 && (s.energy_mean - 2.0).abs() < 1e-15);
        assert!((s.fail_fraction - 1.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn the_energy_matched_nominal_spends_the_target_energy() {
        let cfg = Config::paper();
        let angles = [0.9, 1.6, 2.2];
        let none = |_: ()| {};
        let tick = || none(());
        let robust = summarise(&run_draws(&cfg, Mode::Robust, 6.0, 50.0, &angles, &tick).unwrap());
        assert_eq!(robust.fail_fraction, 0.0);
        let r = energy_matched_r(&cfg, robust.energy_mean, 6.0, 50.0, &angles, 12, &tick).unwrap();
        let mut c = cfg.clone();
        c.mpc.r_weight = r;
        let tuned = summarise(&run_draws(&c, Mode::Nominal, 6.0, 50.0, &angles, &tick).unwrap());
        assert!(
            (tuned.energy_mean - robust.energy_mean).abs() < 0.02 * robust.energy_mean,
            "R = {r}: {} vs {}",
            tuned.energy_mean,
            robust.energy_mean
        );
    }
}
