//! End-to-end over loopback multicast: everything is sent with
//! IP_MULTICAST_IF = 127.0.0.1 and received on interface 127.0.0.1. Each test
//! uses its own groups (239.255.199.x) and ports (51000+) so tests can run in
//! parallel.

use std::convert::Infallible;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::time::{Duration, Instant};

use pcs_client::wire::{FrameHeader, WirePoint, encode_frame};
use pcs_client::{CameraEndpoint, Client, ClientConfig, ClientError, MergedCloud};
use pcs_metrics::now_ns;
use socket2::{Domain, Protocol, Socket, Type};

const LOOPBACK: Ipv4Addr = Ipv4Addr::LOCALHOST;

fn endpoint(camera_id: u16, last_octet: u8, port: u16) -> CameraEndpoint {
    CameraEndpoint {
        camera_id,
        group: Ipv4Addr::new(239, 255, 199, last_octet),
        port,
    }
}

fn config(cameras: Vec<CameraEndpoint>) -> ClientConfig {
    ClientConfig {
        interface: LOOPBACK,
        // Room for every cloud a test makes, so none is dropped as "oldest".
        merged_queue_len: 256,
        ..ClientConfig::new(cameras)
    }
}

/// A multicast sender that can only reach loopback.
struct Sender {
    socket: UdpSocket,
}

impl Sender {
    fn new() -> Self {
        let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
        s.set_multicast_if_v4(&LOOPBACK).unwrap();
        s.set_multicast_loop_v4(true).unwrap();
        s.set_multicast_ttl_v4(1).unwrap();
        s.bind(&SocketAddrV4::new(LOOPBACK, 0).into()).unwrap();
        Self { socket: s.into() }
    }

    /// Encodes and sends a frame, skipping the datagram indices in `skip`.
    /// Returns the header and points sent.
    fn send_frame(
        &self,
        ep: &CameraEndpoint,
        seq: u32,
        n: usize,
        skip: &[usize],
    ) -> (FrameHeader, Vec<WirePoint>) {
        let capture_time_ns = now_ns();
        let header = FrameHeader {
            camera_id: ep.camera_id,
            frame_seq: seq,
            capture_time_ns,
            sent_time_ns: capture_time_ns + 1_000,
            points_in_frame: n as u32,
        };
        let points = test_points(ep.camera_id, seq, n);
        let to = SocketAddrV4::new(ep.group, ep.port);
        let mut index = 0;
        encode_frame(&header, &points, |d| {
            if !skip.contains(&index) {
                self.socket.send_to(d, to).unwrap();
            }
            index += 1;
            Ok::<(), Infallible>(())
        })
        .unwrap();
        (header, points)
    }
}

/// A UDP socket bound to `addr:port` without SO_REUSEADDR. It never sends;
/// its multicast interface is loopback all the same.
fn plain_socket(addr: Ipv4Addr, port: u16) -> std::io::Result<Socket> {
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    s.set_multicast_if_v4(&LOOPBACK)?;
    s.bind(&SocketAddrV4::new(addr, port).into())?;
    Ok(s)
}

fn test_points(camera_id: u16, seq: u32, n: usize) -> Vec<WirePoint> {
    (0..n)
        .map(|i| {
            WirePoint::new(
                (camera_id as i16).wrapping_mul(1000),
                seq as i16,
                i as i16,
                (i as u16 ^ camera_id) & 0x7fff,
            )
        })
        .collect()
}

