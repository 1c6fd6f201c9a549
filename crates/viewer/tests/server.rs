//! The viewer's server against plain TCP and WebSocket clients: pages, 404,
//! browsers that leave mid-stream, several browsers, a slow browser, idle
//! and trickling connections, the caps, the close handshake.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pcs_client::{CameraFrame, ClientStats, MergedCloud};
use pcs_viewer::{Viewer, ViewerConfig, message};
use pcs_wire::WirePoint;
use tungstenite::{Message, WebSocket};

fn cloud(seq: u64, points_per_camera: usize) -> MergedCloud {
    MergedCloud {
        merged_at_ns: seq,
        frames: (1..=4u16)
            .map(|camera_id| CameraFrame {
                camera_id,
                frame_seq: seq as u32,
                capture_time_ns: seq,
                sent_time_ns: seq,
                completed_ns: seq,
                points_in_frame: points_per_camera as u32,
                points: (0..points_per_camera)
                    .map(|i| WirePoint::new(i as i16, camera_id as i16, 100, 0x1234))
                    .collect(),
            })
            .collect(),
    }
}

fn start_viewer(display_hz: f64) -> Viewer {
    Viewer::start(ViewerConfig {
        http_addr: "127.0.0.1:0".parse().unwrap(),
        display_hz,
        max_connections: 8,
        ..ViewerConfig::default()
    })
    .expect("viewer starts on a free loopback port")
}

/// Publishes clouds with increasing `merged_at_ns` until dropped; the last
/// one published is in `last`.
struct Feeder {
    stop: Arc<AtomicBool>,
    last: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl Feeder {
    fn start(viewer: &Arc<Viewer>, hz: f64, points_per_camera: usize) -> Feeder {
        let stop = Arc::new(AtomicBool::new(false));
        let last = Arc::new(AtomicU64::new(0));
        let thread = {
            let (viewer, stop, last) = (Arc::clone(viewer), Arc::clone(&stop), Arc::clone(&last));
            std::thread::spawn(move || {
                let mut seq = 1;
                while !stop.load(Ordering::Relaxed) {
                    viewer.publish_cloud(&cloud(seq, points_per_camera));
                    last.store(seq, Ordering::Relaxed);
                    if seq % 10 == 0 {
                        viewer.publish_stats(&ClientStats::default());
                    }
                    seq += 1;
                    std::thread::sleep(Duration::from_secs_f64(1.0 / hz));
                }
            })
        };
        Feeder {
            stop,
            last,
            thread: Some(thread),
        }
    }

    /// Stops, then publishes one more cloud after a pause long enough that
    /// the display rate lets it through; returns its `merged_at_ns`.
    fn stop(&mut self, viewer: &Viewer) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
        std::thread::sleep(Duration::from_millis(100));
        let last = self.last.load(Ordering::Relaxed) + 1;
        viewer.publish_cloud(&cloud(last, 2000));
        last
    }
}

impl Drop for Feeder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn browser(addr: SocketAddr) -> WebSocket<TcpStream> {
    let stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let (ws, response) = tungstenite::client(format!("ws://{addr}/ws"), stream).unwrap();
    assert_eq!(response.status(), 101);
    ws
}

/// The next cloud message (status messages are checked and skipped).
fn next_cloud(ws: &mut WebSocket<TcpStream>) -> message::CloudMessage {
    loop {
        match ws.read().expect("the stream goes on") {
            Message::Binary(b) => return message::decode(&b).expect("a valid cloud message"),
            Message::Text(t) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                assert!(v["type"] == "status" || v["type"] == "detections", "{t}");
            }
            _ => {}
        }
    }
}

/// Cloud messages received in `window`, each newer than the one before.
fn receive_for(ws: &mut WebSocket<TcpStream>, window: Duration) -> Vec<u64> {
    let mut seqs = Vec::new();
    let end = Instant::now() + window;
    while Instant::now() < end {
        let m = next_cloud(ws);
        if let Some(&prev) = seqs.last() {
            assert!(m.merged_at_ns > prev, "{} after {prev}", m.merged_at_ns);
        }
        seqs.push(m.merged_at_ns);
    }
    seqs
}

/// A plain HTTP request; returns the status code and the body.
fn http(addr: SocketAddr, request: &str) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    let text = String::from_utf8_lossy(&out);
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line in {text:?}"));
    let body_at = out
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .map_or(out.len(), |i| i + 4);
    (code, out[body_at..].to_vec())
}

