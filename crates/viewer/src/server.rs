//! The listener, one thread per connection, the connection caps (overall
//! and per peer address), and the "latest only" outbox each browser has.
//!
//! Idle connections cannot hold the viewer: a request head must be complete
//! within [`HEAD_DEADLINE`], and a connection still reading its head is the
//! first to go when a cap is reached (the oldest such one of that peer, or
//! overall), so a real request always finds a slot unless every slot is a
//! connection actually being served. A WebSocket that answers nothing, not
//! even pongs, for `websocket_idle_timeout` is closed; it is pinged after a
//! third of that without a message.

use std::io::{self, Read, Write};
use std::net::{IpAddr, Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pcs_client::{ClientStats, MergedCloud};
use tungstenite::protocol::{Role, WebSocketConfig};
use tungstenite::{Bytes, Message, Utf8Bytes, WebSocket};

use crate::http::{self, HeadError, Request};
use crate::status::StatusTracker;
use crate::{ViewerConfig, assets, field, message, snapshot};

/// How long a connection waits for its outbox before checking the browser
/// for messages (and whether the viewer stops).
const OUTBOX_WAIT: Duration = Duration::from_millis(200);
/// Time a client gets from connecting to the end of its request head, in
/// all (not per read: a byte every few seconds does not keep it open).
pub const HEAD_DEADLINE: Duration = Duration::from_secs(3);
/// A WebSocket is pinged after this part of the idle timeout without a
/// message from the browser: two more pings before it is given up.
const PINGS_PER_IDLE_TIMEOUT: u32 = 3;
/// Browsers send only control frames; anything larger is refused.
const MAX_INCOMING_MESSAGE_BYTES: usize = 64 * 1024;

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking connection thread must not take the others down.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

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
struct Pacing {
    interval: Duration,
    next_due: Option<Instant>,
}

impl Pacing {
    fn due(&mut self, now: Instant) -> bool {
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
    stop: AtomicBool,
    outboxes: Mutex<Vec<Arc<Outbox>>>,
    /// Every open connection in order of acceptance: the caps count them,
    /// eviction and stopping unblock their reads.
    connections: Mutex<Vec<Connection>>,
    next_connection: AtomicU64,
    latest_cloud: Mutex<Option<Bytes>>,
    latest_status: Mutex<Option<Utf8Bytes>>,
    tracker: Mutex<StatusTracker>,
    pacing: Mutex<Pacing>,
    cloud_messages: AtomicU64,
}

impl Shared {
    pub fn new(config: ViewerConfig) -> Self {
        let interval = Duration::from_secs_f64(1.0 / config.display_hz);
        Self {
            config,
            stop: AtomicBool::new(false),
            outboxes: Mutex::default(),
            connections: Mutex::default(),
            next_connection: AtomicU64::new(0),
            latest_cloud: Mutex::default(),
            latest_status: Mutex::default(),
            tracker: Mutex::default(),
            pacing: Mutex::new(Pacing {
                interval,
                next_due: None,
            }),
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
        self.stop.store(true, Ordering::Relaxed);
        for outbox in lock(&self.outboxes).iter() {
            outbox.close();
        }
        for c in lock(&self.connections).iter() {
            let _ = c.stream.shutdown(Shutdown::Read);
        }
    }

    /// Takes a new connection in, making room by closing a connection
    /// still reading its head when a cap is reached: first the oldest such
    /// of the same peer (per-peer cap), then the oldest such of any peer
    /// (overall cap). `None` when every slot is a connection being served.
    fn admit(&self, peer: IpAddr, stream: &TcpStream) -> Option<u64> {
        let clone = stream.try_clone().ok()?;
        let mut connections = lock(&self.connections);
        let from_peer = connections.iter().filter(|c| c.peer == peer).count();
        if from_peer >= self.config.max_connections_per_peer
            && !evict_oldest_reading(&mut connections, |c| c.peer == peer)
        {
            return None;
        }
        if connections.len() >= self.config.max_connections
            && !evict_oldest_reading(&mut connections, |_| true)
        {
            return None;
        }
        let id = self.next_connection.fetch_add(1, Ordering::Relaxed);
        connections.push(Connection {
            id,
            peer,
            stream: clone,
            reading_head: true,
        });
        Some(id)
    }

    /// The connection's head is in: it is being served and no longer
    /// evictable. False when it was evicted meanwhile.
    fn mark_served(&self, id: u64) -> bool {
        let mut connections = lock(&self.connections);
        match connections.iter_mut().find(|c| c.id == id) {
            Some(c) => {
                c.reading_head = false;
                true
            }
            None => false,
        }
    }

    fn forget(&self, id: u64) {
        lock(&self.connections).retain(|c| c.id != id);
    }
}

/// One open connection, as the caps see it.
struct Connection {
    id: u64,
    peer: IpAddr,
    stream: TcpStream,
    /// Not yet a whole request head: the connection a cap closes first.
    reading_head: bool,
}

/// Closes and forgets the oldest connection still reading its head among
/// those `which` selects; false when there is none.
fn evict_oldest_reading(
    connections: &mut Vec<Connection>,
    which: impl Fn(&Connection) -> bool,
) -> bool {
    let Some(at) = connections.iter().position(|c| c.reading_head && which(c)) else {
        return false;
    };
    let evicted = connections.remove(at);
    let _ = evicted.stream.shutdown(Shutdown::Both);
    true
}

/// Reads a request head against one deadline for the whole head.
struct HeadReader<'a> {
    stream: &'a TcpStream,
    deadline: Instant,
}

impl Read for HeadReader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let left = self.deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(io::ErrorKind::TimedOut.into());
        }
        self.stream.set_read_timeout(Some(left))?;
        (&mut &*self.stream).read(buf)
    }
}

