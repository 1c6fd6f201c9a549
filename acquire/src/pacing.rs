//! The three things acquire's loop decides besides reading a frame, each a
//! small state machine that takes the time as an argument so it is tested
//! without a clock, a source or shared memory:
//! - [`Pacer`]: when the next frame is due at a fixed rate, and how many
//!   frames to skip after falling behind;
//! - [`FlowControl`]: with `--fps 0`, whether publish has caught up enough
//!   to send the next frame;
//! - [`SourceMonitor`]: whether the source delivers, and when to reopen it
//!   while it does not (`--reconnect`).

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use pcs_frame::status::{SourceHealth, StageStatus};

/// Where in the frame interval camera `id` takes its frames: the
/// simulator's shutter phase ([`pcs_sim::shutter_phase`], spread by the
/// golden ratio), so a simulated frame shows the instant it is taken at.
pub fn camera_phase(id: u16, interval: Duration) -> Duration {
    interval.mul_f64(pcs_sim::shutter_phase(id))
}

/// Frames at a fixed interval from a start, offset by the camera's phase.
#[derive(Debug)]
pub struct Pacer {
    interval: Duration,
    start: Instant,
    /// When the next frame is due, from `start`.
    due: Duration,
}

/// What to do for the next frame.
#[derive(Debug, PartialEq, Eq)]
pub struct Slot {
    /// Sleep this long first.
    pub wait: Duration,
    /// Frames that were due while the stage could not run, skipped to get
    /// back to fresh ones.
    pub skipped: u64,
}

impl Pacer {
    /// Paced cameras start at different points of the frame interval, as
    /// free-running cameras do: four simulated cameras in lock-step would
    /// all hit the two cores at the same instant, a load no real field has.
    pub fn new(interval: Duration, camera: u16, start: Instant) -> Pacer {
        let phase = camera_phase(camera, interval);
        Pacer {
            interval,
            start,
            due: phase,
        }
    }

    /// After an outage of the source: the frames that fell due while it was
    /// away, which the scene's clock (the frame index) passes over, as the
    /// world went on; pacing goes on from `now` without a burst. A simulated
    /// camera that came back shows the same instant as the others.
    pub fn resume(&mut self, now: Instant) -> u64 {
        let elapsed = now.saturating_duration_since(self.start);
        if elapsed <= self.due {
            return 0;
        }
        let missed = ((elapsed - self.due).as_secs_f64() / self.interval.as_secs_f64()) as u64;
        self.due += self.interval * missed as u32;
        missed
    }

    /// The next frame's slot, seen at `now`.
    pub fn next(&mut self, now: Instant) -> Slot {
        let elapsed = now.saturating_duration_since(self.start);
        let mut slot = Slot {
            wait: Duration::ZERO,
            skipped: 0,
        };
        if elapsed < self.due {
            slot.wait = self.due - elapsed;
        } else if elapsed > self.due + self.interval {
            // Fell behind (the machine was busy or the process stopped):
            // skip ahead to fresh frames rather than burst a backlog.
            let behind = ((elapsed - self.due).as_secs_f64() / self.interval.as_secs_f64()) as u64;
            slot.skipped = behind;
            self.due += self.interval * behind as u32;
        }
        self.due += self.interval;
        slot
    }
}

/// With `--fps 0`: frames sent but not yet reported by `publish`.
pub const FLOW_CONTROL_IN_FLIGHT: u64 = 2;

/// With `--fps 0`, how long to wait for `publish` before sending anyway
/// (it may not run at all, e.g. `pcs up --stages acquire`).
pub const FLOW_CONTROL_PATIENCE: Duration = Duration::from_millis(500);

/// How many sent frames flow control remembers to match publish's reports.
const FLOW_CONTROL_MEMORY: usize = 64;

/// `--fps 0`: the ceiling is measured by sending a frame as soon as publish
/// has sent all but [`FLOW_CONTROL_IN_FLIGHT`] of the earlier ones, without
/// flooding the hops (which would only measure drops).
#[derive(Debug, Default)]
pub struct FlowControl {
    /// (seq, index) of recently sent frames: a replay's seqs are the
    /// recorded ones, not the index.
    in_flight: VecDeque<(u64, u64)>,
    /// Index of the newest frame publish reported.
    last_published: Option<u64>,
}

impl FlowControl {
    pub fn sent(&mut self, seq: u64, index: u64) {
        self.in_flight.push_back((seq, index));
        if self.in_flight.len() > FLOW_CONTROL_MEMORY {
            self.in_flight.pop_front();
        }
    }

    /// Publish reported sending the frame with this seq.
    pub fn published(&mut self, seq: u64) {
        if let Some(&(_, i)) = self.in_flight.iter().rev().find(|(s, _)| *s == seq) {
            self.last_published = Some(self.last_published.map_or(i, |l| l.max(i)));
        }
    }

