//! Version 2: the compact datagram (docs/PROTOCOL.md, "Version 2"): a
//! 44-byte header with a field id, a point block of deltas in
//! exponential-Golomb codes, and an optional authentication tag.

use crate::auth::{AuthKey, TAG_LEN};
use crate::compact::{BlockPoints, CHANNELS, encode_block, residuals};
use crate::datagram::{
    DatagramHeader, DecodeError, EncodeError, FrameHeader, MAGIC, MAX_DATAGRAM_LEN,
    MAX_POINTS_PER_FRAME,
};
use crate::parity::{MAX_PARITY_GROUP, PARITY_EXTRA, encode_parity};
use crate::point::WirePoint;

/// The version byte of the compact format.
pub const PROTOCOL_VERSION_2: u8 = 2;
/// Header length of version 2, in bytes.
pub const HEADER_LEN_V2: usize = 44;
/// Most points one version-2 datagram may carry. Each point after the first
/// takes at least 6 bits, so 1472 bytes hold at most 1890; the limit keeps
/// a receiver's per-datagram buffer small and fixed.
pub const MAX_POINTS_PER_DATAGRAM_V2: usize = 2048;
/// `flags` bit 0: the datagram ends with a [`TAG_LEN`]-byte tag.
pub const FLAG_TAGGED: u8 = 1;

/// Header field offsets of version 2.
pub(crate) mod off {
    pub const FLAGS: usize = 5;
    pub const CAMERA_ID: usize = 6;
    pub const FIELD_ID: usize = 8;
    pub const DATAGRAM_INDEX: usize = 10;
    pub const DATAGRAM_COUNT: usize = 12;
    pub const POINTS_IN_DATAGRAM: usize = 14;
    pub const CAPTURE_TIME_NS: usize = 16;
    pub const SENT_TIME_NS: usize = 24;
    pub const FRAME_SEQ: usize = 32;
    pub const POINTS_IN_FRAME: usize = 36;
    pub const FIRST_POINT: usize = 40;
}

/// What a version-2 sender adds to version 1's choices.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct V2Options {
    /// Which field (installation) this stream belongs to; receivers drop
    /// other fields' datagrams.
    pub field_id: u16,
    /// Tag every datagram with this key.
    pub key: Option<AuthKey>,
    /// Send one parity datagram per this many data datagrams of a frame
    /// (docs/PROTOCOL.md section 25), 1..=[`MAX_PARITY_GROUP`]; 0: none.
    /// Larger values are taken as the maximum.
    pub parity: u16,
}

fn get<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    b.get(at..at + N)
        .and_then(|s| s.first_chunk::<N>())
        .copied()
        .unwrap_or([0; N])
}

pub(crate) fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes(get(b, at))
}

pub(crate) fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(get(b, at))
}

pub(crate) fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(get(b, at))
}

/// The length and tag rules a version-2 datagram and a parity datagram
/// share (docs/PROTOCOL.md sections 18 and 25): at least `header_len` and
/// the tag its flags announce, at most `MAX_DATAGRAM_LEN`; with a key, the
/// tag present and right. Returns the signed part (all but the tag) and
/// whether its tag was verified.
pub(crate) fn signed_part<'a>(
    buf: &'a [u8],
    flags: u8,
    header_len: usize,
    key: Option<&AuthKey>,
) -> Result<(&'a [u8], bool), DecodeError> {
    let tag_len = if flags & FLAG_TAGGED != 0 { TAG_LEN } else { 0 };
    if buf.len() < header_len + tag_len {
        return Err(DecodeError::TooShort { len: buf.len() });
    }
    if buf.len() > MAX_DATAGRAM_LEN {
        return Err(DecodeError::TooLong { len: buf.len() });
    }
    let (signed, tag) = buf.split_at(buf.len() - tag_len);
    let Some(key) = key else {
        return Ok((signed, false));
    };
    if tag_len == 0 {
        return Err(DecodeError::MissingTag);
    }
    if !key.verify(signed, tag) {
        return Err(DecodeError::BadTag);
    }
    Ok((signed, true))
}

/// The frame's fields of a version-2 header, which a parity datagram's
/// header shares.
pub(crate) fn frame_header_at(buf: &[u8]) -> FrameHeader {
    FrameHeader {
        camera_id: u16_at(buf, off::CAMERA_ID),
        frame_seq: u32_at(buf, off::FRAME_SEQ),
        capture_time_ns: u64_at(buf, off::CAPTURE_TIME_NS),
        sent_time_ns: u64_at(buf, off::SENT_TIME_NS),
        points_in_frame: u32_at(buf, off::POINTS_IN_FRAME),
    }
}

