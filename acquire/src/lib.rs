//! The `acquire` stage: frames from a [`Source`] into shared memory.
//!
//! A source fills a loaned [`DepthFrame`] in place (depth in mm, registered
//! colour); this stage stamps camera id, sequence number and capture time,
//! paces paced sources (simulator, replay) to their frame rate, and sends.
//! Built-in sources: [`sim::SimulatedKinect`], a Kinect v2 at one of the
//! paper's four positions, looking at a match or at the calibration boards
//! (`--scene`, `--clutter`), with or without sensor noise (`--noise`,
//! `--seed`), described in `docs/SIMULATOR.md`; [`replay::ReplaySource`], a
//! `pcs record` recording played with its recorded sequence numbers
//! (`--source replay --recording FILE`); [`images::ImageFolderSource`], a
//! folder of depth images (`--source images --depth-dir DIR`);
//! [`raw_replay::RawReplaySource`], a raw Kinect v2 recording (`pcs record
//! --raw`) decoded again as it plays (`--source replay` recognises it).
//! `docs/RECORDING.md` describes the last two. Device sources, each behind
//! a cargo feature (off by default) so a build needs no device library:
//! a Kinect v2 through libfreenect2 (`--source kinect2`, [`kinect2`],
//! feature `kinect2`) and a Kinect v1 through libfreenect (`--source
//! kinect1`, [`kinect1`], feature `kinect1`); [`devices`] lists the
//! cameras the built-in libraries see (`pcs devices`).
//!
//! What it is not: no geometry beyond what a source needs to produce depth;
//! deprojection is the transform stage's job.

mod cli;
pub mod devices;
pub mod images;
pub mod kinect1;
pub mod kinect2;
pub mod mcap;
mod pacing;
pub mod raw_replay;
pub mod replay;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use pcs_frame::channel::Shm;
use pcs_frame::stage::{STATUS_INTERVAL, print_status};
use pcs_frame::status::StageMeter;
use pcs_frame::{DepthFrame, MAX_HEIGHT, MAX_WIDTH, PublishedRecord, Stage, TruthRecord, service};
use pcs_geometry::{CalibrationFile, CameraPose, Intrinsics, Rgb8};
use pcs_sim as sim;

use pacing::{FLOW_CONTROL_PATIENCE, FlowControl, Pacer, SourceMonitor};
use pcs_metrics::now_ns;

/// Why a source produced no frame.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// Nothing more will come (end of a recording).
    #[error("end of stream")]
    End,
    #[error("{0}")]
    Failed(String),
}

/// Something that produces depth frames with registered colour.
pub trait Source {
    /// Intrinsics of the frames it produces (fixed for the source's life).
    fn intrinsics(&self) -> Intrinsics;
    /// The pose the source knows to be true (simulators), if any.
    fn true_pose(&self) -> Option<CameraPose> {
        None
    }
    /// Everything true about frame `index` (simulators), if known.
    fn ground_truth(&self, _index: u64) -> Option<sim::GroundTruth> {
        None
    }
    /// Time between frames for sources that must be paced (simulated,
    /// replayed); `None` for devices that deliver at their own rate.
    fn frame_interval(&self) -> Option<Duration>;
    /// The sequence number of the frame just read, for sources that carry
    /// their own (a replayed recording keeps the recorded ones); `None`:
    /// the stage numbers frames by index.
    fn recorded_seq(&self) -> Option<u64> {
        None
    }
    /// The device's own clock for the frame just read, in its ticks
    /// (`FrameHeader::device_ticks`); 0: the source has none.
    fn device_ticks(&self) -> u64 {
        0
    }
    /// Writes frame `index` into `depth_mm` and `colour`, both exactly
    /// `width × height` long. May block until a device delivers.
    fn read_frame(
        &mut self,
        index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
    ) -> Result<(), SourceError>;
}

impl Source for sim::SimulatedKinect {
    fn intrinsics(&self) -> Intrinsics {
        sim::SimulatedKinect::intrinsics(self)
    }

    fn true_pose(&self) -> Option<CameraPose> {
        Some(self.pose())
    }

    fn ground_truth(&self, index: u64) -> Option<sim::GroundTruth> {
        Some(sim::SimulatedKinect::ground_truth(self, index))
    }

    fn frame_interval(&self) -> Option<Duration> {
        Some(Duration::from_secs_f64(1.0 / sim::SimulatedKinect::FPS))
    }

    fn read_frame(
        &mut self,
        index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
    ) -> Result<(), SourceError> {
        self.render(index, depth_mm, colour);
        Ok(())
    }
}

/// Which source a camera reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SourceKind {
    /// The built-in simulated Kinect v2 at the paper's position for the camera id (1–4).
    Sim,
    /// A `pcs record` recording (`--recording FILE`), with its recorded sequence numbers.
    Replay,
    /// A folder of 16-bit depth PNG/TIFF images (`--depth-dir DIR`), in name order.
    Images,
    /// Depth (and colour) images of an MCAP file (`--file BAG.mcap
    /// --depth-topic T`): ROS 2 `sensor_msgs/msg/Image` or pcs's own
    /// `foxglove.RawImage`.
    Mcap,
    /// A Kinect v2 through libfreenect2 (`--serial S`, `--pipeline`); needs
    /// the `kinect2` feature.
    Kinect2,
    /// A Kinect v1 through libfreenect (`--index N`); needs the `kinect1`
    /// feature.
    Kinect1,
}

