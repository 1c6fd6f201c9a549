//! Per-camera reception statistics, shared between the receiver threads and
//! the user.

use std::collections::BTreeMap;
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use pcs_metrics::{Percentiles, TimeUnit, latency_histogram};
use pcs_wire::{DecodeErrorKind, ReassemblyStats};
use serde::{Deserialize, Serialize};

/// Snapshot of the client's counters. Serialises as
/// `{"merged_frames": N, "cameras": {"<id>": {...}}}`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClientStats {
    /// Merged clouds produced (including ones dropped because the user was slow).
    pub merged_frames: u64,
    /// Keyed by camera id (a JSON object key, so a string in JSON).
    pub cameras: BTreeMap<u16, CameraStats>,
    /// Merged clouds dropped because the user's queue was full. Not in the JSON.
    #[serde(skip)]
    pub merged_dropped: u64,
}

/// The two [`Percentiles`] a client reports (its JSON has only these keys).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyMs {
    pub p50: f64,
    pub p99: f64,
}

impl From<Percentiles> for LatencyMs {
    fn from(p: Percentiles) -> LatencyMs {
        LatencyMs {
            p50: p.p50,
            p99: p.p99,
        }
    }
}

/// One camera. Rates are averages over the whole run, not recent values.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraStats {
    /// Frames delivered: complete ones, and partial ones (`partial_frames`
    /// of them) when the client accepts partial frames.
    pub frames: u64,
    /// `(frames - 1) / seconds from the first to the last delivered frame`;
    /// 0 until two frames arrived.
    pub fps: f64,
    /// Mean points per delivered frame.
    pub points_mean: f64,
    /// UDP payload bytes received (valid or not) per second since the client
    /// started.
    pub bytes_per_s: f64,
    /// Datagrams missing from incomplete frames.
    pub lost_packets: u64,
    /// Frames that lost datagrams, whether delivered partially or dropped.
    pub incomplete_frames: u64,
    /// Incomplete frames delivered with the points that arrived.
    #[serde(default)]
    pub partial_frames: u64,
    /// Points delivered / points sent in the frames the client saw any
    /// datagram of (frames lost whole are in `missed_frames`, not here);
    /// 0 until a frame was seen.
    #[serde(default)]
    pub delivered_points_fraction: f64,
    /// Capture (publisher clock) to complete at the client (client clock):
    /// includes any clock offset between the two hosts.
    pub latency_ms: LatencyMs,
    /// Frame sequence numbers never completed between complete frames.
    pub missed_frames: u64,
    pub datagrams: u64,
    pub bytes: u64,
    pub duplicates: u64,
    pub stale: u64,
    pub inconsistent: u64,
    pub foreign_camera: u64,
    /// Datagrams of another field's stream (version 2's field id; version 1
    /// is field 0), dropped.
    #[serde(default)]
    pub foreign_field: u64,
    /// Datagrams dropped for want of a valid tag under the client's key
    /// (`missing_tag` + `bad_tag`; also in `decode_errors_by_kind`).
    #[serde(default)]
    pub unauthenticated: u64,
    /// Parity datagrams received (docs/PROTOCOL.md section 25)...
    #[serde(default)]
    pub parity_datagrams: u64,
    /// ...and lost datagrams rebuilt from them (not in `lost_packets`;
    /// without those rebuilt early whose original came in late after all).
    #[serde(default)]
    pub repaired: u64,
    pub too_large: u64,
    pub stream_restarts: u64,
    pub decode_errors: u64,
    /// Non-zero decode error counts by kind (see `pcs_wire::DecodeErrorKind::name`).
    pub decode_errors_by_kind: BTreeMap<String, u64>,
    /// Complete frames the client dropped internally because its merger fell behind.
    pub dropped_frames: u64,
    pub socket_errors: u64,
    /// `None` (JSON null) until the first complete frame.
    pub last_frame_age_ms: Option<f64>,
    /// A complete frame arrived less than `max_age` ago.
    pub online: bool,
    /// Frames being reassembled now (at most the receiver's slot count).
    #[serde(default)]
    pub frames_in_progress: u64,
    /// Points of capacity the camera's reassembly buffers hold now...
    #[serde(default)]
    pub buffered_points: u64,
    /// ...and the bound it never exceeds, whatever arrives
    /// (`pcs_wire::Reassembler::max_buffered_points`).
    #[serde(default)]
    pub max_buffered_points: u64,
}

