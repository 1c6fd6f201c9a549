//! MCAP files (<https://mcap.dev>) with Foxglove's message schemas, through
//! the ecosystem's `mcap` crate: what pcs writes (`pcs client --save
//! run.mcap`, `pcs record --format mcap`, `pcs export` of a recording) and
//! the depth images it reads back (`pcs acquire --source mcap`).
//!
//! Written messages are JSON with a JSON Schema (`foxglove.PointCloud`,
//! `foxglove.RawImage`, `foxglove.CameraCalibration`,
//! `foxglove.FrameTransform`; schemas and encoders in [`crate::foxglove`],
//! shared with the live Foxglove server), in zstd-compressed chunks with a summary, so
//! Foxglove and `mcap` readers in any language open them without a
//! protobuf descriptor. Read images are ROS 2 `sensor_msgs/msg/Image` +
//! `sensor_msgs/msg/CameraInfo` in CDR ([`crate::cdr`]) or pcs's own
//! `foxglove.RawImage` / `foxglove.CameraCalibration` JSON.
//!
//! Not for: Foxglove live streaming (`pcs-viewer`), protobuf or ROS 1 messages, seeking
//! (files are read front to back, so a truncated file still plays every
//! message before the cut).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use base64::Engine as _;

use crate::{cdr, foxglove};

pub use crate::foxglove::{
    CAMERA_CALIBRATION, FRAME_TRANSFORM, POINT_CLOUD, POINT_STRIDE, RAW_IMAGE, SCENE_UPDATE,
    schema_text,
};
/// ROS 2 message types read (CDR).
pub const ROS_IMAGE: &str = "sensor_msgs/msg/Image";
pub const ROS_CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";

