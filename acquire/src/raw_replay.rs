//! The replay of a raw Kinect v2 recording (`pcs record --raw`,
//! `docs/RECORDING.md`): each recorded depth packet and JPEG decoded again
//! through [`crate::kinect2::raw::RawDecoder`], the decoding the live
//! `--pipeline pcs` source runs, with the recorded sequence numbers and
//! device timestamps.
//!
//! `--source replay --recording FILE` opens it when the file starts with
//! the raw format's magic ([`crate::replay::open`]). Paced like a pcs
//! recording: the median gap of the first frames' capture times, `--fps`,
//! or flow control with `--fps 0`; once, or looped with `--loop`. What it
//! is not: no seeking, and the decoding settings are pcs's defaults
//! (0.5–8 m, both filters), not those of the recording run.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Duration;

use pcs_formats::kinect2_raw::{RawFrame, RawRecordingError, RawRecordingReader};
use pcs_geometry::{CalibrationFile, Intrinsics, Rgb8};
use pcs_kinect2_decode::DecodeThreads;

use crate::kinect2::convert::{DeviceClock, HEIGHT, WIDTH};
use crate::kinect2::raw::RawDecoder;
use crate::replay::pace_of;
use crate::{Source, SourceError};

/// How many gaps between the first frames' capture times set the pace.
const PACE_GAPS: usize = 8;

/// A raw recording played as a camera.
pub struct RawReplaySource {
    path: PathBuf,
    reader: RawRecordingReader<BufReader<File>>,
    decoder: RawDecoder,
    intrinsics: Intrinsics,
    interval: Duration,
    looping: bool,
    frame: RawFrame,
    clock: DeviceClock,
    ticks: u64,
    seq: Option<u64>,
    played: u64,
}

impl RawReplaySource {
    /// Opens `path` and builds its camera's decoders. Intrinsics:
    /// `calibration`'s if given (errors name `calibration_option`), else
    /// the recorded IR camera's.
    pub fn open(
        path: &Path,
        looping: bool,
        calibration: Option<&CalibrationFile>,
        calibration_option: &str,
        decode_threads: DecodeThreads,
    ) -> anyhow::Result<RawReplaySource> {
        let mut peek = RawRecordingReader::open(path)?;
        let decoder = RawDecoder::new(peek.header(), decode_threads)
            .map_err(|e| anyhow::anyhow!("--recording {}: {e}", path.display()))?;
        let intrinsics = match calibration {
            Some(c) => {
                let k = c.intrinsics;
                if (k.width as usize, k.height as usize) != (WIDTH, HEIGHT) {
                    anyhow::bail!(
                        "{calibration_option}: intrinsics are {}×{}, but a raw Kinect v2 \
                         recording's frames are {WIDTH}×{HEIGHT}",
                        k.width,
                        k.height
                    );
                }
                k
            }
            None => decoder.intrinsics(),
        };
        // A read error among the first frames is left for playback to
        // report in order, after the frames before it have played.
        let mut times = Vec::new();
        let mut frame = RawFrame::default();
        while times.len() <= PACE_GAPS {
            match peek.read_into(&mut frame) {
                Ok(true) => times.push(frame.info.capture_time_ns),
                Ok(false) if times.is_empty() => {
                    anyhow::bail!("--recording {}: holds no frames", path.display())
                }
                Ok(false) | Err(_) => break,
            }
        }
        Ok(RawReplaySource {
            path: path.to_owned(),
            reader: RawRecordingReader::open(path)?,
            decoder,
            intrinsics,
            interval: pace_of(&times),
            looping,
            frame,
            clock: DeviceClock::default(),
            ticks: 0,
            seq: None,
            played: 0,
        })
    }

    fn next(&mut self) -> Result<bool, SourceError> {
        let fail = |e: RawRecordingError| SourceError::Failed(e.to_string());
        if self.reader.read_into(&mut self.frame).map_err(fail)? {
            return Ok(true);
        }
        if !self.looping || self.played == 0 {
            return Ok(false);
        }
        self.reader = RawRecordingReader::open(&self.path).map_err(fail)?;
        // The device clock starts over with the recording.
        self.clock = DeviceClock::default();
        self.reader.read_into(&mut self.frame).map_err(fail)
    }
}

impl Source for RawReplaySource {
    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn frame_interval(&self) -> Option<Duration> {
        Some(self.interval)
    }

    fn recorded_seq(&self) -> Option<u64> {
        self.seq
    }

    fn device_ticks(&self) -> u64 {
        self.ticks
    }

