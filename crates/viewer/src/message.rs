//! The binary cloud message sent to the browser (`docs/VIEWER.md` is its
//! contract): a small header, one block per camera, then the cameras'
//! points in the 8-byte wire layout, decimated to a cap.

use pcs_client::MergedCloud;
use pcs_wire::{POINT_LEN, WirePoint};

pub const MAGIC: [u8; 4] = *b"PCSV";
pub const VERSION: u8 = 1;
pub const HEADER_LEN: usize = 16;
pub const CAMERA_BLOCK_LEN: usize = 24;
/// A message holds at most this many cameras (the count is one byte).
pub const MAX_CAMERAS: usize = 255;

/// One camera's part of a decoded message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraPart {
    pub camera_id: u16,
    pub frame_seq: u32,
    pub capture_time_ns: u64,
    /// Points in the camera's frame before decimation.
    pub points_in_frame: u32,
    pub points: Vec<WirePoint>,
}

/// A decoded cloud message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CloudMessage {
    pub merged_at_ns: u64,
    /// Every `stride`-th point of each camera was kept (1: all).
    pub stride: u32,
    pub cameras: Vec<CameraPart>,
}

impl CloudMessage {
    pub fn point_count(&self) -> usize {
        self.cameras.iter().map(|c| c.points.len()).sum()
    }

    pub fn points(&self) -> impl Iterator<Item = &WirePoint> {
        self.cameras.iter().flat_map(|c| c.points.iter())
    }
}

/// Why bytes are not a cloud message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MessageError {
    #[error("cloud message too short: {len} bytes, need at least {need}")]
    TooShort { len: usize, need: usize },
    #[error("not a cloud message: magic is not PCSV")]
    BadMagic,
    #[error("cloud message version {0} is not supported (expected 1)")]
    UnsupportedVersion(u8),
    #[error("cloud message length {len} does not match its header ({expected} bytes)")]
    LengthMismatch { len: usize, expected: usize },
}

/// The stride that keeps at most `max_points` of `total` points.
pub fn decimation_stride(total: usize, max_points: usize) -> usize {
    if total <= max_points || max_points == 0 {
        1
    } else {
        total.div_ceil(max_points)
    }
}

