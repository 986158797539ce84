//! Latency histograms (hdrhistogram) with a fixed range, so that recording never allocates.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Largest value a [`LatencyHistogram`] resolves: 10 s in ns. Larger values are clamped.
pub const MAX_TRACKABLE_NS: u64 = 10_000_000_000;

/// Percentiles in microseconds, as written to the JSON outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest value.
    pub max: f64,
    /// Number of values.
    pub count: u64,
}

impl Percentiles {
    /// The percentiles of `values` exactly (nearest rank: the smallest value with at least the
    /// quantile's fraction of the values at or below it, as [`LatencyHistogram`] reads its
    /// buckets); non-finite values are left out. All 0 when none is left.
    pub fn of_values(mut values: Vec<f64>) -> Self {
        values.retain(|v| v.is_finite());
        values.sort_by(f64::total_cmp);
        let n = values.len();
        if n == 0 {
            return Self::default();
        }
        let at = |q: f64| values[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Self {
            p50: at(0.5),
            p99: at(0.99),
            p999: at(0.999),
            max: values[n - 1],
            count: n as u64,
        }
    }
}

/// A histogram of durations in nanoseconds, three significant digits, 1 ns to 10 s.
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    h: Histogram<u64>,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// Allocates the whole range up front.
    pub fn new() -> Self {
        // The bounds are constants that hdrhistogram accepts.
        #[allow(clippy::expect_used)]
        let h = Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3).expect("valid histogram bounds");
        Self { h }
    }

    /// Records one duration; clamps to the range, never allocates.
    #[inline]
    pub fn record_ns(&mut self, ns: u64) {
        self.h.saturating_record(ns.clamp(1, MAX_TRACKABLE_NS));
    }

    /// Number of values recorded.
    pub fn len(&self) -> u64 {
        self.h.len()
    }

    /// Whether nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    /// A quantile in microseconds (0 when empty). Walks the buckets: tens of microseconds, so
    /// call it outside the timed part of a cycle.
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.h.is_empty() {
            0.0
        } else {
            self.h.value_at_quantile(q) as f64 / 1000.0
        }
    }

    /// p50, p99, p99.9 and max in microseconds.
    pub fn percentiles(&self) -> Percentiles {
        if self.h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            p50: self.quantile_us(0.5),
            p99: self.quantile_us(0.99),
            p999: self.quantile_us(0.999),
            max: self.h.max() as f64 / 1000.0,
            count: self.h.len(),
        }
    }

    /// Forgets every value.
    pub fn reset(&mut self) {
        self.h.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_set() {
        let mut h = LatencyHistogram::new();
        assert!(h.is_empty());
        assert_eq!(h.percentiles(), Percentiles::default());
        for us in 1..=1000u64 {
            h.record_ns(us * 1000);
        }
        let p = h.percentiles();
        assert_eq!(p.count, 1000);
        assert!((p.p50 - 500.0).abs() < 1.0, "{p:?}");
        assert!((p.p99 - 990.0).abs() < 1.0, "{p:?}");
        assert!((p.max - 1000.0).abs() < 1.0, "{p:?}");
    }

    #[test]
    fn exact_percentiles_by_nearest_rank() {
        let values: Vec<f64> = (1..=1000).rev().map(f64::from).collect();
        let p = Percentiles::of_values(values.clone());
        assert_eq!(
            (p.p50, p.p99, p.p999, p.max, p.count),
            (500.0, 990.0, 999.0, 1000.0, 1000)
        );
        let mut h = LatencyHistogram::new();
        for v in &values {
            h.record_ns((*v * 1000.0) as u64);
        }
        assert!((h.percentiles().p99 - p.p99).abs() < 1.0);
        let odd = Percentiles::of_values(vec![3.0, f64::NAN, 1.0, 2.0]);
        assert_eq!((odd.p50, odd.max, odd.count), (2.0, 3.0, 3));
        assert_eq!(Percentiles::of_values(vec![]), Percentiles::default());
    }

    #[test]
    fn out_of_range_values_are_clamped() {
        let mut h = LatencyHistogram::new();
        h.record_ns(0);
        h.record_ns(u64::MAX);
        assert_eq!(h.len(), 2);
        assert!(h.percentiles().max >= 9.9e6);
    }
}
