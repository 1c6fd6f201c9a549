//! What the web viewer's server and the Foxglove server share: the
//! listener with one thread per connection, the connection caps (overall
//! and per peer address), the request-head deadline, the WebSocket
//! handshake and the non-blocking read of what a peer sent.
//!
//! Idle connections cannot hold a server: a request head must be complete
//! within [`HEAD_DEADLINE`], and a connection still reading its head is the
//! first to go when a cap is reached (the oldest such one of that peer, or
//! overall), so a real request always finds a slot unless every slot is a
//! connection actually being served.

use std::io::{self, Read, Write};
use std::net::{IpAddr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tungstenite::protocol::{Role, WebSocketConfig};
use tungstenite::{Message, WebSocket};

use crate::http::{self, HeadError, Request};

/// Time a client gets from connecting to the end of its request head, in
/// all (not per read: a byte every few seconds does not keep it open).
pub const HEAD_DEADLINE: Duration = Duration::from_secs(3);

/// A WebSocket is pinged after this part of the idle timeout without a
/// message from the peer.
const PINGS_PER_IDLE_TIMEOUT: u32 = 3;

pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking connection thread must not take the others down.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The open connections of one server and its stop flag.
pub(crate) struct Gate {
    max_connections: usize,
    max_connections_per_peer: usize,
    write_timeout: Duration,
    stop: AtomicBool,
    /// Every open connection in order of acceptance: the caps count them,
    /// eviction and stopping unblock their reads.
    connections: Mutex<Vec<Connection>>,
    next_connection: AtomicU64,
}

/// One open connection, as the caps see it.
struct Connection {
    id: u64,
    peer: IpAddr,
    stream: TcpStream,
    /// Not yet a whole request head: the connection a cap closes first.
    reading_head: bool,
}

impl Gate {
    pub fn new(
        max_connections: usize,
        max_connections_per_peer: usize,
        write_timeout: Duration,
    ) -> Gate {
        Gate {
            max_connections,
            max_connections_per_peer,
            write_timeout,
            stop: AtomicBool::new(false),
            connections: Mutex::default(),
            next_connection: AtomicU64::new(0),
        }
    }

    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Sets the stop flag and unblocks every connection's read.
    pub fn shut_down(&self) {
        self.stop.store(true, Ordering::Relaxed);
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
        if from_peer >= self.max_connections_per_peer
            && !evict_oldest_reading(&mut connections, |c| c.peer == peer)
        {
            return None;
        }
        if connections.len() >= self.max_connections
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

    /// Reads the request head of connection `id` within [`HEAD_DEADLINE`];
    /// answers a head that is too long or malformed itself. `None` when
    /// there is nothing (more) to do; else the request, or the stream of an
    /// answered one to close.
    pub fn read_head(&self, id: u64, mut stream: TcpStream) -> Head {
        let _ = stream.set_write_timeout(Some(self.write_timeout));
        let _ = stream.set_nodelay(true);
        let head = http::read_request(&mut HeadReader {
            stream: &stream,
            deadline: Instant::now() + HEAD_DEADLINE,
        });
        if !self.mark_served(id) {
            return Head::Gone;
        }
        match head {
            Ok(r) => Head::Request(stream, r),
            Err(HeadError::Closed) => Head::Gone,
            Err(HeadError::TooLong) => {
                let _ = http::respond_text(&mut stream, 431, "request head too long");
                Head::Answered(stream)
            }
            Err(HeadError::Malformed(why)) => {
                let _ = http::respond_text(&mut stream, 400, &format!("bad request: {why}"));
                Head::Answered(stream)
            }
        }
    }
}

/// What [`Gate::read_head`] got.
pub(crate) enum Head {
    Gone,
    Answered(TcpStream),
    Request(TcpStream, Request),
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

/// Accepts until the gate stops; one thread per connection (named
/// `{name}{id}`), at most the gate's caps at once (see [`Gate::admit`];
/// others get 503). `handle` serves one connection to its end.
fn accept_loop(
    gate: Arc<Gate>,
    listener: TcpListener,
    workers: Arc<Mutex<Vec<JoinHandle<()>>>>,
    name: &'static str,
    handle: Arc<dyn Fn(u64, TcpStream) + Send + Sync>,
) {
    for incoming in listener.incoming() {
        if gate.stopped() {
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
        let Some(id) = gate.admit(peer, &stream) else {
            refuse(&mut stream);
            continue;
        };
        let conn_gate = Arc::clone(&gate);
        let handle = Arc::clone(&handle);
        let spawned = std::thread::Builder::new()
            .name(format!("{name}{id}"))
            .spawn(move || {
                handle(id, stream);
                conn_gate.forget(id);
            });
        match spawned {
            Ok(h) => lock(&workers).push(h),
            Err(_) => gate.forget(id),
        }
    }
}

/// The 503 of a full server, written by the accepting thread: it must not
/// wait on the client, so only what has already arrived is drained.
fn refuse(stream: &mut TcpStream) {
    let _ = stream.set_write_timeout(Some(Duration::from_millis(200)));
    let _ = http::respond_text(stream, 503, "too many connections");
    let _ = stream.shutdown(Shutdown::Write);
    if stream.set_nonblocking(true).is_ok() {
        let mut sink = [0u8; 4096];
        while matches!(stream.read(&mut sink), Ok(n) if n > 0) {}
    }
}

/// Answers a WebSocket upgrade (RFC 6455 §4.2) and returns the socket;
/// `protocol`, when given, must be among the client's
/// `Sec-WebSocket-Protocol` and is selected. A request that is not a
/// proper upgrade is answered with 426 or 400 naming what is missing.
pub(crate) fn accept_websocket(
    mut stream: TcpStream,
    request: Request,
    protocol: Option<&str>,
    max_incoming_bytes: usize,
) -> Option<WebSocket<TcpStream>> {
    if !request.wants_websocket() {
        let _ = http::respond_text(
            &mut stream,
            426,
            &format!("{} is a WebSocket endpoint", request.path),
        );
        http::close_gracefully(&mut stream);
        return None;
    }
    let key = request.header("sec-websocket-key").map(str::trim);
    let version_ok = request.header("sec-websocket-version").map(str::trim) == Some("13");
    let Some(key) = key.filter(|k| !k.is_empty() && version_ok) else {
        let _ = http::respond_text(
            &mut stream,
            400,
            "WebSocket handshake needs Sec-WebSocket-Key and Sec-WebSocket-Version: 13",
        );
        http::close_gracefully(&mut stream);
        return None;
    };
    let mut selected = String::new();
    if let Some(protocol) = protocol {
        let offered = request
            .header("sec-websocket-protocol")
            .is_some_and(|v| v.split(',').any(|p| p.trim() == protocol));
        if !offered {
            let _ = http::respond_text(
                &mut stream,
                400,
                &format!("this endpoint speaks the WebSocket subprotocol {protocol} only"),
            );
            http::close_gracefully(&mut stream);
            return None;
        }
        selected = format!("Sec-WebSocket-Protocol: {protocol}\r\n");
    }
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let response = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {accept}\r\n{selected}\r\n"
    );
    if stream
        .write_all(response.as_bytes())
        .and_then(|()| stream.flush())
        .is_err()
    {
        return None;
    }
    let config = WebSocketConfig::default()
        .max_message_size(Some(max_incoming_bytes))
        .max_frame_size(Some(max_incoming_bytes));
    Some(WebSocket::from_partially_read(
        stream,
        request.rest,
        Role::Server,
        Some(config),
    ))
}

/// What [`drain_incoming`] found.
pub(crate) enum Incoming {
    Nothing,
    /// At least one message (a pong counts).
    Heard,
    /// The peer sent a close frame.
    Closing,
    Broken,
}

/// Reads what the peer sent without waiting (pings are answered by
/// tungstenite on the next write), giving each data message to `on_message`,
/// and leaves the stream blocking again.
pub(crate) fn drain_incoming(
    ws: &mut WebSocket<TcpStream>,
    mut on_message: impl FnMut(Message),
) -> Incoming {
    if ws.get_mut().set_nonblocking(true).is_err() {
        return Incoming::Broken;
    }
    let mut found = Incoming::Nothing;
    let found = loop {
        match ws.read() {
            Ok(Message::Close(_)) => break Incoming::Closing,
            Ok(m) => {
                found = Incoming::Heard;
                if m.is_text() || m.is_binary() {
                    on_message(m);
                }
            }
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

/// A listening server: its acceptor and connection threads.
pub(crate) struct Listening {
    pub local_addr: SocketAddr,
    gate: Arc<Gate>,
    acceptor: Option<JoinHandle<()>>,
    workers: Arc<Mutex<Vec<JoinHandle<()>>>>,
}

impl Listening {
    /// Binds `addr` and accepts on a thread `{name}-accept`, each
    /// connection served by `handle` on a thread `{name}{id}`.
    pub fn start(
        addr: SocketAddr,
        gate: Arc<Gate>,
        name: &'static str,
        handle: Arc<dyn Fn(u64, TcpStream) + Send + Sync>,
    ) -> Result<Listening, crate::ViewerError> {
        let bind = |source| crate::ViewerError::Bind { addr, source };
        let listener = TcpListener::bind(addr).map_err(bind)?;
        let local_addr = listener.local_addr().map_err(bind)?;
        let workers = Arc::new(Mutex::new(Vec::new()));
        let acceptor = {
            let workers = Arc::clone(&workers);
            std::thread::Builder::new()
                .name(format!("{name}-accept"))
                .spawn({
                    let gate = Arc::clone(&gate);
                    move || accept_loop(gate, listener, workers, name, handle)
                })
                .map_err(crate::ViewerError::Thread)?
        };
        Ok(Listening {
            local_addr,
            gate,
            acceptor: Some(acceptor),
            workers,
        })
    }

    /// After the gate is shut: wakes the blocking accept so its loop sees
    /// the stop flag, then joins the acceptor and every connection thread.
    pub fn join(&mut self) {
        if let Some(acceptor) = self.acceptor.take() {
            let mut wake = self.local_addr;
            if wake.ip().is_unspecified() {
                wake.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
            }
            let _ = TcpStream::connect_timeout(&wake, Duration::from_secs(1));
            let _ = acceptor.join();
        }
        // A peer that stopped reading holds its thread in a send until the
        // write timeout: after a grace for the close frames, cut it off.
        let grace = Instant::now() + STOP_GRACE;
        while Instant::now() < grace && lock(&self.workers).iter().any(|w| !w.is_finished()) {
            std::thread::sleep(Duration::from_millis(10));
        }
        for c in lock(&self.gate.connections).iter() {
            let _ = c.stream.shutdown(Shutdown::Both);
        }
        let workers: Vec<_> = lock(&self.workers).drain(..).collect();
        for w in workers {
            let _ = w.join();
        }
    }
}

/// How long stopping waits for connections to close by themselves.
const STOP_GRACE: Duration = Duration::from_millis(500);

/// A WebSocket's liveness: pinged after a third of the idle timeout without
/// a message from the peer, given up after the whole of it.
pub(crate) struct Keepalive {
    idle_timeout: Duration,
    last_heard: Instant,
    last_ping: Instant,
}

impl Keepalive {
    pub fn new(idle_timeout: Duration) -> Keepalive {
        Keepalive {
            idle_timeout,
            last_heard: Instant::now(),
            last_ping: Instant::now(),
        }
    }

    pub fn heard(&mut self) {
        self.last_heard = Instant::now();
    }

    /// Closes a peer silent for the idle timeout, pings one silent for a
    /// third of it; false when the connection is over.
    pub fn check(&mut self, ws: &mut WebSocket<TcpStream>) -> bool {
        if self.last_heard.elapsed() >= self.idle_timeout {
            let _ = ws.close(None);
            let _ = ws.flush();
            return false;
        }
        // Two more pings before the peer is given up.
        let ping_interval = self.idle_timeout / PINGS_PER_IDLE_TIMEOUT;
        if self.last_heard.elapsed() >= ping_interval && self.last_ping.elapsed() >= ping_interval {
            self.last_ping = Instant::now();
            return ws.send(Message::Ping(tungstenite::Bytes::new())).is_ok();
        }
        true
    }
}
