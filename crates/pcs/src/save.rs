//! `pcs client --save DIR`: merged clouds written as PCD or PLY files named
//! by their merge time, for teams that process offline; `pcs client --save
//! run.mcap`: every camera's frames as `foxglove.PointCloud` messages in one
//! MCAP file (topic `/pcs/camera<ID>/points`, field frame, metres, log
//! time the capture time), for Foxglove and `mcap` readers.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use anyhow::{Context, bail};
use pcs_client::{CameraFrame, MergedCloud};
use pcs_formats::{PointCloud, pcd, ply};

#[derive(Debug, clap::Args)]
pub struct SaveArgs {
    /// Write merged clouds into DIR (created if missing), one file per
    /// cloud named by its merge time in UTC, coordinates in metres; or, a
    /// name ending .mcap, every camera's frames into that MCAP file.
    #[arg(long, value_name = "DIR|FILE.mcap")]
    pub save: Option<PathBuf>,
    /// With --save: write every N-th merged cloud.
    #[arg(long, value_name = "N", default_value_t = 1, requires = "save")]
    pub save_every: u64,
    /// With --save: pcd (binary) or ply (binary little endian).
    #[arg(long, value_name = "FORMAT", default_value = "pcd", requires = "save",
          value_parser = ["pcd", "ply"])]
    pub save_format: String,
}

impl SaveArgs {
    /// The saver, or `None` without `--save`; the folder is created here so
    /// a bad path fails before anything runs.
    pub fn saver(&self) -> anyhow::Result<Option<Saver>> {
        let Some(dir) = &self.save else {
            return Ok(None);
        };
        if self.save_every == 0 {
            bail!("--save-every 0: must be at least 1");
        }
        if dir
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
        {
            if self.save_every != 1 {
                bail!("--save-every: not with an MCAP --save (every camera frame is written once)");
            }
            if dir.exists() {
                bail!(
                    "--save {}: exists; remove it or choose another name",
                    dir.display()
                );
            }
            let writer = pcs_formats::mcap::McapWriter::create(dir, false)
                .with_context(|| format!("--save {}", dir.display()))?;
            let progress = Arc::new(Progress {
                dir: dir.clone(),
                mcap: true,
                ..Progress::default()
            });
            return Ok(Some(Saver {
                dir: dir.clone(),
                every: 1,
                format: Format::Pcd,
                to_skip: 0,
                mcap: Some(McapSink::start(writer, Arc::clone(&progress))?),
                progress,
            }));
        }
        std::fs::create_dir_all(dir)
            .with_context(|| format!("--save {}: cannot create the folder", dir.display()))?;
        if !dir.is_dir() {
            bail!("--save {}: not a folder", dir.display());
        }
        let format = if self.save_format == "ply" {
            Format::Ply
        } else {
            Format::Pcd
        };
        Ok(Some(Saver {
            dir: dir.clone(),
            every: self.save_every,
            format,
            to_skip: 0,
            mcap: None,
            progress: Arc::new(Progress {
                dir: dir.clone(),
                ..Progress::default()
            }),
        }))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Pcd,
    Ply,
}

impl Format {
    fn extension(self) -> &'static str {
        match self {
            Format::Pcd => "pcd",
            Format::Ply => "ply",
        }
    }
}

/// What has been written, for the progress line (read by another thread).
#[derive(Debug, Default)]
pub struct Progress {
    dir: PathBuf,
    files: AtomicU64,
    points: AtomicU64,
    last_file: Mutex<Option<String>>,
    error: Mutex<Option<String>>,
    /// Saving to one MCAP file: `files` counts its point clouds.
    mcap: bool,
    bytes: AtomicU64,
}

impl Progress {
    pub fn files(&self) -> u64 {
        self.files.load(Ordering::Relaxed)
    }

