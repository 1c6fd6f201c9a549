//! A bad network between publisher and client: an in-test relay on loopback
//! drops 20 % of datagrams, delays them (so they arrive reordered, within
//! and across frames) and duplicates some. The client must only ever emit
//! complete frames made of exactly what was sent, count the incomplete ones,
//! give up on them after a bounded wait, keep its buffers within their bound,
//! and deliver every frame once the loss stops. Then the delivered-point
//! fraction under 1, 5 and 20 % random loss and under bursts, complete-only
//! against partial frames (`--nocapture` prints the table).
//!
//! Everything stays on 127.0.0.1: the publisher sends unicast to the relay,
//! the relay sends multicast with IP_MULTICAST_IF = 127.0.0.1.

use std::collections::{BTreeMap, BTreeSet};
use std::convert::Infallible;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pcs_client::wire::{
    DEFAULT_MAX_FRAMES_IN_PROGRESS, FrameEncoder, FrameHeader, V2Options, WirePoint, decode,
    encode_frame, seq_is_newer,
};
use pcs_client::{CameraEndpoint, CameraStats, Client, ClientConfig, MergedCloud};
use socket2::{Domain, Protocol, Socket, Type};

use crate::rng::Rng;

const LOOPBACK: Ipv4Addr = Ipv4Addr::LOCALHOST;
const CAM: u16 = 7;
/// Frames hold 0..MAX_POINTS points, so up to 9 datagrams.
const MAX_POINTS: u32 = 1500;
/// Frames of the parity measurement: up to 15000 points, 7500 on average
/// (the simulated match sends about 6600 a camera), about 14 datagrams of
/// version 2.
const MAX_POINTS_LARGE: u32 = 15_000;

/// Points in frame `seq` (a hash of it, so sizes vary and repeat rarely),
/// below `max`.
fn points_in(seq: u32, max: u32) -> u32 {
    (seq.wrapping_mul(2_654_435_761) >> 7) % max
}

/// The points of frame `seq`: each says which frame and index it is, so a
/// frame with a point of another frame, or garbage, is detected.
fn frame_points(seq: u32, max: u32) -> Vec<WirePoint> {
    (0..points_in(seq, max))
        .map(|i| {
            let h = seq
                .wrapping_mul(31)
                .wrapping_add(i)
                .wrapping_mul(2_246_822_519);
            WirePoint::new(seq as i16, i as i16, (seq >> 16) as i16, (h >> 17) as u16)
        })
        .collect()
}

fn header(seq: u32, max: u32) -> FrameHeader {
    let capture_time_ns = 1_700_000_000_000_000_000 + u64::from(seq.wrapping_add(1000)) * 1_000_000;
    FrameHeader {
        camera_id: CAM,
        frame_seq: seq,
        capture_time_ns,
        sent_time_ns: capture_time_ns + 500_000,
        points_in_frame: points_in(seq, max),
    }
}

/// What the relay let through: the datagram indices forwarded per frame.
#[derive(Default)]
struct Forwarded {
    indices: BTreeMap<u32, (u16, BTreeSet<u16>)>,
}

impl Forwarded {
    fn complete(&self, seq: u32) -> bool {
        self.indices
            .get(&seq)
            .is_some_and(|(count, got)| got.len() == usize::from(*count))
    }
}