/// A version-2 datagram with every rule but the point block's checked: its
/// header, flags, point block and whether its tag was verified.
pub(crate) struct Parsed<'a> {
    pub header: DatagramHeader,
    pub flags: u8,
    pub block: &'a [u8],
    pub authenticated: bool,
}

/// Checks a buffer whose magic and version (2) were read: the rules of
/// docs/PROTOCOL.md section 18 up to, not including, the point block.
pub(crate) fn parse<'a>(buf: &'a [u8], key: Option<&AuthKey>) -> Result<Parsed<'a>, DecodeError> {
    let flags = buf.get(off::FLAGS).copied().unwrap_or(0);
    let (signed, authenticated) = signed_part(buf, flags, HEADER_LEN_V2, key)?;
    let header = DatagramHeader {
        frame: frame_header_at(buf),
        first_point: u32_at(buf, off::FIRST_POINT),
        datagram_index: u16_at(buf, off::DATAGRAM_INDEX),
        datagram_count: u16_at(buf, off::DATAGRAM_COUNT),
        points_in_datagram: u16_at(buf, off::POINTS_IN_DATAGRAM),
        version: PROTOCOL_VERSION_2,
        field_id: u16_at(buf, off::FIELD_ID),
    };
    validate(&header)?;
    Ok(Parsed {
        header,
        flags,
        block: signed.get(HEADER_LEN_V2..).unwrap_or(&[]),
        authenticated,
    })
}

fn validate(h: &DatagramHeader) -> Result<(), DecodeError> {
    let (index, count, points) = (h.datagram_index, h.datagram_count, h.points_in_datagram);
    if count == 0 {
        return Err(DecodeError::ZeroDatagramCount);
    }
    if index >= count {
        return Err(DecodeError::BadIndex { index, count });
    }
    if usize::from(points) > MAX_POINTS_PER_DATAGRAM_V2 {
        return Err(DecodeError::TooManyPoints { points });
    }
    // u32 + u16 cannot overflow u64.
    let points_in_frame = u64::from(h.frame.points_in_frame);
    let end = u64::from(h.first_point) + u64::from(points);
    if end > points_in_frame {
        return Err(DecodeError::PointsBeyondFrame {
            first_point: h.first_point,
            end,
            points_in_frame: h.frame.points_in_frame,
        });
    }
    // Every datagram carries a point unless the frame has none: the ones
    // before this need `index` points, the ones after it one each.
    let first = u64::from(h.first_point);
    if (index == 0 && first != 0) || first < u64::from(index) {
        return Err(DecodeError::BadFirstPoint {
            first_point: h.first_point,
            expected: if index == 0 { 0 } else { u64::from(index) },
        });
    }
    if end + u64::from(count - 1 - index) > points_in_frame {
        return Err(DecodeError::TooManyDatagrams { count });
    }
    if points == 0 && points_in_frame > 0 {
        return Err(DecodeError::EmptyDatagram);
    }
    if index + 1 == count && end != points_in_frame {
        return Err(DecodeError::BadPointCount {
            points,
            expected: points_in_frame - u64::from(h.first_point),
        });
    }
    Ok(())
}

/// The points of a block, checking every rule of it.
pub(crate) fn block_points(block: &[u8], n: u16) -> Result<BlockPoints<'_>, DecodeError> {
    BlockPoints::new(block, usize::from(n)).map_err(DecodeError::from)
}

/// The state a version-2 [`crate::FrameEncoder`] keeps between frames, so
/// encoding allocates only while frames grow.
#[derive(Debug, Default)]
pub(crate) struct CompactEncoder {
    options: V2Options,
    residuals: Vec<[u32; CHANNELS]>,
    /// The frame's datagrams, back to back...
    bytes: Vec<u8>,
    /// ...and where each ends.
    ends: Vec<usize>,
    /// The parity datagram being written.
    parity: Vec<u8>,
}

impl CompactEncoder {
    pub(crate) fn new(options: V2Options) -> Self {
        Self {
            options,
            ..Self::default()
        }
    }

    pub(crate) fn options(&self) -> &V2Options {
        &self.options
    }

