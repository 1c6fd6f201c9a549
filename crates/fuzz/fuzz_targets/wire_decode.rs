//! One buffer as a received datagram: never a panic, and what is accepted
//! obeys every rule of docs/PROTOCOL.md section 7.
//!
//! The check is `pcs_fuzz_checks::wire_decode`, which the `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::wire_decode(data);
});
