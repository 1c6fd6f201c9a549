//! The live web viewer of pcs: a small HTTP and WebSocket server (on
//! `127.0.0.1` unless told otherwise) whose page shows the merged cloud in
//! 3-D over the field, with a status panel per camera.
//!
//! This crate is for: serving the page and its assets (embedded, so it
//! works offline), turning merged clouds from a [`pcs_client::Client`] into
//! compact binary messages (the 8-byte wire points as `pcs-wire` decoded
//! them, decimated to a cap and to the display rate; `docs/VIEWER.md`), once-a-second status
//! messages ([`status`]), each browser's "latest only" outbox so a slow
//! browser skips frames instead of growing a queue, and top-down snapshots
//! ([`snapshot`]); and the live Foxglove endpoint ([`foxglove`]: the
//! Foxglove WebSocket protocol with the clouds, poses, field and detections
//! as Foxglove's JSON schemas, which `pcs-formats` holds), sharing the
//! connection handling with the viewer.
//!
//! It is not for: receiving from the cameras (that is `pcs-client`, which it
//! takes clouds and statistics from), writing cloud files, or serving
//! anything beyond loopback by default. It depends on no pipeline stage and
//! not on `pcs-frame`.
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! let client = pcs_client::Client::start(pcs_client::ClientConfig::with_default_endpoints(&[1, 2])?)?;
//! let viewer = pcs_viewer::Viewer::start(pcs_viewer::ViewerConfig::default())?;
//! println!("open {}", viewer.url());
//! pcs_viewer::feed(&viewer, &client, &AtomicBool::new(false));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

mod assets;
mod connection;
pub mod field;
pub mod foxglove;
mod http;
pub mod message;
mod server;
pub mod snapshot;
pub mod status;

pub use connection::HEAD_DEADLINE;

use std::net::{Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use pcs_client::{Client, ClientStats, MergedCloud};

/// The default port of the page.
pub const DEFAULT_PORT: u16 = 8080;
pub const DEFAULT_DISPLAY_HZ: f64 = 30.0;
pub const DEFAULT_MAX_POINTS_PER_MESSAGE: usize = 150_000;
pub const DEFAULT_MAX_CONNECTIONS: usize = 32;
/// A browser opens up to 6 connections to a host for a page load, plus the
/// WebSocket; two tabs fit.
pub const DEFAULT_MAX_CONNECTIONS_PER_PEER: usize = 16;
/// A WebSocket with nothing from the browser (not even a pong) for this
/// long is closed; it is pinged after a third of it.
pub const DEFAULT_WEBSOCKET_IDLE_TIMEOUT: Duration = Duration::from_secs(15);
/// The robots and balls of one merged cloud as the page draws them (a text
/// message `{"type": "detections", …}`; `docs/VIEWER.md`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DetectionsMessage {
    /// Always `detections`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    pub frame_number: u32,
    pub robots: Vec<RobotMark>,
    pub balls: Vec<BallMark>,
}

/// A robot on the page: field mm and radians.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RobotMark {
    /// `yellow` or `blue`.
    pub team: &'static str,
    pub robot_id: u32,
    pub x_mm: f64,
    pub y_mm: f64,
    pub heading_rad: f64,
    pub height_mm: f64,
    pub fallen: bool,
}

/// A ball on the page: its centre, field mm.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BallMark {
    pub x_mm: f64,
    pub y_mm: f64,
    pub z_mm: f64,
}

/// How often [`feed`] sends the status.
pub const STATUS_INTERVAL: Duration = Duration::from_secs(1);

#[derive(Clone, Debug, PartialEq)]
pub struct ViewerConfig {
    /// Where to listen; port 0 picks a free one ([`Viewer::local_addr`]).
    pub http_addr: SocketAddr,
    /// Cloud messages per second to each browser, at most.
    pub display_hz: f64,
    /// Larger clouds are decimated (every k-th point of each camera).
    pub max_points_per_message: usize,
    /// Open connections at once (page loads and WebSockets); more get 503,
    /// unless one still reading its head can be closed to make room.
    pub max_connections: usize,
    /// The same cap per peer address.
    pub max_connections_per_peer: usize,
    /// A browser that takes longer to accept one message is dropped.
    pub write_timeout: Duration,
    /// A WebSocket silent this long (no message, no pong) is closed.
    pub websocket_idle_timeout: Duration,
}

