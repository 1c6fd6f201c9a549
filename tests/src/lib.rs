//! Support for pcs's end-to-end tests: finding the `pcs` binary, running it
//! as a child, isolating runs from each other, and the in-process reference
//! that received clouds are compared with.
//!
//! What it is not: tests of one crate live in that crate; this crate is for
//! what crosses processes and sockets.

#[cfg(test)]
mod architecture;
#[cfg(test)]
mod documented_numbers;
pub mod fakenect;

use std::net::Ipv4Addr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pcs_client::CameraEndpoint;
use pcs_frame::{DepthFrame, FieldCloud};
use pcs_geometry::{CropBox, DepthRange};
use pcs_wire::WirePoint;

/// The `pcs` binary of this build (cargo builds it for the `pcs` package's
/// own integration tests, which `cargo test --workspace` always includes).
pub fn pcs_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("PCS_BIN") {
        return PathBuf::from(p);
    }
    // target/<profile>/deps/<test-exe> → target/<profile>/pcs
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target directory");
    let bin = dir.join("pcs");
    if !bin.exists() {
        let status = Command::new(env!("CARGO"))
            .args(["build", "-p", "pcs"])
            .status()
            .expect("running cargo build -p pcs");
        assert!(status.success(), "cargo build -p pcs failed");
    }
    bin
}

/// The real captures of other projects (`../shared/data` beside the
/// project), or `None` after saying loudly that the test skips.
pub fn shared_data_dir() -> Option<PathBuf> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!(
            "SKIPPED: ../shared/data not found (looked in {}); real-data test did not run",
            dir.display()
        );
        None
    }
}

/// `pcs` arguments from string slices.
pub fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// A fresh, empty directory under the system's temporary directory, named
/// for this test process and `tag`.
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pcs_{}_{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// The path of the simulator's calibration file of `camera`.
pub fn sim_calibration(camera: u16) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../crates/sim/calibration/camera{camera}.toml"))
        .to_string_lossy()
        .into_owned()
}

/// A shared-memory instance name no other test or run uses.
pub fn unique_instance(tag: &str) -> String {
    format!("t{}_{tag}", std::process::id())
}

/// Test endpoints away from the defaults, so a developer's `pcs up` and
/// parallel tests do not cross: group 239.255.<block>.<id>, port
/// 40000 + block·16 + id.
pub fn test_endpoints(block: u8, cameras: &[u16]) -> Vec<CameraEndpoint> {
    cameras
        .iter()
        .map(|&id| CameraEndpoint {
            camera_id: id,
            group: Ipv4Addr::new(239, 255, block, id as u8),
            port: 40000 + u16::from(block) * 16 + id,
        })
        .collect()
}

/// `pcs up --no-client --instance INSTANCE` for the cameras of `endpoints`:
/// the tests bring their own client.
pub fn up_args(instance: &str, endpoints: &[CameraEndpoint]) -> Vec<String> {
    let mut args = vec![
        "up".to_string(),
        "--no-client".into(),
        "--instance".into(),
        instance.into(),
    ];
    args.extend(endpoint_args(endpoints));
    args
}

pub fn endpoint_args(endpoints: &[CameraEndpoint]) -> Vec<String> {
    let mut args = vec![
        "--cameras".to_string(),
        endpoints
            .iter()
            .map(|e| e.camera_id.to_string())
            .collect::<Vec<_>>()
            .join(","),
    ];
    for e in endpoints {
        args.push("--endpoint".into());
        args.push(format!("{}={}:{}", e.camera_id, e.group, e.port));
    }
    args
}

/// A `pcs` child process, stopped with SIGTERM (then SIGKILL) when dropped.
pub struct PcsProcess {
    pub child: Child,
}

impl PcsProcess {
    pub fn spawn(args: &[String]) -> PcsProcess {
        Self::spawn_with_stderr(args, Stdio::inherit())
    }

    pub fn spawn_with_stderr(args: &[String], stderr: Stdio) -> PcsProcess {
        let child = Command::new(pcs_bin())
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("starting pcs");
        PcsProcess { child }
    }

    pub fn signal(&self, sig: Signal) {
        let _ = kill(Pid::from_raw(self.child.id() as i32), sig);
    }

