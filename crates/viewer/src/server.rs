//! The web viewer's connections: its pages, and the "latest only" outbox
//! each browser has. The listener, caps and deadlines are
//! [`crate::connection`]'s. A WebSocket that answers nothing, not even
//! pongs, for `websocket_idle_timeout` is closed; it is pinged after a
//! third of that without a message.

use std::io;
use std::net::TcpStream;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

use pcs_client::{ClientStats, MergedCloud};
use tungstenite::{Bytes, Message, Utf8Bytes, WebSocket};

use crate::connection::{Gate, Head, Incoming, Keepalive, drain_incoming, lock};
use crate::http::{self, Request};
use crate::status::StatusTracker;
use crate::{ViewerConfig, assets, field, message, snapshot};

/// How long a connection waits for its outbox before checking the browser
/// for messages (and whether the viewer stops).
const OUTBOX_WAIT: Duration = Duration::from_millis(200);
/// Browsers send only control frames; anything larger is refused.
const MAX_INCOMING_MESSAGE_BYTES: usize = 64 * 1024;

/// What waits for one browser: only the newest cloud and status, so a slow
/// browser skips frames instead of queueing them.
#[derive(Default)]
struct Outbox {
    slot: Mutex<Slot>,
    ready: Condvar,
}

#[derive(Default)]
struct Slot {
    cloud: Option<Bytes>,
    status: Option<Utf8Bytes>,
    detections: Option<Utf8Bytes>,
    closed: bool,
}

impl Outbox {
    fn put_cloud(&self, cloud: Bytes) {
        lock(&self.slot).cloud = Some(cloud);
        self.ready.notify_one();
    }

    fn put_status(&self, status: Utf8Bytes) {
        lock(&self.slot).status = Some(status);
        self.ready.notify_one();
    }

    fn put_detections(&self, detections: Utf8Bytes) {
        lock(&self.slot).detections = Some(detections);
        self.ready.notify_one();
    }

    fn close(&self) {
        lock(&self.slot).closed = true;
        self.ready.notify_one();
    }

    /// Takes what is waiting, or waits up to `timeout` for something.
    fn take(&self, timeout: Duration) -> Slot {
        let mut slot = lock(&self.slot);
        if slot.cloud.is_none()
            && slot.status.is_none()
            && slot.detections.is_none()
            && !slot.closed
        {
            slot = self
                .ready
                .wait_timeout(slot, timeout)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        Slot {
            cloud: slot.cloud.take(),
            status: slot.status.take(),
            detections: slot.detections.take(),
            closed: slot.closed,
        }
    }
}

/// Sends at most `hz` messages a second on average; a quarter interval of
/// tolerance so a source at exactly the display rate is not halved by jitter.
pub(crate) struct Pacing {
    interval: Duration,
    next_due: Option<Instant>,
}

impl Pacing {
    pub fn new(interval: Duration) -> Pacing {
        Pacing {
            interval,
            next_due: None,
        }
    }

    pub fn due(&mut self, now: Instant) -> bool {
        if let Some(next) = self.next_due
            && now + self.interval / 4 < next
        {
            return false;
        }
        self.next_due = Some(match self.next_due {
            Some(next) if now < next + self.interval => next + self.interval,
            _ => now + self.interval,
        });
        true
    }
}

pub(crate) struct Shared {
    config: ViewerConfig,
    pub gate: Arc<Gate>,
    outboxes: Mutex<Vec<Arc<Outbox>>>,
    latest_cloud: Mutex<Option<Bytes>>,
    latest_status: Mutex<Option<Utf8Bytes>>,
    tracker: Mutex<StatusTracker>,
    pacing: Mutex<Pacing>,
    cloud_messages: AtomicU64,
}

impl Shared {
    pub fn new(config: ViewerConfig) -> Self {
        let interval = Duration::from_secs_f64(1.0 / config.display_hz);
        let gate = Arc::new(Gate::new(
            config.max_connections,
            config.max_connections_per_peer,
            config.write_timeout,
        ));
        Self {
            config,
            gate,
            outboxes: Mutex::default(),
            latest_cloud: Mutex::default(),
            latest_status: Mutex::default(),
            tracker: Mutex::default(),
            pacing: Mutex::new(Pacing::new(interval)),
            cloud_messages: AtomicU64::new(0),
        }
    }

