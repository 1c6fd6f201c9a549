//! Writes a raw Kinect v2 recording of synthetic packets, to try the raw
//! replay without a Kinect v2:
//!
//! ```sh
//! cargo run --release -p pcs-acquire --example synthetic_raw_recording -- OUT.pcsraw FRAMES [JPEG]
//! pcs acquire --camera 1 --source replay --recording OUT.pcsraw
//! ```
//!
//! The camera is `pcs_kinect2_decode::synthetic`'s of seed 1, frame i its
//! packet of seed i, 30 fps; every frame gets the JPEG file given (a
//! 1920 × 1080 colour JPEG, e.g. `acquire/tests/fixtures/colour-1920x1080.jpg`),
//! or none.

use pcs_acquire::kinect2::raw::synthetic_camera;
use pcs_formats::kinect2_raw::{RawFrameInfo, RawRecordingWriter};
use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(out), Some(frames)) = (args.first(), args.get(1)) else {
        return Err("usage: synthetic_raw_recording OUT.pcsraw FRAMES [JPEG]".into());
    };
    let frames: u64 = frames
        .parse()
        .map_err(|e| format!("FRAMES {frames}: {e}"))?;
    let jpeg = match args.get(2) {
        Some(path) => std::fs::read(path).map_err(|e| format!("JPEG {path}: {e}"))?,
        None => Vec::new(),
    };
    let camera = synthetic_camera(1, 1);
    let tables = synthetic_tables(1);
    let mut writer = RawRecordingWriter::create(out, &camera, false)?;
    let start_ns = pcs_metrics::now_ns();
    for i in 0..frames {
        let info = RawFrameInfo {
            seq: i,
            capture_time_ns: start_ns + i * 33_333_333,
            depth_timestamp: (267 * i) as u32,
            depth_sequence: i as u32,
            ..RawFrameInfo::default()
        };
        writer.append(&info, &synthetic_packet(&tables, i), &jpeg)?;
    }
    let bytes = writer.bytes();
    writer.finish()?;
    eprintln!("{out}: {frames} frames, {bytes} bytes");
    Ok(())
}
