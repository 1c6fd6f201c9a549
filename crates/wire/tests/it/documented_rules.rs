//! The receiver behaviour `docs/PROTOCOL.md` states beside its numbers: a
//! frame exactly at the timeout has expired, and the last abandoned
//! sequence numbers are remembered until a reset. (The numbers themselves
//! are checked against the constants in `pcs-tests`,
//! `tests/src/documented_numbers.rs`.)

use std::time::{Duration, Instant};

use pcs_wire::{
    ABANDONED_MEMORY, DEFAULT_INCOMPLETE_TIMEOUT, FrameHeader, Reassembler, WirePoint, encode_frame,
};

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
