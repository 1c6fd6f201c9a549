//! The receiver threads (one per camera) and the merger thread.

use std::io;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, RecvTimeoutError, SendTimeoutError, Sender, TrySendError};
use pcs_metrics::now_ns;
use pcs_wire::{CompletedFrame, Reassembler};

use crate::stats::SharedStats;
use crate::{CameraFrame, MergedCloud};

/// Larger than any UDP payload, so an oversized datagram is seen whole and
/// rejected by length instead of being silently truncated into a valid one.
const RECV_BUFFER_LEN: usize = 65_536;
/// How often a busy receiver copies its counters into the shared stats.
const STATS_PUBLISH_INTERVAL: Duration = Duration::from_millis(5);
/// How long a receiver waits for room in the merger's queue before dropping
/// a complete frame.
pub const MERGER_SEND_TIMEOUT: Duration = Duration::from_millis(20);

pub(crate) struct CameraReceiver {
    pub camera_id: u16,
    pub socket: UdpSocket,
    pub reassembler: Reassembler,
    pub frames: Sender<CameraFrame>,
    pub stats: Arc<SharedStats>,
    pub stop: Arc<AtomicBool>,
}

impl CameraReceiver {
    /// Runs until `stop` is set; the socket's read timeout bounds how long
    /// that takes and doubles as the tick for expiring incomplete frames.
    pub fn run(mut self) {
        let mut buf = vec![0u8; RECV_BUFFER_LEN];
        let mut last_publish = Instant::now();
        let mut socket_errors = 0u64;
        while !self.stop.load(Ordering::Relaxed) {
            let received = self.socket.recv(&mut buf);
            let now = Instant::now();
            let mut idle = false;
            let completed = match received {
                Ok(n) => self.reassembler.push(buf.get(..n).unwrap_or(&[]), now),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::Interrupted
                    ) =>
                {
                    idle = true;
                    self.reassembler.expire(now);
                    None
                }
                Err(_) => {
                    // Unexpected (e.g. ENOMEM): count it and avoid spinning.
                    socket_errors += 1;
                    std::thread::sleep(Duration::from_millis(1));
                    None
                }
            };
            // Partial frames waiting are older than the one just completed:
            // they go first, so the merger always holds the newest.
            let mut ready: Vec<CompletedFrame> =
                std::iter::from_fn(|| self.reassembler.pop_partial()).collect();
            ready.extend(completed);
            let mut delivered = Vec::new();
            for done in ready {
                match self.forward(done) {
                    Some(result) => delivered.push(result),
                    None => return,
                }
            }
            let got_frame = !delivered.is_empty();
            if got_frame
                || idle
                || now.saturating_duration_since(last_publish) >= STATS_PUBLISH_INTERVAL
            {
                last_publish = now;
                let r = *self.reassembler.stats();
                let in_progress = self.reassembler.frames_in_progress() as u64;
                let buffered = self.reassembler.buffered_points() as u64;
                let bound = self.reassembler.max_buffered_points() as u64;
                self.stats.with_camera(self.camera_id, |c| {
                    c.reassembly = r;
                    c.frames_in_progress = in_progress;
                    c.buffered_points = buffered;
                    c.max_buffered_points = bound;
                    c.socket_errors = socket_errors;
                    for &(points, latency_us, dropped) in &delivered {
                        c.record_frame(points, latency_us, now);
                        c.dropped_frames += u64::from(dropped);
                    }
                });
            }
        }
    }
}

impl CameraReceiver {
    /// Sends a delivered frame to the merger; returns (points, latency in
    /// µs, dropped for want of room), or `None` once the merger is gone.
    fn forward(&self, done: CompletedFrame) -> Option<(usize, u64, bool)> {
        let completed_ns = now_ns();
        let latency_us = completed_ns.saturating_sub(done.header.capture_time_ns) / 1_000;
        let points = done.points.len();
        let frame = CameraFrame {
            camera_id: self.camera_id,
            frame_seq: done.header.frame_seq,
            capture_time_ns: done.header.capture_time_ns,
            sent_time_ns: done.header.sent_time_ns,
            completed_ns,
            points_in_frame: done.header.points_in_frame,
            points: done.points,
        };
        // Waiting briefly rides out a burst; a merger that stays stuck costs
        // frames, not an unbounded queue.
        let dropped = match self.frames.send_timeout(frame, MERGER_SEND_TIMEOUT) {
            Ok(()) => false,
            Err(SendTimeoutError::Timeout(_)) => true,
            // Merger gone: we are shutting down.
            Err(SendTimeoutError::Disconnected(_)) => return None,
        };
        Some((points, latency_us, dropped))
    }
}

struct Latest {
    camera_id: u16,
    last_frame_at: Option<Instant>,
    /// Newest frame not yet merged.
    pending: Option<CameraFrame>,
}

pub(crate) struct Merger {
    pub camera_ids: Vec<u16>,
    pub frames: Receiver<CameraFrame>,
    pub out: Sender<MergedCloud>,
    /// A receiving end of `out`, used only to drop the oldest cloud when the
    /// user is slow.
    pub out_drain: Receiver<MergedCloud>,
    pub max_age: Duration,
    pub tick: Duration,
    pub stats: Arc<SharedStats>,
    pub stop: Arc<AtomicBool>,
}

impl Merger {
    pub fn run(self) {
        let mut cams: Vec<Latest> = self
            .camera_ids
            .iter()
            .map(|&camera_id| Latest {
                camera_id,
                last_frame_at: None,
                pending: None,
            })
            .collect();
        let tick = self.tick.max(Duration::from_millis(1));
        while !self.stop.load(Ordering::Relaxed) {
            match self.frames.recv_timeout(tick) {
                Ok(frame) => {
                    if let Some(c) = cams.iter_mut().find(|c| c.camera_id == frame.camera_id) {
                        c.last_frame_at = Some(Instant::now());
                        // Only the latest frame of a camera is merged.
                        c.pending = Some(frame);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return,
            }
            if let Some(cloud) = self.try_merge(&mut cams, Instant::now()) {
                self.emit(cloud);
            }
        }
    }

    /// The merging rule: once every live camera has a frame not yet merged,
    /// merge those frames. A camera is live while its last frame is younger
    /// than `max_age`; others are left out (their stale frame is discarded).
    fn try_merge(&self, cams: &mut [Latest], now: Instant) -> Option<MergedCloud> {
        let is_live = |c: &Latest| {
            c.last_frame_at
                .is_some_and(|t| now.saturating_duration_since(t) < self.max_age)
        };
        let mut any_live = false;
        let mut waiting = false;
        for c in cams.iter_mut() {
            if is_live(c) {
                any_live = true;
                waiting |= c.pending.is_none();
            } else {
                c.pending = None;
            }
        }
        if !any_live || waiting {
            return None;
        }
        let frames: Vec<CameraFrame> = cams.iter_mut().filter_map(|c| c.pending.take()).collect();
        Some(MergedCloud {
            merged_at_ns: now_ns(),
            frames,
        })
    }

    fn emit(&self, cloud: MergedCloud) {
        let mut dropped = false;
        let mut cloud = cloud;
        loop {
            match self.out.try_send(cloud) {
                Ok(()) => break,
                Err(TrySendError::Full(back)) => {
                    // Drop the oldest so the user always gets the newest.
                    dropped |= self.out_drain.try_recv().is_ok();
                    cloud = back;
                }
                Err(TrySendError::Disconnected(_)) => break,
            }
        }
        self.stats.merged(dropped);
    }
}
