//! `pcs calibrate`: a camera's pose from a view of the calibration corner,
//! written as its calibration file with the quality figures; `--check`
//! measures a fresh view against an existing calibration. `pcs agreement`:
//! how well several calibrated cameras agree where they overlap.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;
use nalgebra::Point3;
use pcs_acquire::images::ImageFolderSource;
use pcs_acquire::{Source, SourceError};
use pcs_calibrate::depth::DepthAverage;
use pcs_calibrate::{CalibrateOptions, CalibrationReport, Quadrant, RansacOptions};
use pcs_frame::channel::Shm;
use pcs_frame::{DepthFrame, Stage, service};
use pcs_geometry::{CalibrationFile, CameraPose, Intrinsics, Rgb8};

/// Where the view of the corner comes from (exactly one).
#[derive(Args, Debug, Clone)]
#[group(required = true, multiple = false)]
pub struct ViewSource {
    /// The simulator's calibration scene, from the paper position of `--camera`.
    #[arg(long)]
    pub sim: bool,
    /// Frames of a running pipeline (`pcs up` or `pcs acquire`) of `--camera`.
    #[arg(long)]
    pub live: bool,
    /// A `pcs record` recording, or a raw Kinect v2 one (`pcs record
    /// --raw`, decoded as its replay decodes it).
    #[arg(long, value_name = "FILE")]
    pub recording: Option<PathBuf>,
    /// A 16-bit depth image (PNG or TIFF).
    #[arg(long, value_name = "FILE")]
    pub depth: Option<PathBuf>,
    /// A PCD or PLY file of points in the camera frame.
    #[arg(long, value_name = "FILE")]
    pub cloud: Option<PathBuf>,
}

#[derive(Args, Debug, Clone)]
pub struct ViewArgs {
    #[command(flatten)]
    pub source: ViewSource,
    /// Frames averaged (simulator, live, recording): noise falls as √N.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub frames: u32,
    /// Shared-memory instance of the live pipeline.
    #[arg(long, default_value = "default")]
    pub instance: String,
    /// Depth image units per metre (1000 = millimetres, 5000 = TUM).
    #[arg(long, default_value_t = 1000.0)]
    pub depth_scale: f64,
    /// Unit of the cloud file's coordinates.
    #[arg(long, default_value = "m", value_parser = ["m", "mm"])]
    pub cloud_unit: String,
    /// Intrinsics: the `[intrinsics]` of this calibration file. Default for
    /// live frames: those the frames carry (a device's own); for depth
    /// images: Kinect v2; a recording's own otherwise (as its replay takes
    /// them).
    #[arg(long, value_name = "CAL.toml")]
    pub intrinsics: Option<PathBuf>,
    /// Simulator: clutter (boxes, robots, a wall) around the boards.
    #[arg(long)]
    pub clutter: bool,
    /// Simulator: noise seed.
    #[arg(long, default_value_t = 2019)]
    pub sim_seed: u64,
    /// Simulator: which way the boards extend from the origin.
    #[arg(long, value_enum, default_value_t = SimBoards::Documented)]
    pub sim_boards: SimBoards,
}

/// `--sim-boards`: the simulator's board layout.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimBoards {
    /// The xz board along +x, the yz board along +y.
    Documented,
    /// Each board along the sign of the camera's own coordinate (the xz
    /// board along its x, the yz board along its y): give `--quadrant`.
    TowardCamera,
}

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Camera id (1–254).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=254))]
    pub camera: u16,
    #[command(flatten)]
    pub view: ViewArgs,
    /// Where to write the calibration file (default: print it).
    #[arg(long, value_name = "FILE", conflicts_with = "check")]
    pub out: Option<PathBuf>,
    /// Replace an existing `--out` file.
    #[arg(long)]
    pub force: bool,
    /// Measure the view against this calibration instead of calibrating.
    #[arg(long, value_name = "CAL.toml")]
    pub check: Option<PathBuf>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// RANSAC inlier band in metres (the paper: 0.05).
    #[arg(long, default_value_t = 0.05)]
    pub ransac_threshold_m: f64,
    /// RANSAC hypotheses per plane at most.
    #[arg(long, default_value_t = 2000)]
    pub ransac_iterations: usize,
    /// RANSAC success probability that ends the search early.
    #[arg(long, default_value_t = 0.9999)]
    pub ransac_probability: f64,
    /// RANSAC random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Planes extracted before the floor and boards are chosen among them.
    #[arg(long, default_value_t = 8)]
    pub max_planes: usize,
    /// Smallest plane considered, in points.
    #[arg(long, default_value_t = 150)]
    pub min_inliers: usize,
    /// How far from 90° the three planes may be.
    #[arg(long, default_value_t = 10.0)]
    pub max_angle_error_deg: f64,
    /// The quadrant the camera stands in (1: x>0,y>0 … 4: x>0,y<0): it
    /// decides which board is which, whichever way they extend; default:
    /// the boards laid as documented (xz along +x, yz along +y).
    #[arg(long, value_parser = parse_quadrant)]
    pub quadrant: Option<Quadrant>,
    /// The paper's pose (equations 8–10) without the joint refinement.
    #[arg(long)]
    pub no_refine: bool,
}

