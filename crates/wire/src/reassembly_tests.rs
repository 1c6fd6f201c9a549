//! Reassembly rules, one scenario per test.

use std::convert::Infallible;
use std::time::{Duration, Instant};

use crate::*;

const CAM: u16 = 2;
const BASE_NS: u64 = 1_700_000_000_000_000_000;
/// 33 ms between frames, as from a 30 fps camera.
const FRAME_NS: u64 = 33_333_333;

struct Frame {
    header: FrameHeader,
    points: Vec<WirePoint>,
    datagrams: Vec<Vec<u8>>,
}

/// Frame `seq` of camera CAM with `n` points tagged by seq and index.
fn frame(seq: u32, n: usize) -> Frame {
    frame_at(seq, n, BASE_NS + u64::from(seq) * FRAME_NS)
}

fn frame_at(seq: u32, n: usize, capture_time_ns: u64) -> Frame {
    let header = FrameHeader {
        camera_id: CAM,
        frame_seq: seq,
        capture_time_ns,
        sent_time_ns: capture_time_ns + 4_000_000,
        points_in_frame: n as u32,
    };
    let points: Vec<WirePoint> = (0..n)
        .map(|i| WirePoint::new(seq as i16, i as i16, (i % 97) as i16, (i as u16) & 0x7fff))
        .collect();
    let mut datagrams = Vec::new();
    encode_frame(&header, &points, |d| {
        datagrams.push(d.to_vec());
        Ok::<(), Infallible>(())
    })
    .unwrap();
    Frame {
        header,
        points,
        datagrams,
    }
}

fn ms(t0: Instant, ms: u64) -> Instant {
    t0 + Duration::from_millis(ms)
}

/// Pushes all datagrams at `now`; returns the frames completed.
fn push_all<'a>(
    r: &mut Reassembler,
    datagrams: impl IntoIterator<Item = &'a Vec<u8>>,
    now: Instant,
) -> Vec<CompletedFrame> {
    datagrams
        .into_iter()
        .filter_map(|d| r.push(d, now))
        .collect()
}

fn assert_is(done: &CompletedFrame, f: &Frame) {
    assert_eq!(done.header, f.header);
    assert_eq!(done.points, f.points);
}

/// Deterministic shuffle (xorshift), so failures reproduce.
fn shuffle<T>(v: &mut [T], mut seed: u64) {
    for i in (1..v.len()).rev() {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        v.swap(i, (seed % (i as u64 + 1)) as usize);
    }
}

#[test]
fn frames_of_every_size_complete_in_order() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    for (seq, n) in [(1, 0), (2, 1), (3, 178), (4, 179), (5, 10_000)] {
        let f = frame(seq, n);
        let (last, rest) = f.datagrams.split_last().unwrap();
        assert!(
            push_all(&mut r, rest, t0).is_empty(),
            "not before the last datagram"
        );
        let done = r.push(last, t0).expect("complete on last datagram");
        assert_is(&done, &f);
        assert_eq!(done.first_datagram_at, t0);
    }
    let s = r.stats();
    assert_eq!(s.frames_completed, 5);
    assert_eq!(s.missed_frames, 0);
    assert_eq!(s.incomplete_frames, 0);
    assert_eq!(s.accepted, s.datagrams);
    assert_eq!(r.frames_in_progress(), 0);
    assert_eq!(r.last_emitted_seq(), Some(5));
}

#[test]
fn shuffled_datagrams() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f = frame(10, 10_000);
    let mut order: Vec<&Vec<u8>> = f.datagrams.iter().collect();
    shuffle(&mut order, 0x1234_5678);
    let done = push_all(&mut r, order, t0);
    assert_eq!(done.len(), 1);
    assert_is(&done[0], &f);
}

#[test]
fn duplicates_are_ignored_and_counted() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f = frame(1, 600); // 4 datagrams
    let doubled: Vec<&Vec<u8>> = f.datagrams[..3]
        .iter()
        .flat_map(|d| [d, d])
        .chain(&f.datagrams[3..])
        .collect();
    let done = push_all(&mut r, doubled, t0);
    assert_eq!(done.len(), 1);
    assert_is(&done[0], &f);
    assert_eq!(r.stats().duplicates, 3);
    // After completion a repeat is stale, not a new frame.
    assert!(r.push(&f.datagrams[0], t0).is_none());
    assert_eq!(r.stats().stale, 1);
    assert_eq!(r.frames_in_progress(), 0);
}