impl ClientStats {
    /// One human-readable line per camera.
    pub fn status_lines(&self) -> Vec<String> {
        self.cameras
            .iter()
            .map(|(id, c)| {
                // Shown only when they happen: another field's stream on
                // our groups, or datagrams failing the key.
                let mut dropped = String::new();
                if c.foreign_field > 0 {
                    dropped.push_str(&format!(", foreign field {}", c.foreign_field));
                }
                if c.unauthenticated > 0 {
                    dropped.push_str(&format!(", unauthenticated {}", c.unauthenticated));
                }
                // Only for a stream with parity.
                let repaired = if c.parity_datagrams > 0 {
                    format!(", repaired {}", c.repaired)
                } else {
                    String::new()
                };
                let state = match (c.online, c.last_frame_age_ms) {
                    (true, Some(age)) => format!("age {age:.0} ms"),
                    (false, Some(age)) => format!("OFFLINE (last frame {:.1} s ago)", age / 1e3),
                    (_, None) => "OFFLINE (no frame yet)".to_string(),
                };
                format!(
                    "camera {id}: {:5.1} fps, {:6.0} points, {:8.1} kB/s, lost {}{repaired}, incomplete {}, \
                     partial {}, points delivered {:.1} %, latency p50 {:.1} ms p99 {:.1} ms{dropped}, {state}",
                    c.fps,
                    c.points_mean,
                    c.bytes_per_s / 1e3,
                    c.lost_packets,
                    c.incomplete_frames,
                    c.partial_frames,
                    100.0 * c.delivered_points_fraction,
                    c.latency_ms.p50,
                    c.latency_ms.p99,
                )
            })
            .collect()
    }
}

/// Counters one receiver thread owns and publishes.
#[derive(Debug)]
pub(crate) struct CameraCounters {
    pub reassembly: ReassemblyStats,
    pub frames: u64,
    pub points_total: u64,
    pub first_frame_at: Option<Instant>,
    pub last_frame_at: Option<Instant>,
    /// Microseconds, 1 µs to 60 s (larger values saturate).
    pub latency_us: Histogram<u64>,
    pub dropped_frames: u64,
    pub socket_errors: u64,
    pub frames_in_progress: u64,
    pub buffered_points: u64,
    pub max_buffered_points: u64,
}

impl Default for CameraCounters {
    fn default() -> Self {
        Self {
            reassembly: ReassemblyStats::default(),
            frames: 0,
            points_total: 0,
            first_frame_at: None,
            last_frame_at: None,
            latency_us: latency_histogram(TimeUnit::Microseconds),
            dropped_frames: 0,
            socket_errors: 0,
            frames_in_progress: 0,
            buffered_points: 0,
            max_buffered_points: 0,
        }
    }
}

impl CameraCounters {
    pub fn record_frame(&mut self, points: usize, latency_us: u64, now: Instant) {
        self.frames += 1;
        self.points_total += points as u64;
        self.first_frame_at.get_or_insert(now);
        self.last_frame_at = Some(now);
        self.latency_us.saturating_record(latency_us);
    }

