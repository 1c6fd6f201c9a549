//! The image-folder source: a folder of 16-bit depth images (PNG or TIFF,
//! e.g. a TUM RGB-D or Redwood sequence) played in file-name order, with
//! registered colour from a second folder if there is one (grey without).
//!
//! Depth is converted to millimetres from `--depth-scale` units per metre
//! (1000 for mm files, 5000 for TUM). Paced at 30 fps unless `--fps` says
//! otherwise; the end of the folder ends the stream (or starts it again with
//! `--loop`). Not for: timestamps files (`rgb.txt`/`depth.txt` association
//! of TUM): pairs are matched by file name, else by position in the sorted
//! listings.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use pcs_formats::image;
use pcs_geometry::{Intrinsics, Rgb8};

use crate::{Source, SourceError};

/// The colour of pixels without a colour image.
pub const GREY: Rgb8 = Rgb8::new(128, 128, 128);
/// Default pace of a folder of images.
pub const DEFAULT_FPS: f64 = 30.0;

/// The image files in `dir` (by extension, case-insensitive), sorted by name.
pub fn image_files(dir: &Path, extensions: &[&str], option: &str) -> anyhow::Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| anyhow::anyhow!("{option} {}: cannot read the folder: {e}", dir.display()))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| anyhow::anyhow!("{option} {}: {e}", dir.display()))?
            .path();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if path.is_file() && ext.is_some_and(|e| extensions.contains(&e.as_str())) {
            files.push(path);
        }
    }
    files.sort();
    if files.is_empty() {
        anyhow::bail!(
            "{option} {}: no {} files",
            dir.display(),
            extensions.join("/")
        );
    }
    Ok(files)
}

/// Colour file for each depth file: the one with the same file stem, or
/// when not every stem has one, the one at the same position.
fn pair_colour(
    depth: &[PathBuf],
    colour: Vec<PathBuf>,
    dir: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let by_stem: BTreeMap<_, _> = colour
        .iter()
        .filter_map(|p| Some((p.file_stem()?.to_owned(), p.clone())))
        .collect();
    let named: Option<Vec<PathBuf>> = depth
        .iter()
        .map(|d| d.file_stem().and_then(|s| by_stem.get(s)).cloned())
        .collect();
    if let Some(named) = named {
        return Ok(named);
    }
    if colour.len() == depth.len() {
        return Ok(colour);
    }
    anyhow::bail!(
        "--colour-dir {}: {} colour images for {} depth images, and their names do not match",
        dir.display(),
        colour.len(),
        depth.len()
    )
}

/// A folder of depth images (and colour images) played as a camera.
pub struct ImageFolderSource {
    depth: Vec<PathBuf>,
    colour: Option<Vec<PathBuf>>,
    units_per_m: f64,
    intrinsics: Intrinsics,
    looping: bool,
    next: usize,
}

impl ImageFolderSource {
    /// `intrinsics` gives fx fy cx cy; width and height come from the first
    /// depth image and must match a calibration's (`from_calibration`).
    pub fn open(
        depth_dir: &Path,
        colour_dir: Option<&Path>,
        units_per_m: f64,
        intrinsics: Intrinsics,
        from_calibration: bool,
        looping: bool,
    ) -> anyhow::Result<ImageFolderSource> {
        let depth = image_files(depth_dir, &["png", "tif", "tiff"], "--depth-dir")?;
        let colour = match colour_dir {
            Some(dir) => Some(pair_colour(
                &depth,
                image_files(dir, &["png", "jpg", "jpeg", "tif", "tiff"], "--colour-dir")?,
                dir,
            )?),
            None => None,
        };
        let intrinsics_from = from_calibration.then_some("--calibration");
        let what = format!("--depth-dir {}", depth_dir.display());
        Self::with_files(
            depth,
            colour,
            units_per_m,
            intrinsics,
            intrinsics_from,
            looping,
            &what,
        )
    }

    /// One depth image as a source of one frame (`pcs calibrate --depth`):
    /// its size must be that of `intrinsics`, which `intrinsics_option`
    /// gave (named in the error).
    pub fn single(
        path: &Path,
        units_per_m: f64,
        intrinsics: Intrinsics,
        intrinsics_option: &str,
    ) -> anyhow::Result<ImageFolderSource> {
        let what = path.display().to_string();
        let files = vec![path.to_owned()];
        let from = Some(intrinsics_option);
        Self::with_files(files, None, units_per_m, intrinsics, from, false, &what)
    }

