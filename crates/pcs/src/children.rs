//! Stage processes as children of this binary: how they are started, how
//! their status lines are read, how their CPU and memory are measured, and
//! how they are stopped. Shared by `pcs up` and `pcs bench`.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pcs_acquire::AcquireArgs;
use pcs_filter::FilterArgs;
use pcs_frame::Stage;
use pcs_frame::status::StageStatus;
use pcs_publish::PublishArgs;
use pcs_transform::TransformArgs;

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

/// The options of every stage of one camera; each stage's command line is
/// written by its own crate (`to_args`, beside its clap options).
#[derive(Debug)]
pub struct StagePlan {
    pub camera: u16,
    pub acquire: AcquireArgs,
    pub transform: TransformArgs,
    pub filter: FilterArgs,
    pub publish: PublishArgs,
}

impl StagePlan {
    /// Every stage of `camera` in `instance` with its default options; the
    /// transform reads `calibration`.
    pub fn new(camera: u16, instance: &str, calibration: PathBuf) -> StagePlan {
        StagePlan {
            camera,
            acquire: AcquireArgs::new(camera, instance),
            transform: TransformArgs::new(camera, instance, calibration),
            filter: FilterArgs::new(camera, instance),
            publish: PublishArgs::new(camera, instance),
        }
    }

    /// `stage`'s arguments after its subcommand.
    pub fn args(&self, stage: Stage) -> Vec<OsString> {
        match stage {
            Stage::Acquire => self.acquire.to_args(),
            Stage::Transform => self.transform.to_args(),
            Stage::Filter => self.filter.to_args(),
            Stage::Publish => self.publish.to_args(),
        }
    }

    pub fn command(&self, stage: Stage) -> anyhow::Result<Command> {
        let exe = std::env::current_exe().context("finding the pcs binary")?;
        // This very binary, even after the file was replaced or removed (a
        // new build, an upgrade mid-match): a restarted stage must still
        // start, and speak the same frame layout as the others.
        let mut cmd = Command::new("/proc/self/exe");
        std::os::unix::process::CommandExt::arg0(&mut cmd, exe);
        cmd.arg(stage.name())
            .args(self.args(stage))
            .env(SUPERVISOR_ENV, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        Ok(cmd)
    }
}

/// The latest status line of every (camera, stage).
pub type Statuses = Arc<Mutex<BTreeMap<(u16, Stage), StageStatus>>>;

/// A stage process this binary started, its status lines being read.
pub struct StageProcess {
    pub camera: u16,
    pub stage: Stage,
    pub child: Child,
    /// Set by the status reader at the process's first status line.
    reported: Arc<AtomicBool>,
}

impl StageProcess {
    /// Starts `stage` of `plan` and the thread that reads its status lines
    /// into `statuses`: the one way `pcs up` and `pcs bench` start a stage.
    /// Call it from the main thread only (see [`follow_supervisor`]).
    pub fn spawn(
        plan: &StagePlan,
        stage: Stage,
        statuses: &Statuses,
    ) -> anyhow::Result<StageProcess> {
        let camera = plan.camera;
        let mut child = plan
            .command(stage)?
            .spawn()
            .with_context(|| format!("starting camera {camera} {stage}"))?;
        let reported = Arc::new(AtomicBool::new(false));
        if let Some(out) = child.stdout.take() {
            let (statuses, reported) = (Arc::clone(statuses), Arc::clone(&reported));
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    if let Some(status) = StageStatus::parse(&line) {
                        reported.store(true, Ordering::Relaxed);
                        statuses
                            .lock()
                            .expect("status lock")
                            .insert((camera, stage), status);
                    }
                }
            });
        }
        Ok(StageProcess {
            camera,
            stage,
            child,
            reported,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it has printed a status line.
    pub fn has_reported(&self) -> bool {
        self.reported.load(Ordering::Relaxed)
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

/// SIGTERM to every process, then waits for each; SIGKILL to those still
/// there after [`STOP_TIMEOUT`].
pub fn stop_children<'a>(processes: impl IntoIterator<Item = &'a mut StageProcess>) {
    let processes: Vec<_> = processes.into_iter().collect();
    for p in &processes {
        signal(&p.child, Signal::SIGTERM);
    }
    let deadline = Instant::now() + STOP_TIMEOUT;
    for p in processes {
        loop {
            match p.child.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    eprintln!(
                        "pcs: camera {} {} did not stop; killing it",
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

#[cfg(test)]
mod tests {
    use std::net::Ipv4Addr;

    use clap::Parser;

    use super::*;
    use crate::{Cli, Command as Subcommand};

    #[test]
    fn each_stage_is_started_with_exactly_the_plans_options() {
        let mut plan = StagePlan::new(3, "t_plan", PathBuf::from("/tmp/camera3.toml"));
        plan.acquire.reconnect = true;
        plan.acquire.fail_after_frames = Some(90);
        plan.acquire.fail_for_ms = Some(2000);
        plan.filter.crop.crop_length_mm = 4000.0;
        plan.filter.crop.max_height_mm = Some(1500.0);
        plan.publish.group = Some(Ipv4Addr::new(239, 255, 9, 3));
        plan.publish.port = Some(40003);
        plan.publish.ttl = 0;
        for stage in Stage::ALL {
            let command = plan.command(stage).unwrap();
            assert_eq!(command.get_program(), "/proc/self/exe");
            assert!(
                command
                    .get_envs()
                    .any(|(k, v)| k == SUPERVISOR_ENV && v.is_some()),
                "{stage} knows its supervisor"
            );
            let argv = std::iter::once(OsString::from("pcs"))
                .chain(command.get_args().map(OsString::from));
            let cli = Cli::try_parse_from(argv)
                .unwrap_or_else(|e| panic!("{stage}'s command line does not parse: {e}"));
            match (stage, cli.command) {
                (Stage::Acquire, Subcommand::Acquire(a)) => assert_eq!(a, plan.acquire),
                (Stage::Transform, Subcommand::Transform(t)) => assert_eq!(t, plan.transform),
                (Stage::Filter, Subcommand::Filter(f)) => assert_eq!(f, plan.filter),
                (Stage::Publish, Subcommand::Publish(p)) => assert_eq!(p, plan.publish),
                (stage, _) => panic!("{stage}'s command line starts another subcommand"),
            }
        }
    }
}
