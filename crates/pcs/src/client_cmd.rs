//! `pcs client`: receive the cameras' clouds, merge them, show their health.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use pcs_client::{CameraEndpoint, Client, ClientConfig, default_endpoint};

/// Which cameras to receive and how: shared by `client`, `view` and `snapshot`.
#[derive(Debug, clap::Args)]
pub struct ReceiveArgs {
    /// Cameras to receive, at their default groups and ports (comma-separated ids).
    #[arg(long, value_delimiter = ',', default_values_t = [1u16, 2, 3, 4])]
    pub cameras: Vec<u16>,
    /// A camera at a non-default endpoint, as ID=GROUP:PORT (repeatable;
    /// replaces that camera's default).
    #[arg(long = "endpoint", value_parser = parse_endpoint)]
    pub endpoints: Vec<CameraEndpoint>,
    /// Address of the local interface to join the groups on.
    #[arg(long, default_value_t = pcs_wire::DEFAULT_INTERFACE)]
    pub interface: Ipv4Addr,
    /// A camera silent for longer is left out of merging (ms).
    #[arg(long, default_value_t = 200)]
    pub max_age_ms: u64,
    /// Merge complete frames only: drop a frame that lost a datagram instead
    /// of using the points that arrived (docs/PROTOCOL.md, "Partial frames").
    #[arg(long)]
    pub complete_only: bool,
    /// The field id to receive (wire version 2): other fields' datagrams
    /// are dropped and counted. Version-1 streams are field 0.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub field_id: u16,
    /// The installation's key file (the sender's `--key-file`): only
    /// datagrams with a valid tag are taken; the others are dropped and
    /// counted as unauthenticated.
    #[arg(long, value_name = "FILE")]
    pub key_file: Option<std::path::PathBuf>,
}

impl ReceiveArgs {
    pub fn client_config(&self) -> anyhow::Result<ClientConfig> {
        if self.max_age_ms == 0 {
            bail!("--max-age-ms 0: must be at least 1");
        }
        let mut config = ClientConfig::new(endpoints(&self.cameras, &self.endpoints)?);
        config.interface = self.interface;
        config.max_age = Duration::from_millis(self.max_age_ms);
        config.accept_partial = !self.complete_only;
        config.field_id = self.field_id;
        config.key = self
            .key_file
            .as_deref()
            .map(pcs_publish::load_key)
            .transpose()?;
        Ok(config)
    }
}

#[derive(Debug, clap::Args)]
pub struct ClientArgs {
    #[command(flatten)]
    pub receive: ReceiveArgs,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// At the end, print the statistics as one JSON object instead of a live status.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub save: crate::save::SaveArgs,
}

pub fn parse_endpoint(s: &str) -> Result<CameraEndpoint, String> {
    let (id, addr) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected ID=GROUP:PORT, e.g. 1=239.255.76.1:47601"))?;
    let camera_id: u16 = id
        .parse()
        .map_err(|_| format!("{s:?}: camera id {id:?} is not a number"))?;
    let addr: SocketAddrV4 = addr
        .parse()
        .map_err(|_| format!("{s:?}: {addr:?} is not GROUP:PORT (expected ID=GROUP:PORT)"))?;
    if !addr.ip().is_multicast() {
        return Err(format!(
            "{s:?}: camera {camera_id}: {} is not a multicast group (224.0.0.0/4)",
            addr.ip()
        ));
    }
    Ok(CameraEndpoint {
        camera_id,
        group: *addr.ip(),
        port: addr.port(),
    })
}

pub fn endpoints(
    cameras: &[u16],
    overrides: &[CameraEndpoint],
) -> anyhow::Result<Vec<CameraEndpoint>> {
    let mut out: BTreeMap<u16, CameraEndpoint> = BTreeMap::new();
    for &id in cameras {
        let ep = default_endpoint(id).with_context(|| {
            format!("--cameras: camera id {id} has no default endpoint (1–254); use --endpoint")
        })?;
        out.insert(id, ep);
    }
    for ep in overrides {
        out.insert(ep.camera_id, *ep);
    }
    Ok(out.into_values().collect())
}