fn parse_quadrant(s: &str) -> Result<Quadrant, String> {
    let q: u8 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a quadrant number (1 to 4)"))?;
    Quadrant::new(q)
}

impl CalibrateArgs {
    fn options(&self) -> anyhow::Result<CalibrateOptions> {
        let t = self.ransac_threshold_m;
        if !(t.is_finite() && t > 0.0 && t <= 1.0) {
            bail!("--ransac-threshold-m {t}: must be in metres, above 0 and at most 1");
        }
        let p = self.ransac_probability;
        if !(p > 0.0 && p < 1.0) {
            bail!("--ransac-probability {p}: must lie strictly between 0 and 1");
        }
        if self.ransac_iterations == 0 {
            bail!("--ransac-iterations 0: at least one hypothesis is needed");
        }
        if self.max_planes < 3 {
            bail!(
                "--max-planes {}: the floor and two boards need at least 3",
                self.max_planes
            );
        }
        let a = self.max_angle_error_deg;
        if !(a > 0.0 && a < 45.0) {
            bail!("--max-angle-error-deg {a}: must lie between 0 and 45");
        }
        let defaults = CalibrateOptions::default();
        Ok(CalibrateOptions {
            ransac: RansacOptions {
                distance_threshold: t * 1000.0,
                max_iterations: self.ransac_iterations,
                probability: p,
                seed: self.seed,
                ..defaults.ransac
            },
            max_planes: self.max_planes,
            min_inliers: self.min_inliers,
            max_perpendicular_error_deg: a,
            quadrant: self.quadrant,
            refine: !self.no_refine,
            ..defaults
        })
    }
}

/// A view as points of the camera frame (mm), its intrinsics and how many
/// frames were averaged.
pub struct View {
    pub points: Vec<Point3<f64>>,
    pub intrinsics: Intrinsics,
    pub frames: usize,
}

fn intrinsics_from(path: &Option<PathBuf>) -> anyhow::Result<Intrinsics> {
    match path {
        Some(p) => Ok(CalibrationFile::load(p)?.intrinsics),
        None => Ok(Intrinsics::KINECT_V2),
    }
}

/// Reads the view from the chosen source: the simulator, a recording and
/// a depth image are read through the same `Source`s acquire plays.
pub fn read_view(camera: u16, args: &ViewArgs) -> anyhow::Result<View> {
    let s = &args.source;
    let frames = args.frames as usize;
    if s.sim {
        let config = pcs_sim::SimConfig::new(
            pcs_sim::SceneKind::Calibration {
                clutter: args.clutter,
            },
            args.sim_seed,
        )
        .with_boards(match args.sim_boards {
            SimBoards::Documented => pcs_sim::BoardLayout::Documented,
            SimBoards::TowardCamera => pcs_sim::BoardLayout::TowardCamera,
        });
        let mut sim =
            pcs_sim::SimulatedKinect::paper_camera_with(camera, &config).ok_or_else(|| {
                anyhow::anyhow!(
                    "--sim --camera {camera}: the simulator has cameras 1–4 (the paper's positions)"
                )
            })?;
        return average(&mut sim, frames, "--sim");
    }
    if s.live {
        let given = args
            .intrinsics
            .as_ref()
            .map(|p| CalibrationFile::load(p).map(|f| f.intrinsics))
            .transpose()?;
        return live_view(camera, &args.instance, frames, given);
    }
    if let Some(path) = &s.recording {
        let given = args
            .intrinsics
            .as_deref()
            .map(CalibrationFile::load)
            .transpose()?;
        let mut replay = pcs_acquire::replay::open(
            path,
            false,
            given.as_ref(),
            "--intrinsics",
            pcs_kinect2_decode::DecodeThreads::One,
        )?;
        return average(
            &mut *replay,
            frames,
            &format!("recording {}", path.display()),
        );
    }
    if let Some(path) = &s.depth {
        let k = intrinsics_from(&args.intrinsics)?;
        let option = if args.intrinsics.is_some() {
            "--intrinsics"
        } else {
            "the default Kinect v2 intrinsics (give --intrinsics)"
        };
        let mut image = ImageFolderSource::single(path, args.depth_scale, k, option)?;
        return average(&mut image, 1, &path.display().to_string());
    }
    if let Some(path) = &s.cloud {
        let is_ply = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("ply"));
        let cloud = if is_ply {
            pcs_formats::ply::read(path)?
        } else {
            pcs_formats::pcd::read(path)?
        };
        let scale = if args.cloud_unit == "m" { 1000.0 } else { 1.0 };
        let points = cloud
            .points
            .iter()
            .filter(|p| p.is_valid())
            .map(|p| Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)) * scale)
            .collect();
        return Ok(View {
            points,
            intrinsics: intrinsics_from(&args.intrinsics)?,
            frames: 1,
        });
    }
    bail!("no view source given")
}