impl SourceKind {
    /// The name `--source` and the deployment file's `source` take.
    pub fn name(self) -> &'static str {
        match self {
            SourceKind::Sim => "sim",
            SourceKind::Replay => "replay",
            SourceKind::Images => "images",
            SourceKind::Mcap => "mcap",
            SourceKind::Kinect2 => "kinect2",
            SourceKind::Kinect1 => "kinect1",
        }
    }

    /// The cargo feature a device source needs (`None`: always built).
    pub fn feature(self) -> Option<&'static str> {
        match self {
            SourceKind::Sim | SourceKind::Replay | SourceKind::Images | SourceKind::Mcap => None,
            SourceKind::Kinect2 => Some("kinect2"),
            SourceKind::Kinect1 => Some("kinect1"),
        }
    }

    /// Whether this build can open the source (a device source only with
    /// its feature).
    pub fn is_built(self) -> bool {
        match self {
            SourceKind::Sim | SourceKind::Replay | SourceKind::Images | SourceKind::Mcap => true,
            SourceKind::Kinect2 => cfg!(feature = "kinect2"),
            SourceKind::Kinect1 => cfg!(feature = "kinect1"),
        }
    }

    /// `Err` naming `what` (the option or key that asked for the source),
    /// the missing feature and how to build with it, when this build lacks
    /// the source.
    pub fn check_built(self, what: &str) -> anyhow::Result<()> {
        match self.feature() {
            Some(feature) if !self.is_built() => Err(not_built(what, feature)),
            _ => Ok(()),
        }
    }
}

/// The error of a device source this build lacks: `what` (the option or
/// key) asked for it, `feature` is how to get it.
fn not_built(what: &str, feature: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{what}: this pcs was built without the `{feature}` feature \
         (no device support); build it with `cargo build --release --features {feature}`"
    )
}

impl SourceKind {
    /// [`check_built`](Self::check_built)'s error, for the code a build
    /// without the feature keeps.
    #[cfg(not(feature = "kinect1"))]
    fn not_built(self, what: &str) -> anyhow::Error {
        not_built(what, self.feature().unwrap_or(self.name()))
    }
}

/// libfreenect2's depth processing of a Kinect v2 (`--pipeline`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PipelineArg {
    /// On the CPU (slowest; needs nothing else).
    Cpu,
    /// OpenGL.
    Gl,
    /// OpenCL.
    Cl,
    /// CUDA.
    Cuda,
    /// USB only (libfreenect2's `DumpPacketPipeline`): depth, colour and
    /// registration decoded by pcs on the CPU; `--record-raw` needs it.
    Pcs,
}

/// What the simulated camera looks at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SceneArg {
    /// Six walking humanoids and a ball on the field.
    Match,
    /// The floor and the two calibration boards at the field origin.
    Calibration,
    /// A 3 v 3 SSL Humanoid match on the 4505 × 3005 mm field, drawn from
    /// `--seed`: seeded robots, contact, a fall, a kicked ball, a referee.
    HumanoidMatch,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NoiseArg {
    /// Kinect v2 depth noise, dropouts and mixed pixels.
    On,
    /// Exact geometry (true depth rounded to 1 mm).
    Off,
}

/// The longest colour exposure a Kinect v2 takes, in ms (libfreenect2's
/// `setColorSemiAutoExposure` range; twice the frame interval at 30 fps).
pub const MAX_COLOUR_EXPOSURE_MS: f32 = 66.0;

/// Whether `ms` is a colour exposure a Kinect v2 takes; if not, what is
/// wrong with it, for the caller to put after its option's name.
pub fn check_colour_exposure_ms(ms: f32) -> Result<(), String> {
    if ms > 0.0 && ms <= MAX_COLOUR_EXPOSURE_MS {
        Ok(())
    } else {
        Err(format!(
            "{ms}: must be over 0 and at most {MAX_COLOUR_EXPOSURE_MS} (the Kinect v2's longest \
             integration time)"
        ))
    }
}

