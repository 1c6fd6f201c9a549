//! One buffer made a version-2 or a parity datagram (its first byte says
//! which; magic and version are written over its first 5 bytes): never a
//! panic, and each decoder accepts exactly what docs/PROTOCOL.md sections
//! 18 and 25 allow.
//!
//! The check is `pcs_fuzz_checks::wire_decode_v2_or_parity`, which the
//! `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::wire_decode_v2_or_parity(data);
});