    /// SIGTERM, then waits up to `timeout` for the exit status.
    pub fn terminate(&mut self, timeout: Duration) -> Option<ExitStatus> {
        self.signal(Signal::SIGTERM);
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for PcsProcess {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            self.signal(Signal::SIGTERM);
            std::thread::sleep(Duration::from_millis(500));
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Resources of the instance that outlive its processes: files in
/// /dev/shm and iceoryx2's node and service records under the user's
/// iceoryx2 root folder
/// (including the nodes' folders of details and tags), all named by the
/// instance prefix. The instance's global management
/// segment (a node counter iceoryx2 keeps for the life of the domain) is not
/// stale and is left out.
pub fn stale_resources(instance: &str) -> Vec<String> {
    let prefix = pcs_frame::channel::instance_prefix(instance);
    let root = pcs_frame::channel::user_root_path();
    let mut out = Vec::new();
    let node_dirs = std::fs::read_dir(format!("{root}nodes"))
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| e.path().to_string_lossy().into_owned());
    let dirs = [
        "/dev/shm".to_owned(),
        format!("{root}nodes"),
        format!("{root}services"),
    ]
    .into_iter()
    .chain(node_dirs);
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&prefix) && !name.ends_with(".global_mgmt") {
                use std::os::unix::fs::PermissionsExt;
                // Size and mode tell a finished resource from one whose
                // creator died half-way.
                let what = e.metadata().map_or_else(
                    |_| String::new(),
                    |m| {
                        format!(
                            " ({} B, mode {:o})",
                            m.len(),
                            m.permissions().mode() & 0o7777
                        )
                    },
                );
                out.push(format!("{dir}/{name}{what}"));
            }
        }
    }
    out
}

/// Removes the instance's global management segment once a test is done
/// with the instance (no process of it may still run).
/// Stops `process` with SIGTERM and checks it exits cleanly and leaves no
/// iceoryx2 resources of `instance` behind.
pub fn stop_cleanly(process: &mut PcsProcess, instance: &str) {
    let status = process
        .terminate(Duration::from_secs(15))
        .expect("pcs stops on SIGTERM");
    assert!(status.success(), "pcs exited with {status}");
    std::thread::sleep(Duration::from_millis(300));
    let left = stale_resources(instance);
    assert!(
        left.is_empty(),
        "stale resources after pcs stopped: {left:?}"
    );
}

pub fn remove_instance_domain(instance: &str) {
    let prefix = pcs_frame::channel::instance_prefix(instance);
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&prefix) && name.ends_with(".global_mgmt") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// What the pipeline sends for simulated camera `camera`'s frame `seq`,
/// computed in-process by the same transform, filter and packing code the
/// stages run, from the camera's calibration file as the stage reads it.
pub fn reference_points(camera: u16, seq: u64, crop: &CropBox) -> Vec<WirePoint> {
    reference_points_in(&pcs_sim::SimConfig::DEFAULT, camera, seq, crop)
}

/// [`reference_points`] of a simulated camera showing another scene.
pub fn reference_points_in(
    config: &pcs_sim::SimConfig,
    camera: u16,
    seq: u64,
    crop: &CropBox,
) -> Vec<WirePoint> {
    reference_points_filtered(config, camera, seq, &mut default_filter(crop))
}

/// [`reference_points_in`] through the filter `filter` (a background, other
/// rules): the camera's frame `seq` rendered, then [`reference_points_of`].
pub fn reference_points_filtered(
    config: &pcs_sim::SimConfig,
    camera: u16,
    seq: u64,
    filter: &mut pcs_filter::Filter,
) -> Vec<WirePoint> {
    let mut sim = pcs_acquire::simulated_camera_with(camera, config).expect("simulated camera");
    let calibration = pcs_geometry::CalibrationFile::parse(
        &pcs_acquire::simulated_calibration(camera)
            .expect("calibration")
            .to_toml(),
    )
    .expect("valid calibration");
    let intrinsics = calibration.intrinsics;
    let mut frame: Box<DepthFrame> = DepthFrame::boxed_zeroed();
    frame.header.width = intrinsics.width as u16;
    frame.header.height = intrinsics.height as u16;
    let (depth, colour) = frame.pixels_mut();
    sim.render(seq, depth, colour);
    reference_points_of(&frame, &calibration, filter)
}