/// Options of the acquire stage (their command line: `cli.rs`).
#[derive(Debug, PartialEq, clap::Args)]
pub struct AcquireArgs {
    /// Camera id (1–254).
    #[arg(long)]
    pub camera: u16,
    /// Where frames come from.
    #[arg(long, value_enum, default_value_t = SourceKind::Sim)]
    pub source: SourceKind,
    /// Scene of the simulated camera.
    #[arg(long, value_enum, default_value_t = SceneArg::Match)]
    pub scene: SceneArg,
    /// With `--scene calibration`: boxes, two robots and a wall around the boards.
    #[arg(long)]
    pub clutter: bool,
    /// The scene's field and goals without robots, ball or referee: the
    /// empty field `pcs background` learns from.
    #[arg(long)]
    pub empty_field: bool,
    /// Seed of the simulated sensor noise (and of the humanoid match).
    #[arg(long, default_value_t = sim::SimConfig::DEFAULT_SEED)]
    pub seed: u64,
    /// Simulated sensor noise.
    #[arg(long, value_enum, default_value_t = NoiseArg::On)]
    pub noise: NoiseArg,
    /// Which of the simulator's four paper positions this camera renders
    /// (default: the camera id), so more than four cameras can run.
    #[arg(long)]
    pub sim_camera: Option<u16>,
    /// Frames per second of a paced source (default: its own, 30 for the
    /// simulator); 0 = as fast as the slowest stage takes them (at most
    /// 2 frames not yet published). Scene time stays
    /// (frame index + the camera's shutter phase) / 30 s.
    #[arg(long)]
    pub fps: Option<f64>,
    /// `--source sim`: the realtime instant (ns since the Unix epoch) of
    /// frame 0, shared by every camera of one `pcs up`: a camera started
    /// later (or restarted) begins at the frame due now, so simulated
    /// cameras show one world at each instant, as real cameras do. Without
    /// it frame 0 is this stage's start.
    #[arg(long, value_name = "NS")]
    pub start_at_ns: Option<u64>,
    /// Stop after this many frames (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub frames: Option<u64>,
    /// `--source replay`: the recording to play (made by `pcs record`, or
    /// a raw Kinect v2 recording made by `pcs record --raw`).
    #[arg(long, value_name = "FILE")]
    pub recording: Option<PathBuf>,
    /// `--source mcap`: the MCAP file to play.
    #[arg(long, value_name = "BAG.mcap")]
    pub file: Option<PathBuf>,
    /// `--source mcap`: the topic of the depth images (16UC1 mm or 32FC1 m).
    #[arg(long, value_name = "TOPIC")]
    pub depth_topic: Option<String>,
    /// `--source mcap`: the topic of the colour images registered to the
    /// depth (rgb8, bgr8, rgba8, bgra8); grey without.
    #[arg(long, value_name = "TOPIC", alias = "color-topic")]
    pub colour_topic: Option<String>,
    /// `--source replay|images|mcap`: start again at the end instead of ending
    /// the stage.
    #[arg(long = "loop")]
    pub looping: bool,
    /// `--source images`: folder of 16-bit depth PNG/TIFF files, played in
    /// name order at 30 fps (or `--fps`).
    #[arg(long, value_name = "DIR")]
    pub depth_dir: Option<PathBuf>,
    /// `--source images`: folder of the registered colour images (PNG, JPEG,
    /// TIFF), matched by file name or else by order; grey without.
    #[arg(long, value_name = "DIR", alias = "color-dir")]
    pub colour_dir: Option<PathBuf>,
    /// `--source images`: depth units per metre of the files (1000 = mm,
    /// 5000 = TUM); converted to mm.
    #[arg(long, default_value_t = pcs_formats::image::MILLIMETRES_PER_M)]
    pub depth_scale: f64,
    /// `--source images|replay`: the camera's calibration TOML, for its
    /// intrinsics (replay: instead of the recording's own).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// `--source images` without `--calibration`: focal length x in pixels.
    #[arg(long)]
    pub fx: Option<f64>,
    /// Focal length y in pixels (with `--fx`).
    #[arg(long)]
    pub fy: Option<f64>,
    /// Principal point x in pixels (with `--fx`).
    #[arg(long)]
    pub cx: Option<f64>,
    /// Principal point y in pixels (with `--fx`).
    #[arg(long)]
    pub cy: Option<f64>,
    /// `--source kinect2`: the device's serial number (`pcs devices` lists
    /// them; default: the first device).
    #[arg(long, value_name = "S")]
    pub serial: Option<String>,
    /// `--source kinect2`: libfreenect2's depth processing pipeline, or
    /// `pcs` (libfreenect2 for USB only, decoding in pcs) (default: the
    /// fastest of libfreenect2's this PC has).
    #[arg(long, value_enum)]
    pub pipeline: Option<PipelineArg>,
    /// `--source kinect2 --pipeline pcs`: also write the raw depth
    /// packets, colour JPEGs, device tables and camera parameters to this
    /// raw recording (docs/RECORDING.md), to decode the run again later
    /// with `--source replay`. Never overwritten: if it exists (acquire
    /// restarted by `pcs up`, a device reconnected), the recording goes to
    /// the first free `STEM.N.EXT` from N = 2.
    #[arg(long, value_name = "FILE")]
    pub record_raw: Option<PathBuf>,
    /// `--source kinect2`: fix the colour camera's exposure at MS
    /// milliseconds (libfreenect2's flicker-free semi-automatic exposure:
    /// the integration time a whole number of mains flicker periods up to
    /// MS, the gain making up the rest), so that colours stay the same
    /// through a match, instead of the camera's automatic exposure, which
    /// also halves its frame rate in the dark. 0 < MS ≤ 66; at most 33.3
    /// for 30 fps (default: automatic).
    #[arg(long, value_name = "MS")]
    pub colour_exposure_ms: Option<f32>,
    /// `--source kinect2 --pipeline pcs`, or `--source replay` of a raw
    /// Kinect v2 recording: decode each frame on N threads, 1 or 2. With
    /// 2 (a field PC with a second core free) the colour JPEG decodes
    /// beside the depth, which is itself split over two threads; a frame
    /// then waits for about the depth's half and the registration
    /// (`pcs bench --kinect2-decode --decode-threads 2` measures it).
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u32).range(1..=2))]
    pub decode_threads: u32,
    /// `--source kinect1`: the device's index in libfreenect's list
    /// (`pcs devices`; default 0, the first).
    #[arg(long, value_name = "N")]
    pub index: Option<u32>,
    /// Shared-memory instance (keeps separate pcs runs apart).
    #[arg(long, default_value = "default")]
    pub instance: String,
    /// When the source fails or ends (an unplugged device, the end of a
    /// replay without `--loop`): report the camera offline and reopen the
    /// source with back-off (0.1 s doubling to 1 s) instead of exiting.
    /// `pcs up` always sets it. The first open must succeed.
    #[arg(long)]
    pub reconnect: bool,
    /// Fault injection for tests and drills: after this many frames the
    /// source goes away (reads and reopens fail) for `--fail-for-ms`, once.
    #[arg(long, value_name = "N", requires = "fail_for_ms")]
    pub fail_after_frames: Option<u64>,
    /// How long the injected fault lasts, in ms (with `--fail-after-frames`).
    #[arg(long, value_name = "MS", requires = "fail_after_frames")]
    pub fail_for_ms: Option<u64>,
}

impl AcquireArgs {
    /// The simulator configuration the options ask for.
    pub fn sim_config(&self) -> anyhow::Result<sim::SimConfig> {
        let scene = match (self.scene, self.clutter) {
            (SceneArg::Match | SceneArg::HumanoidMatch, true) => {
                anyhow::bail!("--clutter: only with --scene calibration (the match has no clutter)")
            }
            (SceneArg::Match, false) => sim::SceneKind::Match,
            (SceneArg::HumanoidMatch, false) => sim::SceneKind::HumanoidMatch,
            (SceneArg::Calibration, clutter) => sim::SceneKind::Calibration { clutter },
        };
        let config = sim::SimConfig::new(scene, self.seed).with_noise(self.noise == NoiseArg::On);
        Ok(if self.empty_field {
            config.emptied()
        } else {
            config
        })
    }

    /// `--decode-threads` as the Kinect v2 decoders take it (checked to be
    /// 1 or 2 by clap; anything else reads as 1).
    pub fn kinect2_decode_threads(&self) -> pcs_kinect2_decode::DecodeThreads {
        pcs_kinect2_decode::DecodeThreads::from_count(self.decode_threads).unwrap_or_default()
    }

