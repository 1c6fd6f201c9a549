//! Version 2: the encoder, one crafted datagram per validation rule, the
//! worked example of docs/PROTOCOL.md byte for byte, and the reassembler
//! with field ids and keys.

use std::convert::Infallible;
use std::time::{Duration, Instant};

use crate::compact::{BLOCK_PREFIX_LEN, BitWriter};
use crate::v2::off;
use crate::*;

pub(crate) fn header(points: usize) -> FrameHeader {
    FrameHeader {
        camera_id: 3,
        frame_seq: 0xdead_beef,
        capture_time_ns: 1_700_000_000_000_000_000,
        sent_time_ns: 1_700_000_000_002_000_000,
        points_in_frame: points as u32,
    }
}

/// Points along image rows: neighbours a few millimetres apart, a jump
/// between rows, colour mostly constant, as transform sends them.
pub(crate) fn smooth_points(n: usize, salt: i16) -> Vec<WirePoint> {
    (0..n)
        .map(|i| {
            let (row, col) = ((i / 100) as i16, (i % 100) as i16);
            WirePoint::new(
                -2000 + col * 17 + salt,
                1000 + row * 15 - col / 3,
                300 + (col * 7) % 23 - row,
                pack_rgb555(200, 40 + (row as u8 % 4) * 8, 30),
            )
        })
        .collect()
}

/// Points far apart in every coordinate and colour: the worst case.
pub(crate) fn wild_points(n: usize) -> Vec<WirePoint> {
    let mut x = 0x1234_5678u32;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            let h = (x >> 16) as u16;
            WirePoint::new(
                (x as u16) as i16,
                h as i16,
                (x.rotate_left(7) as u16) as i16,
                (x >> 9) as u16 & 0x7fff,
            )
        })
        .collect()
}

fn extremes(n: usize) -> Vec<WirePoint> {
    (0..n)
        .map(|i| {
            let v = if i % 2 == 0 { i16::MIN } else { i16::MAX };
            WirePoint::new(
                v,
                -v.saturating_add(1),
                v,
                if i % 2 == 0 { 0 } else { 0x7fff },
            )
        })
        .collect()
}

fn encoder(field_id: u16, key: Option<&AuthKey>) -> FrameEncoder {
    FrameEncoder::v2(V2Options {
        field_id,
        key: key.cloned(),
        ..V2Options::default()
    })
}

pub(crate) fn encode_v2(
    h: &FrameHeader,
    pts: &[WirePoint],
    enc: &mut FrameEncoder,
) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let n = enc
        .encode(h, pts, |d| {
            out.push(d.to_vec());
            Ok::<(), Infallible>(())
        })
        .unwrap();
    assert_eq!(n, out.len());
    out
}

pub(crate) fn key() -> AuthKey {
    AuthKey::new(b"pcs test key 0123456789").unwrap()
}

/// Decodes every datagram alone and returns the frame's points.
fn decode_all(dgrams: &[Vec<u8>], key: Option<&AuthKey>) -> Vec<WirePoint> {
    let mut points = Vec::new();
    let mut next_first = 0u32;
    for (i, d) in dgrams.iter().enumerate() {
        assert!(d.len() <= MAX_DATAGRAM_LEN, "{} bytes", d.len());
        let dg = decode_with(d, key).unwrap();
        let h = dg.header();
        assert_eq!(h.version, 2);
        assert_eq!(usize::from(h.datagram_index), i);
        assert_eq!(usize::from(h.datagram_count), dgrams.len());
        assert_eq!(h.first_point, next_first);
        assert_eq!(dg.points().len(), dg.len());
        assert_eq!(dg.is_authenticated(), key.is_some());
        let mut one_pass = Vec::new();
        assert_eq!(decode_into(d, key, &mut one_pass).unwrap(), *h);
        assert_eq!(one_pass, dg.points().collect::<Vec<_>>());
        next_first += u32::from(h.points_in_datagram);
        points.extend(dg.points());
    }
    points
}

