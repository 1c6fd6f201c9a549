//! The targets `recording`, `pcd` and `ply`.

use pcs_formats::recording::RecordingReader;
use pcs_formats::{pcd as pcd_format, ply as ply_format};

/// Bytes as a pcs recording: the header, then every frame until the first
/// error. Never a panic; every frame read has the header's size. Returns
/// the frames read.
pub fn recording(data: &[u8]) -> usize {
    let Ok(mut reader) = RecordingReader::new(data, "fuzz.pcsrec") else {
        return 0;
    };
    let pixels = reader.header().pixels();
    let mut frames = 0;
    while let Ok(Some(frame)) = reader.next_frame() {
        assert_eq!(frame.depth_mm.len(), pixels);
        assert_eq!(frame.colour.len(), pixels);
        frames += 1;
    }
    frames
}

/// Bytes as a PCD file (any encoding), header alone and whole. Never a
/// panic; a cloud read has a consistent shape.
pub fn pcd(data: &[u8]) {
    let _ = pcd_format::parse_header(data);
    if let Ok(cloud) = pcd_format::from_bytes(data) {
        assert!(cloud.check_shape().is_ok());
    }
}

/// Bytes as a PLY file (any encoding). Never a panic; a cloud read has a
/// consistent shape.
pub fn ply(data: &[u8]) {
    if let Ok(cloud) = ply_format::from_bytes(data) {
        assert!(cloud.check_shape().is_ok());
    }
}
