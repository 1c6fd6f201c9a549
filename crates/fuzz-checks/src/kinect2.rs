//! The target `kinect2_jpeg`.

use pcs_kinect2_decode::{ColourDecoder, ColourScale};

/// Bytes as a Kinect v2 colour JPEG, decoded at each scale. Never a panic;
/// a decoded image is the Kinect's 1920 × 1080 and every corner pixel can
/// be read. Returns how many scales decoded it.
pub fn kinect2_jpeg(data: &[u8]) -> usize {
    let mut decoded = 0;
    for scale in [ColourScale::Full, ColourScale::Half, ColourScale::Quarter] {
        let mut decoder = ColourDecoder::with_scale(scale);
        if let Ok(image) = decoder.decode(data) {
            for (x, y) in [(0, 0), (1919, 0), (0, 1079), (1919, 1079)] {
                assert_eq!(image.bgrx(x, y)[3], 255, "{scale:?}: pixel ({x}, {y})");
            }
            decoded += 1;
        }
    }
    decoded
}
