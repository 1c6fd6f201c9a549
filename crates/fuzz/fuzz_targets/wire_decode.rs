//! One buffer as a received datagram: never a panic, and what is accepted
//! obeys every rule of docs/PROTOCOL.md section 7.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pcs_wire::{HEADER_LEN, MAX_POINTS_PER_DATAGRAM, POINT_LEN, decode};

fuzz_target!(|data: &[u8]| {
    if let Ok(d) = decode(data) {
        let h = d.header();
        let n = usize::from(h.points_in_datagram);
        assert!(n <= MAX_POINTS_PER_DATAGRAM);
        assert_eq!(data.len(), HEADER_LEN + n * POINT_LEN);
        assert!(h.datagram_index < h.datagram_count);
        assert_eq!(d.points().count(), n);
        assert!(u64::from(h.first_point) + n as u64 <= u64::from(h.frame.points_in_frame));
    }
});
