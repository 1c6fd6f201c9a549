//! The replay source: plays a pcs recording (`pcs record`,
//! `docs/RECORDING.md`) back into the pipeline with the recorded sequence
//! numbers, so replay → publish sends the datagrams the live run sent.
//! [`open`] hands a raw Kinect v2 recording to [`crate::raw_replay`].
//!
//! Paced at the recording's frame rate (its header's, or when that is 0 the
//! interval between its first two capture times), or as fast as the stages
//! take frames with `--fps 0`; once, or looped with `--loop`. Not for:
//! seeking, or slowing down / speeding up beyond `--fps`.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::time::Duration;

use pcs_formats::recording::{RecordedFrame, RecordingHeader, RecordingReader};
use pcs_geometry::{CalibrationFile, Intrinsics, Rgb8};
use pcs_kinect2_decode::DecodeThreads;

use crate::{Source, SourceError};

/// Pace of a recording whose header and capture times say nothing usable.
const FALLBACK_INTERVAL: Duration = Duration::from_nanos(33_333_333);

/// How many gaps between the first frames' capture times set the pace of
/// a recording whose header has no frame rate.
const PACE_GAPS: usize = 8;

/// The median gap between consecutive capture times (ns), if it is a
/// plausible frame interval (1 ms to 1 s); else [`FALLBACK_INTERVAL`].
pub(crate) fn pace_of(capture_times_ns: &[u64]) -> Duration {
    let mut gaps: Vec<u64> = capture_times_ns
        .windows(2)
        .map(|w| w[1].saturating_sub(w[0]))
        .collect();
    gaps.sort_unstable();
    let Some(&median) = gaps.get(gaps.len() / 2) else {
        return FALLBACK_INTERVAL;
    };
    let gap = Duration::from_nanos(median);
    if (Duration::from_millis(1)..=Duration::from_secs(1)).contains(&gap) {
        gap
    } else {
        FALLBACK_INTERVAL
    }
}

/// The replay source of `path`: a raw Kinect v2 recording
/// ([`crate::raw_replay`], decoded as it plays) when the file starts with
/// that format's magic, decoded on `decode_threads`, else a pcs recording
/// ([`ReplaySource`], which refuses two threads: it decodes nothing).
pub fn open(
    path: &Path,
    looping: bool,
    calibration: Option<&CalibrationFile>,
    calibration_option: &str,
    decode_threads: DecodeThreads,
) -> anyhow::Result<Box<dyn Source>> {
    let mut start = Vec::new();
    // A file too short or unreadable here is left for the reader to name.
    let _ = File::open(path).and_then(|f| std::io::Read::take(f, 8).read_to_end(&mut start));
    if pcs_formats::kinect2_raw::is_raw_recording(&start) {
        return Ok(Box::new(crate::raw_replay::RawReplaySource::open(
            path,
            looping,
            calibration,
            calibration_option,
            decode_threads,
        )?));
    }
    if decode_threads != DecodeThreads::One {
        anyhow::bail!(
            "--decode-threads {}: only for a raw Kinect v2 recording, and --recording {} is \
             not one (a pcs recording's frames are already decoded)",
            decode_threads.count(),
            path.display()
        );
    }
    let replay = ReplaySource::open(path, looping, calibration, calibration_option);
    if !start.starts_with(&pcs_formats::recording::FILE_MAGIC) {
        // Neither magic: say both formats were tried.
        return Ok(Box::new(replay.map_err(|e| {
            e.context(format!(
                "--recording {}: neither a pcs recording nor a raw Kinect v2 recording",
                path.display()
            ))
        })?));
    }
    Ok(Box::new(replay?))
}

/// A recording played as a camera.
pub struct ReplaySource {
    path: PathBuf,
    reader: RecordingReader<BufReader<File>>,
    header: RecordingHeader,
    intrinsics: Intrinsics,
    interval: Duration,
    looping: bool,
    frame: RecordedFrame,
    seq: Option<u64>,
    played: u64,
}

impl ReplaySource {
    /// Opens `path`. Intrinsics: `calibration` if given, else the
    /// recording's header, else the calibration stored in it; errors name
    /// `calibration_option`, the caller's option that gives one.
    pub fn open(
        path: &Path,
        looping: bool,
        calibration: Option<&CalibrationFile>,
        calibration_option: &str,
    ) -> anyhow::Result<ReplaySource> {
        let mut peek = RecordingReader::open(path)?;
        let header = peek.header().clone();
        let intrinsics = recording_intrinsics(path, &header, calibration, calibration_option)?;
        // The first frames give the pace when the header has none: the
        // median gap of their capture times, since one gap alone carries
        // the recording machine's scheduling jitter. A read error here is
        // left for playback to report in order, after the frames before it
        // have played.
        let first = peek.next_frame();
        if matches!(first, Ok(None)) {
            anyhow::bail!("--recording {}: holds no frames", path.display());
        }
        let interval = if header.frame_rate > 0.0 {
            Duration::from_secs_f64(1.0 / header.frame_rate)
        } else {
            let mut times = Vec::new();
            let mut next = first;
            while let Ok(Some(frame)) = next {
                times.push(frame.capture_time_ns);
                if times.len() > PACE_GAPS {
                    break;
                }
                next = peek.next_frame();
            }
            pace_of(&times)
        };
        Ok(ReplaySource {
            path: path.to_owned(),
            reader: RecordingReader::open(path)?,
            header,
            intrinsics,
            interval,
            looping,
            frame: RecordedFrame::default(),
            seq: None,
            played: 0,
        })
    }

