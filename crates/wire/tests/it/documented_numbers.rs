//! The numbers `docs/PROTOCOL.md` gives for the Rust receiver are the
//! code's: each is written in bold right after a fixed phrase
//! ("remembers the last **8** abandoned sequence numbers"), found here and
//! compared with the constant; and the behaviour those sentences describe
//! (a frame exactly at the timeout has expired, the abandoned memory).

use std::time::{Duration, Instant};

use pcs_wire::{
    ABANDONED_MEMORY, DEFAULT_INCOMPLETE_TIMEOUT, DEFAULT_MAX_FRAMES_IN_PROGRESS, FrameHeader,
    Reassembler, WirePoint, encode_frame,
};

/// The bold number right after `phrase` in `text` (whitespace and line
/// breaks count as one space); the phrase must occur once with a number.
fn documented_number(doc: &str, text: &str, phrase: &str) -> u64 {
    let text = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let marked = format!("{phrase} **");
    let found: Vec<usize> = text.match_indices(&marked).map(|(i, _)| i).collect();
    assert_eq!(
        found.len(),
        1,
        "{doc}: \"{marked}N**\" must occur exactly once, found {} times",
        found.len()
    );
    let rest = &text[found[0] + marked.len()..];
    let number = &rest[..rest.find("**").unwrap_or(rest.len())];
    number
        .parse()
        .unwrap_or_else(|e| panic!("{doc}: \"{phrase} **{number}**\" is not a number: {e}"))
}

#[test]
fn protocol_md_states_the_receivers_numbers() {
    let doc = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/PROTOCOL.md");
    let text = std::fs::read_to_string(doc).unwrap();
    let number = |phrase| documented_number("docs/PROTOCOL.md", &text, phrase);
    assert_eq!(
        number("remembers the last"),
        ABANDONED_MEMORY as u64,
        "abandoned sequence numbers remembered"
    );
    assert_eq!(
        number("incomplete timeout (default"),
        DEFAULT_INCOMPLETE_TIMEOUT.as_millis() as u64,
        "incomplete timeout, ms"
    );
    assert_eq!(
        number("(the Rust receiver:"),
        DEFAULT_MAX_FRAMES_IN_PROGRESS as u64,
        "frames in progress"
    );
}

/// The two datagrams of a 300-point frame of camera 1.
fn two_datagrams(frame_seq: u32) -> [Vec<u8>; 2] {
    let points: Vec<WirePoint> = (0..300)
        .map(|i| WirePoint::new(i as i16, -(i as i16), 150, 0x2d6b))
        .collect();
    let header = FrameHeader {
        camera_id: 1,
        frame_seq,
        capture_time_ns: 1_700_000_000_000_000_000 + u64::from(frame_seq) * 33_333_333,
        sent_time_ns: 1_700_000_000_001_000_000 + u64::from(frame_seq) * 33_333_333,
        points_in_frame: 300,
    };
    let mut out = Vec::new();
    encode_frame::<std::convert::Infallible>(&header, &points, |d| {
        out.push(d.to_vec());
        Ok(())
    })
    .unwrap();
    out.try_into().expect("300 points make two datagrams")
}

#[test]
fn a_frame_exactly_at_the_timeout_has_expired_and_its_late_datagram_is_stale() {
    let t0 = Instant::now();
    let [first, second] = two_datagrams(5);
    let mut just_in_time = Reassembler::new(1);
    assert!(just_in_time.push(&first, t0).is_none());
    let before = t0 + DEFAULT_INCOMPLETE_TIMEOUT - Duration::from_micros(1);
    assert!(just_in_time.push(&second, before).is_some());

    let mut at_timeout = Reassembler::new(1);
    assert!(at_timeout.push(&first, t0).is_none());
    assert!(
        at_timeout
            .push(&second, t0 + DEFAULT_INCOMPLETE_TIMEOUT)
            .is_none()
    );
    let stats = at_timeout.stats();
    assert_eq!((stats.incomplete_frames, stats.stale), (1, 1));
}

#[test]
fn the_last_abandoned_sequence_numbers_are_remembered_until_a_reset() {
    let t0 = Instant::now();
    let step = DEFAULT_INCOMPLETE_TIMEOUT * 2;
    let frames: Vec<_> = (1..=ABANDONED_MEMORY as u32 + 1)
        .map(two_datagrams)
        .collect();
    let mut r = Reassembler::new(1);
    let mut now = t0;
    for [first, _] in &frames {
        r.push(first, now);
        now += step;
    }
    r.expire(now);
    assert_eq!(r.stats().incomplete_frames, frames.len() as u64);
    // The first abandoned frame is forgotten: its late datagram starts it again.
    r.push(&frames[0][1], now);
    assert_eq!((r.frames_in_progress(), r.stats().stale), (1, 0));
    // The second is remembered: stale.
    r.push(&frames[1][1], now);
    assert_eq!((r.frames_in_progress(), r.stats().stale), (1, 1));
    // A reset (what a publisher restart does) forgets them all.
    r.reset();
    r.push(&frames[2][1], now);
    assert_eq!((r.frames_in_progress(), r.stats().stale), (1, 1));
}