/// What the pipeline sends for a depth frame of a camera with calibration
/// `calibration` through the filter `filter`: the same transform, filter
/// and packing code the stages run, in-process.
/// [`default_filter`] is what the filter stage keeps by default.
pub fn reference_points_of(
    frame: &DepthFrame,
    calibration: &pcs_geometry::CalibrationFile,
    filter: &mut pcs_filter::Filter,
) -> Vec<WirePoint> {
    let pose = calibration.pose().expect("valid pose");
    let deprojector =
        pcs_transform::Deprojector::new(&calibration.intrinsics, &pose, DepthRange::default());
    let mut field = FieldCloud::boxed_zeroed();
    let (depth, colour) = frame.pixels();
    deprojector.deproject(depth, colour, &mut field);
    let mut kept = FieldCloud::boxed_zeroed();
    filter.apply(&field, calibration.intrinsics.width as usize, &mut kept);
    let mut points = Vec::new();
    pcs_publish::pack_points(&kept, &mut points);
    points
}

/// What the filter stage keeps by default: the crop, without outliers.
pub fn default_filter(crop: &CropBox) -> pcs_filter::Filter {
    pcs_filter::Filter::new(*crop, Some(pcs_filter::OutlierRule::default()))
}

/// Collects frames of `cameras` from `client` until each camera has
/// `per_camera` (each sequence number once), or `timeout` passes.
pub fn collect_frames(
    client: &pcs_client::Client,
    cameras: &[u16],
    per_camera: usize,
    timeout: Duration,
) -> std::collections::BTreeMap<u16, Vec<pcs_client::CameraFrame>> {
    let mut frames: std::collections::BTreeMap<u16, Vec<pcs_client::CameraFrame>> =
        std::collections::BTreeMap::new();
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline
        && !(frames.len() == cameras.len() && frames.values().all(|f| f.len() >= per_camera))
    {
        if let Some(merged) = client.recv_timeout(Duration::from_millis(100)) {
            for f in merged.frames {
                let list = frames.entry(f.camera_id).or_default();
                if list.len() < per_camera && list.last().is_none_or(|l| l.frame_seq != f.frame_seq)
                {
                    list.push(f);
                }
            }
        }
    }
    frames
}

/// Asserts that a received frame holds exactly `expected` (the in-process
/// pipeline's points of its sequence number): the same count, each point
/// within 1 mm (the stage processes round as the in-process code does) and
/// of the same colour. `context` is added to the messages (say, the seed).
pub fn assert_points_match(frame: &pcs_client::CameraFrame, expected: &[WirePoint], context: &str) {
    let camera = frame.camera_id;
    assert_eq!(
        frame.points.len(),
        expected.len(),
        "camera {camera} frame {}{context}: point count differs from the in-process pipeline",
        frame.frame_seq
    );
    for (i, (p, e)) in frame.points.iter().zip(expected).enumerate() {
        let d = (p.x_mm - e.x_mm)
            .abs()
            .max((p.y_mm - e.y_mm).abs())
            .max((p.z_mm - e.z_mm).abs());
        assert!(d <= 1, "camera {camera} point {i}{context}: {p:?} vs {e:?}");
        assert_eq!(
            p.rgb555, e.rgb555,
            "camera {camera} point {i}{context}: colour"
        );
    }
}

/// An independent check of the same frame: every pixel deprojected in f64
/// with nalgebra, kept by `CropBox::contains` and the default outlier rule
/// (a pixel neighbour within its radius). Counts may differ from the
/// stages' f32 and whole-millimetre arithmetic only for points within
/// rounding of a boundary.
pub fn independent_points(camera: u16, seq: u64, crop: &CropBox) -> Vec<([f64; 3], [u8; 3])> {
    let mut sim = pcs_acquire::simulated_camera(camera).expect("simulated camera");
    let intr = sim.intrinsics();
    let pose = sim.pose();
    let mut depth = vec![0u16; intr.pixels()];
    let mut colour = vec![pcs_geometry::Rgb8::default(); intr.pixels()];
    sim.render(seq, &mut depth, &mut colour);
    let range = DepthRange::default();
    let (w, h) = (intr.width as usize, intr.height as usize);
    let field: Vec<Option<nalgebra::Point3<f64>>> = (0..w * h)
        .map(|i| {
            let (u, v) = (i % w, i / w);
            let d = depth[i];
            if d < range.min_mm || d > range.max_mm {
                return None;
            }
            let z = f64::from(d);
            let p_cam = nalgebra::Point3::new(
                (u as f64 - intr.cx) * z / intr.fx,
                (v as f64 - intr.cy) * z / intr.fy,
                z,
            );
            Some(pose.field_from_camera * p_cam)
        })
        .collect();
    let rule = pcs_filter::OutlierRule::default();
    let supported = |i: usize, p: &nalgebra::Point3<f64>| {
        let (u, v) = ((i % w) as i64, (i / w) as i64);
        let near = (-1..=1)
            .flat_map(|dv| (-1..=1).map(move |du| (u + du, v + dv)))
            .filter(|&(uu, vv)| {
                (uu, vv) != (u, v) && uu >= 0 && vv >= 0 && uu < w as i64 && vv < h as i64
            })
            .filter_map(|(uu, vv)| field[vv as usize * w + uu as usize])
            .filter(|q| (q - p).norm() <= f64::from(rule.radius_mm))
            .count();
        near >= usize::from(rule.min_neighbours)
    };
    let mut out = Vec::new();
    for (i, p) in field.iter().enumerate() {
        let Some(p) = p else { continue };
        if crop.contains(p.x as f32, p.y as f32, p.z as f32) && supported(i, p) {
            let c = colour[i];
            out.push(([p.x, p.y, p.z], [c.r, c.g, c.b]));
        }
    }
    out
}

