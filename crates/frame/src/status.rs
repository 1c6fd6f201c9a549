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

/// Whether acquire's source delivers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceHealth {
    Online,
    /// Gone (a device error, the end of a replay) and being reopened.
    Offline,
}

/// One status line of one stage of one camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageStatus {
    pub camera: u16,
    pub stage: Stage,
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
    /// `acquire` only: `"online"`, or `"offline"` while its source is gone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<SourceHealth>,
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
            stage: self.stage,
            frames: self.frames,
            dropped,
            fps,
            points: self.points,
            process_us: Percentiles::of(&self.process_us, US, US),
            hop_us: Percentiles::of(&self.hop_us, US, US),
            warning,
            source: None,
            source_retries: 0,
            source_losses: 0,
            source_error: None,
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
        let mut s = StageMeter::new(1, Stage::Acquire).report(0, None);
        s.source = Some(SourceHealth::Offline);
        s.source_retries = 3;
        s.source_losses = 1;
        s.source_error = Some("end of stream".into());
        let line = s.to_line();
        assert!(line.contains(r#""source":"offline""#), "{line}");
        assert_eq!(StageStatus::parse(&line), Some(s));
    }

    #[test]
    fn status_lines_keep_their_json_byte_for_byte() {
        // The line as docs/ARCHITECTURE.md documents it, stage and source
        // as lowercase strings.
        let s = StageStatus {
            camera: 2,
            stage: Stage::Acquire,
            frames: 90,
            dropped: 1,
            fps: 29.5,
            points: 1234,
            process_us: Percentiles {
                p50: 1.0,
                p90: 2.0,
                p99: 3.0,
                max: 4.5,
            },
            hop_us: Percentiles::default(),
            warning: Some("slow".into()),
            source: Some(SourceHealth::Online),
            source_retries: 0,
            source_losses: 2,
            source_error: None,
        };
        let line = r#"{"camera":2,"stage":"acquire","frames":90,"dropped":1,"fps":29.5,"points":1234,"process_us":{"p50":1.0,"p90":2.0,"p99":3.0,"max":4.5},"hop_us":{"p50":0.0,"p90":0.0,"p99":0.0,"max":0.0},"warning":"slow","source":"online","source_losses":2}"#;
        assert_eq!(s.to_line(), line);
        assert_eq!(StageStatus::parse(line), Some(s));
        for stage in Stage::ALL {
            let line = StageMeter::new(1, stage).report(0, None).to_line();
            assert!(
                line.contains(&format!(r#""stage":"{}""#, stage.name())),
                "{line}"
            );
        }
        let unknown = line.replace(r#""stage":"acquire""#, r#""stage":"smooth""#);
        assert_eq!(StageStatus::parse(&unknown), None);
    }
}
