//! The targets `calibration` and `crop_config`.

use pcs_geometry::{CalibrationFile, CropBox, DepthRange};

/// Bytes as a calibration TOML (nothing to check if they are not UTF-8).
/// Never a panic; a file accepted has valid intrinsics and an orthonormal
/// pose, and a rejection says why.
pub fn calibration(data: &[u8]) {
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
}

/// Text as a crop box and as a depth range TOML table, and the first 16
/// bytes as the crop options' numbers (length, width, floor, and max height
/// if a byte follows). Never a panic; what validates is consistent.
pub fn crop_config(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(b) = toml::from_str::<CropBox>(text) {
            crop_box(&b);
        }
        if let Ok(r) = toml::from_str::<DepthRange>(text)
            && r.validate().is_ok()
        {
            assert!(0 < r.min_mm && r.min_mm < r.max_mm);
        }
    }
    if let Some((nums, rest)) = data.split_first_chunk::<16>() {
        let f = |i: usize| f32::from_le_bytes([nums[i], nums[i + 1], nums[i + 2], nums[i + 3]]);
        let max_height = rest.first().map(|_| f(12));
        crop_box(&CropBox::centred(f(0), f(4), f(8), max_height));
    }
}

/// A box that validates is non-empty, has its floor below its top, and fits
/// the wire's 16-bit millimetres.
pub fn crop_box(b: &CropBox) {
    if b.validate().is_ok() {
        assert!(b.x_min_mm < b.x_max_mm && b.y_min_mm < b.y_max_mm);
        assert!(b.floor_mm < b.z_max_mm());
        assert!(b.x_max_mm.abs() <= 32767.0 && b.z_max_mm().is_finite());
    }
}