/// The average of up to `frames` frames of `source` (fewer if it ends
/// first); `what` names the source in errors.
fn average(source: &mut dyn Source, frames: usize, what: &str) -> anyhow::Result<View> {
    let k = source.intrinsics();
    let mut avg = DepthAverage::new(k.width as usize, k.height as usize);
    let mut depth = vec![0u16; k.pixels()];
    let mut colour = vec![Rgb8::default(); k.pixels()];
    for index in 0..frames as u64 {
        match source.read_frame(index, &mut depth, &mut colour) {
            Ok(()) => avg.add(&depth)?,
            Err(SourceError::End) => break,
            Err(SourceError::Failed(m)) => bail!("{what}: frame {index}: {m}"),
        }
    }
    if avg.frames() == 0 {
        bail!("{what}: has no frames");
    }
    Ok(View {
        points: avg.points(&k),
        intrinsics: k,
        frames: avg.frames(),
    })
}

/// Live frames of `camera`, deprojected with `given` (`--intrinsics`) or
/// else the intrinsics the frames carry (a device's own), or else the
/// Kinect v2 defaults.
fn live_view(
    camera: u16,
    instance: &str,
    frames: usize,
    given: Option<Intrinsics>,
) -> anyhow::Result<View> {
    let shm = Shm::open(instance, &format!("calibrate-{camera}"))?;
    let hop = service::output_of(Stage::Acquire, camera).context("acquire has an output")?;
    let mut input = shm.receiver::<DepthFrame>(&hop)?;
    let mut k = given.unwrap_or(Intrinsics::KINECT_V2);
    let mut avg = DepthAverage::new(k.width as usize, k.height as usize);
    let deadline_quiet = Duration::from_secs(5);
    let mut last = Instant::now();
    while avg.frames() < frames {
        if shm.terminated() {
            bail!("interrupted after {} of {frames} frames", avg.frames());
        }
        let Some(sample) = input.receive()? else {
            if last.elapsed() > deadline_quiet {
                bail!(
                    "no frame from camera {camera} on instance `{instance}` for {} s: is its \
                     acquire stage running (`pcs up` or `pcs acquire --camera {camera}`)?",
                    deadline_quiet.as_secs()
                );
            }
            input.wait(Duration::from_millis(100))?;
            continue;
        };
        last = Instant::now();
        let frame: &DepthFrame = &sample;
        if given.is_none()
            && avg.frames() == 0
            && let Some(carried) = frame.header.intrinsics()
        {
            k = carried;
            avg = DepthAverage::new(k.width as usize, k.height as usize);
        }
        let (w, h) = (frame.header.width, frame.header.height);
        if u32::from(w) != k.width || u32::from(h) != k.height {
            bail!(
                "camera {camera} sends {w}×{h} frames but the intrinsics are for {}×{} (give --intrinsics)",
                k.width,
                k.height
            );
        }
        avg.add(frame.pixels().0)?;
        eprint!("\rcalibrate: frame {}/{frames}", avg.frames());
    }
    eprintln!();
    Ok(View {
        points: avg.points(&k),
        intrinsics: k,
        frames: avg.frames(),
    })
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let options = args.options()?;
    if let Some(out) = &args.out
        && out.exists()
        && !args.force
    {
        bail!(
            "{} exists: give --force to replace it (it is left as it is)",
            out.display()
        );
    }
    let view = read_view(args.camera, &args.view)?;
    if let Some(cal_path) = &args.check {
        let cal = CalibrationFile::load(cal_path)?;
        let pose = cal.pose().map_err(anyhow::Error::msg)?;
        let report = pcs_calibrate::check::check(&view.points, &pose, &options)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            print!(
                "camera {} against {}:\n{}",
                args.camera,
                cal_path.display(),
                report.to_text()
            );
        }
        return Ok(());
    }
    let started = Instant::now();
    let solution = pcs_calibrate::solve(&view.points, &options)
        .with_context(|| format!("camera {}: calibration failed", args.camera))?;
    let elapsed_ms = started.elapsed().as_secs_f64() * 1e3;
    let report = CalibrationReport::new(
        &solution,
        view.points.len(),
        view.frames,
        options.refine,
        elapsed_ms,
    );
    let mut file = CalibrationFile::new(view.intrinsics, &solution.pose);
    file.quality = Some(report.quality_table());
    // What a stage will read must be what it accepts.
    CalibrationFile::parse(&file.to_toml()).map_err(anyhow::Error::msg)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        eprint!("camera {}: {}", args.camera, report.to_text());
    }
    match &args.out {
        Some(out) => {
            write_atomically(out, &file.to_toml())?;
            eprintln!("wrote {}", out.display());
        }
        None if !args.json => print!("{}", file.to_toml()),
        None => {}
    }
    Ok(())
}