    /// Whether frame `index` may go now.
    pub fn may_send(&self, index: u64) -> bool {
        let confirmed = self.last_published.map_or(0, |l| l + 1);
        index < confirmed + FLOW_CONTROL_IN_FLIGHT
    }
}

/// `--reconnect`: the first wait before reopening a lost source, doubled
/// after every failed attempt up to [`SOURCE_RETRY_MAX`], so a camera that
/// comes back is streaming again within about a second.
pub const SOURCE_RETRY_FIRST: Duration = Duration::from_millis(100);
pub const SOURCE_RETRY_MAX: Duration = Duration::from_secs(1);
/// A source that delivered this long after a reopen starts its next outage
/// at [`SOURCE_RETRY_FIRST`] again; one that fails sooner keeps backing off
/// (a replay whose first frame is corrupt must not be reopened 10 times a
/// second forever).
pub const SOURCE_HEALTHY: Duration = Duration::from_secs(5);

/// Whether the source delivers, and when to try again while it does not.
#[derive(Debug, Clone, PartialEq)]
enum SourceState {
    Online {
        since: Instant,
    },
    Offline {
        error: String,
        retries: u64,
        backoff: Duration,
        next_try: Instant,
    },
}

/// The source's health across outages: its state, how often it was lost,
/// and the back-off the next outage starts with.
#[derive(Debug)]
pub struct SourceMonitor {
    state: SourceState,
    losses: u64,
    backoff: Duration,
}

impl SourceMonitor {
    pub fn new(now: Instant) -> SourceMonitor {
        SourceMonitor {
            state: SourceState::Online { since: now },
            losses: 0,
            backoff: SOURCE_RETRY_FIRST,
        }
    }

    /// When to try reopening; `None` while online.
    pub fn next_try(&self) -> Option<Instant> {
        match self.state {
            SourceState::Online { .. } => None,
            SourceState::Offline { next_try, .. } => Some(next_try),
        }
    }

    /// A read failed at `now`: the source is offline. Returns the wait
    /// before the first reopen.
    pub fn lost(&mut self, now: Instant, error: String) -> Duration {
        self.losses += 1;
        if let SourceState::Online { since } = self.state
            && now.saturating_duration_since(since) >= SOURCE_HEALTHY
        {
            self.backoff = SOURCE_RETRY_FIRST;
        }
        self.state = SourceState::Offline {
            error,
            retries: 0,
            backoff: self.backoff,
            next_try: now + self.backoff,
        };
        self.backoff
    }

    /// A reopen failed at `now`: wait twice as long, up to the maximum.
    pub fn retry_failed(&mut self, now: Instant, error: String) {
        if let SourceState::Offline {
            error: last,
            retries,
            backoff,
            next_try,
        } = &mut self.state
        {
            *retries += 1;
            *last = error;
            *backoff = (*backoff * 2).min(SOURCE_RETRY_MAX);
            *next_try = now + *backoff;
        }
    }

    /// The source is back at `now`; returns the failed reopens before it.
    /// The next outage starts at the back-off this one reached, unless the
    /// source then stays healthy for [`SOURCE_HEALTHY`].
    pub fn reopened(&mut self, now: Instant) -> u64 {
        let SourceState::Offline {
            retries, backoff, ..
        } = self.state
        else {
            return 0;
        };
        self.backoff = backoff;
        self.state = SourceState::Online { since: now };
        retries
    }

