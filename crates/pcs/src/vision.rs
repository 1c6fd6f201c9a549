//! `pcs vision`: robots and ball found in each merged cloud, sent as the
//! league's SSL-Vision detection and geometry packets and as tracker
//! packets; `pcs up` runs it as a sink of its client.

use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use pcs_client::MergedCloud;
use pcs_metrics::{Percentiles, TimeUnit, latency_histogram, now_ns};
use pcs_ssl::Message;
use pcs_vision::eval::{EvalSummary, Evaluation, Scored, TruthFrame};
use pcs_vision::{Perception, Tracker, VisionConfig};
use serde::Serialize;

use crate::client_cmd::{ReceiveArgs, Running, Sinks};

/// Where and how the packets go: shared by `pcs vision` and `pcs up`.
#[derive(Debug, Clone, clap::Args)]
pub struct VisionOptions {
    /// Vision configuration (field, ball, team colours, robot heights) as
    /// TOML; default SSL Humanoid (docs/VISION.md).
    #[arg(long)]
    pub vision_config: Option<PathBuf>,
    /// Use the field and ball the built-in simulator draws instead of the
    /// configuration's (what `pcs up` does for simulated cameras).
    #[arg(long)]
    pub simulated_field: bool,
    /// Group of the SSL-Vision packets (detection and geometry).
    #[arg(long, default_value_t = pcs_ssl::VISION_GROUP)]
    pub vision_group: Ipv4Addr,
    #[arg(long, default_value_t = pcs_ssl::VISION_PORT)]
    pub vision_port: u16,
    /// Port of the tracker packets (same group).
    #[arg(long, default_value_t = pcs_ssl::TRACKER_PORT)]
    pub tracker_port: u16,
    /// Multicast TTL of the packets (1: the local network only).
    #[arg(long, default_value_t = 1)]
    pub vision_ttl: u32,
}

#[derive(Debug, clap::Args)]
pub struct VisionArgs {
    #[command(flatten)]
    pub receive: ReceiveArgs,
    #[command(flatten)]
    pub options: VisionOptions,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// At the end, print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Score the detections against the built-in simulator's match (the
    /// cameras must be `pcs up`'s simulated ones, started together).
    #[arg(long)]
    pub eval: bool,
    /// Score against the ground truth of a recording instead
    /// (`REC.pcsrec.truth.jsonl`, written by `pcs record` of a simulated
    /// camera), for its replay.
    #[arg(long, value_name = "TRUTH.jsonl", conflicts_with = "eval")]
    pub eval_truth: Option<PathBuf>,
    /// With `--eval`: the scene the simulated cameras show (as given to
    /// `pcs up`).
    #[arg(long, value_enum, default_value_t = pcs_acquire::SceneArg::Match, requires = "eval")]
    pub scene: pcs_acquire::SceneArg,
    /// With `--eval`: the simulator's seed (as given to `pcs up`).
    #[arg(long, default_value_t = pcs_sim::SimConfig::DEFAULT_SEED, requires = "eval")]
    pub seed: u64,
}

/// Where the evaluation's truth comes from.
pub enum TruthSource {
    /// The scene the simulated cameras show. The truth of a frame is the
    /// scene at the instant its camera took it, so per camera id a
    /// simulated camera at that camera's shutter phase.
    Simulator {
        config: pcs_sim::SimConfig,
        cameras: std::collections::HashMap<u16, pcs_sim::SimulatedKinect>,
    },
    /// A recording's truth, by frame index.
    Recorded(std::collections::HashMap<u64, TruthFrame>),
}

impl TruthSource {
    /// Reads a `.truth.jsonl` file; a line that is not truth is an error
    /// naming the file and line.
    pub fn load(path: &std::path::Path) -> anyhow::Result<TruthSource> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("--eval-truth {}: cannot read", path.display()))?;
        let mut frames = std::collections::HashMap::new();
        for (i, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let frame = TruthFrame::parse(line).map_err(|e| {
                anyhow::anyhow!("--eval-truth {}: line {}: {e}", path.display(), i + 1)
            })?;
            frames.insert(frame.frame_index, frame);
        }
        if frames.is_empty() {
            bail!("--eval-truth {}: no truth in it", path.display());
        }
        Ok(TruthSource::Recorded(frames))
    }

    /// The truth to score a cloud by whose newest frame is camera
    /// `camera`'s frame `seq`, if there is any.
    fn at(&mut self, camera: u16, seq: u64) -> Option<Scored> {
        match self {
            TruthSource::Simulator { config, cameras } => {
                let camera = match cameras.entry(camera) {
                    std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                    std::collections::hash_map::Entry::Vacant(e) => {
                        // The truth is the same from every position.
                        let position = pcs_sim::SimulatedKinect::paper_camera_with(1, config)?;
                        e.insert(position.with_shutter_phase(pcs_sim::shutter_phase(camera)))
                    }
                };
                Some(
                    pcs_vision::eval::scored_at(seq, |s| {
                        TruthFrame::of(&camera.ground_truth(s)).ok()
                    })
                    .expect("the simulator has truth for every frame")
                    .expect("the simulator's robots have teams"),
                )
            }
            TruthSource::Recorded(frames) => {
                pcs_vision::eval::scored_at(seq, |s| frames.get(&s).cloned())?.ok()
            }
        }
    }
}

