//! The restart policy of `pcs up` as a state machine: one slot per stage
//! of each camera, the generation of its current process, what an exit
//! means (fatal, restart at once, restart after a back-off) and when a
//! restart falls due. Each step returns an [`Event`]; `up.rs` prints them
//! and feeds them to a [`Tally`], which the status table and the
//! end-of-run summary read.
//!
//! What it is not: it starts, reaps and signals no process and reads no
//! clock. The process layer in `up.rs` spawns, reaps and passes in what it
//! saw and when, so every rule here is tested without processes.

use std::collections::BTreeMap;
use std::fmt;
use std::os::unix::process::ExitStatusExt;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

use pcs_frame::Stage;

/// A stage that ran this long before it died counts as healthy: it is
/// restarted at once, and its back-off starts over.
pub const HEALTHY_RUN: Duration = Duration::from_secs(10);
/// The second restart in a row waits this long, each further one twice as
/// long, up to [`BACKOFF_MAX`]: a stage that keeps crashing is not
/// restarted in a tight loop.
pub const BACKOFF_FIRST: Duration = Duration::from_millis(500);
pub const BACKOFF_MAX: Duration = Duration::from_secs(30);
/// A stage exiting with status 0 by itself has most likely seen the Ctrl-C
/// that reaches the whole process group; its restart waits this long so
/// the supervisor's own stop flag wins.
pub const CLEAN_EXIT_GRACE: Duration = Duration::from_millis(300);

/// How a stage process ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StageExit {
    /// It exited by itself with this status (0: cleanly).
    Exited { code: i32 },
    /// A signal ended it (SIGKILL, a crash).
    Signalled { signal: i32, core_dumped: bool },
}

impl From<ExitStatus> for StageExit {
    fn from(status: ExitStatus) -> StageExit {
        match status.signal() {
            Some(signal) => StageExit::Signalled {
                signal,
                core_dumped: status.core_dumped(),
            },
            // A reaped child that no signal ended exited by itself, so it
            // has a code.
            None => StageExit::Exited {
                code: status.code().unwrap_or_default(),
            },
        }
    }
}

impl fmt::Display for StageExit {
    /// As the standard library shows an [`ExitStatus`] (`exit status: 1`,
    /// `signal: 9 (SIGKILL)`): the stderr lines and the docs quote it.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            StageExit::Exited { code } => write!(f, "exit status: {code}"),
            StageExit::Signalled {
                signal,
                core_dumped,
            } => {
                write!(f, "signal: {signal}")?;
                if let Ok(name) = nix::sys::signal::Signal::try_from(signal) {
                    write!(f, " ({})", name.as_str())?;
                }
                if core_dumped {
                    f.write_str(" (core dumped)")?;
                }
                Ok(())
            }
        }
    }
}

/// An exit of a slot's process, as the process layer saw it.
#[derive(Clone, Copy, Debug)]
pub struct ExitReport {
    /// Which of the slot's processes it was ([`Supervisor::generation`]
    /// when it was started).
    pub generation: u64,
    pub exit: StageExit,
    /// Whether it printed a status line.
    pub reported: bool,
    /// When its reaper saw it end.
    pub at: Instant,
}

/// Something the supervisor did or decided, for one slot.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    pub slot: usize,
    pub camera: u16,
    pub stage: Stage,
    pub at: Instant,
    pub what: Happened,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Happened {
    /// The slot's first process started.
    Started { pid: u32 },
    /// Its process ended after a healthy run, or for the first time: it is
    /// restarted as restart number `restart` after `delay` (none, or the
    /// grace after a clean exit).
    Exited {
        exit: StageExit,
        ran: Duration,
        restart: u64,
        delay: Duration,
    },
    /// Its process ended, the `in_a_row`-th time without a healthy run in
    /// between: restart number `restart` waits `delay`.
    BackedOff {
        exit: StageExit,
        ran: Duration,
        restart: u64,
        delay: Duration,
        in_a_row: u32,
    },
    /// Restart number `restart` started, `latency` after the exit.
    Restarted {
        pid: u32,
        restart: u64,
        latency: Duration,
    },
    /// Its first process exited by itself before its first status line: a
    /// configuration error, `pcs up` stops and fails.
    Fatal { exit: StageExit, ran: Duration },
}

