//! `pcs up`: the supervisor. Starts the four stages of every camera as
//! child processes of this same binary, shows a live status per camera,
//! stops everything on Ctrl-C/SIGTERM, and fails naming the stage if one
//! dies.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pcs_frame::Stage;
use pcs_frame::status::StageStatus;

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
    /// Length of the kept box along x, centred (mm).
    #[arg(long, default_value_t = 5000.0)]
    pub crop_length_mm: f32,
    /// Width of the kept box along y, centred (mm).
    #[arg(long, default_value_t = 3600.0)]
    pub crop_width_mm: f32,
    /// Points at or below this height are floor (mm).
    #[arg(long, default_value_t = 5.0)]
    pub floor_mm: f32,
    /// Points above this height are dropped (mm).
    #[arg(long)]
    pub max_height_mm: Option<f32>,
    /// Do not run the built-in client (a field PC that only serves).
    #[arg(long)]
    pub no_client: bool,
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

struct StageProcess {
    camera: u16,
    stage: Stage,
    child: Child,
    cpu: CpuMeter,
}

/// CPU use of one process between two looks, from /proc/<pid>/stat.
struct CpuMeter {
    last: Option<(u64, Instant)>,
    percent: f64,
}

impl CpuMeter {
    fn new() -> CpuMeter {
        CpuMeter {
            last: None,
            percent: 0.0,
        }
    }

    /// Updates and returns the CPU % (of one core) since the last call.
    fn update(&mut self, pid: u32) -> f64 {
        let Some(ticks) = cpu_ticks(pid) else {
            return self.percent;
        };
        let now = Instant::now();
        if let Some((last_ticks, last_at)) = self.last {
            let secs = now.duration_since(last_at).as_secs_f64();
            if secs > 0.0 {
                self.percent =
                    (ticks.saturating_sub(last_ticks)) as f64 / clock_ticks_per_s() / secs * 100.0;
            }
        }
        self.last = Some((ticks, now));
        self.percent
    }
}

/// utime + stime of a process, in clock ticks.
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields of the whole line.
    let rest = stat.rsplit_once(')')?.1;
    let mut fields = rest.split_whitespace().skip(11);
    let utime: u64 = fields.next()?.parse().ok()?;
    let stime: u64 = fields.next()?.parse().ok()?;
    Some(utime + stime)
}

fn clock_ticks_per_s() -> f64 {
    nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
        .ok()
        .flatten()
        .map(|t| t as f64)
        .unwrap_or(100.0)
}

type Statuses = Arc<Mutex<BTreeMap<(u16, Stage), StageStatus>>>;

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
    pcs_frame::CropBox::centred(
        args.crop_length_mm,
        args.crop_width_mm,
        args.floor_mm,
        args.max_height_mm,
    )
    .validate()
    .map_err(|m| anyhow::anyhow!("crop options: {m}"))?;
    pcs_frame::channel::instance_config(&args.instance).context("--instance")?;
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

fn stage_command(
    args: &UpArgs,
    endpoint: &pcs_client::CameraEndpoint,
    stage: Stage,
    calibration: &std::path::Path,
) -> anyhow::Result<Command> {
    let camera = endpoint.camera_id;
    let exe = std::env::current_exe().context("finding the pcs binary")?;
    let mut cmd = Command::new(exe);
    cmd.arg(stage.name())
        .arg("--camera")
        .arg(camera.to_string())
        .arg("--instance")
        .arg(&args.instance);
    match stage {
        Stage::Acquire => {}
        Stage::Transform => {
            cmd.arg("--calibration").arg(calibration);
        }
        Stage::Filter => {
            cmd.arg("--crop-length-mm")
                .arg(args.crop_length_mm.to_string())
                .arg("--crop-width-mm")
                .arg(args.crop_width_mm.to_string())
                .arg("--floor-mm")
                .arg(args.floor_mm.to_string());
            if let Some(h) = args.max_height_mm {
                cmd.arg("--max-height-mm").arg(h.to_string());
            }
        }
        Stage::Publish => {
            cmd.arg("--interface")
                .arg(args.interface.to_string())
                .arg("--ttl")
                .arg(args.ttl.to_string())
                .arg("--group")
                .arg(endpoint.group.to_string())
                .arg("--port")
                .arg(endpoint.port.to_string());
        }
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    Ok(cmd)
}

/// Reads a child's status lines into the shared table.
fn collect_status(
    camera: u16,
    stage: Stage,
    stdout: std::process::ChildStdout,
    statuses: Statuses,
) {
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if let Some(status) = StageStatus::parse(&line) {
                statuses
                    .lock()
                    .expect("status lock")
                    .insert((camera, stage), status);
            }
        }
    });
}

