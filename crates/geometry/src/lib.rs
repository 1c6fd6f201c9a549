//! The world pcs measures, as plain data: the field and its dimensions,
//! a camera's intrinsics and pose on it (the calibration file), the region
//! the filter keeps ([`CropBox`]), the depth range read, and the colour of
//! a pixel.
//!
//! What it is for: every crate that needs to know where a camera stands or
//! how big the field is — the stages, calibration, the simulator, the
//! viewer, the fuzz targets — without linking shared memory. What it is
//! not: it holds no frames and no shared-memory plumbing (that is
//! `pcs-frame`), nothing of the network protocol (`pcs-wire`), and no file
//! reading beyond parsing a calibration's text.

pub mod calibration;
mod colour;
pub mod crop;
pub mod field;
mod invalid;

pub use calibration::{
    CalibrationError, CalibrationFile, CalibrationProblem, CameraPose, Intrinsics, ParseError,
};
pub use colour::Rgb8;
pub use crop::{CropBox, DepthRange, HEIGHT_LIMIT_MM};
pub use invalid::Invalid;

/// Widest image pcs accepts (VGA, so PrimeSense/Kinect v1 captures run too).
pub const MAX_WIDTH: usize = 640;
/// Tallest image pcs accepts.
pub const MAX_HEIGHT: usize = 480;
/// Pixel (and so point) capacity of every frame.
pub const MAX_PIXELS: usize = MAX_WIDTH * MAX_HEIGHT;
// VGA sensors and the Kinect v2 (512×424) both fit.
const _: () = assert!(MAX_PIXELS >= 640 * 480 && MAX_PIXELS >= 512 * 424);