    /// `intrinsics_from`: the option the intrinsics came from, whose size
    /// must then match the images; `None`: the size is the first image's.
    fn with_files(
        depth: Vec<PathBuf>,
        colour: Option<Vec<PathBuf>>,
        units_per_m: f64,
        intrinsics: Intrinsics,
        intrinsics_from: Option<&str>,
        looping: bool,
        what: &str,
    ) -> anyhow::Result<ImageFolderSource> {
        let first = depth
            .first()
            .with_context(|| format!("{what}: no depth image"))?;
        let image = image::read_depth(first, units_per_m)?;
        let mut intrinsics = intrinsics;
        match intrinsics_from {
            Some(option)
                if (intrinsics.width, intrinsics.height) != (image.width, image.height) =>
            {
                anyhow::bail!(
                    "{option}: intrinsics are {}×{} but {} is {}×{}",
                    intrinsics.width,
                    intrinsics.height,
                    first.display(),
                    image.width,
                    image.height
                );
            }
            Some(_) => {}
            None => {
                intrinsics.width = image.width;
                intrinsics.height = image.height;
            }
        }
        intrinsics
            .validate()
            .map_err(|m| anyhow::anyhow!("{what}: {m}"))?;
        Ok(ImageFolderSource {
            depth,
            colour,
            units_per_m,
            intrinsics,
            looping,
            next: 0,
        })
    }

    /// How many depth images the folder has.
    pub fn len(&self) -> usize {
        self.depth.len()
    }

    pub fn is_empty(&self) -> bool {
        self.depth.is_empty()
    }
}

impl Source for ImageFolderSource {
    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn frame_interval(&self) -> Option<Duration> {
        Some(Duration::from_secs_f64(1.0 / DEFAULT_FPS))
    }

    fn read_frame(
        &mut self,
        _index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
    ) -> Result<(), SourceError> {
        if self.next >= self.depth.len() {
            if !self.looping {
                return Err(SourceError::End);
            }
            self.next = 0;
        }
        let i = self.next;
        self.next += 1;
        let fail = |e: pcs_formats::Error| SourceError::Failed(e.to_string());
        let Some(path) = self.depth.get(i) else {
            return Err(SourceError::End);
        };
        let size = |file: &Path, w: u32, h: u32| {
            SourceError::Failed(format!(
                "{}: {w}×{h}, but the folder's images are {}×{} (image {i} in name order)",
                file.display(),
                self.intrinsics.width,
                self.intrinsics.height
            ))
        };
        let d = image::read_depth(path, self.units_per_m).map_err(fail)?;
        if d.depth.len() != depth_mm.len() {
            return Err(size(path, d.width, d.height));
        }
        depth_mm.copy_from_slice(&d.depth);
        match self.colour.as_ref().and_then(|c| c.get(i)) {
            Some(path) => {
                let c = image::read_colour(path).map_err(fail)?;
                if c.pixels.len() != colour.len() {
                    return Err(size(path, c.width, c.height));
                }
                for (out, p) in colour.iter_mut().zip(&c.pixels) {
                    *out = Rgb8::new(p[0], p[1], p[2]);
                }
            }
            None => colour.fill(GREY),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paths(names: &[&str]) -> Vec<PathBuf> {
        names.iter().map(PathBuf::from).collect()
    }

    #[test]
    fn colour_pairs_by_name_then_by_order() {
        let depth = paths(&["d/0001.png", "d/0002.png"]);
        let named = pair_colour(
            &depth,
            paths(&["c/0002.jpg", "c/0001.jpg", "c/x.jpg"]),
            Path::new("c"),
        );
        assert_eq!(named.unwrap(), paths(&["c/0001.jpg", "c/0002.jpg"]));
        let ordered = pair_colour(&depth, paths(&["c/a.png", "c/b.png"]), Path::new("c"));
        assert_eq!(ordered.unwrap(), paths(&["c/a.png", "c/b.png"]));
        let e = pair_colour(&depth, paths(&["c/a.png"]), Path::new("c")).unwrap_err();
        assert!(
            e.to_string().contains("1 colour images for 2 depth images"),
            "{e}"
        );
    }

    #[test]
    fn an_empty_folder_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("pcs_img_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = image_files(&dir, &["png"], "--depth-dir").unwrap_err();
        assert!(
            e.to_string().contains("--depth-dir") && e.to_string().contains("no png"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