#[test]
fn missing_datagram_times_out_and_next_frame_is_fine() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f0 = frame(0, 10);
    assert_eq!(push_all(&mut r, &f0.datagrams, t0).len(), 1);

    let f1 = frame(1, 1000); // 6 datagrams, index 2 lost
    let mut partial = f1.datagrams.clone();
    let lost = partial.remove(2);
    assert!(push_all(&mut r, &partial, ms(t0, 1)).is_empty());
    assert_eq!(r.frames_in_progress(), 1);
    r.expire(ms(t0, 100));
    assert_eq!(
        r.frames_in_progress(),
        1,
        "not yet: timeout counts from the first datagram"
    );
    r.expire(ms(t0, 101));
    assert_eq!(r.frames_in_progress(), 0);
    assert_eq!(r.stats().incomplete_frames, 1);
    assert_eq!(r.stats().lost_datagrams, 1);

    // The late datagram must not restart the abandoned frame.
    assert!(r.push(&lost, ms(t0, 102)).is_none());
    assert_eq!(r.frames_in_progress(), 0);
    assert_eq!(r.stats().stale, 1);

    let f2 = frame(2, 1000);
    let done = push_all(&mut r, &f2.datagrams, ms(t0, 110));
    assert_eq!(done.len(), 1);
    assert_is(&done[0], &f2);
    assert_eq!(r.stats().missed_frames, 1);
    assert_eq!(r.stats().incomplete_frames, 1);
}

#[test]
fn push_also_expires() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f1 = frame(1, 400);
    r.push(&f1.datagrams[0], t0);
    let f2 = frame(2, 1);
    let done = r.push(&f2.datagrams[0], ms(t0, 150));
    assert!(done.is_some());
    assert_eq!(r.stats().incomplete_frames, 1);
    assert_eq!(r.stats().lost_datagrams, 2);
}

#[test]
fn newer_complete_frame_abandons_older_in_progress() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f1 = frame(1, 1000);
    let f2 = frame(2, 1000);
    push_all(&mut r, &f1.datagrams[..5], t0);
    let done = push_all(&mut r, &f2.datagrams, t0);
    assert_eq!(done.len(), 1);
    assert_is(&done[0], &f2);
    assert_eq!(r.stats().incomplete_frames, 1);
    assert_eq!(r.stats().lost_datagrams, 1);
    // Frame 1's last datagram is now stale.
    assert!(r.push(&f1.datagrams[5], t0).is_none());
    assert_eq!(r.stats().stale, 1);
    assert_eq!(r.stats().missed_frames, 0, "nothing emitted before frame 2");
}

#[test]
fn interleaved_frames_all_complete() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let frames: Vec<Frame> = (1..=3).map(|s| frame(s, 500)).collect();
    let mut order = Vec::new();
    for i in 0..3 {
        for f in &frames {
            order.push(&f.datagrams[i]);
        }
    }
    let done = push_all(&mut r, order, t0);
    assert_eq!(done.len(), 3);
    for (d, f) in done.iter().zip(&frames) {
        assert_is(d, f);
    }
    assert_eq!(r.stats().incomplete_frames, 0);
}

#[test]
fn inconsistent_datagram_does_not_corrupt_frame() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f = frame(7, 400);
    // Same seq, different capture time: e.g. from a restarted publisher.
    let other = frame_at(7, 400, BASE_NS + 1);
    assert!(r.push(&f.datagrams[0], t0).is_none());
    for d in &other.datagrams {
        assert!(r.push(d, t0).is_none());
    }
    assert_eq!(r.stats().inconsistent, 3);
    let other_count = frame_at(7, 100, f.header.capture_time_ns);
    assert!(r.push(&other_count.datagrams[0], t0).is_none());
    assert_eq!(r.stats().inconsistent, 4);
    let done = push_all(&mut r, &f.datagrams[1..], t0);
    assert_eq!(done.len(), 1);
    assert_is(&done[0], &f);
}

