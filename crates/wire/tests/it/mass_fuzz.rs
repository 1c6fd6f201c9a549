//! Property tests with many inputs (about 700 000 datagrams in all), for
//! machines where `cargo fuzz` cannot run, plus a replay of the fuzz corpus
//! and regressions (`fuzz/corpus/{wire_decode,reassembler}`,
//! `fuzz/regressions/...`), in both wire versions (version 2 also tagged
//! with the checks' key, `pcs_fuzz_checks::FUZZ_KEY`).
//!
//! The checks are the fuzz targets' own (`pcs_fuzz_checks::wire_decode`,
//! which holds the decoder to an independent reading of the rules of
//! docs/PROTOCOL.md section 7, and `pcs_fuzz_checks::reassembler`), on
//! valid datagrams damaged in structured ways (bit flips, truncation,
//! extension, header fields overwritten with edge values) and on random
//! bytes.

use std::convert::Infallible;

use pcs_fuzz_checks::{
    FUZZ_KEY, check_seed_corpus, parity_repair, reassembler, replay_corpus, wire_decode,
    wire_decode_v2_or_parity,
};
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

/// Points as transform sends them (neighbours close, colour mostly the
/// same), so version 2's codes take their usual short forms.
fn smooth(seq: u32, n: usize) -> (FrameHeader, Vec<WirePoint>) {
    let (header, _) = frame(seq, n);
    let points = (0..n)
        .map(|i| {
            let (row, col) = ((i / 64) as i16, (i % 64) as i16);
            let colour = if col % 9 == 0 { 0x1234 } else { 0x7c1f };
            WirePoint::new(col * 13 - row, row * 11 + col % 5, 200 - col % 7, colour)
        })
        .collect();
    (header, points)
}

fn encode_v2(h: &FrameHeader, pts: &[WirePoint], tagged: bool) -> Vec<Vec<u8>> {
    encode_v2_parity(h, pts, tagged, 0)
}

/// Version 2 with a parity datagram per `parity` data datagrams.
fn encode_v2_parity(h: &FrameHeader, pts: &[WirePoint], tagged: bool, parity: u16) -> Vec<Vec<u8>> {
    let key = tagged.then(|| AuthKey::new(FUZZ_KEY).unwrap());
    let mut encoder = FrameEncoder::v2(V2Options {
        field_id: 0,
        key,
        parity,
    });
    let mut out = Vec::new();
    encoder
        .encode(h, pts, |d| {
            out.push(d.to_vec());
            Ok::<(), Infallible>(())
        })
        .unwrap();
    out
}

/// Version-2 datagrams of frames of 0, 1, 2, 700 and 2000 points, half of
/// them tagged; the last two also with parity (groups of 1 and 2).
fn valid_v2_datagrams() -> Vec<Vec<u8>> {
    [0usize, 1, 2, 700, 2000]
        .iter()
        .enumerate()
        .flat_map(|(k, &n)| {
            let (h, p) = smooth(k as u32, n);
            let parity = match n {
                700 => encode_v2_parity(&h, &p, false, 1),
                2000 => encode_v2_parity(&h, &p, true, 2),
                _ => Vec::new(),
            };
            [encode_v2(&h, &p, k % 2 == 1), parity].concat()
        })
        .collect()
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

/// Every valid datagram of both versions, made once for all cases.
fn all_valid() -> &'static [Vec<u8>] {
    static VALID: std::sync::LazyLock<Vec<Vec<u8>>> =
        std::sync::LazyLock::new(|| [valid_datagrams(), valid_v2_datagrams()].concat());
    &VALID
}

