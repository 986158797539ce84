//! Statistics over a controller's draws: the tracking cost's ([`CampaignSummary`]), the
//! constraints' with their confidence intervals ([`ViolationSummary`]), and the adaptive MPC's
//! criteria against the other controllers on the same draws ([`AdaptiveCriteria`]).

use super::record::{DrawResult, EstimateTrace, ESTIMATE_TIMES};
use crate::mpc::confidence::{clopper_pearson, cluster_interval, Interval};
use crate::mpc::Violation;
use serde::{Deserialize, Serialize};

/// Statistics over the draws of one controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    /// Draws.
    pub draws: usize,
    /// Mean tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_mean: f64,
    /// Median tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_median: f64,
    /// 90th percentile of the tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_p90: f64,
    /// Largest tracking cost.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost_max: f64,
    /// 95th percentile of the tracking cost (another model's campaign; absent for the
    /// drivetrain's).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub cost_p95: Option<f64>,
    /// Mean control energy (the drivetrain's; absent for another model).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub energy_mean: Option<f64>,
    /// Fraction of draws that fail to rotate (the drivetrain's; absent for another model).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub fail_fraction: Option<f64>,
    /// Failed solves over all draws.
    pub failed_cycles: usize,
}

/// The constraints over the draws of one controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViolationSummary {
    /// Fraction of draws with at least one violating plant step.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub draws_fraction: f64,
    /// Violating plant steps over all plant steps inside the windows, all draws together.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub time_fraction: f64,
    /// The [95%](crate::mpc::confidence::CONFIDENCE) interval of `draws_fraction` (Clopper-Pearson over the draws).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draws_interval: Option<Interval>,
    /// The [95%](crate::mpc::confidence::CONFIDENCE) interval of `time_fraction`, the draws as clusters of steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_interval: Option<Interval>,
    /// The largest excess over a bound in any draw.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub max_excess: f64,
    /// Cycles whose plan relaxed a soft constraint, over all draws.
    pub softened_cycles: usize,
    /// Cycles whose hard constraints were infeasible, over all draws.
    pub infeasible_cycles: usize,
}

/// The constraint statistics of `draws` (`None` when they carry none: no constraints).
pub fn summarise_violation(draws: &[DrawResult]) -> Option<ViolationSummary> {
    let v: Vec<Violation> = draws.iter().filter_map(|d| d.violation).collect();
    if v.is_empty() {
        return None;
    }
    let steps: usize = v.iter().map(|x| x.steps).sum();
    let violating: usize = v.iter().map(|x| x.violating_steps).sum();
    let any = v.iter().filter(|x| x.any).count();
    let clusters: Vec<(usize, usize)> = v.iter().map(|x| (x.violating_steps, x.steps)).collect();
    Some(ViolationSummary {
        draws_fraction: any as f64 / v.len() as f64,
        time_fraction: violating as f64 / steps.max(1) as f64,
        draws_interval: clopper_pearson(any as f64, v.len() as f64),
        time_interval: cluster_interval(&clusters),
        max_excess: v.iter().fold(0.0, |m, x| m.max(x.max_excess)),
        softened_cycles: draws.iter().filter_map(|d| d.softened_cycles).sum(),
        infeasible_cycles: draws.iter().filter_map(|d| d.infeasible_cycles).sum(),
    })
}

/// The statistics of a set of the drivetrain's draws (empty: NaN statistics).
pub fn summarise(draws: &[DrawResult]) -> CampaignSummary {
    let n = draws.len();
    let mean = |f: &dyn Fn(&DrawResult) -> f64| draws.iter().map(f).sum::<f64>() / n as f64;
    CampaignSummary {
        energy_mean: Some(mean(&|d| d.energy.unwrap_or(f64::NAN))),
        fail_fraction: Some(
            draws.iter().filter(|d| d.rotated != Some(true)).count() as f64 / n as f64,
        ),
        ..summarise_model(draws)
    }
    .without_p95()
}