#[test]
fn stale_old_frame_is_dropped() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f5 = frame(5, 300);
    let f4 = frame(4, 300);
    assert_eq!(push_all(&mut r, &f5.datagrams, t0).len(), 1);
    assert!(push_all(&mut r, &f4.datagrams, t0).is_empty());
    assert_eq!(r.stats().stale, 2);
    assert_eq!(r.stats().stream_restarts, 0);
    assert_eq!(r.frames_in_progress(), 0);
}

#[test]
fn foreign_camera_and_too_large_are_rejected() {
    let t0 = Instant::now();
    let mut config = ReassemblerConfig::new(CAM);
    config.max_points_in_frame = 1000;
    let mut r = Reassembler::with_config(config);
    let mut foreign = frame(1, 10);
    foreign.header.camera_id = CAM + 1;
    let mut dg = Vec::new();
    encode_frame(&foreign.header, &foreign.points, |d| {
        dg = d.to_vec();
        Ok::<(), Infallible>(())
    })
    .unwrap();
    assert!(r.push(&dg, t0).is_none());
    assert_eq!(r.stats().foreign_camera, 1);

    let big = frame(1, 1001);
    assert!(push_all(&mut r, &big.datagrams, t0).is_empty());
    assert_eq!(r.stats().too_large, big.datagrams.len() as u64);
    assert_eq!(r.frames_in_progress(), 0);
    let ok = frame(2, 1000);
    assert_eq!(push_all(&mut r, &ok.datagrams, t0).len(), 1);
}

#[test]
fn decode_errors_are_counted_by_kind() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    r.push(b"", t0);
    r.push(b"XXXXXXXX", t0);
    let mut v3 = frame(1, 1).datagrams.remove(0);
    v3[4] = 3;
    r.push(&v3, t0);
    let mut short = frame(1, 1).datagrams.remove(0);
    short.pop();
    r.push(&short, t0);
    let e = r.stats().decode_errors;
    assert_eq!(e.too_short, 1);
    assert_eq!(e.bad_magic, 1);
    assert_eq!(e.unsupported_version, 1);
    assert_eq!(e.length_mismatch, 1);
    assert_eq!(e.get(DecodeErrorKind::BadMagic), 1);
    assert_eq!(e.total(), 4);
    assert_eq!(r.stats().datagrams, 4);
    assert_eq!(r.stats().accepted, 0);
}

#[test]
fn full_slots_evict_the_oldest_frame() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let frames: Vec<Frame> = (10..=14).map(|s| frame(s, 400)).collect();
    // Start 10..=13: fills the 4 slots.
    for f in &frames[..4] {
        assert!(r.push(&f.datagrams[0], t0).is_none());
    }
    assert_eq!(r.frames_in_progress(), DEFAULT_MAX_FRAMES_IN_PROGRESS);
    // Frame 14 evicts frame 10 (the oldest), which had 1 of 3 datagrams.
    assert!(r.push(&frames[4].datagrams[0], t0).is_none());
    assert_eq!(r.frames_in_progress(), 4);
    assert_eq!(r.stats().incomplete_frames, 1);
    assert_eq!(r.stats().lost_datagrams, 2);
    // A frame older than every one in progress does not evict a newer one.
    let f9 = frame(9, 400);
    assert!(r.push(&f9.datagrams[0], t0).is_none());
    assert_eq!(r.stats().stale, 1);
    assert_eq!(r.stats().incomplete_frames, 1);
    // Frames 11..=14 can still complete.
    let done = push_all(
        &mut r,
        frames[1..].iter().flat_map(|f| &f.datagrams[1..]),
        t0,
    );
    assert_eq!(done.len(), 4);
    for (d, f) in done.iter().zip(&frames[1..]) {
        assert_is(d, f);
    }
}

