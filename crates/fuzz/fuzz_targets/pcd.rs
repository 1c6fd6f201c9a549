//! Bytes as a PCD file (any encoding). Never a panic; a cloud read has a
//! consistent shape.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pcs_formats::pcd;

fuzz_target!(|data: &[u8]| {
    let _ = pcd::parse_header(data);
    if let Ok(cloud) = pcd::from_bytes(data) {
        assert!(cloud.check_shape().is_ok());
    }
});
