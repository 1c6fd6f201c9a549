//! Latency percentiles and the clock shared by stages, bench and clients.
//!
//! This crate is for: [`now_ns`], the realtime clock every pcs timestamp is
//! taken from (stage stamps, capture and send times on the wire, a client's
//! latency); [`latency_histogram`], the one shape latencies are counted in;
//! and [`Percentiles`], what stage status lines, `pcs bench` and client
//! statistics report from such a histogram.
//!
//! It is not for: I/O, shared memory or the network protocol. Clients
//! depend on it, so it never depends on `pcs-frame`, `pcs-wire` or a stage.

#![forbid(unsafe_code)]

use std::time::{SystemTime, UNIX_EPOCH};

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Realtime clock, ns since the Unix epoch (0 before 1970). Field PCs and
/// clients are assumed synchronised by NTP/PTP, so these compare across
/// hosts: a publisher's capture time against a client's arrival time.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

/// The unit a histogram counts in, or percentiles are reported in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeUnit {
    Nanoseconds,
    Microseconds,
    Milliseconds,
}

impl TimeUnit {
    pub const fn ns(self) -> u64 {
        match self {
            TimeUnit::Nanoseconds => 1,
            TimeUnit::Microseconds => 1_000,
            TimeUnit::Milliseconds => 1_000_000,
        }
    }
}

/// The longest latency a [`latency_histogram`] is sized for.
pub const LATENCY_MAX_S: u64 = 60;

/// A histogram of latencies counted in `unit`: 1 unit to [`LATENCY_MAX_S`],
/// three significant digits (0.1 %).
pub fn latency_histogram(unit: TimeUnit) -> Histogram<u64> {
    Histogram::new_with_bounds(1, LATENCY_MAX_S * 1_000_000_000 / unit.ns(), 3)
        .expect("1 unit to 60 s are valid bounds in every unit")
}

/// Percentiles of a duration. The unit is in the name of the field that
/// holds them (`process_us`, `end_to_end_us`), so every JSON output keeps
/// the keys `p50`, `p90`, `p99` and `max`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
}

impl Percentiles {
    /// Of `histogram`, whose values are in `counted`, converted to
    /// `reported`; all zero while it is empty.
    pub fn of(histogram: &Histogram<u64>, counted: TimeUnit, reported: TimeUnit) -> Percentiles {
        if histogram.is_empty() {
            return Percentiles::default();
        }
        // Integer ratios, so a value is divided (or multiplied) once, exactly
        // as each caller did before it shared this.
        let convert = |v: u64| {
            if counted.ns() >= reported.ns() {
                v.saturating_mul(counted.ns() / reported.ns()) as f64
            } else {
                v as f64 / (reported.ns() / counted.ns()) as f64
            }
        };
        Percentiles {
            p50: convert(histogram.value_at_quantile(0.5)),
            p90: convert(histogram.value_at_quantile(0.9)),
            p99: convert(histogram.value_at_quantile(0.99)),
            max: convert(histogram.max()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled(unit: TimeUnit, values: impl IntoIterator<Item = u64>) -> Histogram<u64> {
        let mut h = latency_histogram(unit);
        for v in values {
            h.record(v).unwrap();
        }
        h
    }

    #[test]
    fn an_empty_histogram_reports_zeros() {
        let h = latency_histogram(TimeUnit::Microseconds);
        let p = Percentiles::of(&h, TimeUnit::Microseconds, TimeUnit::Microseconds);
        assert_eq!(p, Percentiles::default());
        assert_eq!(p.max, 0.0);
    }

    #[test]
    fn percentiles_are_read_in_the_reported_unit() {
        // 1..=1000 µs: p50 500, p90 900, p99 990, max 1000, all exact below
        // 2048 at three significant digits.
        let us = filled(TimeUnit::Microseconds, 1..=1000);
        let p = Percentiles::of(&us, TimeUnit::Microseconds, TimeUnit::Microseconds);
        assert_eq!((p.p50, p.p90, p.p99, p.max), (500.0, 900.0, 990.0, 1000.0));
        let ms = Percentiles::of(&us, TimeUnit::Microseconds, TimeUnit::Milliseconds);
        assert_eq!((ms.p50, ms.p99, ms.max), (0.5, 0.99, 1.0));

        let ns = filled(TimeUnit::Nanoseconds, [1_500]);
        let p = Percentiles::of(&ns, TimeUnit::Nanoseconds, TimeUnit::Microseconds);
        assert_eq!((p.p50, p.max), (1.5, 1.5));
        let p = Percentiles::of(&ns, TimeUnit::Nanoseconds, TimeUnit::Nanoseconds);
        assert_eq!(p.p50, 1_500.0);

        let ms = filled(TimeUnit::Milliseconds, [7]);
        let p = Percentiles::of(&ms, TimeUnit::Milliseconds, TimeUnit::Microseconds);
        assert_eq!(p.max, 7_000.0);
    }

    #[test]
    fn every_unit_holds_a_minute() {
        for unit in [
            TimeUnit::Nanoseconds,
            TimeUnit::Microseconds,
            TimeUnit::Milliseconds,
        ] {
            let minute = LATENCY_MAX_S * 1_000_000_000 / unit.ns();
            let h = filled(unit, [1, minute]);
            let p = Percentiles::of(&h, unit, TimeUnit::Milliseconds);
            assert!(
                (p.max - 60_000.0).abs() <= 60.0,
                "{unit:?}: max {} ms",
                p.max
            );
        }
    }

    #[test]
    fn json_keys_are_the_ones_status_lines_and_bench_print() {
        let p = Percentiles {
            p50: 1.0,
            p90: 2.5,
            p99: 3.0,
            max: 40.0,
        };
        let json = serde_json::to_string(&p).unwrap();
        assert_eq!(json, r#"{"p50":1.0,"p90":2.5,"p99":3.0,"max":40.0}"#);
        assert_eq!(serde_json::from_str::<Percentiles>(&json).unwrap(), p);
    }

    #[test]
    fn the_clock_is_ns_since_the_epoch() {
        let before = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
        let ns = now_ns();
        let after = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
        assert!(u128::from(ns) >= before.as_nanos() && u128::from(ns) <= after.as_nanos());
        // After 2020-01-01: a clock in µs or ms would be far below this.
        assert!(ns > 1_577_836_800_000_000_000, "{ns}");
    }
}