fn get(addr: SocketAddr, path: &str) -> (u16, Vec<u8>) {
    http(addr, &format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n"))
}

fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

#[test]
fn pages_and_a_missing_page_do_not_disturb_the_stream() {
    let viewer = Arc::new(start_viewer(50.0));
    let addr = viewer.local_addr();
    let _feeder = Feeder::start(&viewer, 100.0, 500);
    let mut ws = browser(addr);
    assert!(!receive_for(&mut ws, Duration::from_millis(300)).is_empty());

    let (code, body) = get(addr, "/");
    assert_eq!(code, 200);
    let page = String::from_utf8(body).unwrap();
    assert!(page.contains("<title>pcs viewer</title>"));
    assert!(page.contains("\"three\": \"/vendor/three.module.min.js\""));
    for asset in [
        "/viewer.js",
        "/viewer.css",
        "/vendor/three.module.min.js",
        "/vendor/OrbitControls.js",
        "/vendor/LICENSE-three.txt",
        "/field.json",
        "/status.json",
    ] {
        let (code, body) = get(addr, asset);
        assert_eq!(code, 200, "{asset}");
        assert!(!body.is_empty(), "{asset}");
    }
    let (code, body) = get(addr, "/snapshot.png");
    assert_eq!(code, 200);
    assert_eq!(&body[1..4], b"PNG");

    let (code, body) = get(addr, "/no/such/page.html");
    assert_eq!(code, 404);
    assert!(String::from_utf8_lossy(&body).contains("/no/such/page.html"));
    assert_eq!(get(addr, "/ws").0, 426, "/ws without an upgrade");
    assert_eq!(http(addr, "POST / HTTP/1.1\r\nHost: x\r\n\r\n").0, 405);
    assert_eq!(http(addr, "\x00\x01garbage\r\n\r\n").0, 400);
    let huge = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(10_000));
    assert_eq!(http(addr, &huge).0, 431);
    // A client that connects and says nothing, then leaves.
    drop(TcpStream::connect(addr).unwrap());

    let after = receive_for(&mut ws, Duration::from_millis(500));
    assert!(
        after.len() >= 10,
        "the stream went on at the display rate: {} messages in 0.5 s",
        after.len()
    );
}

#[test]
fn a_browser_leaving_mid_stream_does_not_disturb_the_others() {
    let viewer = Arc::new(start_viewer(30.0));
    let addr = viewer.local_addr();
    // Large messages (4 × 25 000 points, 800 kB), so a leaving browser is
    // likely in the middle of one.
    let _feeder = Feeder::start(&viewer, 60.0, 25_000);
    let mut staying = browser(addr);
    let mut leaving = browser(addr);
    assert!(wait_until(Duration::from_secs(2), || viewer.browsers() == 2));
    next_cloud(&mut leaving);
    // Read part of the next message, then vanish without a close frame.
    let mut partial = [0u8; 1000];
    leaving.get_mut().read_exact(&mut partial).unwrap();
    drop(leaving);

    let seqs = receive_for(&mut staying, Duration::from_secs(1));
    assert!(seqs.len() >= 15, "{} messages in 1 s", seqs.len());
    assert!(
        wait_until(Duration::from_secs(6), || viewer.browsers() == 1),
        "the server let go of the leaving browser"
    );
    // A browser that closes properly, also mid-stream.
    let mut closing = browser(addr);
    next_cloud(&mut closing);
    closing.close(None).unwrap();
    assert!(receive_for(&mut staying, Duration::from_millis(500)).len() >= 8);
    assert!(wait_until(Duration::from_secs(6), || viewer.browsers() == 1));
}

#[test]
fn several_browsers_each_get_the_stream_and_the_newest_cloud() {
    let viewer = Arc::new(start_viewer(30.0));
    let addr = viewer.local_addr();
    let mut feeder = Feeder::start(&viewer, 30.0, 2000);
    let mut browsers: Vec<_> = (0..5).map(|_| browser(addr)).collect();
    assert!(wait_until(Duration::from_secs(2), || viewer.browsers() == 5));
    let handles: Vec<_> = browsers
        .drain(..)
        .map(|mut ws| {
            std::thread::spawn(move || {
                let seqs = receive_for(&mut ws, Duration::from_secs(1));
                (ws, seqs)
            })
        })
        .collect();
    let mut browsers = Vec::new();
    for h in handles {
        let (ws, seqs) = h.join().unwrap();
        assert!(seqs.len() >= 20, "{} messages in 1 s", seqs.len());
        browsers.push(ws);
    }
    let last = feeder.stop(&viewer);
    for ws in &mut browsers {
        let mut newest = 0;
        while newest < last {
            let m = next_cloud(ws);
            assert_eq!(m.cameras.len(), 4);
            assert_eq!(m.point_count(), 8000);
            assert!(m.cameras.iter().all(|c| c.points_in_frame == 2000));
            newest = m.merged_at_ns;
        }
        assert_eq!(newest, last, "every browser ends on the newest cloud");
    }
}