    pub fn browsers(&self) -> usize {
        lock(&self.outboxes).len()
    }

    pub fn cloud_messages(&self) -> u64 {
        self.cloud_messages.load(Ordering::Relaxed)
    }

    pub fn publish_cloud(&self, cloud: &MergedCloud) {
        lock(&self.tracker).on_cloud(cloud);
        if !lock(&self.pacing).due(Instant::now()) {
            return;
        }
        let encoded = message::encode(cloud, self.config.max_points_per_message);
        let points = encoded
            .len()
            .saturating_sub(message::HEADER_LEN + message::CAMERA_BLOCK_LEN * cloud.frames.len())
            / pcs_wire::POINT_LEN;
        lock(&self.tracker).on_message(encoded.len(), points);
        let bytes = Bytes::from(encoded);
        *lock(&self.latest_cloud) = Some(bytes.clone());
        self.cloud_messages.fetch_add(1, Ordering::Relaxed);
        for outbox in lock(&self.outboxes).iter() {
            outbox.put_cloud(bytes.clone());
        }
    }

    pub fn publish_stats(&self, stats: &ClientStats) {
        let browsers = self.browsers();
        let status = lock(&self.tracker).status(stats, browsers, Instant::now());
        let Ok(json) = serde_json::to_string(&status) else {
            return;
        };
        let text = Utf8Bytes::from(json);
        *lock(&self.latest_status) = Some(text.clone());
        for outbox in lock(&self.outboxes).iter() {
            outbox.put_status(text.clone());
        }
    }

    /// The robots and balls of the latest merged cloud, for the page to draw.
    pub fn publish_detections(&self, detections: &crate::DetectionsMessage) {
        let Ok(json) = serde_json::to_string(detections) else {
            return;
        };
        let text = Utf8Bytes::from(json);
        for outbox in lock(&self.outboxes).iter() {
            outbox.put_detections(text.clone());
        }
    }