#[test]
fn sequence_wraps_around() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let seqs = [u32::MAX - 2, u32::MAX - 1, u32::MAX, 0, 1, 2];
    for (k, &seq) in seqs.iter().enumerate() {
        let f = frame_at(seq, 200, BASE_NS + k as u64 * FRAME_NS);
        let done = push_all(&mut r, &f.datagrams, t0);
        assert_eq!(done.len(), 1, "seq {seq}");
        assert_is(&done[0], &f);
    }
    assert_eq!(r.stats().missed_frames, 0);
    assert_eq!(r.stats().stream_restarts, 0);
    // u32::MAX is older than 2 across the wrap.
    let old = frame_at(u32::MAX, 200, BASE_NS + 2 * FRAME_NS);
    assert!(push_all(&mut r, &old.datagrams, t0).is_empty());
    assert_eq!(r.stats().stale, 2);
    // A gap across the wrap is counted as missed frames.
    let f = frame_at(5, 1, BASE_NS + 9 * FRAME_NS);
    assert!(r.push(&f.datagrams[0], t0).is_some());
    assert_eq!(r.stats().missed_frames, 2);
    assert!(seq_is_newer(0, u32::MAX));
    assert!(!seq_is_newer(u32::MAX, 0));
    assert!(!seq_is_newer(7, 7));
}

#[test]
fn publisher_restart_from_zero_is_detected() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let before = frame(5000, 300);
    assert_eq!(push_all(&mut r, &before.datagrams, t0).len(), 1);
    // Restarted publisher: seq back to 0, capture time later.
    let after = frame_at(0, 300, before.header.capture_time_ns + 2_000_000_000);
    let done = push_all(&mut r, &after.datagrams, t0);
    assert_eq!(done.len(), 1);
    assert_is(&done[0], &after);
    assert_eq!(r.stats().stream_restarts, 1);
    assert_eq!(r.stats().missed_frames, 0);
    assert_eq!(r.stats().stale, 0);
    let next = frame_at(1, 1, after.header.capture_time_ns + FRAME_NS);
    assert!(r.push(&next.datagrams[0], t0).is_some());
    assert_eq!(r.stats().stream_restarts, 1);
}

#[test]
fn quick_restart_with_small_backward_step_is_detected_by_capture_time() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let before = frame(10, 5);
    assert!(r.push(&before.datagrams[0], t0).is_some());
    let after = frame_at(3, 5, before.header.capture_time_ns + 1);
    assert!(r.push(&after.datagrams[0], t0).is_some());
    assert_eq!(r.stats().stream_restarts, 1);
    // Same seq and capture time as the frame emitted: just stale.
    assert!(r.push(&after.datagrams[0], t0).is_none());
    assert_eq!(r.stats().stale, 1);
    assert_eq!(r.stats().stream_restarts, 1);
}

#[test]
fn big_jump_with_old_capture_time_is_a_restart_only_after_silence() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let before = frame(100_000, 5);
    assert!(r.push(&before.datagrams[0], t0).is_some());
    // Backwards by more than the restart gap, capture clock stepped back:
    // while the stream is live this is what a replay looks like, so stale.
    let back = frame_at(0, 5, BASE_NS);
    assert!(r.push(&back.datagrams[0], ms(t0, 999)).is_none());
    assert_eq!(r.stats().stale, 1);
    assert_eq!(r.stats().stream_restarts, 0);
    // After a silence the same jump is a publisher whose clock stepped back.
    let silent = t0 + RESTART_AFTER_SILENCE;
    assert!(r.push(&back.datagrams[0], silent).is_some());
    assert_eq!(r.stats().stream_restarts, 1);
    // Forwards by more than the gap: also a restart, not 2000 missed frames.
    let fwd = frame_at(2001, 5, BASE_NS + FRAME_NS);
    assert!(r.push(&fwd.datagrams[0], silent).is_some());
    assert_eq!(r.stats().stream_restarts, 2);
    assert_eq!(r.stats().missed_frames, 0);
    // Exactly at the gap is still the same stream.
    let at_gap = frame_at(2001 + DEFAULT_RESTART_SEQ_GAP, 5, BASE_NS + 2 * FRAME_NS);
    assert!(r.push(&at_gap.datagrams[0], silent).is_some());
    assert_eq!(r.stats().stream_restarts, 2);
    assert_eq!(
        r.stats().missed_frames,
        u64::from(DEFAULT_RESTART_SEQ_GAP - 1)
    );
}

