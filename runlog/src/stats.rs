//! Latency statistics of a run: every sample kept, quantiles by nearest rank. One type for the
//! runtime's `summary.json` ([`LatencyStats`], milliseconds) and the profile's tables
//! ([`Quantiles`], microseconds). A run has at most a few hundred thousand samples per
//! series, so keeping them all costs less than a histogram's buckets and the quantiles are
//! exact.

use serde::{Deserialize, Serialize};

/// Median, 99th percentile and maximum of a latency distribution, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyStats {
    /// Number of samples.
    pub count: u64,
    /// Median, ms.
    pub median_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Maximum, ms.
    pub max_ms: f64,
}

/// Median, 90th and 99th percentile and maximum, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    /// Number of samples.
    pub count: u64,
    /// Median, µs.
    pub median_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

/// Durations in nanoseconds.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Samples(Vec<u64>);

impl Samples {
    /// No samples.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records one sample.
    pub fn record(&mut self, ns: u64) {
        self.0.push(ns);
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there is no sample.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The samples, sorted.
    pub fn sorted(&self) -> Vec<u64> {
        let mut v = self.0.clone();
        v.sort_unstable();
        v
    }

    /// Count, median, p99 and maximum in milliseconds (zeros when empty).
    pub fn stats(&self) -> LatencyStats {
        let q = self.quantiles();
        LatencyStats {
            count: q.count,
            median_ms: q.median_us / 1e3,
            p99_ms: q.p99_us / 1e3,
            max_ms: q.max_us / 1e3,
        }
    }

    /// Count, median, p90, p99 and maximum in microseconds (zeros when empty).
    pub fn quantiles(&self) -> Quantiles {
        let v = self.sorted();
        let n = v.len();
        if n == 0 {
            return Quantiles::default();
        }
        // Nearest rank: the smallest sample with at least a fraction q of samples at or below.
        let at = |q: f64| v[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        let (median, p90, p99, max) = (at(0.5), at(0.9), at(0.99), v[n - 1]);
        let us = |ns: u64| ns as f64 / 1e3;
        Quantiles {
            count: self.0.len() as u64,
            median_us: us(median),
            p90_us: us(p90),
            p99_us: us(p99),
            max_us: us(max),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let mut l = Samples::new();
        for ms in (1..=100u64).rev() {
            l.record(ms * 1_000_000);
        }
        let s = l.stats();
        assert_eq!(s.count, 100);
        assert_eq!((s.median_ms, s.p99_ms, s.max_ms), (50.0, 99.0, 100.0));
        let q = l.quantiles();
        assert_eq!((q.median_us, q.p90_us), (50_000.0, 90_000.0));
        assert_eq!(Samples::new().stats(), LatencyStats::default());
        assert_eq!(Samples::new().quantiles(), Quantiles::default());
        let mut one = Samples::new();
        one.record(7_000);
        assert_eq!(one.quantiles().p99_us, 7.0);
    }
}