    fn read_frame(
        &mut self,
        _index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
    ) -> Result<(), SourceError> {
        if !self.next()? {
            return Err(SourceError::End);
        }
        let frame = &self.frame;
        self.decoder
            .decode(&frame.depth_packet, &frame.jpeg, depth_mm, colour)
            .map_err(|e| {
                SourceError::Failed(format!(
                    "raw recording {}: frame {}: {e}",
                    self.path.display(),
                    frame.frame_number
                ))
            })?;
        self.ticks = self.clock.extend(frame.info.depth_timestamp);
        self.seq = Some(frame.info.seq);
        self.played += 1;
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use pcs_formats::kinect2_raw::{RawFrameInfo, RawRecordingWriter};
    use pcs_kinect2_decode::synthetic::{synthetic_packet, synthetic_tables};

    use super::*;
    use crate::kinect2::convert::PIXELS;
    use crate::kinect2::raw::synthetic_camera;

    pub(crate) fn fixture_jpeg() -> Vec<u8> {
        std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/colour-1920x1080.jpg"
        ))
        .unwrap()
    }

    /// A raw recording of `frames` synthetic packets of camera seed 5,
    /// 30 fps, frame i with seq 40 + i and packet seed i (the JPEG on even
    /// frames only).
    pub(crate) fn write_recording(path: &Path, frames: u64) {
        let camera = synthetic_camera(2, 5);
        let tables = synthetic_tables(5);
        let jpeg = fixture_jpeg();
        let mut w = RawRecordingWriter::create(path, &camera, true).unwrap();
        for i in 0..frames {
            let info = RawFrameInfo {
                seq: 40 + i,
                capture_time_ns: 1_797_000_000_000_000_000 + i * 33_333_333,
                depth_timestamp: (u32::MAX - 200).wrapping_add(267 * i as u32),
                depth_sequence: i as u32,
                ..RawFrameInfo::default()
            };
            let jpeg: &[u8] = if i % 2 == 0 { &jpeg } else { &[] };
            w.append(&info, &synthetic_packet(&tables, i), jpeg)
                .unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn a_raw_recording_plays_decoded_with_its_seqs_ticks_and_pace() {
        let dir = std::env::temp_dir().join(format!("pcs-raw-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("three.pcsraw");
        write_recording(&path, 3);
        // Played on two threads, checked against one: the same frames.
        let mut source =
            crate::replay::open(&path, false, None, "--calibration", DecodeThreads::Two).unwrap();
        let decoder = RawDecoder::new(&synthetic_camera(2, 5), DecodeThreads::One).unwrap();
        assert_eq!(source.intrinsics(), decoder.intrinsics());
        let interval = source.frame_interval().unwrap();
        assert!(
            (33_000_000..=33_700_000).contains(&interval.as_nanos()),
            "{interval:?}"
        );

        let mut reference = RawDecoder::new(&synthetic_camera(2, 5), DecodeThreads::One).unwrap();
        let tables = synthetic_tables(5);
        let (mut depth, mut colour) = (vec![0u16; PIXELS], vec![Rgb8::new(0, 0, 0); PIXELS]);
        let (mut want_depth, mut want_colour) = (depth.clone(), colour.clone());
        let mut ticks = Vec::new();
        for i in 0..3u64 {
            source.read_frame(i, &mut depth, &mut colour).unwrap();
            let jpeg = if i % 2 == 0 {
                fixture_jpeg()
            } else {
                Vec::new()
            };
            reference
                .decode(
                    &synthetic_packet(&tables, i),
                    &jpeg,
                    &mut want_depth,
                    &mut want_colour,
                )
                .unwrap();
            assert_eq!(depth, want_depth, "frame {i}");
            assert_eq!(colour, want_colour, "frame {i}");
            assert_eq!(source.recorded_seq(), Some(40 + i));
            ticks.push(source.device_ticks());
        }
        // The 32-bit device stamp wrapped between frames 0 and 1.
        assert_eq!(
            ticks,
            [u64::from(u32::MAX - 200), (1 << 32) + 66, (1 << 32) + 333]
        );
        assert!(matches!(
            source.read_frame(3, &mut depth, &mut colour),
            Err(SourceError::End)
        ));

        // Cut inside frame 2: frames 0 and 1 play, then the error names
        // the file, the frame and its offset.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.join("cut.pcsraw");
        std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
        let mut source =
            crate::replay::open(&cut, true, None, "--calibration", DecodeThreads::One).unwrap();
        for i in 0..2 {
            source.read_frame(i, &mut depth, &mut colour).unwrap();
        }
        let e = source
            .read_frame(2, &mut depth, &mut colour)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cut.pcsraw: frame 2 at byte"), "{e}");
        assert!(e.contains("truncated"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
