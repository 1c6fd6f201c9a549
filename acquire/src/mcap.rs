//! The MCAP source: depth (and registered colour) images from an MCAP
//! file played as a camera (`--source mcap --file BAG.mcap --depth-topic T
//! [--colour-topic T]`): ROS 2 `sensor_msgs/msg/Image` in CDR (depth
//! `16UC1` mm or `32FC1` m; colour `rgb8`/`bgr8`/`rgba8`/`bgra8`) with
//! `sensor_msgs/msg/CameraInfo` for the intrinsics, or pcs's own
//! `foxglove.RawImage` + `foxglove.CameraCalibration` (`pcs record --format
//! mcap`). Decoding is `pcs_formats::mcap`.
//!
//! Paced by the recorded log times (the median gap of the first depth
//! messages) or `--fps`; once, or looped with `--loop`. A colour image is
//! matched to a depth image by their stamps (the colour with the depth's
//! stamp, else the latest before it; grey without a colour topic). Not
//! for: seeking, or images larger than the frame capacity (640 × 480).

use std::path::{Path, PathBuf};
use std::time::Duration;

use pcs_formats::mcap::{
    self as bag, CAMERA_INFO_KINDS, ChannelInfo, DecodedImage, IMAGE_KINDS, McapReader, ReadMessage,
};
use pcs_geometry::{CalibrationFile, Intrinsics, Rgb8};

use crate::{Source, SourceError};

/// How many depth messages' log times set the pace.
const PACE_FRAMES: usize = 9;

/// The topic that gives intrinsics: among the camera-info channels, the one
/// beside the depth topic (same parent path), else the only one.
fn pick_camera_info<'a>(depth_topic: &str, infos: &'a [ChannelInfo]) -> Option<&'a ChannelInfo> {
    let parent = |t: &str| {
        t.rsplit_once('/')
            .map(|(p, _)| p.to_owned())
            .unwrap_or_default()
    };
    infos
        .iter()
        .find(|c| parent(&c.topic) == parent(depth_topic))
        .or(if infos.len() == 1 {
            infos.first()
        } else {
            None
        })
}

