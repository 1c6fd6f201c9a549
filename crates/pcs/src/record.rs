//! `pcs record`: a tap on one camera's depth hop writing every frame it
//! receives to a pcs recording (`docs/RECORDING.md`), whatever the source.
//!
//! It is a receiver like the next stage (the hop takes up to four), so it
//! never slows acquire: when it cannot keep up, frames are dropped from the
//! recording and counted. Not for: recording the later hops (field clouds)
//! or the network stream.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use pcs_formats::recording::{RecordingHeader, RecordingWriter};
use pcs_frame::channel::Shm;
use pcs_frame::{DepthFrame, Stage, TruthRecord, service};
use pcs_geometry::CalibrationFile;
use pcs_metrics::now_ns;

#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Camera id whose depth frames to record.
    #[arg(long)]
    pub camera: u16,
    /// The recording to write; refused if it exists, unless --force.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Replace an existing --out file.
    #[arg(long)]
    pub force: bool,
    /// Stop after this many frames.
    #[arg(long, conflicts_with = "seconds")]
    pub frames: Option<u64>,
    /// Stop this many seconds after the first frame.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// The camera's calibration TOML, stored in the recording with its
    /// intrinsics; without it the intrinsics the source sends with its
    /// frames are recorded (a device's own, or those acquire was given).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// LZF-compress each frame's payload where that makes it smaller
    /// (lossless; costs CPU, see docs/RECORDING.md).
    #[arg(long)]
    pub compress: bool,
    /// Free-form description stored in the recording.
    #[arg(long)]
    pub description: Option<String>,
    /// Shared-memory instance of the pipeline to tap.
    #[arg(long, default_value = "default")]
    pub instance: String,
    /// Record a Kinect v2's raw depth packets, colour JPEGs, device tables
    /// and camera parameters (the raw Kinect v2 recording,
    /// docs/RECORDING.md), to decode the match again later. Opens the
    /// device itself, as the camera's acquire stage on `--pipeline pcs
    /// --record-raw OUT` (and sends the decoded frames on the camera's
    /// depth hop as that stage does), so it runs instead of the camera's
    /// acquire, not beside it. Needs the `kinect2` feature.
    #[arg(long, conflicts_with_all = ["compress", "calibration", "format", "description"])]
    pub raw: bool,
    /// With --raw: the Kinect v2's serial number (default: the first).
    #[arg(long, value_name = "S", requires = "raw")]
    pub serial: Option<String>,
    /// With --raw: the colour camera's exposure fixed at MS ms, as the
    /// camera's `colour_exposure_ms` in `pcs up` (default: automatic).
    #[arg(long, value_name = "MS", requires = "raw")]
    pub colour_exposure_ms: Option<f32>,
    /// pcsrec (pcs's own, docs/RECORDING.md) or mcap (foxglove.RawImage
    /// depth 16UC1 and colour rgb8, with the camera's calibration and pose).
    #[arg(long, value_enum, default_value_t = RecordFormat::Pcsrec)]
    pub format: RecordFormat,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordFormat {
    Pcsrec,
    Mcap,
}

pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    if args.raw {
        return run_raw(&args);
    }
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "--out {}: exists; pass --force to replace it",
            args.out.display()
        );
    }
    if truth_path(&args.out).exists() && !args.force {
        anyhow::bail!(
            "{}: exists (the ground truth of an earlier recording); pass --force to replace it",
            truth_path(&args.out).display()
        );
    }
    if args.frames == Some(0) {
        anyhow::bail!("--frames 0: record at least 1 frame");
    }
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        anyhow::bail!("--seconds {s}: must be a positive number of seconds");
    }
    let calibration = match &args.calibration {
        Some(path) => {
            let file = CalibrationFile::load(path)?;
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("--calibration {}", path.display()))?;
            Some((file, text))
        }
        None => None,
    };

    if args.format == RecordFormat::Mcap {
        return run_mcap(&args, calibration.map(|(file, _)| file));
    }
    let shm = Shm::open(&args.instance, &format!("record-{}", args.camera))?;
    let hop = service::output_of(Stage::Acquire, args.camera).context("acquire has an output")?;
    let mut input = shm.receiver::<DepthFrame>(&hop)?;
    let mut truth_in = shm.receiver::<TruthRecord>(&service::truth_of(args.camera))?;
    let truth_path = truth_path(&args.out);
    let mut truth: Option<TruthWriter> = None;
    let mut truth_match = TruthMatch::default();
    let interactive = std::io::stderr().is_terminal();
    let mut writer: Option<RecordingWriter<_>> = None;
    let mut first_at: Option<Instant> = None;
    let mut last_print = Instant::now();
    let mut window = (Instant::now(), 0u64);
    let mut fps = 0.0;
    let dropped_before = input.dropped();
    // Where each whole frame ends (seq, bytes), to cut back to after a
    // failed write.
    let mut frame_ends: Vec<(u64, u64)> = Vec::new();
    let mut header_bytes = 0;
    let mut write_failed = false;

    let mut result = (|| -> anyhow::Result<()> {
        loop {
            if shm.terminated()
                || args
                    .frames
                    .is_some_and(|n| writer.as_ref().is_some_and(|w| w.frames() >= n))
                || args
                    .seconds
                    .is_some_and(|s| first_at.is_some_and(|t| t.elapsed().as_secs_f64() >= s))
            {
                return Ok(());
            }
            // Truth travels on its own hop: match it to recorded frames by seq.
            while let Some(record) = truth_in.receive()? {
                truth_match
                    .truth(record.payload(), &truth_path, args.force, &mut truth)
                    .inspect_err(|_| write_failed = true)?;
            }
            let Some(sample) = input.receive()? else {
                input.wait(Duration::from_millis(100))?;
                continue;
            };
            let frame = sample.payload();
            let h = frame.header;
            let (depth, colour) = frame.pixels();
            if writer.is_none() {
                let w = open_writer(&args, &h, calibration.as_ref())?;
                header_bytes = w.bytes();
                writer = Some(w);
                first_at = Some(Instant::now());
                window = (Instant::now(), 0);
            }
            let Some(w) = writer.as_mut() else {
                continue;
            };
            let header = w.header();
            if (h.width, h.height) != (header.width, header.height) {
                anyhow::bail!(
                    "frame seq {} is {}×{} but the recording is {}×{}; stopped (earlier frames kept)",
                    h.seq,
                    h.width,
                    h.height,
                    header.width,
                    header.height
                );
            }
            let colour: &[[u8; 3]] = bytemuck_rgb(colour);
            if let Err(e) = w.append(h.seq, h.capture_time_ns, depth, colour) {
                write_failed = true;
                return Err(e.into());
            }
            frame_ends.push((h.seq, w.bytes()));
            drop(sample);
            truth_match
                .recorded(h.seq, &truth_path, args.force, &mut truth)
                .inspect_err(|_| write_failed = true)?;

            if window.0.elapsed() >= Duration::from_secs(1) {
                fps = (w.frames() - window.1) as f64 / window.0.elapsed().as_secs_f64();
                window = (Instant::now(), w.frames());
            }
            let every = if interactive { 0.25 } else { 5.0 };
            if last_print.elapsed().as_secs_f64() >= every {
                last_print = Instant::now();
                progress(w, fps, input.dropped() - dropped_before, interactive);
            }
        }
    })();

    // The last frame's truth may still be on its way.
    if writer.is_some() {
        std::thread::sleep(Duration::from_millis(50));
        while let Ok(Some(record)) = truth_in.receive() {
            if let Err(e) = truth_match.truth(record.payload(), &truth_path, args.force, &mut truth)
            {
                if write_failed {
                    // Already stopping for a failed write: the cut below
                    // leaves this truth's frame out.
                    break;
                }
                write_failed = true;
                result = Err(e);
                break;
            }
        }
    }
    if write_failed && let Some(w) = writer.take() {
        let had_truth = truth.is_some();
        let kept = cut_back(w, truth.take(), &frame_ends, header_bytes)?;
        let e = result
            .err()
            .unwrap_or_else(|| anyhow::anyhow!("a write failed"));
        let truth_note = if had_truth {
            format!(" ({} to the same frame)", truth_path.display())
        } else {
            String::new()
        };
        return Err(e.context(format!(
            "pcs record stopped: {} cut back to its last whole frame{truth_note}, \
             {kept} frames kept",
            args.out.display()
        )));
    }
    if let Some(t) = truth.take() {
        let lines = t.finish()?;
        eprintln!(
            "pcs record: ground truth of {lines} frames written to {}",
            truth_path.display()
        );
    }
    let dropped = input.dropped() - dropped_before;
    match writer {
        Some(w) => {
            if interactive {
                progress(&w, fps, dropped, interactive);
                eprintln!();
            }
            // The average rate over the whole recording.
            let seconds = first_at.map_or(0.0, |t| t.elapsed().as_secs_f64());
            let fps = if seconds > 0.0 {
                w.frames() as f64 / seconds
            } else {
                fps
            };
            let (frames, bytes) = (w.frames(), w.bytes());
            w.finish()?;
            eprintln!(
                "pcs record: {frames} frames, {:.1} MB, {fps:.1} fps written to {} \
                 ({dropped} dropped by the hop)",
                bytes as f64 / 1e6,
                args.out.display()
            );
        }
        None => eprintln!(
            "pcs record: no frame arrived from camera {} (instance {}); nothing written",
            args.camera, args.instance
        ),
    }
    result
}

