//! Stage processes as children of this binary: how they are started, how
//! their status lines are read, how their CPU and memory are measured, and
//! how they are stopped. Shared by `pcs up` and `pcs bench`.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pcs_frame::Stage;
use pcs_frame::status::StageStatus;
use pcs_geometry::CropBox;

/// Set in the environment of every stage this binary starts, to the
/// supervisor's pid: the stage then asks the kernel for SIGTERM when the
/// supervisor dies (`PR_SET_PDEATHSIG`), so no stage outlives a killed
/// `pcs up` or `pcs bench`.
pub const SUPERVISOR_ENV: &str = "PCS_SUPERVISOR_PID";

/// Called first by every stage subcommand: with [`SUPERVISOR_ENV`] set,
/// the stage follows its supervisor into death. The parent-death signal is
/// tied to the thread that spawned the child, so supervisors spawn stages
/// from their main thread only.
pub fn follow_supervisor() -> anyhow::Result<()> {
    let Some(value) = std::env::var_os(SUPERVISOR_ENV) else {
        return Ok(());
    };
    let pid: i32 = value
        .to_str()
        .and_then(|v| v.parse().ok())
        .with_context(|| format!("{SUPERVISOR_ENV}={value:?}: not a process id"))?;
    nix::sys::prctl::set_pdeathsig(Signal::SIGTERM)
        .context("asking for SIGTERM when the supervisor dies")?;
    // The supervisor may have died before the request took effect.
    if nix::unistd::getppid() != Pid::from_raw(pid) {
        anyhow::bail!("the supervisor (pid {pid}) is gone; not starting");
    }
    Ok(())
}

/// Everything a stage's command line needs.
pub struct StagePlan {
    pub instance: String,
    pub camera: u16,
    pub calibration: PathBuf,
    pub crop: CropBox,
    pub interface: Ipv4Addr,
    pub ttl: u32,
    pub group: Ipv4Addr,
    pub port: u16,
    /// Extra arguments for acquire (source selection, pacing).
    pub acquire_args: Vec<String>,
}

