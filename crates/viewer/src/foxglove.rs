//! The live Foxglove endpoint: a server of the Foxglove WebSocket protocol
//! (subprotocol `foxglove.websocket.v1`) on loopback unless told otherwise,
//! so Foxglove opens `ws://127.0.0.1:8765` and shows the field.
//!
//! Channels, all `json` with the JSON Schemas of `pcs_formats::foxglove`
//! (the same texts pcs's MCAP files carry): per camera
//! `/pcs/camera<ID>/points` (`foxglove.PointCloud`, frame `field`, metres),
//! the merged cloud `/pcs/points`, the cameras' poses on `/tf`
//! (`foxglove.FrameTransform` field → `camera<ID>`, when known), the field's
//! lines and goals on `/pcs/field` and, when vision runs, robots and balls
//! on `/pcs/detections` (both `foxglove.SceneUpdate`).
//!
//! Each client has a latest-only slot per stream (a camera's cloud, the
//! merged cloud, a camera's pose, …): a slow client skips messages and
//! never holds the caller, who only stores into those slots. Clouds are
//! encoded only while some client subscribes to them, at most `max_hz` a
//! second each. The listener, caps and deadlines are the web viewer's
//! ([`crate::connection`]).
//!
//! Not for: client publishing, parameters, services, assets or time
//! messages (none is advertised in `serverInfo`), protobuf encodings.

use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddr, TcpStream};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

use pcs_client::MergedCloud;
use pcs_formats::foxglove::{
    self as schemas, FRAME_TRANSFORM, POINT_CLOUD, SCENE_UPDATE, scene, schema_text,
};
use pcs_geometry::CameraPose;
use pcs_wire::WirePoint;
use serde::Deserialize;
use tungstenite::{Bytes, Message, Utf8Bytes, WebSocket};

use crate::connection::{self, Gate, Head, Incoming, Keepalive, drain_incoming, lock};
use crate::server::Pacing;
use crate::{DetectionsMessage, ViewerError, http};

/// The WebSocket subprotocol served.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Foxglove's usual port.
pub const DEFAULT_PORT: u16 = 8765;
/// Binary opcode of a message: then subscription id (u32 LE), log time (u64
/// LE ns), payload.
pub const OP_MESSAGE_DATA: u8 = 0x01;
/// Clients send subscribe and unsubscribe messages; larger is refused.
const MAX_INCOMING_MESSAGE_BYTES: usize = 256 * 1024;
const OUTBOX_WAIT: Duration = Duration::from_millis(200);
/// The poses and field are sent again this often (a late subscriber gets
/// them at once from the latest anyway).
const STATIC_INTERVAL: Duration = Duration::from_secs(1);
/// Ball drawn with the viewer page's size (field mm → m).
const BALL_DIAMETER_M: f64 = 0.08;
const ROBOT_RADIUS_M: f64 = 0.07;

/// The topic of a camera's cloud.
pub fn camera_topic(camera: u16) -> String {
    format!("/pcs/camera{camera}/points")
}
pub const MERGED_TOPIC: &str = "/pcs/points";
pub const TF_TOPIC: &str = "/tf";
pub const FIELD_TOPIC: &str = "/pcs/field";
pub const DETECTIONS_TOPIC: &str = "/pcs/detections";
/// The frame clouds, field and detections are in.
pub const FIELD_FRAME: &str = "field";

/// A camera's wire points as (x, y, z) metres and RGBA: what the clouds of
/// the Foxglove channels and of `pcs client --save run.mcap` hold.
pub fn field_points(
    points: &[WirePoint],
) -> impl ExactSizeIterator<Item = ([f32; 3], [u8; 4])> + '_ {
    points.iter().map(|p| {
        let [r, g, b] = p.rgb();
        (
            [
                f32::from(p.x_mm) / 1000.0,
                f32::from(p.y_mm) / 1000.0,
                f32::from(p.z_mm) / 1000.0,
            ],
            [r, g, b, 255],
        )
    })
}

#[derive(Clone, Debug, PartialEq)]
pub struct FoxgloveConfig {
    /// Where to listen; port 0 picks a free one.
    pub addr: SocketAddr,
    /// The cameras whose clouds get a channel each.
    pub cameras: Vec<u16>,
    /// Known poses, sent on `/tf`.
    pub poses: BTreeMap<u16, CameraPose>,
    /// Advertise `/pcs/detections` (vision runs).
    pub detections: bool,
    /// Messages per second of each cloud channel, at most.
    pub max_hz: f64,
    pub max_connections: usize,
    pub max_connections_per_peer: usize,
    /// A client that takes longer to accept one message is dropped.
    pub write_timeout: Duration,
    /// A client silent this long (no message, no pong) is closed.
    pub idle_timeout: Duration,
}