/// The Kinect v2's frame rate, to turn `--seconds` into frames for `--raw`
/// (and `bench --kinect2-decode`'s frame interval).
pub(crate) const KINECT2_FPS: f64 = 30.0;

/// `pcs record --raw`: the camera's acquire stage on the pcs pipeline
/// with `--record-raw`. Raw packets exist only in the process that holds
/// the device's USB connection and travel on no hop (3 MB each), so this
/// cannot tap a running pipeline as the other formats do.
fn run_raw(args: &RecordArgs) -> anyhow::Result<()> {
    pcs_acquire::SourceKind::Kinect2.check_built("pcs record --raw")?;
    if args.frames == Some(0) {
        anyhow::bail!("--frames 0: record at least 1 frame");
    }
    let frames = match args.seconds {
        Some(s) if !(s.is_finite() && s > 0.0) => {
            anyhow::bail!("--seconds {s}: must be a positive number of seconds")
        }
        Some(s) => Some((s * KINECT2_FPS).ceil() as u64),
        None => args.frames,
    };
    if args.out.exists() {
        if !args.force {
            anyhow::bail!(
                "--out {}: exists; pass --force to replace it",
                args.out.display()
            );
        }
        std::fs::remove_file(&args.out)
            .with_context(|| format!("--out {}: cannot replace it", args.out.display()))?;
    }
    let mut acquire = pcs_acquire::AcquireArgs::new(args.camera, &args.instance);
    acquire.source = pcs_acquire::SourceKind::Kinect2;
    acquire.pipeline = Some(pcs_acquire::PipelineArg::Pcs);
    acquire.serial = args.serial.clone();
    acquire.colour_exposure_ms = args.colour_exposure_ms;
    acquire.record_raw = Some(args.out.clone());
    acquire.frames = frames;
    pcs_acquire::run(&acquire)
}