#[test]
fn a_slow_browser_skips_frames_instead_of_queueing_them() {
    let viewer = Arc::new(start_viewer(100.0));
    let addr = viewer.local_addr();
    let mut feeder = Feeder::start(&viewer, 100.0, 25_000);
    let mut slow = browser(addr);
    let mut fast = browser(addr);
    let fast_thread =
        std::thread::spawn(move || receive_for(&mut fast, Duration::from_millis(1500)).len());
    // The slow browser reads nothing for 1.5 s, while ~150 clouds go by.
    std::thread::sleep(Duration::from_millis(1500));
    let fast_count = fast_thread.join().unwrap();
    let last = feeder.stop(&viewer);
    let mut slow_count = 0;
    let mut newest = 0;
    while newest < last {
        newest = next_cloud(&mut slow).merged_at_ns;
        slow_count += 1;
    }
    assert!(fast_count >= 60, "the fast browser got {fast_count}");
    assert!(
        slow_count < 30,
        "the slow browser got {slow_count} of {last} clouds: a queue, not the latest"
    );
}

#[test]
fn connections_beyond_the_cap_are_refused_with_503() {
    let viewer = start_viewer(30.0);
    let addr = viewer.local_addr();
    let mut held: Vec<_> = (0..8).map(|_| browser(addr)).collect();
    assert!(wait_until(Duration::from_secs(2), || viewer.browsers() == 8));
    assert_eq!(get(addr, "/").0, 503);
    held.pop();
    assert!(wait_until(Duration::from_secs(6), || get(addr, "/").0 == 200));
    drop(held);
    viewer.stop();
}

/// A page load from a browser the way it sends it.
const PAGE_REQUEST: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUser-Agent: Mozilla/5.0\r\n\
                            Accept: text/html\r\nConnection: keep-alive\r\n\r\n";

#[test]
fn idle_half_open_connections_do_not_block_a_page_load_or_a_browser() {
    let viewer = Arc::new(
        Viewer::start(ViewerConfig {
            http_addr: "127.0.0.1:0".parse().unwrap(),
            ..ViewerConfig::default()
        })
        .unwrap(),
    );
    let addr = viewer.local_addr();
    let _feeder = Feeder::start(&viewer, 30.0, 2000);
    // 300 connections from this one address, each half a request line,
    // then silence.
    let idle: Vec<_> = (0..300)
        .map(|_| {
            let mut s = TcpStream::connect(addr).unwrap();
            s.write_all(b"GET /index.ht").unwrap();
            s
        })
        .collect();

    let start = Instant::now();
    let (code, body) = http(addr, PAGE_REQUEST);
    assert_eq!(code, 200);
    assert!(String::from_utf8_lossy(&body).contains("<title>pcs viewer</title>"));
    let mut ws = browser(addr);
    let m = next_cloud(&mut ws);
    assert_eq!(m.cameras.len(), 4);
    let took = start.elapsed();
    assert!(
        took < Duration::from_secs(2),
        "page and first cloud took {took:?} behind 300 idle connections"
    );
    drop(idle);
}

