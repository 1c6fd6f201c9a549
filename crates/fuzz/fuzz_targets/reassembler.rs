//! A sequence of datagrams for one camera. Input: records of
//! `[delay_ms: u8][len: u16 LE][len bytes]`. Never a panic; every emitted
//! frame has exactly its announced points; memory stays within its bound;
//! every datagram is counted exactly once.
#![no_main]

use std::time::{Duration, Instant};

use libfuzzer_sys::fuzz_target;
use pcs_wire::{Reassembler, ReassemblerConfig};

fuzz_target!(|data: &[u8]| {
    let mut config = ReassemblerConfig::new(1);
    // Small, so a fuzzer can fill and evict slots.
    config.max_points_in_frame = 2000;
    config.incomplete_timeout = Duration::from_millis(100);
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
});