/// Writes beside the target and renames, so a crash never leaves half a
/// calibration where a good one was.
fn write_atomically(path: &Path, text: &str) -> anyhow::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty());
    let tmp = match dir {
        Some(d) => d.join(format!(".{}.tmp", std::process::id())),
        None => PathBuf::from(format!(".{}.tmp", std::process::id())),
    };
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("replacing {}", path.display()))?;
    Ok(())
}

#[derive(Args, Debug)]
pub struct AgreementArgs {
    /// Cameras compared.
    #[arg(long, value_delimiter = ',', default_values_t = [1u16, 2, 3, 4])]
    pub cameras: Vec<u16>,
    /// Their calibrations: `DIR/camera<ID>.toml`.
    #[arg(long, value_name = "DIR")]
    pub calibration_dir: PathBuf,
    #[command(flatten)]
    pub view: ViewArgs,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `pcs agreement`: each camera's view through its calibration into field
/// coordinates, every pair compared.
pub fn run_agreement(args: AgreementArgs) -> anyhow::Result<()> {
    if args.view.source.recording.is_some()
        || args.view.source.depth.is_some()
        || args.view.source.cloud.is_some()
    {
        bail!("pcs agreement takes --sim or --live (one view per camera)");
    }
    let mut views = Vec::new();
    for &camera in &args.cameras {
        let path = args.calibration_dir.join(format!("camera{camera}.toml"));
        let cal = CalibrationFile::load(&path)?;
        let pose: CameraPose = cal.pose().map_err(anyhow::Error::msg)?;
        let mut view_args = args.view.clone();
        if view_args.intrinsics.is_none() {
            view_args.intrinsics = Some(path.clone());
        }
        let view = read_view(camera, &view_args)?;
        let field: Vec<Point3<f64>> = view
            .points
            .iter()
            .map(|p| pose.field_from_camera * p)
            .collect();
        views.push((camera, field));
    }
    let pairs = pcs_calibrate::agreement::agreement(&views);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&pairs)?);
        return Ok(());
    }
    println!("cameras  overlap   RMS mm  median mm   floor RMS   vertical RMS (points)");
    for p in &pairs {
        println!(
            "{:>3}–{:<3} {:>8} {:>8.2} {:>10.2} {:>11.2} {:>14.2} ({})",
            p.cameras[0],
            p.cameras[1],
            p.all.points,
            p.all.rms_mm,
            p.all.median_mm,
            p.horizontal.rms_mm,
            p.vertical.rms_mm,
            p.vertical.points
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        view: ViewArgs,
    }

    /// A raw Kinect v2 recording is a view source as a pcs recording is:
    /// its frames decoded as its replay decodes them, averaged, with the
    /// recorded IR camera's intrinsics.
    #[test]
    fn a_raw_kinect2_recording_is_a_view_of_its_decoded_depth() {
        let dir = crate::test_support::temp_dir("calib_raw");
        let file = dir.join("corner.pcsraw");
        // The same packet twice (no JPEG: colour plays no part here), so
        // the average is the one decoded frame.
        let (camera, packet) = crate::test_support::write_raw_recording(&file, 6, 2, &[]);
        let args = Cli::parse_from([
            "calibrate",
            "--recording",
            file.to_str().unwrap(),
            "--frames",
            "5",
        ])
        .view;
        let view = read_view(1, &args).unwrap();

        let mut decoder = pcs_acquire::kinect2::raw::RawDecoder::new(
            &camera,
            pcs_kinect2_decode::DecodeThreads::One,
        )
        .unwrap();
        let pixels = pcs_kinect2_decode::PIXELS;
        let (mut depth, mut colour) = (vec![0u16; pixels], vec![Rgb8::default(); pixels]);
        decoder
            .decode(&packet, &[], &mut depth, &mut colour)
            .unwrap();
        assert_eq!(view.frames, 2, "both frames, then the end");
        assert_eq!(view.intrinsics, decoder.intrinsics());
        let readings = depth.iter().filter(|&&d| d > 0).count();
        assert!(readings > pixels / 3, "{readings} readings");
        assert_eq!(view.points.len(), readings);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
