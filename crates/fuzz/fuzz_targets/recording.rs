//! Bytes as a pcs recording: header, then every frame until the first
//! error. Never a panic; frames read have the header's size.
//!
//! The check is `pcs_fuzz_checks::recording`, which the `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::recording(data);
});
