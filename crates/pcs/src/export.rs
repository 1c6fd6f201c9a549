//! `pcs export`: one depth image (or one frame of a pcs recording or of a
//! raw Kinect v2 recording) as a PCD or PLY point cloud, for PCL, Open3D,
//! CloudCompare; or every frame of a recording as MCAP.
//!
//! Deprojected exactly as PCL's grabber does (`pcs_formats::depth_to_cloud`):
//! camera frame, metres (x right, y down, z forward). With `--pose` the
//! points are moved to field coordinates, still in metres (origin at the
//! field centre, z up). Not for: the live stream (use a client) or
//! filtering (no crop box here).

use std::path::{Path, PathBuf};

use anyhow::Context;
use pcs_acquire::kinect2::raw::RawDecoder;
use pcs_formats::image::{self, MILLIMETRES_PER_M};
use pcs_formats::kinect2_raw::{RawFrame, RawRecordingReader, is_raw_recording};
use pcs_formats::recording::RecordingReader;
use pcs_formats::{
    Intrinsics, PcdEncoding, PcdWriteOptions, PlyEncoding, PlyWriteOptions, pcd, ply,
};
use pcs_geometry::CalibrationFile;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EncodingArg {
    Ascii,
    Binary,
    /// PCD only (LZF).
    #[value(name = "binary_compressed")]
    BinaryCompressed,
}

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Output unit: metres. Camera frame (x right, y down, z forward) by default; \
                  field coordinates (origin at the field centre, z up) with --pose."
)]
pub struct ExportArgs {
    /// 16-bit depth image (PNG or TIFF).
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "recording",
        conflicts_with = "recording"
    )]
    pub depth: Option<PathBuf>,
    /// Registered colour image (PNG, JPEG, TIFF), same size as the depth.
    #[arg(long, value_name = "FILE", alias = "colour", requires = "depth")]
    pub color: Option<PathBuf>,
    /// A pcs recording, or a raw Kinect v2 recording (`pcs record --raw`,
    /// decoded as its replay decodes it), to take the frame from (depth
    /// and colour); with an `--out` ending .mcap, every frame of it.
    #[arg(long, value_name = "FILE")]
    pub recording: Option<PathBuf>,
    /// With --recording: the frame index in the file (from 0).
    #[arg(long, requires = "recording")]
    pub frame: Option<u64>,
    /// Calibration TOML to take the intrinsics from.
    #[arg(long, value_name = "CAL.toml", conflicts_with_all = ["fx", "fy", "cx", "cy"])]
    pub intrinsics: Option<PathBuf>,
    /// Focal length x in pixels.
    #[arg(long, requires_all = ["fy", "cx", "cy"])]
    pub fx: Option<f64>,
    #[arg(long, requires = "fx")]
    pub fy: Option<f64>,
    #[arg(long, requires = "fx")]
    pub cx: Option<f64>,
    #[arg(long, requires = "fx")]
    pub cy: Option<f64>,
    /// Depth units per metre of --depth (1000 = mm, 5000 = TUM). Recordings are mm.
    #[arg(long, default_value_t = MILLIMETRES_PER_M)]
    pub depth_scale: f64,
    /// Calibration TOML whose field_from_camera moves the points to field
    /// coordinates (output still in metres).
    #[arg(long, value_name = "CAL.toml")]
    pub pose: Option<PathBuf>,
    /// The cloud to write: .pcd or .ply; or .mcap with --recording (every
    /// frame as foxglove.RawImage depth and colour).
    #[arg(long, value_name = "OUT.pcd|OUT.ply|OUT.mcap")]
    pub out: PathBuf,
    /// Replace `--out` if it exists (without it an existing file is kept).
    #[arg(long)]
    pub force: bool,
    /// Keep the image layout (width × height, NaN where there is no depth).
    #[arg(long)]
    pub organized: bool,
    /// How the file stores the points.
    #[arg(long, value_enum, default_value_t = EncodingArg::Binary)]
    pub encoding: EncodingArg,
}