/// The statistics of a set of another model's draws: the tracking cost's, with its 95th
/// percentile; no energy nor rotation (empty: NaN statistics).
pub fn summarise_model(draws: &[DrawResult]) -> CampaignSummary {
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
    CampaignSummary {
        draws: n,
        cost_mean: draws.iter().map(|d| d.cost).sum::<f64>() / n as f64,
        cost_median: quantile(0.5),
        cost_p90: quantile(0.9),
        cost_max: costs.last().copied().unwrap_or(f64::NAN),
        cost_p95: Some(quantile(0.95)),
        energy_mean: None,
        fail_fraction: None,
        failed_cycles: draws.iter().map(|d| d.failed_cycles).sum(),
    }
}

impl CampaignSummary {
    fn without_p95(self) -> Self {
        Self {
            cost_p95: None,
            ..self
        }
    }
}

/// The criteria for the adaptive MPC, from the same draws of each controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveCriteria {
    /// Median cost of the adaptive MPC over the oracle's (target: at most 1.1).
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub median_ratio_to_oracle: f64,
    /// Median cost of the adaptive over the nominal MPC on the draws in the lowest 10% of the
    /// support (target: at most 0.7), and the draws there.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub low_end_ratio_to_nominal: f64,
    /// The same in the highest 10% of the support.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub high_end_ratio_to_nominal: f64,
    /// The same over both ends together.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub ends_ratio_to_nominal: f64,
    /// Draws in the low and the high end.
    pub end_draws: (usize, usize),
    /// Largest per-draw cost ratio adaptive / robust (target: at most 1.05), and its rest angle.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub worst_ratio_to_robust: f64,
    /// The rest angle of that draw.
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub worst_ratio_rest_angle: f64,
    /// Draws on which the adaptive MPC costs more than 1.05 times the robust one.
    pub draws_worse_than_robust_by_5_percent: usize,
    /// Fraction of draws whose 99% interval contains the true rest angle at `t = 0, 1, .., 10` s
    /// (target: at least 0.97 at 5 s).
    #[serde(deserialize_with = "crate::nan_serde::vec_f64_or_nan")]
    pub coverage: Vec<f64>,
    /// Median effective sample size of the posterior at `t = 0, 1, .., 10` s.
    #[serde(deserialize_with = "crate::nan_serde::vec_f64_or_nan")]
    pub ess_median: Vec<f64>,
    /// Median width of the 99% interval at `t = 0, 1, .., 10` s.
    #[serde(deserialize_with = "crate::nan_serde::vec_f64_or_nan")]
    pub width_median: Vec<f64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| !x.is_nan());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The adaptive campaign's criteria from draw-aligned results (`adaptive[i]`, `oracle[i]`, ... share