/// An MCAP problem, naming the file and where in it.
#[derive(Debug, thiserror::Error)]
pub enum McapError {
    #[error("{}: cannot {action}: {source}", file.display())]
    Io {
        file: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {what}: {source}", file.display())]
    Mcap {
        file: PathBuf,
        /// Where: "writing", or "message N (after topic T)".
        what: String,
        #[source]
        source: ::mcap::McapError,
    },
    #[error("{}: topic {topic}, message {index}: {why}", file.display())]
    Message {
        file: PathBuf,
        topic: String,
        /// Index of the message in the file, from 0.
        index: u64,
        why: String,
    },
}

/// Counts the bytes that reach the file.
struct Counting<W> {
    inner: W,
    at: u64,
    end: u64,
    /// `end`, readable while the writer owns this.
    shared: Arc<std::sync::atomic::AtomicU64>,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.at += n as u64;
        self.end = self.end.max(self.at);
        self.shared
            .store(self.end, std::sync::atomic::Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Counting<W> {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.at = self.inner.seek(pos)?;
        self.end = self.end.max(self.at);
        Ok(self.at)
    }
}

/// Writes Foxglove messages to a chunked, zstd-compressed MCAP file.
pub struct McapWriter {
    path: PathBuf,
    writer: ::mcap::Writer<Counting<BufWriter<File>>>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, (u16, u32)>,
    messages: u64,
    encoded: String,
    data: Vec<u8>,
    bytes: Arc<std::sync::atomic::AtomicU64>,
}

impl McapWriter {
    /// Creates `path` (refused if it exists unless `overwrite`).
    pub fn create(path: impl AsRef<Path>, overwrite: bool) -> Result<McapWriter, McapError> {
        let path = path.as_ref().to_path_buf();
        let mut options = std::fs::OpenOptions::new();
        options.write(true);
        if overwrite {
            options.create(true).truncate(true);
        } else {
            options.create_new(true);
        }
        let file = options.open(&path).map_err(|source| McapError::Io {
            file: path.clone(),
            action: "create",
            source,
        })?;
        let bytes = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let out = Counting {
            inner: BufWriter::with_capacity(1 << 20, file),
            at: 0,
            end: 0,
            shared: Arc::clone(&bytes),
        };
        let writer = ::mcap::WriteOptions::new()
            .profile("")
            .library(concat!("pcs ", env!("CARGO_PKG_VERSION")))
            .compression(Some(::mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(4 << 20))
            .create(out)
            .map_err(|source| McapError::Mcap {
                file: path.clone(),
                what: "writing the header".into(),
                source,
            })?;
        Ok(McapWriter {
            path,
            writer,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            messages: 0,
            encoded: String::new(),
            data: Vec::new(),
            bytes,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes written to the file so far (compressed chunks are written
    /// when full).
    pub fn bytes(&self) -> u64 {
        self.bytes.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn fail(&self, source: ::mcap::McapError) -> McapError {
        McapError::Mcap {
            file: self.path.clone(),
            what: "writing".into(),
            source,
        }
    }

    fn write(
        &mut self,
        topic: &str,
        schema: &'static str,
        time_ns: u64,
        json: &[u8],
    ) -> Result<(), McapError> {
        let (channel, sequence) = match self.channels.get_mut(topic) {
            Some((id, seq)) => {
                *seq += 1;
                (*id, *seq)
            }
            None => {
                let schema_id = match self.schemas.get(schema) {
                    Some(&id) => id,
                    None => {
                        let text = schema_text(schema).unwrap_or_default();
                        let id = self
                            .writer
                            .add_schema(schema, "jsonschema", text.as_bytes())
                            .map_err(|e| self.fail(e))?;
                        self.schemas.insert(schema, id);
                        id
                    }
                };
                let id = self
                    .writer
                    .add_channel(schema_id, topic, "json", &BTreeMap::new())
                    .map_err(|e| self.fail(e))?;
                self.channels.insert(topic.to_owned(), (id, 0));
                (id, 0)
            }
        };
        self.writer
            .write_to_known_channel(
                &::mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence,
                    log_time: time_ns,
                    publish_time: time_ns,
                },
                json,
            )
            .map_err(|e| self.fail(e))?;
        self.messages += 1;
        Ok(())
    }

    /// One message of `schema` (a name [`schema_text`] knows) as JSON on
    /// `topic`, its log and publish time `time_ns`.
    pub fn json(
        &mut self,
        topic: &str,
        schema: &'static str,
        time_ns: u64,
        json: &str,
    ) -> Result<(), McapError> {
        self.write(topic, schema, time_ns, json.as_bytes())
    }

    /// One `foxglove.PointCloud`: `points` are (x, y, z) metres in
    /// `frame_id` and RGBA.
    pub fn point_cloud(
        &mut self,
        topic: &str,
        frame_id: &str,
        time_ns: u64,
        points: impl ExactSizeIterator<Item = ([f32; 3], [u8; 4])>,
    ) -> Result<(), McapError> {
        foxglove::point_data(points, &mut self.data);
        let mut s = std::mem::take(&mut self.encoded);
        foxglove::point_cloud(&mut s, frame_id, time_ns, &self.data);
        let written = self.write(topic, POINT_CLOUD, time_ns, s.as_bytes());
        self.encoded = s;
        written
    }

    /// One `foxglove.RawImage`.
    pub fn raw_image(
        &mut self,
        topic: &str,
        frame_id: &str,
        time_ns: u64,
        layout: foxglove::ImageLayout,
        data: &[u8],
    ) -> Result<(), McapError> {
        let mut s = std::mem::take(&mut self.encoded);
        foxglove::raw_image(&mut s, frame_id, time_ns, layout, data);
        let written = self.write(topic, RAW_IMAGE, time_ns, s.as_bytes());
        self.encoded = s;
        written
    }

    /// One `foxglove.CameraCalibration` of a pinhole camera without
    /// distortion.
    pub fn camera_calibration(
        &mut self,
        topic: &str,
        frame_id: &str,
        time_ns: u64,
        width: u32,
        height: u32,
        intrinsics: [f64; 4],
    ) -> Result<(), McapError> {
        let json = foxglove::camera_calibration(frame_id, time_ns, width, height, intrinsics);
        self.write(topic, CAMERA_CALIBRATION, time_ns, json.as_bytes())
    }

    /// One `foxglove.FrameTransform`: `child` in `parent`, translation in
    /// metres, rotation a unit quaternion (x, y, z, w).
    pub fn frame_transform(
        &mut self,
        topic: &str,
        time_ns: u64,
        parent: &str,
        child: &str,
        translation: [f64; 3],
        rotation: [f64; 4],
    ) -> Result<(), McapError> {
        let json = foxglove::frame_transform(time_ns, parent, child, translation, rotation);
        self.write(topic, FRAME_TRANSFORM, time_ns, json.as_bytes())
    }

    /// Writes the last chunk and the summary; returns the file's size.
    pub fn finish(mut self) -> Result<u64, McapError> {
        self.writer.finish().map_err(|e| self.fail(e))?;
        let mut out = self.writer.into_inner();
        out.flush().map_err(|source| McapError::Io {
            file: self.path.clone(),
            action: "write",
            source,
        })?;
        Ok(out.end)
    }
}

/// A message's channel as the reader saw it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub message_encoding: String,
}

impl std::fmt::Display for ChannelInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} ({}, {})",
            self.topic,
            if self.schema.is_empty() {
                "no schema"
            } else {
                &self.schema
            },
            self.message_encoding
        )
    }
}

/// One message read, with its channel and index in the file.
#[derive(Debug, Clone)]
pub struct ReadMessage {
    pub channel: Arc<ChannelInfo>,
    pub index: u64,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// Streams an MCAP file's messages front to back (chunks decompressed as
/// they come), so a truncated or corrupt file yields every message before
/// the damage, then an error naming the file, the message index and the
/// last topic read.
pub struct McapReader {
    path: PathBuf,
    inner: ::mcap::io::MessageReader<BufReader<File>>,
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
    read: u64,
    last_topic: Option<String>,
}

impl McapReader {
    pub fn open(path: impl AsRef<Path>) -> Result<McapReader, McapError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|source| McapError::Io {
            file: path.clone(),
            action: "open",
            source,
        })?;
        Ok(McapReader {
            inner: ::mcap::io::MessageReader::new(BufReader::with_capacity(1 << 20, file)),
            path,
            channels: BTreeMap::new(),
            read: 0,
            last_topic: None,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every channel seen so far, in id order.
    pub fn channels(&self) -> impl Iterator<Item = &ChannelInfo> {
        self.channels.values().map(|c| c.as_ref())
    }

    /// The next message, `None` at the end of the file.
    pub fn next_message(&mut self) -> Result<Option<ReadMessage>, McapError> {
        let Some(next) = self.inner.next() else {
            return Ok(None);
        };
        let m = next.map_err(|source| McapError::Mcap {
            file: self.path.clone(),
            what: format!(
                "message {}{}",
                self.read,
                self.last_topic
                    .as_ref()
                    .map(|t| format!(" (after one on topic {t})"))
                    .unwrap_or_default()
            ),
            source,
        })?;
        let channel = Arc::clone(self.channels.entry(m.channel.id).or_insert_with(|| {
            Arc::new(ChannelInfo {
                topic: m.channel.topic.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                message_encoding: m.channel.message_encoding.clone(),
            })
        }));
        let index = self.read;
        self.read += 1;
        if self.last_topic.as_deref() != Some(&channel.topic) {
            self.last_topic = Some(channel.topic.clone());
        }
        Ok(Some(ReadMessage {
            channel,
            index,
            log_time: m.log_time,
            data: m.data.into_owned(),
        }))
    }
}

/// An image decoded from a message, in a form the pipeline takes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodedImage {
    /// The message's own stamp (header / timestamp), ns.
    pub stamp_ns: u64,
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    pub step: u32,
    pub big_endian: bool,
    pub data: Vec<u8>,
}

/// Pinhole intrinsics from a camera-info message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// The (schema, message encoding) pairs pcs reads images from.
pub const IMAGE_KINDS: &str = "sensor_msgs/msg/Image in cdr, foxglove.RawImage in json";
/// The pairs pcs reads intrinsics from.
pub const CAMERA_INFO_KINDS: &str =
    "sensor_msgs/msg/CameraInfo in cdr, foxglove.CameraCalibration in json";

/// Whether a channel carries images pcs can decode.
pub fn is_image(c: &ChannelInfo) -> bool {
    matches!(
        (c.schema.as_str(), c.message_encoding.as_str()),
        (ROS_IMAGE, "cdr") | (RAW_IMAGE, "json")
    )
}

/// Whether a channel carries intrinsics pcs can decode.
pub fn is_camera_info(c: &ChannelInfo) -> bool {
    matches!(
        (c.schema.as_str(), c.message_encoding.as_str()),
        (ROS_CAMERA_INFO, "cdr") | (CAMERA_CALIBRATION, "json")
    )
}

fn json_u64(v: &serde_json::Value, key: &str) -> Result<u64, String> {
    v.get(key)
        .and_then(serde_json::Value::as_u64)
        .ok_or_else(|| format!("{key}: missing or not a non-negative integer"))
}

fn json_stamp(v: &serde_json::Value) -> u64 {
    let t = v.get("timestamp");
    let part = |k: &str| t.and_then(|t| t.get(k)).and_then(serde_json::Value::as_u64);
    part("sec")
        .unwrap_or(0)
        .saturating_mul(1_000_000_000)
        .saturating_add(part("nsec").unwrap_or(0))
}

/// Decodes an image message of a channel [`is_image`] accepts.
pub fn decode_image(c: &ChannelInfo, data: &[u8]) -> Result<DecodedImage, String> {
    match (c.schema.as_str(), c.message_encoding.as_str()) {
        (ROS_IMAGE, "cdr") => {
            let m = cdr::image(data).map_err(|e| e.to_string())?;
            Ok(DecodedImage {
                stamp_ns: m.header.stamp_ns(),
                width: m.width,
                height: m.height,
                encoding: m.encoding,
                step: m.step,
                big_endian: m.is_bigendian,
                data: m.data.to_vec(),
            })
        }
        (RAW_IMAGE, "json") => {
            let v: serde_json::Value =
                serde_json::from_slice(data).map_err(|e| format!("{RAW_IMAGE} JSON: {e}"))?;
            let dim = |k: &str| {
                json_u64(&v, k)
                    .and_then(|n| u32::try_from(n).map_err(|_| format!("{k} = {n}: too large")))
            };
            let encoded = v
                .get("data")
                .and_then(serde_json::Value::as_str)
                .ok_or("data: missing or not a base64 string")?;
            Ok(DecodedImage {
                stamp_ns: json_stamp(&v),
                width: dim("width")?,
                height: dim("height")?,
                encoding: v
                    .get("encoding")
                    .and_then(serde_json::Value::as_str)
                    .ok_or("encoding: missing or not a string")?
                    .to_owned(),
                step: dim("step")?,
                big_endian: false,
                data: base64::engine::general_purpose::STANDARD
                    .decode(encoded)
                    .map_err(|e| format!("data: not base64: {e}"))?,
            })
        }
        (s, e) => Err(format!(
            "schema {s:?} in encoding {e:?} is not an image pcs reads ({IMAGE_KINDS})"
        )),
    }
}

/// Decodes a camera-info message of a channel [`is_camera_info`] accepts.
pub fn decode_camera_info(c: &ChannelInfo, data: &[u8]) -> Result<CameraIntrinsics, String> {
    let (width, height, k) = match (c.schema.as_str(), c.message_encoding.as_str()) {
        (ROS_CAMERA_INFO, "cdr") => {
            let m = cdr::camera_info(data).map_err(|e| e.to_string())?;
            (m.width, m.height, m.k.to_vec())
        }
        (CAMERA_CALIBRATION, "json") => {
            let v: serde_json::Value = serde_json::from_slice(data)
                .map_err(|e| format!("{CAMERA_CALIBRATION} JSON: {e}"))?;
            let k: Vec<f64> = v
                .get("K")
                .and_then(serde_json::Value::as_array)
                .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
                .unwrap_or_default();
            let dim = |key: &str| json_u64(&v, key).map(|n| u32::try_from(n).unwrap_or(u32::MAX));
            (dim("width")?, dim("height")?, k)
        }
        (s, e) => {
            return Err(format!(
                "schema {s:?} in encoding {e:?} is not a camera info pcs reads ({CAMERA_INFO_KINDS})"
            ));
        }
    };
    let [fx, _, cx, _, fy, cy, ..] = k[..] else {
        return Err(format!("K has {} numbers, 9 expected", k.len()));
    };
    Ok(CameraIntrinsics {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
    })
}

impl DecodedImage {
    fn rows(&self, bytes_per_pixel: usize) -> Result<impl Iterator<Item = &[u8]>, String> {
        let (w, h, step) = (
            self.width as usize,
            self.height as usize,
            self.step as usize,
        );
        let row = w * bytes_per_pixel;
        if step < row {
            return Err(format!(
                "step {step} is less than width {w} × {bytes_per_pixel} bytes ({})",
                self.encoding
            ));
        }
        let needed = if h == 0 { 0 } else { step * (h - 1) + row };
        if self.data.len() < needed {
            return Err(format!(
                "{} bytes of pixel data, {w}×{h} {} with step {step} needs {needed}",
                self.data.len(),
                self.encoding
            ));
        }
        Ok((0..h).filter_map(move |y| self.data.get(y * step..y * step + row)))
    }

