//! Property tests with many inputs (about 600 000 datagrams in all), for
//! machines where `cargo fuzz` cannot run, plus a replay of the fuzz corpus
//! and regressions (`fuzz/corpus/{wire_decode,reassembler}`,
//! `fuzz/regressions/...`).
//!
//! The decoder is checked against an independent reading of the rules of
//! docs/PROTOCOL.md section 7 (`follows_the_rules`), on valid datagrams
//! damaged in structured ways (bit flips, truncation, extension, header
//! fields overwritten with edge values) and on random bytes.

use std::convert::Infallible;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use pcs_wire::*;
use proptest::prelude::*;

const CAM: u16 = 3;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        // Failures are kept in the fuzz regressions folder instead.
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn frame(seq: u32, n: usize) -> (FrameHeader, Vec<WirePoint>) {
    let capture_time_ns = 1_000_000_000 + u64::from(seq) * 10_000_000;
    let header = FrameHeader {
        camera_id: CAM,
        frame_seq: seq,
        capture_time_ns,
        sent_time_ns: capture_time_ns + 1,
        points_in_frame: n as u32,
    };
    let points = (0..n)
        .map(|i| WirePoint::new(seq as i16, i as i16, 0, (i as u16) & 0x7fff))
        .collect();
    (header, points)
}

fn encode(h: &FrameHeader, pts: &[WirePoint]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    encode_frame(h, pts, |d| {
        out.push(d.to_vec());
        Ok::<(), Infallible>(())
    })
    .unwrap();
    out
}

/// Valid datagrams of frames of several sizes: 0, 1, 177, 178, 179, 500.
fn valid_datagrams() -> Vec<Vec<u8>> {
    [0usize, 1, 177, 178, 179, 500]
        .iter()
        .enumerate()
        .flat_map(|(k, &n)| {
            let (h, p) = frame(k as u32, n);
            encode(&h, &p)
        })
        .collect()
}

fn le(b: &[u8], at: usize, n: usize) -> u64 {
    b[at..at + n]
        .iter()
        .rev()
        .fold(0u64, |acc, &x| (acc << 8) | u64::from(x))
}

/// Section 7 of docs/PROTOCOL.md, read independently of the decoder.
fn follows_the_rules(b: &[u8]) -> bool {
    if b.len() < 44 || &b[..4] != b"PCSD" || b[4] != 1 {
        return false;
    }
    let points_in_frame = le(b, 28, 4);
    let first = le(b, 32, 4);
    let index = le(b, 36, 2);
    let count = le(b, 38, 2);
    let n = le(b, 40, 2);
    let expected_count = points_in_frame.div_ceil(178).max(1);
    count >= 1
        && index < count
        && n <= 178
        && b.len() as u64 == 44 + 8 * n
        && first == index * 178
        && first + n <= points_in_frame
        && count == expected_count
        && n == if index + 1 < count {
            178
        } else {
            points_in_frame - first
        }
}

/// Header field offsets and widths, for overwriting with edge values.
const FIELDS: [(usize, usize); 13] = [
    (0, 4),
    (4, 1),
    (5, 1),
    (6, 2),
    (8, 8),
    (16, 8),
    (24, 4),
    (28, 4),
    (32, 4),
    (36, 2),
    (38, 2),
    (40, 2),
    (42, 2),
];

#[derive(Clone, Debug)]
enum Damage {
    FlipBit(usize),
    Truncate(usize),
    Extend(Vec<u8>),
    /// Field index, and an edge value (truncated to the field's width).
    Field(usize, u64),
    /// Field index, and the field's value plus a small delta.
    Nudge(usize, i8),
}

fn damage() -> impl Strategy<Value = Damage> {
    let edge = prop_oneof![
        Just(0u64),
        Just(1),
        Just(177),
        Just(178),
        Just(179),
        Just(356),
        Just(u64::from(u16::MAX)),
        Just(u64::from(u32::MAX)),
        Just(u64::MAX),
        Just(u64::from(CAM)),
        any::<u64>(),
    ];
    prop_oneof![
        any::<usize>().prop_map(Damage::FlipBit),
        any::<usize>().prop_map(Damage::Truncate),
        proptest::collection::vec(any::<u8>(), 1..16).prop_map(Damage::Extend),
        (0..FIELDS.len(), edge).prop_map(|(f, v)| Damage::Field(f, v)),
        (0..FIELDS.len(), any::<i8>()).prop_map(|(f, d)| Damage::Nudge(f, d)),
    ]
}