#[test]
fn replayed_old_frames_stay_stale_while_the_stream_is_live() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let old: Vec<Frame> = (10..13).map(|s| frame(s, 400)).collect();
    for f in &old {
        assert_eq!(push_all(&mut r, &f.datagrams, t0).len(), 1);
    }
    // The live stream is far ahead (its jump was a restart).
    let live = frame(5_000, 400);
    assert_eq!(push_all(&mut r, &live.datagrams, ms(t0, 10)).len(), 1);
    assert_eq!(r.stats().stream_restarts, 1);
    // Both near (within the restart gap) and far replays are stale.
    let mut replayed = 0;
    for (k, f) in old.iter().chain([&frame(4_990, 400)]).enumerate() {
        replayed += f.datagrams.len() as u64;
        assert!(push_all(&mut r, &f.datagrams, ms(t0, 20 + k as u64)).is_empty());
    }
    assert_eq!(r.stats().stale, replayed);
    assert_eq!(r.stats().stream_restarts, 1);
    let next = frame(5_001, 400);
    assert_eq!(push_all(&mut r, &next.datagrams, ms(t0, 40)).len(), 1);
}

#[test]
fn buffers_stay_within_the_bound() {
    let t0 = Instant::now();
    let mut config = ReassemblerConfig::new(CAM);
    config.max_points_in_frame = 1000;
    let mut r = Reassembler::with_config(config);
    assert_eq!(
        r.max_buffered_points(),
        2 * DEFAULT_MAX_FRAMES_IN_PROGRESS * 1000
    );
    // Growing frames: resize alone would double capacities past the limit.
    for (k, n) in [1usize, 300, 599, 1000, 1000, 700, 1000]
        .into_iter()
        .enumerate()
    {
        let f = frame(k as u32 + 1, n);
        let mut done = push_all(&mut r, &f.datagrams, t0);
        assert_eq!(done.len(), 1);
        r.recycle(done.remove(0).points);
        assert!(r.buffered_points() <= r.max_buffered_points());
        // Start frames that never complete, filling every slot.
        for j in 0..DEFAULT_MAX_FRAMES_IN_PROGRESS as u32 {
            let g = frame(k as u32 * 10 + 100 + j, 1000);
            r.push(&g.datagrams[0], t0);
        }
        assert!(r.buffered_points() <= r.max_buffered_points());
        r.reset();
    }
    // A buffer bigger than any accepted frame is not kept.
    r.recycle(Vec::with_capacity(5000));
    assert!(r.buffered_points() <= r.max_buffered_points());
}

#[test]
fn restart_abandons_frames_in_progress() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    assert!(r.push(&frame(50, 1).datagrams[0], t0).is_some());
    r.push(&frame(51, 400).datagrams[0], t0);
    let after = frame_at(0, 1, BASE_NS + 100 * FRAME_NS);
    assert!(r.push(&after.datagrams[0], t0).is_some());
    assert_eq!(r.stats().stream_restarts, 1);
    assert_eq!(r.stats().incomplete_frames, 1);
    assert_eq!(r.stats().lost_datagrams, 2);
}

#[test]
fn buffers_are_reused() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f1 = frame(1, 1000);
    let done = push_all(&mut r, &f1.datagrams, t0).remove(0);
    let ptr = done.points.as_ptr();
    r.recycle(done.points);
    let f2 = frame(2, 900);
    let done = push_all(&mut r, &f2.datagrams, t0).remove(0);
    assert_eq!(done.points.as_ptr(), ptr, "recycled buffer reused");
    assert_is(&done, &f2);
}

#[test]
fn at_least_one_slot() {
    let t0 = Instant::now();
    let mut config = ReassemblerConfig::new(CAM);
    config.max_frames_in_progress = 0;
    let mut r = Reassembler::with_config(config);
    assert_eq!(r.config().max_frames_in_progress, 1);
    let f = frame(1, 400);
    assert_eq!(push_all(&mut r, &f.datagrams, t0).len(), 1);
}

// Partial frames (docs/PROTOCOL.md, "Partial frames"): receiver rules with
// `deliver_partial` on.

fn partial_reassembler() -> Reassembler {
    Reassembler::with_config(ReassemblerConfig {
        deliver_partial: true,
        ..ReassemblerConfig::new(CAM)
    })
}

/// The points of frame `f` without those of the datagrams in `missing`.
fn points_without(f: &Frame, missing: &[usize]) -> Vec<WirePoint> {
    f.points
        .chunks(MAX_POINTS_PER_DATAGRAM)
        .enumerate()
        .filter(|(k, _)| !missing.contains(k))
        .flat_map(|(_, c)| c.iter().copied())
        .collect()
}