    fn snapshot(&self, now: Instant, elapsed: Duration, max_age: Duration) -> CameraStats {
        let r = &self.reassembly;
        let span = match (self.first_frame_at, self.last_frame_at) {
            (Some(a), Some(b)) => b.saturating_duration_since(a).as_secs_f64(),
            _ => 0.0,
        };
        let fps = if self.frames >= 2 && span > 0.0 {
            (self.frames - 1) as f64 / span
        } else {
            0.0
        };
        let points_mean = if self.frames > 0 {
            self.points_total as f64 / self.frames as f64
        } else {
            0.0
        };
        let elapsed_s = elapsed.as_secs_f64();
        let bytes_per_s = if elapsed_s > 0.0 {
            r.bytes as f64 / elapsed_s
        } else {
            0.0
        };
        let latency_ms = Percentiles::of(
            &self.latency_us,
            TimeUnit::Microseconds,
            TimeUnit::Milliseconds,
        )
        .into();
        let age = self.last_frame_at.map(|t| now.saturating_duration_since(t));
        let decode_errors_by_kind = DecodeErrorKind::ALL
            .iter()
            .map(|&k| (k.name().to_string(), r.decode_errors.get(k)))
            .filter(|&(_, n)| n > 0)
            .collect();
        CameraStats {
            frames: self.frames,
            fps,
            points_mean,
            bytes_per_s,
            lost_packets: r.lost_datagrams,
            incomplete_frames: r.incomplete_frames,
            partial_frames: r.partial_frames,
            delivered_points_fraction: if r.points_announced > 0 {
                r.points_delivered as f64 / r.points_announced as f64
            } else {
                0.0
            },
            latency_ms,
            missed_frames: r.missed_frames,
            datagrams: r.datagrams,
            bytes: r.bytes,
            duplicates: r.duplicates,
            stale: r.stale,
            inconsistent: r.inconsistent,
            foreign_camera: r.foreign_camera,
            foreign_field: r.foreign_field,
            unauthenticated: r.decode_errors.missing_tag + r.decode_errors.bad_tag,
            parity_datagrams: r.parity_datagrams,
            repaired: r.repaired.saturating_sub(r.repaired_late),
            too_large: r.too_large,
            stream_restarts: r.stream_restarts,
            decode_errors: r.decode_errors.total(),
            decode_errors_by_kind,
            dropped_frames: self.dropped_frames,
            socket_errors: self.socket_errors,
            last_frame_age_ms: age.map(|a| a.as_secs_f64() * 1e3),
            online: age.is_some_and(|a| a < max_age),
            frames_in_progress: self.frames_in_progress,
            buffered_points: self.buffered_points,
            max_buffered_points: self.max_buffered_points,
        }
    }
}

#[derive(Debug, Default)]
struct Inner {
    cameras: BTreeMap<u16, CameraCounters>,
    merged_frames: u64,
    merged_dropped: u64,
}

/// The thread-safe store behind [`ClientStats`].
#[derive(Debug)]
pub(crate) struct SharedStats {
    started: Instant,
    max_age: Duration,
    inner: Mutex<Inner>,
}

impl SharedStats {
    pub fn new(camera_ids: impl IntoIterator<Item = u16>, max_age: Duration) -> Self {
        let cameras = camera_ids
            .into_iter()
            .map(|id| (id, CameraCounters::default()))
            .collect();
        Self {
            started: Instant::now(),
            max_age,
            inner: Mutex::new(Inner {
                cameras,
                ..Inner::default()
            }),
        }
    }

    /// A panicking thread must not take the statistics down with it.
    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    pub fn with_camera(&self, camera_id: u16, f: impl FnOnce(&mut CameraCounters)) {
        if let Some(c) = self.lock().cameras.get_mut(&camera_id) {
            f(c);
        }
    }

    pub fn merged(&self, dropped_oldest: bool) {
        let mut inner = self.lock();
        inner.merged_frames += 1;
        if dropped_oldest {
            inner.merged_dropped += 1;
        }
    }

