//! Hostile and foreign datagrams on a camera's group and port, mixed into a
//! real stream (between the datagrams of its frames): random bytes,
//! truncated headers, wrong magic or version, absurd counts and indices,
//! points claimed beyond the datagram, another camera's frames, replays of
//! old frames, a forged datagram of the frame in progress, a duplicate. The
//! real stream must go on unaffected (every frame complete and exact) and
//! each kind must be counted under its own counter.
//!
//! Sending is in lock-step with the client (each frame waits until every
//! datagram sent so far was seen), so no datagram is lost to a full socket
//! buffer and every count is exact. Loopback only.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::time::{Duration, Instant};

use pcs_client::wire::{
    DecodeErrorKind, FrameEncoder, FrameHeader, HEADER_LEN, MAX_DATAGRAM_LEN,
    MAX_POINTS_PER_DATAGRAM, MAX_POINTS_PER_FRAME, V2Options, WirePoint, decode, encode_frame,
};
use pcs_client::{CameraEndpoint, CameraStats, Client, ClientConfig};
use socket2::{Domain, Protocol, Socket, Type};

use crate::rng::Rng;

const LOOPBACK: Ipv4Addr = Ipv4Addr::LOCALHOST;
const CAM: u16 = 8;
const FOREIGN_CAM: u16 = 99;
const BASE_NS: u64 = 1_700_000_000_000_000_000;
const FIRST_SEQ: u32 = 10_000;
const FRAMES: u32 = 40;

fn header(camera_id: u16, seq: u32, n: u32) -> FrameHeader {
    let capture_time_ns = BASE_NS + u64::from(seq) * 1_000_000;
    FrameHeader {
        camera_id,
        frame_seq: seq,
        capture_time_ns,
        sent_time_ns: capture_time_ns + 300_000,
        points_in_frame: n,
    }
}

/// Real frames have 2 to 4 datagrams, so hostile ones can go between.
fn points_in(seq: u32) -> u32 {
    200 + seq * 37 % 500
}

fn points(seq: u32, n: u32) -> Vec<WirePoint> {
    (0..n)
        .map(|i| {
            WirePoint::new(
                seq as i16,
                i as i16,
                (i * 7 % 1000) as i16,
                (seq ^ i) as u16 & 0x7fff,
            )
        })
        .collect()
}

fn datagrams(h: &FrameHeader, pts: &[WirePoint]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    encode_frame(h, pts, |d| {
        out.push(d.to_vec());
        Ok::<(), Infallible>(())
    })
    .unwrap();
    out
}

fn real_datagrams(seq: u32) -> Vec<Vec<u8>> {
    let n = points_in(seq);
    datagrams(&header(CAM, seq, n), &points(seq, n))
}