    /// Checks that only the chosen source's options are given.
    pub fn check_source_options(&self) -> anyhow::Result<()> {
        let source = self.source.name();
        let given = |on: bool, option: &str, sources: &[&str]| {
            if on && !sources.contains(&source) {
                anyhow::bail!(
                    "{option}: only with --source {} (this is --source {source})",
                    sources.join("|")
                );
            }
            Ok(())
        };
        given(self.sim_camera.is_some(), "--sim-camera", &["sim"])?;
        given(self.clutter, "--clutter", &["sim"])?;
        given(self.empty_field, "--empty-field", &["sim"])?;
        given(self.start_at_ns.is_some(), "--start-at-ns", &["sim"])?;
        given(self.recording.is_some(), "--recording", &["replay"])?;
        given(self.looping, "--loop", &["replay", "images", "mcap"])?;
        given(self.file.is_some(), "--file", &["mcap"])?;
        given(self.depth_topic.is_some(), "--depth-topic", &["mcap"])?;
        given(self.colour_topic.is_some(), "--colour-topic", &["mcap"])?;
        given(self.depth_dir.is_some(), "--depth-dir", &["images"])?;
        given(self.colour_dir.is_some(), "--colour-dir", &["images"])?;
        given(
            self.depth_scale != pcs_formats::image::MILLIMETRES_PER_M,
            "--depth-scale",
            &["images"],
        )?;
        given(
            self.calibration.is_some(),
            "--calibration",
            &["images", "replay", "mcap"],
        )?;
        let flags = [self.fx, self.fy, self.cx, self.cy];
        given(
            flags.iter().any(Option::is_some),
            "--fx/--fy/--cx/--cy",
            &["images"],
        )?;
        given(self.serial.is_some(), "--serial", &["kinect2"])?;
        given(self.pipeline.is_some(), "--pipeline", &["kinect2"])?;
        given(self.record_raw.is_some(), "--record-raw", &["kinect2"])?;
        given(
            self.colour_exposure_ms.is_some(),
            "--colour-exposure-ms",
            &["kinect2"],
        )?;
        if let Some(ms) = self.colour_exposure_ms {
            check_colour_exposure_ms(ms)
                .map_err(|e| anyhow::anyhow!("--colour-exposure-ms {e}"))?;
        }
        given(
            self.decode_threads != 1,
            "--decode-threads",
            &["kinect2", "replay"],
        )?;
        if self.source == SourceKind::Kinect2
            && self.decode_threads != 1
            && self.pipeline != Some(PipelineArg::Pcs)
        {
            anyhow::bail!(
                "--decode-threads {}: needs --pipeline pcs (libfreenect2's own pipelines \
                 decode on their own threads)",
                self.decode_threads
            );
        }
        if let Some(path) = &self.record_raw
            && self.pipeline != Some(PipelineArg::Pcs)
        {
            anyhow::bail!(
                "--record-raw {}: needs --pipeline pcs (only it hands out the raw packets)",
                path.display()
            );
        }
        given(self.index.is_some(), "--index", &["kinect1"])?;
        Ok(())
    }

    /// The source the options ask for (`position`: the simulator's camera).
    pub fn open_source(&self, position: u16) -> anyhow::Result<Box<dyn Source>> {
        self.check_source_options()?;
        self.source
            .check_built(&format!("--source {}", self.source.name()))?;
        let calibration = self
            .calibration
            .as_deref()
            .map(CalibrationFile::load)
            .transpose()?;
        match self.source {
            SourceKind::Sim => Ok(Box::new(
                sim_camera_at(position, &self.sim_config()?)?
                    .with_shutter_phase(sim::shutter_phase(self.camera)),
            )),
            SourceKind::Replay => {
                let path = self.recording.as_deref().ok_or_else(|| {
                    anyhow::anyhow!("--source replay: needs --recording FILE (made by pcs record)")
                })?;
                replay::open(
                    path,
                    self.looping,
                    calibration.as_ref(),
                    "--calibration",
                    self.kinect2_decode_threads(),
                )
            }
            SourceKind::Images => {
                if !(self.depth_scale.is_finite() && self.depth_scale > 0.0) {
                    anyhow::bail!(
                        "--depth-scale {}: depth units per metre, > 0 (1000 = mm, 5000 = TUM)",
                        self.depth_scale
                    );
                }
                let dir = self
                    .depth_dir
                    .as_deref()
                    .ok_or_else(|| anyhow::anyhow!("--source images: needs --depth-dir DIR"))?;
                let intrinsics = match (&calibration, [self.fx, self.fy, self.cx, self.cy]) {
                    (Some(c), [None, None, None, None]) => c.intrinsics,
                    (Some(_), _) => {
                        anyhow::bail!(
                            "--calibration and --fx/--fy/--cx/--cy: give one or the other"
                        )
                    }
                    (None, [Some(fx), Some(fy), Some(cx), Some(cy)]) => Intrinsics {
                        width: 0,
                        height: 0,
                        fx,
                        fy,
                        cx,
                        cy,
                    },
                    (None, flags) => {
                        let missing: Vec<_> = ["--fx", "--fy", "--cx", "--cy"]
                            .iter()
                            .zip(flags)
                            .filter(|(_, v)| v.is_none())
                            .map(|(n, _)| *n)
                            .collect();
                        anyhow::bail!(
                            "--source images: needs --calibration FILE or all of --fx --fy --cx --cy \
                             (missing {})",
                            missing.join(" ")
                        )
                    }
                };
                Ok(Box::new(images::ImageFolderSource::open(
                    dir,
                    self.colour_dir.as_deref(),
                    self.depth_scale,
                    intrinsics,
                    calibration.is_some(),
                    self.looping,
                )?))
            }
            SourceKind::Mcap => {
                let path = self
                    .file
                    .as_deref()
                    .ok_or_else(|| anyhow::anyhow!("--source mcap: needs --file BAG.mcap"))?;
                let topic = self.depth_topic.as_deref().ok_or_else(|| {
                    anyhow::anyhow!("--source mcap: needs --depth-topic TOPIC (the depth images)")
                })?;
                Ok(Box::new(mcap::McapSource::open(
                    path,
                    topic,
                    self.colour_topic.as_deref(),
                    self.looping,
                    calibration.as_ref(),
                )?))
            }
            SourceKind::Kinect2 => kinect2::open(self),
            SourceKind::Kinect1 => kinect1::open(self),
        }
    }