/// Waits for `cond` on the client's stats, up to 3 s.
fn wait_for(client: &Client, what: &str, cond: impl Fn(&pcs_client::ClientStats) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        let s = client.stats();
        if cond(&s) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {s:#?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Takes merged clouds until none arrives for `idle`.
fn drain(client: &Client, idle: Duration) -> Vec<MergedCloud> {
    let mut out = Vec::new();
    while let Some(c) = client.recv_timeout(idle) {
        out.push(c);
    }
    out
}

#[test]
fn two_cameras_are_reassembled_exactly_and_merged() {
    let a = endpoint(1, 1, 51001);
    let b = endpoint(2, 2, 51002);
    let mut cfg = config(vec![b, a]);
    // Long enough that a loaded test machine does not turn a camera offline.
    cfg.max_age = Duration::from_secs(2);
    let client = Client::start(cfg).unwrap();
    assert_eq!(client.cameras(), &[a, b], "sorted by camera id");
    let tx = Sender::new();
    let mut sent = Vec::new();
    for seq in 1..=5u32 {
        sent.push(tx.send_frame(&a, seq, 1000, &[]));
        sent.push(tx.send_frame(&b, seq, 2500 + seq as usize, &[]));
        std::thread::sleep(Duration::from_millis(20));
    }
    let clouds = drain(&client, Duration::from_millis(50));
    assert!(!clouds.is_empty());
    let both: Vec<&MergedCloud> = clouds.iter().filter(|c| c.frames.len() == 2).collect();
    assert!(both.len() >= 3, "merges with both cameras: {}", both.len());
    for cloud in &clouds {
        assert!(cloud.merged_at_ns > 0);
        for f in &cloud.frames {
            let (h, points) = sent
                .iter()
                .find(|(h, _)| h.camera_id == f.camera_id && h.frame_seq == f.frame_seq)
                .expect("a frame that was sent");
            assert_eq!(&f.points, points, "exact points");
            assert_eq!(f.capture_time_ns, h.capture_time_ns);
            assert_eq!(f.sent_time_ns, h.sent_time_ns);
            assert!(f.completed_ns >= f.capture_time_ns);
        }
    }
    // Camera 2's frame k arrives just after camera 1's, so depending on
    // timing the last merge holds (5, 5) or (5, 4); both are the latest
    // frames at the time of the merge.
    let last = both.last().unwrap();
    let seq_a = last.frame(1).unwrap().frame_seq;
    let seq_b = last.frame(2).unwrap().frame_seq;
    assert!(
        seq_a.max(seq_b) == 5 && seq_a.min(seq_b) >= 4,
        "{seq_a} {seq_b}"
    );
    assert_eq!(last.point_count(), 1000 + 2500 + seq_b as usize);
    assert_eq!(last.points().count(), last.point_count());
    assert_eq!(last.frames[0].camera_id, 1, "ordered by camera id");

    let stats = client.stats();
    for id in [1, 2] {
        let c = &stats.cameras[&id];
        assert_eq!(c.frames, 5);
        assert_eq!(c.lost_packets, 0);
        assert_eq!(c.incomplete_frames, 0);
        assert_eq!(c.missed_frames, 0);
        assert!(c.fps > 10.0 && c.fps < 100.0, "fps {}", c.fps);
        assert!(c.bytes_per_s > 0.0);
        assert!(c.latency_ms.p99 >= c.latency_ms.p50);
        assert!(c.online);
    }
    assert_eq!(stats.cameras[&1].points_mean, 1000.0);
    assert_eq!(stats.merged_frames as usize, clouds.len());
    client.stop();
}

#[test]
fn silent_camera_is_left_out_after_max_age() {
    let a = endpoint(3, 3, 51003);
    let b = endpoint(4, 4, 51004);
    let mut cfg = config(vec![a, b]);
    cfg.max_age = Duration::from_millis(150);
    let client = Client::start(cfg).unwrap();
    let tx = Sender::new();
    for seq in 1..=3u32 {
        tx.send_frame(&a, seq, 300, &[]);
        tx.send_frame(&b, seq, 300, &[]);
        std::thread::sleep(Duration::from_millis(20));
    }
    wait_for(&client, "both cameras' frames", |s| {
        s.cameras[&3].frames == 3 && s.cameras[&4].frames == 3
    });
    // Camera 4 goes silent; camera 3 keeps sending for 500 ms.
    for seq in 4..=28u32 {
        tx.send_frame(&a, seq, 300, &[]);
        std::thread::sleep(Duration::from_millis(20));
    }
    let clouds = drain(&client, Duration::from_millis(50));
    let only_a: Vec<&MergedCloud> = clouds
        .iter()
        .filter(|c| c.frames.len() == 1 && c.frames[0].camera_id == 3)
        .collect();
    assert!(
        only_a.len() >= 10,
        "merges continue without the silent camera: {} of {}",
        only_a.len(),
        clouds.len()
    );
    assert_eq!(only_a.last().unwrap().frames[0].frame_seq, 28);
    assert!(
        clouds
            .iter()
            .all(|c| c.frame(4).is_none_or(|f| f.frame_seq <= 3))
    );
    let stats = client.stats();
    assert!(stats.cameras[&3].online);
    assert!(!stats.cameras[&4].online);
    assert!(stats.cameras[&4].last_frame_age_ms.unwrap() > 150.0);
    let lines = stats.status_lines();
    assert_eq!(lines.len(), 2);
    assert!(
        lines[1].starts_with("camera 4:") && lines[1].contains("OFFLINE"),
        "{lines:?}"
    );
    assert!(!lines[0].contains("OFFLINE"), "{lines:?}");
}

#[test]
fn skipped_datagram_counts_as_lost_and_incomplete() {
    let c = endpoint(5, 5, 51005);
    let client = Client::start(ClientConfig {
        accept_partial: false,
        ..config(vec![c])
    })
    .unwrap();
    let tx = Sender::new();
    tx.send_frame(&c, 1, 400, &[]);
    tx.send_frame(&c, 2, 400, &[1]); // 3 datagrams, the middle one skipped
    std::thread::sleep(Duration::from_millis(150)); // past incomplete_timeout
    tx.send_frame(&c, 3, 400, &[]);
    wait_for(&client, "frame 3", |s| s.cameras[&5].frames == 2);
    wait_for(&client, "timeout noticed", |s| {
        s.cameras[&5].incomplete_frames == 1
    });
    let s = &client.stats().cameras[&5];
    assert_eq!(s.lost_packets, 1);
    assert_eq!(s.missed_frames, 1);
    assert_eq!(s.datagrams, 8);
    let seqs: Vec<u32> = drain(&client, Duration::from_millis(50))
        .iter()
        .map(|m| m.frames[0].frame_seq)
        .collect();
    assert_eq!(seqs, vec![1, 3]);
}

#[test]
fn frame_with_a_skipped_datagram_is_delivered_partial_and_merged() {
    let c = endpoint(9, 9, 51009);
    let client = Client::start(config(vec![c])).unwrap();
    let tx = Sender::new();
    tx.send_frame(&c, 1, 400, &[]);
    let (_, sent) = tx.send_frame(&c, 2, 400, &[1]); // 3 datagrams, the middle one skipped
    tx.send_frame(&c, 3, 400, &[]); // completes: frame 2 goes out first
    wait_for(&client, "frame 3", |s| s.cameras[&9].frames == 3);
    let s = &client.stats().cameras[&9];
    assert_eq!((s.incomplete_frames, s.partial_frames), (1, 1));
    assert_eq!((s.lost_packets, s.missed_frames), (1, 0));
    assert!((s.delivered_points_fraction - 1022.0 / 1200.0).abs() < 1e-9);
    let clouds = drain(&client, Duration::from_millis(50));
    let received: Vec<WirePoint> = sent[..178].iter().chain(&sent[356..]).copied().collect();
    assert_eq!(
        clouds[1].frames[0].points, received,
        "what arrived, in order"
    );
    let frames: Vec<(u32, usize, bool)> = clouds
        .iter()
        .map(|m| {
            let f = &m.frames[0];
            assert_eq!(m.is_partial(), f.is_partial());
            (f.frame_seq, f.points.len(), f.is_partial())
        })
        .collect();
    assert_eq!(
        frames,
        vec![(1, 400, false), (2, 222, true), (3, 400, false)]
    );
}

#[test]
fn stats_json_has_the_agreed_shape() {
    let c = endpoint(6, 6, 51006);
    let client = Client::start(config(vec![c])).unwrap();
    let tx = Sender::new();
    tx.send_frame(&c, 1, 50, &[]);
    wait_for(&client, "a frame", |s| s.cameras[&6].frames == 1);
    let json = serde_json::to_value(client.stats()).unwrap();
    let top: Vec<&str> = json
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    assert_eq!(top, vec!["cameras", "merged_frames"]);
    assert!(json["merged_frames"].is_u64());
    let cam = &json["cameras"]["6"];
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
        assert!(cam[key].is_number(), "{key}: {cam}");
    }
    assert!(cam["latency_ms"]["p50"].is_number());
    assert!(cam["latency_ms"]["p99"].is_number());
    assert_eq!(cam["frames"], 1);
    assert_eq!(cam["points_mean"], 50.0);
    assert_eq!(cam["online"], true);
}

#[test]
fn bad_datagrams_are_counted_not_fatal() {
    let c = endpoint(7, 7, 51007);
    let client = Client::start(config(vec![c])).unwrap();
    let tx = Sender::new();
    let to = SocketAddrV4::new(c.group, c.port);
    tx.socket.send_to(b"hello", to).unwrap();
    tx.socket.send_to(&[0u8; 3000], to).unwrap();
    let other_camera = endpoint(99, 7, 51007);
    tx.send_frame(&other_camera, 1, 10, &[]);
    tx.send_frame(&c, 1, 10, &[]);
    wait_for(&client, "the good frame", |s| s.cameras[&7].frames == 1);
    let s = &client.stats().cameras[&7];
    assert_eq!(s.decode_errors, 2);
    assert_eq!(s.decode_errors_by_kind["bad_magic"], 2);
    assert_eq!(s.foreign_camera, 1);
}

#[test]
fn two_clients_on_one_host_both_receive() {
    let c = endpoint(8, 8, 51008);
    let first = Client::start(config(vec![c])).unwrap();
    let second = Client::start(config(vec![c])).unwrap();
    let tx = Sender::new();
    let (_, points) = tx.send_frame(&c, 1, 700, &[]);
    for client in [&first, &second] {
        let cloud = client
            .recv_timeout(Duration::from_secs(2))
            .expect("a cloud");
        assert_eq!(cloud.frames[0].points, points);
    }
}

#[test]
fn slow_user_gets_the_newest_clouds() {
    let c = endpoint(11, 11, 51011);
    let mut cfg = config(vec![c]);
    cfg.merged_queue_len = 2;
    let client = Client::start(cfg).unwrap();
    let tx = Sender::new();
    for seq in 1..=5 {
        tx.send_frame(&c, seq, 20, &[]);
    }
    wait_for(&client, "5 merges", |s| s.merged_frames == 5);
    let seqs: Vec<u32> = drain(&client, Duration::from_millis(20))
        .iter()
        .map(|m| m.frames[0].frame_seq)
        .collect();
    assert_eq!(seqs, vec![4, 5]);
    assert_eq!(client.stats().merged_dropped, 3);
}

#[test]
fn port_in_use_is_a_clear_error() {
    let port = 51050;
    // A plain socket without SO_REUSEADDR, as another program would have.
    let _squatter = plain_socket(Ipv4Addr::UNSPECIFIED, port).unwrap();
    let err = Client::start(config(vec![endpoint(2, 50, port)])).unwrap_err();
    assert!(
        matches!(
            err,
            ClientError::PortInUse {
                camera_id: 2,
                port: 51050,
                ..
            }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with(
            "camera 2: cannot bind 239.255.199.50:51050: port in use by another program ("
        ),
        "{msg}"
    );
}

#[test]
fn interface_not_on_this_host_is_a_clear_error() {
    // Documentation addresses (RFC 5737); use the first that is not ours.
    // Joining fails locally, so nothing is ever sent to it.
    let foreign = ["192.0.2.1", "198.51.100.1", "203.0.113.1"]
        .iter()
        .map(|a| a.parse::<Ipv4Addr>().unwrap())
        .find(|&a| plain_socket(a, 0).is_err())
        .expect("a documentation address that is not on this host");
    let mut cfg = config(vec![endpoint(1, 51, 51051)]);
    cfg.interface = foreign;
    let err = Client::start(cfg).unwrap_err();
    assert!(
        matches!(err, ClientError::InterfaceNotLocal { camera_id: 1, .. }),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with(&format!(
            "interface {foreign} is not an address of this host: cannot join 239.255.199.51"
        )),
        "{msg}"
    );
}

#[test]
fn non_multicast_group_is_rejected() {
    let mut ep = endpoint(1, 52, 51052);
    ep.group = LOOPBACK;
    let err = Client::start(config(vec![ep])).unwrap_err();
    assert!(matches!(
        err,
        ClientError::NotMulticast { camera_id: 1, .. }
    ));
    assert!(
        err.to_string()
            .contains("127.0.0.1 is not a multicast group")
    );
}

#[test]
fn stop_is_prompt() {
    let client = Client::start(config(vec![
        endpoint(9, 53, 51053),
        endpoint(10, 54, 51054),
    ]))
    .unwrap();
    let t = Instant::now();
    let merged = client.merged().clone();
    client.stop();
    assert!(
        t.elapsed() < Duration::from_millis(500),
        "{:?}",
        t.elapsed()
    );
    assert!(merged.recv().is_err(), "channel closed after stop");
}
