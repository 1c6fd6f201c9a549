//! A sequence of datagrams for one camera. Input: records of
//! `[delay_ms: u8][len: u16 LE][len bytes]`; frames time out. Never a panic;
//! every emitted frame has exactly its announced points; memory stays within
//! its bound; every datagram is counted exactly once.
//!
//! The check is `pcs_fuzz_checks::reassembler`, which the `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::reassembler(data);
});
