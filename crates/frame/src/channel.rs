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

type Ipc = ipc::Service;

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

fn err(context: impl Into<String>) -> impl FnOnce(&dyn std::fmt::Debug) -> ChannelError {
    let context = context.into();
    move |e| ChannelError {
        context,
        detail: format!("{e:?}"),
    }
}

/// The iceoryx2 configuration of one pcs instance. Instances with different
/// names share nothing in `/dev/shm`, which is what keeps parallel tests
/// and several `pcs up` apart.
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
    let prefix = format!("pcs_{instance}_");
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| err(format!("instance prefix {prefix}"))(&e))?;
    Ok(config)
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
    .map_err(|e| err(format!("listing the nodes of instance {instance}"))(&e))?;
    Ok(out)
}

/// Removes the resources of the instance's dead nodes (stages killed with
/// SIGKILL): their nodes, and their ports in every service. Returns how many
/// dead nodes were cleaned up. A supervisor calls this when a stage died so
/// nothing stale waits for the next node to be created; another process
/// cleaning up the same node at the same time is no error.
///
/// iceoryx2's own cleanup misses what a stage killed in the middle of
/// creating something leaves (see [`InstanceFiles`]); that is removed here
/// too, so a stage may be killed at any instant and restarted at once.
pub fn remove_dead_nodes(instance: &str) -> Result<u64, ChannelError> {
    use iceoryx2::node::NodeView;
    let config = instance_config(instance)?;
    let files = InstanceFiles::new(&config);
    files.remove_unfinished();
    let mut dead = Vec::new();
    Node::<Ipc>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err(format!("listing the nodes of instance {instance}"))(&e))?;
    let mut removed = 0;
    for view in dead {
        let id = view.id().value();
        match view.try_remove_stale_resources() {
            Ok(()) => {
                // iceoryx2 skips the tags the node had not finished writing
                // (and so keeps its folder); the node is dead, nobody will.
                files.remove_node_dir(id);
                removed += 1;
            }
            Err(iceoryx2::node::NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode) => {}
            Err(_) => {
                // A node killed half-way through its creation, or while it
                // was cleaning up another node, is beyond iceoryx2's own
                // cleanup (its details are gone or incomplete), yet its
                // monitor keeps it listed for ever. Dead means no process
                // holds the monitor: its files are removed here.
                files.remove_monitor_files(id);
                files.remove_node_dir(id);
                removed += 1;
            }
        }
    }
    files.remove_untagged_listener_events();
    Ok(removed)
}

/// How long a file may stay unfinished before it counts as the orphan of a
/// killed creator: iceoryx2 finishes one microseconds after creating it, so
/// only a process that died in between leaves it so.
const ORPHAN_AGE: Duration = Duration::from_millis(500);

/// Where iceoryx2 keeps an instance's files, and the leftovers of killed
/// stages that iceoryx2 0.10's dead-node cleanup does not remove:
/// - a shared-memory segment never finished (still write-only, or not even
///   sized). Opening an empty one as root spins for ever (a zero-size
///   mapping is retried without the timeout), which would hang the cleanup
///   and every restarted stage that opens the service;
/// - a node's folder of details and tags without a monitor (killed between
///   writing the two), and empty node folders;
/// - a static description (of a service, or a node's monitor context) still
///   writable (a finished one is made read-only): every later open
///   times out on it;
/// - the event segment of a listener killed before it registered with its
///   service: the cleanup of a dead node's ports (by us, or by any stage
///   opening the service) removes their data segments and connections and
///   the port tags, not such listener events. A listener's tag is created
///   before its event, so an event no node's tag names is stale.
struct InstanceFiles {
    prefix: String,
    nodes: std::path::PathBuf,
    services: std::path::PathBuf,
    port_tag_suffix: String,
    monitor_suffix: String,
    event_suffix: String,
}

const SHM_DIR: &str = "/dev/shm";

impl InstanceFiles {
    fn new(config: &Config) -> Self {
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        let root = std::path::PathBuf::from(text(config.global.root_path().as_bytes()));
        Self {
            prefix: text(config.global.prefix.as_bytes()),
            nodes: root.join(text(config.global.node.directory.as_bytes())),
            services: root.join(text(config.global.service.directory.as_bytes())),
            port_tag_suffix: text(config.global.node.port_tag_suffix.as_bytes()),
            monitor_suffix: text(config.global.node.monitor_suffix.as_bytes()),
            // iceoryx2's event concept appends "_mgmt" to its segment.
            event_suffix: format!(
                "{}_mgmt",
                text(config.global.service.event_connection_suffix.as_bytes())
            ),
        }
    }

