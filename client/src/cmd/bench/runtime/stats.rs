//! Latency distributions of the bench: HDR histograms in nanoseconds, summarised in
//! microseconds as {p50, p90, p99, p999, max, count}.

use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use hdrhistogram::Histogram;
use serde::Serialize;

/// Percentiles of one distribution, microseconds. NaN (JSON null) when not measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub count: u64,
}

impl Summary {
    pub const UNMEASURED: Summary = Summary {
        p50: f64::NAN,
        p90: f64::NAN,
        p99: f64::NAN,
        p999: f64::NAN,
        max: f64::NAN,
        count: 0,
    };
}

/// One latency distribution (1 ns .. 100 s, 3 significant digits).
pub struct Latency {
    hist: Histogram<u64>,
    /// Samples below zero (clock stamps out of order), recorded as 0 and counted here.
    pub negative: u64,
}

impl Latency {
    pub fn new() -> anyhow::Result<Self> {
        let hist = Histogram::new_with_bounds(1, 100_000_000_000, 3)
            .map_err(|e| anyhow::anyhow!("creating a latency histogram: {e:?}"))?;
        Ok(Latency { hist, negative: 0 })
    }

    /// Records a span in ns (spans over 100 s saturate at the top bucket).
    pub fn record_ns(&mut self, ns: i64) {
        if ns < 0 {
            self.negative += 1;
        }
        self.hist.saturating_record(ns.max(0) as u64);
    }

    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    pub fn summary(&self) -> Summary {
        if self.hist.is_empty() {
            return Summary::UNMEASURED;
        }
        let us = |q: f64| self.hist.value_at_quantile(q) as f64 / 1e3;
        Summary {
            p50: us(0.5),
            p90: us(0.9),
            p99: us(0.99),
            p999: us(0.999),
            max: self.hist.max() as f64 / 1e3,
            count: self.hist.len(),
        }
    }

    /// (percentile, us) pairs for a percentile-distribution plot.
    pub fn percentile_curve(&self) -> Vec<(f64, f64)> {
        if self.hist.is_empty() {
            return Vec::new();
        }
        [
            0.0, 0.5, 0.75, 0.9, 0.95, 0.99, 0.995, 0.999, 0.9995, 0.9999, 0.99999, 1.0,
        ]
        .iter()
        .map(|&q| (q, self.hist.value_at_quantile(q) as f64 / 1e3))
        .collect()
    }

    /// Adds `other`'s samples (the same phase measured in another slice of `--rounds`).
    pub fn merge(&mut self, other: &Latency) -> anyhow::Result<()> {
        self.hist
            .add(&other.hist)
            .map_err(|e| anyhow::anyhow!("merging histograms: {e:?}"))?;
        self.negative += other.negative;
        Ok(())
    }

    /// hdrhistogram's V2 serialisation (readable by HdrHistogram's tools in every language).
    pub fn serialize(&self) -> anyhow::Result<Vec<u8>> {
        let mut out = Vec::new();
        V2Serializer::new()
            .serialize(&self.hist, &mut out)
            .map_err(|e| anyhow::anyhow!("serialising a histogram: {e:?}"))?;
        Ok(out)
    }

    /// The inverse of [`Latency::serialize`], with the count of negative samples.
    pub fn deserialize(bytes: &[u8], negative: u64) -> anyhow::Result<Self> {
        let hist: Histogram<u64> = Deserializer::new()
            .deserialize(&mut &bytes[..])
            .map_err(|e| anyhow::anyhow!("reading a histogram: {e:?}"))?;
        Ok(Latency { hist, negative })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_a_known_distribution() {
        let mut l = Latency::new().unwrap();
        for us in 1..=1000 {
            l.record_ns(us * 1000);
        }
        let s = l.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50 - 500.0).abs() <= 1.0, "{s:?}");
        assert!((s.p99 - 990.0).abs() <= 1.0, "{s:?}");
        assert!((s.max - 1000.0).abs() <= 1.0, "{s:?}");
    }

    #[test]
    fn serialisation_round_trips() {
        let mut l = Latency::new().unwrap();
        for ns in [5, 1_000, 2_000_000, 7] {
            l.record_ns(ns);
        }
        l.record_ns(-3);
        assert_eq!(l.negative, 1);
        let bytes = l.serialize().unwrap();
        let back: Histogram<u64> = Deserializer::new().deserialize(&mut &bytes[..]).unwrap();
        assert_eq!(back.len(), 5);
        assert_eq!(back.max(), l.hist.max());
        let again = Latency::deserialize(&bytes, l.negative).unwrap();
        assert_eq!(again.summary(), l.summary());
        assert_eq!(again.negative, 1);
    }

    #[test]
    fn merging_adds_the_samples() {
        let (mut a, mut b) = (Latency::new().unwrap(), Latency::new().unwrap());
        for us in 1..=500 {
            a.record_ns(us * 1000);
            b.record_ns((us + 500) * 1000);
        }
        b.record_ns(-1);
        a.merge(&b).unwrap();
        let s = a.summary();
        assert_eq!((s.count, a.negative), (1001, 1));
        assert!((s.p50 - 500.0).abs() <= 1.0, "{s:?}");
        assert!((s.max - 1000.0).abs() <= 1.0, "{s:?}");
    }

    #[test]
    fn empty_distribution_is_unmeasured() {
        let s = Latency::new().unwrap().summary();
        assert_eq!(s.count, 0);
        assert!(s.p50.is_nan());
    }
}
