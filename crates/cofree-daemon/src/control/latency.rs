//! Latency histograms of the loop (HdrHistogram): fixed memory, no allocation per sample,
//! 3 significant digits from 1 us to 100 s.

use std::sync::atomic::{AtomicU32, Ordering};

use hdrhistogram::Histogram;

/// Smallest and largest recordable value (ns) and the precision (significant digits).
const LOWEST_NS: u64 = 1_000;
const HIGHEST_NS: u64 = 100_000_000_000;
const SIGFIG: u8 = 3;

/// One latency distribution, recorded in seconds.
#[derive(Clone, Debug)]
pub struct Latency {
    /// `None` only if the constant bounds were invalid (a test shows they are not).
    hist: Option<Histogram<u64>>,
    /// Samples above the range, recorded at its top.
    pub clamped: u64,
}

impl Default for Latency {
    fn default() -> Self {
        Latency {
            hist: Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG).ok(),
            clamped: 0,
        }
    }
}

/// Percentiles of a [`Latency`] in ms.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LatencySummary {
    /// Samples.
    pub n: u64,
    /// Median (ms).
    pub p50_ms: f64,
    /// 90th percentile (ms).
    pub p90_ms: f64,
    /// 99th percentile (ms).
    pub p99_ms: f64,
    /// 99.9th percentile (ms).
    pub p999_ms: f64,
    /// Largest sample (ms).
    pub max_ms: f64,
}

impl Latency {
    /// Records `s` seconds (negative and non-finite values as their magnitude; NaN is
    /// dropped); values below 1 us count as 1 us, above 100 s as 100 s.
    pub fn record(&mut self, s: f64) {
        if s.is_nan() {
            return;
        }
        let ns = (s.abs() * 1e9).round();
        let v = if ns >= HIGHEST_NS as f64 {
            self.clamped += 1;
            HIGHEST_NS
        } else {
            (ns as u64).max(LOWEST_NS)
        };
        if let Some(h) = self.hist.as_mut() {
            h.saturating_record(v);
        }
    }

    /// Samples recorded.
    pub fn len(&self) -> u64 {
        self.hist.as_ref().map_or(0, Histogram::len)
    }

    /// Whether none was recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The percentiles, `None` without samples.
    pub fn summary(&self) -> Option<LatencySummary> {
        let h = self.hist.as_ref().filter(|h| !h.is_empty())?;
        let ms = |q: f64| h.value_at_quantile(q) as f64 * 1e-6;
        Some(LatencySummary {
            n: h.len(),
            p50_ms: ms(0.5),
            p90_ms: ms(0.9),
            p99_ms: ms(0.99),
            p999_ms: ms(0.999),
            max_ms: h.max() as f64 * 1e-6,
        })
    }
}

/// The live latency percentiles of the status (ms, f32 bits): written by the journal thread
/// about once a second, read by the control thread every cycle without a lock.
#[derive(Debug)]
pub struct LiveLatency {
    cells: [[AtomicU32; 4]; 3],
}

/// The measures of [`LiveLatency`], in order: step time, publish to CAN, period error.
pub const LIVE_MEASURES: [&str; 3] = ["step_time", "publish_to_can", "period_error"];

impl Default for LiveLatency {
    fn default() -> Self {
        let nan = || std::array::from_fn(|_| AtomicU32::new(f32::NAN.to_bits()));
        LiveLatency {
            cells: std::array::from_fn(|_| nan()),
        }
    }
}

impl LiveLatency {
    /// Stores measure `k`'s percentiles (p50, p99, p99.9, max; NaN without samples).
    pub fn store(&self, k: usize, s: Option<LatencySummary>) {
        let v = s.map_or([f32::NAN; 4], |s| {
            [s.p50_ms, s.p99_ms, s.p999_ms, s.max_ms].map(|x| x as f32)
        });
        if let Some(cells) = self.cells.get(k) {
            for (c, x) in cells.iter().zip(v) {
                c.store(x.to_bits(), Ordering::Relaxed);
            }
        }
    }

    /// Every measure's percentiles, in [`LIVE_MEASURES`] order.
    pub fn load(&self) -> [[f32; 4]; 3] {
        self.cells.each_ref().map(|m| {
            m.each_ref()
                .map(|c| f32::from_bits(c.load(Ordering::Relaxed)))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_within_the_precision() {
        let mut l = Latency::default();
        assert!(l.hist.is_some(), "the constant bounds are valid");
        assert!(l.summary().is_none() && l.is_empty());
        for i in 1..=1000 {
            l.record(i as f64 * 1e-6); // 1 us .. 1 ms
        }
        let s = l.summary().unwrap();
        assert_eq!(s.n, 1000);
        let close = |a: f64, b: f64| (a - b).abs() <= b * 1e-3 + 1e-9;
        assert!(close(s.p50_ms, 0.5), "{s:?}");
        assert!(close(s.p99_ms, 0.99), "{s:?}");
        assert!(close(s.p999_ms, 0.999), "{s:?}");
        assert!(close(s.max_ms, 1.0), "{s:?}");
    }

    #[test]
    fn live_percentiles_cross_as_stored() {
        let live = LiveLatency::default();
        assert!(live.load().iter().flatten().all(|v| v.is_nan()));
        let mut l = Latency::default();
        for i in 1..=100 {
            l.record(i as f64 * 1e-5);
        }
        live.store(1, l.summary());
        let got = live.load();
        assert!(got[0].iter().chain(&got[2]).all(|v| v.is_nan()));
        let s = l.summary().unwrap();
        assert_eq!(
            got[1],
            [s.p50_ms, s.p99_ms, s.p999_ms, s.max_ms].map(|x| x as f32)
        );
        live.store(1, None);
        assert!(live.load()[1].iter().all(|v| v.is_nan()));
    }

    #[test]
    fn odd_values_are_bounded_not_lost() {
        let mut l = Latency::default();
        l.record(f64::NAN);
        assert!(l.is_empty());
        l.record(-2e-3); // a lateness before the deadline counts by its size
        l.record(0.0);
        l.record(1e6);
        l.record(f64::INFINITY);
        assert_eq!(l.len(), 4);
        assert_eq!(l.clamped, 2);
        let s = l.summary().unwrap();
        assert!(s.max_ms >= 1e5 * 0.999, "{s:?}");
    }

    #[test]
    fn recording_does_not_grow_memory() {
        let mut l = Latency::default();
        let before = l.hist.as_ref().unwrap().distinct_values();
        for i in 0..100_000u64 {
            l.record((i % 5000) as f64 * 1e-6);
        }
        assert_eq!(l.hist.as_ref().unwrap().distinct_values(), before);
    }
}
