//! Parity datagrams (docs/PROTOCOL.md section 25): one test per rule, the
//! worked example byte for byte, and repair in the reassembler.

use std::time::Instant;

use crate::parity::poff;
use crate::v2::off;
use crate::v2_tests::{
    EXAMPLE_BLOCK, EXAMPLE_HEADER, encode_v2, example, header, hex, key, reassembler,
    smooth_points, wild_points,
};
use crate::*;

fn parity_encoder(k: u16, key: Option<&AuthKey>) -> FrameEncoder {
    FrameEncoder::v2(V2Options {
        field_id: 0,
        key: key.cloned(),
        parity: k,
    })
}

/// Splits what the encoder sent into data datagrams and parity datagrams.
fn split(sent: &[Vec<u8>]) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
    sent.iter().cloned().partition(|d| !is_parity(d))
}

/// Pushes `sent` into a fresh reassembler, leaving out the datagrams at the
/// positions in `lost`; returns the frame (if complete) and the stats.
fn receive(
    sent: &[Vec<u8>],
    lost: &[usize],
    key: Option<AuthKey>,
) -> (Option<CompletedFrame>, ReassemblyStats) {
    let mut r = reassembler(0, key, false);
    let t = Instant::now();
    let mut done = None;
    for (i, d) in sent.iter().enumerate() {
        if !lost.contains(&i) {
            done = done.or(r.push(d, t));
        }
    }
    (done, *r.stats())
}

// ---- the sender ----

/// Rule: after each group of K data datagrams (and after the frame's last,
/// shorter group) comes the group's parity datagram; every datagram, the
/// parity ones with their longer header and tag included, fits 1472 bytes.
#[test]
fn a_parity_datagram_follows_each_group_and_every_datagram_fits() {
    let pts = wild_points(9000);
    for (k, key) in [(4u16, None), (3, Some(key())), (1, None), (32, Some(key()))] {
        let sent = encode_v2(&header(9000), &pts, &mut parity_encoder(k, key.as_ref()));
        let (data, parity) = split(&sent);
        assert_eq!(parity.len(), data.len().div_ceil(usize::from(k)), "k {k}");
        let mut next = 0usize;
        for (i, d) in sent.iter().enumerate() {
            assert!(d.len() <= MAX_DATAGRAM_LEN, "k {k}: {} bytes", d.len());
            if is_parity(d) {
                let p = decode_parity(d, key.as_ref()).unwrap();
                assert_eq!(usize::from(p.group_first), next, "k {k}, datagram {i}");
                assert_eq!(p.authenticated, key.is_some());
                next += usize::from(p.group_len);
                assert!(p.group_len == k || next == data.len(), "k {k}");
            } else {
                let dg = decode_with(d, key.as_ref()).unwrap();
                assert!(usize::from(dg.header().datagram_index) < next + usize::from(k));
            }
        }
        assert_eq!(next, data.len());
    }
}

/// Rule: without parity nothing changes (the same bytes as before).
#[test]
fn parity_zero_sends_what_version_2_always_sent() {
    let pts = smooth_points(6000, 2);
    let plain = encode_v2(
        &header(6000),
        &pts,
        &mut FrameEncoder::v2(V2Options::default()),
    );
    assert_eq!(
        encode_v2(&header(6000), &pts, &mut parity_encoder(0, None)),
        plain
    );
}

// ---- old receivers ----

/// Rule: the version byte is 0x82, so a receiver that knows versions 1 and
/// 2 only drops a parity datagram as an unsupported version, with or
/// without a key, and never reads its bytes as points.
#[test]
fn receivers_without_parity_drop_it_as_an_unknown_version() {
    let sent = encode_v2(
        &header(3000),
        &wild_points(3000),
        &mut parity_encoder(2, Some(&key())),
    );
    let (_, parity) = split(&sent);
    for p in &parity {
        assert_eq!(p[4], 0x82);
        assert_eq!(
            decode(p).unwrap_err(),
            DecodeError::UnsupportedVersion(0x82)
        );
        assert_eq!(
            decode_with(p, Some(&key())).unwrap_err(),
            DecodeError::UnsupportedVersion(0x82)
        );
        assert_eq!(
            decode_into(p, None, &mut Vec::new()).unwrap_err(),
            DecodeError::UnsupportedVersion(0x82)
        );
    }
}

