//! The crate's error: which file, and what was wrong in it.

use std::path::PathBuf;

use crate::{ImageError, PcdError, PlyError};

/// An error of a file-level function of this crate. Each variant names the
/// file; the inner error names the key, line, field, value or byte offset
/// (boxed, so a `Result` stays small).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: cannot {action}: {source}", file.display())]
    Io {
        file: PathBuf,
        /// "read" or "write".
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {source}", file.display())]
    Pcd {
        file: PathBuf,
        #[source]
        source: Box<PcdError>,
    },
    #[error("{}: {source}", file.display())]
    Ply {
        file: PathBuf,
        #[source]
        source: Box<PlyError>,
    },
    #[error("{}: {source}", file.display())]
    Image {
        file: PathBuf,
        #[source]
        source: Box<ImageError>,
    },
    #[error(
        "colour image {} is {colour_width}×{colour_height} but depth image {} is {depth_width}×{depth_height}; they must be the same size (registered)",
        colour_file.display(),
        depth_file.display()
    )]
    SizeMismatch {
        depth_file: PathBuf,
        depth_width: u32,
        depth_height: u32,
        colour_file: PathBuf,
        colour_width: u32,
        colour_height: u32,
    },
}

pub(crate) fn read_file(path: &std::path::Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|source| Error::Io {
        file: path.to_path_buf(),
        action: "read",
        source,
    })
}

pub(crate) fn write_file(path: &std::path::Path, bytes: &[u8]) -> Result<(), Error> {
    std::fs::write(path, bytes).map_err(|source| Error::Io {
        file: path.to_path_buf(),
        action: "write",
        source,
    })
}
