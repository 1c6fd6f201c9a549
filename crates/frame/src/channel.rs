//! iceoryx2 plumbing shared by every stage: one hop = a publish-subscribe
//! service for the frames plus an event service that wakes the receiver.
//!
//! The settings are fixed here so both ends of a hop always open the same
//! service: a subscriber buffer of [`RECEIVER_BUFFER`] with safe overflow,
//! so a slow stage never blocks the one before it: the oldest frame waiting
//! is replaced, and the receiver counts it as dropped from the gap in
//! [`FrameHeader::hop_index`].

use std::fmt::Debug;
use std::mem::MaybeUninit;
use std::time::Duration;

use bytemuck::Pod;
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut_uninit::SampleMutUninit;

use crate::frames::{DepthFrame, FieldCloud, FrameHeader, PublishedRecord, TruthRecord};

pub(crate) type Ipc = ipc::Service;

/// Frames waiting per receiver before the oldest is replaced.
pub const RECEIVER_BUFFER: usize = 2;
/// Receivers a hop accepts: the next stage plus taps (recorder, bench, viewer).
pub const MAX_RECEIVERS: usize = 4;
/// Publishers a hop accepts: one, plus one more so a restarted stage can open
/// the service while the dead one is being cleaned up.
pub const MAX_SENDERS: usize = 2;

/// A value that crosses a hop.
pub trait Frame: Pod + ZeroCopySend + Debug {
    /// Values waiting per receiver before the oldest is replaced.
    const RECEIVER_BUFFER: usize = RECEIVER_BUFFER;
    fn header(&self) -> &FrameHeader;
    fn header_mut(&mut self) -> &mut FrameHeader;
}

impl Frame for DepthFrame {
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

impl Frame for PublishedRecord {
    // Small records: a tap may fall a few frames behind without losing any.
    const RECEIVER_BUFFER: usize = 64;
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

impl Frame for TruthRecord {
    // A recorder may fall a few frames behind without losing the truth.
    const RECEIVER_BUFFER: usize = 16;
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

impl Frame for FieldCloud {
    fn header(&self) -> &FrameHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut FrameHeader {
        &mut self.header
    }
}

/// A shared-memory failure, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("shared memory: {context}: {detail}")]
pub struct ChannelError {
    pub context: String,
    pub detail: String,
}

pub(crate) fn err(context: impl Into<String>) -> impl FnOnce(&dyn std::fmt::Debug) -> ChannelError {
    let context = context.into();
    move |e| ChannelError {
        context,
        detail: format!("{e:?}"),
    }
}

/// The iceoryx2 configuration of one pcs instance of the calling user.
/// Instances with different names, or of different users, share nothing in
/// `/dev/shm` or under iceoryx2's root folder, which is what keeps parallel
/// tests, several `pcs up` and several users of one PC apart: iceoryx2
/// creates its folders with mode 0750, so one user's folders (root's, after
/// `sudo pcs up`) would lock every other user out of a shared root folder.
/// The stages of one `pcs up` always run as the same user, so they share it.
pub fn instance_config(instance: &str) -> Result<Config, ChannelError> {
    if instance.is_empty()
        || instance.len() > 32
        || !instance
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return Err(ChannelError {
            context: format!("instance name {instance:?}"),
            detail: "use 1–32 characters of A–Z, a–z, 0–9, '_' or '-'".into(),
        });
    }
    let mut config = Config::default();
    let prefix = instance_prefix(instance);
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| err(format!("instance prefix {prefix}"))(&e))?;
    let root = user_root_path();
    let root_path =
        Path::new(root.as_bytes()).map_err(|e| err(format!("iceoryx2 root folder {root}"))(&e))?;
    config.global.set_root_path(&root_path);
    Ok(config)
}

/// The prefix of every file of `instance` of the calling user, in
/// `/dev/shm` and under [`user_root_path`]: `pcs_<uid>_<instance>_`. The
/// uid is digits and an instance name cannot make two users' prefixes equal
/// (the uid ends at the first `_`).
pub fn instance_prefix(instance: &str) -> String {
    format!("pcs_{}_{instance}_", nix::unistd::getuid().as_raw())
}

/// iceoryx2's root folder (its node and service records) for the calling
/// user: `/tmp/pcs-iceoryx2-<uid>/`, created by iceoryx2 on first use.
pub fn user_root_path() -> String {
    format!("/tmp/pcs-iceoryx2-{}/", nix::unistd::getuid().as_raw())
}

/// A shared-memory failure of `context`; when it comes from permissions on
/// the user's iceoryx2 folders (created by another user, or with a mode that
/// locks this user out), the detail names the folder, what is wrong with it,
/// and how to fix it.
pub(crate) fn access_err(
    config: &Config,
    context: impl Into<String>,
) -> impl FnOnce(&dyn std::fmt::Debug) -> ChannelError {
    let context = context.into();
    let dirs = [
        config.global.root_path().to_string(),
        config.global.node_dir().to_string(),
        config.global.service_dir().to_string(),
    ];
    move |e| {
        let mut detail = format!("{e:?}");
        if let Some(problem) = dirs.iter().find_map(|d| folder_access_problem(d)) {
            detail = format!("{detail}: {problem}");
        }
        ChannelError { context, detail }
    }
}

/// What keeps the calling user from using folder `dir` (owned by another
/// user, or not readable, writable and searchable by its owner), with the
/// fix; `None` if nothing does or it does not exist yet.
fn folder_access_problem(dir: &str) -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(dir).ok()?;
    let uid = nix::unistd::getuid().as_raw();
    if uid == 0 {
        // Permissions do not stop root.
        return None;
    }
    let mode = meta.mode() & 0o7777;
    if meta.uid() != uid {
        return Some(format!(
            "{dir} belongs to uid {owner} (mode {mode:o}), pcs runs as uid {uid}: \
             remove it (`sudo rm -rf {dir}`) when no pcs of uid {owner} runs",
            owner = meta.uid()
        ));
    }
    (mode & 0o700 != 0o700).then(|| {
        format!(
            "{dir} has mode {mode:o}, its owner needs rwx: `chmod u+rwx {dir}` \
             (or remove it when no pcs of this user runs)"
        )
    })
}