#[test]
fn partial_frame_is_delivered_when_the_next_frame_completes() {
    let t0 = Instant::now();
    let mut r = partial_reassembler();
    let f1 = frame(1, 1000); // 6 datagrams
    let f2 = frame(2, 1000);
    let lossy: Vec<&Vec<u8>> = f1
        .datagrams
        .iter()
        .enumerate()
        .filter(|&(k, _)| k != 2)
        .map(|(_, d)| d)
        .collect();
    assert!(push_all(&mut r, lossy, t0).is_empty());
    assert!(
        r.pop_partial().is_none(),
        "not while frame 1 may still complete"
    );
    let done = push_all(&mut r, &f2.datagrams, ms(t0, 33));
    assert_eq!(done.len(), 1);
    // Frame 1 waits, older than the frame push returned; take it first.
    let partial = r.pop_partial().expect("frame 1 delivered partially");
    assert!(r.pop_partial().is_none());
    assert_eq!(partial.header, f1.header);
    assert!(partial.is_partial());
    assert_eq!(partial.points, points_without(&f1, &[2]));
    assert_eq!(partial.first_datagram_at, t0);
    assert_is(&done[0], &f2);
    assert!(!done[0].is_partial());
    let s = r.stats();
    assert_eq!((s.frames_completed, s.partial_frames), (1, 1));
    assert_eq!((s.incomplete_frames, s.lost_datagrams), (1, 1));
    assert_eq!(s.missed_frames, 0, "a partial frame is not a missed one");
    assert_eq!((s.points_announced, s.points_delivered), (2000, 2000 - 178));
}

#[test]
fn partial_frame_is_delivered_when_the_timeout_passes() {
    let t0 = Instant::now();
    let mut r = partial_reassembler();
    let f = frame(7, 500); // 178 + 178 + 144
    push_all(&mut r, &f.datagrams[..2], t0);
    r.expire(ms(t0, 99));
    assert!(r.pop_partial().is_none(), "not before the timeout");
    r.expire(ms(t0, 100));
    let partial = r.pop_partial().expect("delivered at the timeout");
    assert_eq!(partial.points, points_without(&f, &[2]));
    assert_eq!(r.last_emitted_seq(), Some(7));
    assert_eq!(r.frames_in_progress(), 0);
}

#[test]
fn partial_fraction_is_points_received_over_points_in_frame() {
    let t0 = Instant::now();
    let mut r = partial_reassembler();
    // 500 points: datagrams of 178, 178 and 144; only the last arrives.
    let f = frame(3, 500);
    r.push(&f.datagrams[2], t0);
    r.expire(ms(t0, 100));
    let partial = r.pop_partial().unwrap();
    assert_eq!(partial.points.len(), 144);
    assert_eq!(partial.received_fraction(), 144.0 / 500.0);
    assert_eq!(partial.points, f.points[356..].to_vec());
    // A complete frame's fraction is 1, an empty one's too.
    let full = push_all(&mut r, &frame(4, 500).datagrams, ms(t0, 110));
    assert_eq!(full[0].received_fraction(), 1.0);
    let empty = push_all(&mut r, &frame(5, 0).datagrams, ms(t0, 120));
    assert_eq!(empty[0].received_fraction(), 1.0);
    assert!(!empty[0].is_partial());
}

#[test]
fn late_datagrams_of_a_partial_frame_are_stale_not_a_second_delivery() {
    let t0 = Instant::now();
    let mut r = partial_reassembler();
    let f = frame(9, 1000);
    let (late, early) = f.datagrams.split_last().unwrap();
    push_all(&mut r, early, t0);
    r.expire(ms(t0, 100));
    assert!(r.pop_partial().is_some());
    // More frames than ABANDONED_MEMORY go out partially (none completes),
    // then frame 9's missing datagram and repeats of the others arrive.
    let mut t = 100;
    for seq in 10..30 {
        r.push(&frame(seq, 400).datagrams[0], ms(t0, t));
        t += 100;
        r.expire(ms(t0, t));
        assert_eq!(r.pop_partial().map(|p| p.header.frame_seq), Some(seq));
    }
    let stale_before = r.stats().stale;
    assert!(r.push(late, ms(t0, t)).is_none());
    assert!(push_all(&mut r, early, ms(t0, t)).is_empty());
    r.expire(ms(t0, t + 100));
    assert!(r.pop_partial().is_none(), "frame 9 delivered a second time");
    assert_eq!(r.frames_in_progress(), 0);
    assert_eq!(r.stats().stale - stale_before, f.datagrams.len() as u64);
    assert_eq!(r.stats().partial_frames, 21);
}