impl Default for FoxgloveConfig {
    fn default() -> Self {
        FoxgloveConfig {
            addr: SocketAddr::from((Ipv4Addr::LOCALHOST, DEFAULT_PORT)),
            cameras: Vec::new(),
            poses: BTreeMap::new(),
            detections: false,
            max_hz: crate::DEFAULT_DISPLAY_HZ,
            max_connections: crate::DEFAULT_MAX_CONNECTIONS,
            max_connections_per_peer: crate::DEFAULT_MAX_CONNECTIONS_PER_PEER,
            write_timeout: Duration::from_secs(5),
            idle_timeout: crate::DEFAULT_WEBSOCKET_IDLE_TIMEOUT,
        }
    }
}

impl FoxgloveConfig {
    pub fn validate(&self) -> Result<(), ViewerError> {
        if !(self.max_hz.is_finite() && self.max_hz > 0.0 && self.max_hz <= 240.0) {
            return Err(ViewerError::Invalid(format!(
                "Foxglove rate {} Hz: must be above 0 and at most 240",
                self.max_hz
            )));
        }
        if !(1..=4096).contains(&self.max_connections)
            || !(1..=4096).contains(&self.max_connections_per_peer)
        {
            return Err(ViewerError::Invalid(format!(
                "Foxglove connections {} (per peer {}): must be 1–4096",
                self.max_connections, self.max_connections_per_peer
            )));
        }
        if self.write_timeout.is_zero() || self.idle_timeout < Duration::from_millis(300) {
            return Err(ViewerError::Invalid(format!(
                "Foxglove write timeout {:?} / idle timeout {:?}: must be positive / at least 300 ms",
                self.write_timeout, self.idle_timeout
            )));
        }
        Ok(())
    }
}

/// One advertised channel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub schema_name: &'static str,
}

/// One message in a stream's slot.
#[derive(Clone)]
struct Msg {
    time_ns: u64,
    json: Bytes,
}

/// What waits for one client: per stream only the newest message.
struct Outbox {
    slot: Mutex<Slot>,
    ready: Condvar,
}

struct Slot {
    pending: Vec<Option<Msg>>,
    closed: bool,
}

impl Outbox {
    fn new(streams: usize) -> Outbox {
        Outbox {
            slot: Mutex::new(Slot {
                pending: vec![None; streams],
                closed: false,
            }),
            ready: Condvar::new(),
        }
    }

    fn put(&self, stream: usize, msg: Msg) {
        if let Some(p) = lock(&self.slot).pending.get_mut(stream) {
            *p = Some(msg);
        }
        self.ready.notify_one();
    }

    fn close(&self) {
        lock(&self.slot).closed = true;
        self.ready.notify_one();
    }

