//! A writer of fakenect dumps (the folder libfreenect's replay library
//! reads through `FAKENECT_PATH`), written from fakenect's format as its
//! 0.5 sources define it: `INDEX.txt`, one file name a line, in play
//! order; each name `TYPE-TIME-TIMESTAMP.EXT` with TYPE `r` (RGB) or `d`
//! (depth), TIME the recording's clock in seconds (fakenect sleeps the
//! gaps between lines) and TIMESTAMP the device's 32-bit frame timestamp
//! (handed to the callbacks); an RGB file is a binary PPM (`P6 640 480
//! 255`, then r, g, b bytes), a depth file a PGM header (`P5 640 480
//! 65535`) followed by raw 11-bit depth as native-endian `u16`.
//!
//! What it is not: no reader, no accelerometer lines (fakenect needs none).

use std::io::Write;
use std::path::Path;

use pcs_acquire::kinect1::convert::{HEIGHT, PIXELS, WIDTH};
use pcs_geometry::Rgb8;

/// One frame of a dump: raw depth and its RGB, with the device timestamp.
pub struct DumpFrame<'a> {
    pub raw_depth: &'a [u16],
    pub rgb: &'a [Rgb8],
    pub timestamp: u32,
}

/// Writes `frames` into `dir` (created), `period_s` apart from
/// `start_s`, each frame's RGB line before its depth line so the source
/// has the frame's colour when its depth comes.
pub fn write_dump<'a>(
    dir: &Path,
    start_s: f64,
    period_s: f64,
    frames: impl IntoIterator<Item = DumpFrame<'a>>,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut index = std::io::BufWriter::new(std::fs::File::create(dir.join("INDEX.txt"))?);
    for (i, frame) in frames.into_iter().enumerate() {
        assert_eq!(frame.raw_depth.len(), PIXELS, "depth of frame {i}");
        assert_eq!(frame.rgb.len(), PIXELS, "RGB of frame {i}");
        let time = start_s + i as f64 * period_s;
        let rgb_name = format!("r-{time:.6}-{}.ppm", frame.timestamp);
        let mut rgb = format!("P6 {WIDTH} {HEIGHT} 255\n").into_bytes();
        rgb.extend(frame.rgb.iter().flat_map(|c| [c.r, c.g, c.b]));
        std::fs::write(dir.join(&rgb_name), rgb)?;
        let depth_name = format!("d-{time:.6}-{}.pgm", frame.timestamp);
        let mut depth = format!("P5 {WIDTH} {HEIGHT} 65535\n").into_bytes();
        depth.extend(frame.raw_depth.iter().flat_map(|d| d.to_ne_bytes()));
        std::fs::write(dir.join(&depth_name), depth)?;
        writeln!(index, "{rgb_name}")?;
        writeln!(index, "{depth_name}")?;
    }
    index.flush()
}