impl VisionOptions {
    pub fn load_config(&self) -> anyhow::Result<VisionConfig> {
        let mut c = match &self.vision_config {
            Some(path) => VisionConfig::load(path)?,
            None => VisionConfig::default(),
        };
        if self.simulated_field {
            c = simulator_field(c);
        }
        Ok(c)
    }

    /// The sockets and the perception, ready for clouds.
    pub fn start(
        &self,
        interface: Ipv4Addr,
        eval: Option<TruthSource>,
    ) -> anyhow::Result<VisionRun> {
        let config = self.load_config()?;
        if !self.vision_group.is_multicast() {
            bail!(
                "--vision-group {}: not a multicast group (224.0.0.0/4)",
                self.vision_group
            );
        }
        let vision = pcs_publish::MulticastSender::new(
            self.vision_group,
            self.vision_port,
            interface,
            self.vision_ttl,
        )
        .context("--vision-group/--vision-port")?;
        let tracker = pcs_publish::MulticastSender::new(
            self.vision_group,
            self.tracker_port,
            interface,
            self.vision_ttl,
        )
        .context("--vision-group/--tracker-port")?;
        Ok(VisionRun::new(config, vision, tracker, eval))
    }
}

/// The simulator's paper field, ball and robots (170–190 mm tall).
fn simulator_field(c: VisionConfig) -> VisionConfig {
    VisionConfig {
        ball_diameter_mm: 2.0 * pcs_sim::BALL_RADIUS_MM,
        robot_min_height_mm: 150.0,
        ..c.with_field(&pcs_sim::FIELD)
    }
}

/// Perception, tracker and senders: fed one merged cloud at a time.
pub struct VisionRun {
    perception: Perception,
    tracker: Tracker,
    vision: pcs_publish::MulticastSender,
    tracker_out: pcs_publish::MulticastSender,
    uuid: String,
    frame_number: u32,
    last_geometry: Option<Instant>,
    geometry: Vec<u8>,
    frames: u64,
    packets_sent: u64,
    send_errors: u64,
    robots: u64,
    balls: u64,
    detect_ns: Histogram<u64>,
    capture_to_sent_us: Histogram<u64>,
    eval: Option<(Evaluation, TruthSource)>,
}

/// What `pcs vision --seconds S --json` prints.
#[derive(Debug, Serialize)]
pub struct VisionSummary {
    pub frames: u64,
    pub packets_sent: u64,
    pub send_errors: u64,
    pub robots_mean: f64,
    pub balls_mean: f64,
    pub detect_us: Percentiles,
    pub capture_to_sent_ms: Percentiles,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval: Option<EvalSummary>,
}

impl VisionRun {
    fn new(
        config: VisionConfig,
        vision: pcs_publish::MulticastSender,
        tracker_out: pcs_publish::MulticastSender,
        eval: Option<TruthSource>,
    ) -> VisionRun {
        let geometry = pcs_vision::ssl::geometry_packet(&config).encode_to_vec();
        VisionRun {
            tracker: Tracker::new(config.robots_per_team)
                .with_numbers(config.robot_numbers.clone())
                .with_ball_radius(config.ball_radius_mm()),
            perception: Perception::new(config),
            vision,
            tracker_out,
            // Stays the same while this tracker runs (the protocol's rule);
            // the pid and start time tell runs apart.
            uuid: format!("pcs-{}-{}", std::process::id(), now_ns()),
            frame_number: 0,
            last_geometry: None,
            geometry,
            frames: 0,
            packets_sent: 0,
            send_errors: 0,
            robots: 0,
            balls: 0,
            detect_ns: latency_histogram(TimeUnit::Nanoseconds),
            capture_to_sent_us: latency_histogram(TimeUnit::Microseconds),
            eval: eval.map(|truth| (Evaluation::new(), truth)),
        }
    }