#[test]
fn every_datagram_decodes_alone_to_the_points_sent() {
    let mut enc = encoder(9, None);
    for pts in [
        vec![],
        smooth_points(1, 0),
        smooth_points(2, 0),
        smooth_points(7000, 3),
        wild_points(3000),
        extremes(1000),
    ] {
        let h = header(pts.len());
        let dgrams = encode_v2(&h, &pts, &mut enc);
        assert_eq!(decode_all(&dgrams, None), pts, "{} points", pts.len());
        for d in &dgrams {
            assert_eq!(decode(d).unwrap().header().frame, h);
            assert_eq!(decode(d).unwrap().header().field_id, 9);
        }
        // Every datagram but the last is full: the next point did not fit.
        for d in dgrams.iter().rev().skip(1) {
            assert!(d.len() > MAX_DATAGRAM_LEN - 40, "{} bytes", d.len());
        }
    }
}

#[test]
fn smooth_points_take_far_fewer_bytes_than_version_1() {
    let pts = smooth_points(7000, 0);
    let dgrams = encode_v2(&header(7000), &pts, &mut encoder(0, None));
    let bytes: usize = dgrams.iter().map(Vec::len).sum();
    let per_point = bytes as f64 / 7000.0;
    assert!(per_point < 3.5, "{per_point:.2} bytes per point");
}

#[test]
fn an_empty_frame_is_one_header_only_datagram() {
    let dgrams = encode_v2(&header(0), &[], &mut encoder(0, None));
    assert_eq!(dgrams.len(), 1);
    assert_eq!(dgrams[0].len(), HEADER_LEN_V2);
    let tagged = encode_v2(&header(0), &[], &mut encoder(0, Some(&key())));
    assert_eq!(tagged[0].len(), HEADER_LEN_V2 + TAG_LEN);
    assert!(decode_with(&tagged[0], Some(&key())).unwrap().is_empty());
}

#[test]
fn tagged_datagrams_decode_with_the_key_and_without_one() {
    let pts = smooth_points(1200, 5);
    let dgrams = encode_v2(&header(1200), &pts, &mut encoder(1, Some(&key())));
    assert_eq!(decode_all(&dgrams, Some(&key())), pts);
    // A receiver without a key cannot check the tag and takes the points.
    assert_eq!(decode_all(&dgrams, None), pts);
    for d in &dgrams {
        assert_eq!(d[off::FLAGS] & FLAG_TAGGED, FLAG_TAGGED);
    }
}

#[test]
fn the_encoder_says_its_version_and_rejects_what_v1_rejects() {
    let mut enc = encoder(4, None);
    assert_eq!(enc.version(), 2);
    assert_eq!(enc.v2_options().unwrap().field_id, 4);
    assert_eq!(FrameEncoder::new().version(), 1);
    let pts = smooth_points(10, 0);
    let err = enc
        .encode(&header(9), &pts, |_| Ok::<(), Infallible>(()))
        .unwrap_err();
    assert!(matches!(
        err,
        EncodeError::PointCountMismatch {
            header: 9,
            points: 10
        }
    ));
    let pts = smooth_points(3000, 0);
    let mut calls = 0;
    let err = enc
        .encode(&header(3000), &pts, |_| {
            calls += 1;
            if calls == 2 { Err("boom") } else { Ok(()) }
        })
        .unwrap_err();
    assert!(matches!(err, EncodeError::Emit("boom")));
    assert_eq!(calls, 2);
}

// ---- the worked example of docs/PROTOCOL.md ----