impl StagePlan {
    pub fn command(&self, stage: Stage) -> anyhow::Result<Command> {
        let exe = std::env::current_exe().context("finding the pcs binary")?;
        // This very binary, even after the file was replaced or removed (a
        // new build, an upgrade mid-match): a restarted stage must still
        // start, and speak the same frame layout as the others.
        let mut cmd = Command::new("/proc/self/exe");
        std::os::unix::process::CommandExt::arg0(&mut cmd, exe);
        cmd.arg(stage.name())
            .arg("--camera")
            .arg(self.camera.to_string())
            .arg("--instance")
            .arg(&self.instance);
        match stage {
            Stage::Acquire => {
                cmd.args(&self.acquire_args);
            }
            Stage::Transform => {
                cmd.arg("--calibration").arg(&self.calibration);
            }
            Stage::Filter => {
                let c = &self.crop;
                // The stage takes a centred box; callers validated that.
                cmd.arg("--crop-length-mm")
                    .arg((c.x_max_mm - c.x_min_mm).to_string())
                    .arg("--crop-width-mm")
                    .arg((c.y_max_mm - c.y_min_mm).to_string())
                    .arg("--floor-mm")
                    .arg(c.floor_mm.to_string());
                if let Some(h) = c.max_height_mm {
                    cmd.arg("--max-height-mm").arg(h.to_string());
                }
            }
            Stage::Publish => {
                cmd.arg("--interface")
                    .arg(self.interface.to_string())
                    .arg("--ttl")
                    .arg(self.ttl.to_string())
                    .arg("--group")
                    .arg(self.group.to_string())
                    .arg("--port")
                    .arg(self.port.to_string());
            }
        }
        cmd.env(SUPERVISOR_ENV, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        Ok(cmd)
    }
}

/// The latest status line of every (camera, stage).
pub type Statuses = Arc<Mutex<BTreeMap<(u16, Stage), StageStatus>>>;

pub struct StageProcess {
    pub camera: u16,
    pub stage: Stage,
    pub child: Child,
}

impl StageProcess {
    /// Starts `stage` of `plan`, its status lines going into `statuses`.
    pub fn spawn(
        plan: &StagePlan,
        stage: Stage,
        statuses: &Statuses,
    ) -> anyhow::Result<StageProcess> {
        let mut child = plan
            .command(stage)?
            .spawn()
            .with_context(|| format!("starting camera {} {stage}", plan.camera))?;
        if let Some(out) = child.stdout.take() {
            let (camera, statuses) = (plan.camera, Arc::clone(statuses));
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines() {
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
        Ok(StageProcess {
            camera: plan.camera,
            stage,
            child,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

/// CPU use of one process over the last few seconds, from /proc/<pid>/stat
/// (clock ticks are 10 ms: one-second windows would jump in 1 % steps).
pub struct CpuMeter {
    samples: std::collections::VecDeque<(u64, Instant)>,
}

/// How far back the live CPU figure looks.
const CPU_WINDOW: Duration = Duration::from_secs(5);

impl CpuMeter {
    pub fn new() -> CpuMeter {
        CpuMeter {
            samples: std::collections::VecDeque::new(),
        }
    }

    /// Takes a sample and returns the CPU % (of one core) over the window.
    pub fn update(&mut self, pid: u32) -> f64 {
        let now = Instant::now();
        if let Some(ticks) = cpu_ticks(pid) {
            self.samples.push_back((ticks, now));
        }
        while self.samples.len() > 2
            && self
                .samples
                .get(1)
                .is_some_and(|(_, at)| now.duration_since(*at) >= CPU_WINDOW)
        {
            self.samples.pop_front();
        }
        match (self.samples.front(), self.samples.back()) {
            (Some((t0, a0)), Some((t1, a1))) if a1 > a0 => {
                t1.saturating_sub(*t0) as f64
                    / clock_ticks_per_s()
                    / a1.duration_since(*a0).as_secs_f64()
                    * 100.0
            }
            _ => 0.0,
        }
    }
}

/// utime + stime of a process, in clock ticks.
pub fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields of the whole line.
    let rest = stat.rsplit_once(')')?.1;
    let mut fields = rest.split_whitespace().skip(11);
    let utime: u64 = fields.next()?.parse().ok()?;
    let stime: u64 = fields.next()?.parse().ok()?;
    Some(utime + stime)
}

pub fn clock_ticks_per_s() -> f64 {
    nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
        .ok()
        .flatten()
        .map(|t| t as f64)
        .unwrap_or(100.0)
}

/// Peak resident memory of a process (VmHWM), in MiB.
pub fn peak_rss_mb(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn signal(child: &Child, sig: Signal) {
    if let Ok(pid) = i32::try_from(child.id()) {
        let _ = kill(Pid::from_raw(pid), sig);
    }
}

/// How long stages get to stop on SIGTERM before they are killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(3);

/// SIGTERM to every (camera, stage, child), then waits for each; SIGKILL to
/// those still there after [`STOP_TIMEOUT`].
pub fn stop_children<'a>(children: impl IntoIterator<Item = (u16, Stage, &'a mut Child)>) {
    let children: Vec<_> = children.into_iter().collect();
    for (_, _, child) in &children {
        signal(child, Signal::SIGTERM);
    }
    let deadline = Instant::now() + STOP_TIMEOUT;
    for (camera, stage, child) in children {
        loop {
            match child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    eprintln!("pcs: camera {camera} {stage} did not stop; killing it");
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
            }
        }
    }
}

/// Asks every child to stop, waits for them, kills what does not stop.
pub fn stop_all(children: &mut [StageProcess]) {
    stop_children(
        children
            .iter_mut()
            .map(|p| (p.camera, p.stage, &mut p.child)),
    );
}
