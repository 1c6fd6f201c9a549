//! Reading and writing other tools' point cloud and depth files: PCD (PCL),
//! PLY, 16-bit depth images and their colour images, and turning a depth
//! image into a point cloud with a pinhole model.
//!
//! This crate is for: getting real captures (files made by PCL, Open3D, the
//! TUM RGB-D benchmark, a team's own recorder) into a [`PointCloud`], and
//! writing clouds back out in formats those tools read.
//!
//! - [`pcd`]: PCD `ascii`, `binary` and `binary_compressed` (LZF, see
//!   [`lzf`]), organized and unorganized, `x y z` with optional `rgb`/`rgba`;
//!   any other field is skipped by its declared SIZE, TYPE and COUNT.
//! - [`ply`]: PLY `ascii` and `binary_little_endian` (also reads big endian);
//!   the `vertex` element's `x y z` and optional `red green blue`; other
//!   properties and elements (faces) are skipped.
//! - [`image`]: 16-bit single-channel depth from PNG or TIFF (uncompressed,
//!   PackBits, LZW, Deflate), converted to millimetres from any depth scale;
//!   8-bit colour from PNG, JPEG or TIFF.
//! - [`deproject`]: depth image → cloud in the camera frame, computed the
//!   way PCL's grabbers do, so a cloud made here equals PCL's bit for bit.
//!
//! It is not for: the live pipeline's frame types, calibration or the wire
//! protocol (it depends on no other pcs crate, so a team can take it alone),
//! general image processing, meshes (faces are skipped, not kept), or every
//! corner of every format (PCD fields other than `x y z rgb rgba` are not
//! kept; PLY colour must be `uchar`).
//!
//! ```
//! use pcs_formats::{Intrinsics, PcdEncoding, PcdWriteOptions, depth_to_cloud, pcd};
//!
//! // A 2×1 depth image in millimetres, one pixel without a reading.
//! let k = Intrinsics { fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5 };
//! let cloud = depth_to_cloud(&[1500, 0], 2, 1, k, 1000.0, Some(&[[255, 0, 0]; 2]), false)?;
//! assert_eq!(cloud.points.len(), 1);
//! let options = PcdWriteOptions::new(PcdEncoding::BinaryCompressed, true);
//! let bytes = pcd::to_bytes(&cloud, &options)?;
//! assert_eq!(pcd::from_bytes(&bytes)?, cloud);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! All decoding is safe Rust and returns an [`Error`] naming the file, the
//! header key or line and the offending value or byte offset; no input makes
//! it panic.

#![forbid(unsafe_code)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod cdr;
mod cloud;
pub mod deproject;
mod error;
pub mod foxglove;
mod framing;
pub mod image;
pub mod kinect2_raw;
pub mod lzf;
pub mod mcap;
pub mod pcd;
pub mod ply;
pub mod recording;

pub use cloud::{CloudShapeError, Point, PointCloud};
pub use deproject::{DeprojectError, Intrinsics, depth_to_cloud};
pub use error::Error;
pub use image::{ColourImage, DepthImage, ImageError};
pub use pcd::{PcdEncoding, PcdError, PcdWriteOptions};
pub use ply::{PlyEncoding, PlyError, PlyWriteOptions};