    /// Time between frames: `--fps` if given (0 = flow-controlled), else the
    /// source's own.
    pub fn frame_interval(&self, source: &dyn Source) -> anyhow::Result<Option<Duration>> {
        match self.fps {
            None => Ok(source.frame_interval()),
            Some(fps) if !(fps.is_finite() && fps >= 0.0) => {
                anyhow::bail!("--fps {fps}: frames per second, ≥ 0 (0 = as fast as the stages go)")
            }
            Some(0.0) => Ok(None),
            Some(fps) => Ok(Some(Duration::from_secs_f64(1.0 / fps))),
        }
    }
}

/// The simulated camera for an id with the default configuration (what
/// `pcs acquire --camera ID` renders), or an error saying which ids exist.
pub fn simulated_camera(camera: u16) -> anyhow::Result<sim::SimulatedKinect> {
    simulated_camera_with(camera, &sim::SimConfig::DEFAULT)
}

/// The simulated camera for an id and configuration, at its shutter phase
/// ([`sim::shutter_phase`]): what `pcs acquire --camera ID` renders.
pub fn simulated_camera_with(
    camera: u16,
    config: &sim::SimConfig,
) -> anyhow::Result<sim::SimulatedKinect> {
    Ok(sim_camera_at(camera, config)?.with_shutter_phase(sim::shutter_phase(camera)))
}

/// The simulator at paper position `position`, shutter phase 0.
fn sim_camera_at(position: u16, config: &sim::SimConfig) -> anyhow::Result<sim::SimulatedKinect> {
    let camera = position;
    sim::SimulatedKinect::paper_camera_with(camera, config).ok_or_else(|| {
        anyhow::anyhow!(
            "--camera {camera}: the simulator has cameras 1–4 (the paper's four positions)"
        )
    })
}

/// The true calibration of a simulated camera, as a calibration file (the
/// same for every scene, seed and noise setting).
pub fn simulated_calibration(camera: u16) -> anyhow::Result<CalibrationFile> {
    let pose = sim::SimulatedKinect::paper_pose(camera).ok_or_else(|| {
        anyhow::anyhow!(
            "--camera {camera}: the simulator has cameras 1–4 (the paper's four positions)"
        )
    })?;
    Ok(CalibrationFile::new(Intrinsics::KINECT_V2, &pose))
}

/// A source with the default simulator configuration.
pub fn open_source(kind: SourceKind, camera: u16) -> anyhow::Result<Box<dyn Source>> {
    open_source_with(kind, camera, &sim::SimConfig::DEFAULT)
}

pub fn open_source_with(
    kind: SourceKind,
    camera: u16,
    config: &sim::SimConfig,
) -> anyhow::Result<Box<dyn Source>> {
    match kind {
        SourceKind::Sim => Ok(Box::new(simulated_camera_with(camera, config)?)),
        SourceKind::Replay
        | SourceKind::Images
        | SourceKind::Mcap
        | SourceKind::Kinect2
        | SourceKind::Kinect1 => {
            anyhow::bail!("--source {kind:?}: opened from its options (AcquireArgs::open_source)")
        }
    }
}

/// `--fail-after-frames N --fail-for-ms M`: one injected outage.
struct InjectedFault {
    after_frames: u64,
    duration: Duration,
    started: Option<Instant>,
}

impl InjectedFault {
    fn from_args(args: &AcquireArgs) -> Option<InjectedFault> {
        Some(InjectedFault {
            after_frames: args.fail_after_frames?,
            duration: Duration::from_millis(args.fail_for_ms?),
            started: None,
        })
    }

    /// The error a read or reopen gets now, if the fault is on.
    fn check(&mut self, frames_read: u64) -> Option<String> {
        if self.started.is_none() && frames_read >= self.after_frames {
            self.started = Some(Instant::now());
        }
        let started = self.started?;
        (started.elapsed() < self.duration).then(|| {
            format!(
                "injected fault: source gone for {} ms after {} frames",
                self.duration.as_millis(),
                self.after_frames
            )
        })
    }
}

