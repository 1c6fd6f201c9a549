//! The live Foxglove endpoint's options, shared by `pcs up` and `pcs view`
//! (the server is `pcs_viewer::foxglove`; `docs/VIEWER.md`).

use std::collections::BTreeMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use pcs_geometry::{CalibrationFile, CameraPose};
use pcs_viewer::foxglove::{FoxgloveConfig, FoxgloveServer};

#[derive(Debug, Clone, clap::Args)]
pub struct FoxgloveArgs {
    /// Do not serve the Foxglove WebSocket endpoint.
    #[arg(long)]
    pub no_foxglove: bool,
    /// Port of the Foxglove WebSocket endpoint (0: any free port; the
    /// address is printed at start).
    #[arg(long, value_name = "PORT", default_value_t = pcs_viewer::foxglove::DEFAULT_PORT)]
    pub foxglove_port: u16,
    /// Address to serve Foxglove on. Default loopback only; another address
    /// (a LAN interface's, or 0.0.0.0) lets other machines connect.
    #[arg(long, value_name = "ADDR", default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    pub foxglove_interface: IpAddr,
}

/// The poses of the calibration files given, by camera id, for `/tf`.
pub fn poses(files: &BTreeMap<u16, PathBuf>) -> anyhow::Result<BTreeMap<u16, CameraPose>> {
    files
        .iter()
        .map(|(&camera, path)| Ok((camera, pose_of(path)?)))
        .collect()
}

fn pose_of(path: &Path) -> anyhow::Result<CameraPose> {
    let file = CalibrationFile::load(path)?;
    file.pose()
        .with_context(|| format!("{}: the camera pose", path.display()))
}

/// The `camera<ID>.toml` files of `dir` for `cameras` (a camera without
/// one is an error naming the file looked for).
pub fn calibrations_in(dir: &Path, cameras: &[u16]) -> anyhow::Result<BTreeMap<u16, PathBuf>> {
    let mut out = BTreeMap::new();
    for &camera in cameras {
        let path = dir.join(format!("camera{camera}.toml"));
        if !path.is_file() {
            bail!(
                "--calibration-dir {}: no camera{camera}.toml for camera {camera}",
                dir.display()
            );
        }
        out.insert(camera, path);
    }
    Ok(out)
}

/// Starts the endpoint unless `--no-foxglove`.
pub fn start(
    args: &FoxgloveArgs,
    cameras: &[u16],
    poses: BTreeMap<u16, CameraPose>,
    detections: bool,
    max_hz: f64,
) -> anyhow::Result<Option<FoxgloveServer>> {
    if args.no_foxglove {
        return Ok(None);
    }
    let addr = SocketAddr::new(args.foxglove_interface, args.foxglove_port);
    let server = FoxgloveServer::start(FoxgloveConfig {
        addr,
        cameras: cameras.to_vec(),
        poses,
        detections,
        max_hz,
        ..FoxgloveConfig::default()
    })
    .with_context(|| {
        format!(
            "--foxglove-interface {} --foxglove-port {}: the Foxglove endpoint cannot start \
             (port in use? choose another, or --no-foxglove)",
            args.foxglove_interface, args.foxglove_port
        )
    })?;
    // stderr: stdout is the status table.
    eprintln!("pcs: Foxglove WebSocket at {}", server.url());
    Ok(Some(server))
}