impl Event {
    /// The stderr line (after `pcs up: `), or the failure of `pcs up` for
    /// [`Happened::Fatal`]; none for a first start (the table shows it).
    pub fn message(&self) -> Option<String> {
        let (camera, stage) = (self.camera, self.stage);
        let exited =
            |exit: &StageExit, ran: &Duration, restart: &u64, delay: &Duration, why: &str| {
                format!(
                    "camera {camera} {stage} stage exited ({exit}) after {:.1} s{why}; \
                 restart {restart} in {:.1} s",
                    ran.as_secs_f64(),
                    delay.as_secs_f64()
                )
            };
        Some(match &self.what {
            Happened::Started { .. } => return None,
            Happened::Exited {
                exit,
                ran,
                restart,
                delay,
            } => exited(exit, ran, restart, delay, ""),
            Happened::BackedOff {
                exit,
                ran,
                restart,
                delay,
                in_a_row,
            } => exited(
                exit,
                ran,
                restart,
                delay,
                &format!(
                    "; failed {in_a_row} times in a row (each within {} s), backing off",
                    HEALTHY_RUN.as_secs()
                ),
            ),
            Happened::Restarted {
                pid,
                restart,
                latency,
            } => format!(
                "camera {camera} {stage} stage restarted: restart {restart}, pid {pid}, \
                 {:.0} ms after it exited",
                latency.as_secs_f64() * 1e3
            ),
            Happened::Fatal { exit, ran } => format!(
                "camera {camera} {stage} stage could not start: it exited ({exit}) {:.1} s \
                 after starting, before its first status line (its error is above)",
                ran.as_secs_f64()
            ),
        })
    }
}

/// Where a slot is.
#[derive(Clone, Copy, Debug)]
enum Phase {
    NotStarted,
    Running { since: Instant },
    Waiting { exited_at: Instant, due: Instant },
    Failed,
}

/// One stage of one camera, across all the processes it has had.
struct Slot {
    camera: u16,
    stage: Stage,
    /// Processes started so far; the current one's number.
    generation: u64,
    restarts: u64,
    /// Failures without a healthy run in between, the latest included.
    in_a_row: u32,
    phase: Phase,
}

/// The restart policy's state for every slot.
pub struct Supervisor {
    slots: Vec<Slot>,
}