    /// Depth in millimetres: `16UC1`/`mono16` are mm, `32FC1` metres
    /// (rounded to mm; NaN, ≤ 0 and beyond 65.535 m are "no reading", 0).
    pub fn depth_mm(&self, out: &mut Vec<u16>) -> Result<(), String> {
        out.clear();
        match self.encoding.as_str() {
            "16UC1" | "mono16" => {
                for row in self.rows(2)? {
                    out.extend(row.chunks_exact(2).map(|b| {
                        let b = [
                            b.first().copied().unwrap_or(0),
                            b.get(1).copied().unwrap_or(0),
                        ];
                        if self.big_endian {
                            u16::from_be_bytes(b)
                        } else {
                            u16::from_le_bytes(b)
                        }
                    }));
                }
            }
            "32FC1" => {
                for row in self.rows(4)? {
                    out.extend(row.chunks_exact(4).map(|b| {
                        let b: [u8; 4] = b.try_into().unwrap_or([0; 4]);
                        let m = if self.big_endian {
                            f32::from_be_bytes(b)
                        } else {
                            f32::from_le_bytes(b)
                        };
                        let mm = (f64::from(m) * 1000.0).round();
                        if mm.is_finite() && mm > 0.0 && mm <= 65535.0 {
                            mm as u16
                        } else {
                            0
                        }
                    }));
                }
            }
            other => {
                return Err(format!(
                    "depth encoding {other:?}: pcs reads 16UC1 (mm), mono16 (mm) and 32FC1 (metres)"
                ));
            }
        }
        Ok(())
    }