    /// Takes what is waiting (stream index and message), or waits up to
    /// `timeout` for something; `None` once closed.
    fn take(&self, timeout: Duration) -> Option<Vec<(usize, Msg)>> {
        let mut slot = lock(&self.slot);
        if !slot.closed && slot.pending.iter().all(Option::is_none) {
            slot = self
                .ready
                .wait_timeout(slot, timeout)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        if slot.closed {
            return None;
        }
        Some(
            slot.pending
                .iter_mut()
                .enumerate()
                .filter_map(|(i, m)| m.take().map(|m| (i, m)))
                .collect(),
        )
    }
}

/// The streams: each a latest-only slot on one channel.
struct Streams {
    /// Per stream, its channel's index in `channels`.
    channel_of: Vec<usize>,
    cloud: BTreeMap<u16, usize>,
    merged: usize,
    pose: BTreeMap<u16, usize>,
    field: usize,
    detections: Option<usize>,
}

struct Hub {
    config: FoxgloveConfig,
    gate: Arc<Gate>,
    channels: Vec<Channel>,
    streams: Streams,
    server_info: Utf8Bytes,
    advertise: Utf8Bytes,
    /// Per channel, the clients subscribed now: clouds nobody subscribes to
    /// are not encoded.
    subscribers: Vec<AtomicUsize>,
    latest: Mutex<Vec<Option<Msg>>>,
    outboxes: Mutex<Vec<Arc<Outbox>>>,
    encoder: Mutex<Encoder>,
    messages: AtomicU64,
}

/// The publishing side's state: last frame per camera, pacing, buffers.
struct Encoder {
    last_seq: BTreeMap<u16, u32>,
    pacing: Vec<Pacing>,
    static_sent: Option<Instant>,
    data: Vec<u8>,
    json: String,
}

impl Hub {
    fn new(config: FoxgloveConfig) -> Hub {
        let mut channels = Vec::new();
        let mut channel_of = Vec::new();
        let add = |channels: &mut Vec<Channel>, topic: String, schema_name| {
            channels.push(Channel {
                id: channels.len() as u32 + 1,
                topic,
                schema_name,
            });
            channels.len() - 1
        };
        let mut cloud = BTreeMap::new();
        for &camera in &config.cameras {
            let c = add(&mut channels, camera_topic(camera), POINT_CLOUD);
            cloud.insert(camera, channel_of.len());
            channel_of.push(c);
        }
        let c = add(&mut channels, MERGED_TOPIC.into(), POINT_CLOUD);
        let merged = channel_of.len();
        channel_of.push(c);
        let mut pose = BTreeMap::new();
        if !config.poses.is_empty() {
            let c = add(&mut channels, TF_TOPIC.into(), FRAME_TRANSFORM);
            for &camera in config.poses.keys() {
                pose.insert(camera, channel_of.len());
                channel_of.push(c);
            }
        }
        let c = add(&mut channels, FIELD_TOPIC.into(), SCENE_UPDATE);
        let field = channel_of.len();
        channel_of.push(c);
        let detections = config.detections.then(|| {
            let c = add(&mut channels, DETECTIONS_TOPIC.into(), SCENE_UPDATE);
            channel_of.push(c);
            channel_of.len() - 1
        });
        let advertise = serde_json::json!({
            "op": "advertise",
            "channels": channels.iter().map(|c| serde_json::json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": "json",
                "schemaName": c.schema_name,
                "schema": schema_text(c.schema_name).unwrap_or_default(),
                "schemaEncoding": "jsonschema",
            })).collect::<Vec<_>>(),
        });
        let server_info = serde_json::json!({
            "op": "serverInfo",
            "name": concat!("pcs ", env!("CARGO_PKG_VERSION")),
            "capabilities": [],
            "metadata": {},
            "sessionId": format!("{}", wall_ns()),
        });
        let streams = channel_of.len();
        let gate = Arc::new(Gate::new(
            config.max_connections,
            config.max_connections_per_peer,
            config.write_timeout,
        ));
        let interval = Duration::from_secs_f64(1.0 / config.max_hz);
        let hub = Hub {
            gate,
            subscribers: channels.iter().map(|_| AtomicUsize::new(0)).collect(),
            channels,
            streams: Streams {
                channel_of,
                cloud,
                merged,
                pose,
                field,
                detections,
            },
            server_info: Utf8Bytes::from(server_info.to_string()),
            advertise: Utf8Bytes::from(advertise.to_string()),
            latest: Mutex::new(vec![None; streams]),
            outboxes: Mutex::default(),
            encoder: Mutex::new(Encoder {
                last_seq: BTreeMap::new(),
                pacing: (0..streams).map(|_| Pacing::new(interval)).collect(),
                static_sent: None,
                data: Vec::new(),
                json: String::new(),
            }),
            messages: AtomicU64::new(0),
            config,
        };
        hub.publish_static(wall_ns());
        hub
    }

    fn wanted(&self, stream: usize) -> bool {
        self.streams
            .channel_of
            .get(stream)
            .and_then(|&c| self.subscribers.get(c))
            .is_some_and(|n| n.load(Ordering::Relaxed) > 0)
    }

    fn put(&self, stream: usize, msg: Msg) {
        if let Some(l) = lock(&self.latest).get_mut(stream) {
            *l = Some(msg.clone());
        }
        self.messages.fetch_add(1, Ordering::Relaxed);
        for outbox in lock(&self.outboxes).iter() {
            outbox.put(stream, msg.clone());
        }
    }

    /// The poses and the field, stamped `time_ns`.
    fn publish_static(&self, time_ns: u64) {
        for (camera, &stream) in &self.streams.pose {
            let Some(pose) = self.config.poses.get(camera) else {
                continue;
            };
            let iso = pose.field_from_camera;
            let t = iso.translation.vector / 1000.0;
            let q = iso.rotation;
            let json = schemas::frame_transform(
                time_ns,
                FIELD_FRAME,
                &format!("camera{camera}"),
                [t.x, t.y, t.z],
                [q.i, q.j, q.k, q.w],
            );
            self.put(
                stream,
                Msg {
                    time_ns,
                    json: Bytes::from(json),
                },
            );
        }
        self.put(
            self.streams.field,
            Msg {
                time_ns,
                json: Bytes::from(field_scene(time_ns).to_json()),
            },
        );
    }

    fn publish_cloud(&self, cloud: &MergedCloud) {
        let now = Instant::now();
        let mut enc = lock(&self.encoder);
        let newest_ns = cloud.frames.iter().map(|f| f.capture_time_ns).max();
        if let Some(t) = newest_ns
            && enc
                .static_sent
                .is_none_or(|s| now.duration_since(s) >= STATIC_INTERVAL)
        {
            enc.static_sent = Some(now);
            self.publish_static(t);
        }
        let Encoder {
            last_seq,
            pacing,
            data,
            json,
            ..
        } = &mut *enc;
        for frame in &cloud.frames {
            if last_seq.insert(frame.camera_id, frame.frame_seq) == Some(frame.frame_seq) {
                continue;
            }
            let Some(&stream) = self.streams.cloud.get(&frame.camera_id) else {
                continue;
            };
            if !self.wanted(stream) || !pacing.get_mut(stream).is_some_and(|p| p.due(now)) {
                continue;
            }
            schemas::point_data(field_points(&frame.points), data);
            schemas::point_cloud(json, FIELD_FRAME, frame.capture_time_ns, data);
            self.put(
                stream,
                Msg {
                    time_ns: frame.capture_time_ns,
                    json: Bytes::from(json.clone().into_bytes()),
                },
            );
        }
        let stream = self.streams.merged;
        if let Some(time_ns) = newest_ns
            && self.wanted(stream)
            && pacing.get_mut(stream).is_some_and(|p| p.due(now))
        {
            let points = cloud.frames.iter().flat_map(|f| field_points(&f.points));
            schemas::point_data(Counted(points, cloud.point_count()), data);
            schemas::point_cloud(json, FIELD_FRAME, time_ns, data);
            self.put(
                stream,
                Msg {
                    time_ns,
                    json: Bytes::from(json.clone().into_bytes()),
                },
            );
        }
    }

    fn publish_detections(&self, detections: &DetectionsMessage) {
        let Some(stream) = self.streams.detections else {
            return;
        };
        let time_ns = wall_ns();
        self.put(
            stream,
            Msg {
                time_ns,
                json: Bytes::from(detections_scene(detections, time_ns).to_json()),
            },
        );
    }

    fn shut_down(&self) {
        self.gate.shut_down();
        for outbox in lock(&self.outboxes).iter() {
            outbox.close();
        }
    }
}