impl Supervisor {
    /// One slot per camera and stage, in start order: camera by camera,
    /// downstream first, so each stage's receiver is there before frames
    /// flow.
    pub fn new(cameras: &[u16], stages: &[Stage]) -> Supervisor {
        let mut order = stages.to_vec();
        order.sort_by(|a, b| b.cmp(a));
        let slots = cameras
            .iter()
            .flat_map(|&camera| order.iter().map(move |&stage| (camera, stage)))
            .map(|(camera, stage)| Slot {
                camera,
                stage,
                generation: 0,
                restarts: 0,
                in_a_row: 0,
                phase: Phase::NotStarted,
            })
            .collect();
        Supervisor { slots }
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// The camera and stage of `slot`.
    pub fn key(&self, slot: usize) -> (u16, Stage) {
        let s = &self.slots[slot];
        (s.camera, s.stage)
    }

    /// The number of `slot`'s current (latest) process.
    pub fn generation(&self, slot: usize) -> u64 {
        self.slots[slot].generation
    }

    /// `slot`'s next process started, as `pid`, at `at`. Only a slot not
    /// yet started or waiting for its restart is started.
    pub fn on_started(&mut self, slot: usize, pid: u32, at: Instant) -> Event {
        let s = &mut self.slots[slot];
        let what = match s.phase {
            Phase::NotStarted => Happened::Started { pid },
            Phase::Waiting { exited_at, .. } => {
                s.restarts += 1;
                Happened::Restarted {
                    pid,
                    restart: s.restarts,
                    latency: at.saturating_duration_since(exited_at),
                }
            }
            Phase::Running { .. } | Phase::Failed => {
                panic!(
                    "camera {} {} started while {:?}",
                    s.camera, s.stage, s.phase
                )
            }
        };
        s.generation += 1;
        s.phase = Phase::Running { since: at };
        self.event(slot, at, what)
    }

    /// `slot`'s process ended. `None` when the report is not about the
    /// running process (an older generation, or an exit already handled).
    pub fn on_exit(&mut self, slot: usize, report: ExitReport) -> Option<Event> {
        let s = &mut self.slots[slot];
        let Phase::Running { since } = s.phase else {
            return None;
        };
        if report.generation != s.generation {
            return None;
        }
        let ran = report.at.saturating_duration_since(since);
        let exit = report.exit;
        // A stage that exits by itself before its first status line on its
        // first start met something it cannot work with (its error is on
        // stderr): restarting would only repeat it. One killed before it
        // reported was not at fault.
        let by_itself = matches!(exit, StageExit::Exited { .. });
        if s.generation == 1 && !report.reported && by_itself {
            s.phase = Phase::Failed;
            return Some(self.event(slot, report.at, Happened::Fatal { exit, ran }));
        }
        s.in_a_row = if ran >= HEALTHY_RUN {
            1
        } else {
            s.in_a_row + 1
        };
        let backoff = match s.in_a_row {
            0 | 1 => Duration::ZERO,
            n => (BACKOFF_FIRST * 2u32.pow((n - 2).min(10))).min(BACKOFF_MAX),
        };
        let delay = if exit == (StageExit::Exited { code: 0 }) {
            backoff.max(CLEAN_EXIT_GRACE)
        } else {
            backoff
        };
        s.phase = Phase::Waiting {
            exited_at: report.at,
            due: report.at + delay,
        };
        let restart = s.restarts + 1;
        let what = if s.in_a_row > 1 {
            Happened::BackedOff {
                exit,
                ran,
                restart,
                delay,
                in_a_row: s.in_a_row,
            }
        } else {
            Happened::Exited {
                exit,
                ran,
                restart,
                delay,
            }
        };
        Some(self.event(slot, report.at, what))
    }

    /// The slots whose restart is due at `now`, in start order.
    pub fn due_restarts(&self, now: Instant) -> Vec<usize> {
        (0..self.slots.len())
            .filter(|&i| matches!(self.slots[i].phase, Phase::Waiting { due, .. } if due <= now))
            .collect()
    }

    /// When the next restart falls due, if one is waiting.
    pub fn next_restart(&self) -> Option<Instant> {
        self.slots
            .iter()
            .filter_map(|s| match s.phase {
                Phase::Waiting { due, .. } => Some(due),
                _ => None,
            })
            .min()
    }

    fn event(&self, slot: usize, at: Instant, what: Happened) -> Event {
        let (camera, stage) = self.key(slot);
        Event {
            slot,
            camera,
            stage,
            at,
            what,
        }
    }
}

/// What the events say about one slot, for the table and the summary.
#[derive(Clone, Debug, PartialEq)]
pub struct SlotTally {
    pub camera: u16,
    pub stage: Stage,
    pub restarts: u64,
    pub last_exit: Option<StageExit>,
    /// When its pending restart falls due.
    pub restart_due: Option<Instant>,
    /// The longest exit → new process time of its restarts.
    pub slowest_restart: Duration,
}

/// The events of a run, added up per slot.
#[derive(Default)]
pub struct Tally {
    slots: BTreeMap<usize, SlotTally>,
}

impl Tally {
    pub fn record(&mut self, event: &Event) {
        let s = self.slots.entry(event.slot).or_insert(SlotTally {
            camera: event.camera,
            stage: event.stage,
            restarts: 0,
            last_exit: None,
            restart_due: None,
            slowest_restart: Duration::ZERO,
        });
        match &event.what {
            Happened::Started { .. } => {}
            Happened::Exited { exit, delay, .. } | Happened::BackedOff { exit, delay, .. } => {
                s.last_exit = Some(*exit);
                s.restart_due = Some(event.at + *delay);
            }
            Happened::Restarted {
                restart, latency, ..
            } => {
                s.restarts = *restart;
                s.restart_due = None;
                s.slowest_restart = s.slowest_restart.max(*latency);
            }
            Happened::Fatal { exit, .. } => s.last_exit = Some(*exit),
        }
    }

    pub fn get(&self, camera: u16, stage: Stage) -> Option<&SlotTally> {
        self.slots
            .values()
            .find(|s| s.camera == camera && s.stage == stage)
    }