#[test]
fn a_request_head_not_complete_within_the_deadline_is_closed() {
    let viewer = start_viewer(30.0);
    let mut s = TcpStream::connect(viewer.local_addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let start = Instant::now();
    // A byte a second: each read is quick, the head never ends.
    let mut closed_after = None;
    for b in b"GET / HTTP/1.1\r\nHost: xxxxxxxxxxxxxxxxxx" {
        if s.write_all(&[*b]).is_err() {
            closed_after = Some(start.elapsed());
            break;
        }
        let _ = s.set_nonblocking(true);
        let mut buf = [0u8; 64];
        let eof = matches!(s.read(&mut buf), Ok(0));
        let _ = s.set_nonblocking(false);
        if eof {
            closed_after = Some(start.elapsed());
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    let closed_after = closed_after.expect("the server closed the trickling connection");
    assert!(
        closed_after >= pcs_viewer::HEAD_DEADLINE
            && closed_after < pcs_viewer::HEAD_DEADLINE + Duration::from_secs(2),
        "closed after {closed_after:?}"
    );
}

#[test]
fn the_per_peer_cap_refuses_a_peer_holding_its_share() {
    let viewer = Viewer::start(ViewerConfig {
        http_addr: "127.0.0.1:0".parse().unwrap(),
        max_connections: 8,
        max_connections_per_peer: 3,
        ..ViewerConfig::default()
    })
    .unwrap();
    let addr = viewer.local_addr();
    let held: Vec<_> = (0..3).map(|_| browser(addr)).collect();
    assert!(wait_until(Duration::from_secs(2), || viewer.browsers() == 3));
    assert_eq!(get(addr, "/").0, 503, "a fourth connection from 127.0.0.1");
    drop(held);
    assert!(wait_until(Duration::from_secs(6), || get(addr, "/").0 == 200));
}

#[test]
fn a_close_frame_is_answered_with_a_close_frame() {
    let viewer = Arc::new(start_viewer(30.0));
    let _feeder = Feeder::start(&viewer, 30.0, 500);
    let mut ws = browser(viewer.local_addr());
    next_cloud(&mut ws);
    ws.close(None).unwrap();
    // Clouds already on their way may come first; then the answer.
    loop {
        match ws.read() {
            Ok(Message::Close(_)) => break,
            Ok(_) => {}
            Err(e) => panic!("no close frame back: {e}"),
        }
    }
    assert!(matches!(
        ws.read(),
        Err(tungstenite::Error::ConnectionClosed)
    ));
}

#[test]
fn a_silent_websocket_is_closed_and_one_answering_pings_is_kept() {
    let idle_timeout = Duration::from_secs(2);
    let viewer = Viewer::start(ViewerConfig {
        http_addr: "127.0.0.1:0".parse().unwrap(),
        websocket_idle_timeout: idle_timeout,
        ..ViewerConfig::default()
    })
    .unwrap();
    let addr = viewer.local_addr();
    // No clouds: the only traffic is the server's pings.
    let mut silent = browser(addr);
    let answering = std::thread::spawn(move || {
        let mut ws = browser(addr);
        ws.get_mut()
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let end = Instant::now() + idle_timeout * 3;
        let mut pings = 0;
        while Instant::now() < end {
            // Reading answers the pings (tungstenite queues the pong and
            // sends it at the next read).
            match ws.read() {
                Ok(Message::Ping(_)) => pings += 1,
                Ok(other) => panic!("the answering browser got {other:?}"),
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => panic!("the answering browser was dropped: {e}"),
            }
        }
        pings
    });
    assert!(wait_until(Duration::from_secs(1), || viewer.browsers() == 2));
    assert!(
        wait_until(idle_timeout * 2, || viewer.browsers() == 1),
        "the silent browser was let go"
    );
    // Read raw, so no pong goes back: pings (0x89 0x00), then the server's
    // close frame (0x88 0x00), then the end of the connection.
    let mut bytes = Vec::new();
    silent.get_mut().read_to_end(&mut bytes).unwrap();
    assert!(bytes.ends_with(&[0x88, 0x00]), "{bytes:02x?}");
    assert!(bytes.starts_with(&[0x89, 0x00]), "{bytes:02x?}");
    let pings = answering.join().unwrap();
    assert!(pings >= 3, "{pings} pings");
    assert_eq!(viewer.browsers(), 1);
}

#[test]
fn detections_reach_the_browser_as_text_messages_in_order_ending_on_the_newest() {
    let viewer = start_viewer(30.0);
    let mut ws = browser(viewer.local_addr());
    assert!(wait_until(Duration::from_secs(2), || viewer.browsers() == 1));
    let marks = |frame_number| pcs_viewer::DetectionsMessage {
        kind: "detections",
        frame_number,
        robots: vec![pcs_viewer::RobotMark {
            team: "blue",
            robot_id: 2,
            x_mm: -1031.5,
            y_mm: 949.5,
            heading_rad: 1.5,
            height_mm: 190.0,
            fallen: false,
        }],
        balls: vec![pcs_viewer::BallMark {
            x_mm: 720.0,
            y_mm: 104.0,
            z_mm: 30.0,
        }],
    };
    // Three in a row: the browser's outbox keeps only the newest waiting,
    // so it gets some of them (which, depends on when its thread runs), in
    // order, and always the newest last.
    for n in 1..=3 {
        viewer.publish_detections(&marks(n));
    }
    let mut seen = Vec::new();
    let text = loop {
        match ws.read().expect("the stream goes on") {
            Message::Text(t) if t.contains("\"detections\"") => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                seen.push(v["frame_number"].as_u64().unwrap());
                if seen.last() == Some(&3) {
                    break t;
                }
            }
            _ => {}
        }
    };
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["type"], "detections");
    assert_eq!(v["frame_number"], 3);
    assert_eq!(v["robots"][0]["team"], "blue");
    assert_eq!(v["robots"][0]["robot_id"], 2);
    assert_eq!(v["robots"][0]["x_mm"], -1031.5);
    assert_eq!(v["robots"][0]["fallen"], false);
    assert_eq!(v["balls"][0]["z_mm"], 30.0);
    viewer.stop();
}
