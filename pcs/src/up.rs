//! `pcs up`: the supervisor. Starts the four stages of every camera as
//! child processes of this same binary, shows a live status per camera,
//! stops everything on Ctrl-C/SIGTERM, and fails naming the stage if one
//! dies.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use pcs_frame::Stage;

use crate::children::{StagePlan, StageProcess, Statuses, stop_all};
use crate::client_cmd;

#[derive(Debug, clap::Args)]
pub struct UpArgs {
    /// Cameras to run (comma-separated ids). Default: the four simulated Kinects.
    #[arg(long, value_delimiter = ',', default_values_t = [1u16, 2, 3, 4])]
    pub cameras: Vec<u16>,
    /// Stages to run (comma-separated); the others are expected to run
    /// elsewhere or in another `pcs up`. Default: all four.
    #[arg(long, value_delimiter = ',', value_parser = parse_stage,
          default_values = ["acquire", "transform", "filter", "publish"])]
    pub stages: Vec<Stage>,
    /// Folder with `camera<ID>.toml` calibrations. Default: the simulated
    /// cameras' true calibrations.
    #[arg(long)]
    pub calibration_dir: Option<PathBuf>,
    /// Address of the interface to multicast through (and receive on).
    #[arg(long, default_value_t = pcs_wire::DEFAULT_INTERFACE)]
    pub interface: Ipv4Addr,
    /// Multicast TTL.
    #[arg(long, default_value_t = pcs_wire::DEFAULT_TTL)]
    pub ttl: u32,
    /// A camera at a non-default group and port, as ID=GROUP:PORT
    /// (repeatable). Default: 239.255.76.<id>, port 47600 + id.
    #[arg(long = "endpoint", value_parser = client_cmd::parse_endpoint)]
    pub endpoints: Vec<pcs_client::CameraEndpoint>,
    #[command(flatten)]
    pub crop: pcs_filter::CropArgs,
    /// Do not run the built-in client (a field PC that only serves); also
    /// no web viewer.
    #[arg(long)]
    pub no_client: bool,
    /// Do not serve the web viewer.
    #[arg(long)]
    pub no_view: bool,
    /// Port of the web viewer on 127.0.0.1 (0: any free port; the address
    /// is printed at start). `pcs view --http ADDR` serves elsewhere.
    #[arg(long, default_value_t = pcs_viewer::DEFAULT_PORT)]
    pub view_port: u16,
    #[command(flatten)]
    pub display: crate::view::DisplayArgs,
    /// Stop by itself after this many seconds.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Shared-memory instance name (separate runs on one host need different ones).
    #[arg(long, default_value = "default")]
    pub instance: String,
}

fn parse_stage(s: &str) -> Result<Stage, String> {
    Stage::from_name(s).ok_or_else(|| {
        format!("unknown stage {s:?}: expected acquire, transform, filter or publish")
    })
}

/// Checks everything that can be checked before a process starts, so a bad
/// option fails here with one clear message instead of in a child.
fn validate(args: &UpArgs) -> anyhow::Result<()> {
    if args.cameras.is_empty() {
        bail!("--cameras: no camera given");
    }
    let mut seen = std::collections::BTreeSet::new();
    for &c in &args.cameras {
        if !seen.insert(c) {
            bail!("--cameras: camera {c} given twice");
        }
        if pcs_wire::default_group(c).is_none() {
            bail!("--cameras: camera id {c} out of range 1–254");
        }
        if args.stages.contains(&Stage::Acquire) && args.calibration_dir.is_none() {
            pcs_acquire::simulated_camera(c).context("--cameras")?;
        }
    }
    for ep in &args.endpoints {
        if !args.cameras.contains(&ep.camera_id) {
            bail!(
                "--endpoint for camera {} which is not in --cameras",
                ep.camera_id
            );
        }
    }
    if args.ttl > 255 {
        bail!("--ttl {}: must be 0–255", args.ttl);
    }
    args.crop.crop_box()?;
    pcs_frame::channel::instance_config(&args.instance).context("--instance")?;
    // A second copy of a running stage would send on the same hops.
    let running = pcs_frame::channel::live_nodes(&args.instance)?;
    for &camera in &args.cameras {
        for stage in &args.stages {
            let name = format!("{stage}-{camera}");
            if let Some((_, pid)) = running.iter().find(|(n, _)| *n == name) {
                bail!(
                    "camera {camera} {stage} is already running in instance {:?} (pid {pid}); \
                     stop it, or use another --instance",
                    args.instance
                );
            }
        }
    }
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds {s}: must be a positive number");
    }
    // The interface must be an address of this host: try binding to it.
    std::net::UdpSocket::bind((args.interface, 0)).with_context(|| {
        format!(
            "--interface {}: not an address of this host (cannot bind to it)",
            args.interface
        )
    })?;
    Ok(())
}

