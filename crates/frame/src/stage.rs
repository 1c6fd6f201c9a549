//! The loop every receiving stage runs: sleep until the previous stage
//! signals, take each waiting frame, hand it to the stage, report status
//! once a second, and stop cleanly on SIGINT/SIGTERM.

use std::io::Write;
use std::time::Duration;

use crate::channel::{ChannelError, Frame, FrameReceiver, Shm};
use crate::frames::{Stage, StageTimes};
use crate::status::StageMeter;
use pcs_metrics::now_ns;

/// How often a stage prints its status line.
pub const STATUS_INTERVAL: Duration = Duration::from_secs(1);

/// Upper bound on one sleep, so a termination signal is seen promptly even
/// if the wait itself is not interrupted.
const MAX_SLEEP: Duration = Duration::from_millis(100);

/// What a stage did with one frame.
pub struct Handled {
    /// The timestamps the stage wrote into its output.
    pub times: StageTimes,
    /// Points (or pixels) in its output.
    pub points: u64,
    /// A problem with this frame the operator should see (shown in the next
    /// status line; the latest one wins).
    pub warning: Option<String>,
}

/// SIGINT and SIGTERM, held back while a stage sets up.
fn termination_signals() -> nix::sys::signal::SigSet {
    let mut set = nix::sys::signal::SigSet::empty();
    set.add(nix::sys::signal::Signal::SIGINT);
    set.add(nix::sys::signal::Signal::SIGTERM);
    set
}

/// Called first by a stage process: SIGINT/SIGTERM wait until
/// [`accept_termination`]. Until its node is created iceoryx2's handler is
/// not installed, and the default action would kill the stage half-way
/// through creating its node or a service, leaving files in shared memory
/// that dead-node cleanup cannot find (a supervisor stopping everything
/// just after starting it does exactly that).
pub fn defer_termination() {
    let _ = termination_signals().thread_block();
}

/// Called once a stage's node and hops are open: a SIGINT/SIGTERM that came
/// meanwhile is delivered now, to iceoryx2's handler, and the stage stops
/// cleanly at the top of its loop.
pub fn accept_termination() {
    let _ = termination_signals().thread_unblock();
}

/// Writes a status line to standard output; a closed pipe (the supervisor
/// went away) is no reason for a stage to die mid-frame.
pub fn print_status(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// Runs `handle` on every frame arriving on `input` until terminated.
/// `handle` gets the frame and the time it was taken in.
pub fn serve<I, E>(
    shm: &Shm,
    camera: u16,
    stage: Stage,
    input: &mut FrameReceiver<I>,
    mut handle: impl FnMut(&I, u64) -> Result<Handled, E>,
) -> Result<(), E>
where
    I: Frame,
    E: From<ChannelError>,
{
    let mut meter = StageMeter::new(camera, stage);
    let mut warning = None;
    accept_termination();
    loop {
        if shm.terminated() {
            return Ok(());
        }
        input.wait(MAX_SLEEP)?;
        while let Some(sample) = input.receive()? {
            let received_ns = now_ns();
            let handled = handle(sample.payload(), received_ns)?;
            meter.record(&handled.times, handled.points);
            if handled.warning.is_some() {
                warning = handled.warning;
            }
        }
        if meter.due(STATUS_INTERVAL) {
            print_status(&meter.report(input.dropped(), warning.take()).to_line());
        }
    }
}