/// After a failed write (a full disk): cuts the recording back to its last
/// whole frame, and to the last frame whose truth line was written whole
/// when there is a truth file, and the truth file to the same frame, so
/// both stay valid and match. Returns the frames kept.
fn cut_back(
    recording: RecordingWriter<std::io::BufWriter<std::fs::File>>,
    truth: Option<TruthWriter>,
    frame_ends: &[(u64, u64)],
    header_bytes: u64,
) -> anyhow::Result<usize> {
    let last_frame = frame_ends.last().map(|&(seq, _)| seq);
    let last_seq = match &truth {
        Some(t) => t.line_ends.last().map(|&(seq, _)| seq).min(last_frame),
        None => last_frame,
    };
    let kept = last_seq.map_or(0, |last| {
        frame_ends.partition_point(|&(seq, _)| seq <= last)
    });
    let bytes = kept
        .checked_sub(1)
        .map_or(header_bytes, |i| frame_ends[i].1);
    recording.truncate_to(bytes)?;
    if let Some(t) = truth {
        t.truncate_after(last_seq)?;
    }
    Ok(kept)
}

/// Where the ground truth of a recording goes: beside it, `<out>.truth.jsonl`.
pub fn truth_path(out: &std::path::Path) -> PathBuf {
    let mut name = out.as_os_str().to_owned();
    name.push(".truth.jsonl");
    PathBuf::from(name)
}

/// Pairs truth records with recorded frames by seq: either may arrive
/// first, and truth of frames not recorded (before the first, after the
/// last) is left out. Both sides are bounded.
#[derive(Default)]
struct TruthMatch {
    frames_waiting: std::collections::VecDeque<u64>,
    truth_waiting: std::collections::VecDeque<(u64, String, u64)>,
}

/// How many unmatched frames or truth records are kept.
const TRUTH_MATCH_WINDOW: usize = 64;

impl TruthMatch {
    fn recorded(
        &mut self,
        seq: u64,
        path: &std::path::Path,
        force: bool,
        out: &mut Option<TruthWriter>,
    ) -> anyhow::Result<()> {
        if let Some(i) = self.truth_waiting.iter().position(|(s, _, _)| *s == seq) {
            let (seq, json, capture) = self.truth_waiting.remove(i).expect("position is valid");
            return writer(out, path, force)?.append(seq, capture, &json);
        }
        self.frames_waiting.push_back(seq);
        if self.frames_waiting.len() > TRUTH_MATCH_WINDOW {
            self.frames_waiting.pop_front();
        }
        Ok(())
    }

    fn truth(
        &mut self,
        r: &TruthRecord,
        path: &std::path::Path,
        force: bool,
        out: &mut Option<TruthWriter>,
    ) -> anyhow::Result<()> {
        let seq = r.header.seq;
        let json = r
            .json()
            .with_context(|| format!("ground truth of frame {seq} is not UTF-8"))?;
        if let Some(i) = self.frames_waiting.iter().position(|s| *s == seq) {
            self.frames_waiting.remove(i);
            return writer(out, path, force)?.append(seq, r.header.capture_time_ns, json);
        }
        self.truth_waiting
            .push_back((seq, json.to_owned(), r.header.capture_time_ns));
        if self.truth_waiting.len() > TRUTH_MATCH_WINDOW {
            self.truth_waiting.pop_front();
        }
        Ok(())
    }
}

/// The truth file, created when the first truth is matched.
fn writer<'a>(
    out: &'a mut Option<TruthWriter>,
    path: &std::path::Path,
    force: bool,
) -> anyhow::Result<&'a mut TruthWriter> {
    if out.is_none() {
        *out = Some(TruthWriter::create(path, force)?);
    }
    Ok(out.as_mut().expect("just created"))
}

/// Ground truth beside a recording: one JSON object per line,
/// `{"seq": N, "capture_time_ns": T, "truth": {…}}`, in arrival order.
struct TruthWriter {
    file: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    /// Where each whole line ends (seq, bytes), to cut back to.
    line_ends: Vec<(u64, u64)>,
}

