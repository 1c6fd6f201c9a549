//! Text as a crop box / depth range TOML table, and raw bytes as the crop
//! options' numbers. Never a panic; a box that validates is non-empty.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pcs_geometry::{CropBox, DepthRange};

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(b) = toml::from_str::<CropBox>(text) {
            check(&b);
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
        check(&CropBox::centred(f(0), f(4), f(8), max_height));
    }
});

fn check(b: &CropBox) {
    if b.validate().is_ok() {
        assert!(b.x_min_mm < b.x_max_mm && b.y_min_mm < b.y_max_mm);
        assert!(b.floor_mm < b.z_max_mm());
    }
}
