//! Text as a calibration TOML. Never a panic; a calibration accepted has
//! valid intrinsics and an orthonormal pose.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pcs_geometry::CalibrationFile;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match CalibrationFile::parse(text) {
        Ok(file) => {
            assert!(file.intrinsics.validate().is_ok());
            assert!(file.pose().is_ok());
        }
        Err(e) => assert!(!e.to_string().is_empty()),
    }
});