/// Where a running client's merged clouds go besides being counted.
#[derive(Default)]
pub struct Sinks {
    pub viewer: Option<pcs_viewer::Viewer>,
    /// The live Foxglove endpoint.
    pub foxglove: Option<pcs_viewer::foxglove::FoxgloveServer>,
    pub saver: Option<crate::save::Saver>,
    /// Perception and the league's packets (`pcs vision`).
    pub vision: Option<Arc<std::sync::Mutex<crate::vision::VisionRun>>>,
}

/// A client running in the background, its merged clouds consumed: counted,
/// and given to the viewer and the saver if there are any.
pub struct Running {
    client: Arc<Client>,
    merges: Arc<std::sync::atomic::AtomicU64>,
    stop: Arc<AtomicBool>,
    drain: Option<std::thread::JoinHandle<()>>,
    viewer: Option<Arc<pcs_viewer::Viewer>>,
    foxglove: Option<Arc<pcs_viewer::foxglove::FoxgloveServer>>,
    save_progress: Option<Arc<crate::save::Progress>>,
    vision: Option<Arc<std::sync::Mutex<crate::vision::VisionRun>>>,
}

impl Running {
    pub fn start_with(config: ClientConfig, sinks: Sinks) -> anyhow::Result<Running> {
        let client = Arc::new(Client::start(config).map_err(|e| {
            // Say which option to change.
            let option = match &e {
                pcs_client::ClientError::InterfaceNotLocal { interface, .. }
                | pcs_client::ClientError::Join { interface, .. } => {
                    format!("--interface {interface}")
                }
                pcs_client::ClientError::NotMulticast { .. }
                | pcs_client::ClientError::PortInUse { .. }
                | pcs_client::ClientError::Bind { .. } => "--endpoint/--cameras".to_string(),
                _ => return anyhow::Error::new(e),
            };
            anyhow::anyhow!("{option}: {e}")
        })?);
        let merges = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let viewer = sinks.viewer.map(Arc::new);
        let foxglove = sinks.foxglove.map(Arc::new);
        let save_progress = sinks.saver.as_ref().map(|s| s.progress());
        let drain = {
            let client = Arc::clone(&client);
            let merges = Arc::clone(&merges);
            let stop = Arc::clone(&stop);
            let viewer = viewer.clone();
            let foxglove = foxglove.clone();
            let mut saver = sinks.saver;
            let vision = sinks.vision.clone();
            std::thread::spawn(move || {
                let mut last_status: Option<Instant> = None;
                while !stop.load(Ordering::Relaxed) {
                    if let Some(cloud) = client.recv_timeout(Duration::from_millis(50)) {
                        merges.fetch_add(1, Ordering::Relaxed);
                        if let Some(v) = &viewer {
                            v.publish_cloud(&cloud);
                        }
                        if let Some(f) = &foxglove {
                            f.publish_cloud(&cloud);
                        }
                        if let Some(s) = saver.as_mut() {
                            s.on_cloud(&cloud);
                        }
                        if let Some(v) = &vision {
                            let marks = v.lock().expect("not poisoned").on_cloud(&cloud);
                            if let Some(marks) = marks {
                                if let Some(viewer) = &viewer {
                                    viewer.publish_detections(&marks);
                                }
                                if let Some(f) = &foxglove {
                                    f.publish_detections(&marks);
                                }
                            }
                        }
                    }
                    if let Some(v) = &viewer
                        && last_status.is_none_or(|t| t.elapsed() >= pcs_viewer::STATUS_INTERVAL)
                    {
                        last_status = Some(Instant::now());
                        v.publish_stats(&client.stats());
                    }
                }
                if let Some(s) = saver.as_mut() {
                    s.finish();
                }
            })
        };
        Ok(Running {
            client,
            merges,
            stop,
            drain: Some(drain),
            viewer,
            foxglove,
            save_progress,
            vision: sinks.vision,
        })
    }

