//! Bytes as a PLY file (any encoding). Never a panic; a cloud read has a
//! consistent shape.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pcs_formats::ply;

fuzz_target!(|data: &[u8]| {
    if let Ok(cloud) = ply::from_bytes(data) {
        assert!(cloud.check_shape().is_ok());
    }
});