impl TruthWriter {
    fn create(path: &std::path::Path, force: bool) -> anyhow::Result<TruthWriter> {
        let mut options = std::fs::OpenOptions::new();
        options.write(true);
        if force {
            options.create(true).truncate(true);
        } else {
            options.create_new(true);
        }
        let file = options
            .open(path)
            .with_context(|| format!("creating {} (pass --force to replace it)", path.display()))?;
        Ok(TruthWriter {
            file: std::io::BufWriter::new(file),
            path: path.to_owned(),
            line_ends: Vec::new(),
        })
    }

    fn append(&mut self, seq: u64, capture_time_ns: u64, json: &str) -> anyhow::Result<()> {
        let line =
            format!("{{\"seq\":{seq},\"capture_time_ns\":{capture_time_ns},\"truth\":{json}}}\n");
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.flush())
            .with_context(|| format!("writing {}", self.path.display()))?;
        let end = self.line_ends.last().map_or(0, |&(_, end)| end) + line.len() as u64;
        self.line_ends.push((seq, end));
        Ok(())
    }

    /// Cuts the file back to the lines of frames up to `last_seq` (lines are
    /// in seq order), dropping what is buffered and not written.
    fn truncate_after(self, last_seq: Option<u64>) -> anyhow::Result<()> {
        let kept = last_seq.map_or(0, |last| {
            self.line_ends.partition_point(|&(seq, _)| seq <= last)
        });
        let bytes = kept.checked_sub(1).map_or(0, |i| self.line_ends[i].1);
        let (file, _unwritten) = self.file.into_parts();
        file.set_len(bytes)
            .and_then(|()| file.sync_all())
            .with_context(|| {
                format!(
                    "cutting {} back to its last whole line",
                    self.path.display()
                )
            })
    }

    fn finish(mut self) -> anyhow::Result<u64> {
        self.file
            .flush()
            .with_context(|| format!("writing {}", self.path.display()))?;
        Ok(self.line_ends.len() as u64)
    }
}

fn progress<W: Write>(w: &RecordingWriter<W>, fps: f64, dropped: u64, interactive: bool) {
    let line = format!(
        "pcs record: {} frames, {:.1} MB, {fps:.1} fps, {dropped} dropped",
        w.frames(),
        w.bytes() as f64 / 1e6
    );
    if interactive {
        eprint!("\r{line}\x1b[K");
    } else {
        eprintln!("{line}");
    }
}

fn bytemuck_rgb(colour: &[pcs_geometry::Rgb8]) -> &[[u8; 3]] {
    bytemuck::cast_slice(colour)
}

fn open_writer(
    args: &RecordArgs,
    h: &pcs_frame::FrameHeader,
    calibration: Option<&(CalibrationFile, String)>,
) -> anyhow::Result<RecordingWriter<std::io::BufWriter<std::fs::File>>> {
    let mut header = RecordingHeader {
        camera_id: h.camera_id,
        width: h.width,
        height: h.height,
        frame_rate: 0.0,
        compressed: args.compress,
        description: args.description.clone().unwrap_or_else(|| {
            format!(
                "pcs record: camera {} of instance {}, started at {} ns",
                args.camera,
                args.instance,
                now_ns()
            )
        }),
        ..Default::default()
    };
    // The source's own intrinsics (a Kinect v2's factory values) unless a
    // calibration file is given; a calibration's replace them.
    if let Some(k) = h.intrinsics() {
        (header.fx, header.fy, header.cx, header.cy) = (k.fx, k.fy, k.cx, k.cy);
    }
    if let Some((file, text)) = calibration {
        check_calibration_size(file, args.camera, h)?;
        let k = file.intrinsics;
        (header.fx, header.fy, header.cx, header.cy) = (k.fx, k.fy, k.cx, k.cy);
        header.calibration_toml = text.clone();
    }
    Ok(RecordingWriter::create(&args.out, header, args.force)?)
}

