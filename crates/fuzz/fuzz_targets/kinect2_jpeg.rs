//! Bytes as a Kinect v2 colour JPEG, decoded at full, half and quarter
//! size by pcs's own JPEG decoder: never a panic; a decoded image is
//! 1920 × 1080.
//!
//! The check is `pcs_fuzz_checks::kinect2_jpeg`, which the `mass_fuzz`
//! test of pcs-kinect2-decode runs too.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    pcs_fuzz_checks::kinect2_jpeg(data);
});