pub(crate) fn hex(s: &str) -> Vec<u8> {
    let s: String = s.split_whitespace().collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

pub(crate) fn example() -> (FrameHeader, [WirePoint; 3]) {
    let h = FrameHeader {
        camera_id: 1,
        frame_seq: 42,
        capture_time_ns: 1_700_000_000_000_000_000,
        sent_time_ns: 1_700_000_000_005_000_000,
        points_in_frame: 3,
    };
    let pts = [
        WirePoint::new(1500, -750, 120, pack_rgb555(255, 128, 0)),
        WirePoint::new(-4500, 3000, 0, pack_rgb555(0, 0, 255)),
        WirePoint::new(-4490, 3004, 2, pack_rgb555(0, 0, 255)),
    ];
    (h, pts)
}

pub(crate) const EXAMPLE_HEADER: &str = "\
    50435344 02 00 0100 0700 0000 0100 0300 \
    00002a36fe9c9717 404b7636fe9c9717 \
    2a000000 03000000 00000000";
pub(crate) const EXAMPLE_BLOCK: &str = "\
    dc05 12fd 7800 007e \
    45 23 14 \
    00 ff 1d 40 ae 86 f7 f5 9d c6 04";
const EXAMPLE_TAG: &str = "9db6d2d3 f8f3382a 62a49d30 4582ae52";

/// The worked example in docs/PROTOCOL.md section 22, byte for byte.
#[test]
fn worked_example_v2_matches_protocol_doc() {
    let (h, pts) = example();
    let dgrams = encode_v2(&h, &pts, &mut encoder(7, None));
    assert_eq!(dgrams.len(), 1);
    let expected = hex(&format!("{EXAMPLE_HEADER} {EXAMPLE_BLOCK}"));
    assert_eq!(dgrams[0], expected, "{:02x?}", &dgrams[0][HEADER_LEN_V2..]);
    let dg = decode(&expected).unwrap();
    assert_eq!(dg.header().frame, h);
    assert_eq!(dg.header().field_id, 7);
    assert_eq!(dg.points().collect::<Vec<_>>(), pts);
}

/// The same datagram tagged with the key of docs/PROTOCOL.md's example.
#[test]
fn worked_example_v2_tag_matches_protocol_doc() {
    let (h, pts) = example();
    let key = AuthKey::new(b"field-A shared key").unwrap();
    let dgrams = encode_v2(&h, &pts, &mut encoder(7, Some(&key)));
    let mut expected = hex(&format!("{EXAMPLE_HEADER} {EXAMPLE_BLOCK}"));
    expected[off::FLAGS] = FLAG_TAGGED;
    expected.extend(hex(EXAMPLE_TAG));
    assert_eq!(
        dgrams[0],
        expected,
        "{:02x?}",
        &dgrams[0][dgrams[0].len() - 16..]
    );
    assert!(
        decode_with(&expected, Some(&key))
            .unwrap()
            .is_authenticated()
    );
}

// ---- one crafted bad datagram per validation rule ----

/// A valid tagless datagram of `n` points starting at `first` of a frame of
/// `pif` points, index `index` of `count`, with the given codes after its
/// first point.
struct Craft {
    index: u16,
    count: u16,
    first: u32,
    pif: u32,
    n: u16,
    /// (value, k) per code, with the parameters `ks`.
    codes: Vec<u32>,
    ks: [u8; 6],
    extra: Vec<u8>,
    pad: u8,
}

impl Craft {
    fn two_points() -> Craft {
        Craft {
            index: 0,
            count: 1,
            first: 0,
            pif: 2,
            n: 2,
            codes: vec![4, 5, 6, 1, 0, 2],
            ks: [2, 2, 2, 0, 0, 0],
            extra: Vec::new(),
            pad: 0,
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let mut d = vec![0u8; HEADER_LEN_V2];
        d[..4].copy_from_slice(b"PCSD");
        d[4] = 2;
        d[off::CAMERA_ID..off::CAMERA_ID + 2].copy_from_slice(&3u16.to_le_bytes());
        d[off::DATAGRAM_INDEX..off::DATAGRAM_INDEX + 2].copy_from_slice(&self.index.to_le_bytes());
        d[off::DATAGRAM_COUNT..off::DATAGRAM_COUNT + 2].copy_from_slice(&self.count.to_le_bytes());
        d[off::POINTS_IN_DATAGRAM..off::POINTS_IN_DATAGRAM + 2]
            .copy_from_slice(&self.n.to_le_bytes());
        d[off::POINTS_IN_FRAME..off::POINTS_IN_FRAME + 4].copy_from_slice(&self.pif.to_le_bytes());
        d[off::FIRST_POINT..off::FIRST_POINT + 4].copy_from_slice(&self.first.to_le_bytes());
        if self.n > 0 {
            d.extend_from_slice(&WirePoint::new(10, 20, 30, 0x1234).to_le_bytes());
            let k = self.ks;
            d.extend_from_slice(&[k[0] | k[1] << 4, k[2] | k[3] << 4, k[4] | k[5] << 4]);
            let mut stream = [0u8; 256];
            let mut w = BitWriter::new(&mut stream);
            for point in self.codes.chunks(6) {
                for (i, &v) in point.iter().enumerate() {
                    if i == 3 {
                        // The colour-changed flag.
                        w.put(u64::from(point[3..].iter().any(|&c| c != 0)), 1);
                        if point[3..].iter().all(|&c| c == 0) {
                            break;
                        }
                    }
                    w.code(v, u32::from(self.ks[i]));
                }
            }
            let len = w.finish();
            d.extend_from_slice(&stream[..len]);
            if self.pad != 0 {
                *d.last_mut().unwrap() |= self.pad;
            }
        }
        d.extend_from_slice(&self.extra);
        d
    }
}

fn err(d: &[u8]) -> DecodeError {
    decode(d).unwrap_err()
}

fn set_u16(d: &mut [u8], at: usize, v: u16) {
    d[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn the_crafted_datagram_is_valid() {
    let d = Craft::two_points().bytes();
    let dg = decode(&d).unwrap();
    let pts: Vec<_> = dg.points().collect();
    // Deltas +2, -3, +3 (zigzag 4, 5, 6), red -1, green 0, blue +1.
    assert_eq!(pts[1].x_mm - pts[0].x_mm, 2);
    assert_eq!(pts[1].y_mm - pts[0].y_mm, -3);
    assert_eq!(pts[1].z_mm - pts[0].z_mm, 3);
    assert_eq!(pts[1].rgb555, 0x1234 - (1 << 10) + 1);
}

#[test]
fn rule_v2_too_short() {
    let d = Craft::two_points().bytes();
    assert_eq!(err(&d[..43]), DecodeError::TooShort { len: 43 });
    let mut tagged = d[..HEADER_LEN_V2].to_vec();
    tagged[off::FLAGS] = FLAG_TAGGED;
    tagged.extend_from_slice(&[0; TAG_LEN - 1]);
    assert_eq!(err(&tagged), DecodeError::TooShort { len: 59 });
}

#[test]
fn rule_v2_too_long() {
    let mut c = Craft::two_points();
    c.extra = vec![0; MAX_DATAGRAM_LEN];
    let d = c.bytes();
    assert_eq!(err(&d), DecodeError::TooLong { len: d.len() });
}

#[test]
fn rule_v2_unknown_versions_are_named() {
    let mut d = Craft::two_points().bytes();
    d[4] = 3;
    assert_eq!(err(&d), DecodeError::UnsupportedVersion(3));
}

#[test]
fn rule_missing_and_bad_tag() {
    let k = key();
    let untagged = Craft::two_points().bytes();
    assert_eq!(
        decode_with(&untagged, Some(&k)).unwrap_err(),
        DecodeError::MissingTag
    );
    let v1 = {
        let mut out = Vec::new();
        encode_frame(&header(1), &smooth_points(1, 0), |d| {
            out = d.to_vec();
            Ok::<(), Infallible>(())
        })
        .unwrap();
        out
    };
    assert_eq!(
        decode_with(&v1, Some(&k)).unwrap_err(),
        DecodeError::MissingTag
    );
    let pts = smooth_points(300, 0);
    let good = encode_v2(&header(300), &pts, &mut encoder(0, Some(&k))).remove(0);
    assert!(decode_with(&good, Some(&k)).is_ok());
    let other = AuthKey::new(b"another installation's key").unwrap();
    assert_eq!(
        decode_with(&good, Some(&other)).unwrap_err(),
        DecodeError::BadTag
    );
    // Any byte changed, header, points or tag, breaks the tag.
    for at in [6, 8, 33, HEADER_LEN_V2 + 3, good.len() - 20, good.len() - 1] {
        let mut bad = good.clone();
        bad[at] ^= 0x10;
        assert_eq!(
            decode_with(&bad, Some(&k)).unwrap_err(),
            DecodeError::BadTag,
            "byte {at}"
        );
    }
    // Stripping the tag and its flag leaves an untagged datagram.
    let mut stripped = good[..good.len() - TAG_LEN].to_vec();
    stripped[off::FLAGS] = 0;
    assert_eq!(
        decode_with(&stripped, Some(&k)).unwrap_err(),
        DecodeError::MissingTag
    );
}

#[test]
fn rule_v2_header_counts() {
    let mut c = Craft::two_points();
    c.count = 0;
    assert_eq!(err(&c.bytes()), DecodeError::ZeroDatagramCount);

    let mut c = Craft::two_points();
    c.index = 1;
    assert_eq!(
        err(&c.bytes()),
        DecodeError::BadIndex { index: 1, count: 1 }
    );

    let mut d = Craft::two_points().bytes();
    set_u16(&mut d, off::POINTS_IN_DATAGRAM, 2049);
    assert_eq!(err(&d), DecodeError::TooManyPoints { points: 2049 });

    let mut c = Craft::two_points();
    c.pif = 1;
    assert!(matches!(
        err(&c.bytes()),
        DecodeError::PointsBeyondFrame { end: 2, .. }
    ));

    // Three datagrams cannot share a frame of 2 points.
    let mut c = Craft::two_points();
    c.count = 3;
    assert_eq!(err(&c.bytes()), DecodeError::TooManyDatagrams { count: 3 });
    // Datagram 0 of 2 may not take every point of the frame.
    let mut c = Craft::two_points();
    c.count = 2;
    assert_eq!(err(&c.bytes()), DecodeError::TooManyDatagrams { count: 2 });
    // A frame of 0 points is one datagram.
    let mut c = Craft::two_points();
    c.n = 0;
    c.pif = 0;
    c.count = 2;
    assert_eq!(err(&c.bytes()), DecodeError::TooManyDatagrams { count: 2 });

    let mut c = Craft::two_points();
    c.first = 1;
    c.pif = 3;
    assert_eq!(
        err(&c.bytes()),
        DecodeError::BadFirstPoint {
            first_point: 1,
            expected: 0
        }
    );

    // Datagram 2 follows two datagrams of at least one point each.
    let mut c = Craft::two_points();
    c.index = 2;
    c.count = 3;
    c.first = 1;
    c.pif = 3;
    assert_eq!(
        err(&c.bytes()),
        DecodeError::BadFirstPoint {
            first_point: 1,
            expected: 2
        }
    );

    let mut c = Craft::two_points();
    c.n = 0;
    c.count = 2;
    c.index = 1;
    c.first = 2;
    assert_eq!(err(&c.bytes()), DecodeError::EmptyDatagram);

    // The last datagram ends the frame.
    let mut c = Craft::two_points();
    c.pif = 5;
    assert_eq!(
        err(&c.bytes()),
        DecodeError::BadPointCount {
            points: 2,
            expected: 5
        }
    );
    // ...but a datagram before the last may end anywhere that leaves a
    // point for each datagram after it.
    let mut c = Craft::two_points();
    c.pif = 5;
    c.count = 4;
    assert!(decode(&c.bytes()).is_ok());
}

#[test]
fn rule_truncated_points() {
    let d = Craft::two_points().bytes();
    assert_eq!(err(&d[..d.len() - 1]), DecodeError::TruncatedPoints);
    // Not even the first point and the parameters.
    assert_eq!(
        err(&d[..HEADER_LEN_V2 + BLOCK_PREFIX_LEN - 1]),
        DecodeError::TruncatedPoints
    );
    // One point more announced than coded.
    let mut c = Craft::two_points();
    c.n = 3;
    c.pif = 3;
    assert_eq!(err(&c.bytes()), DecodeError::TruncatedPoints);
}

#[test]
fn rule_bad_code() {
    // A colour delta of 32 (k = 0): beyond 31.
    let mut c = Craft::two_points();
    c.codes = vec![4, 5, 6, 32, 0, 2];
    assert_eq!(err(&c.bytes()), DecodeError::BadCode);
    // A coordinate delta of 65536: beyond 16 bits.
    let mut c = Craft::two_points();
    c.codes = vec![65536, 5, 6, 1, 0, 2];
    assert_eq!(err(&c.bytes()), DecodeError::BadCode);
    // A run of 40 zero bits: longer than any code.
    let mut d = Craft::two_points().bytes();
    let block_start = HEADER_LEN_V2 + BLOCK_PREFIX_LEN;
    d.truncate(block_start);
    d.extend_from_slice(&[0, 0, 0, 0, 0, 1]);
    assert_eq!(err(&d), DecodeError::BadCode);
    // The largest values are fine.
    let mut c = Craft::two_points();
    c.codes = vec![65535, 65535, 0, 31, 31, 31];
    assert!(decode(&c.bytes()).is_ok());
}

#[test]
fn rule_trailing_bytes_and_padding() {
    let mut c = Craft::two_points();
    c.extra = vec![0];
    assert_eq!(err(&c.bytes()), DecodeError::TrailingBytes);
    // An empty datagram has an empty block.
    let mut c = Craft::two_points();
    c.n = 0;
    c.pif = 0;
    c.extra = vec![0];
    assert_eq!(err(&c.bytes()), DecodeError::TrailingBytes);
    // One point: the block is the first point and the parameters only.
    let mut c = Craft::two_points();
    c.n = 1;
    c.pif = 1;
    c.codes.clear();
    assert!(decode(&c.bytes()).is_ok());
    c.extra = vec![0];
    assert_eq!(err(&c.bytes()), DecodeError::TrailingBytes);
    // The two points' codes take 3+3+3+1+1+3... bits: pad bits are set.
    let mut c = Craft::two_points();
    c.pad = 0x80;
    assert_eq!(err(&c.bytes()), DecodeError::BadPadding);
}

#[test]
fn v2_flags_other_bits_and_colour_bit_15_are_ignored() {
    let mut d = Craft::two_points().bytes();
    d[off::FLAGS] = 0xfe;
    d[HEADER_LEN_V2 + 7] |= 0x80;
    let pts: Vec<_> = decode(&d).unwrap().points().collect();
    assert_eq!(pts[0].rgb555, 0x1234);
    assert_eq!(decode(&d).unwrap().flags(), 0xfe);
}

#[test]
fn every_kind_is_named_once() {
    let mut names: Vec<_> = DecodeErrorKind::ALL.iter().map(|k| k.name()).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), DecodeErrorKind::ALL.len());
    let mut counts = DecodeErrorCounts::default();
    for k in DecodeErrorKind::ALL {
        counts.record(k);
        assert_eq!(counts.get(k), 1, "{}", k.name());
    }
    assert_eq!(counts.total(), DecodeErrorKind::ALL.len() as u64);
}

// ---- reassembly of version 2 ----

pub(crate) fn reassembler(field_id: u16, key: Option<AuthKey>, partial: bool) -> Reassembler {
    Reassembler::with_config(ReassemblerConfig {
        field_id,
        key,
        deliver_partial: partial,
        ..ReassemblerConfig::new(3)
    })
}

#[test]
fn version_2_frames_reassemble_in_any_order() {
    let pts = smooth_points(5000, 1);
    let mut dgrams = encode_v2(&header(5000), &pts, &mut encoder(0, None));
    dgrams.reverse();
    let mut r = reassembler(0, None, false);
    let t = Instant::now();
    let mut done = None;
    for d in &dgrams {
        done = done.or(r.push(d, t));
    }
    let f = done.expect("complete");
    assert_eq!(f.points, pts);
    assert_eq!(r.stats().accepted, dgrams.len() as u64);
}

#[test]
fn a_partial_version_2_frame_holds_the_points_of_the_datagrams_that_arrived() {
    let pts = smooth_points(5000, 1);
    let dgrams = encode_v2(&header(5000), &pts, &mut encoder(0, None));
    assert!(dgrams.len() >= 4);
    let mut r = reassembler(0, None, true);
    let t = Instant::now();
    let mut expected = Vec::new();
    for (i, d) in dgrams.iter().enumerate() {
        if i == 1 {
            continue;
        }
        assert!(r.push(d, t).is_none());
        expected.extend(decode(d).unwrap().points());
    }
    r.expire(t + Duration::from_millis(100));
    let f = r.pop_partial().expect("partial frame");
    assert_eq!(f.points, expected);
    assert!(f.is_partial());
    assert_eq!(r.stats().lost_datagrams, 1);
}

#[test]
fn another_fields_stream_is_counted_and_dropped() {
    let pts = smooth_points(800, 0);
    let ours = encode_v2(&header(800), &pts, &mut encoder(1, None));
    let theirs = encode_v2(&header(800), &pts, &mut encoder(2, None));
    let mut r = reassembler(1, None, true);
    let t = Instant::now();
    for d in &theirs {
        assert!(r.push(d, t).is_none());
    }
    assert_eq!(r.stats().foreign_field, theirs.len() as u64);
    assert_eq!(
        r.frames_in_progress(),
        0,
        "another field's datagram starts nothing"
    );
    let mut done = None;
    for d in &ours {
        done = done.or(r.push(d, t));
    }
    assert_eq!(done.unwrap().points, pts);
    // Version 1 is field 0: a receiver of field 1 drops it too.
    let mut v1 = Vec::new();
    encode_frame(&header(800), &pts, |d| {
        v1.push(d.to_vec());
        Ok::<(), Infallible>(())
    })
    .unwrap();
    r.push(&v1[0], t);
    assert_eq!(r.stats().foreign_field, theirs.len() as u64 + 1);
}

#[test]
fn datagrams_without_the_key_are_counted_and_never_merged() {
    let k = key();
    let pts = smooth_points(2000, 0);
    let genuine = encode_v2(&header(2000), &pts, &mut encoder(0, Some(&k)));
    // A forger's frame with the same sequence number: other points, no
    // tag, or a tag under another key.
    let fake_pts = smooth_points(2000, 500);
    let untagged = encode_v2(&header(2000), &fake_pts, &mut encoder(0, None));
    let other = AuthKey::new(b"a guess at the key!").unwrap();
    let forged = encode_v2(&header(2000), &fake_pts, &mut encoder(0, Some(&other)));
    let mut r = reassembler(0, Some(k), true);
    let t = Instant::now();
    let mut done = None;
    for (i, d) in genuine.iter().enumerate() {
        for d in [untagged.get(i), forged.get(i)].into_iter().flatten() {
            assert!(r.push(d, t).is_none());
        }
        done = done.or(r.push(d, t));
    }
    assert_eq!(done.unwrap().points, pts, "no forged point merged");
    let s = r.stats();
    assert_eq!(s.decode_errors.missing_tag, untagged.len() as u64);
    assert_eq!(s.decode_errors.bad_tag, forged.len() as u64);
    assert_eq!(s.accepted, genuine.len() as u64);
}

#[test]
fn a_datagram_that_does_not_tile_with_its_neighbours_is_inconsistent() {
    let pts = smooth_points(3000, 0);
    let dgrams = encode_v2(&header(3000), &pts, &mut encoder(0, None));
    assert!(dgrams.len() >= 3);
    // Datagram 1 re-encoded to start one point later than datagram 0 ended.
    let d0 = decode(&dgrams[0]).unwrap();
    let end0 = d0.len();
    let d1 = decode(&dgrams[1]).unwrap();
    let mut shifted = Craft::two_points();
    shifted.index = 1;
    shifted.count = d1.header().datagram_count;
    shifted.first = (end0 + 1) as u32;
    shifted.pif = 3000;
    let mut bytes = shifted.bytes();
    bytes[off::FRAME_SEQ..off::FRAME_SEQ + 4].copy_from_slice(&0xdead_beefu32.to_le_bytes());
    bytes[off::CAPTURE_TIME_NS..off::CAPTURE_TIME_NS + 8]
        .copy_from_slice(&header(0).capture_time_ns.to_le_bytes());
    bytes[off::SENT_TIME_NS..off::SENT_TIME_NS + 8]
        .copy_from_slice(&header(0).sent_time_ns.to_le_bytes());
    let mut r = reassembler(0, None, false);
    let t = Instant::now();
    assert!(r.push(&dgrams[0], t).is_none());
    assert!(r.push(&bytes, t).is_none());
    assert_eq!(r.stats().inconsistent, 1);
    let mut done = None;
    for d in &dgrams[1..] {
        done = done.or(r.push(d, t));
    }
    assert_eq!(done.unwrap().points, pts);
}