fn apply(d: &mut Vec<u8>, damage: &Damage) {
    match damage {
        Damage::FlipBit(i) => {
            if !d.is_empty() {
                let bit = i % (d.len() * 8);
                d[bit / 8] ^= 1 << (bit % 8);
            }
        }
        Damage::Truncate(i) => d.truncate(i % (d.len() + 1)),
        Damage::Extend(more) => d.extend_from_slice(more),
        Damage::Field(f, _) | Damage::Nudge(f, _) if d.len() < FIELDS[*f].0 + FIELDS[*f].1 => {}
        Damage::Field(f, v) => {
            let (at, n) = FIELDS[*f];
            d[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
        }
        Damage::Nudge(f, delta) => {
            let (at, n) = FIELDS[*f];
            let v = le(d, at, n).wrapping_add_signed(i64::from(*delta));
            d[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
        }
    }
}

/// What the fuzz target `wire_decode` checks, for corpus replay and here.
fn check_decode(d: &[u8]) {
    let result = decode(d);
    assert_eq!(result.is_ok(), follows_the_rules(d), "{d:02x?}: {result:?}");
    if let Ok(dg) = result {
        assert_eq!(dg.len(), usize::from(dg.header().points_in_datagram));
        assert_eq!(dg.points().count(), dg.len());
    }
}

/// Records of `[delay_ms: u8][len: u16 LE][len bytes]`, as in the fuzz
/// target `reassembler`.
fn check_reassembler(data: &[u8]) {
    let mut config = ReassemblerConfig::new(1);
    config.max_points_in_frame = 2000;
    let mut r = Reassembler::with_config(config);
    let mut now = Instant::now();
    let mut rest = data;
    while let [delay, lo, hi, tail @ ..] = rest {
        let len = usize::from(u16::from_le_bytes([*lo, *hi])).min(tail.len());
        let (datagram, next) = tail.split_at(len);
        now += Duration::from_millis(u64::from(*delay));
        if let Some(f) = r.push(datagram, now) {
            assert_eq!(f.points.len() as u64, u64::from(f.header.points_in_frame));
            r.recycle(f.points);
        }
        assert!(r.buffered_points() <= r.max_buffered_points());
        rest = next;
    }
    let s = *r.stats();
    let counted = s.decode_errors.total()
        + s.foreign_camera
        + s.too_large
        + s.stale
        + s.inconsistent
        + s.duplicates
        + s.accepted;
    assert_eq!(counted, s.datagrams);
}

fn fuzz_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz")
}

/// Every file of `fuzz/{corpus,regressions}/<target>/`; at least one
/// corpus file must exist, so a moved folder does not pass silently.
fn corpus(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    for kind in ["corpus", "regressions"] {
        let dir = fuzz_dir().join(kind).join(target);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries {
            let path = e.unwrap().path();
            files.push((path.clone(), std::fs::read(&path).unwrap()));
        }
    }
    assert!(
        !files.is_empty(),
        "no corpus for {target} under {:?}",
        fuzz_dir()
    );
    files
}

#[test]
fn corpus_and_regressions_replay() {
    for (path, bytes) in corpus("wire_decode") {
        eprintln!("{}", path.display());
        check_decode(&bytes);
    }
    for (path, bytes) in corpus("reassembler") {
        eprintln!("{}", path.display());
        check_reassembler(&bytes);
    }
}

proptest! {
    #![proptest_config(config(300_000))]

    #[test]
    fn damaged_datagrams_are_judged_by_the_rules(
        which in any::<usize>(),
        damages in proptest::collection::vec(damage(), 1..4),
    ) {
        let valid = valid_datagrams();
        let mut d = valid[which % valid.len()].clone();
        for x in &damages {
            apply(&mut d, x);
        }
        check_decode(&d);
    }
}

proptest! {
    #![proptest_config(config(200_000))]

    #[test]
    fn random_bytes_are_judged_by_the_rules(
        header_ok in any::<bool>(),
        mut bytes in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        if header_ok && bytes.len() >= 5 {
            bytes[..5].copy_from_slice(b"PCSD\x01");
        }
        check_decode(&bytes);
    }
}

proptest! {
    #![proptest_config(config(3_000))]

    /// About 40 datagrams a case: real frames, damaged copies, and random
    /// records, pushed with random delays.
    #[test]
    fn datagram_sequences_keep_the_reassembler_sound(
        sizes in proptest::collection::vec(0usize..700, 1..6),
        picks in proptest::collection::vec((any::<usize>(), proptest::option::of(damage()), 0u8..40), 1..60),
    ) {
        let mut frames = Vec::new();
        for (k, &n) in sizes.iter().enumerate() {
            let (mut h, p) = frame(k as u32, n);
            h.camera_id = 1;
            frames.extend(encode(&h, &p));
        }
        let mut data = Vec::new();
        for (i, damage, delay) in &picks {
            let mut d = frames[i % frames.len()].clone();
            if let Some(x) = damage {
                apply(&mut d, x);
            }
            data.push(*delay);
            data.extend_from_slice(&(d.len() as u16).to_le_bytes());
            data.extend_from_slice(&d);
        }
        check_reassembler(&data);
    }
}

/// Seeds: valid datagrams of every size class, and a whole stream of
/// frames (shuffled and with a duplicate) for the reassembler.
fn seeds() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut out = Vec::new();
    for (i, d) in valid_datagrams().into_iter().enumerate() {
        out.push(("wire_decode", format!("valid-{i:02}"), d));
    }
    let mut stream = Vec::new();
    for k in 0..4u32 {
        let (mut h, p) = frame(k, [0, 179, 500, 40][k as usize]);
        h.camera_id = 1;
        stream.extend(encode(&h, &p));
    }
    stream.swap(1, 3);
    stream.push(stream[2].clone());
    let mut data = Vec::new();
    for d in &stream {
        data.push(3);
        data.extend_from_slice(&(d.len() as u16).to_le_bytes());
        data.extend_from_slice(d);
    }
    out.push(("reassembler", "stream".to_string(), data));
    out
}

/// The committed seed corpus is what `seeds` makes; with
/// PCS_WRITE_FUZZ_SEEDS=1 it is (re)written instead.
#[test]
fn seed_corpus_is_current() {
    let write = std::env::var_os("PCS_WRITE_FUZZ_SEEDS").is_some();
    for (target, name, bytes) in seeds() {
        let path = fuzz_dir().join("corpus").join(target).join(name);
        if write {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        assert_eq!(std::fs::read(&path).ok(), Some(bytes), "{}", path.display());
    }
}
