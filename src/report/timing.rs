//! Latency statistics: percentiles of a series, and the histogram the supervisor fills per tick.

use hdrhistogram::Histogram;

/// Percentiles of one latency series, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub min: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
    pub mean: f64,
}

/// A latency histogram with bounded memory: 1 ns to 100 s at 3 significant digits.
pub struct LatencyHistogram {
    hist: Histogram<u64>,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    pub fn new() -> Self {
        let hist = Histogram::new_with_bounds(1, 100_000_000_000, 3)
            .expect("constant histogram bounds are valid");
        Self { hist }
    }

    /// Records one value; values outside the range are clamped, never dropped.
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns.max(1));
    }

    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// Empties it, keeping its memory.
    pub fn reset(&mut self) {
        self.hist.reset();
    }

    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    pub fn percentiles(&self) -> Percentiles {
        if self.hist.is_empty() {
            return Percentiles::default();
        }
        let q = |p: f64| self.hist.value_at_quantile(p);
        Percentiles {
            count: self.hist.len(),
            min: self.hist.min(),
            p50: q(0.50),
            p90: q(0.90),
            p99: q(0.99),
            p999: q(0.999),
            max: self.hist.max(),
            mean: self.hist.mean(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_samples_are_exact_to_three_digits() {
        let mut h = LatencyHistogram::new();
        assert!(h.is_empty());
        for ns in 1..=1000u64 {
            h.record(ns * 1000);
        }
        assert_eq!(h.len(), 1000);
        assert!(!h.is_empty());
        let p = h.percentiles();
        assert_eq!(p.count, 1000);
        let near = |got: u64, want: u64| got.abs_diff(want) <= want / 500;
        assert!(near(p.min, 1_000), "{p:?}");
        assert!(near(p.p50, 500_000), "{p:?}");
        assert!(near(p.p90, 900_000), "{p:?}");
        assert!(near(p.p99, 990_000), "{p:?}");
        assert!(near(p.p999, 999_000), "{p:?}");
        assert!(near(p.max, 1_000_000), "{p:?}");
        assert!((p.mean - 500_500.0).abs() < 500.0, "{p:?}");
    }

    #[test]
    fn a_zero_latency_is_recorded_as_one_nanosecond_and_an_empty_histogram_has_no_figures() {
        assert_eq!(
            LatencyHistogram::new().percentiles(),
            Percentiles::default()
        );
        let mut h = LatencyHistogram::new();
        h.record(0);
        assert_eq!(h.percentiles().min, 1);
        assert_eq!(h.percentiles().count, 1);
    }
}