    pub fn header(&self) -> &RecordingHeader {
        &self.header
    }

    fn next(&mut self) -> Result<bool, SourceError> {
        let fail = |e: pcs_formats::recording::RecordingError| SourceError::Failed(e.to_string());
        if self.reader.read_into(&mut self.frame).map_err(fail)? {
            return Ok(true);
        }
        if !self.looping || self.played == 0 {
            return Ok(false);
        }
        self.reader = RecordingReader::open(&self.path).map_err(fail)?;
        self.reader.read_into(&mut self.frame).map_err(fail)
    }
}

/// The intrinsics a recording is played with: `calibration`'s, else the
/// header's, else those of the calibration stored in it. Errors name the
/// recording and `option`, the command's option that gives a calibration.
pub fn recording_intrinsics(
    path: &Path,
    header: &RecordingHeader,
    calibration: Option<&CalibrationFile>,
    option: &str,
) -> anyhow::Result<Intrinsics> {
    let intrinsics = if let Some(c) = calibration {
        c.intrinsics
    } else if header.has_intrinsics() {
        Intrinsics {
            width: u32::from(header.width),
            height: u32::from(header.height),
            fx: header.fx,
            fy: header.fy,
            cx: header.cx,
            cy: header.cy,
        }
    } else if !header.calibration_toml.is_empty() {
        CalibrationFile::parse(&header.calibration_toml)
            .map_err(|m| {
                anyhow::anyhow!("--recording {}: stored calibration: {m}", path.display())
            })?
            .intrinsics
    } else {
        anyhow::bail!(
            "--recording {}: has no intrinsics (recorded by an older pcs without --calibration); \
             pass {option} FILE",
            path.display()
        )
    };
    if (intrinsics.width, intrinsics.height) != (u32::from(header.width), u32::from(header.height))
    {
        anyhow::bail!(
            "--recording {}: frames are {}×{} but the intrinsics are {}×{}",
            path.display(),
            header.width,
            header.height,
            intrinsics.width,
            intrinsics.height
        );
    }
    intrinsics
        .validate()
        .map_err(|m| anyhow::anyhow!("--recording {}: {m}", path.display()))?;
    Ok(intrinsics)
}

impl Source for ReplaySource {
    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn frame_interval(&self) -> Option<Duration> {
        Some(self.interval)
    }

    fn recorded_seq(&self) -> Option<u64> {
        self.seq
    }

    fn read_frame(
        &mut self,
        _index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
    ) -> Result<(), SourceError> {
        // Sequential whatever the index: skipped indices (the stage fell
        // behind) are not skipped in the recording.
        if !self.next()? {
            return Err(SourceError::End);
        }
        if depth_mm.len() != self.frame.depth_mm.len() || colour.len() != self.frame.colour.len() {
            return Err(SourceError::Failed(format!(
                "{}: frame {} has {} pixels, the stage expects {}",
                self.path.display(),
                self.frame.frame_number,
                self.frame.depth_mm.len(),
                depth_mm.len()
            )));
        }
        depth_mm.copy_from_slice(&self.frame.depth_mm);
        for (out, c) in colour.iter_mut().zip(&self.frame.colour) {
            *out = Rgb8::new(c[0], c[1], c[2]);
        }
        self.seq = Some(self.frame.seq);
        self.played += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pace_is_the_median_gap_so_one_jittery_frame_does_not_set_it() {
        const MS: u64 = 1_000_000;
        // 30 fps with the second frame 9 ms early: the first gap alone
        // would replay at 41 fps.
        let times: Vec<u64> = [0, 24, 66, 100, 133, 166, 200, 233, 266]
            .iter()
            .map(|t| t * MS)
            .collect();
        let pace = pace_of(&times);
        assert!(
            (Duration::from_millis(33)..=Duration::from_millis(34)).contains(&pace),
            "{pace:?}"
        );
        assert_eq!(pace_of(&times[..1]), FALLBACK_INTERVAL);
        assert_eq!(pace_of(&[0, 5_000 * MS]), FALLBACK_INTERVAL);
    }
}