    /// Stops accepting, closes every browser's stream and unblocks every
    /// connection thread.
    pub fn shut_down(&self) {
        self.gate.shut_down();
        for outbox in lock(&self.outboxes).iter() {
            outbox.close();
        }
    }
}

pub(crate) fn handle(shared: &Shared, id: u64, stream: TcpStream) {
    let mut answered = match shared.gate.read_head(id, stream) {
        Head::Gone => return,
        Head::Answered(stream) => stream,
        Head::Request(stream, request) => match handle_request(shared, stream, request) {
            Some(stream) => stream,
            None => return,
        },
    };
    http::close_gracefully(&mut answered);
}

/// Answers one request; the stream back when it was a plain HTTP exchange
/// (a WebSocket is served to its end here).
fn handle_request(shared: &Shared, mut stream: TcpStream, request: Request) -> Option<TcpStream> {
    let head_only = request.method == "HEAD";
    if request.method != "GET" && !head_only {
        let _ = http::respond_text(&mut stream, 405, "only GET is served");
        return Some(stream);
    }
    let _ = match request.path.as_str() {
        "/ws" => {
            websocket(shared, stream, request);
            return None;
        }
        "/status.json" => match lock(&shared.latest_status).clone() {
            Some(s) => http::respond(
                &mut stream,
                200,
                "application/json",
                s.as_bytes(),
                head_only,
            ),
            None => http::respond_text(&mut stream, 503, "no status yet"),
        },
        "/field.json" => match serde_json::to_vec(&field::drawing()) {
            Ok(body) => http::respond(&mut stream, 200, "application/json", &body, head_only),
            Err(_) => http::respond_text(&mut stream, 500, "field drawing"),
        },
        "/snapshot.png" => snapshot_response(shared, &mut stream, head_only),
        path => match assets::find(path) {
            Some(asset) => {
                http::respond(&mut stream, 200, asset.content_type, asset.body, head_only)
            }
            None => http::respond_text(&mut stream, 404, &format!("{path}: no such page")),
        },
    };
    Some(stream)
}

fn snapshot_response(shared: &Shared, stream: &mut TcpStream, head_only: bool) -> io::Result<()> {
    let Some(bytes) = lock(&shared.latest_cloud).clone() else {
        return http::respond_text(stream, 503, "no cloud received yet");
    };
    let Ok(msg) = message::decode(&bytes) else {
        return http::respond_text(stream, 500, "latest cloud does not decode");
    };
    let image = snapshot::render_top_down(msg.points(), &snapshot::SnapshotOptions::default());
    match image.to_png() {
        Ok(png) => http::respond(stream, 200, "image/png", &png, head_only),
        Err(e) => http::respond_text(stream, 500, &format!("encoding the snapshot: {e}")),
    }
}

fn websocket(shared: &Shared, stream: TcpStream, request: Request) {
    let Some(mut ws) =
        crate::connection::accept_websocket(stream, request, None, MAX_INCOMING_MESSAGE_BYTES)
    else {
        return;
    };

    let outbox = Arc::new(Outbox::default());
    {
        // A new browser gets what there is at once, not at the next frame.
        let mut slot = lock(&outbox.slot);
        slot.status = lock(&shared.latest_status).clone();
        slot.cloud = lock(&shared.latest_cloud).clone();
    }
    lock(&shared.outboxes).push(Arc::clone(&outbox));
    if shared.gate.stopped() {
        outbox.close();
    }
    serve_browser(&mut ws, &outbox, shared.config.websocket_idle_timeout);
    lock(&shared.outboxes).retain(|o| !Arc::ptr_eq(o, &outbox));
}

/// Sends until the browser goes away, closes, falls silent or the viewer
/// stops.
fn serve_browser(ws: &mut WebSocket<TcpStream>, outbox: &Outbox, idle_timeout: Duration) {
    let mut keepalive = Keepalive::new(idle_timeout);
    loop {
        let slot = outbox.take(OUTBOX_WAIT);
        if slot.closed {
            let _ = ws.close(None);
            let _ = ws.flush();
            return;
        }
        if !keepalive.check(ws) {
            return;
        }
        if let Some(status) = slot.status
            && ws.send(Message::Text(status)).is_err()
        {
            return;
        }
        if let Some(cloud) = slot.cloud
            && ws.send(Message::Binary(cloud)).is_err()
        {
            return;
        }
        if let Some(detections) = slot.detections
            && ws.send(Message::Text(detections)).is_err()
        {
            return;
        }
        match drain_incoming(ws, |_| {}) {
            Incoming::Nothing => {}
            Incoming::Heard => keepalive.heard(),
            Incoming::Closing => {
                // tungstenite queued the answering close frame; send it
                // (RFC 6455 §5.5.1) before the connection ends.
                let _ = ws.flush();
                return;
            }
            Incoming::Broken => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacing_caps_the_average_rate() {
        let mut p = Pacing {
            interval: Duration::from_millis(50),
            next_due: None,
        };
        let t0 = Instant::now();
        // 100 Hz input for 1 s: about 20 sent.
        let sent = (0..100)
            .filter(|k| p.due(t0 + Duration::from_millis(10) * *k))
            .count();
        assert!((19..=21).contains(&sent), "{sent}");
        // Input at the display rate with jitter: nothing skipped.
        let mut p = Pacing {
            interval: Duration::from_millis(50),
            next_due: None,
        };
        let jitter = [0i64, 8, -8, 5, -5, 0, 9, -9];
        let sent = (0..80)
            .filter(|&k| {
                let ms = 2000 + 50 * k as i64 + jitter[k % jitter.len()];
                p.due(t0 + Duration::from_millis(ms as u64))
            })
            .count();
        assert_eq!(sent, 80);
    }

    #[test]
    fn outbox_keeps_only_the_latest() {
        let o = Outbox::default();
        o.put_cloud(Bytes::from_static(b"1"));
        o.put_cloud(Bytes::from_static(b"2"));
        let s = o.take(Duration::ZERO);
        assert_eq!(s.cloud.as_deref(), Some(&b"2"[..]));
        assert!(o.take(Duration::from_millis(1)).cloud.is_none());
    }
}