/// The frames of a recording: a pcs recording's as stored, or a raw
/// Kinect v2 recording's (`pcs record --raw`) decoded as its replay
/// decodes them (`pcs_acquire::kinect2::raw::RawDecoder`).
struct RecordingFrames {
    width: u32,
    height: u32,
    camera_id: u16,
    /// The intrinsics the file carries: a pcs recording's header's, if it
    /// has them; a raw recording's IR camera's.
    intrinsics: Option<pcs_geometry::Intrinsics>,
    /// The calibration a pcs recording's header carries.
    calibration_toml: Option<String>,
    reader: FramesReader,
}

enum FramesReader {
    Pcs(Box<RecordingReader<std::io::BufReader<std::fs::File>>>),
    Raw(Box<RawFrames>),
}

struct RawFrames {
    reader: RawRecordingReader<std::io::BufReader<std::fs::File>>,
    decoder: RawDecoder,
    frame: RawFrame,
}

/// One frame of a [`RecordingFrames`].
struct ExportFrame {
    frame_number: u64,
    capture_time_ns: u64,
    depth_mm: Vec<u16>,
    colour: Vec<[u8; 3]>,
}

impl RecordingFrames {
    /// Opens `path`, of either format (told apart by its first bytes).
    fn open(path: &Path) -> anyhow::Result<RecordingFrames> {
        // A file that cannot be read is left to the pcs recording reader,
        // whose error names it.
        let mut magic = Vec::with_capacity(8);
        let read = std::fs::File::open(path)
            .and_then(|f| std::io::Read::read_to_end(&mut std::io::Read::take(f, 8), &mut magic));
        if read.is_err() || !is_raw_recording(&magic) {
            let reader = RecordingReader::open(path)?;
            let header = reader.header().clone();
            let intrinsics =
                pcs_acquire::replay::recording_intrinsics(path, &header, None, "--intrinsics").ok();
            return Ok(RecordingFrames {
                width: u32::from(header.width),
                height: u32::from(header.height),
                camera_id: header.camera_id,
                intrinsics,
                calibration_toml: Some(header.calibration_toml).filter(|t| !t.is_empty()),
                reader: FramesReader::Pcs(Box::new(reader)),
            });
        }
        let reader = RawRecordingReader::open(path)?;
        let decoder = RawDecoder::new(reader.header(), pcs_kinect2_decode::DecodeThreads::One)
            .map_err(|e| anyhow::anyhow!("--recording {}: {e}", path.display()))?;
        Ok(RecordingFrames {
            width: pcs_kinect2_decode::WIDTH as u32,
            height: pcs_kinect2_decode::HEIGHT as u32,
            camera_id: reader.header().camera_id,
            intrinsics: Some(decoder.intrinsics()),
            calibration_toml: None,
            reader: FramesReader::Raw(Box::new(RawFrames {
                reader,
                decoder,
                frame: RawFrame::default(),
            })),
        })
    }

    /// The next frame, `None` at the end.
    fn next(&mut self) -> anyhow::Result<Option<ExportFrame>> {
        match &mut self.reader {
            FramesReader::Pcs(reader) => Ok(reader.next_frame()?.map(|f| ExportFrame {
                frame_number: f.frame_number,
                capture_time_ns: f.capture_time_ns,
                depth_mm: f.depth_mm,
                colour: f.colour,
            })),
            FramesReader::Raw(raw) => {
                let RawFrames {
                    reader,
                    decoder,
                    frame,
                } = &mut **raw;
                if !reader.read_into(frame)? {
                    return Ok(None);
                }
                let pixels = pcs_kinect2_decode::PIXELS;
                let mut depth_mm = vec![0u16; pixels];
                let mut colour = vec![pcs_geometry::Rgb8::default(); pixels];
                decoder
                    .decode(&frame.depth_packet, &frame.jpeg, &mut depth_mm, &mut colour)
                    .with_context(|| {
                        format!("{}: frame {}", reader.file().display(), frame.frame_number)
                    })?;
                Ok(Some(ExportFrame {
                    frame_number: frame.frame_number,
                    capture_time_ns: frame.info.capture_time_ns,
                    depth_mm,
                    colour: colour.iter().map(|c| [c.r, c.g, c.b]).collect(),
                }))
            }
        }
    }