/// An iterator with its length told (a chain of the cameras' points).
struct Counted<I>(I, usize);

impl<I: Iterator> Iterator for Counted<I> {
    type Item = I::Item;
    fn next(&mut self) -> Option<I::Item> {
        let item = self.0.next()?;
        self.1 = self.1.saturating_sub(1);
        Some(item)
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.1, Some(self.1))
    }
}

impl<I: Iterator> ExactSizeIterator for Counted<I> {}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> scene::Color {
    scene::Color { r, g, b, a }
}

fn v3(x: f64, y: f64, z: f64) -> scene::Vector3 {
    scene::Vector3 { x, y, z }
}

/// The field's lines and goals as one entity (white line list, metres).
pub fn field_scene(time_ns: u64) -> scene::SceneUpdate {
    let d = crate::field::drawing();
    let mut points = Vec::new();
    for [x0, y0, x1, y1] in d.floor_segments_mm {
        points.push(v3(x0 / 1000.0, y0 / 1000.0, 0.0));
        points.push(v3(x1 / 1000.0, y1 / 1000.0, 0.0));
    }
    for [x0, y0, z0, x1, y1, z1] in d.goal_segments_mm {
        points.push(v3(x0 / 1000.0, y0 / 1000.0, z0 / 1000.0));
        points.push(v3(x1 / 1000.0, y1 / 1000.0, z1 / 1000.0));
    }
    let mut entity = scene::SceneEntity::new(time_ns, FIELD_FRAME, "field");
    entity.lines.push(scene::LinePrimitive {
        kind: 2,
        pose: scene::Pose::at(0.0, 0.0, 0.0, 0.0),
        thickness: d.line_width_mm / 1000.0,
        scale_invariant: false,
        points,
        color: rgba(1.0, 1.0, 1.0, 1.0),
        colors: Vec::new(),
        indices: Vec::new(),
    });
    scene::SceneUpdate {
        deletions: Vec::new(),
        entities: vec![entity],
    }
}