    pub fn summary_line(&self) -> String {
        let stats = self.client.stats();
        let mut line = format!(
            "client: {} merged clouds ({} consumed)",
            stats.merged_frames,
            self.merges.load(Ordering::Relaxed)
        );
        if let Some(v) = &self.viewer {
            line.push_str(&format!("; viewer {} ({} browsers)", v.url(), v.browsers()));
        }
        if let Some(f) = &self.foxglove {
            line.push_str(&format!("; Foxglove {} ({} clients)", f.url(), f.clients()));
        }
        if let Some(v) = &self.vision {
            line.push_str(&format!(
                "; {}",
                v.lock().expect("not poisoned").status_line()
            ));
        }
        line
    }

    pub fn stats(&self) -> pcs_client::ClientStats {
        self.client.stats()
    }

    pub fn save_progress(&self) -> Option<&crate::save::Progress> {
        self.save_progress.as_deref()
    }

    /// Stops the client (and the viewer); returns its final statistics.
    pub fn stop(mut self) -> pcs_client::ClientStats {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(d) = self.drain.take() {
            let _ = d.join();
        }
        if let Some(v) = self.viewer.take().and_then(Arc::into_inner) {
            v.stop();
        }
        if let Some(f) = self.foxglove.take().and_then(Arc::into_inner) {
            f.stop();
        }
        let stats = self.client.stats();
        if let Some(c) = Arc::into_inner(self.client) {
            c.stop();
        }
        stats
    }
}

pub fn run(args: ClientArgs) -> anyhow::Result<()> {
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds {s}: must be a positive number");
    }
    let mut config = args.receive.client_config()?;
    let saver = args.save.saver()?;
    if saver.as_ref().is_some_and(crate::save::Saver::is_mcap) {
        // Every camera frame goes to the file: a drain thread descheduled
        // for a moment on a loaded PC must not cost merged clouds.
        config.merged_queue_len = config.merged_queue_len.max(crate::save::MCAP_MERGED_QUEUE);
    }
    let stop = crate::stop_on_signals()?;
    let running = Running::start_with(
        config,
        Sinks {
            saver,
            ..Sinks::default()
        },
    )?;

    let interactive = !args.json && std::io::stdout().is_terminal();
    let started = Instant::now();
    let mut last_print = Instant::now();
    let mut printed = 0usize;
    let mut save_failure = None;
    while !stop.load(Ordering::Relaxed)
        && args
            .seconds
            .is_none_or(|s| started.elapsed().as_secs_f64() < s)
    {
        std::thread::sleep(Duration::from_millis(20));
        if let Some(e) = running.save_progress().and_then(|p| p.error()) {
            save_failure = Some(e);
            break;
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            if let Some(p) = running.save_progress() {
                // stderr, so stdout stays the status (or the JSON).
                eprintln!("{}", p.line());
            }
            if args.json {
                continue;
            }
            let stats = running.stats();
            let mut lines = stats.status_lines();
            lines.push(format!("merged clouds: {}", stats.merged_frames));
            let mut out = std::io::stdout().lock();
            if interactive && printed > 0 {
                let _ = write!(out, "\x1b[{printed}A");
            }
            for l in &lines {
                let _ = writeln!(out, "{l}{}", if interactive { "\x1b[K" } else { "" });
            }
            let _ = out.flush();
            printed = lines.len();
        }
    }
    let progress = running.save_progress.clone();
    let stats = running.stop();
    if let Some(p) = progress {
        eprintln!("{}", p.line());
        if let Some(e) = save_failure.or_else(|| p.error()) {
            bail!("{e}");
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&stats).expect("statistics always serialise")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Receive {
        #[command(flatten)]
        receive: ReceiveArgs,
    }

    fn config(args: &[&str]) -> ClientConfig {
        let parsed = Receive::try_parse_from(std::iter::once("pcs").chain(args.iter().copied()))
            .expect("options parse");
        parsed.receive.client_config().expect("valid options")
    }

    #[test]
    fn partial_frames_are_accepted_unless_complete_only() {
        assert!(config(&[]).accept_partial);
        assert!(!config(&["--complete-only"]).accept_partial);
    }
}