    /// The end-of-run summary: each restarted stage, in start order.
    pub fn summary_lines(&self) -> Vec<String> {
        let lines: Vec<String> = self
            .slots
            .values()
            .filter(|s| s.restarts > 0)
            .map(|s| {
                format!(
                    "camera {} {}: {} restarts, last exit {}, slowest restart {:.0} ms after the exit",
                    s.camera,
                    s.stage,
                    s.restarts,
                    s.last_exit.map_or_else(|| "?".to_owned(), |e| e.to_string()),
                    s.slowest_restart.as_secs_f64() * 1e3
                )
            })
            .collect();
        if lines.is_empty() {
            vec!["no stage restarted".to_owned()]
        } else {
            lines
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);
    const KILLED: StageExit = StageExit::Signalled {
        signal: 9,
        core_dumped: false,
    };
    const FAILED: StageExit = StageExit::Exited { code: 1 };
    const CLEAN: StageExit = StageExit::Exited { code: 0 };
    /// No slot due.
    const NONE: [usize; 0] = [];

    /// A supervisor of camera 1's filter alone, started at `t0`, and the
    /// fake clock's start.
    fn one_filter() -> (Supervisor, Instant) {
        let t0 = Instant::now();
        let mut sup = Supervisor::new(&[1], &[Stage::Filter]);
        sup.on_started(0, 100, t0);
        (sup, t0)
    }

    fn report(sup: &Supervisor, exit: StageExit, reported: bool, at: Instant) -> ExitReport {
        ExitReport {
            generation: sup.generation(0),
            exit,
            reported,
            at,
        }
    }

    /// The current process ends with `exit` at `at`; the event says what
    /// follows.
    fn ends(sup: &mut Supervisor, exit: StageExit, reported: bool, at: Instant) -> Happened {
        let r = report(sup, exit, reported, at);
        sup.on_exit(0, r).expect("the running process's exit").what
    }

    fn delay(what: &Happened) -> Duration {
        match what {
            Happened::Exited { delay, .. } | Happened::BackedOff { delay, .. } => *delay,
            other => panic!("not a restart: {other:?}"),
        }
    }

    #[test]
    fn slots_start_camera_by_camera_downstream_first() {
        let sup = Supervisor::new(&[2, 1], &[Stage::Acquire, Stage::Publish, Stage::Filter]);
        let keys: Vec<_> = (0..sup.len()).map(|i| sup.key(i)).collect();
        assert_eq!(
            keys,
            [
                (2, Stage::Publish),
                (2, Stage::Filter),
                (2, Stage::Acquire),
                (1, Stage::Publish),
                (1, Stage::Filter),
                (1, Stage::Acquire),
            ]
        );
    }

    #[test]
    fn a_first_start_that_exits_by_itself_before_reporting_is_fatal() {
        let (mut sup, t0) = one_filter();
        let what = ends(&mut sup, FAILED, false, t0 + S / 10);
        assert_eq!(
            what,
            Happened::Fatal {
                exit: FAILED,
                ran: S / 10
            }
        );
        assert_eq!(sup.due_restarts(t0 + 100 * S), NONE);
        assert_eq!(sup.next_restart(), None);
        // Even a clean exit: the stage gave up before it got going.
        let (mut sup, t0) = one_filter();
        assert!(matches!(
            ends(&mut sup, CLEAN, false, t0 + S),
            Happened::Fatal { .. }
        ));
    }

    #[test]
    fn a_first_start_killed_before_reporting_is_restarted_at_once() {
        let (mut sup, t0) = one_filter();
        let what = ends(&mut sup, KILLED, false, t0 + S / 10);
        assert_eq!(
            what,
            Happened::Exited {
                exit: KILLED,
                ran: S / 10,
                restart: 1,
                delay: Duration::ZERO
            }
        );
        assert_eq!(sup.due_restarts(t0 + S / 10), [0]);
    }

    #[test]
    fn a_stage_that_reported_then_exited_by_itself_is_restarted() {
        let (mut sup, t0) = one_filter();
        let what = ends(&mut sup, FAILED, true, t0 + 20 * S);
        assert_eq!(delay(&what), Duration::ZERO);
    }

    #[test]
    fn a_later_process_failing_before_reporting_is_backed_off_not_fatal() {
        let (mut sup, t0) = one_filter();
        ends(&mut sup, KILLED, true, t0 + S);
        sup.on_started(0, 101, t0 + S);
        let what = ends(&mut sup, FAILED, false, t0 + 2 * S);
        assert_eq!(
            what,
            Happened::BackedOff {
                exit: FAILED,
                ran: S,
                restart: 2,
                delay: BACKOFF_FIRST,
                in_a_row: 2
            }
        );
    }

    #[test]
    fn a_crash_loop_backs_off_to_the_cap_and_starts_over_after_a_healthy_run() {
        let (mut sup, mut now) = one_filter();
        let mut delays = Vec::new();
        for restart in 1..=10u64 {
            now += S;
            let what = ends(&mut sup, KILLED, true, now);
            let d = delay(&what);
            delays.push(d.as_secs_f64());
            // Not before its time, and at its time.
            if d > Duration::ZERO {
                assert_eq!(sup.due_restarts(now + d - Duration::from_millis(1)), NONE);
            }
            assert_eq!(sup.next_restart(), Some(now + d));
            now += d;
            assert_eq!(sup.due_restarts(now), [0]);
            let started = sup.on_started(0, 200 + restart as u32, now);
            assert_eq!(
                started.what,
                Happened::Restarted {
                    pid: 200 + restart as u32,
                    restart,
                    latency: d
                }
            );
            assert_eq!(sup.due_restarts(now), NONE);
        }
        assert_eq!(
            delays,
            [0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 30.0, 30.0, 30.0]
        );
        // A healthy run, then a crash: at once, and the count starts over.
        now += HEALTHY_RUN;
        assert_eq!(
            ends(&mut sup, KILLED, true, now),
            Happened::Exited {
                exit: KILLED,
                ran: HEALTHY_RUN,
                restart: 11,
                delay: Duration::ZERO
            }
        );
        sup.on_started(0, 300, now);
        now += S;
        assert_eq!(delay(&ends(&mut sup, KILLED, true, now)), BACKOFF_FIRST);
    }

    #[test]
    fn a_clean_exit_waits_the_grace_even_after_a_healthy_run() {
        let (mut sup, t0) = one_filter();
        let at = t0 + 20 * S;
        assert_eq!(
            ends(&mut sup, CLEAN, true, at),
            Happened::Exited {
                exit: CLEAN,
                ran: 20 * S,
                restart: 1,
                delay: CLEAN_EXIT_GRACE
            }
        );
        assert_eq!(sup.due_restarts(at), NONE);
        assert_eq!(sup.due_restarts(at + CLEAN_EXIT_GRACE), [0]);
        // Within a crash loop the longer back-off wins.
        sup.on_started(0, 101, at);
        sup.on_exit(0, report(&sup, KILLED, true, at + S));
        sup.on_started(0, 102, at + S + BACKOFF_FIRST);
        let what = ends(&mut sup, CLEAN, true, at + 2 * S);
        assert_eq!(delay(&what), 2 * BACKOFF_FIRST);
    }

    #[test]
    fn an_exit_report_of_an_old_process_or_one_already_handled_is_ignored() {
        let (mut sup, t0) = one_filter();
        let first = report(&sup, KILLED, true, t0 + S);
        assert!(sup.on_exit(0, first).is_some());
        // The same exit again, while waiting to restart.
        assert_eq!(sup.on_exit(0, first), None);
        sup.on_started(0, 101, t0 + S);
        // The first process's exit, after the second one started.
        assert_eq!(sup.on_exit(0, first), None);
        assert_eq!(sup.due_restarts(t0 + 100 * S), NONE);
        let second = report(&sup, KILLED, true, t0 + 2 * S);
        assert_eq!(second.generation, 2);
        assert!(sup.on_exit(0, second).is_some());
    }

    #[test]
    fn slots_are_independent() {
        let t0 = Instant::now();
        let mut sup = Supervisor::new(&[1, 2], &[Stage::Filter]);
        sup.on_started(0, 10, t0);
        sup.on_started(1, 20, t0);
        let r = ExitReport {
            generation: 1,
            exit: KILLED,
            reported: true,
            at: t0 + S,
        };
        let event = sup.on_exit(1, r).unwrap();
        assert_eq!((event.camera, event.stage), (2, Stage::Filter));
        assert_eq!(sup.due_restarts(t0 + S), [1]);
        // Camera 1's filter still runs its first process.
        assert_eq!(
            sup.on_exit(0, r).map(|e| e.what),
            Some(Happened::Exited {
                exit: KILLED,
                ran: S,
                restart: 1,
                delay: Duration::ZERO
            })
        );
    }

    #[test]
    fn events_read_as_the_stderr_lines_the_docs_and_tests_quote() {
        let (mut sup, t0) = one_filter();
        let first = Supervisor::new(&[1], &[Stage::Filter]).on_started(0, 100, t0);
        assert_eq!(first.message(), None);
        let exited = sup
            .on_exit(0, report(&sup, KILLED, true, t0 + 2 * S))
            .unwrap();
        assert_eq!(
            exited.message().unwrap(),
            "camera 1 filter stage exited (signal: 9 (SIGKILL)) after 2.0 s; restart 1 in 0.0 s"
        );
        let restarted = sup.on_started(0, 4242, t0 + 2 * S + Duration::from_millis(12));
        assert_eq!(
            restarted.message().unwrap(),
            "camera 1 filter stage restarted: restart 1, pid 4242, 12 ms after it exited"
        );
        let at = t0 + 3 * S;
        let backed_off = sup.on_exit(0, report(&sup, FAILED, false, at)).unwrap();
        assert_eq!(
            backed_off.message().unwrap(),
            "camera 1 filter stage exited (exit status: 1) after 1.0 s; failed 2 times in a row \
             (each within 10 s), backing off; restart 2 in 0.5 s"
        );
        let (mut sup, t0) = one_filter();
        let fatal = sup
            .on_exit(0, report(&sup, FAILED, false, t0 + S / 5))
            .unwrap();
        assert_eq!(
            fatal.message().unwrap(),
            "camera 1 filter stage could not start: it exited (exit status: 1) 0.2 s after \
             starting, before its first status line (its error is above)"
        );
    }

    #[test]
    fn exits_read_as_the_standard_library_shows_them() {
        // Raw wait statuses: exit code in the second byte, signal in the
        // low seven bits, 0x80 for a core dump.
        let mut raws: Vec<i32> = [0, 1, 2, 101, 255].iter().map(|c| c << 8).collect();
        raws.extend(1..=64);
        raws.push(11 | 0x80);
        for raw in raws {
            let status = ExitStatus::from_raw(raw);
            let exit = StageExit::from(status);
            assert_eq!(exit.to_string(), status.to_string(), "raw status {raw:#x}");
        }
        assert_eq!(
            StageExit::from(ExitStatus::from_raw(9)),
            StageExit::Signalled {
                signal: 9,
                core_dumped: false
            }
        );
        assert_eq!(
            StageExit::from(ExitStatus::from_raw(3 << 8)),
            StageExit::Exited { code: 3 }
        );
    }

    #[test]
    fn the_tally_counts_restarts_and_keeps_the_last_exit_and_slowest_restart() {
        let t0 = Instant::now();
        let mut sup = Supervisor::new(&[1, 2], &[Stage::Filter, Stage::Acquire]);
        let mut tally = Tally::default();
        for slot in 0..sup.len() {
            tally.record(&sup.on_started(slot, slot as u32, t0));
        }
        assert_eq!(tally.summary_lines(), ["no stage restarted"]);
        // Camera 1's acquire (slot 1) killed twice, restarted after 15 and
        // then (backed off) 520 ms.
        let mut now = t0 + S;
        for (exit, latency_ms) in [(KILLED, 15), (FAILED, 520)] {
            let r = ExitReport {
                generation: sup.generation(1),
                exit,
                reported: true,
                at: now,
            };
            let event = sup.on_exit(1, r).unwrap();
            tally.record(&event);
            let due = tally.get(1, Stage::Acquire).unwrap().restart_due;
            assert_eq!(due, Some(now + delay(&event.what)));
            now += Duration::from_millis(latency_ms);
            tally.record(&sup.on_started(1, 7, now));
            now += S;
        }
        let acquire = tally.get(1, Stage::Acquire).unwrap();
        assert_eq!(acquire.restarts, 2);
        assert_eq!(acquire.restart_due, None);
        assert_eq!(acquire.last_exit, Some(FAILED));
        assert_eq!(tally.get(2, Stage::Acquire).unwrap().restarts, 0);
        assert_eq!(
            tally.summary_lines(),
            [
                "camera 1 acquire: 2 restarts, last exit exit status: 1, slowest restart 520 ms \
                 after the exit"
            ]
        );
    }
}
