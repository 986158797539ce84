//! What a campaign records of one draw's closed loop ([`DrawResult`]), the adaptive MPC's
//! estimate over time in it ([`EstimateTrace`]), and when the drivetrain "fails to rotate"
//! ([`ROTATION_THRESHOLD`]).

use crate::mpc::{ModelLoopResult, Violation};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A run "fails to rotate" when its final angle stays below this (one revolution from the
/// start of the ramp, as in the paper's Monte Carlo check).
pub const ROTATION_THRESHOLD: f64 = 2.0 * std::f64::consts::PI;

/// Whole seconds at which the adaptive MPC's estimate is recorded: `t = 0, 1, ..., 10`.
pub const ESTIMATE_TIMES: usize = 11;

/// The adaptive MPC's estimate at `t = 0, 1, ..., 10` s (NaN past the run's end; JSON writes
/// NaN as `null`, and reading takes `null` back as NaN).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateTrace {
    /// Posterior mean.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub mean: [f64; ESTIMATE_TIMES],
    /// Lower end of the 99% credible interval.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub low99: [f64; ESTIMATE_TIMES],
    /// Upper end.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub high99: [f64; ESTIMATE_TIMES],
    /// Effective sample size.
    #[serde(deserialize_with = "crate::nan_serde::array_f64_or_nan")]
    pub ess: [f64; ESTIMATE_TIMES],
}

impl EstimateTrace {
    /// From a closed loop's `[t, mean, low, high, ess]` rows: the first row at or after each
    /// whole second (the last row for the run's end if it is within 60 ms of it).
    pub fn from_rows(rows: &[[f64; 5]]) -> Option<Self> {
        if rows.is_empty() {
            return None;
        }
        let mut out = Self {
            mean: [f64::NAN; ESTIMATE_TIMES],
            low99: [f64::NAN; ESTIMATE_TIMES],
            high99: [f64::NAN; ESTIMATE_TIMES],
            ess: [f64::NAN; ESTIMATE_TIMES],
        };
        for k in 0..ESTIMATE_TIMES {
            // The run's last cycle is one period short of its end: it stands for the end.
            let found = rows.iter().find(|r| r[0] >= k as f64 - 1e-9).or_else(|| {
                rows.last()
                    .filter(|r| r[0] > k as f64 - 0.06 && r[0] < k as f64)
            });
            if let Some(r) = found {
                out.mean[k] = r[1];
                out.low99[k] = r[2];
                out.high99[k] = r[3];
                out.ess[k] = r[4];
            }
        }
        Some(out)
    }
}

/// One draw of a campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrawResult {
    /// The draw's index in the campaign (0-based): its parameters are the campaign's draw of
    /// that index and its noise seed the noise seed plus the index, whichever slice runs it.
    pub draw: usize,
    /// The drivetrain's rest angle (absent for another model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_angle: Option<f64>,
    /// The drawn value of every uncertain parameter, by name.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// The tracking cost: the drivetrain's `int |x - r|^2 dt`; another model's
    /// [`tracking_cost`](super::run::tracking_cost) (a sum over its control periods).
    #[serde(deserialize_with = "crate::nan_serde::f64_or_nan")]
    pub cost: f64,
    /// The drivetrain's `int u^2 dt` (absent for another model).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "crate::nan_serde::some_f64_or_nan"
    )]
    pub energy: Option<f64>,
    /// Whether the drivetrain's final angle passed [`ROTATION_THRESHOLD`] (absent for another
    /// model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotated: Option<bool>,
    /// Controller cycles whose solve failed.
    pub failed_cycles: usize,
    /// The adaptive MPC's estimate over time.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub estimate: Option<EstimateTrace>,
    /// With `[[constraint]]`: the true state against the constraints.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub violation: Option<Violation>,
    /// With `[[constraint]]`: cycles whose plan relaxed a soft constraint.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub softened_cycles: Option<usize>,
    /// With `[[constraint]]`: cycles whose hard constraints were infeasible.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub infeasible_cycles: Option<usize>,
    /// Another model's closed loop itself (its trajectories; not written to the JSON).
    #[serde(skip)]
    pub trajectory: Option<Box<ModelLoopResult>>,
}