    fn send(&mut self, to: Destination, bytes: &[u8]) {
        let sender = match to {
            Destination::Vision => &self.vision,
            Destination::Tracker => &self.tracker_out,
        };
        match sender.send(bytes) {
            Ok(()) => self.packets_sent += 1,
            Err(_) => self.send_errors += 1,
        }
    }

    /// Geometry when due (at the start, then every 3 s), whether or not any
    /// camera sends.
    pub fn tick(&mut self) {
        if self
            .last_geometry
            .is_none_or(|t| t.elapsed().as_secs_f64() >= pcs_ssl::GEOMETRY_INTERVAL_S)
        {
            self.last_geometry = Some(Instant::now());
            let geometry = std::mem::take(&mut self.geometry);
            self.send(Destination::Vision, &geometry);
            self.geometry = geometry;
        }
    }

    /// Detects, tracks and sends; returns what the viewer draws.
    pub fn on_cloud(&mut self, cloud: &MergedCloud) -> Option<pcs_viewer::DetectionsMessage> {
        self.tick();
        if cloud.frames.is_empty() {
            return None;
        }
        let started = now_ns();
        self.perception.set_ball_motion(
            self.tracker.time_s(),
            self.tracker
                .balls()
                .iter()
                .map(|b| (b.centre_mm, b.velocity_mm_s)),
        );
        let mut detections = self.perception.detect_frames(
            cloud
                .frames
                .iter()
                .map(|f| (f.capture_time_ns as f64 * 1e-9, &f.points)),
        );
        // The newest camera frame in the cloud: balls are brought to its
        // instant; robots move little in a frame interval.
        let capture_ns = cloud
            .frames
            .iter()
            .map(|f| f.capture_time_ns)
            .max()
            .unwrap_or(started);
        let capture_s = capture_ns as f64 * 1e-9;
        let fed = self.tracker.update(capture_s, &mut detections);
        let detected = now_ns();
        let _ = self
            .detect_ns
            .record(detected.saturating_sub(started).max(1));
        let packet = pcs_vision::ssl::detection_packet(
            self.frame_number,
            capture_s,
            now_ns() as f64 * 1e-9,
            &detections,
            &fed,
            &self.tracker,
        );
        self.send(Destination::Vision, &packet.encode_to_vec());
        let sent = now_ns();
        let _ = self
            .capture_to_sent_us
            .record((sent.saturating_sub(capture_ns) / 1000).max(1));
        let tracked = pcs_vision::ssl::tracker_packet(
            &self.uuid,
            self.frame_number,
            capture_s,
            &self.tracker,
        );
        self.send(Destination::Tracker, &tracked.encode_to_vec());
        self.frame_number = self.frame_number.wrapping_add(1);
        self.frames += 1;
        if let Some(d) = packet.detection {
            self.robots += (d.robots_yellow.len() + d.robots_blue.len()) as u64;
            self.balls += d.balls.len() as u64;
        }
        if let Some((eval, truth)) = self.eval.as_mut()
            && let Some((camera, seq)) = newest_frame(cloud)
            && let Some((robots, balls)) = truth.at(camera, seq)
        {
            eval.add(&robots, &balls, &detections, &fed, &self.tracker);
        }
        Some(self.marks(&detections, &fed))
    }

    /// The sent robots (those with a track) and the balls, for the viewer.
    fn marks(
        &self,
        detections: &pcs_vision::Detections,
        fed: &[Option<usize>],
    ) -> pcs_viewer::DetectionsMessage {
        let robots = detections
            .robots
            .iter()
            .zip(fed)
            .filter_map(|(r, t)| {
                let track = self.tracker.robots().get((*t)?)?;
                Some(pcs_viewer::RobotMark {
                    team: match track.team {
                        pcs_vision::Team::Yellow => "yellow",
                        pcs_vision::Team::Blue => "blue",
                    },
                    robot_id: track.robot_id,
                    x_mm: r.position_mm.x,
                    y_mm: r.position_mm.y,
                    heading_rad: r.heading_rad,
                    height_mm: r.height_mm,
                    fallen: r.posture.is_fallen(),
                })
            })
            .collect();
        let balls = detections
            .balls
            .iter()
            .map(|b| pcs_viewer::BallMark {
                x_mm: b.centre_mm.x,
                y_mm: b.centre_mm.y,
                z_mm: b.centre_mm.z,
            })
            .collect();
        pcs_viewer::DetectionsMessage {
            kind: "detections",
            frame_number: self.frame_number.wrapping_sub(1),
            robots,
            balls,
        }
    }

