//! `pcs background`: learns a camera's background from frames of the empty
//! field, tapping its transform output (the organized field cloud), and
//! writes it for the filter stage (`pcs filter --background FILE`, or
//! `background = "FILE"` in a deployment file). `pcs-filter`'s
//! `background` module has the model and the file format.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use pcs_filter::BackgroundLearner;
use pcs_frame::channel::Shm;
use pcs_frame::{FieldCloud, Stage, service};
use pcs_geometry::CalibrationFile;

#[derive(Debug, clap::Args)]
pub struct BackgroundArgs {
    /// Camera id.
    #[arg(long)]
    pub camera: u16,
    /// Where to write the background (`.pcsbg`).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// The calibration the camera's transform stage runs with (default:
    /// the simulator's true calibration of the camera id, as `pcs up`
    /// without `--calibration-dir`).
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Frames of the empty field to learn from (at 30 fps, 2 s).
    #[arg(long, default_value_t = 60)]
    pub frames: u32,
    /// Give up when no frame came for this long (s).
    #[arg(long, default_value_t = 10.0)]
    pub timeout_s: f64,
    /// Shared-memory instance of the running pipeline.
    #[arg(long, default_value = "default")]
    pub instance: String,
}

pub fn run(args: BackgroundArgs) -> anyhow::Result<()> {
    if args.frames == 0 {
        anyhow::bail!("--frames 0: learn from at least 1 frame");
    }
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        anyhow::bail!(
            "--timeout-s {}: must be a positive number of seconds",
            args.timeout_s
        );
    }
    let calibration = match &args.calibration {
        Some(path) => CalibrationFile::load(path)?,
        None => pcs_acquire::simulated_calibration(args.camera)
            .context("--calibration not given and no simulated camera of this id")?,
    };
    let pose = calibration
        .pose()
        .map_err(|e| anyhow::anyhow!("calibration: {e}"))?;
    let intrinsics = calibration.intrinsics;
    let mut learner = BackgroundLearner::new(intrinsics, pose);

    let shm = Shm::open(&args.instance, &format!("background-{}", args.camera))?;
    let hop =
        service::output_of(Stage::Transform, args.camera).context("transform has an output")?;
    let mut input = shm.receiver::<FieldCloud>(&hop)?;
    eprintln!(
        "pcs background: learning camera {} from {} frames of the empty field",
        args.camera, args.frames
    );
    let mut last = Instant::now();
    while learner.frames() < args.frames {
        if shm.terminated() {
            anyhow::bail!(
                "stopped after {} of {} frames; nothing written",
                learner.frames(),
                args.frames
            );
        }
        let Some(sample) = input.receive()? else {
            if last.elapsed().as_secs_f64() > args.timeout_s {
                anyhow::bail!(
                    "camera {}: no frame for {} s on {hop} (is its pipeline running on instance {:?}?); nothing written",
                    args.camera,
                    args.timeout_s,
                    args.instance
                );
            }
            input.wait(Duration::from_millis(100))?;
            continue;
        };
        last = Instant::now();
        let cloud = sample.payload();
        let h = cloud.header;
        if (u32::from(h.width), u32::from(h.height)) != (intrinsics.width, intrinsics.height)
            || cloud.len() != h.pixels()
        {
            anyhow::bail!(
                "camera {}: frame {} is {}×{} ({} points) but the calibration's image is {}×{}; nothing written",
                args.camera,
                h.seq,
                h.width,
                h.height,
                cloud.len(),
                intrinsics.width,
                intrinsics.height
            );
        }
        learner.add(cloud);
    }
    let background = learner.background();
    let with = background.range_mm.iter().filter(|&&r| r > 0).count();
    std::fs::write(&args.out, background.to_bytes())
        .with_context(|| format!("--out {}: cannot write", args.out.display()))?;
    eprintln!(
        "pcs background: camera {}: {} of {} pixels have a background; written to {}",
        args.camera,
        with,
        background.pixels(),
        args.out.display()
    );
    Ok(())
}
