//! Text as a crop box / depth range TOML table, and raw bytes as the crop
//! options' numbers. Never a panic; a box that validates is non-empty.
//!
//! The check is `pcs_fuzz_checks::crop_config`, which the `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::crop_config(data);
});
