//! The `acquire` stage: frames from a [`Source`] into shared memory.
//!
//! A source fills a loaned [`DepthFrame`] in place (depth in mm, registered
//! colour); this stage stamps camera id, sequence number and capture time,
//! paces paced sources (simulator, replay) to their frame rate, and sends.
//! Built-in source: [`sim::SimulatedKinect`], a Kinect v2 at one of the
//! paper's four positions.
//!
//! What it is not: no geometry beyond what a source needs to produce depth;
//! deprojection is the transform stage's job.

pub mod sim;

use std::time::{Duration, Instant};

use pcs_frame::channel::Shm;
use pcs_frame::stage::{STATUS_INTERVAL, print_status};
use pcs_frame::status::StageMeter;
use pcs_frame::time::now_ns;
use pcs_frame::{
    CalibrationFile, CameraPose, DepthFrame, Intrinsics, MAX_HEIGHT, MAX_WIDTH, Rgb8, Stage,
    service,
};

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
    /// Time between frames for sources that must be paced (simulated,
    /// replayed); `None` for devices that deliver at their own rate.
    fn frame_interval(&self) -> Option<Duration>;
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
}

/// Options of the acquire stage.
#[derive(Debug, clap::Args)]
pub struct AcquireArgs {
    /// Camera id (1–254).
    #[arg(long)]
    pub camera: u16,
    /// Where frames come from.
    #[arg(long, value_enum, default_value_t = SourceKind::Sim)]
    pub source: SourceKind,
    /// Stop after this many frames (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Shared-memory instance (keeps separate pcs runs apart).
    #[arg(long, default_value = "default")]
    pub instance: String,
}

/// The simulated camera for an id, or an error saying which ids exist.
pub fn simulated_camera(camera: u16) -> anyhow::Result<sim::SimulatedKinect> {
    sim::SimulatedKinect::paper_camera(camera).ok_or_else(|| {
        anyhow::anyhow!(
            "--camera {camera}: the simulator has cameras 1–4 (the paper's four positions)"
        )
    })
}

/// The true calibration of a simulated camera, as a calibration file.
pub fn simulated_calibration(camera: u16) -> anyhow::Result<CalibrationFile> {
    let sim = simulated_camera(camera)?;
    Ok(CalibrationFile::new(sim.intrinsics(), &sim.pose()))
}

pub fn open_source(kind: SourceKind, camera: u16) -> anyhow::Result<Box<dyn Source>> {
    match kind {
        SourceKind::Sim => Ok(Box::new(simulated_camera(camera)?)),
    }
}

/// Runs the stage until SIGINT/SIGTERM (or `--frames`).
pub fn run(args: &AcquireArgs) -> anyhow::Result<()> {
    let mut source = open_source(args.source, args.camera)?;
    let intrinsics = source.intrinsics();
    intrinsics
        .validate()
        .map_err(|m| anyhow::anyhow!("source of camera {}: {m}", args.camera))?;
    debug_assert!(
        intrinsics.width as usize <= MAX_WIDTH && intrinsics.height as usize <= MAX_HEIGHT
    );

    let shm = Shm::open(&args.instance, &format!("acquire-{}", args.camera))?;
    let output_name =
        service::output_of(Stage::Acquire, args.camera).expect("acquire has an output");
    let mut output = shm.sender::<DepthFrame>(&output_name)?;
    let mut meter = StageMeter::new(args.camera, Stage::Acquire);
    let interval = source.frame_interval();
    let start = Instant::now();
    let mut skipped = 0u64;
    let mut index = 0u64;
    let mut due = Duration::ZERO;

    while args.frames.is_none_or(|n| index < n) {
        if let Some(interval) = interval {
            let elapsed = start.elapsed();
            if elapsed < due {
                if !shm.sleep(due - elapsed) {
                    break;
                }
            } else if elapsed > due + interval {
                // Fell behind (the machine was busy or the process stopped):
                // skip ahead to fresh frames rather than burst a backlog.
                let behind = ((elapsed - due).as_secs_f64() / interval.as_secs_f64()) as u64;
                index += behind;
                skipped += behind;
                due += interval * behind as u32;
            }
            due += interval;
        } else if shm.terminated() {
            break;
        }

        let mut loan = output.loan()?;
        let frame = loan.frame_mut();
        let received_ns = now_ns();
        frame.header.camera_id = args.camera;
        frame.header.width = intrinsics.width as u16;
        frame.header.height = intrinsics.height as u16;
        frame.header.seq = index;
        frame.header.capture_time_ns = received_ns;
        frame.header.times = Default::default();
        frame.header.times.acquired.received_ns = received_ns;
        let (depth, colour) = frame.pixels_mut();
        match source.read_frame(index, depth, colour) {
            Ok(()) => {}
            Err(SourceError::End) => break,
            Err(SourceError::Failed(m)) => anyhow::bail!("camera {} source: {m}", args.camera),
        }
        let valid = frame.depth_mm[..intrinsics.pixels()]
            .iter()
            .filter(|&&d| d != 0)
            .count();
        frame.header.times.acquired.done_ns = now_ns();
        let times = frame.header.times;
        loan.send()?;
        meter.record(&times, valid as u64);
        index += 1;
        if meter.due(STATUS_INTERVAL) {
            print_status(&meter.report(skipped, None).to_line());
        }
        if shm.terminated() {
            break;
        }
    }
    Ok(())
}
