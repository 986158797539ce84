//! Tracking figures of a recorded run against the reference of eq. (29).

use super::reference::ramp;
use crate::nan_serde::f64_or_nan;
use serde::{Deserialize, Serialize};

/// Tracking figures over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Tracking {
    /// Root mean square of `angle - r1` over the samples.
    #[serde(deserialize_with = "f64_or_nan")]
    pub rms_angle: f64,
    /// Root mean square of `speed - r2`.
    #[serde(deserialize_with = "f64_or_nan")]
    pub rms_speed: f64,
    /// `integral (angle - r1)^2 + (speed - r2)^2 dt` (trapezoid rule over the samples).
    #[serde(deserialize_with = "f64_or_nan")]
    pub cost: f64,
    /// The last sample's angle.
    #[serde(deserialize_with = "f64_or_nan")]
    pub final_angle: f64,
}

/// Figures of samples `(t, angle, speed)`, in time order. All zero if empty.
pub fn tracking(samples: &[(f64, f64, f64)]) -> Tracking {
    if samples.is_empty() {
        return Tracking::default();
    }
    let err2 = |&(t, a, s): &(f64, f64, f64)| {
        let r = ramp(t);
        ((a - r.angle).powi(2), (s - r.speed).powi(2))
    };
    let (mut sa, mut ss, mut cost) = (0.0, 0.0, 0.0);
    for (i, p) in samples.iter().enumerate() {
        let (ea, es) = err2(p);
        sa += ea;
        ss += es;
        if i > 0 {
            let q = &samples[i - 1];
            let (qa, qs) = err2(q);
            cost += 0.5 * (p.0 - q.0) * (ea + es + qa + qs);
        }
    }
    let n = samples.len() as f64;
    Tracking {
        rms_angle: (sa / n).sqrt(),
        rms_speed: (ss / n).sqrt(),
        cost,
        final_angle: samples[samples.len() - 1].1,
    }
}

/// The largest `|angle - r1|` over samples with `t >= from`.
pub fn max_angle_error(samples: &[(f64, f64, f64)], from: f64) -> f64 {
    samples
        .iter()
        .filter(|s| s.0 >= from)
        .map(|&(t, a, _)| (a - ramp(t).angle).abs())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_the_reference_everything_is_zero() {
        let s: Vec<_> = (0..=100)
            .map(|i| {
                let t = i as f64 * 0.05;
                let r = ramp(t);
                (t, r.angle, r.speed)
            })
            .collect();
        let k = tracking(&s);
        assert!(k.rms_angle < 1e-15 && k.rms_speed < 1e-15 && k.cost < 1e-15);
        assert_eq!(k.final_angle, ramp(5.0).angle);
        assert_eq!(max_angle_error(&s, 0.0), 0.0);
    }

    #[test]
    fn a_constant_offset() {
        let s: Vec<_> = (0..=10)
            .map(|i| {
                let t = i as f64 * 0.1;
                let r = ramp(t);
                (t, r.angle + 0.5, r.speed)
            })
            .collect();
        let k = tracking(&s);
        assert!((k.rms_angle - 0.5).abs() < 1e-12);
        assert!((k.cost - 0.25).abs() < 1e-12, "{}", k.cost);
        assert!((max_angle_error(&s, 0.5) - 0.5).abs() < 1e-12);
        assert_eq!(tracking(&[]), Tracking::default());
    }
}
