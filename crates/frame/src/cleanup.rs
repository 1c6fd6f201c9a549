//! What iceoryx2 0.10's dead-node cleanup misses, and the cleanup that
//! takes it too, so a stage may be killed at any instant of its life and
//! restarted at once.
//!
//! iceoryx2 removes a dead node's resources when the next node of the
//! instance is created or a service is opened (and on
//! `try_remove_stale_resources`). It does not remove what a process killed
//! half-way through creating a node, a service or a port leaves:
//! unfinished shared-memory segments (opening an empty one as root spins
//! for ever), node folders without a monitor, static descriptions still
//! locked for writing (every later open times out), unfinished monitors
//! (the node is invisible to the cleanup), and the event segments of
//! listeners killed before they registered. [`remove_dead_nodes`] removes
//! those as well; [`InstanceFiles`] says how each is recognised.
//!
//! Tied to iceoryx2 0.10's file layout (names from its `Config`); check it
//! again when upgrading iceoryx2 (`tests/tests/restart.rs` kills stages at
//! every instant of their start-up and fails on any leftover).

use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

use crate::channel::{ChannelError, Ipc, access_err, instance_config};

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
    .map_err(|e| access_err(&config, format!("listing the nodes of instance {instance}"))(&e))?;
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