impl Default for ViewerConfig {
    fn default() -> Self {
        Self {
            http_addr: SocketAddr::from((Ipv4Addr::LOCALHOST, DEFAULT_PORT)),
            display_hz: DEFAULT_DISPLAY_HZ,
            max_points_per_message: DEFAULT_MAX_POINTS_PER_MESSAGE,
            max_connections: DEFAULT_MAX_CONNECTIONS,
            max_connections_per_peer: DEFAULT_MAX_CONNECTIONS_PER_PEER,
            write_timeout: Duration::from_secs(5),
            websocket_idle_timeout: DEFAULT_WEBSOCKET_IDLE_TIMEOUT,
        }
    }
}

impl ViewerConfig {
    pub fn validate(&self) -> Result<(), ViewerError> {
        if !(self.display_hz.is_finite() && self.display_hz > 0.0 && self.display_hz <= 240.0) {
            return Err(ViewerError::Invalid(format!(
                "display rate {} Hz: must be above 0 and at most 240",
                self.display_hz
            )));
        }
        if self.max_points_per_message == 0 {
            return Err(ViewerError::Invalid(
                "max points per message 0: must be at least 1".into(),
            ));
        }
        if !(1..=4096).contains(&self.max_connections) {
            return Err(ViewerError::Invalid(format!(
                "max connections {}: must be 1–4096",
                self.max_connections
            )));
        }
        if !(1..=4096).contains(&self.max_connections_per_peer) {
            return Err(ViewerError::Invalid(format!(
                "max connections per peer {}: must be 1–4096",
                self.max_connections_per_peer
            )));
        }
        if self.write_timeout.is_zero() {
            return Err(ViewerError::Invalid(
                "write timeout 0: must be positive".into(),
            ));
        }
        if self.websocket_idle_timeout < Duration::from_millis(300) {
            return Err(ViewerError::Invalid(format!(
                "WebSocket idle timeout {:?}: must be at least 300 ms",
                self.websocket_idle_timeout
            )));
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    #[error("{0}")]
    Invalid(String),
    #[error("cannot listen on {addr} ({source})")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("starting the viewer's thread: {0}")]
    Thread(std::io::Error),
}

/// A running viewer. Dropping it stops it.
pub struct Viewer {
    shared: Arc<server::Shared>,
    listening: connection::Listening,
}

impl Viewer {
    /// Listens and starts accepting; clouds and statistics are given with
    /// [`Viewer::publish_cloud`] and [`Viewer::publish_stats`] (or [`feed`]).
    pub fn start(config: ViewerConfig) -> Result<Viewer, ViewerError> {
        config.validate()?;
        let addr = config.http_addr;
        let shared = Arc::new(server::Shared::new(config));
        let conn_shared = Arc::clone(&shared);
        let listening = connection::Listening::start(
            addr,
            Arc::clone(&shared.gate),
            "pcs-view",
            Arc::new(move |id, stream| server::handle(&conn_shared, id, stream)),
        )?;
        Ok(Viewer { shared, listening })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.listening.local_addr
    }

    /// The page's address, e.g. `http://127.0.0.1:8080/`.
    pub fn url(&self) -> String {
        format!("http://{}/", self.listening.local_addr)
    }

    /// Call with every merged cloud: it is sent to the browsers if due by
    /// the display rate, and always counted in the status.
    pub fn publish_cloud(&self, cloud: &MergedCloud) {
        self.shared.publish_cloud(cloud);
    }

    /// Call with the robots and balls found in a merged cloud (`pcs vision`):
    /// each browser gets the latest.
    pub fn publish_detections(&self, detections: &DetectionsMessage) {
        self.shared.publish_detections(detections);
    }

    /// Call about once a second: the status panel's figures.
    pub fn publish_stats(&self, stats: &ClientStats) {
        self.shared.publish_stats(stats);
    }

    /// Browsers connected by WebSocket now.
    pub fn browsers(&self) -> usize {
        self.shared.browsers()
    }

    /// Cloud messages made so far (sent to every browser connected then).
    pub fn cloud_messages(&self) -> u64 {
        self.shared.cloud_messages()
    }

    /// Closes every connection and joins the threads.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.shut_down();
        self.listening.join();
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl std::fmt::Debug for Viewer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Viewer")
            .field("local_addr", &self.listening.local_addr)
            .field("browsers", &self.browsers())
            .finish()
    }
}

/// Feeds the viewer from a client until `stop` is set: every merged cloud,
/// and the client's statistics every [`STATUS_INTERVAL`].
pub fn feed(viewer: &Viewer, client: &Client, stop: &AtomicBool) {
    let mut last_status = Instant::now() - STATUS_INTERVAL;
    while !stop.load(Ordering::Relaxed) {
        if let Some(cloud) = client.recv_timeout(Duration::from_millis(50)) {
            viewer.publish_cloud(&cloud);
        }
        if last_status.elapsed() >= STATUS_INTERVAL {
            last_status = Instant::now();
            viewer.publish_stats(&client.stats());
        }
    }
}