/// Runs the stage until SIGINT/SIGTERM (or `--frames`).
pub fn run(args: &AcquireArgs) -> anyhow::Result<()> {
    let position = args.sim_camera.unwrap_or(args.camera);
    let open = || {
        args.open_source(position)
            .map_err(|e| match args.sim_camera {
                Some(p) if args.source == SourceKind::Sim => {
                    anyhow::anyhow!("--sim-camera {p}: the simulator has positions 1–4")
                }
                _ => e,
            })
    };
    let mut source = open()?;
    let intrinsics = source.intrinsics();
    intrinsics
        .validate()
        .map_err(|m| anyhow::anyhow!("source of camera {}: {m}", args.camera))?;
    debug_assert!(
        intrinsics.width as usize <= MAX_WIDTH && intrinsics.height as usize <= MAX_HEIGHT
    );
    let mut fault = InjectedFault::from_args(args);

    let shm = Shm::open(&args.instance, &format!("acquire-{}", args.camera))?;
    let output_name =
        service::output_of(Stage::Acquire, args.camera).expect("acquire has an output");
    let mut output = shm.sender::<DepthFrame>(&output_name)?;
    let mut meter = StageMeter::new(args.camera, Stage::Acquire);
    let interval = args.frame_interval(source.as_ref())?;
    // `--fps 0`: pace by what publish reports.
    let mut published = match args.fps {
        Some(0.0) => Some((
            shm.receiver::<PublishedRecord>(&service::published_of(args.camera))?,
            FlowControl::default(),
        )),
        _ => None,
    };
    let start = frame_zero_instant(args.start_at_ns);
    let mut pacer = interval.map(|i| Pacer::new(i, args.camera, start));
    let mut health = SourceMonitor::new(Instant::now());
    let mut skipped = 0u64;
    // A shared start already past: begin at the frame due now.
    let mut index = pacer.as_mut().map_or(0, |p| p.resume(Instant::now()));
    let mut frames_read = 0u64;

    let mut truth_out = shm.sender::<TruthRecord>(&service::truth_of(args.camera))?;
    pcs_frame::stage::accept_termination();
    let report = |meter: &mut StageMeter, skipped: u64, health: &SourceMonitor| {
        let mut status = meter.report(skipped, None);
        health.fill_status(&mut status);
        print_status(&status.to_line());
    };
    while args.frames.is_none_or(|n| index < n) {
        if let Some(next_try) = health.next_try() {
            let now = Instant::now();
            if now >= next_try {
                let reopened = match fault.as_mut().and_then(|f| f.check(frames_read)) {
                    Some(e) => Err(anyhow::anyhow!(e)),
                    None => open().and_then(|s| {
                        if s.intrinsics() == intrinsics {
                            Ok(s)
                        } else {
                            anyhow::bail!("the reopened source has other intrinsics than at start")
                        }
                    }),
                };
                match reopened {
                    Ok(s) => {
                        source = s;
                        let retries = health.reopened(now);
                        eprintln!(
                            "pcs acquire: camera {}: source back after {retries} retries",
                            args.camera
                        );
                        if let Some(p) = pacer.as_mut() {
                            index += p.resume(Instant::now());
                        }
                        continue;
                    }
                    Err(e) => health.retry_failed(now, format!("{e:#}")),
                }
            }
            if meter.due(STATUS_INTERVAL) {
                report(&mut meter, skipped, &health);
            }
            let Some(next_try) = health.next_try() else {
                continue;
            };
            let nap = next_try
                .saturating_duration_since(Instant::now())
                .min(Duration::from_millis(100));
            if !shm.sleep(nap) {
                break;
            }
            continue;
        }
        if let Some(pacer) = pacer.as_mut() {
            let slot = pacer.next(Instant::now());
            index += slot.skipped;
            skipped += slot.skipped;
            if !slot.wait.is_zero() && !shm.sleep(slot.wait) {
                break;
            }
        } else if shm.terminated() {
            break;
        }
        if let Some((receiver, flow)) = published.as_mut() {
            let waited = Instant::now();
            loop {
                while let Some(r) = receiver.receive()? {
                    flow.published(r.payload().header.seq);
                }
                if flow.may_send(index)
                    || waited.elapsed() > FLOW_CONTROL_PATIENCE
                    || shm.terminated()
                {
                    break;
                }
                receiver.wait(Duration::from_millis(20))?;
            }
        }

        let mut loan = output.loan()?;
        let frame = loan.frame_mut();
        let received_ns = now_ns();
        frame.header.camera_id = args.camera;
        frame.header.width = intrinsics.width as u16;
        frame.header.height = intrinsics.height as u16;
        frame.header.seq = index;
        frame.header.capture_time_ns = received_ns;
        frame.header.device_ticks = 0;
        // Every source knows its intrinsics; a tap (pcs record) takes them
        // from here, a device's own included.
        frame.header.set_intrinsics(Some(&intrinsics));
        frame.header.times = Default::default();
        frame.header.times.acquired.received_ns = received_ns;
        let (depth, colour) = frame.pixels_mut();
        let read = match fault.as_mut().and_then(|f| f.check(frames_read)) {
            Some(e) => Err(SourceError::Failed(e)),
            None => source.read_frame(index, depth, colour),
        };
        match read {
            Ok(()) => {
                // Captured = when the source handed over a complete frame
                // (a device delivers it whole; the simulator has rendered
                // it); what follows is the pipeline's latency.
                frame.header.capture_time_ns = now_ns();
                frame.header.device_ticks = source.device_ticks();
                frames_read += 1;
            }
            Err(SourceError::End) if !args.reconnect => break,
            Err(SourceError::Failed(m)) if !args.reconnect => {
                anyhow::bail!("camera {} source: {m}", args.camera)
            }
            Err(e) => {
                // The loan goes back to the pool unsent.
                drop(loan);
                let wait = health.lost(Instant::now(), e.to_string());
                eprintln!(
                    "pcs acquire: camera {}: source lost ({e}); camera offline, reopening in {:.1} s",
                    args.camera,
                    wait.as_secs_f64()
                );
                report(&mut meter, skipped, &health);
                continue;
            }
        }
        if let Some(seq) = source.recorded_seq() {
            frame.header.seq = seq;
        }
        let seq = frame.header.seq;
        let valid = frame.depth_mm[..intrinsics.pixels()]
            .iter()
            .filter(|&&d| d != 0)
            .count();
        frame.header.times.acquired.done_ns = now_ns();
        let times = frame.header.times;
        let header = frame.header;
        loan.send()?;
        // After the frame, so a recorder has the frame when its truth comes.
        if let Some(truth) = source.ground_truth(index) {
            send_truth(&mut truth_out, &header, &truth)?;
        }
        if let Some((_, flow)) = published.as_mut() {
            flow.sent(seq, index);
        }
        meter.record(&times, valid as u64);
        index += 1;
        if meter.due(STATUS_INTERVAL) {
            report(&mut meter, skipped, &health);
        }
        if shm.terminated() {
            break;
        }
    }
    Ok(())
}

/// The instant of frame 0: `--start-at-ns` (a realtime instant, shared by
/// processes) on this process's monotonic clock, or now.
fn frame_zero_instant(start_at_ns: Option<u64>) -> Instant {
    let now = Instant::now();
    let Some(start_ns) = start_at_ns else {
        return now;
    };
    let realtime_ns = now_ns();
    if start_ns <= realtime_ns {
        now.checked_sub(Duration::from_nanos(realtime_ns - start_ns))
            .unwrap_or(now)
    } else {
        now + Duration::from_nanos(start_ns - realtime_ns)
    }
}