/// Accepts until the viewer stops; one thread per connection, at most
/// `max_connections` at once and `max_connections_per_peer` from one
/// address (see [`Shared::admit`]; others get 503).
pub(crate) fn accept_loop(
    shared: Arc<Shared>,
    listener: TcpListener,
    workers: Arc<Mutex<Vec<JoinHandle<()>>>>,
) {
    for incoming in listener.incoming() {
        if shared.stop.load(Ordering::Relaxed) {
            break;
        }
        let Ok(mut stream) = incoming else {
            // EMFILE and the like: back off instead of spinning.
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        lock(&workers).retain(|h| !h.is_finished());
        let peer = match stream.peer_addr() {
            Ok(a) => a.ip(),
            Err(_) => continue,
        };
        let Some(id) = shared.admit(peer, &stream) else {
            refuse(&mut stream);
            continue;
        };
        let conn_shared = Arc::clone(&shared);
        let spawned = std::thread::Builder::new()
            .name(format!("pcs-view-conn{id}"))
            .spawn(move || {
                handle(&conn_shared, id, stream);
                conn_shared.forget(id);
            });
        match spawned {
            Ok(h) => lock(&workers).push(h),
            Err(_) => shared.forget(id),
        }
    }
}

/// The 503 of a full viewer, written by the accepting thread: it must not
/// wait on the client, so only what has already arrived is drained.
fn refuse(stream: &mut TcpStream) {
    let _ = stream.set_write_timeout(Some(Duration::from_millis(200)));
    let _ = http::respond_text(stream, 503, "too many connections to the viewer");
    let _ = stream.shutdown(Shutdown::Write);
    if stream.set_nonblocking(true).is_ok() {
        let mut sink = [0u8; 4096];
        while matches!(stream.read(&mut sink), Ok(n) if n > 0) {}
    }
}

fn handle(shared: &Shared, id: u64, stream: TcpStream) {
    if let Some(mut answered) = handle_request(shared, id, stream) {
        http::close_gracefully(&mut answered);
    }
}

/// Answers one request; the stream back when it was a plain HTTP exchange
/// (a WebSocket is served to its end here).
fn handle_request(shared: &Shared, id: u64, mut stream: TcpStream) -> Option<TcpStream> {
    let _ = stream.set_write_timeout(Some(shared.config.write_timeout));
    let _ = stream.set_nodelay(true);
    let head = http::read_request(&mut HeadReader {
        stream: &stream,
        deadline: Instant::now() + HEAD_DEADLINE,
    });
    if !shared.mark_served(id) {
        return None;
    }
    let request = match head {
        Ok(r) => r,
        Err(HeadError::Closed) => return None,
        Err(HeadError::TooLong) => {
            let _ = http::respond_text(&mut stream, 431, "request head too long");
            return Some(stream);
        }
        Err(HeadError::Malformed(why)) => {
            let _ = http::respond_text(&mut stream, 400, &format!("bad request: {why}"));
            return Some(stream);
        }
    };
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

fn websocket(shared: &Shared, mut stream: TcpStream, request: Request) {
    if !request.wants_websocket() {
        let _ = http::respond_text(&mut stream, 426, "/ws is a WebSocket endpoint");
        return;
    }
    let key = request.header("sec-websocket-key").map(str::trim);
    let version_ok = request.header("sec-websocket-version").map(str::trim) == Some("13");
    let Some(key) = key.filter(|k| !k.is_empty() && version_ok) else {
        let _ = http::respond_text(
            &mut stream,
            400,
            "WebSocket handshake needs Sec-WebSocket-Key and Sec-WebSocket-Version: 13",
        );
        return;
    };
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let response = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {accept}\r\n\r\n"
    );
    if stream
        .write_all(response.as_bytes())
        .and_then(|()| stream.flush())
        .is_err()
    {
        return;
    }
    let config = WebSocketConfig::default()
        .max_message_size(Some(MAX_INCOMING_MESSAGE_BYTES))
        .max_frame_size(Some(MAX_INCOMING_MESSAGE_BYTES));
    let mut ws = WebSocket::from_partially_read(stream, request.rest, Role::Server, Some(config));

    let outbox = Arc::new(Outbox::default());
    {
        // A new browser gets what there is at once, not at the next frame.
        let mut slot = lock(&outbox.slot);
        slot.status = lock(&shared.latest_status).clone();
        slot.cloud = lock(&shared.latest_cloud).clone();
    }
    lock(&shared.outboxes).push(Arc::clone(&outbox));
    if shared.stop.load(Ordering::Relaxed) {
        outbox.close();
    }
    serve_browser(&mut ws, &outbox, shared.config.websocket_idle_timeout);
    lock(&shared.outboxes).retain(|o| !Arc::ptr_eq(o, &outbox));
}

/// Sends until the browser goes away, closes, falls silent or the viewer
/// stops.
fn serve_browser(ws: &mut WebSocket<TcpStream>, outbox: &Outbox, idle_timeout: Duration) {
    let ping_interval = idle_timeout / PINGS_PER_IDLE_TIMEOUT;
    let mut last_heard = Instant::now();
    let mut last_ping = Instant::now();
    loop {
        let slot = outbox.take(OUTBOX_WAIT);
        if slot.closed || last_heard.elapsed() >= idle_timeout {
            let _ = ws.close(None);
            let _ = ws.flush();
            return;
        }
        if last_heard.elapsed() >= ping_interval && last_ping.elapsed() >= ping_interval {
            last_ping = Instant::now();
            if ws.send(Message::Ping(Bytes::new())).is_err() {
                return;
            }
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
        match drain_incoming(ws) {
            Incoming::Nothing => {}
            Incoming::Heard => last_heard = Instant::now(),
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

/// What [`drain_incoming`] found.
enum Incoming {
    Nothing,
    /// At least one message (a pong counts).
    Heard,
    /// The browser sent a close frame.
    Closing,
    Broken,
}

/// Reads what the browser sent without waiting (pings are answered by
/// tungstenite on the next write), and leaves the stream blocking again.
fn drain_incoming(ws: &mut WebSocket<TcpStream>) -> Incoming {
    if ws.get_mut().set_nonblocking(true).is_err() {
        return Incoming::Broken;
    }
    let mut found = Incoming::Nothing;
    let found = loop {
        match ws.read() {
            Ok(Message::Close(_)) => break Incoming::Closing,
            Ok(_) => found = Incoming::Heard,
            Err(tungstenite::Error::Io(e)) if e.kind() == io::ErrorKind::WouldBlock => {
                break found;
            }
            Err(_) => break Incoming::Broken,
        }
    };
    if ws.get_mut().set_nonblocking(false).is_err() {
        return Incoming::Broken;
    }
    found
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