    /// Encodes the whole frame first (a datagram's header carries the
    /// frame's datagram count, known only at the end), then emits.
    pub(crate) fn encode<E>(
        &mut self,
        header: &FrameHeader,
        points: &[WirePoint],
        mut emit: impl FnMut(&[u8]) -> Result<(), E>,
    ) -> Result<usize, EncodeError<E>> {
        let too_large = EncodeError::FrameTooLarge {
            points: points.len(),
        };
        let points_in_frame = u32::try_from(points.len())
            .ok()
            .filter(|&n| n <= MAX_POINTS_PER_FRAME)
            .ok_or(too_large)?;
        if header.points_in_frame != points_in_frame {
            return Err(EncodeError::PointCountMismatch {
                header: header.points_in_frame,
                points: points.len(),
            });
        }
        self.residuals.clear();
        self.residuals.push([0; CHANNELS]);
        self.residuals.extend(points.windows(2).map(|w| match w {
            [prev, p] => residuals(p, prev),
            _ => [0; CHANNELS],
        }));
        self.bytes.clear();
        self.ends.clear();
        let tag_len = if self.options.key.is_some() {
            TAG_LEN
        } else {
            0
        };
        let group = self.options.parity.min(MAX_PARITY_GROUP);
        // Room for the parity datagram's longer header and its own tag.
        let parity_room = if group > 0 { PARITY_EXTRA + tag_len } else { 0 };
        let mut first = 0usize;
        let mut dgram = [0u8; MAX_DATAGRAM_LEN];
        loop {
            let index = u16::try_from(self.ends.len()).map_err(|_| EncodeError::FrameTooLarge {
                points: points.len(),
            })?;
            let block_room = MAX_DATAGRAM_LEN - HEADER_LEN_V2 - tag_len - parity_room;
            let (n, block_len) = encode_block(
                points.get(first..).unwrap_or(&[]),
                self.residuals.get(first..).unwrap_or(&[]),
                MAX_POINTS_PER_DATAGRAM_V2,
                dgram
                    .get_mut(HEADER_LEN_V2..HEADER_LEN_V2 + block_room)
                    .unwrap_or(&mut []),
            );
            write_header(&mut dgram, header, &self.options, tag_len > 0);
            put(&mut dgram, off::DATAGRAM_INDEX, &index.to_le_bytes());
            put(
                &mut dgram,
                off::POINTS_IN_DATAGRAM,
                &(n as u16).to_le_bytes(),
            );
            put(&mut dgram, off::FIRST_POINT, &(first as u32).to_le_bytes());
            let len = HEADER_LEN_V2 + block_len + tag_len;
            self.bytes
                .extend_from_slice(dgram.get(..len).unwrap_or(&[]));
            self.ends.push(self.bytes.len());
            first += n;
            // n == 0 only for an empty frame: the first point always fits.
            if first >= points.len() || n == 0 {
                break;
            }
        }
        let count = u16::try_from(self.ends.len()).map_err(|_| EncodeError::FrameTooLarge {
            points: points.len(),
        })?;
        let mut start = 0;
        for &end in &self.ends {
            let Some(d) = self.bytes.get_mut(start..end) else {
                break;
            };
            put(d, off::DATAGRAM_COUNT, &count.to_le_bytes());
            if let Some(key) = &self.options.key {
                let (signed, tag) = d.split_at_mut(d.len() - TAG_LEN);
                tag.copy_from_slice(&key.tag(signed));
            }
            start = end;
        }
        let mut sent = 0;
        let mut group_datagrams: Vec<&[u8]> = Vec::with_capacity(usize::from(group));
        let mut start = 0;
        for (i, &end) in self.ends.iter().enumerate() {
            let d = self.bytes.get(start..end).unwrap_or(&[]);
            emit(d).map_err(EncodeError::Emit)?;
            sent += 1;
            start = end;
            if group == 0 {
                continue;
            }
            group_datagrams.push(d);
            // A group ends after `group` datagrams or with the frame.
            if group_datagrams.len() == usize::from(group) || i + 1 == self.ends.len() {
                encode_parity(
                    &group_datagrams,
                    self.options.key.as_ref(),
                    &mut self.parity,
                );
                emit(&self.parity).map_err(EncodeError::Emit)?;
                sent += 1;
                group_datagrams.clear();
            }
        }
        Ok(sent)
    }
}

pub(crate) fn put(d: &mut [u8], at: usize, bytes: &[u8]) {
    if let Some(dst) = d.get_mut(at..at + bytes.len()) {
        dst.copy_from_slice(bytes);
    }
}

fn write_header(d: &mut [u8], f: &FrameHeader, options: &V2Options, tagged: bool) {
    put(d, 0, &MAGIC);
    put(
        d,
        4,
        &[PROTOCOL_VERSION_2, if tagged { FLAG_TAGGED } else { 0 }],
    );
    put(d, off::CAMERA_ID, &f.camera_id.to_le_bytes());
    put(d, off::FIELD_ID, &options.field_id.to_le_bytes());
    put(d, off::CAPTURE_TIME_NS, &f.capture_time_ns.to_le_bytes());
    put(d, off::SENT_TIME_NS, &f.sent_time_ns.to_le_bytes());
    put(d, off::FRAME_SEQ, &f.frame_seq.to_le_bytes());
    put(d, off::POINTS_IN_FRAME, &f.points_in_frame.to_le_bytes());
}