fn signal(child: &Child, sig: Signal) {
    if let Ok(pid) = i32::try_from(child.id()) {
        let _ = kill(Pid::from_raw(pid), sig);
    }
}

/// Asks every child to stop, waits for them, kills what does not stop.
fn stop_all(children: &mut [StageProcess]) {
    // Stop in pipeline order so no stage waits on a vanished producer.
    for p in children.iter() {
        signal(&p.child, Signal::SIGTERM);
    }
    let deadline = Instant::now() + Duration::from_secs(3);
    for p in children.iter_mut() {
        loop {
            match p.child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    eprintln!(
                        "pcs up: camera {} {} did not stop; killing it",
                        p.camera, p.stage
                    );
                    let _ = p.child.kill();
                    let _ = p.child.wait();
                    break;
                }
            }
        }
    }
}

fn status_lines(
    args: &UpArgs,
    statuses: &Statuses,
    cpu: &BTreeMap<(u16, Stage), f64>,
    client: Option<&client_cmd::Running>,
) -> Vec<String> {
    let table = statuses.lock().expect("status lock");
    let client_lines = client.map(|c| c.camera_lines()).unwrap_or_default();
    let mut lines = Vec::new();
    for &camera in &args.cameras {
        let mut line = format!("camera {camera}:");
        for &stage in &args.stages {
            match table.get(&(camera, stage)) {
                Some(s) => {
                    line.push_str(&format!(
                        " {} {:>4.1} fps {:>6} pts {:>5.2} ms {:>4.1}% cpu{}",
                        stage,
                        s.fps,
                        s.points,
                        s.process_us.p50 / 1000.0,
                        cpu.get(&(camera, stage)).copied().unwrap_or(0.0),
                        if s.dropped > 0 {
                            format!(" ({} dropped)", s.dropped)
                        } else {
                            String::new()
                        }
                    ));
                    if let Some(w) = &s.warning {
                        line.push_str(&format!(" [{stage}: {w}]"));
                    }
                }
                None => line.push_str(&format!(" {stage} starting")),
            }
            line.push_str(" |");
        }
        if let Some(c) = client_lines.get(&camera) {
            line.push_str(&format!(" client {c}"));
        }
        lines.push(line);
    }
    if let Some(c) = client {
        lines.push(c.summary_line());
    }
    lines
}

pub fn run(args: UpArgs) -> anyhow::Result<()> {
    validate(&args)?;
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop))
        .context("installing the SIGINT handler")?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&stop))
        .context("installing the SIGTERM handler")?;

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
        Some(client_cmd::Running::start(&endpoints, args.interface)?)
    };

    let statuses: Statuses = Arc::default();
    let mut children: Vec<StageProcess> = Vec::new();
    // Downstream first, so each stage's receiver is there before frames flow.
    let mut order: Vec<Stage> = args.stages.clone();
    order.sort();
    order.reverse();
    for endpoint in &endpoints {
        let camera = endpoint.camera_id;
        for &stage in &order {
            let mut cmd = stage_command(args, endpoint, stage, &calibrations[&camera])?;
            let mut child = match cmd.spawn() {
                Ok(c) => c,
                Err(e) => {
                    stop_all(&mut children);
                    bail!("starting camera {camera} {stage}: {e}");
                }
            };
            if let Some(out) = child.stdout.take() {
                collect_status(camera, stage, out, Arc::clone(&statuses));
            }
            children.push(StageProcess {
                camera,
                stage,
                child,
                cpu: CpuMeter::new(),
            });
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
        let summary = c.stop();
        println!("{summary}");
    }
    match failure {
        Some(f) => bail!("{f}"),
        None => Ok(()),
    }
}