/// the rest angle); `support` is the prior's support (its outer 10% on each side are the
/// "ends").
pub fn adaptive_criteria(
    adaptive: &[DrawResult],
    oracle: &[DrawResult],
    nominal: &[DrawResult],
    robust: &[DrawResult],
    support: (f64, f64),
) -> AdaptiveCriteria {
    let angle = |d: &DrawResult| d.rest_angle.unwrap_or(f64::NAN);
    let cost = |d: &[DrawResult]| d.iter().map(|r| r.cost).collect::<Vec<_>>();
    let width = support.1 - support.0;
    let (lo_cut, hi_cut) = (support.0 + 0.1 * width, support.1 - 0.1 * width);
    let pick = |d: &[DrawResult], f: &dyn Fn(f64) -> bool| {
        d.iter()
            .filter(|r| f(angle(r)))
            .map(|r| r.cost)
            .collect::<Vec<_>>()
    };
    let low = |x: f64| x < lo_cut;
    let high = |x: f64| x > hi_cut;
    let ends = |x: f64| x < lo_cut || x > hi_cut;
    let ratio = |f: &dyn Fn(f64) -> bool| median(pick(adaptive, f)) / median(pick(nominal, f));
    let (mut worst, mut worst_angle, mut worse) = (f64::NEG_INFINITY, f64::NAN, 0);
    for (a, r) in adaptive.iter().zip(robust) {
        let q = a.cost / r.cost;
        if q > worst {
            worst = q;
            worst_angle = angle(a);
        }
        if q > 1.05 {
            worse += 1;
        }
    }
    let at = |f: &dyn Fn(&EstimateTrace, f64) -> f64| {
        adaptive
            .iter()
            .filter_map(|d| d.estimate.map(|e| f(&e, angle(d))))
            .collect::<Vec<_>>()
    };
    let coverage = (0..ESTIMATE_TIMES)
        .map(|k| {
            let v = at(&|e, x| {
                if e.low99[k].is_nan() {
                    f64::NAN
                } else if e.low99[k] <= x && x <= e.high99[k] {
                    1.0
                } else {
                    0.0
                }
            });
            let v: Vec<f64> = v.into_iter().filter(|x| !x.is_nan()).collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect();
    AdaptiveCriteria {
        median_ratio_to_oracle: median(cost(adaptive)) / median(cost(oracle)),
        low_end_ratio_to_nominal: ratio(&low),
        high_end_ratio_to_nominal: ratio(&high),
        ends_ratio_to_nominal: ratio(&ends),
        end_draws: (
            adaptive.iter().filter(|r| low(angle(r))).count(),
            adaptive.iter().filter(|r| high(angle(r))).count(),
        ),
        worst_ratio_to_robust: worst,
        worst_ratio_rest_angle: worst_angle,
        draws_worse_than_robust_by_5_percent: worse,
        coverage,
        ess_median: (0..ESTIMATE_TIMES)
            .map(|k| median(at(&|e, _| e.ess[k])))
            .collect(),
        width_median: (0..ESTIMATE_TIMES)
            .map(|k| median(at(&|e, _| e.high99[k] - e.low99[k])))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// The controller statistics of known draws: the fraction of draws with a violation, the
    /// violating steps over all steps of all draws, the largest excess, the cycle counts.
    #[test]
    fn violation_summary_of_known_draws() {
        let d = |steps, violating, excess: f64, softened| DrawResult {
            draw: 0,
            rest_angle: Some(1.0),
            parameters: BTreeMap::new(),
            cost: 1.0,
            energy: Some(1.0),
            rotated: Some(true),
            failed_cycles: 0,
            estimate: None,
            violation: Some(Violation {
                any: violating > 0,
                time_fraction: violating as f64 / steps as f64,
                max_excess: excess,
                steps,
                violating_steps: violating,
            }),
            softened_cycles: Some(softened),
            infeasible_cycles: Some(1),
            trajectory: None,
        };
        let s = summarise_violation(&[d(100, 0, 0.0, 2), d(100, 30, 0.4, 0), d(200, 10, 0.1, 5)])
            .unwrap();
        assert!((s.draws_fraction - 2.0 / 3.0).abs() < 1e-15);
        assert!((s.time_fraction - 40.0 / 400.0).abs() < 1e-15);
        assert_eq!(s.max_excess, 0.4);
        assert_eq!((s.softened_cycles, s.infeasible_cycles), (7, 3));
        assert_eq!(s.draws_interval, clopper_pearson(2.0, 3.0));
        let steps = s.time_interval.unwrap();
        assert!(steps.lower < s.time_fraction && s.time_fraction < steps.upper);
        let mut free = d(1, 0, 0.0, 0);
        free.violation = None;
        assert!(summarise_violation(&[free]).is_none());
    }

    #[test]
    fn summary_of_known_draws() {
        let d = |cost, energy, rotated| DrawResult {
            draw: 0,
            rest_angle: Some(1.0),
            parameters: BTreeMap::new(),
            cost,
            energy: Some(energy),
            rotated: Some(rotated),
            failed_cycles: 0,
            estimate: None,
            violation: None,
            softened_cycles: None,
            infeasible_cycles: None,
            trajectory: None,
        };
        let s = summarise(&[d(3.0, 1.0, true), d(1.0, 2.0, true), d(2.0, 3.0, false)]);
        assert_eq!(s.draws, 3);
        assert_eq!((s.cost_median, s.cost_max), (2.0, 3.0));
        let energy = s.energy_mean.unwrap();
        assert!((s.cost_mean - 2.0).abs() < 1e-15 && (energy - 2.0).abs() < 1e-15);
        assert!((s.fail_fraction.unwrap() - 1.0 / 3.0).abs() < 1e-15);
        assert_eq!(s.cost_p95, None, "the drivetrain's summary has no p95");
        let m = summarise_model(&[d(3.0, 1.0, true), d(1.0, 2.0, true), d(2.0, 3.0, false)]);
        assert_eq!(
            (m.cost_p95, m.energy_mean, m.fail_fraction),
            (Some(3.0), None, None)
        );
        assert_eq!((m.cost_median, m.cost_mean), (s.cost_median, s.cost_mean));
    }

    fn draw(rest_angle: f64, cost: f64, interval: Option<(f64, f64)>) -> DrawResult {
        DrawResult {
            draw: 0,
            rest_angle: Some(rest_angle),
            parameters: BTreeMap::new(),
            cost,
            energy: Some(1.0),
            rotated: Some(true),
            failed_cycles: 0,
            estimate: interval.map(|(lo, hi)| EstimateTrace {
                mean: [0.5 * (lo + hi); ESTIMATE_TIMES],
                low99: [lo; ESTIMATE_TIMES],
                high99: [hi; ESTIMATE_TIMES],
                ess: [10.0; ESTIMATE_TIMES],
            }),
            violation: None,
            softened_cycles: None,
            infeasible_cycles: None,
            trajectory: None,
        }
    }

    #[test]
    fn criteria_of_known_draws() {
        // Support [0, 1]: the ends are below 0.1 and above 0.9.
        let angles = [0.05, 0.5, 0.6, 0.95];
        let adaptive: Vec<_> = angles
            .iter()
            .zip([1.0, 2.0, 3.0, 4.0])
            .map(|(&x, c)| {
                draw(
                    x,
                    c,
                    Some((x - 0.01, if x > 0.9 { x - 0.005 } else { x + 0.01 })),
                )
            })
            .collect();
        let oracle: Vec<_> = angles.iter().map(|&x| draw(x, 2.0, None)).collect();
        let nominal: Vec<_> = angles
            .iter()
            .zip([4.0, 2.0, 3.0, 5.0])
            .map(|(&x, c)| draw(x, c, None))
            .collect();
        let robust: Vec<_> = angles
            .iter()
            .zip([1.0, 1.0, 3.0, 4.0])
            .map(|(&x, c)| draw(x, c, None))
            .collect();
        let c = adaptive_criteria(&adaptive, &oracle, &nominal, &robust, (0.0, 1.0));
        assert_eq!(c.median_ratio_to_oracle, 2.5 / 2.0);
        assert_eq!(c.low_end_ratio_to_nominal, 0.25);
        assert_eq!(c.high_end_ratio_to_nominal, 0.8);
        assert_eq!(c.ends_ratio_to_nominal, 2.5 / 4.5);
        assert_eq!(c.end_draws, (1, 1));
        assert_eq!(
            (c.worst_ratio_to_robust, c.worst_ratio_rest_angle),
            (2.0, 0.5)
        );
        assert_eq!(c.draws_worse_than_robust_by_5_percent, 1);
        // The last draw's interval misses its truth.
        assert!(c.coverage.iter().all(|&v| v == 0.75), "{:?}", c.coverage);
        assert!(c.ess_median.iter().all(|&v| v == 10.0));
    }
}