/// The calibration file each camera's transform reads.
fn calibrations(
    args: &UpArgs,
    run_dir: &std::path::Path,
) -> anyhow::Result<BTreeMap<u16, PathBuf>> {
    let mut out = BTreeMap::new();
    for &camera in &args.cameras {
        let path = match &args.calibration_dir {
            Some(dir) => {
                let path = dir.join(format!("camera{camera}.toml"));
                pcs_frame::CalibrationFile::load(&path)?;
                path
            }
            None => {
                let path = run_dir.join(format!("camera{camera}.toml"));
                let cal = pcs_acquire::simulated_calibration(camera)?;
                std::fs::write(&path, cal.to_toml())
                    .with_context(|| format!("writing {}", path.display()))?;
                path
            }
        };
        out.insert(camera, path);
    }
    Ok(out)
}

/// A table: one row per camera, per stage its rate, time per frame and CPU,
/// then what the built-in client receives.
fn status_lines(
    args: &UpArgs,
    statuses: &Statuses,
    cpu: &BTreeMap<(u16, Stage), f64>,
    client: Option<&client_cmd::Running>,
) -> Vec<String> {
    let table = statuses.lock().expect("status lock");
    let client_stats = client.map(|c| c.stats());
    let mut header = format!("{:<6}", "camera");
    for stage in &args.stages {
        header.push_str(&format!(" | {:<21}", format!("{stage} fps ms cpu%")));
    }
    header.push_str(" | points | client fps  lost incompl latency p50/p99");
    let mut lines = vec![header];
    let mut warnings = Vec::new();
    for &camera in &args.cameras {
        let mut line = format!("{camera:<6}");
        let mut points = None;
        for &stage in &args.stages {
            match table.get(&(camera, stage)) {
                Some(s) => {
                    line.push_str(&format!(
                        " | {:>5.1} {:>6.2} {:>6.1}{}",
                        s.fps,
                        s.process_us.p50 / 1000.0,
                        cpu.get(&(camera, stage)).copied().unwrap_or(0.0),
                        if s.dropped > 0 { "*" } else { " " }
                    ));
                    if s.dropped > 0 {
                        warnings.push(format!(
                            "camera {camera} {stage}: {} frames dropped on the hop into it",
                            s.dropped
                        ));
                    }
                    if let Some(w) = &s.warning {
                        warnings.push(format!("camera {camera} {stage}: {w}"));
                    }
                    if stage == Stage::Publish {
                        points = Some(s.points);
                    }
                }
                None => line.push_str(&format!(" | {:<21}", "starting")),
            }
        }
        line.push_str(&match points {
            Some(p) => format!(" | {p:>6}"),
            None => " |      -".to_string(),
        });
        match client_stats.as_ref().and_then(|c| c.cameras.get(&camera)) {
            Some(c) if c.online => line.push_str(&format!(
                " | {:>10.1} {:>5} {:>7} {:>6.1}/{:.1} ms",
                c.fps, c.lost_packets, c.incomplete_frames, c.latency_ms.p50, c.latency_ms.p99
            )),
            Some(_) => line.push_str(" |    OFFLINE"),
            None => {}
        }
        lines.push(line);
    }
    if let Some(c) = client {
        lines.push(c.summary_line());
    }
    lines.extend(warnings);
    lines
}