// ---- validation, one crafted datagram per rule ----

fn valid_parity(key: Option<&AuthKey>) -> Vec<u8> {
    let sent = encode_v2(
        &header(4000),
        &wild_points(4000),
        &mut parity_encoder(2, key),
    );
    split(&sent).1.remove(0)
}

fn set_u16(d: &mut [u8], at: usize, v: u16) {
    d[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn parity_rule_length_at_least_48_or_64_when_tagged() {
    let p = valid_parity(None);
    assert!(decode_parity(&p[..48], None).is_ok());
    assert_eq!(
        decode_parity(&p[..47], None).unwrap_err(),
        DecodeError::TooShort { len: 47 }
    );
    assert_eq!(
        decode_parity(&p[..4], None).unwrap_err(),
        DecodeError::TooShort { len: 4 }
    );
    let t = valid_parity(Some(&key()));
    assert_eq!(
        decode_parity(&t[..63], None).unwrap_err(),
        DecodeError::TooShort { len: 63 }
    );
}

#[test]
fn parity_rule_magic_and_version() {
    let mut p = valid_parity(None);
    p[0] = b'X';
    assert_eq!(decode_parity(&p, None).unwrap_err(), DecodeError::BadMagic);
    let mut p = valid_parity(None);
    p[4] = 2;
    assert_eq!(
        decode_parity(&p, None).unwrap_err(),
        DecodeError::UnsupportedVersion(2)
    );
}

#[test]
fn parity_rule_at_most_1472_bytes() {
    let mut p = valid_parity(None);
    p.resize(MAX_DATAGRAM_LEN + 1, 0);
    assert_eq!(
        decode_parity(&p, None).unwrap_err(),
        DecodeError::TooLong { len: 1473 }
    );
}

#[test]
fn parity_rule_tag_with_a_key() {
    let plain = valid_parity(None);
    assert_eq!(
        decode_parity(&plain, Some(&key())).unwrap_err(),
        DecodeError::MissingTag
    );
    let mut tagged = valid_parity(Some(&key()));
    assert!(decode_parity(&tagged, Some(&key())).unwrap().authenticated);
    // A receiver without the key takes it unchecked.
    assert!(!decode_parity(&tagged, None).unwrap().authenticated);
    tagged[60] ^= 1;
    assert_eq!(
        decode_parity(&tagged, Some(&key())).unwrap_err(),
        DecodeError::BadTag
    );
}

#[test]
fn parity_rule_datagram_count_at_least_one_and_at_most_the_points() {
    let mut p = valid_parity(None);
    set_u16(&mut p, off::DATAGRAM_COUNT, 0);
    assert_eq!(
        decode_parity(&p, None).unwrap_err(),
        DecodeError::ZeroDatagramCount
    );
    let mut p = valid_parity(None);
    p[off::POINTS_IN_FRAME..off::POINTS_IN_FRAME + 4].copy_from_slice(&2u32.to_le_bytes());
    assert!(matches!(
        decode_parity(&p, None).unwrap_err(),
        DecodeError::TooManyDatagrams { .. }
    ));
}

#[test]
fn parity_rule_group_within_the_frame_and_at_most_32() {
    let p = valid_parity(None);
    let count = decode_parity(&p, None).unwrap().datagram_count;
    for (first, len) in [
        (0, 0),
        (count - 1, 2),
        (0, MAX_PARITY_GROUP + 1),
        (count, 1),
    ] {
        let mut bad = p.clone();
        set_u16(&mut bad, poff::GROUP_FIRST, first);
        set_u16(&mut bad, poff::GROUP_LEN, len);
        assert!(
            matches!(
                decode_parity(&bad, None).unwrap_err(),
                DecodeError::BadGroup { .. }
            ),
            "group {first}+{len} of {count}"
        );
    }
    let mut last = p.clone();
    set_u16(&mut last, poff::GROUP_FIRST, count - 1);
    set_u16(&mut last, poff::GROUP_LEN, 1);
    assert!(decode_parity(&last, None).is_ok());
}

// ---- the worked example of docs/PROTOCOL.md section 26 ----

/// Datagram 1 of the example: one point, first point 3.
const EXAMPLE_SECOND: &str = "\
    50435344 02 00 0100 0700 0100 0200 0100 \
    00002a36fe9c9717 404b7636fe9c9717 \
    2a000000 04000000 03000000 \
    80ee c20b 0200 1f00 000000";
const EXAMPLE_PARITY: &str = "\
    50435344 82 00 0100 0700 0000 0200 0200 \
    00002a36fe9c9717 404b7636fe9c9717 \
    2a000000 04000000 03000000 0200 7500 \
    5ceb d0f6 7a00 1f7e 452314 00ff1d40ae86f7f59dc604";

/// The example of section 22 as datagram 0 of a 4-point frame of two
/// datagrams (3 points, then 1).
fn example_pair() -> (Vec<u8>, Vec<u8>) {
    let mut first = hex(&format!("{EXAMPLE_HEADER} {EXAMPLE_BLOCK}"));
    set_u16(&mut first, off::DATAGRAM_COUNT, 2);
    first[off::POINTS_IN_FRAME] = 4;
    (first, hex(EXAMPLE_SECOND))
}

/// docs/PROTOCOL.md section 26, byte for byte: the parity datagram of the
/// two, and each rebuilt from the other and the parity.
#[test]
fn worked_example_parity_matches_protocol_doc() {
    let (first, second) = example_pair();
    let (h, pts) = example();
    assert_eq!(
        decode(&second).unwrap().points().collect::<Vec<_>>(),
        [WirePoint::new(-4480, 3010, 2, pts[2].rgb555)]
    );
    assert_eq!(
        decode(&first).unwrap().header().frame.frame_seq,
        h.frame_seq
    );
    let mut parity = Vec::new();
    encode_parity(&[&first, &second], None, &mut parity);
    assert_eq!(parity, hex(EXAMPLE_PARITY), "{parity:02x?}");
    let p = decode_parity(&parity, None).unwrap();
    let mut out = Vec::new();
    assert!(parity::rebuild(
        &p,
        0,
        [second.as_slice()].into_iter(),
        &mut out
    ));
    assert_eq!(out, first);
    assert!(parity::rebuild(
        &p,
        1,
        [first.as_slice()].into_iter(),
        &mut out
    ));
    assert_eq!(out, second);
}

// ---- repair in the reassembler ----

/// Rule: a single lost datagram of a group, whichever it is (the shorter
/// last one too), is rebuilt and the frame completes with the points sent;
/// `repaired` counts it and `lost_datagrams` does not.
#[test]
fn one_loss_in_each_group_is_repaired() {
    let pts = wild_points(9000);
    for key in [None, Some(key())] {
        let sent = encode_v2(&header(9000), &pts, &mut parity_encoder(3, key.as_ref()));
        let data_at: Vec<usize> = (0..sent.len()).filter(|&i| !is_parity(&sent[i])).collect();
        for &lost in &data_at {
            let (frame, stats) = receive(&sent, &[lost], key.clone());
            let frame = frame.unwrap_or_else(|| panic!("datagram {lost}: {stats:#?}"));
            assert_eq!(frame.points, pts);
            assert_eq!((stats.repaired, stats.repair_failed), (1, 0));
            assert_eq!((stats.lost_datagrams, stats.repaired_late), (0, 0));
        }
        // One in every group at once.
        let lost: Vec<usize> = data_at.iter().copied().step_by(3).collect();
        let (frame, stats) = receive(&sent, &lost, key.clone());
        assert_eq!(frame.expect("repaired").points, pts);
        assert_eq!(stats.repaired, lost.len() as u64);
    }
}

/// Rule: two losses in one group cannot be repaired; the frame stays
/// incomplete (a partial frame if the receiver takes them).
#[test]
fn two_losses_in_a_group_are_not_repaired() {
    let pts = wild_points(9000);
    let sent = encode_v2(&header(9000), &pts, &mut parity_encoder(4, None));
    let (frame, stats) = receive(&sent, &[0, 1], None);
    assert!(frame.is_none());
    assert_eq!((stats.repaired, stats.repair_failed), (0, 0));
}

/// Rule: the receiver keeps a parity datagram that arrives before the rest
/// of its group and repairs when the group's last other datagram arrives.
#[test]
fn a_parity_datagram_arriving_first_repairs_later() {
    let pts = wild_points(6000);
    let sent = encode_v2(&header(6000), &pts, &mut parity_encoder(8, None));
    // Datagram 0 starts the frame, then the rest in reverse: each parity
    // before its group.
    let mut reordered = sent.clone();
    reordered[1..].reverse();
    assert!(is_parity(&reordered[1]));
    let lost = 3;
    let (frame, stats) = receive(&reordered, &[lost], None);
    assert_eq!(frame.expect("repaired").points, pts);
    // With the parity first, the receiver rebuilds a group's last datagram
    // as soon as the others are in, whether lost or only late: the late
    // ones then arrive as duplicates (or stale, after the frame is out).
    assert!(stats.repaired > 1);
    assert_eq!(stats.duplicates + stats.stale, stats.repaired - 1);
    assert_eq!(stats.repaired_late, stats.duplicates);
}

/// Rule: a parity datagram starts its frame if it comes first (a lost
/// single-datagram frame is rebuilt from it alone); one of a frame already
/// delivered (the usual case without loss) is counted and ignored.
#[test]
fn parity_first_starts_the_frame_and_parity_late_changes_nothing() {
    let pts = smooth_points(50, 0);
    let sent = encode_v2(&header(50), &pts, &mut parity_encoder(1, None));
    assert_eq!(sent.len(), 2);
    let (frame, stats) = receive(&sent, &[0], None);
    assert_eq!(frame.expect("rebuilt from parity alone").points, pts);
    assert_eq!((stats.parity_datagrams, stats.repaired), (1, 1));

    let sent = encode_v2(
        &header(4000),
        &wild_points(4000),
        &mut parity_encoder(2, None),
    );
    let (_, parity) = split(&sent);
    let (frame, stats) = receive(&sent, &[], None);
    assert!(frame.is_some());
    assert_eq!(stats.parity_datagrams, parity.len() as u64);
    assert_eq!(stats.accepted + stats.parity_datagrams, sent.len() as u64);
    assert_eq!((stats.repaired, stats.stale, stats.duplicates), (0, 0, 0));
}

/// Rule: a parity datagram is used only for the frame whose per-frame
/// fields it carries (and its field and camera are checked as a data
/// datagram's).
#[test]
fn a_parity_datagram_of_another_frame_or_field_is_not_used() {
    let pts = wild_points(4000);
    let sent = encode_v2(&header(4000), &pts, &mut parity_encoder(2, None));
    let mut other = header(4000);
    other.capture_time_ns += 1;
    let imposter = encode_v2(&other, &pts, &mut parity_encoder(2, None));
    let mut mixed: Vec<Vec<u8>> = sent.iter().filter(|d| !is_parity(d)).cloned().collect();
    mixed.extend(split(&imposter).1);
    let (frame, stats) = receive(&mixed, &[0], None);
    assert!(frame.is_none());
    assert_eq!(stats.repaired, 0);
    let mut foreign = split(&sent).1.remove(0);
    set_u16(&mut foreign, off::FIELD_ID, 9);
    let mut r = reassembler(0, None, false);
    r.push(&foreign, Instant::now());
    assert_eq!(r.stats().foreign_field, 1);
}

/// Rule: a rebuilt datagram is checked as if received, tag included: a
/// parity that does not fit its group's datagrams repairs nothing.
#[test]
fn a_rebuilt_datagram_that_fails_its_checks_is_not_stored() {
    let pts = wild_points(4000);
    let k = key();
    let sent = encode_v2(&header(4000), &pts, &mut parity_encoder(2, Some(&k)));
    let at = sent.iter().position(|d| is_parity(d)).unwrap();
    let mut bad = sent.clone();
    // A flipped point byte, re-tagged by a key holder: the parity's own
    // tag is right, the rebuilt datagram's is not.
    let p = &mut bad[at];
    p[60] ^= 1;
    let body = p.len() - TAG_LEN;
    let tag = k.tag(&p[..body]);
    p[body..].copy_from_slice(&tag);
    let (frame, stats) = receive(&bad, &[0], Some(k.clone()));
    assert!(frame.is_none());
    assert_eq!((stats.repaired, stats.repair_failed), (0, 1));
    // A length that does not fit the block.
    let mut bad = sent.clone();
    let p = &mut bad[at];
    p[poff::LENGTH_XOR] ^= 0x40;
    let body = p.len() - TAG_LEN;
    let tag = k.tag(&p[..body]);
    p[body..].copy_from_slice(&tag);
    let (_, stats) = receive(&bad, &[0], Some(k));
    assert_eq!((stats.repaired, stats.repair_failed), (0, 1));
}