#[test]
fn partial_frames_are_delivered_in_sequence_order() {
    let t0 = Instant::now();
    let mut r = partial_reassembler();
    // Frame 2's first datagram arrives before frame 1's, so 2 times out
    // first; 1 must still go out before it (and never after).
    let (f1, f2) = (frame(1, 400), frame(2, 400));
    r.push(&f2.datagrams[0], t0);
    r.push(&f1.datagrams[0], ms(t0, 50));
    r.expire(ms(t0, 100));
    let seqs: Vec<u32> = std::iter::from_fn(|| r.pop_partial())
        .map(|p| p.header.frame_seq)
        .collect();
    assert_eq!(seqs, [1, 2]);
    assert!(r.push(&f1.datagrams[1], ms(t0, 101)).is_none());
    assert!(r.pop_partial().is_none());
}

#[test]
fn partial_frames_not_taken_stay_within_the_bound() {
    let t0 = Instant::now();
    let mut r = Reassembler::with_config(ReassemblerConfig {
        deliver_partial: true,
        max_points_in_frame: 10_000,
        ..ReassemblerConfig::new(CAM)
    });
    // A caller that never takes partial frames, and hands buffers back.
    for k in 1..100u32 {
        let now = ms(t0, u64::from(k));
        push_all(&mut r, &frame(2 * k, 10_000).datagrams[1..], now);
        let done = push_all(&mut r, &frame(2 * k + 1, 1).datagrams, now);
        assert_eq!(done.len(), 1);
        for d in done {
            r.recycle(d.points);
        }
        assert!(r.buffered_points() <= r.max_buffered_points());
    }
    assert_eq!(r.stats().frames_completed, 99);
    let waiting: Vec<u32> = std::iter::from_fn(|| r.pop_partial())
        .map(|p| p.header.frame_seq)
        .collect();
    // The newest wait; the oldest were dropped and are not counted delivered.
    assert_eq!(waiting, [192, 194, 196, 198]);
    assert_eq!(r.stats().partial_frames, 4);
}

#[test]
fn without_deliver_partial_incomplete_frames_are_dropped() {
    let t0 = Instant::now();
    let mut r = Reassembler::new(CAM);
    let f1 = frame(1, 1000);
    push_all(&mut r, &f1.datagrams[1..], t0);
    assert_eq!(push_all(&mut r, &frame(2, 10).datagrams, t0).len(), 1);
    r.expire(ms(t0, 1000));
    assert!(r.pop_partial().is_none());
    let s = r.stats();
    assert_eq!((s.partial_frames, s.incomplete_frames), (0, 1));
    assert_eq!((s.points_announced, s.points_delivered), (1010, 10));
}

/// Two frames exactly 2^31 apart are neither newer nor older than each
/// other (section 10), so no delivery order holds between them: the second
/// to arrive is dropped as stale instead of being assembled beside the
/// first.
#[test]
fn a_frame_half_the_sequence_space_from_one_in_progress_is_stale() {
    let t0 = Instant::now();
    let mut r = Reassembler::with_config(ReassemblerConfig {
        deliver_partial: true,
        ..ReassemblerConfig::new(CAM)
    });
    let a = frame(1, 400);
    let b = frame(1 + (1 << 31), 400);
    assert!(r.push(&a.datagrams[0], t0).is_none());
    assert!(r.push(&b.datagrams[0], t0).is_none());
    assert_eq!(r.stats().stale, 1);
    assert_eq!(r.frames_in_progress(), 1);
    r.expire(ms(t0, 100));
    let partial = r.pop_partial().expect("frame 1, partially");
    assert_eq!(partial.header.frame_seq, 1);
    assert!(r.pop_partial().is_none());
}