    pub fn summary(&self) -> VisionSummary {
        let per_frame = |n: u64| {
            if self.frames == 0 {
                0.0
            } else {
                n as f64 / self.frames as f64
            }
        };
        VisionSummary {
            frames: self.frames,
            packets_sent: self.packets_sent,
            send_errors: self.send_errors,
            robots_mean: per_frame(self.robots),
            balls_mean: per_frame(self.balls),
            detect_us: Percentiles::of(
                &self.detect_ns,
                TimeUnit::Nanoseconds,
                TimeUnit::Microseconds,
            ),
            capture_to_sent_ms: Percentiles::of(
                &self.capture_to_sent_us,
                TimeUnit::Microseconds,
                TimeUnit::Milliseconds,
            ),
            eval: self.eval.as_ref().map(|(e, _)| e.summary(30.0)),
        }
    }

    /// One line for `pcs up`'s status.
    pub fn status_line(&self) -> String {
        let s = self.summary();
        format!(
            "vision: {} clouds, {:.1} robots and {:.1} balls a cloud, detection p50 {:.0} µs, to {}",
            s.frames,
            s.robots_mean,
            s.balls_mean,
            s.detect_us.p50,
            self.vision.destination()
        )
    }

    pub fn destinations(&self) -> (SocketAddrV4, SocketAddrV4) {
        (self.vision.destination(), self.tracker_out.destination())
    }
}

#[derive(Clone, Copy)]
enum Destination {
    Vision,
    Tracker,
}

/// The camera and frame index of the cloud's newest camera frame: the
/// instant its packet is for.
fn newest_frame(cloud: &MergedCloud) -> Option<(u16, u64)> {
    cloud
        .frames
        .iter()
        .max_by_key(|f| f.capture_time_ns)
        .map(|f| (f.camera_id, u64::from(f.frame_seq)))
}

pub fn run(args: VisionArgs) -> anyhow::Result<()> {
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds {s}: must be a positive number");
    }
    let config = args.receive.client_config()?;
    let truth = match (&args.eval_truth, args.eval) {
        (Some(path), _) => Some(TruthSource::load(path)?),
        (None, true) => {
            let acquire = pcs_acquire::AcquireArgs {
                scene: args.scene,
                seed: args.seed,
                ..pcs_acquire::AcquireArgs::new(1, "eval")
            };
            Some(TruthSource::Simulator {
                config: acquire.sim_config()?,
                cameras: std::collections::HashMap::new(),
            })
        }
        (None, false) => None,
    };
    let vision = Arc::new(Mutex::new(args.options.start(config.interface, truth)?));
    let (to_vision, to_tracker) = vision.lock().expect("not poisoned").destinations();
    let stop = crate::stop_on_signals()?;
    let running = Running::start_with(
        config,
        Sinks {
            vision: Some(Arc::clone(&vision)),
            ..Sinks::default()
        },
    )?;
    eprintln!("pcs vision: detection and geometry to {to_vision}, tracker packets to {to_tracker}");
    let started = Instant::now();
    let mut live_said: Option<bool> = None;
    while !stop.load(std::sync::atomic::Ordering::Relaxed)
        && args
            .seconds
            .is_none_or(|s| started.elapsed().as_secs_f64() < s)
    {
        std::thread::sleep(Duration::from_millis(50));
        vision.lock().expect("not poisoned").tick();
        let stats = running.stats();
        let live = stats.cameras.values().any(|c| c.online);
        if live_said != Some(live) && (live || started.elapsed() > Duration::from_secs(1)) {
            live_said = Some(live);
            if live {
                eprintln!("pcs vision: cameras live, sending detections");
            } else {
                eprintln!(
                    "pcs vision: no camera live: no detection packets (geometry still every {} s)",
                    pcs_ssl::GEOMETRY_INTERVAL_S
                );
            }
        }
    }
    running.stop();
    let summary = vision.lock().expect("not poisoned").summary();
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        eprintln!(
            "pcs vision: {} clouds, {} packets sent, {:.2} robots and {:.2} balls a cloud, detection p50 {:.0} µs p99 {:.0} µs",
            summary.frames,
            summary.packets_sent,
            summary.robots_mean,
            summary.balls_mean,
            summary.detect_us.p50,
            summary.detect_us.p99
        );
    }
    Ok(())
}