    /// The write that failed (saving stops at the first failure).
    pub fn error(&self) -> Option<String> {
        self.error
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    pub fn line(&self) -> String {
        if self.mcap {
            return format!(
                "saved {} point clouds ({} points, {:.1} MB so far) to {}",
                self.files(),
                self.points.load(Ordering::Relaxed),
                self.bytes.load(Ordering::Relaxed) as f64 / 1e6,
                self.dir.display()
            );
        }
        let last = self
            .last_file
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone();
        format!(
            "saved {} merged clouds ({} points) to {}{}",
            self.files(),
            self.points.load(Ordering::Relaxed),
            self.dir.display(),
            last.map(|f| format!(", last {f}")).unwrap_or_default()
        )
    }
}

pub struct Saver {
    dir: PathBuf,
    every: u64,
    format: Format,
    /// Clouds still to skip before the next one written.
    to_skip: u64,
    mcap: Option<McapSink>,
    progress: Arc<Progress>,
}

/// Camera frames waiting for the MCAP writer's thread: about 4 s of four
/// cameras at 30 fps, so a chunk's compression or a slow disk does not hold
/// the client's merging (whose queue is short).
const MCAP_QUEUE_FRAMES: usize = 512;

/// The MCAP file's writer thread and, per camera, the last frame handed to
/// it (a camera's frame is in every merged cloud until its next arrives).
struct McapSink {
    frames: Option<std::sync::mpsc::SyncSender<CameraFrame>>,
    writer: Option<std::thread::JoinHandle<anyhow::Result<u64>>>,
    last: std::collections::BTreeMap<u16, u32>,
}

impl McapSink {
    fn start(
        mut writer: pcs_formats::mcap::McapWriter,
        progress: Arc<Progress>,
    ) -> anyhow::Result<McapSink> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<CameraFrame>(MCAP_QUEUE_FRAMES);
        let thread = std::thread::Builder::new()
            .name("pcs-save-mcap".into())
            .spawn(move || -> anyhow::Result<u64> {
                for frame in rx {
                    let written = writer.point_cloud(
                        &pcs_viewer::foxglove::camera_topic(frame.camera_id),
                        pcs_viewer::foxglove::FIELD_FRAME,
                        frame.capture_time_ns,
                        pcs_viewer::foxglove::field_points(&frame.points),
                    );
                    if let Err(e) = written {
                        // Seen by the command's loop, which stops the run.
                        progress
                            .error
                            .lock()
                            .unwrap_or_else(PoisonError::into_inner)
                            .get_or_insert(format!("--save: {e}"));
                        return Err(e.into());
                    }
                    progress.files.fetch_add(1, Ordering::Relaxed);
                    progress
                        .points
                        .fetch_add(frame.points.len() as u64, Ordering::Relaxed);
                    progress.bytes.store(writer.bytes(), Ordering::Relaxed);
                }
                Ok(writer.finish()?)
            })
            .context("--save: starting the MCAP writer's thread")?;
        Ok(McapSink {
            frames: Some(tx),
            writer: Some(thread),
            last: std::collections::BTreeMap::new(),
        })
    }

    /// Hands each camera's new frame to the writer; a full queue (the disk
    /// or CPU cannot keep up) is an error rather than a stalled client.
    fn on_cloud(&mut self, cloud: &MergedCloud) -> anyhow::Result<()> {
        let Some(tx) = &self.frames else {
            return Ok(());
        };
        for frame in &cloud.frames {
            if self.last.insert(frame.camera_id, frame.frame_seq) == Some(frame.frame_seq) {
                continue;
            }
            match tx.try_send(frame.clone()) {
                Ok(()) => {}
                Err(std::sync::mpsc::TrySendError::Full(_)) => bail!(
                    "the MCAP writer fell {MCAP_QUEUE_FRAMES} frames behind (disk or CPU too slow); \
                     the file is closed with the frames before"
                ),
                // The writer stopped on an error; finish() reports it.
                Err(std::sync::mpsc::TrySendError::Disconnected(_)) => return Ok(()),
            }
        }
        Ok(())
    }

    /// Closes the queue, waits for the writer; the file's size.
    fn finish(mut self) -> anyhow::Result<u64> {
        self.frames = None;
        match self.writer.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => bail!("the MCAP writer's thread panicked"),
            None => Ok(0),
        }
    }
}

/// The client's merged-cloud queue while saving MCAP (default 4): about
/// half a second of four cameras' merges.
pub const MCAP_MERGED_QUEUE: usize = 64;

impl Saver {
    /// Saving every camera frame to one MCAP file.
    pub fn is_mcap(&self) -> bool {
        self.mcap.is_some()
    }