/// One stage process started directly, its status lines collected.
pub struct StageChild {
    pub process: PcsProcess,
    pub statuses: std::sync::Arc<std::sync::Mutex<Vec<pcs_frame::status::StageStatus>>>,
}

impl StageChild {
    pub fn spawn(args: &[String]) -> StageChild {
        use std::io::BufRead;
        let mut child = Command::new(pcs_bin())
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("starting a pcs stage");
        let stdout = child.stdout.take().expect("piped stdout");
        let statuses = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = std::sync::Arc::clone(&statuses);
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(s) = pcs_frame::status::StageStatus::parse(&line) {
                    sink.lock().expect("status lock").push(s);
                }
            }
        });
        StageChild {
            process: PcsProcess { child },
            statuses,
        }
    }

    pub fn last(&self) -> Option<pcs_frame::status::StageStatus> {
        self.statuses.lock().expect("status lock").last().cloned()
    }

    /// Waits until a status line satisfies `pred`, returning it.
    pub fn wait_for(
        &self,
        timeout: Duration,
        pred: impl Fn(&pcs_frame::status::StageStatus) -> bool,
    ) -> Option<pcs_frame::status::StageStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self
                .statuses
                .lock()
                .expect("status lock")
                .iter()
                .rev()
                .find(|s| pred(s))
            {
                return Some(s.clone());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

/// The stages after acquire of one camera (transform, filter, publish),
/// each started directly as its own process: a test then starts the acquire
/// it is about and receives what publish sends.
pub struct StagesAfterAcquire {
    pub transform: StageChild,
    pub filter: StageChild,
    pub publish: StageChild,
}

impl StagesAfterAcquire {
    /// Starts them for `camera` of `instance`: transform with `calibration`
    /// (a file's path), publish to `endpoint` through loopback. Returns once
    /// they have had time to open their services, so acquire's first frames
    /// are taken.
    pub fn spawn(
        instance: &str,
        camera: u16,
        endpoint: &CameraEndpoint,
        calibration: &str,
    ) -> StagesAfterAcquire {
        let camera = camera.to_string();
        let stage = |list: &[&str]| {
            let mut a = args(list);
            a.extend(args(&["--camera", &camera, "--instance", instance]));
            StageChild::spawn(&a)
        };
        let (group, port) = (endpoint.group.to_string(), endpoint.port.to_string());
        let publish = stage(&[
            "publish",
            "--group",
            &group,
            "--port",
            &port,
            "--interface",
            "127.0.0.1",
        ]);
        let filter = stage(&["filter"]);
        let transform = stage(&["transform", "--calibration", calibration]);
        std::thread::sleep(Duration::from_millis(800));
        StagesAfterAcquire {
            transform,
            filter,
            publish,
        }
    }

    /// Stops the three with SIGTERM and asserts that each exits cleanly.
    pub fn stop(self) {
        for (name, mut s) in [
            ("transform", self.transform),
            ("filter", self.filter),
            ("publish", self.publish),
        ] {
            let status = s
                .process
                .terminate(Duration::from_secs(10))
                .unwrap_or_else(|| panic!("{name} did not stop in 10 s"));
            assert!(status.success(), "{name} exited with {status}");
        }
    }
}

/// A pcs process whose stdout and stderr lines are collected as they come
/// (stderr is also echoed, so a failing test shows what pcs said).
pub struct Watched {
    pub process: PcsProcess,
    stdout: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
    stderr: std::sync::Arc<std::sync::Mutex<Vec<(Instant, String)>>>,
}

impl Watched {
    /// `pcs <args>`.
    pub fn spawn(args: &[String]) -> Watched {
        let mut cmd = Command::new(pcs_bin());
        cmd.args(args);
        Self::spawn_command(cmd)
    }

    /// Any command (e.g. `ip netns exec NS pcs …`), its output watched.
    pub fn spawn_command(mut cmd: Command) -> Watched {
        use std::io::BufRead;
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starting pcs");
        let stdout = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let stderr = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (out, sink) = (child.stdout.take().expect("piped"), stdout.clone());
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                sink.lock().expect("lines lock").push(line);
            }
        });
        let (err, sink) = (child.stderr.take().expect("piped"), stderr.clone());
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(err).lines() {
                let Ok(line) = line else { break };
                eprintln!("  | {line}");
                sink.lock()
                    .expect("lines lock")
                    .push((Instant::now(), line));
            }
        });
        Watched {
            process: PcsProcess { child },
            stdout,
            stderr,
        }
    }

    pub fn stdout_lines(&self) -> Vec<String> {
        self.stdout.lock().expect("lines lock").clone()
    }

    /// Stderr lines with the time each was read.
    pub fn stderr_lines(&self) -> Vec<(Instant, String)> {
        self.stderr.lock().expect("lines lock").clone()
    }

    /// Waits until the `nth` (0-based) stderr line satisfying `pred` has come.
    pub fn wait_stderr(
        &self,
        timeout: Duration,
        nth: usize,
        pred: impl Fn(&str) -> bool,
    ) -> Option<(Instant, String)> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(l) = self
                .stderr_lines()
                .into_iter()
                .filter(|(_, l)| pred(l))
                .nth(nth)
            {
                return Some(l);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the process to exit by itself.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.process.child.try_wait() {
                // Let the reader threads take the last lines.
                std::thread::sleep(Duration::from_millis(200));
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

/// (pid, command line) of the live (not zombie) children of `parent`.
pub fn child_processes(parent: u32) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for entry in dir.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        // After the parenthesised name: state, then the parent pid.
        let mut fields = stat
            .rsplit_once(')')
            .map(|(_, rest)| rest.split_whitespace())
            .into_iter()
            .flatten();
        let state = fields.next();
        let ppid = fields.next().and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(parent) && state != Some("Z") {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
                .unwrap_or_default();
            out.push((pid, cmd));
        }
    }
    out
}

