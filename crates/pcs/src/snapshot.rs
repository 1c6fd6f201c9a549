//! `pcs snapshot`: a top-down PNG of the current merged cloud over the
//! field lines.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use pcs_client::{Client, MergedCloud};
use pcs_viewer::snapshot::{SnapshotOptions, render_top_down};

use crate::client_cmd::ReceiveArgs;

#[derive(Debug, clap::Args)]
pub struct SnapshotArgs {
    #[command(flatten)]
    pub receive: ReceiveArgs,
    /// PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Give up when no merged cloud arrives within this many seconds.
    #[arg(long, default_value_t = 5.0)]
    pub timeout_s: f64,
    /// Image width in pixels (the height follows from the 5000 × 3600 mm view).
    #[arg(long, default_value_t = 1200)]
    pub width_px: u32,
    /// Side of the square drawn per point, pixels.
    #[arg(long, default_value_t = 3)]
    pub point_px: u32,
}

/// After the first merged cloud, how long to wait for one holding every
/// camera (some start later than others).
const COMPLETE_CLOUD_WAIT: Duration = Duration::from_secs(1);

pub fn run(args: SnapshotArgs) -> anyhow::Result<()> {
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        bail!("--timeout-s {}: must be a positive number", args.timeout_s);
    }
    if !(16..=8192).contains(&args.width_px) {
        bail!("--width-px {}: must be 16–8192", args.width_px);
    }
    if !(1..=32).contains(&args.point_px) {
        bail!("--point-px {}: must be 1–32", args.point_px);
    }
    if args.out.extension().and_then(|e| e.to_str()) != Some("png") {
        bail!(
            "--out {}: the snapshot is a PNG (name ending .png)",
            args.out.display()
        );
    }
    let config = args.receive.client_config()?;
    let wanted = config.cameras.len();
    let client = Client::start(config)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout_s);
    let mut best: Option<MergedCloud> = None;
    let mut first_at = None;
    while Instant::now() < deadline {
        if first_at.is_some_and(|t: Instant| t.elapsed() >= COMPLETE_CLOUD_WAIT) {
            break;
        }
        let Some(cloud) = client.recv_timeout(Duration::from_millis(50)) else {
            continue;
        };
        first_at.get_or_insert_with(Instant::now);
        let complete = cloud.frames.len() >= wanted;
        if best
            .as_ref()
            .is_none_or(|b| cloud.frames.len() >= b.frames.len())
        {
            best = Some(cloud);
        }
        if complete {
            break;
        }
    }
    client.stop();
    let Some(cloud) = best else {
        bail!(
            "no merged cloud arrived within {} s: are the cameras running (pcs up)?",
            args.timeout_s
        );
    };
    let image = render_top_down(
        cloud.points(),
        &SnapshotOptions {
            width_px: args.width_px,
            point_px: args.point_px,
        },
    );
    let png = image.to_png().context("encoding the snapshot")?;
    std::fs::write(&args.out, png).with_context(|| format!("--out {}", args.out.display()))?;
    let cameras: Vec<String> = cloud
        .frames
        .iter()
        .map(|f| f.camera_id.to_string())
        .collect();
    println!(
        "wrote {} ({}×{} px): {} points from camera(s) {}",
        args.out.display(),
        image.width,
        image.height,
        cloud.point_count(),
        cameras.join(",")
    );
    Ok(())
}