    /// The number of the frame [`next`](Self::next) reads next.
    fn next_frame_number(&self) -> u64 {
        match &self.reader {
            FramesReader::Pcs(reader) => reader.next_frame_number(),
            FramesReader::Raw(raw) => raw.reader.next_frame_number(),
        }
    }
}

struct Input {
    width: u32,
    height: u32,
    depth: Vec<u16>,
    units_per_m: f64,
    colour: Option<Vec<[u8; 3]>>,
    /// Intrinsics the input itself carries (a recording's header).
    own_intrinsics: Option<Intrinsics>,
}

fn read_input(args: &ExportArgs) -> anyhow::Result<Input> {
    if let Some(path) = &args.recording {
        if args.depth_scale != MILLIMETRES_PER_M {
            anyhow::bail!("--depth-scale: recordings are in millimetres; only with --depth");
        }
        let wanted = args.frame.unwrap_or(0);
        let mut frames = RecordingFrames::open(path)?;
        loop {
            let Some(frame) = frames.next()? else {
                anyhow::bail!(
                    "--frame {wanted}: {} has only {} frames",
                    path.display(),
                    frames.next_frame_number()
                );
            };
            if frame.frame_number == wanted {
                return Ok(Input {
                    width: frames.width,
                    height: frames.height,
                    depth: frame.depth_mm,
                    units_per_m: MILLIMETRES_PER_M,
                    colour: Some(frame.colour),
                    own_intrinsics: frames.intrinsics.map(|k| Intrinsics {
                        fx: k.fx,
                        fy: k.fy,
                        cx: k.cx,
                        cy: k.cy,
                    }),
                });
            }
        }
    }
    let path = args
        .depth
        .as_deref()
        .context("--depth or --recording is required")?;
    let depth = image::read_depth_raw(path)?;
    let colour = match &args.color {
        Some(c) => {
            let colour = image::read_colour(c)?;
            if (colour.width, colour.height) != (depth.width, depth.height) {
                anyhow::bail!(
                    "--color {} is {}×{} but --depth {} is {}×{}; they must be registered (same size)",
                    c.display(),
                    colour.width,
                    colour.height,
                    path.display(),
                    depth.width,
                    depth.height
                );
            }
            Some(colour.pixels)
        }
        None => None,
    };
    Ok(Input {
        width: depth.width,
        height: depth.height,
        depth: depth.depth,
        units_per_m: args.depth_scale,
        colour,
        own_intrinsics: None,
    })
}

fn load_calibration(path: &Path) -> anyhow::Result<CalibrationFile> {
    Ok(CalibrationFile::load(path)?)
}

pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    let ext = args
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let is_pcd = match ext.as_deref() {
        Some("pcd") => true,
        Some("ply") => false,
        Some("mcap") => return export_mcap(&args),
        _ => anyhow::bail!("--out {}: name it .pcd, .ply or .mcap", args.out.display()),
    };
    if args.recording.is_some() && args.frame.is_none() {
        anyhow::bail!("--recording: needs --frame N (or an --out ending .mcap for every frame)");
    }
    if !is_pcd && args.encoding == EncodingArg::BinaryCompressed {
        anyhow::bail!("--encoding binary_compressed: PCD only; PLY is ascii or binary");
    }
    let input = read_input(&args)?;
    let intrinsics = if let Some(path) = &args.intrinsics {
        let k = load_calibration(path)?.intrinsics;
        if (k.width, k.height) != (input.width, input.height) {
            anyhow::bail!(
                "--intrinsics {}: {}×{} but the depth image is {}×{}",
                path.display(),
                k.width,
                k.height,
                input.width,
                input.height
            );
        }
        Intrinsics {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        }
    } else if let (Some(fx), Some(fy), Some(cx), Some(cy)) = (args.fx, args.fy, args.cx, args.cy) {
        Intrinsics { fx, fy, cx, cy }
    } else if let Some(k) = input.own_intrinsics {
        k
    } else {
        anyhow::bail!("intrinsics: pass --intrinsics CAL.toml or --fx --fy --cx --cy")
    };
    let mut cloud = pcs_formats::depth_to_cloud(
        &input.depth,
        input.width,
        input.height,
        intrinsics,
        input.units_per_m,
        input.colour.as_deref(),
        args.organized,
    )
    .context("deprojecting")?;
    if let Some(path) = &args.pose {
        let pose = load_calibration(path)?
            .pose()
            .map_err(|m| anyhow::anyhow!("--pose {}: {m}", path.display()))?;
        let iso = pose.field_from_camera;
        for p in cloud.points.iter_mut().filter(|p| p.is_valid()) {
            // The pose is in mm; the cloud stays in metres.
            let mm = nalgebra::Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)) * 1000.0;
            let field = iso * mm / 1000.0;
            (p.x, p.y, p.z) = (field.x as f32, field.y as f32, field.z as f32);
        }
    }
    // Checked last, so every other mistake in the command is reported first.
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "--out {} exists: give --force to replace it (it is left as it is)",
            args.out.display()
        );
    }
    let colour = cloud.has_colour();
    if is_pcd {
        let encoding = match args.encoding {
            EncodingArg::Ascii => PcdEncoding::Ascii,
            EncodingArg::Binary => PcdEncoding::Binary,
            EncodingArg::BinaryCompressed => PcdEncoding::BinaryCompressed,
        };
        pcd::write(&args.out, &cloud, &PcdWriteOptions::new(encoding, colour))?;
    } else {
        let encoding = match args.encoding {
            EncodingArg::Ascii => PlyEncoding::Ascii,
            _ => PlyEncoding::BinaryLittleEndian,
        };
        ply::write(&args.out, &cloud, &PlyWriteOptions::new(encoding, colour))?;
    }
    eprintln!(
        "pcs export: {} points ({} valid) written to {}",
        cloud.points.len(),
        cloud.valid_points().count(),
        args.out.display()
    );
    Ok(())
}