/// Encodes a merged cloud, keeping every `stride`-th point of each camera
/// (stride from [`decimation_stride`] of the whole cloud and `max_points`).
/// Cameras beyond [`MAX_CAMERAS`] are left out.
pub fn encode(cloud: &MergedCloud, max_points: usize) -> Vec<u8> {
    let frames = cloud.frames.get(..MAX_CAMERAS).unwrap_or(&cloud.frames);
    let total: usize = frames.iter().map(|f| f.points.len()).sum();
    let stride = decimation_stride(total, max_points);
    let kept = |n: usize| n.div_ceil(stride);
    let points_kept: usize = frames.iter().map(|f| kept(f.points.len())).sum();
    let mut out =
        Vec::with_capacity(HEADER_LEN + CAMERA_BLOCK_LEN * frames.len() + POINT_LEN * points_kept);
    out.extend_from_slice(&MAGIC);
    out.push(VERSION);
    out.push(frames.len() as u8);
    out.extend_from_slice(&u16::try_from(stride).unwrap_or(u16::MAX).to_le_bytes());
    out.extend_from_slice(&cloud.merged_at_ns.to_le_bytes());
    for f in frames {
        out.extend_from_slice(&f.camera_id.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out.extend_from_slice(&f.frame_seq.to_le_bytes());
        out.extend_from_slice(&f.capture_time_ns.to_le_bytes());
        out.extend_from_slice(&saturating_u32(kept(f.points.len())).to_le_bytes());
        out.extend_from_slice(&saturating_u32(f.points.len()).to_le_bytes());
    }
    for f in frames {
        for p in f.points.iter().step_by(stride) {
            out.extend_from_slice(&p.to_le_bytes());
        }
    }
    out
}

fn saturating_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// Decodes a message made by [`encode`] (for tests, snapshots and other
/// Rust receivers of the viewer's stream).
pub fn decode(bytes: &[u8]) -> Result<CloudMessage, MessageError> {
    let mut r = Reader { bytes, at: 0 };
    let magic = r.take(4, HEADER_LEN)?;
    if magic != MAGIC {
        return Err(MessageError::BadMagic);
    }
    let version = r.u8()?;
    if version != VERSION {
        return Err(MessageError::UnsupportedVersion(version));
    }
    let camera_count = usize::from(r.u8()?);
    let stride = u32::from(r.u16()?);
    let merged_at_ns = r.u64()?;
    let blocks_end = HEADER_LEN + CAMERA_BLOCK_LEN * camera_count;
    if bytes.len() < blocks_end {
        return Err(MessageError::TooShort {
            len: bytes.len(),
            need: blocks_end,
        });
    }
    let mut heads = Vec::with_capacity(camera_count);
    let mut points_total = 0usize;
    for _ in 0..camera_count {
        let camera_id = r.u16()?;
        r.u16()?;
        let frame_seq = r.u32()?;
        let capture_time_ns = r.u64()?;
        let points_sent = r.u32()? as usize;
        let points_in_frame = r.u32()?;
        points_total = points_total.saturating_add(points_sent);
        heads.push((
            camera_id,
            frame_seq,
            capture_time_ns,
            points_sent,
            points_in_frame,
        ));
    }
    let expected = points_total
        .saturating_mul(POINT_LEN)
        .saturating_add(blocks_end);
    if bytes.len() != expected {
        return Err(MessageError::LengthMismatch {
            len: bytes.len(),
            expected,
        });
    }
    let mut cameras = Vec::with_capacity(camera_count);
    for (camera_id, frame_seq, capture_time_ns, points_sent, points_in_frame) in heads {
        let raw = r.take(points_sent * POINT_LEN, expected)?;
        let points = raw
            .chunks_exact(POINT_LEN)
            .map(|c| {
                let mut b = [0u8; POINT_LEN];
                b.copy_from_slice(c);
                WirePoint::from_le_bytes(b)
            })
            .collect();
        cameras.push(CameraPart {
            camera_id,
            frame_seq,
            capture_time_ns,
            points_in_frame,
            points,
        });
    }
    Ok(CloudMessage {
        merged_at_ns,
        stride,
        cameras,
    })
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, need: usize) -> Result<&'a [u8], MessageError> {
        let end = self.at.saturating_add(n);
        let s = self.bytes.get(self.at..end).ok_or(MessageError::TooShort {
            len: self.bytes.len(),
            need: need.max(end),
        })?;
        self.at = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], MessageError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N, HEADER_LEN)?);
        Ok(out)
    }

    fn u8(&mut self) -> Result<u8, MessageError> {
        Ok(self.array::<1>()?[0])
    }

    fn u16(&mut self) -> Result<u16, MessageError> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    fn u32(&mut self) -> Result<u32, MessageError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    fn u64(&mut self) -> Result<u64, MessageError> {
        Ok(u64::from_le_bytes(self.array()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pcs_client::CameraFrame;

    fn frame(camera_id: u16, n: usize) -> CameraFrame {
        CameraFrame {
            camera_id,
            frame_seq: 7 + u32::from(camera_id),
            capture_time_ns: 1_000_000 * u64::from(camera_id),
            sent_time_ns: 0,
            completed_ns: 0,
            points_in_frame: n as u32,
            points: (0..n)
                .map(|i| WirePoint::new(i as i16, -(i as i16), camera_id as i16, 0x7fff))
                .collect(),
        }
    }

    #[test]
    fn round_trip_without_decimation() {
        let cloud = MergedCloud {
            merged_at_ns: 123,
            frames: vec![frame(1, 3), frame(4, 0), frame(2, 5)],
        };
        let bytes = encode(&cloud, 1000);
        assert_eq!(bytes.len(), HEADER_LEN + 3 * CAMERA_BLOCK_LEN + 8 * 8);
        assert_eq!(&bytes[..4], b"PCSV");
        let msg = decode(&bytes).unwrap();
        assert_eq!(msg.merged_at_ns, 123);
        assert_eq!(msg.stride, 1);
        assert_eq!(msg.cameras.len(), 3);
        for (part, f) in msg.cameras.iter().zip(&cloud.frames) {
            assert_eq!(part.camera_id, f.camera_id);
            assert_eq!(part.frame_seq, f.frame_seq);
            assert_eq!(part.capture_time_ns, f.capture_time_ns);
            assert_eq!(part.points, f.points, "points go through unchanged");
        }
    }

    #[test]
    fn decimation_keeps_at_most_the_cap() {
        let cloud = MergedCloud {
            merged_at_ns: 0,
            frames: vec![frame(1, 1000), frame(2, 501)],
        };
        let msg = decode(&encode(&cloud, 300)).unwrap();
        assert_eq!(msg.stride, 6);
        assert!(msg.point_count() <= 300, "{}", msg.point_count());
        assert_eq!(msg.cameras[0].points.len(), 167);
        assert_eq!(msg.cameras[1].points.len(), 84);
        assert_eq!(msg.cameras[1].points_in_frame, 501);
        assert_eq!(msg.cameras[0].points[1], cloud.frames[0].points[6]);
    }

    #[test]
    fn bad_messages_are_named_not_panics() {
        let good = encode(
            &MergedCloud {
                merged_at_ns: 0,
                frames: vec![frame(1, 2)],
            },
            10,
        );
        assert!(matches!(
            decode(&good[..3]),
            Err(MessageError::TooShort { .. })
        ));
        let mut bad = good.clone();
        bad[0] = b'X';
        assert_eq!(decode(&bad), Err(MessageError::BadMagic));
        let mut bad = good.clone();
        bad[4] = 2;
        assert_eq!(decode(&bad), Err(MessageError::UnsupportedVersion(2)));
        assert!(matches!(
            decode(&good[..good.len() - 1]),
            Err(MessageError::LengthMismatch { .. })
        ));
        let mut bad = good.clone();
        bad[5] = 200;
        assert!(matches!(decode(&bad), Err(MessageError::TooShort { .. })));
        for n in 0..good.len() {
            let _ = decode(&good[..n]);
        }
    }
}
