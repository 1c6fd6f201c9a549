//! Bytes as a PCD file (any encoding). Never a panic; a cloud read has a
//! consistent shape.
//!
//! The check is `pcs_fuzz_checks::pcd`, which the `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::pcd(data);
});