/// Robots (a cylinder of their height, a heading arrow and their number;
/// a box on the floor when fallen) and balls (spheres) as one entity that
/// each update replaces.
pub fn detections_scene(m: &DetectionsMessage, time_ns: u64) -> scene::SceneUpdate {
    let mut entity = scene::SceneEntity::new(time_ns, FIELD_FRAME, "detections");
    for r in &m.robots {
        let colour = match r.team {
            "yellow" => rgba(1.0, 0.85, 0.0, 0.6),
            "blue" => rgba(0.1, 0.35, 1.0, 0.6),
            _ => rgba(1.0, 1.0, 1.0, 0.6),
        };
        let (x, y) = (r.x_mm / 1000.0, r.y_mm / 1000.0);
        let h = (r.height_mm / 1000.0).max(0.02);
        if r.fallen {
            let (s, c) = r.heading_rad.sin_cos();
            entity.cubes.push(scene::SizedPrimitive {
                pose: scene::Pose::at(x + c * h / 2.0, y + s * h / 2.0, 0.03, r.heading_rad),
                size: v3(h, 0.12, 0.06),
                color: colour,
            });
        } else {
            entity.cylinders.push(scene::CylinderPrimitive {
                pose: scene::Pose::at(x, y, h / 2.0, 0.0),
                size: v3(2.0 * ROBOT_RADIUS_M, 2.0 * ROBOT_RADIUS_M, h),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: colour,
            });
        }
        let z = if r.fallen { 0.07 } else { h + 0.01 };
        entity.arrows.push(scene::ArrowPrimitive {
            pose: scene::Pose::at(x, y, z, r.heading_rad),
            shaft_length: 0.15,
            shaft_diameter: 0.02,
            head_length: 0.05,
            head_diameter: 0.05,
            color: scene::Color { a: 1.0, ..colour },
        });
        entity.texts.push(scene::TextPrimitive {
            pose: scene::Pose::at(x, y, z + 0.14, 0.0),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: rgba(1.0, 1.0, 1.0, 1.0),
            text: format!("{} {}", r.team, r.robot_id),
        });
    }
    for b in &m.balls {
        entity.spheres.push(scene::SizedPrimitive {
            pose: scene::Pose::at(b.x_mm / 1000.0, b.y_mm / 1000.0, b.z_mm / 1000.0, 0.0),
            size: v3(BALL_DIAMETER_M, BALL_DIAMETER_M, BALL_DIAMETER_M),
            color: rgba(1.0, 0.48, 0.0, 1.0),
        });
    }
    scene::SceneUpdate {
        deletions: Vec::new(),
        entities: vec![entity],
    }
}

/// A client's `op` messages that pcs answers.
#[derive(Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ClientOp {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    Unsubscribe {
        #[serde(rename = "subscriptionIds")]
        subscription_ids: Vec<u32>,
    },
}

#[derive(Deserialize)]
struct Subscription {
    id: u32,
    #[serde(rename = "channelId")]
    channel_id: u32,
}

fn status(level: u8, message: &str) -> Message {
    Message::Text(Utf8Bytes::from(
        serde_json::json!({"op": "status", "level": level, "message": message}).to_string(),
    ))
}

/// One client's subscriptions: channel index → subscription id.
#[derive(Default)]
struct Subscriptions {
    by_channel: BTreeMap<usize, u32>,
}

impl Subscriptions {
    /// Applies one client message; returns the status to answer with (an
    /// error the client made) and the channels newly subscribed.
    fn apply(&mut self, hub: &Hub, text: &str) -> (Option<Message>, Vec<usize>) {
        let op: ClientOp = match serde_json::from_str(text) {
            Ok(op) => op,
            Err(e) => {
                let known = serde_json::from_str::<serde_json::Value>(text)
                    .ok()
                    .and_then(|v| v.get("op").and_then(|o| o.as_str()).map(str::to_owned));
                let why = match known {
                    Some(op) if op != "subscribe" && op != "unsubscribe" => {
                        format!("op {op:?} is not supported by pcs")
                    }
                    _ => format!("message not understood: {e}"),
                };
                return (Some(status(2, &why)), Vec::new());
            }
        };
        let mut problems = Vec::new();
        let mut added = Vec::new();
        match op {
            ClientOp::Subscribe { subscriptions } => {
                for s in subscriptions {
                    let Some(channel) = hub.channels.iter().position(|c| c.id == s.channel_id)
                    else {
                        problems.push(format!("channel {} is not advertised", s.channel_id));
                        continue;
                    };
                    if self.by_channel.values().any(|&id| id == s.id) {
                        problems.push(format!("subscription id {} is in use", s.id));
                        continue;
                    }
                    if self.by_channel.insert(channel, s.id).is_none() {
                        if let Some(n) = hub.subscribers.get(channel) {
                            n.fetch_add(1, Ordering::Relaxed);
                        }
                        added.push(channel);
                    }
                }
            }
            ClientOp::Unsubscribe { subscription_ids } => {
                for id in subscription_ids {
                    let Some(channel) = self
                        .by_channel
                        .iter()
                        .find(|&(_, &s)| s == id)
                        .map(|(&c, _)| c)
                    else {
                        problems.push(format!("subscription {id} does not exist"));
                        continue;
                    };
                    self.by_channel.remove(&channel);
                    if let Some(n) = hub.subscribers.get(channel) {
                        n.fetch_sub(1, Ordering::Relaxed);
                    }
                }
            }
        }
        let answer = (!problems.is_empty()).then(|| status(1, &problems.join("; ")));
        (answer, added)
    }