    /// Closes an MCAP file (its last chunk and summary); nothing for
    /// PCD/PLY files, which are whole as they are written.
    pub fn finish(&mut self) {
        let Some(sink) = self.mcap.take() else {
            return;
        };
        match sink.finish() {
            Ok(bytes) => self.progress.bytes.store(bytes, Ordering::Relaxed),
            Err(e) => {
                let mut error = self
                    .progress
                    .error
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner);
                error.get_or_insert(format!("--save: {e}"));
            }
        }
    }

    pub fn progress(&self) -> Arc<Progress> {
        Arc::clone(&self.progress)
    }

    /// Writes the cloud if it is an N-th one; after a failure, does nothing.
    pub fn on_cloud(&mut self, cloud: &MergedCloud) {
        let skip = self.to_skip > 0;
        self.to_skip = if skip {
            self.to_skip - 1
        } else {
            self.every - 1
        };
        if skip || self.progress.error().is_some() {
            return;
        }
        if let Some(sink) = self.mcap.as_mut() {
            if let Err(e) = sink.on_cloud(cloud) {
                *self
                    .progress
                    .error
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner) = Some(format!("--save: {e:#}"));
            }
            return;
        }
        let name = format!(
            "{}.{}",
            utc_name(cloud.merged_at_ns),
            self.format.extension()
        );
        let path = self.dir.join(&name);
        match write_cloud(&path, cloud, self.format) {
            Ok(()) => {
                self.progress.files.fetch_add(1, Ordering::Relaxed);
                self.progress
                    .points
                    .fetch_add(cloud.point_count() as u64, Ordering::Relaxed);
                *self
                    .progress
                    .last_file
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner) = Some(name);
            }
            Err(e) => {
                *self
                    .progress
                    .error
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner) =
                    Some(format!("--save: writing {}: {e:#}", path.display()));
            }
        }
    }
}

/// Writes the cloud to `path` whole or not at all: to a hidden `.partial`
/// file beside it, renamed when complete and removed when a write fails (a
/// full disk), so a saved cloud file is never cut short.
fn write_cloud(path: &Path, cloud: &MergedCloud, format: Format) -> anyhow::Result<()> {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let partial = path.with_file_name(format!(".{name}.partial"));
    let written = write_cloud_to(&partial, cloud, format).and_then(|()| {
        std::fs::rename(&partial, path)
            .with_context(|| format!("renaming {} to {}", partial.display(), path.display()))
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    written
}

/// Every camera's points, in metres (as PCL and Open3D expect), coloured.
fn write_cloud_to(path: &Path, cloud: &MergedCloud, format: Format) -> anyhow::Result<()> {
    let points = cloud
        .points()
        .map(|p| {
            pcs_formats::Point::with_rgb(
                f32::from(p.x_mm) / 1000.0,
                f32::from(p.y_mm) / 1000.0,
                f32::from(p.z_mm) / 1000.0,
                p.rgb(),
            )
        })
        .collect();
    let cloud = PointCloud::unorganized(points);
    match format {
        Format::Pcd => pcd::write(
            path,
            &cloud,
            &pcd::PcdWriteOptions::new(pcd::PcdEncoding::Binary, true),
        )?,
        Format::Ply => ply::write(
            path,
            &cloud,
            &ply::PlyWriteOptions::new(ply::PlyEncoding::BinaryLittleEndian, true),
        )?,
    }
    Ok(())
}

/// `YYYYMMDDTHHMMSS.nnnnnnnnnZ`: sorts by time, no characters file systems
/// refuse.
pub fn utc_name(ns_since_epoch: u64) -> String {
    let secs = ns_since_epoch / 1_000_000_000;
    let nanos = ns_since_epoch % 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}.{nanos:09}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian
/// (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_utc_times() {
        assert_eq!(utc_name(0), "19700101T000000.000000000Z");
        // 2024-02-29T23:59:59.5 UTC (a leap day).
        assert_eq!(
            utc_name(1_709_251_199_500_000_000),
            "20240229T235959.500000000Z"
        );
        assert_eq!(
            utc_name(951_782_400_000_000_001),
            "20000229T000000.000000001Z"
        );
    }
}