fn set_u16(d: &mut [u8], at: usize, v: u16) {
    d[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

fn set_u32(d: &mut [u8], at: usize, v: u32) {
    d[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// A header-only datagram of camera CAM with the given counts, padded with
/// `points` points of bytes.
fn forged(
    points_in_frame: u32,
    first: u32,
    index: u16,
    count: u16,
    n: u16,
    points: usize,
) -> Vec<u8> {
    let mut d = real_datagrams(FIRST_SEQ)[0][..HEADER_LEN].to_vec();
    set_u32(&mut d, 24, 1); // a frame_seq no real frame has
    set_u32(&mut d, 28, points_in_frame);
    set_u32(&mut d, 32, first);
    set_u16(&mut d, 36, index);
    set_u16(&mut d, 38, count);
    set_u16(&mut d, 40, n);
    d.resize(HEADER_LEN + points * 8, 0x5a);
    d
}

#[derive(Default)]
struct Expected {
    decode: BTreeMap<String, u64>,
    foreign_camera: u64,
    too_large: u64,
    stale: u64,
    inconsistent: u64,
    duplicates: u64,
}

impl Expected {
    fn decode_error(&mut self, kind: DecodeErrorKind) {
        *self.decode.entry(kind.name().to_string()).or_default() += 1;
    }
}

/// Version-2 datagrams of a frame of `n` points of camera CAM, at a
/// sequence number no real frame has.
fn v2_datagrams(n: u32) -> Vec<Vec<u8>> {
    let pts: Vec<WirePoint> = (0..n as i16)
        .map(|i| WirePoint::new(i * 7, 100 - i * 3, 50 + i % 5, 0x1234 + (i % 3) as u16))
        .collect();
    let mut out = Vec::new();
    FrameEncoder::v2(V2Options::default())
        .encode(&header(CAM, 1, n), &pts, |d| {
            out.push(d.to_vec());
            Ok::<(), Infallible>(())
        })
        .unwrap();
    out
}

/// One forgery per version-2 rule that needs no key (tags are tested
/// where a key is held: tests/tests/wire_v2.rs, pcs-wire's v2 tests).
fn hostile_v2(bad: &mut impl FnMut(Vec<u8>, DecodeErrorKind)) {
    let one = v2_datagrams(40).remove(0);
    let mut d = one.clone();
    d.resize(MAX_DATAGRAM_LEN + 1, 0);
    bad(d, DecodeErrorKind::TooLong);
    // Datagram 0 of 2 carrying all 40 points leaves none for datagram 1.
    let mut d = one.clone();
    set_u16(&mut d, 12, 2);
    bad(d, DecodeErrorKind::TooManyDatagrams);
    // Datagram 1 of 2, no point, of a frame of 40.
    let mut d = one[..44].to_vec();
    set_u16(&mut d, 10, 1);
    set_u16(&mut d, 12, 2);
    set_u16(&mut d, 14, 0);
    set_u32(&mut d, 40, 1);
    bad(d, DecodeErrorKind::EmptyDatagram);
    // Not even the first point and the parameters.
    bad(one[..44 + 10].to_vec(), DecodeErrorKind::TruncatedPoints);
    // The codes replaced by zeros: a run longer than any code.
    let mut d = one.clone();
    d[44 + 11..].fill(0);
    bad(d, DecodeErrorKind::BadCode);
    let mut d = one.clone();
    d.push(0);
    bad(d, DecodeErrorKind::TrailingBytes);
    // A set bit after the last code, in some datagram whose codes do not
    // end on a byte boundary.
    let padded = (1..60)
        .map(|n| {
            let mut d = v2_datagrams(n).remove(0);
            *d.last_mut().unwrap() |= 0x80;
            d
        })
        .find(|d| decode(d).is_err_and(|e| e.kind() == DecodeErrorKind::BadPadding))
        .expect("a datagram with padding bits");
    bad(padded, DecodeErrorKind::BadPadding);
    // A parity datagram (docs/PROTOCOL.md section 25) covering no datagram.
    let mut parity = Vec::new();
    pcs_client::wire::encode_parity(&[&one], None, &mut parity);
    parity[14..16].copy_from_slice(&0u16.to_le_bytes());
    bad(parity, DecodeErrorKind::BadGroup);
}

/// The hostile datagrams injected after the first datagram of real frame
/// `seq`, each with the counter it must land in.
fn hostile(seq: u32, rng: &mut Rng, expected: &mut Expected) -> Vec<Vec<u8>> {
    let real = real_datagrams(seq);
    let mut out = Vec::new();
    let mut bad = |d: Vec<u8>, kind: DecodeErrorKind, expected: &mut Expected| {
        let err = if pcs_client::wire::is_parity(&d) {
            pcs_client::wire::decode_parity(&d, None).unwrap_err()
        } else {
            decode(&d).unwrap_err()
        };
        assert_eq!(err.kind(), kind, "test forges {kind:?}");
        expected.decode_error(kind);
        out.push(d);
    };

    // Random bytes; their kind is whichever rule they break first.
    for _ in 0..2 {
        let len = (rng.next() % 1500) as usize;
        let d: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
        let kind = decode(&d)
            .expect_err("random bytes are not a datagram")
            .kind();
        bad(d, kind, expected);
    }
    bad(real[1][..20].to_vec(), DecodeErrorKind::TooShort, expected);
    bad(real[1][..3].to_vec(), DecodeErrorKind::TooShort, expected);
    let mut d = real[1].clone();
    d[..4].copy_from_slice(b"XCSD");
    bad(d, DecodeErrorKind::BadMagic, expected);
    // Version 3 does not exist (2 does: its own rules apply).
    let mut d = real[1].clone();
    d[4] = 3;
    bad(d, DecodeErrorKind::UnsupportedVersion, expected);
    bad(
        forged(400, 0, 0, 0, 178, 178),
        DecodeErrorKind::ZeroDatagramCount,
        expected,
    );
    bad(
        forged(400, 0, 60_000, 3, 178, 178),
        DecodeErrorKind::BadIndex,
        expected,
    );
    bad(
        forged(400, 0, 0, 3, u16::MAX, 178),
        DecodeErrorKind::TooManyPoints,
        expected,
    );
    // Points claimed beyond the datagram: 178 announced, 40 present.
    bad(
        forged(400, 0, 0, 3, 178, 40),
        DecodeErrorKind::LengthMismatch,
        expected,
    );
    bad(
        forged(400, 7, 0, 3, 178, 178),
        DecodeErrorKind::BadFirstPoint,
        expected,
    );
    bad(
        forged(100, 0, 0, 1, 150, 150),
        DecodeErrorKind::PointsBeyondFrame,
        expected,
    );
    bad(
        forged(100, 0, 0, 5, 100, 100),
        DecodeErrorKind::BadDatagramCount,
        expected,
    );
    bad(
        forged(400, 0, 0, 3, 100, 100),
        DecodeErrorKind::BadPointCount,
        expected,
    );

    hostile_v2(&mut |d, kind| bad(d, kind, expected));

    // Valid datagrams the receiver must still refuse.
    let foreign = datagrams(&header(FOREIGN_CAM, seq, 300), &points(seq, 300));
    expected.foreign_camera += foreign.len() as u64;
    out.extend(foreign);
    let per = MAX_POINTS_PER_DATAGRAM as u32;
    let huge = forged(
        MAX_POINTS_PER_FRAME,
        0,
        0,
        u16::MAX,
        per as u16,
        per as usize,
    );
    assert!(decode(&huge).is_ok());
    expected.too_large += 1;
    out.push(huge);
    if seq > FIRST_SEQ {
        // Replays: the frame just emitted, and a frame of long ago.
        let recent = real_datagrams(seq - 1);
        let old_seq = seq - FIRST_SEQ + 100;
        let old = datagrams(&header(CAM, old_seq, 300), &points(old_seq, 300));
        expected.stale += (recent.len() + old.len()) as u64;
        out.extend(recent);
        out.extend(old);
    }
    // The frame in progress: its first datagram again, and a forgery of its
    // second with another capture time.
    expected.duplicates += 1;
    out.push(real[0].clone());
    let mut d = real[1].clone();
    d[8] ^= 1;
    expected.inconsistent += 1;
    out.push(d);
    out
}

fn camera(client: &Client) -> CameraStats {
    client.stats().cameras[&CAM].clone()
}

#[test]
fn hostile_datagrams_are_counted_by_kind_and_the_real_stream_is_untouched() {
    let ep = CameraEndpoint {
        camera_id: CAM,
        group: Ipv4Addr::new(239, 255, 198, 2),
        port: 52002,
    };
    let client = Client::start(ClientConfig {
        interface: LOOPBACK,
        merged_queue_len: 1000,
        max_age: Duration::from_secs(60),
        // No frame of the real stream may time out on a loaded machine.
        incomplete_timeout: Duration::from_secs(5),
        ..ClientConfig::new(vec![ep])
    })
    .unwrap();
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
    s.set_multicast_if_v4(&LOOPBACK).unwrap();
    s.set_multicast_loop_v4(true).unwrap();
    s.set_multicast_ttl_v4(1).unwrap();
    s.bind(&SocketAddrV4::new(LOOPBACK, 0).into()).unwrap();
    let sender: UdpSocket = s.into();
    let to = SocketAddrV4::new(ep.group, ep.port);

    let mut rng = Rng(0x0123_4567_89ab_cdef);
    let mut expected = Expected::default();
    let mut sent = 0u64;
    for seq in FIRST_SEQ..FIRST_SEQ + FRAMES {
        let real = real_datagrams(seq);
        let mut burst = vec![real[0].clone()];
        burst.extend(hostile(seq, &mut rng, &mut expected));
        burst.extend(real[1..].iter().cloned());
        for d in &burst {
            sender.send_to(d, to).unwrap();
        }
        sent += burst.len() as u64;
        let cloud = client
            .recv_timeout(Duration::from_secs(10))
            .unwrap_or_else(|| panic!("frame {seq} never arrived: {:#?}", camera(&client)));
        let f = &cloud.frames[0];
        assert_eq!((f.camera_id, f.frame_seq), (CAM, seq));
        let h = header(CAM, seq, points_in(seq));
        assert_eq!(f.capture_time_ns, h.capture_time_ns);
        assert!(
            f.points == points(seq, points_in(seq)),
            "frame {seq} corrupted"
        );
        // Lock-step: the client has seen the whole burst before the next.
        let deadline = Instant::now() + Duration::from_secs(10);
        while camera(&client).datagrams < sent {
            assert!(Instant::now() < deadline, "{:#?}", camera(&client));
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    assert!(client.recv_timeout(Duration::from_millis(100)).is_none());

    let s = camera(&client);
    assert_eq!(s.datagrams, sent);
    assert_eq!(s.frames, u64::from(FRAMES));
    assert_eq!(s.incomplete_frames, 0, "{s:#?}");
    assert_eq!(s.lost_packets, 0);
    assert_eq!(s.missed_frames, 0);
    assert_eq!(s.stream_restarts, 0, "a replay must not pass for a restart");
    assert_eq!(s.decode_errors_by_kind, expected.decode);
    assert_eq!(s.decode_errors, expected.decode.values().sum::<u64>());
    // Tags are checked only by a client with a key.
    let keyed = [DecodeErrorKind::MissingTag, DecodeErrorKind::BadTag];
    for kind in DecodeErrorKind::ALL
        .into_iter()
        .filter(|k| !keyed.contains(k))
    {
        assert!(
            expected.decode.contains_key(kind.name()),
            "{} not exercised",
            kind.name()
        );
    }
    assert_eq!(s.foreign_camera, expected.foreign_camera);
    assert_eq!(s.too_large, expected.too_large);
    assert_eq!(s.stale, expected.stale);
    assert_eq!(s.inconsistent, expected.inconsistent);
    assert_eq!(s.duplicates, expected.duplicates);
    // An absurd point count allocated nothing: only real frames' buffers.
    let largest = (FIRST_SEQ..FIRST_SEQ + FRAMES)
        .map(points_in)
        .max()
        .unwrap();
    assert!(s.buffered_points <= 2 * 4 * u64::from(largest), "{s:#?}");
    assert!(s.buffered_points <= s.max_buffered_points);
}