/// Sends a frame's ground truth as JSON on the camera's truth hop. Truth too
/// large for a record is an error: it would silently go missing otherwise.
fn send_truth(
    sender: &mut pcs_frame::channel::FrameSender<TruthRecord>,
    header: &pcs_frame::FrameHeader,
    truth: &sim::GroundTruth,
) -> anyhow::Result<()> {
    let json = serde_json::to_vec(truth).expect("ground truth always serialises");
    if json.len() > pcs_frame::TRUTH_CAPACITY {
        anyhow::bail!(
            "ground truth of frame {} is {} bytes, more than a truth record holds ({})",
            header.seq,
            json.len(),
            pcs_frame::TRUTH_CAPACITY
        );
    }
    let mut loan = sender.loan()?;
    let record = loan.frame_mut();
    record.header = *header;
    record.len = json.len() as u32;
    record.json[..json.len()].copy_from_slice(&json);
    loan.send()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: AcquireArgs,
    }

    fn parse(args: &[&str]) -> AcquireArgs {
        let argv = std::iter::once("acquire").chain(args.iter().copied());
        Cli::try_parse_from(argv).expect("valid options").args
    }

    #[test]
    fn default_options_render_what_simulated_camera_renders() {
        // The end-to-end tests re-render frames in-process with
        // `simulated_camera`: the stage's defaults must be the same.
        let args = parse(&["--camera", "1"]);
        assert_eq!(args.sim_config().unwrap(), sim::SimConfig::DEFAULT);
        assert_eq!(
            simulated_camera(1).unwrap().config(),
            &sim::SimConfig::DEFAULT
        );
    }

    #[test]
    fn scene_options_select_the_simulator_configuration() {
        let args = parse(&[
            "--camera",
            "2",
            "--scene",
            "calibration",
            "--clutter",
            "--seed",
            "77",
            "--noise",
            "off",
        ]);
        let config = args.sim_config().unwrap();
        assert_eq!(config.scene, sim::SceneKind::Calibration { clutter: true });
        assert_eq!(config.seed, 77);
        assert!(!config.sensor.is_noisy());
        let source = open_source_with(args.source, args.camera, &config).unwrap();
        let truth = source
            .ground_truth(0)
            .expect("the simulator knows the truth");
        assert_eq!(truth.boards.len(), 2);
        assert_eq!(source.true_pose(), sim::SimulatedKinect::paper_pose(2));

        // Pacing: the source's own, another rate, or none.
        let sim = simulated_camera(1).unwrap();
        let interval = |args: &[&str]| parse(args).frame_interval(&sim);
        let own = Some(Duration::from_secs_f64(1.0 / 30.0));
        assert_eq!(interval(&["--camera", "1"]).unwrap(), own);
        let at_60 = Some(Duration::from_secs_f64(1.0 / 60.0));
        assert_eq!(interval(&["--camera", "1", "--fps", "60"]).unwrap(), at_60);
        assert_eq!(interval(&["--camera", "1", "--fps", "0"]).unwrap(), None);
        assert!(interval(&["--camera", "1", "--fps=-1"]).is_err());
        assert!(interval(&["--camera", "1", "--fps", "NaN"]).is_err());
        assert_eq!(
            parse(&["--camera", "7", "--sim-camera", "3"]).sim_camera,
            Some(3)
        );

        let error = parse(&["--camera", "1", "--clutter"])
            .sim_config()
            .unwrap_err();
        assert!(error.to_string().contains("--scene calibration"), "{error}");
        assert!(Cli::try_parse_from(["acquire", "--camera", "1", "--noise", "maybe"]).is_err());

        let args = parse(&["--camera", "4", "--scene", "humanoid-match", "--seed", "9"]);
        let config = args.sim_config().unwrap();
        assert_eq!(config.scene, sim::SceneKind::HumanoidMatch);
        assert_eq!(config.seed, 9);
        let truth = open_source_with(args.source, args.camera, &config)
            .unwrap()
            .ground_truth(0)
            .expect("the simulator knows the truth");
        assert_eq!(truth.objects.len(), 8);
        let clutter = ["--camera", "1", "--scene", "humanoid-match", "--clutter"];
        assert!(parse(&clutter).sim_config().is_err());
        let unknown = ["acquire", "--camera", "1", "--scene", "humanoid"];
        assert!(Cli::try_parse_from(unknown).is_err());
    }

    #[test]
    fn a_simulated_camera_shows_the_instant_of_its_shutter_phase() {
        // Pacing takes camera c's frame k at (k + φ_c) intervals from frame
        // 0's instant; the scene it shows is that instant's.
        let source = parse(&["--camera", "2"]).open_source(2).unwrap();
        let truth = source.ground_truth(30).unwrap();
        assert_eq!(truth.time_s, (30.0 + sim::shutter_phase(2)) / 30.0);
        let paced = pacing::camera_phase(2, Duration::from_secs(1)).as_secs_f64();
        assert!((paced - sim::shutter_phase(2)).abs() < 1e-9, "{paced}");
        // Another position renders at this camera id's phase: its pacing's.
        let moved = parse(&["--camera", "7", "--sim-camera", "3"])
            .open_source(3)
            .unwrap();
        assert_eq!(
            moved.ground_truth(0).unwrap().time_s,
            sim::shutter_phase(7) / 30.0
        );
    }

    #[test]
    fn a_shared_start_in_the_past_is_that_long_ago_on_this_clock() {
        let ago = Duration::from_secs(3600);
        let start_ns = now_ns() - ago.as_nanos() as u64;
        let measured = frame_zero_instant(Some(start_ns)).elapsed();
        // Two clocks read a moment apart: equal to well within a frame.
        assert!(
            measured.abs_diff(ago) < Duration::from_millis(30),
            "{measured:?}"
        );
        assert!(frame_zero_instant(None).elapsed() < Duration::from_secs(1));
        let ahead = frame_zero_instant(Some(now_ns() + 10_000_000_000));
        assert!(ahead > Instant::now() + Duration::from_secs(9));
    }

    #[test]
    fn source_options_belong_to_their_source() {
        let e = |a: &[&str]| {
            parse(a)
                .open_source(1)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(
            e(&["--camera", "1", "--loop"]).contains("--loop: only with --source replay|images")
        );
        assert!(e(&["--camera", "1", "--recording", "x"]).contains("--source replay"));
        let replay_start = ["--camera", "1", "--source", "replay", "--start-at-ns", "5"];
        assert!(e(&replay_start).contains("--start-at-ns: only with --source sim"));
        assert!(e(&["--camera", "1", "--source", "replay"]).contains("needs --recording"));
        let raw = ["--camera", "1", "--record-raw", "m.pcsraw"];
        assert!(e(&raw).contains("--record-raw: only with --source kinect2"));
        let no_pcs = [&raw[..], &["--source", "kinect2"]].concat();
        let no_pcs = e(&no_pcs);
        // Checked before whether the build has the device source.
        assert!(
            no_pcs.contains("--record-raw m.pcsraw: needs --pipeline pcs"),
            "{no_pcs}"
        );
        let exposure = ["--camera", "1", "--colour-exposure-ms", "16"];
        assert!(e(&exposure).contains("--colour-exposure-ms: only with --source kinect2"));
        for bad in ["0", "-5", "66.5", "NaN"] {
            let given = format!("--colour-exposure-ms={bad}");
            let out_of_range = e(&["--camera", "1", "--source", "kinect2", &given]);
            let said = format!("--colour-exposure-ms {bad}: must be over 0 and at most 66");
            assert!(out_of_range.contains(&said), "{out_of_range}");
        }
        assert!(e(&["--camera", "1", "--source", "images"]).contains("needs --depth-dir"));
        let missing = e(&[
            "--camera",
            "1",
            "--source",
            "images",
            "--depth-dir",
            "/nonexistent",
            "--fx",
            "1",
        ]);
        assert!(missing.contains("missing --fy --cx --cy"), "{missing}");
        let nodir = e(&[
            "--camera",
            "1",
            "--source",
            "images",
            "--depth-dir",
            "/nonexistent",
            "--fx",
            "1",
            "--fy",
            "1",
            "--cx",
            "1",
            "--cy",
            "1",
        ]);
        assert!(nodir.contains("--depth-dir /nonexistent"), "{nodir}");
        let norec = e(&[
            "--camera",
            "1",
            "--source",
            "replay",
            "--recording",
            "/nonexistent.rec",
        ]);
        assert!(norec.contains("/nonexistent.rec"), "{norec}");

        let serial = e(&["--camera", "1", "--serial", "003"]);
        assert!(
            serial.contains("--serial: only with --source kinect2 (this is --source sim)"),
            "{serial}"
        );
        let pipeline = e(&["--camera", "1", "--source", "kinect1", "--pipeline", "gl"]);
        assert!(
            pipeline.contains("--pipeline: only with --source kinect2"),
            "{pipeline}"
        );
        let index = e(&["--camera", "1", "--source", "kinect2", "--index", "0"]);
        assert!(
            index.contains("--index: only with --source kinect1 (this is --source kinect2)"),
            "{index}"
        );
        for kind in [SourceKind::Kinect2, SourceKind::Kinect1] {
            let name = kind.name();
            let m = e(&["--camera", "1", "--source", name]);
            let refused = format!(
                "--source {name}: this pcs was built without the `{name}` feature (no device \
                 support); build it with `cargo build --release --features {name}`"
            );
            assert_eq!(m.contains(&refused), !kind.is_built(), "{m}");
        }
    }

    fn temp(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("pcs_acq_{}_{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn write_recording(path: &std::path::Path, frames: u64, intrinsics: bool) {
        use pcs_formats::recording::{RecordingHeader, RecordingWriter};
        let k = Intrinsics::KINECT_V2;
        let mut header = RecordingHeader {
            camera_id: 2,
            width: 8,
            height: 4,
            ..Default::default()
        };
        if intrinsics {
            (header.fx, header.fy, header.cx, header.cy) = (k.fx, k.fy, 4.0, 2.0);
        }
        let mut w = RecordingWriter::create(path, header, true).unwrap();
        for i in 0..frames {
            let depth: Vec<u16> = (0..32).map(|p| (i * 10 + p) as u16).collect();
            w.append(
                100 + i,
                1_000_000_000 + i * 50_000_000,
                &depth,
                &[[i as u8, 1, 2]; 32],
            )
            .unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn replay_keeps_recorded_seqs_paces_by_capture_time_and_ends_or_loops() {
        let dir = temp("replay");
        let path = dir.join("r.pcsrec");
        write_recording(&path, 3, true);
        let mut once = replay::ReplaySource::open(&path, false, None, "--calibration").unwrap();
        assert_eq!(once.frame_interval(), Some(Duration::from_millis(50)));
        assert_eq!((once.intrinsics().width, once.intrinsics().height), (8, 4));
        let (mut d, mut c) = (vec![0u16; 32], vec![Rgb8::default(); 32]);
        for i in 0..3u64 {
            once.read_frame(0, &mut d, &mut c).unwrap();
            assert_eq!(once.recorded_seq(), Some(100 + i));
            assert_eq!(d[1], (i * 10 + 1) as u16);
            assert_eq!(c[0], Rgb8::new(i as u8, 1, 2));
        }
        assert!(matches!(
            once.read_frame(0, &mut d, &mut c),
            Err(SourceError::End)
        ));
        let mut looped = replay::ReplaySource::open(&path, true, None, "--calibration").unwrap();
        let seqs: Vec<_> = (0..7)
            .map(|_| {
                looped.read_frame(0, &mut d, &mut c).unwrap();
                looped.recorded_seq().unwrap()
            })
            .collect();
        assert_eq!(seqs, [100, 101, 102, 100, 101, 102, 100]);

        // Without intrinsics the recording needs --calibration.
        write_recording(&path, 1, false);
        let e = replay::ReplaySource::open(&path, false, None, "--calibration")
            .err()
            .unwrap();
        assert!(e.to_string().contains("--calibration"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_truncated_recording_plays_its_whole_frames_then_fails_naming_the_frame() {
        let dir = temp("trunc");
        let path = dir.join("r.pcsrec");
        write_recording(&path, 3, true);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 7]).unwrap();
        let mut source = replay::ReplaySource::open(&path, true, None, "--calibration").unwrap();
        let (mut d, mut c) = (vec![0u16; 32], vec![Rgb8::default(); 32]);
        source.read_frame(0, &mut d, &mut c).unwrap();
        source.read_frame(1, &mut d, &mut c).unwrap();
        match source.read_frame(2, &mut d, &mut c) {
            Err(SourceError::Failed(m)) => {
                assert!(m.contains("frame 2") && m.contains("truncated"), "{m}")
            }
            other => panic!("{other:?}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_true_calibration_does_not_depend_on_the_scene() {
        for camera in 1..=4 {
            let file = simulated_calibration(camera).unwrap();
            let sim = simulated_camera_with(
                camera,
                &sim::SimConfig::new(sim::SceneKind::Calibration { clutter: true }, 5),
            )
            .unwrap();
            assert_eq!(file, CalibrationFile::new(sim.intrinsics(), &sim.pose()));
        }
        assert!(simulated_calibration(5).is_err());
    }
}