    /// The instance's files in `dir` as (path, name, metadata).
    fn entries(
        &self,
        dir: &std::path::Path,
    ) -> Vec<(std::path::PathBuf, String, std::fs::Metadata)> {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Vec::new();
        };
        entries
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let meta = e.metadata().ok()?;
                (name.starts_with(&self.prefix) && meta.is_file()).then(|| (e.path(), name, meta))
            })
            .collect()
    }

    /// Unfinished files as (path, age).
    fn unfinished(&self) -> Vec<(std::path::PathBuf, Duration)> {
        use std::os::unix::fs::PermissionsExt;
        // A finished description is made read-only.
        let locked = |m: &std::fs::Metadata| m.permissions().mode() & 0o200 != 0;
        let context = format!("{}_context", self.monitor_suffix);
        let shm = self.entries(std::path::Path::new(SHM_DIR));
        // A finished segment is made readable.
        let shm = shm
            .into_iter()
            .filter(|(_, _, m)| m.len() == 0 || m.permissions().mode() & 0o400 == 0);
        let services = self.entries(&self.services);
        let services = services.into_iter().filter(|(_, _, m)| locked(m));
        let nodes = self.entries(&self.nodes);
        let nodes = nodes
            .into_iter()
            .filter(|(_, name, m)| name.ends_with(&context) && locked(m));
        let age = |meta: &std::fs::Metadata| {
            let age = meta.modified().ok().and_then(|t| t.elapsed().ok());
            age.unwrap_or(Duration::ZERO)
        };
        let mut out: Vec<_> = shm
            .chain(services)
            .chain(nodes)
            .map(|(path, _, meta)| (path, age(&meta)))
            .collect();
        out.extend(
            self.orphaned_node_dirs()
                .map(|(path, meta)| (path, age(&meta))),
        );
        out
    }

    /// Node folders (`<node dir>/<id>/`: the node's details and tags) that
    /// no monitor belongs to: iceoryx2 writes a node's details before its
    /// monitor, so a node killed in between is invisible to its cleanup.
    /// Empty folders count too (whatever instance left them): they only slow
    /// down every later listing.
    fn orphaned_node_dirs(&self) -> impl Iterator<Item = (std::path::PathBuf, std::fs::Metadata)> {
        let monitors: std::collections::HashSet<String> = self
            .entries(&self.nodes)
            .into_iter()
            .filter_map(|(_, name, _)| {
                let id = name.strip_prefix(&self.prefix)?;
                let id = id.strip_suffix(&self.monitor_suffix)?;
                Some(id.to_owned())
            })
            .collect();
        let dirs = std::fs::read_dir(&self.nodes)
            .into_iter()
            .flatten()
            .flatten();
        dirs.filter_map(move |e| {
            let meta = e.metadata().ok()?;
            let id = e.file_name().to_string_lossy().into_owned();
            if !meta.is_dir() || !id.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            let names: Vec<String> = std::fs::read_dir(e.path())
                .ok()?
                .flatten()
                .map(|f| f.file_name().to_string_lossy().into_owned())
                .collect();
            let ours = !names.is_empty() && names.iter().all(|n| n.starts_with(&self.prefix));
            (names.is_empty() || (ours && !monitors.contains(&id))).then(|| (e.path(), meta))
        })
    }

    /// Removes the unfinished files, after giving the youngest
    /// [`ORPHAN_AGE`] to be finished. A node's unfinished monitor takes the
    /// node's other monitor files and its folder with it.
    fn remove_unfinished(&self) {
        let found = self.unfinished();
        let Some(youngest) = found.iter().map(|(_, age)| *age).min() else {
            return;
        };
        let orphans = if youngest < ORPHAN_AGE {
            // Only what is still unfinished after the wait.
            std::thread::sleep(ORPHAN_AGE - youngest);
            let now = self.unfinished();
            found
                .into_iter()
                .filter(|(p, _)| now.iter().any(|(q, _)| q == p))
                .collect()
        } else {
            found
        };
        for (path, _) in orphans {
            if path.is_dir() {
                let _ = std::fs::remove_dir_all(path);
                continue;
            }
            let node_id = path
                .strip_prefix(&self.nodes)
                .ok()
                .and_then(|name| name.to_str())
                .and_then(|name| name.strip_prefix(&self.prefix))
                .and_then(|name| name.split('.').next())
                .and_then(|id| id.parse::<u128>().ok());
            match node_id {
                Some(id) => {
                    // Its creator died: the node's folder, listed with a
                    // monitor a moment ago, goes with the monitor.
                    self.remove_monitor_files(id);
                    self.remove_node_dir(id);
                }
                None => {
                    let _ = std::fs::remove_file(path);
                }
            }
        }
    }

    /// Removes the listener events whose port no node (alive or dead) has a
    /// tag for.
    fn remove_untagged_listener_events(&self) {
        let events: Vec<_> = self
            .entries(std::path::Path::new(SHM_DIR))
            .into_iter()
            .filter_map(|(path, name, _)| {
                let id = name.strip_suffix(&self.event_suffix)?.rsplit('_').next()?;
                id.bytes()
                    .all(|b| b.is_ascii_digit())
                    .then(|| (path, id.to_owned()))
            })
            .collect();
        if events.is_empty() {
            return;
        }
        let mut tagged = std::collections::HashSet::new();
        for node in std::fs::read_dir(&self.nodes)
            .into_iter()
            .flatten()
            .flatten()
        {
            for (_, name, _) in self.entries(&node.path()) {
                if let Some(port) = name
                    .strip_prefix(&self.prefix)
                    .and_then(|n| n.strip_suffix(&self.port_tag_suffix))
                {
                    tagged.insert(port.to_owned());
                }
            }
        }
        for (path, id) in events {
            if !tagged.contains(&id) {
                let _ = std::fs::remove_file(path);
            }
        }
    }

    /// Removes the folder of dead node `id` (its details and tags) if it is
    /// this instance's.
    fn remove_node_dir(&self, id: u128) {
        let dir = self.nodes.join(id.to_string());
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return;
        };
        let ours = entries
            .flatten()
            .all(|e| e.file_name().to_string_lossy().starts_with(&self.prefix));
        if ours {
            let _ = std::fs::remove_dir_all(dir);
        }
    }

    /// Removes `<node dir>/<prefix><id>.node_monitor*`.
    fn remove_monitor_files(&self, id: u128) {
        let start = format!("{}{id}{}", self.prefix, self.monitor_suffix);
        for (path, name, _) in self.entries(&self.nodes) {
            if name.starts_with(&start) {
                let _ = std::fs::remove_file(path);
            }
        }
    }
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
            .map_err(|e| err("creating node")(&e))?;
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