    /// The source's part of the stage's status line.
    pub fn fill_status(&self, status: &mut StageStatus) {
        status.source_losses = self.losses;
        match &self.state {
            SourceState::Online { .. } => status.source = Some(SourceHealth::Online),
            SourceState::Offline { error, retries, .. } => {
                status.source = Some(SourceHealth::Offline);
                status.source_retries = *retries;
                status.source_error = Some(error.clone());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use pcs_frame::Stage;
    use pcs_frame::status::StageMeter;

    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn frames_are_due_at_the_interval_after_the_cameras_phase() {
        let t0 = Instant::now();
        let interval = 33 * MS;
        let mut pacer = Pacer::new(interval, 1, t0);
        let phase = camera_phase(1, interval);
        assert!(phase > Duration::ZERO && phase < interval);
        assert_eq!(pacer.next(t0).wait, phase);
        // On time: the next is one interval later.
        assert_eq!(pacer.next(t0 + phase).wait, interval);
        // Late by less than a frame: read at once, nothing skipped.
        let slot = pacer.next(t0 + phase + interval * 2 + 10 * MS);
        assert_eq!((slot.wait, slot.skipped), (Duration::ZERO, 0));
    }

    #[test]
    fn a_pacer_that_fell_behind_skips_to_fresh_frames_instead_of_bursting() {
        let t0 = Instant::now();
        let interval = 10 * MS;
        let mut pacer = Pacer::new(interval, 2, t0);
        let phase = camera_phase(2, interval);
        pacer.next(t0 + phase);
        // Stopped for 55 ms past the second frame's due time.
        let slot = pacer.next(t0 + phase + interval + 55 * MS);
        assert_eq!(
            slot,
            Slot {
                wait: Duration::ZERO,
                skipped: 5
            }
        );
        // Back in step: the next frame is due within one interval.
        let next = pacer.next(t0 + phase + interval + 55 * MS);
        assert!(
            next.wait > Duration::ZERO && next.wait <= interval,
            "{next:?}"
        );
        assert_eq!(next.skipped, 0);
    }

    #[test]
    fn after_an_outage_the_frame_index_passes_over_the_frames_it_missed() {
        let t0 = Instant::now();
        let interval = 10 * MS;
        let mut pacer = Pacer::new(interval, 2, t0);
        let phase = camera_phase(2, interval);
        for k in 0..3u32 {
            pacer.next(t0 + phase + interval * k);
        }
        // Frame 3 was due at phase + 30 ms; the source came back 2 s later.
        let back = t0 + phase + 30 * MS + Duration::from_secs(2);
        assert_eq!(pacer.resume(back), 200);
        // No burst and nothing counted as skipped: the next frame is within
        // one interval.
        let next = pacer.next(back);
        assert!(next.wait <= interval && next.skipped == 0, "{next:?}");
        // Back before the next frame was due: nothing missed.
        assert_eq!(pacer.resume(back), 0);
    }

    #[test]
    fn cameras_take_their_frames_at_different_phases() {
        let interval = Duration::from_micros(33_333);
        let mut phases: Vec<Duration> = (1..=4).map(|id| camera_phase(id, interval)).collect();
        assert!(phases.iter().all(|p| *p < interval));
        phases.sort();
        // Four cameras at least a tenth of an interval apart.
        for w in phases.windows(2) {
            assert!(w[1] - w[0] > interval / 10, "{phases:?}");
        }
    }

    #[test]
    fn flow_control_keeps_at_most_two_frames_ahead_of_publish() {
        let mut flow = FlowControl::default();
        assert!(flow.may_send(0) && flow.may_send(1) && !flow.may_send(2));
        // A replay's seqs are its recorded ones.
        flow.sent(1000, 0);
        flow.sent(1001, 1);
        flow.published(1000);
        assert!(flow.may_send(2) && !flow.may_send(3));
        // A report of an unknown seq confirms nothing; older reports never
        // take the confirmation back.
        flow.published(77);
        flow.sent(1002, 2);
        flow.published(1002);
        flow.published(1001);
        assert!(flow.may_send(4) && !flow.may_send(5));
    }

    #[test]
    fn a_lost_source_is_retried_backing_off_to_a_second_and_reset_after_a_healthy_run() {
        let t0 = Instant::now();
        let mut health = SourceMonitor::new(t0);
        assert!(health.next_try().is_none());
        assert_eq!(health.lost(t0, "unplugged".into()), SOURCE_RETRY_FIRST);
        assert_eq!(health.next_try(), Some(t0 + SOURCE_RETRY_FIRST));
        let mut now = t0;
        let mut waits = Vec::new();
        for _ in 0..5 {
            now = health.next_try().unwrap();
            health.retry_failed(now, "still gone".into());
            waits.push((health.next_try().unwrap() - now).as_millis());
        }
        assert_eq!(waits, [200, 400, 800, 1000, 1000]);
        let mut status = StageMeter::new(1, Stage::Acquire).report(0, None);
        health.fill_status(&mut status);
        assert_eq!(status.source, Some(SourceHealth::Offline));
        assert_eq!((status.source_retries, status.source_losses), (5, 1));
        assert_eq!(status.source_error.as_deref(), Some("still gone"));

        assert_eq!(health.reopened(now), 5);
        assert!(health.next_try().is_none());
        // Lost again at once: the back-off goes on where it was.
        assert_eq!(health.lost(now + MS, "again".into()), SOURCE_RETRY_MAX);
        health.reopened(now + 2 * MS);
        // Lost after a healthy run: back to the first wait.
        let later = now + 2 * MS + SOURCE_HEALTHY;
        assert_eq!(health.lost(later, "once more".into()), SOURCE_RETRY_FIRST);
        let mut status = StageMeter::new(1, Stage::Acquire).report(0, None);
        health.fill_status(&mut status);
        assert_eq!((status.source_retries, status.source_losses), (0, 3));
    }
}
