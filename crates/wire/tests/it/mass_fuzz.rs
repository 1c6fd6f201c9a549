//! Property tests with many inputs (about 600 000 datagrams in all), for
//! machines where `cargo fuzz` cannot run, plus a replay of the fuzz corpus
//! and regressions (`fuzz/corpus/{wire_decode,reassembler}`,
//! `fuzz/regressions/...`).
//!
//! The checks are the fuzz targets' own (`pcs_fuzz_checks::wire_decode`,
//! which holds the decoder to an independent reading of the rules of
//! docs/PROTOCOL.md section 7, and `pcs_fuzz_checks::reassembler`), on
//! valid datagrams damaged in structured ways (bit flips, truncation,
//! extension, header fields overwritten with edge values) and on random
//! bytes.

use std::convert::Infallible;

use pcs_fuzz_checks::{check_seed_corpus, reassembler, replay_corpus, wire_decode};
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

#[test]
fn corpus_and_regressions_replay() {
    replay_corpus("wire_decode", wire_decode);
    replay_corpus("reassembler", reassembler);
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
        wire_decode(&d);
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
        wire_decode(&bytes);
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
        reassembler(&data);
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
    check_seed_corpus(seeds());
}