    pub fn snapshot(&self) -> ClientStats {
        let now = Instant::now();
        let elapsed = now.saturating_duration_since(self.started);
        let inner = self.lock();
        ClientStats {
            merged_frames: inner.merged_frames,
            cameras: inner
                .cameras
                .iter()
                .map(|(&id, c)| (id, c.snapshot(now, elapsed, self.max_age)))
                .collect(),
            merged_dropped: inner.merged_dropped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_camera_serialises_with_required_keys() {
        let shared = SharedStats::new([3], Duration::from_millis(200));
        let stats = shared.snapshot();
        let json = serde_json::to_value(&stats).unwrap();
        let cam = &json["cameras"]["3"];
        for key in [
            "frames",
            "fps",
            "points_mean",
            "bytes_per_s",
            "lost_packets",
            "incomplete_frames",
            "partial_frames",
            "delivered_points_fraction",
        ] {
            assert!(cam[key].is_number(), "{key}");
        }
        assert!(cam["latency_ms"]["p50"].is_number());
        assert!(cam["latency_ms"]["p99"].is_number());
        assert!(cam["last_frame_age_ms"].is_null());
        assert_eq!(cam["online"], false);
        assert_eq!(json["merged_frames"], 0);
        assert!(
            json.get("merged_dropped").is_none(),
            "top level has only the agreed keys"
        );
        let back: ClientStats = serde_json::from_value(json).unwrap();
        assert_eq!(back.cameras[&3].frames, 0);
        assert_eq!(
            stats.status_lines(),
            vec![
                "camera 3:   0.0 fps,      0 points,      0.0 kB/s, lost 0, incomplete 0, \
                 partial 0, points delivered 0.0 %, latency p50 0.0 ms p99 0.0 ms, OFFLINE (no frame yet)"
                    .to_string()
            ]
        );
    }

    #[test]
    fn rates_and_latency() {
        let shared = SharedStats::new([1], Duration::from_secs(3600));
        let t0 = Instant::now();
        shared.with_camera(1, |c| {
            for k in 0..11u32 {
                c.record_frame(
                    1000,
                    2_000 + u64::from(k) * 100,
                    t0 + Duration::from_millis(100) * k,
                );
            }
            c.reassembly.lost_datagrams = 4;
            c.reassembly.points_announced = 11_000;
            c.reassembly.points_delivered = 9_900;
        });
        let s = shared.snapshot();
        let c = &s.cameras[&1];
        assert_eq!(c.frames, 11);
        assert!((c.fps - 10.0).abs() < 1e-6, "{}", c.fps);
        assert_eq!(c.points_mean, 1000.0);
        assert_eq!(c.lost_packets, 4);
        assert!((c.delivered_points_fraction - 0.9).abs() < 1e-12);
        assert!((c.latency_ms.p50 - 2.5).abs() < 0.01, "{:?}", c.latency_ms);
        assert!((c.latency_ms.p99 - 3.0).abs() < 0.01, "{:?}", c.latency_ms);
        assert!(c.online);
        let line = &s.status_lines()[0];
        assert!(
            line.starts_with("camera 1:  10.0 fps,   1000 points"),
            "{line}"
        );
        assert!(line.contains("lost 4"), "{line}");
        assert!(line.contains("points delivered 90.0 %"), "{line}");
        assert!(line.contains("age "), "{line}");
        assert!(!line.contains("foreign field"), "{line}");
        assert!(
            !line.contains("repaired"),
            "no parity, no repair count: {line}"
        );
        shared.with_camera(1, |c| {
            c.reassembly.foreign_field = 3;
            c.reassembly.decode_errors.bad_tag = 2;
            c.reassembly.decode_errors.missing_tag = 5;
            c.reassembly.parity_datagrams = 9;
            c.reassembly.repaired = 2;
        });
        let s = shared.snapshot();
        let c = &s.cameras[&1];
        assert_eq!((c.foreign_field, c.unauthenticated), (3, 7));
        let line = &s.status_lines()[0];
        assert!(
            line.contains("foreign field 3, unauthenticated 7, age"),
            "{line}"
        );
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["cameras"]["1"]["foreign_field"], 3);
        assert_eq!(json["cameras"]["1"]["unauthenticated"], 7);
        assert!(line.contains("lost 4, repaired 2, incomplete"), "{line}");
        assert_eq!(json["cameras"]["1"]["parity_datagrams"], 9);
        assert_eq!(json["cameras"]["1"]["repaired"], 2);
    }
}
