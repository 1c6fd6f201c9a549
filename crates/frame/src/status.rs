//! What a stage reports about itself, once a second, as one JSON line on
//! standard output; `pcs up` reads these to show each camera's health.

use hdrhistogram::Histogram;
use pcs_metrics::{TimeUnit, latency_histogram};
use serde::{Deserialize, Serialize};

use crate::frames::{Stage, StageTimes};

/// Percentiles of a duration, here in microseconds.
pub use pcs_metrics::Percentiles;

/// Stages count and report their latencies in microseconds.
const US: TimeUnit = TimeUnit::Microseconds;

/// One status line of one stage of one camera.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageStatus {
    pub camera: u16,
    pub stage: String,
    /// Frames handled since the stage started.
    pub frames: u64,
    /// Frames lost on the hop into this stage (the previous stage sent them,
    /// this one never took them); for `acquire`, frames the source skipped.
    pub dropped: u64,
    /// Frames per second over the last report interval.
    pub fps: f64,
    /// Points (or pixels with a reading, for `acquire`) in the last frame.
    pub points: u64,
    /// Processing time per frame over the last interval.
    pub process_us: Percentiles,
    /// Previous stage's hand-off → this stage's start, over the last interval.
    pub hop_us: Percentiles,
    /// A problem the stage survives but the operator should see.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
    /// `acquire` only: `"online"`, or `"offline"` while its source is gone
    /// (a device error, the end of a replay) and being reopened.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// `acquire`: failed attempts to reopen the source in the current outage.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub source_retries: u64,
    /// `acquire`: times the source went away since the stage started.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub source_losses: u64,
    /// `acquire`, while offline: the latest reason (the loss, or the latest
    /// failed reopen).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_error: Option<String>,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

impl StageStatus {
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("status always serialises")
    }

    pub fn parse(line: &str) -> Option<StageStatus> {
        serde_json::from_str(line).ok()
    }
}

/// Accumulates one stage's figures between two status lines.
pub struct StageMeter {
    camera: u16,
    stage: Stage,
    frames: u64,
    frames_at_last_report: u64,
    last_report: std::time::Instant,
    points: u64,
    process_us: Histogram<u64>,
    hop_us: Histogram<u64>,
}

impl StageMeter {
    pub fn new(camera: u16, stage: Stage) -> StageMeter {
        StageMeter {
            camera,
            stage,
            frames: 0,
            frames_at_last_report: 0,
            last_report: std::time::Instant::now(),
            points: 0,
            process_us: latency_histogram(US),
            hop_us: latency_histogram(US),
        }
    }

    /// Records one frame from the timestamps this stage wrote into it.
    pub fn record(&mut self, times: &StageTimes, points: u64) {
        self.frames += 1;
        self.points = points;
        let own = times.stamp(self.stage);
        let _ = self
            .process_us
            .record((own.done_ns.saturating_sub(own.received_ns) / 1000).max(1));
        if let Some(previous) = Stage::ALL
            .iter()
            .position(|s| *s == self.stage)
            .and_then(|i| i.checked_sub(1))
            .map(|i| Stage::ALL[i])
        {
            let before = times.stamp(previous).done_ns;
            if before != 0 {
                let _ = self
                    .hop_us
                    .record((own.received_ns.saturating_sub(before) / 1000).max(1));
            }
        }
    }

    /// The status since the last report; starts a new interval.
    pub fn report(&mut self, dropped: u64, warning: Option<String>) -> StageStatus {
        let elapsed = self.last_report.elapsed().as_secs_f64();
        let fps = if elapsed > 0.0 {
            (self.frames - self.frames_at_last_report) as f64 / elapsed
        } else {
            0.0
        };
        let status = StageStatus {
            camera: self.camera,
            stage: self.stage.name().to_owned(),
            frames: self.frames,
            dropped,
            fps,
            points: self.points,
            process_us: Percentiles::of(&self.process_us, US, US),
            hop_us: Percentiles::of(&self.hop_us, US, US),
            warning,
            ..StageStatus::default()
        };
        self.process_us.reset();
        self.hop_us.reset();
        self.frames_at_last_report = self.frames;
        self.last_report = std::time::Instant::now();
        status
    }

    pub fn due(&self, every: std::time::Duration) -> bool {
        self.last_report.elapsed() >= every
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::StageStamp;

    #[test]
    fn meter_measures_process_and_hop() {
        let mut meter = StageMeter::new(2, Stage::Filter);
        let times = StageTimes {
            transformed: StageStamp {
                received_ns: 1_000_000,
                done_ns: 2_000_000,
            },
            filtered: StageStamp {
                received_ns: 2_150_000,
                done_ns: 2_450_000,
            },
            ..Default::default()
        };
        meter.record(&times, 42);
        let s = meter.report(3, None);
        assert_eq!(s.frames, 1);
        assert_eq!(s.points, 42);
        assert_eq!(s.dropped, 3);
        assert!(
            (s.process_us.p50 - 300.0).abs() <= 1.0,
            "{:?}",
            s.process_us
        );
        assert!((s.hop_us.p50 - 150.0).abs() <= 1.0, "{:?}", s.hop_us);
        let line = s.to_line();
        assert!(
            !line.contains("source"),
            "only acquire reports a source: {line}"
        );
        assert_eq!(StageStatus::parse(&line), Some(s));
    }

    #[test]
    fn an_offline_source_round_trips() {
        let s = StageStatus {
            camera: 1,
            stage: "acquire".into(),
            source: Some("offline".into()),
            source_retries: 3,
            source_losses: 1,
            source_error: Some("end of stream".into()),
            ..Default::default()
        };
        let line = s.to_line();
        assert!(line.contains(r#""source":"offline""#), "{line}");
        assert_eq!(StageStatus::parse(&line), Some(s));
    }
}
