//! `pcs client`: receive the cameras' clouds, merge them, show their health.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::net::{Ipv4Addr, SocketAddrV4};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use pcs_client::{CameraEndpoint, Client, ClientConfig, default_endpoint};

#[derive(Debug, clap::Args)]
pub struct ClientArgs {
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
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// At the end, print the statistics as one JSON object instead of a live status.
    #[arg(long)]
    pub json: bool,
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

/// A client running in the background, its merged clouds consumed.
pub struct Running {
    client: Client,
    merges: Arc<std::sync::atomic::AtomicU64>,
    stop: Arc<AtomicBool>,
    drain: Option<std::thread::JoinHandle<()>>,
}

impl Running {
    pub fn start(endpoints: &[CameraEndpoint], interface: Ipv4Addr) -> anyhow::Result<Running> {
        let mut config = ClientConfig::new(endpoints.to_vec());
        config.interface = interface;
        Self::start_with(config)
    }

    fn start_with(config: ClientConfig) -> anyhow::Result<Running> {
        let client = Client::start(config)?;
        let merges = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let rx = client.merged().clone();
        let drain = {
            let merges = Arc::clone(&merges);
            let stop = Arc::clone(&stop);
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    if rx.recv_timeout(Duration::from_millis(50)).is_ok() {
                        merges.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
        };
        Ok(Running {
            client,
            merges,
            stop,
            drain: Some(drain),
        })
    }

    pub fn summary_line(&self) -> String {
        let stats = self.client.stats();
        format!(
            "client: {} merged clouds ({} consumed)",
            stats.merged_frames,
            self.merges.load(Ordering::Relaxed)
        )
    }

    pub fn stats(&self) -> pcs_client::ClientStats {
        self.client.stats()
    }

    /// Stops the client; returns its final statistics.
    pub fn stop(mut self) -> pcs_client::ClientStats {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(d) = self.drain.take() {
            let _ = d.join();
        }
        let stats = self.client.stats();
        self.client.stop();
        stats
    }
}

pub fn run(args: ClientArgs) -> anyhow::Result<()> {
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds {s}: must be a positive number");
    }
    if args.max_age_ms == 0 {
        bail!("--max-age-ms 0: must be at least 1");
    }
    let mut config = ClientConfig::new(endpoints(&args.cameras, &args.endpoints)?);
    config.interface = args.interface;
    config.max_age = Duration::from_millis(args.max_age_ms);
    let stop = crate::stop_on_signals()?;
    let running = Running::start_with(config)?;

    let interactive = !args.json && std::io::stdout().is_terminal();
    let started = Instant::now();
    let mut last_print = Instant::now();
    let mut printed = 0usize;
    while !stop.load(Ordering::Relaxed)
        && args
            .seconds
            .is_none_or(|s| started.elapsed().as_secs_f64() < s)
    {
        std::thread::sleep(Duration::from_millis(20));
        if !args.json && last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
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
    let stats = running.stop();
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&stats).expect("statistics always serialise")
        );
    }
    Ok(())
}