struct Relay {
    addr: SocketAddrV4,
    lossy: Arc<AtomicBool>,
    pending: Arc<AtomicUsize>,
    forwarded: Arc<Mutex<Forwarded>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Relay {
    fn start(to: CameraEndpoint, seed: u64) -> Relay {
        let input = UdpSocket::bind(SocketAddrV4::new(LOOPBACK, 0)).unwrap();
        input
            .set_read_timeout(Some(Duration::from_millis(1)))
            .unwrap();
        let addr = match input.local_addr().unwrap() {
            std::net::SocketAddr::V4(a) => a,
            other => panic!("not IPv4: {other}"),
        };
        let out = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
        out.set_multicast_if_v4(&LOOPBACK).unwrap();
        out.set_multicast_loop_v4(true).unwrap();
        out.set_multicast_ttl_v4(1).unwrap();
        out.bind(&SocketAddrV4::new(LOOPBACK, 0).into()).unwrap();
        let out: UdpSocket = out.into();
        let dest = SocketAddrV4::new(to.group, to.port);

        let lossy = Arc::new(AtomicBool::new(true));
        let pending = Arc::new(AtomicUsize::new(0));
        let forwarded = Arc::new(Mutex::new(Forwarded::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, p, f, s) = (
            Arc::clone(&lossy),
            Arc::clone(&pending),
            Arc::clone(&forwarded),
            Arc::clone(&stop),
        );
        let thread = std::thread::spawn(move || {
            let mut rng = Rng(seed);
            let mut queue: Vec<(Instant, Vec<u8>)> = Vec::new();
            let mut buf = [0u8; 2048];
            while !s.load(Ordering::Relaxed) {
                if let Ok(n) = input.recv(&mut buf) {
                    let d = buf[..n].to_vec();
                    let now = Instant::now();
                    let lossy = l.load(Ordering::Relaxed);
                    // Lossy: 20 % lost, up to 30 ms late (reordered across
                    // frames). Lossless: nothing lost, reordered within a
                    // few ms. Both duplicate 10 %.
                    let max_delay_us = if lossy { 30_000 } else { 3_000 };
                    if !(lossy && rng.chance(20)) {
                        let copies = if rng.chance(10) { 2 } else { 1 };
                        for _ in 0..copies {
                            let at = now + Duration::from_micros(rng.below(max_delay_us));
                            queue.push((at, d.clone()));
                        }
                    }
                }
                let now = Instant::now();
                let (due, later): (Vec<_>, Vec<_>) = queue.drain(..).partition(|(t, _)| *t <= now);
                queue = later;
                for (_, d) in due {
                    out.send_to(&d, dest).unwrap();
                    let h = *decode(&d).unwrap().header();
                    let mut f = f.lock().unwrap();
                    let entry = f
                        .indices
                        .entry(h.frame.frame_seq)
                        .or_insert((h.datagram_count, BTreeSet::new()));
                    entry.1.insert(h.datagram_index);
                }
                p.store(queue.len(), Ordering::Relaxed);
            }
        });
        Relay {
            addr,
            lossy,
            pending,
            forwarded,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn send_frame(socket: &UdpSocket, to: SocketAddrV4, seq: u32) {
    encode_frame(
        &header(seq, MAX_POINTS),
        &frame_points(seq, MAX_POINTS),
        |d| {
            socket.send_to(d, to).unwrap();
            Ok::<(), Infallible>(())
        },
    )
    .unwrap();
}

fn camera(client: &Client) -> CameraStats {
    client.stats().cameras[&CAM].clone()
}

fn wait_for(client: &Client, what: &str, cond: impl Fn(&CameraStats) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let s = camera(client);
        if cond(&s) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {s:#?}"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The one frame of a merged cloud, checked to be exactly frame `seq`.
fn assert_exact(cloud: &MergedCloud) -> u32 {
    assert_eq!(cloud.frames.len(), 1);
    let f = &cloud.frames[0];
    assert_eq!(f.camera_id, CAM);
    let h = header(f.frame_seq, MAX_POINTS);
    assert_eq!(
        f.capture_time_ns, h.capture_time_ns,
        "frame {}",
        f.frame_seq
    );
    assert_eq!(f.sent_time_ns, h.sent_time_ns, "frame {}", f.frame_seq);
    assert!(
        f.points == frame_points(f.frame_seq, MAX_POINTS),
        "frame {} holds points it was not sent with",
        f.frame_seq
    );
    f.frame_seq
}

#[test]
fn lossy_relay_never_yields_a_corrupted_frame_and_recovers() {
    let ep = CameraEndpoint {
        camera_id: CAM,
        group: Ipv4Addr::new(239, 255, 198, 1),
        port: 52001,
    };
    let relay = Relay::start(ep, 0x9e37_79b9_7f4a_7c15);
    let client = Client::start(ClientConfig {
        interface: LOOPBACK,
        merged_queue_len: 100_000,
        // A loaded machine must not turn the camera offline between frames.
        max_age: Duration::from_secs(60),
        // Generous, so a receiver descheduled mid-frame on a loaded machine
        // does not give up on a frame whose datagrams are all on their way.
        incomplete_timeout: Duration::from_secs(1),
        max_points_in_frame: MAX_POINTS,
        // This test is about complete frames only.
        accept_partial: false,
        ..ClientConfig::new(vec![ep])
    })
    .unwrap();
    let publisher = UdpSocket::bind(SocketAddrV4::new(LOOPBACK, 0)).unwrap();

    // Memory is watched all through the lossy phase.
    let watching = Arc::new(AtomicBool::new(true));
    let client = Arc::new(client);
    let watcher = {
        let (client, watching) = (Arc::clone(&client), Arc::clone(&watching));
        std::thread::spawn(move || {
            let mut samples = 0u64;
            while watching.load(Ordering::Relaxed) {
                let s = camera(&client);
                if s.max_buffered_points > 0 {
                    assert_eq!(
                        s.max_buffered_points,
                        2 * DEFAULT_MAX_FRAMES_IN_PROGRESS as u64 * u64::from(MAX_POINTS)
                    );
                }
                assert!(s.buffered_points <= s.max_buffered_points, "{s:#?}");
                assert!(s.frames_in_progress <= DEFAULT_MAX_FRAMES_IN_PROGRESS as u64);
                samples += 1;
                std::thread::sleep(Duration::from_millis(1));
            }
            samples
        })
    };

    // Phase 1: lossy. Sequence numbers wrap through 2^32 on the way.
    let first = u32::MAX - 150;
    let lossy_frames = 400u32;
    for k in 0..lossy_frames {
        send_frame(&publisher, relay.addr, first.wrapping_add(k));
        std::thread::sleep(Duration::from_millis(1));
    }
    // Every delayed datagram out, every partial frame given up on.
    let deadline = Instant::now() + Duration::from_secs(10);
    while relay.pending.load(Ordering::Relaxed) > 0 {
        assert!(Instant::now() < deadline, "relay never drained");
        std::thread::sleep(Duration::from_millis(2));
    }
    wait_for(&client, "incomplete frames abandoned", |s| {
        s.frames_in_progress == 0 && s.max_buffered_points > 0
    });
    watching.store(false, Ordering::Relaxed);
    assert!(watcher.join().unwrap() > 0);

    let mut lossy_clouds = Vec::new();
    while let Some(c) = client.recv_timeout(Duration::from_millis(300)) {
        lossy_clouds.push(c);
    }
    let lossy_stats = camera(&client);
    let forwarded = relay.forwarded.lock().unwrap();
    let mut previous: Option<u32> = None;
    for cloud in &lossy_clouds {
        let seq = assert_exact(cloud);
        assert!(
            forwarded.complete(seq),
            "frame {seq} emitted although the relay lost some of its datagrams"
        );
        if let Some(p) = previous {
            assert!(seq_is_newer(seq, p), "frame {seq} after {p}");
        }
        previous = Some(seq);
    }
    let partial = (0..lossy_frames)
        .map(|k| first.wrapping_add(k))
        .filter(|&s| forwarded.indices.contains_key(&s) && !forwarded.complete(s))
        .count() as u64;
    drop(forwarded);
    assert!(!lossy_clouds.is_empty(), "{lossy_stats:#?}");
    assert!(
        partial > 0,
        "the relay lost nothing: the test proves nothing"
    );
    assert!(lossy_stats.incomplete_frames > 0, "{lossy_stats:#?}");
    assert!(lossy_stats.lost_packets >= lossy_stats.incomplete_frames);
    assert!(lossy_stats.duplicates > 0, "{lossy_stats:#?}");
    assert!(lossy_stats.buffered_points <= lossy_stats.max_buffered_points);
    assert_eq!(lossy_stats.frames, lossy_clouds.len() as u64);
    assert_eq!(lossy_stats.decode_errors, 0);
    assert_eq!(lossy_stats.inconsistent, 0);

    // Phase 2: the loss stops (reordering within a frame and duplicates go
    // on). One frame at a time, so the socket buffer can never overflow:
    // every frame must arrive, complete and exact.
    relay.lossy.store(false, Ordering::Relaxed);
    let then = first.wrapping_add(lossy_frames);
    for k in 0..100u32 {
        let seq = then.wrapping_add(k);
        send_frame(&publisher, relay.addr, seq);
        let cloud = client
            .recv_timeout(Duration::from_secs(10))
            .unwrap_or_else(|| panic!("frame {seq} never arrived: {:#?}", camera(&client)));
        assert_eq!(assert_exact(&cloud), seq);
    }
    let s = camera(&client);
    assert_eq!(s.frames, lossy_stats.frames + 100);
    assert_eq!(
        s.incomplete_frames, lossy_stats.incomplete_frames,
        "no frame lost once the loss stopped"
    );
    assert_eq!(s.lost_packets, lossy_stats.lost_packets);
}

/// Which datagrams a lossy link drops.
#[derive(Clone, Copy, Debug)]
enum Loss {
    /// Each datagram independently, this many per mille.
    Random { per_mille: u64 },
    /// Gilbert–Elliott: a good state losing nothing enters a bad state losing
    /// everything with `enter_per_mille`, and leaves it with
    /// `leave_per_mille` per datagram.
    Bursts {
        enter_per_mille: u64,
        leave_per_mille: u64,
    },
}

/// A seeded relay between publisher and client, in line with the sender:
/// datagrams of a frame leave in a shuffled order, some dropped by `loss`.
struct InlineRelay {
    out: UdpSocket,
    dest: SocketAddrV4,
    rng: Rng,
    loss: Loss,
    in_burst: bool,
    sent_datagrams: u64,
    dropped_datagrams: u64,
    sent_bytes: u64,
    wire: Wire,
    encoder: FrameEncoder,
}

/// What the publisher sends.
#[derive(Clone, Copy, Debug)]
struct Wire {
    /// 1 or 2 (compact: fewer, fuller datagrams).
    version: u8,
    /// Version 2: a parity datagram per this many data datagrams; 0: none.
    parity: u16,
    /// Frames hold fewer points than this.
    max_points: u32,
}

impl Wire {
    const fn v(version: u8) -> Wire {
        Wire {
            version,
            parity: 0,
            max_points: MAX_POINTS,
        }
    }
}

impl InlineRelay {
    fn new(to: CameraEndpoint, loss: Loss, seed: u64, wire: Wire) -> Self {
        let out = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
        out.set_multicast_if_v4(&LOOPBACK).unwrap();
        out.set_multicast_loop_v4(true).unwrap();
        out.set_multicast_ttl_v4(1).unwrap();
        out.bind(&SocketAddrV4::new(LOOPBACK, 0).into()).unwrap();
        InlineRelay {
            out: out.into(),
            dest: SocketAddrV4::new(to.group, to.port),
            rng: Rng(seed),
            loss,
            in_burst: false,
            sent_datagrams: 0,
            dropped_datagrams: 0,
            sent_bytes: 0,
            wire,
            encoder: match wire.version {
                1 => FrameEncoder::new(),
                _ => FrameEncoder::v2(V2Options {
                    parity: wire.parity,
                    ..V2Options::default()
                }),
            },
        }
    }

    fn drops(&mut self) -> bool {
        match self.loss {
            Loss::Random { per_mille } => self.rng.below(1000) < per_mille,
            Loss::Bursts {
                enter_per_mille,
                leave_per_mille,
            } => {
                let p = if self.in_burst {
                    1000 - leave_per_mille
                } else {
                    enter_per_mille
                };
                self.in_burst = self.rng.below(1000) < p;
                self.in_burst
            }
        }
    }

    fn relay_frame(&mut self, seq: u32) {
        let mut datagrams = Vec::new();
        self.encoder
            .encode(
                &header(seq, self.wire.max_points),
                &frame_points(seq, self.wire.max_points),
                |d| {
                    datagrams.push(d.to_vec());
                    Ok::<(), Infallible>(())
                },
            )
            .unwrap();
        for i in (1..datagrams.len()).rev() {
            let j = self.rng.below(i as u64 + 1) as usize;
            datagrams.swap(i, j);
        }
        for d in datagrams {
            self.sent_datagrams += 1;
            self.sent_bytes += d.len() as u64;
            if self.drops() {
                self.dropped_datagrams += 1;
            } else {
                self.out.send_to(&d, self.dest).unwrap();
            }
        }
    }
}

/// What one run of [`delivered_fraction`] measured.
struct Delivery {
    loss_fraction: f64,
    points_fraction: f64,
    frames: u64,
    partial_frames: u64,
    /// UDP payload bytes sent per point sent.
    bytes_per_point: f64,
    stats: CameraStats,
}

/// Sends `frames` frames through an [`InlineRelay`] and returns the fraction
/// of the sent points the client delivered. Every delivered frame is checked
/// to hold only points it was sent with, in order, and no frame twice.
fn delivered_fraction(
    port: u16,
    loss: Loss,
    seed: u64,
    accept_partial: bool,
    wire: Wire,
) -> Delivery {
    let ep = CameraEndpoint {
        camera_id: CAM,
        group: Ipv4Addr::new(239, 255, 198, 2),
        port,
    };
    let client = Client::start(ClientConfig {
        interface: LOOPBACK,
        merged_queue_len: 100_000,
        max_age: Duration::from_secs(60),
        max_points_in_frame: wire.max_points,
        accept_partial,
        ..ClientConfig::new(vec![ep])
    })
    .unwrap();
    let mut relay = InlineRelay::new(ep, loss, seed, wire);
    let frames = 400u32;
    let mut sent_points = 0u64;
    for seq in 1..=frames {
        relay.relay_frame(seq);
        sent_points += u64::from(points_in(seq, wire.max_points));
        // A frame every 2 ms (4 for large frames): no socket buffer
        // overflows on loopback, so the relay's drops are the only losses.
        let gap_ms = if wire.max_points > MAX_POINTS { 4 } else { 2 };
        std::thread::sleep(Duration::from_millis(gap_ms));
    }
    // The last frames go out partially at the incomplete timeout.
    std::thread::sleep(Duration::from_millis(300));
    let mut delivered_points = 0u64;
    let (mut delivered, mut partial) = (0u64, 0u64);
    let mut previous: Option<u32> = None;
    while let Some(cloud) = client.recv_timeout(Duration::from_millis(300)) {
        let f = &cloud.frames[0];
        let sent = frame_points(f.frame_seq, wire.max_points);
        assert_eq!(f.points_in_frame as usize, sent.len());
        assert_eq!(f.is_partial(), f.points.len() < sent.len());
        assert!(!f.is_partial() || accept_partial, "frame {}", f.frame_seq);
        // Each point names its index in the frame (y): it must be the
        // point sent there, and indices only go up.
        let mut next_index = 0usize;
        for p in &f.points {
            let i = usize::try_from(p.y_mm).unwrap();
            assert!(
                i >= next_index,
                "frame {}: point {i} out of order",
                f.frame_seq
            );
            assert_eq!(Some(p), sent.get(i), "frame {}: point {i}", f.frame_seq);
            next_index = i + 1;
        }
        if let Some(prev) = previous {
            assert!(
                seq_is_newer(f.frame_seq, prev),
                "frame {} after {prev}",
                f.frame_seq
            );
        }
        previous = Some(f.frame_seq);
        delivered += 1;
        partial += u64::from(f.is_partial());
        delivered_points += f.points.len() as u64;
    }
    let stats = camera(&client);
    assert_eq!(stats.frames, delivered, "{stats:#?}");
    assert_eq!(stats.partial_frames, partial, "{stats:#?}");
    Delivery {
        loss_fraction: relay.dropped_datagrams as f64 / relay.sent_datagrams as f64,
        points_fraction: delivered_points as f64 / sent_points as f64,
        frames: delivered,
        partial_frames: partial,
        bytes_per_point: relay.sent_bytes as f64 / sent_points as f64,
        stats,
    }
}

/// The loss models measured: 1, 5 and 20 % random, and bursts.
const LOSS_CASES: [(&str, Loss); 4] = [
    ("1 % random", Loss::Random { per_mille: 10 }),
    ("5 % random", Loss::Random { per_mille: 50 }),
    ("20 % random", Loss::Random { per_mille: 200 }),
    // Bursts of 5 datagrams on average, about 5 % of all lost.
    (
        "bursts",
        Loss::Bursts {
            enter_per_mille: 10,
            leave_per_mille: 200,
        },
    ),
];

#[test]
fn partial_frames_deliver_most_points_under_loss() {
    let cases = LOSS_CASES;
    println!(
        "{:<3} {:<12} {:>6} | {:>22} | {:>30}",
        "v", "loss", "lost", "complete only: points", "partial frames: points (partial)"
    );
    // Version 2 sends a frame in about a third as many datagrams, each
    // holding about three times the points (the same seeds, another
    // datagram count: not the same datagrams lost).
    let runs = [1u8, 2]
        .into_iter()
        .flat_map(|v| cases.into_iter().enumerate().map(move |(k, c)| (v, k, c)));
    for (version, k, (name, loss)) in runs {
        let port = 52010 + 20 * u16::from(version - 1) + 2 * k as u16;
        // The same seed: both modes see the same datagrams lost.
        let seed = 0x2545_f491_4f6c_dd1d ^ k as u64;
        let complete = delivered_fraction(port, loss, seed, false, Wire::v(version));
        let partial = delivered_fraction(port + 1, loss, seed, true, Wire::v(version));
        println!(
            "v{version}  {name:<12} {:>5.1}% | {:>8.1}% ({:>3} frames) | {:>8.1}% ({:>3} frames, {:>3} partial) \
             client says {:.3}",
            100.0 * partial.loss_fraction,
            100.0 * complete.points_fraction,
            complete.frames,
            100.0 * partial.points_fraction,
            partial.frames,
            partial.partial_frames,
            partial.stats.delivered_points_fraction,
        );
        assert_eq!(complete.partial_frames, 0);
        assert!(
            partial.points_fraction > complete.points_fraction,
            "{name}: partial frames deliver no more points"
        );
        if name == "5 % random" {
            assert!(
                partial.points_fraction >= 0.90,
                "5 % loss: only {:.3} of the points delivered; {:#?}",
                partial.points_fraction,
                partial.stats
            );
            assert!(partial.partial_frames > 0);
        }
        // The client's own figure, over the frames it saw, is at least the
        // fraction of all points sent (frames lost whole count only there).
        assert!(partial.stats.delivered_points_fraction >= partial.points_fraction - 1e-9);
    }
}

/// Version 2 with partial frames, frames of the simulated match's size,
/// without parity and with a parity datagram per 4 and per 8 data
/// datagrams: the fraction of sent points delivered and the bytes sent a
/// point. Every delivered frame is checked point for point as above, so a
/// wrong repair fails the test.
#[test]
fn parity_repairs_single_losses_under_random_loss() {
    println!(
        "{:<12} {:>7} | {:>6} {:>9} {:>9} {:>8}",
        "loss", "parity", "lost", "points", "repaired", "B/point"
    );
    for (k, (name, loss)) in LOSS_CASES.into_iter().enumerate() {
        let seed = 0x2545_f491_4f6c_dd1d ^ k as u64;
        let mut plain_fraction = 0.0;
        for (j, parity) in [0u16, 4, 8].into_iter().enumerate() {
            let port = 52060 + 4 * k as u16 + j as u16;
            let wire = Wire {
                version: 2,
                parity,
                max_points: MAX_POINTS_LARGE,
            };
            let d = delivered_fraction(port, loss, seed, true, wire);
            println!(
                "{name:<12} {:>7} | {:>5.1}% {:>8.1}% {:>9} {:>8.2}",
                if parity == 0 {
                    "none".to_string()
                } else {
                    format!("k = {parity}")
                },
                100.0 * d.loss_fraction,
                100.0 * d.points_fraction,
                d.stats.repaired,
                d.bytes_per_point,
            );
            if parity == 0 {
                plain_fraction = d.points_fraction;
                assert_eq!(d.stats.repaired, 0);
            } else {
                assert!(d.stats.parity_datagrams > 0, "{:#?}", d.stats);
                if name != "bursts" {
                    // Random single losses are what parity repairs.
                    assert!(d.stats.repaired > 0, "{name}: {:#?}", d.stats);
                    assert!(
                        d.points_fraction > plain_fraction,
                        "{name}, k = {parity}: {:.3} <= {plain_fraction:.3} without parity",
                        d.points_fraction
                    );
                }
            }
        }
    }
}