/// `--recording X.pcsrec --out X.mcap`: every frame as MCAP
/// (`crate::mcap_out`), progress on stderr.
fn export_mcap(args: &ExportArgs) -> anyhow::Result<()> {
    let Some(path) = &args.recording else {
        anyhow::bail!(
            "--out {}: MCAP is exported from a --recording",
            args.out.display()
        );
    };
    if args.depth.is_some() || args.frame.is_some() || args.pose.is_some() || args.organized {
        anyhow::bail!(
            "--out {}: an MCAP export takes every frame of --recording as images; \
             --frame, --pose, --organized and --depth do not apply",
            args.out.display()
        );
    }
    let mut frames = RecordingFrames::open(path)?;
    let calibration = if let Some(p) = &args.intrinsics {
        Some(load_calibration(p)?)
    } else {
        frames
            .calibration_toml
            .as_deref()
            .and_then(|t| CalibrationFile::parse(t).ok())
    };
    let intrinsics =
        if let (Some(fx), Some(fy), Some(cx), Some(cy)) = (args.fx, args.fy, args.cx, args.cy) {
            Some([fx, fy, cx, cy])
        } else if args.intrinsics.is_none() {
            frames.intrinsics.map(|k| [k.fx, k.fy, k.cx, k.cy])
        } else {
            None
        };
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "--out {} exists: give --force to replace it (it is left as it is)",
            args.out.display()
        );
    }
    let writer = pcs_formats::mcap::McapWriter::create(&args.out, args.force)?;
    let mut out = crate::mcap_out::CameraMcap::new(writer, frames.camera_id);
    let mut last_print = std::time::Instant::now();
    let (width, height) = (frames.width as u16, frames.height as u16);
    while let Some(frame) = frames.next()? {
        let image = crate::mcap_out::DepthImage {
            time_ns: frame.capture_time_ns,
            width,
            height,
            depth_mm: &frame.depth_mm,
            colour: &frame.colour,
        };
        out.append(&image, intrinsics, calibration.as_ref())?;
        if last_print.elapsed().as_secs_f64() >= 1.0 {
            last_print = std::time::Instant::now();
            eprintln!(
                "pcs export: {} frames, {:.1} MB written to {}",
                out.frames(),
                out.writer.bytes() as f64 / 1e6,
                args.out.display()
            );
        }
    }
    let frames = out.frames();
    let bytes = out.writer.finish()?;
    eprintln!(
        "pcs export: {frames} frames of {} written to {} ({:.1} MB)",
        path.display(),
        args.out.display(),
        bytes as f64 / 1e6
    );
    Ok(())
}