/// The names and process ids of the live nodes of an instance (one per
/// running stage, named `<stage>-<camera>`), so a supervisor can refuse to
/// start a second copy of a stage that is already running.
pub fn live_nodes(instance: &str) -> Result<Vec<(String, u32)>, ChannelError> {
    use iceoryx2::node::NodeView;
    let config = instance_config(instance)?;
    let mut out = Vec::new();
    Node::<Ipc>::list(&config, |state| {
        if let NodeState::Alive(view) = state
            && let Some(details) = view.details()
        {
            let pid = view
                .id()
                .pid::<Ipc>()
                .map(|p| p.value() as u32)
                .unwrap_or(0);
            out.push((details.name().as_str().to_owned(), pid));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| access_err(&config, format!("listing the nodes of instance {instance}"))(&e))?;
    Ok(out)
}

/// One process's connection to shared memory.
pub struct Shm {
    node: Node<Ipc>,
}

impl Shm {
    /// Creates this process's node. Dead nodes of the instance (stages killed
    /// with SIGKILL) are cleaned up on the way, so a restarted stage reopens
    /// its hops.
    pub fn open(instance: &str, node_name: &str) -> Result<Shm, ChannelError> {
        // iceoryx2 warns about routine events (no config file, dead-node
        // cleanup); stages report their own errors. IOX2_LOG_LEVEL overrides.
        set_log_level_from_env_or(LogLevel::Error);
        let config = instance_config(instance)?;
        let name =
            NodeName::new(node_name).map_err(|e| err(format!("node name {node_name}"))(&e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<Ipc>()
            .map_err(|e| access_err(&config, "creating node")(&e))?;
        // iceoryx2 installs its SIGINT/SIGTERM handler on the first wait,
        // not when the node is created: waiting once now means a signal held
        // back during start-up (`stage::defer_termination`) reaches that
        // handler, a clean stop, rather than the default action, a death
        // that leaves the node behind.
        let _ = node.wait(Duration::ZERO);
        Ok(Shm { node })
    }

    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    fn pubsub<T: Frame>(
        &self,
        service: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>,
        ChannelError,
    > {
        let name =
            ServiceName::new(service).map_err(|e| err(format!("service name {service}"))(&e))?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(T::RECEIVER_BUFFER)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .max_subscribers(MAX_RECEIVERS)
            .max_publishers(MAX_SENDERS)
            .open_or_create()
            .map_err(|e| err(format!("opening {service}"))(&e))
    }

    fn event(
        &self,
        service: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, ChannelError> {
        let name =
            ServiceName::new(service).map_err(|e| err(format!("service name {service}"))(&e))?;
        self.node
            .service_builder(&name)
            .event()
            .max_listeners(MAX_RECEIVERS)
            .max_notifiers(MAX_SENDERS)
            .open_or_create()
            .map_err(|e| err(format!("opening event {service}"))(&e))
    }

    pub fn sender<T: Frame>(&self, service: &str) -> Result<FrameSender<T>, ChannelError> {
        let publisher = self
            .pubsub::<T>(service)?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| err(format!("publisher on {service}"))(&e))?;
        let notifier = self
            .event(service)?
            .notifier_builder()
            .create()
            .map_err(|e| err(format!("notifier on {service}"))(&e))?;
        Ok(FrameSender {
            publisher,
            notifier,
            sent: 0,
            service: service.to_owned(),
        })
    }

    pub fn receiver<T: Frame>(&self, service: &str) -> Result<FrameReceiver<T>, ChannelError> {
        let subscriber = self
            .pubsub::<T>(service)?
            .subscriber_builder()
            .buffer_size(T::RECEIVER_BUFFER)
            .create()
            .map_err(|e| err(format!("subscriber on {service}"))(&e))?;
        let listener = self
            .event(service)?
            .listener_builder()
            .create()
            .map_err(|e| err(format!("listener on {service}"))(&e))?;
        Ok(FrameReceiver {
            subscriber,
            listener,
            last_hop_index: None,
            received: 0,
            dropped: 0,
            service: service.to_owned(),
        })
    }

    /// Sleeps up to `timeout`; `false` once SIGINT or SIGTERM arrived.
    pub fn sleep(&self, timeout: Duration) -> bool {
        self.node.wait(timeout).is_ok()
    }

    /// Whether SIGINT or SIGTERM arrived (the node's handler caught it).
    pub fn terminated(&self) -> bool {
        !self.sleep(Duration::ZERO)
    }
}

/// The sending end of a hop.
pub struct FrameSender<T: Frame> {
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    sent: u64,
    service: String,
}

/// A frame being written in place in shared memory; dropped unsent, it goes
/// back to the pool.
pub struct Loan<'a, T: Frame> {
    sample: SampleMutUninit<Ipc, MaybeUninit<T>, ()>,
    sender: &'a mut FrameSender<T>,
}

impl<T: Frame> FrameSender<T> {
    /// Borrows the next sample to write.
    pub fn loan(&mut self) -> Result<Loan<'_, T>, ChannelError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| err(format!("loaning a sample on {}", self.service))(&e))?;
        Ok(Loan {
            sample,
            sender: self,
        })
    }

    /// Frames sent so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }
}

impl<T: Frame> Loan<'_, T> {
    /// The frame to write. Its contents are whatever an earlier frame left
    /// (or zeros): the writer sets every field it means to send.
    pub fn frame_mut(&mut self) -> &mut T {
        // SAFETY: the payload is a properly aligned `T` inside the
        // publisher's shared-memory segment, which the kernel zero-fills on
        // creation and which only ever holds `T`s written by this code. `T`
        // is `Pod`, so every byte pattern is a valid `T`: referencing it as
        // initialised is sound, and is what lets a stage write only the part
        // of a multi-megabyte frame it uses instead of initialising all of it.
        unsafe { &mut *self.sample.payload_mut().as_mut_ptr() }
    }

    /// Publishes the frame and wakes the receivers.
    pub fn send(mut self) -> Result<(), ChannelError> {
        let hop_index = self.sender.sent;
        self.frame_mut().header_mut().hop_index = hop_index;
        // SAFETY: see `frame_mut`: a `Pod` payload in zero-filled shared
        // memory is always a valid `T`.
        let sample = unsafe { self.sample.assume_init() };
        sample
            .send()
            .map_err(|e| err(format!("sending on {}", self.sender.service))(&e))?;
        self.sender.sent += 1;
        self.sender
            .notifier
            .notify()
            .map_err(|e| err(format!("waking receivers of {}", self.sender.service))(&e))?;
        Ok(())
    }
}

/// The receiving end of a hop.
pub struct FrameReceiver<T: Frame> {
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    last_hop_index: Option<u64>,
    received: u64,
    dropped: u64,
    service: String,
}

impl<T: Frame> FrameReceiver<T> {
    /// The next waiting frame, oldest first. Frames the sender published but
    /// that were replaced before this receiver took them are counted in
    /// [`Self::dropped`].
    pub fn receive(&mut self) -> Result<Option<Sample<Ipc, T, ()>>, ChannelError> {
        let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| err(format!("receiving on {}", self.service))(&e))?
        else {
            return Ok(None);
        };
        let hop_index = sample.payload().header().hop_index;
        if let Some(last) = self.last_hop_index {
            // A restarted sender counts from 0 again: that is no drop.
            if hop_index > last {
                self.dropped += hop_index - last - 1;
            }
        }
        self.last_hop_index = Some(hop_index);
        self.received += 1;
        Ok(Some(sample))
    }

    pub fn received(&self) -> u64 {
        self.received
    }

    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Blocks until the sender signals new frames or `timeout` passes; all
    /// pending wake-ups are drained so the next wait sleeps again. Returns
    /// whether there was a wake-up.
    pub fn wait(&self, timeout: Duration) -> Result<bool, ChannelError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            // A signal (SIGTERM, SIGINT) interrupted the wait: the caller
            // checks for termination next.
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(err(format!("waiting on {}", self.service))(&e)),
        }
    }
}