/// Version 2's header fields (offset, width).
const FIELDS_V2: [(usize, usize); 13] = [
    (0, 4),
    (4, 1),
    (5, 1),
    (6, 2),
    (8, 2),
    (10, 2),
    (12, 2),
    (14, 2),
    (16, 8),
    (24, 8),
    (32, 4),
    (36, 4),
    (40, 4),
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

/// The header fields of the datagram's version.
fn fields(d: &[u8]) -> &'static [(usize, usize); 13] {
    // A parity datagram's fields are at version 2's offsets, or within them.
    if d.get(4) == Some(&2) || d.get(4) == Some(&0x82) {
        &FIELDS_V2
    } else {
        &FIELDS
    }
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
        Damage::Field(f, _) | Damage::Nudge(f, _)
            if d.len() < fields(d)[*f].0 + fields(d)[*f].1 => {}
        Damage::Field(f, v) => {
            let (at, n) = fields(d)[*f];
            d[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
        }
        Damage::Nudge(f, delta) => {
            let (at, n) = fields(d)[*f];
            let v = le(d, at, n).wrapping_add_signed(i64::from(*delta));
            d[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
        }
    }
}

#[test]
fn corpus_and_regressions_replay() {
    replay_corpus("wire_decode", wire_decode);
    replay_corpus("reassembler", reassembler);
    replay_corpus("wire_decode_v2", wire_decode_v2_or_parity);
    replay_corpus("parity_repair", parity_repair);
}

proptest! {
    #![proptest_config(config(300_000))]

    #[test]
    fn damaged_datagrams_are_judged_by_the_rules(
        which in any::<usize>(),
        damages in proptest::collection::vec(damage(), 1..4),
    ) {
        let valid = all_valid();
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
        version in prop_oneof![Just(1u8), Just(2), Just(0x82)],
        mut bytes in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        if header_ok && bytes.len() >= 5 {
            bytes[..4].copy_from_slice(b"PCSD");
            bytes[4] = version;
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
            let (mut h, p) = smooth(k as u32, n);
            h.camera_id = 1;
            // Versions 1 and 2, tagged or not, with parity or not, mixed in
            // one stream.
            frames.extend(match k % 4 {
                0 => encode(&h, &p),
                3 => encode_v2_parity(&h, &p, true, 2),
                v => encode_v2(&h, &p, v == 2),
            });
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

proptest! {
    #![proptest_config(config(4_000))]

    /// A frame with parity through a link that loses and damages datagrams.
    #[test]
    fn parity_repairs_what_it_can_and_nothing_wrong(
        k in any::<u8>(),
        n in any::<u16>(),
        seed in any::<u32>(),
        link in proptest::collection::vec(0u8..12, 0..40),
    ) {
        let mut data = vec![k];
        data.extend_from_slice(&n.to_le_bytes());
        data.extend_from_slice(&seed.to_le_bytes());
        data.extend_from_slice(&link);
        parity_repair(&data);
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
    for (i, d) in valid_v2_datagrams().into_iter().enumerate() {
        out.push(("wire_decode", format!("valid-v2-{i:02}"), d));
    }
    // Version 2, tagged: a frame in order, one reversed, one missing its
    // second datagram, one repeated.
    let mut stream = Vec::new();
    for k in 0..4u32 {
        let (mut h, p) = smooth(k, [900, 1500, 1200, 10][k as usize]);
        h.camera_id = 1;
        let mut d = encode_v2(&h, &p, true);
        match k {
            1 => d.reverse(),
            2 => drop(d.remove(1)),
            _ => {}
        }
        stream.extend(d);
    }
    stream.push(stream[0].clone());
    let mut data = Vec::new();
    for d in &stream {
        data.push(3);
        data.extend_from_slice(&(d.len() as u16).to_le_bytes());
        data.extend_from_slice(d);
    }
    out.push(("reassembler", "stream-v2".to_string(), data));
    // The same with parity (groups of 2), each frame missing one datagram.
    let mut data = Vec::new();
    for k in 0..3u32 {
        let (mut h, p) = smooth(k, [900, 3000, 10][k as usize]);
        h.camera_id = 1;
        let mut d = encode_v2_parity(&h, &p, true, 2);
        d.remove([0, 3, 1][k as usize]);
        for d in &d {
            data.push(3);
            data.extend_from_slice(&(d.len() as u16).to_le_bytes());
            data.extend_from_slice(d);
        }
    }
    out.push(("reassembler", "stream-parity".to_string(), data));
    for (i, d) in valid_v2_datagrams().into_iter().enumerate() {
        out.push(("wire_decode_v2", format!("valid-v2-{i:02}"), d));
    }
    // k, points, seed, then the link: lose the first, flip a bit of the
    // third, lose the fifth.
    for (name, k, n) in [("k4", 3u8, 3000u16), ("k1", 0, 40), ("k8", 7, 3999)] {
        let mut data = vec![k];
        data.extend_from_slice(&n.to_le_bytes());
        data.extend_from_slice(&0x1234_5678u32.to_le_bytes());
        data.extend_from_slice(&[0, 9, 1, 77, 9, 0]);
        out.push(("parity_repair", name.to_string(), data));
    }
    out
}

/// The committed seed corpus is what `seeds` makes; with
/// PCS_WRITE_FUZZ_SEEDS=1 it is (re)written instead.
#[test]
fn seed_corpus_is_current() {
    check_seed_corpus(seeds());
}