    fn release(&self, hub: &Hub) {
        for &channel in self.by_channel.keys() {
            if let Some(n) = hub.subscribers.get(channel) {
                n.fetch_sub(1, Ordering::Relaxed);
            }
        }
    }
}

/// A message data frame: opcode, subscription id, log time, payload.
pub fn message_data(subscription: u32, time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + payload.len());
    out.push(OP_MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&time_ns.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

fn handle(hub: &Hub, id: u64, stream: TcpStream) {
    let (stream, request) = match hub.gate.read_head(id, stream) {
        Head::Gone => return,
        Head::Answered(mut stream) => {
            http::close_gracefully(&mut stream);
            return;
        }
        Head::Request(stream, request) => (stream, request),
    };
    let Some(mut ws) = connection::accept_websocket(
        stream,
        request,
        Some(SUBPROTOCOL),
        MAX_INCOMING_MESSAGE_BYTES,
    ) else {
        return;
    };
    let outbox = Arc::new(Outbox::new(hub.streams.channel_of.len()));
    lock(&hub.outboxes).push(Arc::clone(&outbox));
    if hub.gate.stopped() {
        outbox.close();
    }
    let mut subscriptions = Subscriptions::default();
    serve_client(hub, &mut ws, &outbox, &mut subscriptions);
    subscriptions.release(hub);
    lock(&hub.outboxes).retain(|o| !Arc::ptr_eq(o, &outbox));
}

fn serve_client(
    hub: &Hub,
    ws: &mut WebSocket<TcpStream>,
    outbox: &Outbox,
    subscriptions: &mut Subscriptions,
) {
    if ws.send(Message::Text(hub.server_info.clone())).is_err()
        || ws.send(Message::Text(hub.advertise.clone())).is_err()
    {
        return;
    }
    let mut keepalive = Keepalive::new(hub.config.idle_timeout);
    loop {
        let Some(waiting) = outbox.take(OUTBOX_WAIT) else {
            let _ = ws.close(None);
            let _ = ws.flush();
            return;
        };
        if !keepalive.check(ws) {
            return;
        }
        for (stream, msg) in waiting {
            let Some(&channel) = hub.streams.channel_of.get(stream) else {
                continue;
            };
            let Some(&sub) = subscriptions.by_channel.get(&channel) else {
                continue;
            };
            let frame = message_data(sub, msg.time_ns, &msg.json);
            if ws.send(Message::Binary(Bytes::from(frame))).is_err() {
                return;
            }
        }
        let mut answers = Vec::new();
        let incoming = drain_incoming(ws, |m| match m {
            Message::Text(text) => {
                let (answer, added) = subscriptions.apply(hub, text.as_str());
                answers.extend(answer);
                // A new subscriber gets the latest of its streams at once.
                let latest = lock(&hub.latest);
                for (stream, &c) in hub.streams.channel_of.iter().enumerate() {
                    if added.contains(&c)
                        && let Some(Some(msg)) = latest.get(stream)
                    {
                        outbox.put(stream, msg.clone());
                    }
                }
            }
            _ => answers.push(status(2, "pcs takes no binary messages from clients")),
        });
        for answer in answers {
            if ws.send(answer).is_err() {
                return;
            }
        }
        match incoming {
            Incoming::Nothing => {}
            Incoming::Heard => keepalive.heard(),
            Incoming::Closing => {
                let _ = ws.flush();
                return;
            }
            Incoming::Broken => return,
        }
    }
}

/// A running Foxglove server. Dropping it stops it.
pub struct FoxgloveServer {
    hub: Arc<Hub>,
    listening: connection::Listening,
}

impl FoxgloveServer {
    pub fn start(config: FoxgloveConfig) -> Result<FoxgloveServer, ViewerError> {
        config.validate()?;
        let addr = config.addr;
        let hub = Arc::new(Hub::new(config));
        let conn_hub = Arc::clone(&hub);
        let listening = connection::Listening::start(
            addr,
            Arc::clone(&hub.gate),
            "pcs-foxglove",
            Arc::new(move |id, stream| handle(&conn_hub, id, stream)),
        )?;
        Ok(FoxgloveServer { hub, listening })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.listening.local_addr
    }

    /// What Foxglove connects to, e.g. `ws://127.0.0.1:8765`.
    pub fn url(&self) -> String {
        format!("ws://{}", self.listening.local_addr)
    }

    pub fn channels(&self) -> &[Channel] {
        &self.hub.channels
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        lock(&self.hub.outboxes).len()
    }

    /// Messages put into the clients' slots so far.
    pub fn messages(&self) -> u64 {
        self.hub.messages.load(Ordering::Relaxed)
    }

    /// Call with every merged cloud: each camera's new frame and the merged
    /// cloud go to the clients subscribed to them, the poses and the field
    /// about once a second.
    pub fn publish_cloud(&self, cloud: &MergedCloud) {
        self.hub.publish_cloud(cloud);
    }

    /// Call with the robots and balls of a merged cloud.
    pub fn publish_detections(&self, detections: &DetectionsMessage) {
        self.hub.publish_detections(detections);
    }

    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.hub.shut_down();
        self.listening.join();
    }
}

