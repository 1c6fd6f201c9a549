//! `pcs view`: receive the cameras and serve the live web viewer.

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use crate::client_cmd::{ReceiveArgs, Running, Sinks};

/// The viewer's own options, shared by `pcs view` and `pcs up`.
#[derive(Debug, clap::Args)]
pub struct DisplayArgs {
    /// Cloud messages per second to each browser, at most.
    #[arg(long, default_value_t = pcs_viewer::DEFAULT_DISPLAY_HZ)]
    pub display_hz: f64,
    /// Larger merged clouds are decimated (every k-th point) before sending.
    #[arg(long, default_value_t = pcs_viewer::DEFAULT_MAX_POINTS_PER_MESSAGE)]
    pub max_points: usize,
}

#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    #[command(flatten)]
    pub receive: ReceiveArgs,
    /// Address to serve the page on; port 0 picks a free one.
    #[arg(long, value_name = "ADDR", default_value_t = SocketAddr::from(([127, 0, 0, 1], pcs_viewer::DEFAULT_PORT)))]
    pub http: SocketAddr,
    #[command(flatten)]
    pub display: DisplayArgs,
    #[command(flatten)]
    pub foxglove: crate::foxglove::FoxgloveArgs,
    /// Folder with the cameras' `camera<ID>.toml` calibrations: their poses
    /// go to Foxglove on `/tf`.
    #[arg(long, value_name = "DIR")]
    pub calibration_dir: Option<std::path::PathBuf>,
    /// Stop by itself after this many seconds.
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// Starts the viewer on `addr`; `option` names the option that chose it.
pub fn start_viewer(
    addr: SocketAddr,
    display: &DisplayArgs,
    option: &str,
) -> anyhow::Result<pcs_viewer::Viewer> {
    let config = pcs_viewer::ViewerConfig {
        http_addr: addr,
        display_hz: display.display_hz,
        max_points_per_message: display.max_points,
        ..pcs_viewer::ViewerConfig::default()
    };
    if let Err(e) = config.validate() {
        bail!("--display-hz/--max-points: {e}");
    }
    let viewer = pcs_viewer::Viewer::start(config).with_context(|| {
        format!("{option}: the web viewer cannot start (port in use? choose another, or --no-view)")
    })?;
    // stderr: stdout is the status table.
    eprintln!("pcs: web viewer at {}", viewer.url());
    Ok(viewer)
}

pub fn run(args: ViewArgs) -> anyhow::Result<()> {
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds {s}: must be a positive number");
    }
    let config = args.receive.client_config()?;
    let cameras: Vec<u16> = config.cameras.iter().map(|c| c.camera_id).collect();
    let poses = match &args.calibration_dir {
        Some(dir) => crate::foxglove::poses(&crate::foxglove::calibrations_in(dir, &cameras)?)?,
        None => Default::default(),
    };
    let viewer = start_viewer(args.http, &args.display, &format!("--http {}", args.http))?;
    let foxglove = crate::foxglove::start(
        &args.foxglove,
        &cameras,
        poses,
        false,
        args.display.display_hz,
    )?;
    let stop = crate::stop_on_signals()?;
    let running = Running::start_with(
        config,
        Sinks {
            viewer: Some(viewer),
            foxglove,
            ..Sinks::default()
        },
    )?;
    let started = Instant::now();
    while !stop.load(Ordering::Relaxed)
        && args
            .seconds
            .is_none_or(|s| started.elapsed().as_secs_f64() < s)
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    let stats = running.stop();
    println!("client, whole run:");
    for line in stats.status_lines() {
        println!("  {line}");
    }
    Ok(())
}