/// Whether `pid` is a live (not zombie) process.
pub fn process_alive(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit_once(')')
                .and_then(|(_, r)| r.split_whitespace().next().map(|st| st != "Z"))
        })
        .unwrap_or(false)
}

/// Resident memory of a process now (VmRSS), in MiB.
pub fn rss_mb(pid: i32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Waits for a process to exit by itself.
pub fn wait_exit(p: &mut PcsProcess, timeout: Duration, what: &str) -> ExitStatus {
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(Some(s)) = p.child.try_wait() {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "{what} did not finish in {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `pcs record --camera 1 --frames FRAMES --out OUT EXTRA…` of camera 1's
/// acquire (`pcs acquire SOURCE_ARGS…`, the simulator when empty) on a
/// fresh instance; the recording must end by itself, cleanly.
pub fn record(tag: &str, out: &Path, frames: u64, source_args: &[&str], extra: &[&str]) {
    let instance = unique_instance(tag);
    let strings = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let out_s = out.to_string_lossy().into_owned();
    let frames_s = frames.to_string();
    let mut rec_args = strings(&[
        "record",
        "--camera",
        "1",
        "--out",
        &out_s,
        "--frames",
        &frames_s,
        "--instance",
        &instance,
    ]);
    rec_args.extend(strings(extra));
    let mut rec = PcsProcess::spawn(&rec_args);
    // The tap's receiver must exist before the first frame is sent.
    std::thread::sleep(Duration::from_millis(800));
    let mut acq_args = strings(&["acquire", "--camera", "1", "--instance", &instance]);
    acq_args.extend(strings(source_args));
    let mut acquire = PcsProcess::spawn(&acq_args);
    let status = wait_exit(&mut rec, Duration::from_secs(60), "pcs record");
    assert!(status.success(), "pcs record exited with {status}");
    let _ = acquire.terminate(Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(200));
    assert!(stale_resources(&instance).is_empty());
    remove_instance_domain(&instance);
}
