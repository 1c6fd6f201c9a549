//! The status panel's figures: recent rates from successive client
//! statistics, the latest frame of each camera from merged clouds, and the
//! warning when cameras' capture times disagree.

use std::collections::BTreeMap;
use std::time::Instant;

use pcs_client::{ClientStats, MergedCloud};
use serde::{Deserialize, Serialize};

/// The frame interval assumed before any camera has a measured rate (30 fps).
const DEFAULT_FRAME_INTERVAL_MS: f64 = 1000.0 / 30.0;

/// One camera's row in the status panel.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraStatus {
    pub camera_id: u16,
    pub online: bool,
    /// Complete frames per second over the last status interval.
    pub fps: f64,
    /// Points in the camera's latest frame.
    pub points: u64,
    /// UDP payload bytes per second over the last status interval.
    pub bytes_per_s: f64,
    /// Capture → complete at the client of the latest frame (includes any
    /// clock offset between the hosts).
    pub latency_ms: f64,
    /// Whole-run percentiles of the same latency.
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub lost_packets: u64,
    pub incomplete_frames: u64,
    /// Frames shown with some datagrams lost (docs/PROTOCOL.md section 11a).
    #[serde(default)]
    pub partial_frames: u64,
    /// Whole-run points delivered / points sent in the frames seen.
    #[serde(default)]
    pub delivered_points_fraction: f64,
    /// `null` until the first frame.
    pub last_frame_age_ms: Option<f64>,
}

/// What the viewer itself did in the last status interval.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewerCounters {
    pub browsers: usize,
    pub cloud_messages_per_s: f64,
    pub bytes_per_message: f64,
    pub points_per_message: f64,
}

/// The JSON text message sent once a second (`"type": "status"`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Status {
    #[serde(rename = "type")]
    pub kind: String,
    pub cameras: Vec<CameraStatus>,
    /// Median over the interval of (latest − earliest capture time) within a
    /// merged cloud; `null` when fewer than two cameras were merged.
    pub capture_spread_ms: Option<f64>,
    /// One frame interval of the fastest online camera.
    pub frame_interval_ms: f64,
    pub warnings: Vec<String>,
    pub viewer: ViewerCounters,
}

#[derive(Clone, Copy, Debug, Default)]
struct LatestFrame {
    points: u64,
    latency_ms: f64,
}

#[derive(Clone, Copy, Debug)]
struct Totals {
    at: Instant,
    frames: u64,
    bytes: u64,
}

/// Accumulates between two status messages.
#[derive(Debug, Default)]
pub struct StatusTracker {
    latest: BTreeMap<u16, LatestFrame>,
    previous: BTreeMap<u16, Totals>,
    spreads_ms: Vec<f64>,
    messages: u64,
    message_bytes: u64,
    message_points: u64,
    last_status_at: Option<Instant>,
}

impl StatusTracker {
    /// Every merged cloud, sent to browsers or not.
    pub fn on_cloud(&mut self, cloud: &MergedCloud) {
        for f in &cloud.frames {
            self.latest.insert(
                f.camera_id,
                LatestFrame {
                    points: f.points.len() as u64,
                    latency_ms: f.completed_ns.saturating_sub(f.capture_time_ns) as f64 / 1e6,
                },
            );
        }
        let captures = cloud.frames.iter().map(|f| f.capture_time_ns);
        if let (Some(min), Some(max)) = (captures.clone().min(), captures.max())
            && cloud.frames.len() >= 2
        {
            // Bounded: a status interval sees at most a few hundred merges.
            if self.spreads_ms.len() < 10_000 {
                self.spreads_ms.push((max - min) as f64 / 1e6);
            }
        }
    }

    /// A cloud message that went out to the browsers.
    pub fn on_message(&mut self, bytes: usize, points: usize) {
        self.messages += 1;
        self.message_bytes += bytes as u64;
        self.message_points += points as u64;
    }

    /// The status for the interval since the previous call; resets the
    /// interval's accumulators.
    pub fn status(&mut self, stats: &ClientStats, browsers: usize, now: Instant) -> Status {
        let mut cameras = Vec::new();
        for (&camera_id, c) in &stats.cameras {
            let (fps, bytes_per_s) = match self.previous.get(&camera_id) {
                Some(p) if now > p.at => {
                    let s = now.duration_since(p.at).as_secs_f64();
                    (
                        c.frames.saturating_sub(p.frames) as f64 / s,
                        c.bytes.saturating_sub(p.bytes) as f64 / s,
                    )
                }
                // First interval: the whole-run figures are all there is.
                _ => (c.fps, c.bytes_per_s),
            };
            self.previous.insert(
                camera_id,
                Totals {
                    at: now,
                    frames: c.frames,
                    bytes: c.bytes,
                },
            );
            let latest = self.latest.get(&camera_id).copied().unwrap_or_default();
            cameras.push(CameraStatus {
                camera_id,
                online: c.online,
                fps: if c.online { fps } else { 0.0 },
                points: latest.points,
                bytes_per_s,
                latency_ms: latest.latency_ms,
                latency_p50_ms: c.latency_ms.p50,
                latency_p99_ms: c.latency_ms.p99,
                lost_packets: c.lost_packets,
                incomplete_frames: c.incomplete_frames,
                partial_frames: c.partial_frames,
                delivered_points_fraction: c.delivered_points_fraction,
                last_frame_age_ms: c.last_frame_age_ms,
            });
        }

        let fastest_fps = cameras
            .iter()
            .filter(|c| c.online && c.fps > 0.0)
            .map(|c| c.fps)
            .fold(0.0f64, f64::max);
        let frame_interval_ms = if fastest_fps > 0.0 {
            1000.0 / fastest_fps
        } else {
            DEFAULT_FRAME_INTERVAL_MS
        };
        let capture_spread_ms = median(&mut self.spreads_ms);
        self.spreads_ms.clear();

        let mut warnings = Vec::new();
        if let Some(spread) = capture_spread_ms
            && spread > frame_interval_ms
        {
            warnings.push(format!(
                "cameras' capture times disagree by {spread:.0} ms, more than a frame interval \
                 ({frame_interval_ms:.0} ms): check the hosts' clock synchronisation"
            ));
        }
        for c in cameras.iter().filter(|c| !c.online) {
            warnings.push(match c.last_frame_age_ms {
                Some(age) => format!(
                    "camera {} offline: last frame {:.1} s ago",
                    c.camera_id,
                    age / 1e3
                ),
                None => format!("camera {} offline: no frame yet", c.camera_id),
            });
        }

        let interval_s = self
            .last_status_at
            .map(|t| now.saturating_duration_since(t).as_secs_f64())
            .filter(|&s| s > 0.0);
        let per_message = |total: u64| {
            if self.messages > 0 {
                total as f64 / self.messages as f64
            } else {
                0.0
            }
        };
        let viewer = ViewerCounters {
            browsers,
            cloud_messages_per_s: interval_s.map_or(0.0, |s| self.messages as f64 / s),
            bytes_per_message: per_message(self.message_bytes),
            points_per_message: per_message(self.message_points),
        };
        self.messages = 0;
        self.message_bytes = 0;
        self.message_points = 0;
        self.last_status_at = Some(now);

        Status {
            kind: "status".to_string(),
            cameras,
            capture_spread_ms,
            frame_interval_ms,
            warnings,
            viewer,
        }
    }
}

fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pcs_client::{CameraFrame, CameraStats};
    use std::time::Duration;

    fn cloud(captures_ms: &[(u16, u64)]) -> MergedCloud {
        MergedCloud {
            merged_at_ns: 0,
            frames: captures_ms
                .iter()
                .map(|&(camera_id, t)| CameraFrame {
                    camera_id,
                    frame_seq: 0,
                    capture_time_ns: t * 1_000_000,
                    sent_time_ns: 0,
                    completed_ns: t * 1_000_000 + 4_000_000,
                    points_in_frame: 10,
                    points: vec![pcs_wire::WirePoint::default(); 10],
                })
                .collect(),
        }
    }

    fn stats(cams: &[(u16, u64, bool)]) -> ClientStats {
        ClientStats {
            cameras: cams
                .iter()
                .map(|&(id, frames, online)| {
                    (
                        id,
                        CameraStats {
                            frames,
                            bytes: frames * 1000,
                            online,
                            last_frame_age_ms: Some(if online { 10.0 } else { 2500.0 }),
                            partial_frames: frames / 10,
                            delivered_points_fraction: 0.95,
                            ..CameraStats::default()
                        },
                    )
                })
                .collect(),
            ..ClientStats::default()
        }
    }

    #[test]
    fn recent_rates_come_from_successive_totals() {
        let mut t = StatusTracker::default();
        let t0 = Instant::now();
        t.status(&stats(&[(1, 100, true), (2, 100, true)]), 0, t0);
        t.on_cloud(&cloud(&[(1, 1000), (2, 1010)]));
        let s = t.status(
            &stats(&[(1, 130, true), (2, 100, false)]),
            2,
            t0 + Duration::from_secs(1),
        );
        assert_eq!(s.kind, "status");
        let c1 = &s.cameras[0];
        assert!((c1.fps - 30.0).abs() < 1e-9, "{}", c1.fps);
        assert!((c1.bytes_per_s - 30_000.0).abs() < 1e-6);
        assert_eq!(c1.points, 10);
        assert!((c1.latency_ms - 4.0).abs() < 1e-9);
        assert_eq!(c1.partial_frames, 13);
        assert_eq!(c1.delivered_points_fraction, 0.95);
        let c2 = &s.cameras[1];
        assert!(!c2.online);
        assert_eq!(c2.fps, 0.0, "an offline camera shows no rate");
        assert_eq!(s.viewer.browsers, 2);
        assert!((s.frame_interval_ms - 1000.0 / 30.0).abs() < 1e-9);
        assert_eq!(s.capture_spread_ms, Some(10.0));
        assert_eq!(
            s.warnings,
            vec!["camera 2 offline: last frame 2.5 s ago".to_string()]
        );
    }

    #[test]
    fn disagreeing_capture_times_warn() {
        let mut t = StatusTracker::default();
        let t0 = Instant::now();
        let st = |f| stats(&[(1, f, true), (2, f, true)]);
        t.status(&st(0), 0, t0);
        for k in 0..30 {
            t.on_cloud(&cloud(&[(1, 1000 + 33 * k), (2, 1050 + 33 * k)]));
        }
        let s = t.status(&st(30), 0, t0 + Duration::from_secs(1));
        assert_eq!(s.capture_spread_ms, Some(50.0));
        assert_eq!(s.warnings.len(), 1, "{:?}", s.warnings);
        assert!(
            s.warnings[0].contains("disagree by 50 ms"),
            "{:?}",
            s.warnings
        );
        // Within one frame interval: no warning.
        for k in 0..30 {
            t.on_cloud(&cloud(&[(1, 1000 + 33 * k), (2, 1020 + 33 * k)]));
        }
        let s = t.status(&st(60), 0, t0 + Duration::from_secs(2));
        assert!(s.warnings.is_empty(), "{:?}", s.warnings);
        // One camera alone has nothing to disagree with.
        t.on_cloud(&cloud(&[(1, 5000)]));
        let s = t.status(&st(90), 0, t0 + Duration::from_secs(3));
        assert_eq!(s.capture_spread_ms, None);
    }
}