pub fn run(args: UpArgs) -> anyhow::Result<()> {
    validate(&args)?;
    let stop = crate::stop_on_signals()?;

    let run_dir =
        std::env::temp_dir().join(format!("pcs-{}-{}", args.instance, std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let result = supervise(&args, &run_dir, &stop);
    let _ = std::fs::remove_dir_all(&run_dir);
    result
}

fn supervise(args: &UpArgs, run_dir: &std::path::Path, stop: &AtomicBool) -> anyhow::Result<()> {
    let calibrations = calibrations(args, run_dir)?;
    let endpoints = client_cmd::endpoints(&args.cameras, &args.endpoints)?;
    let client = if args.no_client {
        None
    } else {
        let viewer = if args.no_view {
            None
        } else {
            let addr = std::net::SocketAddr::from((Ipv4Addr::LOCALHOST, args.view_port));
            Some(crate::view::start_viewer(
                addr,
                &args.display,
                &format!("--view-port {}", args.view_port),
            )?)
        };
        let sinks = client_cmd::Sinks {
            viewer,
            saver: None,
        };
        Some(client_cmd::Running::start(
            &endpoints,
            args.interface,
            sinks,
        )?)
    };

    let statuses: Statuses = Arc::default();
    let mut children: Vec<StageProcess> = Vec::new();
    let crop = args.crop.crop_box()?;
    // Downstream first, so each stage's receiver is there before frames flow.
    let mut order: Vec<Stage> = args.stages.clone();
    order.sort();
    order.reverse();
    for endpoint in &endpoints {
        let camera = endpoint.camera_id;
        let plan = StagePlan {
            instance: args.instance.clone(),
            camera,
            calibration: calibrations[&camera].clone(),
            crop,
            interface: args.interface,
            ttl: args.ttl,
            group: endpoint.group,
            port: endpoint.port,
            acquire_args: Vec::new(),
        };
        for &stage in &order {
            match StageProcess::spawn(&plan, stage, &statuses) {
                Ok(p) => children.push(p),
                Err(e) => {
                    stop_all(&mut children);
                    return Err(e);
                }
            }
        }
    }

    let interactive = std::io::stdout().is_terminal();
    let started = Instant::now();
    let mut last_print = Instant::now();
    let mut failure = None;
    let mut printed_lines = 0usize;
    while !stop.load(Ordering::Relaxed) {
        if args
            .seconds
            .is_some_and(|s| started.elapsed().as_secs_f64() >= s)
        {
            break;
        }
        for p in children.iter_mut() {
            if let Ok(Some(status)) = p.child.try_wait() {
                // Ctrl-C reaches the children too: a stage that stopped
                // because we are stopping is no failure.
                if !stop.load(Ordering::Relaxed) {
                    failure = Some(format!(
                        "camera {} {} stage exited ({status})",
                        p.camera, p.stage
                    ));
                }
                break;
            }
        }
        if failure.is_some() || stop.load(Ordering::Relaxed) {
            break;
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            let cpu: BTreeMap<(u16, Stage), f64> = children
                .iter_mut()
                .map(|p| ((p.camera, p.stage), p.cpu.update(p.child.id())))
                .collect();
            let lines = status_lines(args, &statuses, &cpu, client.as_ref());
            let mut out = std::io::stdout().lock();
            if interactive && printed_lines > 0 {
                // Redraw in place.
                let _ = write!(out, "\x1b[{printed_lines}A");
            }
            for l in &lines {
                let _ = writeln!(out, "{l}{}", if interactive { "\x1b[K" } else { "" });
            }
            let _ = out.flush();
            printed_lines = lines.len();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    stop_all(&mut children);
    if let Some(c) = client {
        let stats = c.stop();
        println!("client, whole run:");
        for line in stats.status_lines() {
            println!("  {line}");
        }
    }
    match failure {
        Some(f) => bail!("{f}"),
        None => Ok(()),
    }
}
