//! Bytes as a PLY file (any encoding). Never a panic; a cloud read has a
//! consistent shape.
//!
//! The check is `pcs_fuzz_checks::ply`, which the `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::ply(data);
});
