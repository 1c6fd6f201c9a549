//! Text as a calibration TOML. Never a panic; a calibration accepted has
//! valid intrinsics and an orthonormal pose.
//!
//! The check is `pcs_fuzz_checks::calibration`, which the `mass_fuzz` tests run too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::calibration(data);
});