fn listing(channels: &[ChannelInfo]) -> String {
    if channels.is_empty() {
        return "none".into();
    }
    channels
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// An MCAP file played as a camera.
pub struct McapSource {
    path: PathBuf,
    depth_topic: String,
    colour_topic: Option<String>,
    reader: McapReader,
    intrinsics: Intrinsics,
    interval: Duration,
    looping: bool,
    played: u64,
    /// A depth message read ahead while looking for a colour match.
    pending_depth: Option<ReadMessage>,
    /// The latest colour image read (stamp, pixels).
    colour: Option<(u64, Vec<[u8; 3]>)>,
    depth_buf: Vec<u16>,
}

impl McapSource {
    /// Opens `path`: checks the topics and their encodings, reads the
    /// intrinsics (`calibration` if given, else the camera info beside the
    /// depth topic) and the pace, before anything plays.
    pub fn open(
        path: &Path,
        depth_topic: &str,
        colour_topic: Option<&str>,
        looping: bool,
        calibration: Option<&CalibrationFile>,
    ) -> anyhow::Result<McapSource> {
        let file = format!("--file {}", path.display());
        let mut scan = McapReader::open(path)?;
        let mut times = Vec::new();
        let mut first_depth: Option<DecodedImage> = None;
        let mut colour_seen = false;
        let mut info_messages: Vec<(ChannelInfo, Vec<u8>)> = Vec::new();
        let mut scan_error = None;
        loop {
            let m = match scan.next_message() {
                Ok(Some(m)) => m,
                Ok(None) => break,
                // Left for playback to report in order, after the frames
                // before it have played.
                Err(e) => {
                    scan_error = Some(e);
                    break;
                }
            };
            let c = &m.channel;
            if c.topic == depth_topic && bag::is_image(c) {
                if first_depth.is_none() {
                    first_depth = Some(bag::decode_image(c, &m.data).map_err(|why| {
                        anyhow::anyhow!(
                            "{file}: --depth-topic {depth_topic}, message {}: {why}",
                            m.index
                        )
                    })?);
                }
                times.push(m.log_time);
            } else if Some(c.topic.as_str()) == colour_topic {
                colour_seen = true;
            } else if bag::is_camera_info(c) && !info_messages.iter().any(|(i, _)| i == c.as_ref())
            {
                info_messages.push((c.as_ref().clone(), m.data.clone()));
            }
            let have_info = calibration.is_some() || !info_messages.is_empty();
            if times.len() >= PACE_FRAMES && have_info && (colour_topic.is_none() || colour_seen) {
                break;
            }
        }
        let channels: Vec<ChannelInfo> = scan.channels().cloned().collect();
        let complete = scan_error.is_none() && times.len() < PACE_FRAMES;
        let find = |topic: &str| channels.iter().find(|c| c.topic == topic);
        let Some(depth_channel) = find(depth_topic) else {
            if let Some(e) = scan_error {
                return Err(anyhow::Error::new(e).context(format!(
                    "--depth-topic {depth_topic}: not found before the file's error"
                )));
            }
            anyhow::bail!(
                "{file}: --depth-topic {depth_topic}: no such topic{}; the file has: {}",
                if complete {
                    ""
                } else {
                    " among the first messages"
                },
                listing(&channels)
            );
        };
        if !bag::is_image(depth_channel) {
            anyhow::bail!(
                "{file}: --depth-topic {depth_channel}: not an image pcs reads ({IMAGE_KINDS}); \
                 the file has: {}",
                listing(&channels)
            );
        }
        if let Some(t) = colour_topic {
            match find(t) {
                Some(c) if bag::is_image(c) => {}
                Some(c) => anyhow::bail!(
                    "{file}: --colour-topic {c}: not an image pcs reads ({IMAGE_KINDS}); \
                     the file has: {}",
                    listing(&channels)
                ),
                None => anyhow::bail!(
                    "{file}: --colour-topic {t}: no such topic; the file has: {}",
                    listing(&channels)
                ),
            }
        }
        let Some(first) = first_depth else {
            anyhow::bail!("{file}: --depth-topic {depth_topic}: holds no messages");
        };
        let mut probe = Vec::new();
        first.depth_mm(&mut probe).map_err(|why| {
            anyhow::anyhow!("{file}: --depth-topic {depth_topic}, message 0 on it: {why}")
        })?;
        let (w, h) = (first.width, first.height);
        if w == 0 || h == 0 || w > pcs_frame::MAX_WIDTH as u32 || h > pcs_frame::MAX_HEIGHT as u32 {
            anyhow::bail!(
                "{file}: --depth-topic {depth_topic}: images are {w}×{h}; pcs takes 1×1 to {}×{}",
                pcs_frame::MAX_WIDTH,
                pcs_frame::MAX_HEIGHT
            );
        }
        let intrinsics = match calibration {
            Some(c) => c.intrinsics,
            None => {
                let infos: Vec<ChannelInfo> =
                    info_messages.iter().map(|(c, _)| c.clone()).collect();
                let Some(info) = pick_camera_info(depth_topic, &infos) else {
                    anyhow::bail!(
                        "{file}: no camera info for --depth-topic {depth_topic} ({CAMERA_INFO_KINDS}); \
                         pass --calibration FILE; the file has: {}",
                        listing(&channels)
                    );
                };
                let data = &info_messages
                    .iter()
                    .find(|(c, _)| c == info)
                    .map(|(_, d)| d.as_slice())
                    .unwrap_or_default();
                let k = bag::decode_camera_info(info, data)
                    .map_err(|why| anyhow::anyhow!("{file}: topic {}: {why}", info.topic))?;
                Intrinsics {
                    width: k.width,
                    height: k.height,
                    fx: k.fx,
                    fy: k.fy,
                    cx: k.cx,
                    cy: k.cy,
                }
            }
        };
        if (intrinsics.width, intrinsics.height) != (w, h) {
            anyhow::bail!(
                "{file}: --depth-topic {depth_topic}: images are {w}×{h} but the intrinsics are {}×{}",
                intrinsics.width,
                intrinsics.height
            );
        }
        intrinsics
            .validate()
            .map_err(|m| anyhow::anyhow!("{file}: intrinsics: {m}"))?;
        Ok(McapSource {
            path: path.to_owned(),
            depth_topic: depth_topic.to_owned(),
            colour_topic: colour_topic.map(str::to_owned),
            reader: McapReader::open(path)?,
            intrinsics,
            interval: crate::replay::pace_of(&times),
            looping,
            played: 0,
            pending_depth: None,
            colour: None,
            depth_buf: Vec::new(),
        })
    }

    fn fail(&self, m: &ReadMessage, why: String) -> SourceError {
        SourceError::Failed(format!(
            "{}: topic {}, message {}: {why}",
            self.path.display(),
            m.channel.topic,
            m.index
        ))
    }

    fn read(&mut self) -> Result<Option<ReadMessage>, SourceError> {
        self.reader.next_message().map_err(|e| {
            SourceError::Failed(format!(
                "{e:#} (playing --depth-topic {})",
                self.depth_topic
            ))
        })
    }

    fn take_colour(&mut self, m: &ReadMessage) -> Result<u64, SourceError> {
        let img = bag::decode_image(&m.channel, &m.data).map_err(|why| self.fail(m, why))?;
        let mut rgb = Vec::new();
        img.rgb(&mut rgb).map_err(|why| self.fail(m, why))?;
        if (img.width, img.height) != (self.intrinsics.width, self.intrinsics.height) {
            return Err(self.fail(
                m,
                format!(
                    "colour is {}×{} but depth is {}×{}; give a colour topic registered to the depth",
                    img.width, img.height, self.intrinsics.width, self.intrinsics.height
                ),
            ));
        }
        self.colour = Some((img.stamp_ns, rgb));
        Ok(img.stamp_ns)
    }

    /// The next depth message (from the start again when looping), with
    /// its decoded image.
    fn next_depth(&mut self) -> Result<Option<(ReadMessage, DecodedImage)>, SourceError> {
        loop {
            let m = match self.pending_depth.take() {
                Some(m) => m,
                None => match self.read()? {
                    Some(m) => m,
                    None => {
                        if !self.looping || self.played == 0 {
                            return Ok(None);
                        }
                        self.reader = McapReader::open(&self.path)
                            .map_err(|e| SourceError::Failed(e.to_string()))?;
                        self.colour = None;
                        continue;
                    }
                },
            };
            if m.channel.topic == self.depth_topic {
                let img =
                    bag::decode_image(&m.channel, &m.data).map_err(|why| self.fail(&m, why))?;
                return Ok(Some((m, img)));
            }
            if Some(&m.channel.topic) == self.colour_topic.as_ref() {
                self.take_colour(&m)?;
            }
        }
    }
}

impl Source for McapSource {
    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn frame_interval(&self) -> Option<Duration> {
        Some(self.interval)
    }

    fn read_frame(
        &mut self,
        _index: u64,
        depth_mm: &mut [u16],
        colour: &mut [Rgb8],
    ) -> Result<(), SourceError> {
        let Some((m, img)) = self.next_depth()? else {
            return Err(SourceError::End);
        };
        let mut buf = std::mem::take(&mut self.depth_buf);
        let converted = img.depth_mm(&mut buf);
        self.depth_buf = buf;
        converted.map_err(|why| self.fail(&m, why))?;
        if self.depth_buf.len() != depth_mm.len() {
            return Err(self.fail(
                &m,
                format!(
                    "{}×{} image, the stream is {}×{}",
                    img.width, img.height, self.intrinsics.width, self.intrinsics.height
                ),
            ));
        }
        depth_mm.copy_from_slice(&self.depth_buf);
        // The colour of this stamp may follow the depth: look ahead to the
        // next depth message for it.
        if self.colour_topic.is_some()
            && self.colour.as_ref().is_none_or(|(s, _)| *s != img.stamp_ns)
        {
            while let Some(next) = self.read()? {
                if next.channel.topic == self.depth_topic {
                    self.pending_depth = Some(next);
                    break;
                }
                if Some(&next.channel.topic) == self.colour_topic.as_ref() {
                    let previous = self.colour.take();
                    let stamp = self.take_colour(&next)?;
                    if stamp != img.stamp_ns {
                        // Not this frame's: keep the earlier one for it,
                        // this one for the next.
                        let later = self.colour.take();
                        fill(colour, previous.as_ref().map(|(_, c)| c.as_slice()));
                        self.colour = later;
                        self.played += 1;
                        return Ok(());
                    }
                    break;
                }
            }
        }
        fill(colour, self.colour.as_ref().map(|(_, c)| c.as_slice()));
        self.played += 1;
        Ok(())
    }
}

fn fill(out: &mut [Rgb8], rgb: Option<&[[u8; 3]]>) {
    match rgb {
        Some(rgb) if rgb.len() == out.len() => {
            for (o, c) in out.iter_mut().zip(rgb) {
                *o = Rgb8::new(c[0], c[1], c[2]);
            }
        }
        _ => out.fill(Rgb8::new(128, 128, 128)),
    }
}
