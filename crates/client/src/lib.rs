//! The receiving side of pcs, for teams: join each camera's multicast group,
//! reassemble its frames and merge the cameras into one cloud.
//!
//! This crate is for: opening one socket per camera ([`CameraEndpoint`],
//! [`ClientConfig`]), one receiver thread per camera feeding
//! `pcs_wire::Reassembler`, a merger that emits a [`MergedCloud`] whenever
//! every live camera has delivered a new frame, and statistics
//! ([`ClientStats`], JSON-serialisable).
//!
//! It is not for: the wire format itself (that is `pcs-wire`, re-exported as
//! [`wire`]), producing or filtering clouds, or sending. It depends on no
//! pipeline stage crate.
//!
//! ```no_run
//! let config = pcs_client::ClientConfig::with_default_endpoints(&[1, 2])?;
//! let client = pcs_client::Client::start(config)?;
//! while let Ok(cloud) = client.merged().recv() {
//!     println!("{} points from {} cameras", cloud.point_count(), cloud.frames.len());
//! }
//! # Ok::<(), pcs_client::ClientError>(())
//! ```

#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

mod config;
mod error;
mod socket;
mod stats;
mod threads;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam::channel::{self, Receiver};
use pcs_wire::{Reassembler, ReassemblerConfig, WirePoint};

pub use config::{
    CameraEndpoint, ClientConfig, DEFAULT_MAX_AGE, DEFAULT_MERGE_TICK, DEFAULT_MERGED_QUEUE_LEN,
    DEFAULT_RECV_BUFFER_BYTES, default_endpoint,
};
pub use error::ClientError;
pub use pcs_wire as wire;
pub use stats::{CameraStats, ClientStats, LatencyMs};
pub use threads::MERGER_SEND_TIMEOUT;

/// How long a receiver blocks in `recv`: bounds how quickly it notices a stop
/// request and how late an incomplete frame can be expired.
pub const READ_TIMEOUT: Duration = Duration::from_millis(10);
/// Complete frames buffered per camera between receivers and the merger.
pub const FRAMES_QUEUED_PER_CAMERA: usize = 4;

/// One camera's frame as received: complete, or partial (some datagrams
/// lost; see [`ClientConfig::accept_partial`] and docs/PROTOCOL.md,
/// "Partial frames").
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraFrame {
    pub camera_id: u16,
    pub frame_seq: u32,
    /// Publisher's realtime clock, ns since the Unix epoch.
    pub capture_time_ns: u64,
    pub sent_time_ns: u64,
    /// Client's realtime clock when the frame was delivered: its last
    /// datagram arrived or, for a partial frame, it was given up on.
    pub completed_ns: u64,
    /// Points the publisher sent in this frame; more than `points.len()`
    /// when the frame is partial.
    pub points_in_frame: u32,
    /// Field coordinates in mm, in the publisher's order (a partial frame
    /// holds the points of the datagrams that arrived).
    pub points: Vec<WirePoint>,
}

impl CameraFrame {
    /// Some of the frame's datagrams were lost.
    pub fn is_partial(&self) -> bool {
        self.points.len() < self.points_in_frame as usize
    }

    /// Points received / points sent: 1 for a complete frame.
    pub fn received_fraction(&self) -> f64 {
        match self.points_in_frame {
            0 => 1.0,
            n => self.points.len() as f64 / f64::from(n),
        }
    }
}

/// The latest frame of every live camera, ordered by camera id.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MergedCloud {
    /// Client's realtime clock when the merge happened.
    pub merged_at_ns: u64,
    pub frames: Vec<CameraFrame>,
}

impl MergedCloud {
    pub fn point_count(&self) -> usize {
        self.frames.iter().map(|f| f.points.len()).sum()
    }

    /// All points of all cameras.
    pub fn points(&self) -> impl Iterator<Item = &WirePoint> {
        self.frames.iter().flat_map(|f| f.points.iter())
    }

    pub fn frame(&self, camera_id: u16) -> Option<&CameraFrame> {
        self.frames.iter().find(|f| f.camera_id == camera_id)
    }

