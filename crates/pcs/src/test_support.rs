//! What the binary's unit tests share.

use std::path::{Path, PathBuf};

use pcs_formats::kinect2_raw::{RawFrameInfo, RawHeader, RawRecordingWriter};
use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};

/// A fresh folder `pcs_TAG_PID` in the temporary folder.
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pcs_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A raw Kinect v2 recording at `file` of a synthetic camera from `seed`:
/// `frames` frames of one synthetic packet, each with `jpeg` (empty: no
/// colour). Returns the camera and the packet.
pub fn write_raw_recording(
    file: &Path,
    seed: u64,
    frames: usize,
    jpeg: &[u8],
) -> (RawHeader, Vec<u8>) {
    let camera = pcs_acquire::kinect2::raw::synthetic_camera(1, seed);
    let packet = synthetic_packet(&synthetic_tables(seed), 1);
    let mut w = RawRecordingWriter::create(file, &camera, false).unwrap();
    for _ in 0..frames {
        w.append(&RawFrameInfo::default(), &packet, jpeg).unwrap();
    }
    w.finish().unwrap();
    (camera, packet)
}