    /// Colour as RGB: `rgb8`, `bgr8`, `rgba8`, `bgra8`.
    pub fn rgb(&self, out: &mut Vec<[u8; 3]>) -> Result<(), String> {
        out.clear();
        let (n, order): (usize, [usize; 3]) = match self.encoding.as_str() {
            "rgb8" => (3, [0, 1, 2]),
            "bgr8" | "8UC3" => (3, [2, 1, 0]),
            "rgba8" => (4, [0, 1, 2]),
            "bgra8" | "8UC4" => (4, [2, 1, 0]),
            other => {
                return Err(format!(
                    "colour encoding {other:?}: pcs reads rgb8, bgr8, rgba8 and bgra8"
                ));
            }
        };
        for row in self.rows(n)? {
            out.extend(
                row.chunks_exact(n)
                    .map(|p| order.map(|i| p.get(i).copied().unwrap_or(0))),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_messages_read_back() {
        let dir = std::env::temp_dir().join(format!("pcs-mcap-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.mcap");
        let mut w = McapWriter::create(&path, true).unwrap();
        let depth: Vec<u16> = (0..12).map(|i| i * 100).collect();
        let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        w.raw_image(
            "/d",
            "cam",
            5,
            foxglove::ImageLayout {
                width: 4,
                height: 3,
                encoding: "16UC1",
                step: 8,
            },
            &bytes,
        )
        .unwrap();
        w.camera_calibration("/info", "cam", 5, 4, 3, [1.0, 2.0, 3.0, 4.0])
            .unwrap();
        w.point_cloud(
            "/p",
            "field",
            6,
            [([1.0f32, 2.0, 3.0], [1u8, 2, 3, 255])].into_iter(),
        )
        .unwrap();
        let size = w.finish().unwrap();
        assert_eq!(size, std::fs::metadata(&path).unwrap().len());
        let mut r = McapReader::open(&path).unwrap();
        let m = r.next_message().unwrap().unwrap();
        assert!(is_image(&m.channel));
        let img = decode_image(&m.channel, &m.data).unwrap();
        let mut mm = Vec::new();
        img.depth_mm(&mut mm).unwrap();
        assert_eq!(mm, depth);
        let m = r.next_message().unwrap().unwrap();
        let k = decode_camera_info(&m.channel, &m.data).unwrap();
        assert_eq!((k.fx, k.fy, k.cx, k.cy, k.width), (1.0, 2.0, 3.0, 4.0, 4));
        assert_eq!(r.next_message().unwrap().unwrap().log_time, 6);
        assert!(r.next_message().unwrap().is_none());
        // Cut anywhere: an error naming the file, never a panic.
        let whole = std::fs::read(&path).unwrap();
        for cut in (0..whole.len()).step_by(7) {
            std::fs::write(&path, &whole[..cut]).unwrap();
            let mut r = McapReader::open(&path).unwrap();
            let mut n = 0;
            loop {
                match r.next_message() {
                    Ok(Some(_)) => n += 1,
                    Ok(None) => break,
                    Err(e) => {
                        assert!(e.to_string().contains("a.mcap"), "{e}");
                        break;
                    }
                }
                assert!(n <= 3);
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn ros_depth_and_colour_convert() {
        let c = ChannelInfo {
            topic: "/d".into(),
            schema: ROS_IMAGE.into(),
            message_encoding: "cdr".into(),
        };
        let metres: Vec<u8> = [1.5f32, f32::NAN, -1.0, 0.0005]
            .iter()
            .flat_map(|m| m.to_le_bytes())
            .collect();
        // A step with 4 bytes of padding per row.
        let mut data = metres[..8].to_vec();
        data.extend([9; 4]);
        data.extend(&metres[8..]);
        let msg = cdr::tests::image_message(2, 2, "32FC1", 12, &data);
        let img = decode_image(&c, &msg).unwrap();
        let mut mm = Vec::new();
        img.depth_mm(&mut mm).unwrap();
        assert_eq!(mm, vec![1500, 0, 0, 1]);
        let msg = cdr::tests::image_message(2, 1, "bgra8", 8, &[1, 2, 3, 4, 5, 6, 7, 8]);
        let mut rgb = Vec::new();
        decode_image(&c, &msg).unwrap().rgb(&mut rgb).unwrap();
        assert_eq!(rgb, vec![[3, 2, 1], [7, 6, 5]]);
        let msg = cdr::tests::image_message(2, 2, "16UC1", 4, &[0; 6]);
        let e = decode_image(&c, &msg)
            .unwrap()
            .depth_mm(&mut mm)
            .unwrap_err();
        assert!(e.contains("needs 8"), "{e}");
    }
}