impl Drop for FoxgloveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl std::fmt::Debug for FoxgloveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveServer")
            .field("local_addr", &self.listening.local_addr)
            .field("clients", &self.clients())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_data_frame_is_opcode_subscription_time_payload() {
        let frame = message_data(7, 0x0102_0304_0506_0708, b"{}");
        assert_eq!(
            frame,
            [
                0x01, 7, 0, 0, 0, 0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, b'{', b'}'
            ]
        );
    }

    fn hub() -> Hub {
        Hub::new(FoxgloveConfig {
            cameras: vec![1, 2],
            poses: [(
                1,
                CameraPose {
                    field_from_camera: nalgebra::Isometry3::identity(),
                },
            )]
            .into_iter()
            .collect(),
            ..FoxgloveConfig::default()
        })
    }

    #[test]
    fn channels_are_the_cameras_the_merged_cloud_tf_and_field() {
        let hub = hub();
        let topics: Vec<_> = hub.channels.iter().map(|c| c.topic.as_str()).collect();
        assert_eq!(
            topics,
            [
                "/pcs/camera1/points",
                "/pcs/camera2/points",
                "/pcs/points",
                "/tf",
                "/pcs/field"
            ]
        );
        let ids: Vec<_> = hub.channels.iter().map(|c| c.id).collect();
        assert_eq!(ids, [1, 2, 3, 4, 5]);
        // The pose and field are there for the first subscriber.
        let latest = lock(&hub.latest);
        assert!(latest[hub.streams.pose[&1]].is_some());
        assert!(latest[hub.streams.field].is_some());
    }

    #[test]
    fn subscriptions_are_checked_and_counted() {
        let hub = hub();
        let mut subs = Subscriptions::default();
        let (answer, added) = subs.apply(
            &hub,
            r#"{"op":"subscribe","subscriptions":[{"id":5,"channelId":1},{"id":6,"channelId":99}]}"#,
        );
        assert_eq!(added, [0]);
        assert!(matches!(answer, Some(Message::Text(t)) if t.as_str().contains("channel 99")));
        assert_eq!(hub.subscribers[0].load(Ordering::Relaxed), 1);
        let (answer, _) = subs.apply(
            &hub,
            r#"{"op":"subscribe","subscriptions":[{"id":5,"channelId":2}]}"#,
        );
        assert!(matches!(answer, Some(Message::Text(t)) if t.as_str().contains("in use")));
        let (answer, _) = subs.apply(&hub, r#"{"op":"unsubscribe","subscriptionIds":[5]}"#);
        assert!(answer.is_none());
        assert_eq!(hub.subscribers[0].load(Ordering::Relaxed), 0);
        let (answer, _) = subs.apply(&hub, r#"{"op":"getParameters","parameterNames":[]}"#);
        assert!(matches!(answer, Some(Message::Text(t)) if t.as_str().contains("not supported")));
    }

    #[test]
    fn an_outbox_keeps_the_latest_of_each_stream() {
        let o = Outbox::new(3);
        let msg = |t| Msg {
            time_ns: t,
            json: Bytes::new(),
        };
        o.put(0, msg(1));
        o.put(0, msg(2));
        o.put(2, msg(3));
        let got: Vec<_> = o
            .take(Duration::ZERO)
            .expect("open")
            .into_iter()
            .map(|(s, m)| (s, m.time_ns))
            .collect();
        assert_eq!(got, [(0, 2), (2, 3)]);
        o.close();
        assert!(o.take(Duration::ZERO).is_none());
    }

    fn merged(seq: u32, points: usize) -> MergedCloud {
        MergedCloud {
            merged_at_ns: u64::from(seq),
            frames: vec![pcs_client::CameraFrame {
                camera_id: 1,
                frame_seq: seq,
                capture_time_ns: 1_000 + u64::from(seq),
                sent_time_ns: 0,
                completed_ns: 0,
                points_in_frame: points as u32,
                points: (0..points)
                    .map(|i| WirePoint::new(i as i16, seq as i16, 100, 0x7fff))
                    .collect(),
            }],
        }
    }

    fn server(max_hz: f64) -> FoxgloveServer {
        FoxgloveServer::start(FoxgloveConfig {
            addr: "127.0.0.1:0".parse().expect("address"),
            cameras: vec![1],
            max_hz,
            ..FoxgloveConfig::default()
        })
        .expect("starts on a free port")
    }

    type Client = WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>;

    fn connect(server: &FoxgloveServer) -> Client {
        use tungstenite::client::IntoClientRequest;
        let mut request = server.url().into_client_request().expect("request");
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            SUBPROTOCOL.parse().expect("header"),
        );
        let (mut ws, _) = tungstenite::connect(request).expect("connects");
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
            s.set_read_timeout(Some(Duration::from_millis(500)))
                .expect("timeout");
        }
        for op in ["serverInfo", "advertise"] {
            match ws.read().expect("a message") {
                Message::Text(t) => assert!(t.as_str().contains(&format!("\"op\":\"{op}\""))),
                other => panic!("{other:?}"),
            }
        }
        ws
    }

    /// Message data frames until nothing comes for the read timeout:
    /// (subscription, log time).
    fn drain(ws: &mut Client) -> Vec<(u32, u64)> {
        let mut got = Vec::new();
        while let Ok(m) = ws.read() {
            if let Message::Binary(b) = m {
                let sub = u32::from_le_bytes(b[1..5].try_into().expect("4 bytes"));
                let t = u64::from_le_bytes(b[5..13].try_into().expect("8 bytes"));
                got.push((sub, t));
            }
        }
        got
    }

    fn subscribe(ws: &mut Client, id: u32, channel: u32) {
        ws.send(Message::Text(Utf8Bytes::from(format!(
            r#"{{"op":"subscribe","subscriptions":[{{"id":{id},"channelId":{channel}}}]}}"#
        ))))
        .expect("sent");
    }

    #[test]
    fn a_handshake_without_the_subprotocol_is_refused() {
        use std::io::{Read, Write};
        let server = server(30.0);
        let mut s = TcpStream::connect(server.local_addr()).expect("connects");
        s.write_all(
            b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
              Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
        )
        .expect("written");
        let mut answer = String::new();
        let _ = s.read_to_string(&mut answer);
        assert!(answer.starts_with("HTTP/1.1 400"), "{answer}");
        assert!(answer.contains(SUBPROTOCOL), "{answer}");
    }

    #[test]
    fn only_subscribed_channels_are_sent_until_unsubscribed() {
        let server = server(240.0);
        let mut ws = connect(&server);
        server.publish_cloud(&merged(1, 10));
        assert!(drain(&mut ws).is_empty(), "nothing before a subscription");
        subscribe(&mut ws, 42, 1);
        // The subscription is seen within the outbox wait.
        std::thread::sleep(Duration::from_millis(300));
        server.publish_cloud(&merged(2, 10));
        assert_eq!(drain(&mut ws), [(42, 1_002)]);
        ws.send(Message::Text(Utf8Bytes::from(
            r#"{"op":"unsubscribe","subscriptionIds":[42]}"#,
        )))
        .expect("sent");
        std::thread::sleep(Duration::from_millis(300));
        server.publish_cloud(&merged(3, 10));
        assert!(drain(&mut ws).is_empty(), "nothing after unsubscribing");
    }

    #[test]
    fn a_client_that_reads_nothing_gets_the_newest_cloud_not_a_queue() {
        let server = server(240.0);
        let mut ws = connect(&server);
        subscribe(&mut ws, 1, 1);
        std::thread::sleep(Duration::from_millis(300));
        // 300 clouds of 20 000 points (about 430 kB of JSON each) while the
        // client reads nothing: far more than the socket buffers hold.
        for seq in 0..300 {
            server.publish_cloud(&merged(seq, 20_000));
            std::thread::sleep(Duration::from_millis(5));
        }
        let got = drain(&mut ws);
        assert!(got.len() < 100, "{} of 300 clouds queued", got.len());
        assert_eq!(got.last(), Some(&(1, 1_299)), "the newest cloud arrives");
    }
}
