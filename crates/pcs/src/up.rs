//! `pcs up`: the supervisor. Starts the four stages of every camera as
//! child processes of this same binary, shows a live status per camera,
//! restarts a stage that dies (backing off when one keeps dying), and stops
//! everything on Ctrl-C/SIGTERM. A stage that cannot start at all (it exits
//! by itself before its first status line, on its first start) is a
//! configuration error: `pcs up` stops and fails naming it.
//!
//! This is the process side: options and their checks, spawning and
//! reaping, printing the events, the status table. What to do about an
//! exit, and when, is decided by the [`Supervisor`] state machine
//! (`supervisor.rs`), which touches no process.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use nix::sys::wait::{Id, WaitPidFlag, waitid};
use nix::unistd::Pid;
use pcs_frame::Stage;
use pcs_frame::status::SourceHealth;

use crate::children::{self, CpuMeter, StagePlan, StageProcess, Statuses};
use crate::client_cmd;
use crate::deployment::{Calibration, Deployment};
use crate::supervisor::{Event, ExitReport, Happened, StageExit, Supervisor, Tally};

#[derive(Debug, clap::Args)]
pub struct UpArgs {
    /// The deployment file of this field PC: its cameras, their sources,
    /// calibrations, endpoints, interface and crop (`docs/DEPLOYMENT.md`).
    /// The options it covers cannot be given with it.
    #[arg(long, value_name = "FIELD.toml", conflicts_with_all = [
        "cameras", "calibration_dir", "interface", "ttl", "endpoints",
        "crop_length_mm", "crop_width_mm", "floor_mm", "max_height_mm",
        "version", "field_id", "key_file", "parity",
    ])]
    pub config: Option<PathBuf>,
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
    /// Every camera's outlier rule.
    #[command(flatten)]
    pub outliers: pcs_filter::OutlierArgs,
    /// Simulated cameras show the field without robots, ball or referee:
    /// what `pcs background` learns from.
    #[arg(long)]
    pub empty_field: bool,
    /// Scene every simulated camera renders (`docs/SIMULATOR.md`).
    #[arg(long, value_enum, default_value_t = pcs_acquire::SceneArg::Match)]
    pub scene: pcs_acquire::SceneArg,
    /// Seed of every simulated camera (noise, and the humanoid match's
    /// robots, paths and events). Default: the simulator's; with `--config`
    /// each camera's `seed`.
    #[arg(long, conflicts_with = "config")]
    pub seed: Option<u64>,
    /// Do not run the built-in client (a field PC that only serves); also
    /// no web viewer.
    #[arg(long)]
    pub no_client: bool,
    /// Do not serve the web viewer.
    #[arg(long)]
    pub no_view: bool,
    /// Do not run perception (no SSL-Vision or tracker packets).
    #[arg(long)]
    pub no_vision: bool,
    #[command(flatten)]
    pub vision: crate::vision::VisionOptions,
    /// Port of the web viewer on 127.0.0.1 (0: any free port; the address
    /// is printed at start). `pcs view --http ADDR` serves elsewhere.
    #[arg(long, default_value_t = pcs_viewer::DEFAULT_PORT)]
    pub view_port: u16,
    #[command(flatten)]
    pub display: crate::view::DisplayArgs,
    #[command(flatten)]
    pub foxglove: crate::foxglove::FoxgloveArgs,
    /// Stop by itself after this many seconds.
    #[arg(long)]
    pub seconds: Option<f64>,
    #[command(flatten)]
    pub cpu_latency: crate::cpu_latency::CpuLatencyArgs,
    /// Shared-memory instance name (separate runs on one host need different ones).
    #[arg(long, default_value = "default")]
    pub instance: String,
    /// Fault drill: camera ID's source goes away after AFTER_FRAMES frames
    /// for FOR_MS milliseconds, once (its acquire reports it offline and
    /// reopens it), as ID:AFTER_FRAMES:FOR_MS (repeatable, once per camera).
    #[arg(long = "source-fault", value_name = "ID:AFTER_FRAMES:FOR_MS", value_parser = parse_source_fault)]
    pub source_faults: Vec<SourceFault>,
    /// Wire version, field id, key and parity of every camera's publish;
    /// the built-in client receives that field with that key. With
    /// `--config`, the file's `wire`, `field_id`, `key_file` and `parity`.
    #[command(flatten)]
    pub wire: pcs_publish::WireArgs,
}