/// `--calibration`'s image size must be the frames'.
fn check_calibration_size(
    calibration: &CalibrationFile,
    camera: u16,
    h: &pcs_frame::FrameHeader,
) -> anyhow::Result<()> {
    let k = calibration.intrinsics;
    if (k.width, k.height) != (u32::from(h.width), u32::from(h.height)) {
        anyhow::bail!(
            "--calibration: intrinsics are {}×{} but camera {camera}'s frames are {}×{}",
            k.width,
            k.height,
            h.width,
            h.height
        );
    }
    Ok(())
}

/// `--format mcap`: the frames as MCAP (`crate::mcap_out`). Ground truth is
/// not written; a failed write ends it with the file closed as far as it
/// got.
fn run_mcap(args: &RecordArgs, calibration: Option<CalibrationFile>) -> anyhow::Result<()> {
    if args.compress {
        anyhow::bail!("--compress: pcsrec only (MCAP chunks are always zstd-compressed)");
    }
    let shm = Shm::open(&args.instance, &format!("record-{}", args.camera))?;
    let hop = service::output_of(Stage::Acquire, args.camera).context("acquire has an output")?;
    let mut input = shm.receiver::<DepthFrame>(&hop)?;
    let writer = pcs_formats::mcap::McapWriter::create(&args.out, args.force)?;
    let mut out = crate::mcap_out::CameraMcap::new(writer, args.camera);
    let interactive = std::io::stderr().is_terminal();
    let dropped_before = input.dropped();
    let mut first_at: Option<Instant> = None;
    let mut last_print = Instant::now();
    let progress = |out: &crate::mcap_out::CameraMcap, dropped: u64, end: &str| {
        let line = format!(
            "pcs record: {} frames, {:.1} MB, {dropped} dropped",
            out.frames(),
            out.writer.bytes() as f64 / 1e6
        );
        if interactive {
            eprint!("\r{line}\x1b[K{end}");
        } else {
            eprintln!("{line}");
        }
    };
    let result = (|| -> anyhow::Result<()> {
        while !(shm.terminated()
            || args.frames.is_some_and(|n| out.frames() >= n)
            || args
                .seconds
                .is_some_and(|s| first_at.is_some_and(|t| t.elapsed().as_secs_f64() >= s)))
        {
            let Some(sample) = input.receive()? else {
                input.wait(Duration::from_millis(100))?;
                continue;
            };
            let frame = sample.payload();
            let h = frame.header;
            let (depth, colour) = frame.pixels();
            if let Some(c) = &calibration {
                check_calibration_size(c, args.camera, &h)?;
            }
            first_at.get_or_insert_with(Instant::now);
            // Without --calibration, the intrinsics acquire sends with the
            // frames (a Kinect v2's own), as the native format keeps them.
            let carried = h
                .intrinsics()
                .filter(|_| calibration.is_none())
                .map(|k| [k.fx, k.fy, k.cx, k.cy]);
            let image = crate::mcap_out::DepthImage {
                time_ns: h.capture_time_ns,
                width: h.width,
                height: h.height,
                depth_mm: depth,
                colour: bytemuck_rgb(colour),
            };
            out.append(&image, carried, calibration.as_ref())?;
            drop(sample);
            let every = if interactive { 0.25 } else { 5.0 };
            if last_print.elapsed().as_secs_f64() >= every {
                last_print = Instant::now();
                progress(&out, input.dropped() - dropped_before, "");
            }
        }
        Ok(())
    })();
    let dropped = input.dropped() - dropped_before;
    let frames = out.frames();
    let bytes = out.writer.finish();
    if interactive {
        eprintln!();
    }
    match (&result, bytes) {
        (_, Ok(bytes)) => eprintln!(
            "pcs record: {frames} frames, {:.1} MB written to {} ({dropped} dropped by the hop)",
            bytes as f64 / 1e6,
            args.out.display()
        ),
        (Ok(()), Err(e)) => return Err(e.into()),
        (Err(_), Err(e)) => eprintln!("pcs record: closing {}: {e}", args.out.display()),
    }
    result
}