    /// Some camera's frame in this cloud is partial.
    pub fn is_partial(&self) -> bool {
        self.frames.iter().any(CameraFrame::is_partial)
    }
}

/// A running client: sockets joined, threads receiving. Dropping it stops
/// and joins the threads.
pub struct Client {
    merged: Receiver<MergedCloud>,
    stats: Arc<stats::SharedStats>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    cameras: Vec<CameraEndpoint>,
}

impl Client {
    /// Opens and joins every camera's socket (all or nothing), then starts
    /// the threads. Datagrams sent after this returns are received.
    pub fn start(config: ClientConfig) -> Result<Client, ClientError> {
        config.validate()?;
        let mut cameras = config.cameras.clone();
        cameras.sort_by_key(|c| c.camera_id);
        let sockets = cameras
            .iter()
            .map(|ep| {
                socket::open_camera_socket(
                    ep,
                    config.interface,
                    config.recv_buffer_bytes,
                    READ_TIMEOUT,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;

        let ids: Vec<u16> = cameras.iter().map(|c| c.camera_id).collect();
        let stats = Arc::new(stats::SharedStats::new(ids.iter().copied(), config.max_age));
        let stop = Arc::new(AtomicBool::new(false));
        let (frames_tx, frames_rx) =
            channel::bounded(FRAMES_QUEUED_PER_CAMERA.saturating_mul(cameras.len()));
        let (merged_tx, merged_rx) = channel::bounded(config.merged_queue_len.max(1));
        // Built before spawning so that, if a spawn fails, dropping it stops
        // the threads already running.
        let mut client = Client {
            merged: merged_rx.clone(),
            stats: Arc::clone(&stats),
            stop: Arc::clone(&stop),
            threads: Vec::new(),
            cameras: cameras.clone(),
        };

        let merger = threads::Merger {
            camera_ids: ids,
            frames: frames_rx,
            out: merged_tx,
            out_drain: merged_rx,
            max_age: config.max_age,
            tick: config.merge_tick,
            stats: Arc::clone(&stats),
            stop: Arc::clone(&stop),
        };
        client.spawn("pcs-merge".to_string(), move || merger.run())?;

        for (ep, socket) in cameras.iter().zip(sockets) {
            let reassembler = Reassembler::with_config(ReassemblerConfig {
                incomplete_timeout: config.incomplete_timeout,
                max_points_in_frame: config.max_points_in_frame,
                deliver_partial: config.accept_partial,
                field_id: config.field_id,
                key: config.key.clone(),
                ..ReassemblerConfig::new(ep.camera_id)
            });
            let receiver = threads::CameraReceiver {
                camera_id: ep.camera_id,
                socket,
                reassembler,
                frames: frames_tx.clone(),
                stats: Arc::clone(&stats),
                stop: Arc::clone(&stop),
            };
            client.spawn(format!("pcs-rx-cam{}", ep.camera_id), move || {
                receiver.run()
            })?;
        }
        Ok(client)
    }

    fn spawn(
        &mut self,
        name: String,
        f: impl FnOnce() + Send + 'static,
    ) -> Result<(), ClientError> {
        let handle = std::thread::Builder::new()
            .name(name.clone())
            .spawn(f)
            .map_err(|source| ClientError::Thread { name, source })?;
        self.threads.push(handle);
        Ok(())
    }

    /// Merged clouds, oldest first. At most `merged_queue_len` wait here;
    /// when the user falls behind the oldest are dropped.
    pub fn merged(&self) -> &Receiver<MergedCloud> {
        &self.merged
    }

    /// The next merged cloud, waiting at most `timeout`.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<MergedCloud> {
        self.merged.recv_timeout(timeout).ok()
    }

    pub fn stats(&self) -> ClientStats {
        self.stats.snapshot()
    }

    /// The endpoints received from, ordered by camera id.
    pub fn cameras(&self) -> &[CameraEndpoint] {
        &self.cameras
    }

    /// Stops and joins all threads (as dropping does).
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            // A thread that panicked has nothing left to clean up.
            let _ = t.join();
        }
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("cameras", &self.cameras)
            .field("threads", &self.threads.len())
            .finish()
    }
}