/// `--source-fault`: an injected outage of one camera's source.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SourceFault {
    pub camera: u16,
    pub after_frames: u64,
    pub for_ms: u64,
}

fn parse_source_fault(s: &str) -> Result<SourceFault, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [camera, after, ms] = parts[..] else {
        return Err(format!(
            "{s:?}: expected ID:AFTER_FRAMES:FOR_MS, e.g. 1:90:2000"
        ));
    };
    let number = |v: &str, what: &str| {
        v.parse::<u64>()
            .map_err(|_| format!("{s:?}: {what} {v:?} is not a whole number"))
    };
    Ok(SourceFault {
        camera: u16::try_from(number(camera, "camera id")?)
            .map_err(|_| format!("{s:?}: camera id {camera} out of range"))?,
        after_frames: number(after, "AFTER_FRAMES")?,
        for_ms: number(ms, "FOR_MS")?,
    })
}

fn parse_stage(s: &str) -> Result<Stage, String> {
    Stage::from_name(s).ok_or_else(|| {
        format!("unknown stage {s:?}: expected acquire, transform, filter or publish")
    })
}

/// Checks the options of `pcs up` without `--config` that the
/// [`Deployment`] they make does not check itself.
fn validate_command_line(args: &UpArgs) -> anyhow::Result<()> {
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
    if let Some(dir) = &args.calibration_dir {
        for &camera in &args.cameras {
            pcs_geometry::CalibrationFile::load(&dir.join(format!("camera{camera}.toml")))?;
        }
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

/// What this `pcs up` runs: the deployment file's cameras, or those of the
/// command line; every check that can be made before a process starts.
fn deployment(args: &UpArgs) -> anyhow::Result<Deployment> {
    match &args.config {
        Some(path) => Deployment::load(path),
        None => {
            validate_command_line(args)?;
            Deployment::from_command_line(
                &args.cameras,
                &args.endpoints,
                args.calibration_dir.as_deref(),
                &args.crop,
                args.interface,
                args.ttl,
                &args.wire,
            )
        }
    }
}

/// Checks everything that can be checked before a process starts, so a bad
/// option fails here with one clear message instead of in a child.
fn validate(args: &UpArgs, deployment: &Deployment) -> anyhow::Result<()> {
    let cameras = deployment.camera_ids();
    let mut faulty = std::collections::BTreeSet::new();
    for f in &args.source_faults {
        if !faulty.insert(f.camera) {
            bail!("--source-fault: camera {} given twice", f.camera);
        }
        if !cameras.contains(&f.camera) {
            bail!(
                "--source-fault for camera {} which is not among the cameras run",
                f.camera
            );
        }
        if !args.stages.contains(&Stage::Acquire) {
            bail!("--source-fault: acquire is not among --stages");
        }
    }
    pcs_frame::channel::instance_config(&args.instance).context("--instance")?;
    // A second copy of a running stage would send on the same hops.
    let running = pcs_frame::channel::live_nodes(&args.instance)?;
    for &camera in &cameras {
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
    Ok(())
}

/// The calibration file each camera's transform reads: the simulator's
/// true ones are written to the run folder.
fn calibrations(
    deployment: &Deployment,
    run_dir: &std::path::Path,
) -> anyhow::Result<BTreeMap<u16, PathBuf>> {
    let mut out = BTreeMap::new();
    for camera in &deployment.cameras {
        let path = match &camera.calibration {
            Calibration::File(path) => path.clone(),
            Calibration::Simulated(position) => {
                let path = run_dir.join(format!("camera{}.toml", camera.id));
                let cal = pcs_acquire::simulated_calibration(*position)?;
                std::fs::write(&path, cal.to_toml())
                    .with_context(|| format!("writing {}", path.display()))?;
                path
            }
        };
        out.insert(camera.id, path);
    }
    Ok(out)
}

/// The supervisor wakes at least this often; a stage's exit wakes it at once
/// (each child has a thread blocked in `waitid`), so a restart follows the
/// exit by the time a spawn takes.
const POLL: Duration = Duration::from_millis(100);

/// A child's exit, seen by its reaper thread.
struct Reaped {
    slot: usize,
    generation: u64,
    at: Instant,
}

/// The running process of a slot.
struct Current {
    process: StageProcess,
    /// Its number in the [`Supervisor`]: a reaper's report names the
    /// process it waited for, so a report about another one reaps nothing.
    generation: u64,
    cpu: CpuMeter,
}

/// The process side of the supervisor: starts each slot's processes and
/// their reapers, reaps them, and tells the [`Supervisor`] what happened.
struct Processes<'a> {
    plans: &'a BTreeMap<u16, StagePlan>,
    statuses: &'a Statuses,
    reaped: mpsc::Sender<Reaped>,
    current: Vec<Option<Current>>,
}

impl Processes<'_> {
    /// Starts `slot`'s next process and the thread that waits for its exit.
    /// Called from the main thread only: the children's parent-death signal
    /// follows the spawning thread.
    fn start(&mut self, supervisor: &mut Supervisor, slot: usize) -> anyhow::Result<Event> {
        let (camera, stage) = supervisor.key(slot);
        let process = StageProcess::spawn(&self.plans[&camera], stage, self.statuses)?;
        let event = supervisor.on_started(slot, process.pid(), Instant::now());
        let generation = supervisor.generation(slot);
        let (pid, reaped) = (Pid::from_raw(process.pid() as i32), self.reaped.clone());
        // WNOWAIT: the child stays a zombie until the main thread reaps it,
        // so its pid cannot be reused while the supervisor may signal it.
        std::thread::spawn(move || {
            while let Err(nix::errno::Errno::EINTR) =
                waitid(Id::Pid(pid), WaitPidFlag::WEXITED | WaitPidFlag::WNOWAIT)
            {}
            let _ = reaped.send(Reaped {
                slot,
                generation,
                at: Instant::now(),
            });
        });
        self.current[slot] = Some(Current {
            process,
            generation,
            cpu: CpuMeter::new(),
        });
        Ok(event)
    }

    /// Reaps the process `exit` is about and forgets its last status; `None`
    /// when it is not the slot's running process.
    fn reap(&mut self, exit: &Reaped) -> anyhow::Result<Option<ExitReport>> {
        let Some(mut current) =
            self.current[exit.slot].take_if(|c| c.generation == exit.generation)
        else {
            return Ok(None);
        };
        let p = &mut current.process;
        let status = p
            .child
            .wait()
            .with_context(|| format!("reaping camera {} {}", p.camera, p.stage))?;
        self.statuses
            .lock()
            .expect("status lock")
            .remove(&(p.camera, p.stage));
        Ok(Some(ExitReport {
            generation: exit.generation,
            exit: StageExit::from(status),
            reported: p.has_reported(),
            at: exit.at,
        }))
    }

    /// CPU % of every running process over the last few seconds.
    fn cpu_percent(&mut self) -> BTreeMap<(u16, Stage), f64> {
        self.current
            .iter_mut()
            .flatten()
            .map(|c| {
                let p = &c.process;
                ((p.camera, p.stage), c.cpu.update(p.pid()))
            })
            .collect()
    }

    /// Stops every running process ([`children::stop_children`]).
    fn stop(&mut self) {
        children::stop_children(self.current.iter_mut().flatten().map(|c| &mut c.process));
        self.current.iter_mut().for_each(|c| *c = None);
    }
}

/// A table: one row per camera, per stage its rate, time per frame, CPU
/// and restarts, then what the built-in client receives.
fn status_lines(
    args: &UpArgs,
    cameras: &[u16],
    statuses: &Statuses,
    tally: &Tally,
    cpu_percent: &BTreeMap<(u16, Stage), f64>,
    client: Option<&client_cmd::Running>,
    now: Instant,
) -> Vec<String> {
    let table = statuses.lock().expect("status lock");
    let client_stats = client.map(|c| c.stats());
    let mut header = format!("{:<6}", "camera");
    for stage in &args.stages {
        header.push_str(&format!(" | {:<25}", format!("{stage} fps ms cpu% rst")));
    }
    header.push_str(" | points | client fps  lost incompl latency p50/p99");
    let mut lines = vec![header];
    let mut warnings = Vec::new();
    for &camera in cameras {
        let mut line = format!("{camera:<6}");
        let mut points = None;
        for &stage in &args.stages {
            let Some(slot) = tally.get(camera, stage) else {
                continue;
            };
            let restarts = slot.restarts;
            if let Some(at) = slot.restart_due {
                let wait = at.saturating_duration_since(now).as_secs_f64();
                line.push_str(&format!(
                    " | {:<21} {restarts:>3}",
                    format!("restart in {wait:.1} s")
                ));
                continue;
            }
            let cpu = cpu_percent.get(&(camera, stage)).copied().unwrap_or(0.0);
            match table.get(&(camera, stage)) {
                Some(s) if s.source == Some(SourceHealth::Offline) => {
                    line.push_str(&format!(" | {:<21} {restarts:>3}", "source OFFLINE"));
                    warnings.push(format!(
                        "camera {camera} {stage}: source offline, {} reopen attempts failed: {}",
                        s.source_retries,
                        s.source_error.as_deref().unwrap_or("?")
                    ));
                }
                Some(s) => {
                    line.push_str(&format!(
                        " | {:>5.1} {:>6.2} {:>6.1}{} {restarts:>3}",
                        s.fps,
                        s.process_us.p50 / 1000.0,
                        cpu,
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
                None => line.push_str(&format!(" | {:<21} {restarts:>3}", "starting")),
            }
            if restarts > 0
                && let Some(exit) = &slot.last_exit
            {
                warnings.push(format!(
                    "camera {camera} {stage}: restarted {restarts} times, last exit {exit}"
                ));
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
    let deployment = deployment(&args)?;
    // A bad key file or version-2 option with --wire 1 stops here, before
    // any process starts.
    deployment.wire.encoder()?;
    validate(&args, &deployment)?;
    let _latency = args.cpu_latency.hold()?;
    if let Some(us) = args.cpu_latency.cpu_latency_us {
        eprintln!("pcs up: CPU wake-up latency held at {us} µs while running");
    }
    let stop = crate::stop_on_signals()?;

    remove_stale_run_dirs(&args.instance);
    let run_dir =
        std::env::temp_dir().join(format!("pcs-{}-{}", args.instance, std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let result = supervise(&args, &deployment, &run_dir, &stop);
    let _ = std::fs::remove_dir_all(&run_dir);
    result
}

/// Run folders of earlier `pcs up`s of this instance whose process is gone
/// (killed with SIGKILL, so it could not clean up).
fn remove_stale_run_dirs(instance: &str) {
    let prefix = format!("pcs-{instance}-");
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.strip_prefix(&prefix)) else {
            continue;
        };
        if pid.parse::<u32>().is_ok() && !std::path::Path::new("/proc").join(pid).exists() {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// Every camera's stage options: acquire reads the camera's source and
/// reconnects (and fails as `--source-fault` says), filter crops as the
/// camera's crop says, publish sends to the camera's endpoint. Simulated
/// cameras count frames from `start_at_ns`, one instant for all.
fn stage_plans(
    args: &UpArgs,
    deployment: &Deployment,
    calibrations: &BTreeMap<u16, PathBuf>,
    start_at_ns: u64,
) -> BTreeMap<u16, StagePlan> {
    let mut plans = BTreeMap::new();
    for c in &deployment.cameras {
        let camera = c.id;
        let mut plan = StagePlan::new(camera, &args.instance, calibrations[&camera].clone());
        c.apply_source(&mut plan.acquire);
        if plan.acquire.source == pcs_acquire::SourceKind::Sim {
            // One scene and one seed for all: each camera process draws the
            // same match.
            plan.acquire.scene = args.scene;
            if let Some(seed) = args.seed {
                plan.acquire.seed = seed;
            }
            // And one clock: frame k of every camera (and of a restarted
            // one) is taken at the same instant of the match, so a client
            // merging them sees one world, as with real cameras.
            plan.acquire.start_at_ns = Some(start_at_ns);
            plan.acquire.empty_field = args.empty_field;
        }
        // A camera that goes away is reported offline and reopened, never
        // a reason for acquire to exit.
        plan.acquire.reconnect = true;
        if let Some(f) = args.source_faults.iter().find(|f| f.camera == camera) {
            plan.acquire.fail_after_frames = Some(f.after_frames);
            plan.acquire.fail_for_ms = Some(f.for_ms);
        }
        plan.filter.crop = c.crop.clone();
        plan.filter.outliers = args.outliers.clone();
        plan.filter.background = c.background.clone();
        plan.publish.interface = deployment.interface;
        plan.publish.ttl = deployment.ttl;
        plan.publish.group = Some(c.endpoint.group);
        plan.publish.port = Some(c.endpoint.port);
        plan.publish.wire = deployment.wire.clone();
        plans.insert(camera, plan);
    }
    plans
}

/// An event's stderr line, if it has one.
fn print_event(event: &Event) {
    if let Some(message) = event.message() {
        eprintln!("pcs up: {message}");
    }
}

fn supervise(
    args: &UpArgs,
    deployment: &Deployment,
    run_dir: &std::path::Path,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let calibrations = calibrations(deployment, run_dir)?;
    let endpoints = deployment.endpoints();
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
        let vision = if args.no_vision {
            None
        } else {
            let mut options = args.vision.clone();
            // Simulated cameras of the paper's match show its field and
            // robots; the humanoid match is SSL Humanoid's, the defaults.
            options.simulated_field |= options.vision_config.is_none()
                && args.scene == pcs_acquire::SceneArg::Match
                && deployment
                    .cameras
                    .iter()
                    .all(|c| matches!(c.source, crate::deployment::Source::Sim { .. }));
            Some(Arc::new(std::sync::Mutex::new(
                options.start(deployment.interface, None)?,
            )))
        };
        let cameras: Vec<u16> = endpoints.iter().map(|e| e.camera_id).collect();
        let poses = if args.foxglove.no_foxglove {
            BTreeMap::new()
        } else {
            crate::foxglove::poses(&calibrations)?
        };
        let foxglove = crate::foxglove::start(
            &args.foxglove,
            &cameras,
            poses,
            vision.is_some(),
            args.display.display_hz,
        )?;
        let sinks = client_cmd::Sinks {
            viewer,
            foxglove,
            saver: None,
            vision,
        };
        let mut config = pcs_client::ClientConfig::new(endpoints.clone());
        config.interface = deployment.interface;
        config.field_id = deployment.wire.field_id;
        config.key = deployment
            .wire
            .key_file
            .as_deref()
            .map(pcs_publish::load_key)
            .transpose()?;
        Some(client_cmd::Running::start_with(config, sinks)?)
    };

    let statuses: Statuses = Arc::default();
    let plans = stage_plans(args, deployment, &calibrations, pcs_metrics::now_ns());
    let cameras: Vec<u16> = plans.keys().copied().collect();
    let mut supervisor = Supervisor::new(&cameras, &args.stages);
    let mut tally = Tally::default();
    let (reaped_tx, reaped) = mpsc::channel::<Reaped>();
    let mut processes = Processes {
        plans: &plans,
        statuses: &statuses,
        reaped: reaped_tx,
        current: (0..supervisor.len()).map(|_| None).collect(),
    };
    for slot in 0..supervisor.len() {
        match processes.start(&mut supervisor, slot) {
            Ok(event) => tally.record(&event),
            Err(e) => {
                processes.stop();
                return Err(e);
            }
        }
    }

    let interactive = std::io::stdout().is_terminal();
    let started = Instant::now();
    let mut last_print = Instant::now();
    let mut failure = None;
    let mut printed_lines = 0usize;
    'supervise: while !stop.load(Ordering::Relaxed) {
        if args
            .seconds
            .is_some_and(|s| started.elapsed().as_secs_f64() >= s)
        {
            break;
        }
        let now = Instant::now();
        let mut wake = (now + POLL).min(last_print + Duration::from_secs(1));
        if let Some(t) = supervisor.next_restart() {
            wake = wake.min(t);
        }
        let mut exits: Vec<Reaped> = reaped
            .recv_timeout(wake.saturating_duration_since(now))
            .into_iter()
            .collect();
        exits.extend(reaped.try_iter());
        // Ctrl-C reaches the children too: a stage that stopped because we
        // are stopping is no failure and is not restarted.
        if stop.load(Ordering::Relaxed) {
            break;
        }
        for exit in exits {
            let report = match processes.reap(&exit) {
                Ok(Some(report)) => report,
                Ok(None) => continue,
                Err(e) => {
                    failure = Some(format!("{e:#}"));
                    break 'supervise;
                }
            };
            let Some(event) = supervisor.on_exit(exit.slot, report) else {
                continue;
            };
            tally.record(&event);
            if let Happened::Fatal { .. } = event.what {
                failure = event.message();
                break 'supervise;
            }
            // Its node, ports and samples in shared memory, now rather than
            // when the next node of the instance happens to be created.
            if let Err(err) = pcs_frame::cleanup::remove_dead_nodes(&args.instance) {
                eprintln!(
                    "pcs up: cleaning up after camera {} {}: {err}",
                    event.camera, event.stage
                );
            }
            print_event(&event);
            printed_lines = 0;
        }
        for slot in supervisor.due_restarts(Instant::now()) {
            match processes.start(&mut supervisor, slot) {
                Ok(event) => {
                    tally.record(&event);
                    print_event(&event);
                    printed_lines = 0;
                }
                Err(e) => {
                    failure = Some(format!("{e:#}"));
                    break 'supervise;
                }
            }
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            let cpu = processes.cpu_percent();
            let lines = status_lines(
                args,
                &cameras,
                &statuses,
                &tally,
                &cpu,
                client.as_ref(),
                last_print,
            );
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
    }
    processes.stop();
    // Stages stopped with SIGKILL (or killed earlier) leave their nodes.
    if let Err(err) = pcs_frame::cleanup::remove_dead_nodes(&args.instance) {
        eprintln!("pcs up: cleaning up the stopped stages: {err}");
    }
    println!("supervisor, whole run:");
    for line in tally.summary_lines() {
        println!("  {line}");
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_folders_of_dead_supervisors_are_removed_and_live_ones_kept() {
        let instance = format!("stale_test_{}", std::process::id());
        let tmp = std::env::temp_dir();
        // A pid above the kernel's limit can belong to no process.
        let dead = tmp.join(format!("pcs-{instance}-4999999"));
        let live = tmp.join(format!("pcs-{instance}-{}", std::process::id()));
        let other = tmp.join(format!("pcs-{instance}x-4999999"));
        for d in [&dead, &live, &other] {
            std::fs::create_dir_all(d).unwrap();
        }
        remove_stale_run_dirs(&instance);
        assert!(!dead.exists() && live.exists() && other.exists());
        for d in [&live, &other] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    #[test]
    fn every_simulated_camera_gets_the_scene_and_seed() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            up: UpArgs,
        }
        let plans = |line: &[&str]| {
            let args = Cli::try_parse_from(std::iter::once("up").chain(line.iter().copied()))
                .unwrap()
                .up;
            let deployment = Deployment::from_command_line(
                &args.cameras,
                &args.endpoints,
                None,
                &args.crop,
                args.interface,
                args.ttl,
                &args.wire,
            )
            .unwrap();
            let calibrations = deployment
                .camera_ids()
                .into_iter()
                .map(|id| (id, PathBuf::from(format!("camera{id}.toml"))))
                .collect();
            stage_plans(&args, &deployment, &calibrations, 77)
        };
        let humanoid = plans(&["--scene", "humanoid-match", "--seed", "9"]);
        assert_eq!(humanoid.len(), 4);
        for plan in humanoid.values() {
            assert_eq!(plan.acquire.scene, pcs_acquire::SceneArg::HumanoidMatch);
            assert_eq!(plan.acquire.seed, 9);
            // One clock for the cameras of one `pcs up`.
            assert_eq!(plan.acquire.start_at_ns, Some(77));
        }
        for plan in plans(&[]).values() {
            assert_eq!(plan.acquire.scene, pcs_acquire::SceneArg::Match);
            assert_eq!(plan.acquire.seed, pcs_sim::SimConfig::DEFAULT_SEED);
        }
        let seed_and_file = ["up", "--config", "field.toml", "--seed", "3"];
        assert!(Cli::try_parse_from(seed_and_file).is_err());
    }
}
