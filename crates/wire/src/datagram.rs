//! Datagram layout: header, validation (decode) and the frame encoder.

use std::iter::FusedIterator;
use std::slice::ChunksExact;

use thiserror::Error;

use crate::auth::AuthKey;
use crate::compact::{BlockError, BlockPoints};
use crate::point::{POINT_LEN, WirePoint};
use crate::v2::{self, CompactEncoder, MAX_POINTS_PER_DATAGRAM_V2, PROTOCOL_VERSION_2, V2Options};

/// First four bytes of every datagram.
pub const MAGIC: [u8; 4] = *b"PCSD";
/// Version 1, the 8-byte point format. Header length is fixed per version.
pub const PROTOCOL_VERSION: u8 = 1;
/// Header length of version 1, in bytes.
pub const HEADER_LEN: usize = 44;
/// 1500-byte Ethernet MTU minus 20 (IPv4) minus 8 (UDP): never fragmented.
pub const MAX_DATAGRAM_LEN: usize = 1472;
/// `(MAX_DATAGRAM_LEN - HEADER_LEN) / POINT_LEN`, floored.
pub const MAX_POINTS_PER_DATAGRAM: usize = (MAX_DATAGRAM_LEN - HEADER_LEN) / POINT_LEN;
/// Largest frame the format can express: `datagram_count` is a `u16`.
pub const MAX_POINTS_PER_FRAME: u32 = u16::MAX as u32 * MAX_POINTS_PER_DATAGRAM as u32;

const _: () = assert!(MAX_POINTS_PER_DATAGRAM == 178);
const _: () = assert!(HEADER_LEN + MAX_POINTS_PER_DATAGRAM * POINT_LEN <= MAX_DATAGRAM_LEN);

/// `MAX_POINTS_PER_DATAGRAM` in the header's integer types, to avoid casts
/// scattered through the arithmetic.
const PER_DGRAM_U64: u64 = MAX_POINTS_PER_DATAGRAM as u64;

/// The per-frame part of the header: identical in every datagram of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct FrameHeader {
    pub camera_id: u16,
    /// Per camera, +1 per captured frame, wraps at `u32::MAX`.
    pub frame_seq: u32,
    /// Realtime clock (ns since the Unix epoch) when the depth frame was captured.
    pub capture_time_ns: u64,
    /// Realtime clock when the publisher began sending this frame.
    pub sent_time_ns: u64,
    pub points_in_frame: u32,
}

/// The full header of one datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct DatagramHeader {
    pub frame: FrameHeader,
    /// Index within the frame of this datagram's first point.
    pub first_point: u32,
    pub datagram_index: u16,
    pub datagram_count: u16,
    pub points_in_datagram: u16,
    /// The format of the datagram: 1 or 2.
    pub version: u8,
    /// Which field's stream this is: version 2's header field; 0 in version 1.
    pub field_id: u16,
}

/// Why a buffer is not a valid version-1 datagram. One variant per rule so
/// receivers can count each kind separately (see [`DecodeErrorKind`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum DecodeError {
    #[error("datagram too short: {len} bytes")]
    TooShort { len: usize },
    #[error("bad magic (not a PCSD datagram)")]
    BadMagic,
    #[error("unsupported protocol version {0} (this receiver knows 1 and 2)")]
    UnsupportedVersion(u8),
    #[error("datagram_count is 0")]
    ZeroDatagramCount,
    #[error("datagram_index {index} is not below datagram_count {count}")]
    BadIndex { index: u16, count: u16 },
    #[error(
        "points_in_datagram {points} exceeds {MAX_POINTS_PER_DATAGRAM} (version 1) or {MAX_POINTS_PER_DATAGRAM_V2} (version 2)"
    )]
    TooManyPoints { points: u16 },
    #[error("datagram is {len} bytes but its header implies {expected}")]
    LengthMismatch { len: usize, expected: usize },
    #[error(
        "first_point {first_point} does not fit datagram_index: {expected} expected (version 1: \
         datagram_index × {MAX_POINTS_PER_DATAGRAM}; version 2: 0 for the first datagram, \
         at least datagram_index after it)"
    )]
    BadFirstPoint { first_point: u32, expected: u64 },
    #[error("points {first_point}..{end} lie beyond points_in_frame {points_in_frame}")]
    PointsBeyondFrame {
        first_point: u32,
        end: u64,
        points_in_frame: u32,
    },
    #[error("datagram_count {count} does not match {expected} implied by points_in_frame")]
    BadDatagramCount { count: u16, expected: u64 },
    #[error("points_in_datagram {points} does not match {expected} implied for this index")]
    BadPointCount { points: u16, expected: u64 },
    // ---- version 2 only ----
    #[error("datagram is {len} bytes, more than {MAX_DATAGRAM_LEN}")]
    TooLong { len: usize },
    #[error("the receiver has a key but the datagram has no tag")]
    MissingTag,
    #[error("the datagram's tag is not its tag under the receiver's key")]
    BadTag,
    #[error("datagram_count {count} leaves no point for each datagram after this one")]
    TooManyDatagrams { count: u16 },
    #[error("a datagram of a frame with points carries none")]
    EmptyDatagram,
    #[error("the point block ends before its last point")]
    TruncatedPoints,
    #[error("a point code's value is out of its channel's range")]
    BadCode,
    #[error("bytes left after the last point")]
    TrailingBytes,
    #[error("the unused bits after the last point are not zero")]
    BadPadding,
    // ---- parity datagrams only ----
    #[error(
        "parity group {first}+{len} does not lie within the frame's {count} datagrams (1..=32 of them)"
    )]
    BadGroup { first: u16, len: u16, count: u16 },
}

impl From<BlockError> for DecodeError {
    fn from(e: BlockError) -> DecodeError {
        match e {
            BlockError::Truncated => DecodeError::TruncatedPoints,
            BlockError::BadCode => DecodeError::BadCode,
            BlockError::TrailingBytes => DecodeError::TrailingBytes,
            BlockError::BadPadding => DecodeError::BadPadding,
        }
    }
}

/// Field-less mirror of [`DecodeError`], for counting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DecodeErrorKind {
    TooShort,
    BadMagic,
    UnsupportedVersion,
    ZeroDatagramCount,
    BadIndex,
    TooManyPoints,
    LengthMismatch,
    BadFirstPoint,
    PointsBeyondFrame,
    BadDatagramCount,
    BadPointCount,
    TooLong,
    MissingTag,
    BadTag,
    TooManyDatagrams,
    EmptyDatagram,
    TruncatedPoints,
    BadCode,
    TrailingBytes,
    BadPadding,
    BadGroup,
}

impl DecodeErrorKind {
    pub const ALL: [DecodeErrorKind; 21] = [
        Self::TooShort,
        Self::BadMagic,
        Self::UnsupportedVersion,
        Self::ZeroDatagramCount,
        Self::BadIndex,
        Self::TooManyPoints,
        Self::LengthMismatch,
        Self::BadFirstPoint,
        Self::PointsBeyondFrame,
        Self::BadDatagramCount,
        Self::BadPointCount,
        Self::TooLong,
        Self::MissingTag,
        Self::BadTag,
        Self::TooManyDatagrams,
        Self::EmptyDatagram,
        Self::TruncatedPoints,
        Self::BadCode,
        Self::TrailingBytes,
        Self::BadPadding,
        Self::BadGroup,
    ];

    /// Stable snake_case name, for logs and JSON.
    pub const fn name(self) -> &'static str {
        match self {
            Self::TooShort => "too_short",
            Self::BadMagic => "bad_magic",
            Self::UnsupportedVersion => "unsupported_version",
            Self::ZeroDatagramCount => "zero_datagram_count",
            Self::BadIndex => "bad_index",
            Self::TooManyPoints => "too_many_points",
            Self::LengthMismatch => "length_mismatch",
            Self::BadFirstPoint => "bad_first_point",
            Self::PointsBeyondFrame => "points_beyond_frame",
            Self::BadDatagramCount => "bad_datagram_count",
            Self::BadPointCount => "bad_point_count",
            Self::TooLong => "too_long",
            Self::MissingTag => "missing_tag",
            Self::BadTag => "bad_tag",
            Self::TooManyDatagrams => "too_many_datagrams",
            Self::EmptyDatagram => "empty_datagram",
            Self::TruncatedPoints => "truncated_points",
            Self::BadCode => "bad_code",
            Self::TrailingBytes => "trailing_bytes",
            Self::BadPadding => "bad_padding",
            Self::BadGroup => "bad_group",
        }
    }
}

impl DecodeError {
    pub const fn kind(&self) -> DecodeErrorKind {
        match self {
            Self::TooShort { .. } => DecodeErrorKind::TooShort,
            Self::BadMagic => DecodeErrorKind::BadMagic,
            Self::UnsupportedVersion(_) => DecodeErrorKind::UnsupportedVersion,
            Self::ZeroDatagramCount => DecodeErrorKind::ZeroDatagramCount,
            Self::BadIndex { .. } => DecodeErrorKind::BadIndex,
            Self::TooManyPoints { .. } => DecodeErrorKind::TooManyPoints,
            Self::LengthMismatch { .. } => DecodeErrorKind::LengthMismatch,
            Self::BadFirstPoint { .. } => DecodeErrorKind::BadFirstPoint,
            Self::PointsBeyondFrame { .. } => DecodeErrorKind::PointsBeyondFrame,
            Self::BadDatagramCount { .. } => DecodeErrorKind::BadDatagramCount,
            Self::BadPointCount { .. } => DecodeErrorKind::BadPointCount,
            Self::TooLong { .. } => DecodeErrorKind::TooLong,
            Self::MissingTag => DecodeErrorKind::MissingTag,
            Self::BadTag => DecodeErrorKind::BadTag,
            Self::TooManyDatagrams { .. } => DecodeErrorKind::TooManyDatagrams,
            Self::EmptyDatagram => DecodeErrorKind::EmptyDatagram,
            Self::TruncatedPoints => DecodeErrorKind::TruncatedPoints,
            Self::BadCode => DecodeErrorKind::BadCode,
            Self::TrailingBytes => DecodeErrorKind::TrailingBytes,
            Self::BadPadding => DecodeErrorKind::BadPadding,
            Self::BadGroup { .. } => DecodeErrorKind::BadGroup,
        }
    }
}

/// Number of datagrams a frame of `points` points is sent in:
/// `max(1, ceil(points / 178))`, saturating at `u16::MAX` (frames above
/// [`MAX_POINTS_PER_FRAME`] cannot be encoded).
pub fn datagram_count_for(points: u32) -> u16 {
    let count = u64::from(points).div_ceil(PER_DGRAM_U64).max(1);
    u16::try_from(count).unwrap_or(u16::MAX)
}

/// A validated datagram borrowing the receive buffer.
#[derive(Clone, Copy, Debug)]
pub struct Datagram<'a> {
    header: DatagramHeader,
    flags: u8,
    points: PointBytes<'a>,
    authenticated: bool,
}

/// The points of a datagram, as the version carries them.
#[derive(Clone, Copy, Debug)]
enum PointBytes<'a> {
    /// Version 1: exactly `points_in_datagram * POINT_LEN` bytes.
    Raw(&'a [u8]),
    /// Version 2: the point block, already checked to decode.
    Compact(BlockPoints<'a>),
}

impl<'a> Datagram<'a> {
    pub fn header(&self) -> &DatagramHeader {
        &self.header
    }

    /// Flag bits as sent: version 1 defines none; version 2's bit 0 says
    /// the datagram is tagged.
    pub fn flags(&self) -> u8 {
        self.flags
    }

    /// Its tag was checked against the receiver's key (and matched).
    pub fn is_authenticated(&self) -> bool {
        self.authenticated
    }

    /// Number of points in this datagram.
    pub fn len(&self) -> usize {
        usize::from(self.header.points_in_datagram)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The `i`-th point of this datagram (not of the frame). In version 2
    /// this decodes the points before it too.
    pub fn point(&self, i: usize) -> Option<WirePoint> {
        self.points().nth(i)
    }

    pub fn points(&self) -> Points<'a> {
        Points {
            inner: match self.points {
                PointBytes::Raw(bytes) => PointsInner::Raw(bytes.chunks_exact(POINT_LEN)),
                PointBytes::Compact(block) => PointsInner::Compact(block),
            },
        }
    }
}

/// Iterator over the points of one datagram.
#[derive(Clone, Debug)]
pub struct Points<'a> {
    inner: PointsInner<'a>,
}

#[derive(Clone, Debug)]
enum PointsInner<'a> {
    Raw(ChunksExact<'a, u8>),
    Compact(BlockPoints<'a>),
}

impl Iterator for Points<'_> {
    type Item = WirePoint;

    fn next(&mut self) -> Option<WirePoint> {
        match &mut self.inner {
            PointsInner::Raw(chunks) => {
                let chunk = chunks.next()?;
                // chunks_exact yields POINT_LEN-byte slices only, so this never fails.
                let bytes: [u8; POINT_LEN] = chunk.try_into().ok()?;
                Some(WirePoint::from_le_bytes(bytes))
            }
            // decode() ran this block to its end without error.
            PointsInner::Compact(block) => block.next_point().ok().flatten(),
        }
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        match &self.inner {
            PointsInner::Raw(chunks) => chunks.size_hint(),
            PointsInner::Compact(block) => (block.len(), Some(block.len())),
        }
    }
}

impl ExactSizeIterator for Points<'_> {}
impl FusedIterator for Points<'_> {}

fn u16_at(h: &[u8; HEADER_LEN], at: usize) -> u16 {
    let mut b = [0u8; 2];
    if let Some(src) = h.get(at..at + 2) {
        b.copy_from_slice(src);
    }
    u16::from_le_bytes(b)
}

fn u32_at(h: &[u8; HEADER_LEN], at: usize) -> u32 {
    let mut b = [0u8; 4];
    if let Some(src) = h.get(at..at + 4) {
        b.copy_from_slice(src);
    }
    u32::from_le_bytes(b)
}

fn u64_at(h: &[u8; HEADER_LEN], at: usize) -> u64 {
    let mut b = [0u8; 8];
    if let Some(src) = h.get(at..at + 8) {
        b.copy_from_slice(src);
    }
    u64::from_le_bytes(b)
}

/// Header field offsets (see docs/PROTOCOL.md).
mod off {
    pub const VERSION: usize = 4;
    pub const FLAGS: usize = 5;
    pub const CAMERA_ID: usize = 6;
    pub const CAPTURE_TIME_NS: usize = 8;
    pub const SENT_TIME_NS: usize = 16;
    pub const FRAME_SEQ: usize = 24;
    pub const POINTS_IN_FRAME: usize = 28;
    pub const FIRST_POINT: usize = 32;
    pub const DATAGRAM_INDEX: usize = 36;
    pub const DATAGRAM_COUNT: usize = 38;
    pub const POINTS_IN_DATAGRAM: usize = 40;
    pub const RESERVED: usize = 42;
}

/// Validates `buf` as one datagram of version 1 or 2 (no key: a version-2
/// tag is not checked). Never panics; checks run in the order of
/// docs/PROTOCOL.md (sections 7 and 17) and the first failure is returned.
pub fn decode(buf: &[u8]) -> Result<Datagram<'_>, DecodeError> {
    decode_with(buf, None)
}

/// [`decode`] for a receiver that may hold the installation's key: with
/// one, only version-2 datagrams with a valid tag pass.
pub fn decode_with<'a>(buf: &'a [u8], key: Option<&AuthKey>) -> Result<Datagram<'a>, DecodeError> {
    match check_version(buf)? {
        PROTOCOL_VERSION => {
            if key.is_some() {
                return Err(DecodeError::MissingTag);
            }
            decode_v1(buf)
        }
        _ => {
            let parsed = v2::parse(buf, key)?;
            let block = v2::block_points(parsed.block, parsed.header.points_in_datagram)?;
            // The whole block is checked here, so iterating it cannot fail.
            let mut check = block;
            while check.next_point()?.is_some() {}
            check.finish()?;
            Ok(Datagram {
                header: parsed.header,
                flags: parsed.flags,
                points: PointBytes::Compact(block),
                authenticated: parsed.authenticated,
            })
        }
    }
}

/// [`decode_with`] in one pass for receivers: the points go into `out`
/// (cleared first; at most [`MAX_POINTS_PER_DATAGRAM_V2`] of them), the
/// header is returned. On an error `out` holds no point of the datagram.
pub fn decode_into(
    buf: &[u8],
    key: Option<&AuthKey>,
    out: &mut Vec<WirePoint>,
) -> Result<DatagramHeader, DecodeError> {
    out.clear();
    if check_version(buf)? == PROTOCOL_VERSION {
        let d = decode_with(buf, key)?;
        out.extend(d.points());
        return Ok(d.header);
    }
    let parsed = v2::parse(buf, key)?;
    let block = v2::block_points(parsed.block, parsed.header.points_in_datagram)?;
    if let Err(e) = block.decode_all(out) {
        out.clear();
        return Err(e.into());
    }
    Ok(parsed.header)
}

/// Magic and version: checked before the full header length so that a
/// future version with another header length is reported as such.
fn check_version(buf: &[u8]) -> Result<u8, DecodeError> {
    let (Some(magic), Some(&version)) = (buf.first_chunk::<4>(), buf.get(off::VERSION)) else {
        return Err(DecodeError::TooShort { len: buf.len() });
    };
    if *magic != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    if version != PROTOCOL_VERSION && version != PROTOCOL_VERSION_2 {
        return Err(DecodeError::UnsupportedVersion(version));
    }
    Ok(version)
}

fn decode_v1(buf: &[u8]) -> Result<Datagram<'_>, DecodeError> {
    let Some((h, point_bytes)) = buf.split_first_chunk::<HEADER_LEN>() else {
        return Err(DecodeError::TooShort { len: buf.len() });
    };

    let frame = FrameHeader {
        camera_id: u16_at(h, off::CAMERA_ID),
        frame_seq: u32_at(h, off::FRAME_SEQ),
        capture_time_ns: u64_at(h, off::CAPTURE_TIME_NS),
        sent_time_ns: u64_at(h, off::SENT_TIME_NS),
        points_in_frame: u32_at(h, off::POINTS_IN_FRAME),
    };
    let header = DatagramHeader {
        frame,
        first_point: u32_at(h, off::FIRST_POINT),
        datagram_index: u16_at(h, off::DATAGRAM_INDEX),
        datagram_count: u16_at(h, off::DATAGRAM_COUNT),
        points_in_datagram: u16_at(h, off::POINTS_IN_DATAGRAM),
        version: PROTOCOL_VERSION,
        field_id: 0,
    };
    let flags = h.get(off::FLAGS).copied().unwrap_or(0);
    validate(&header, buf.len())?;
    Ok(Datagram {
        header,
        flags,
        points: PointBytes::Raw(point_bytes),
        authenticated: false,
    })
}

fn validate(h: &DatagramHeader, len: usize) -> Result<(), DecodeError> {
    let (index, count, points) = (h.datagram_index, h.datagram_count, h.points_in_datagram);
    if count == 0 {
        return Err(DecodeError::ZeroDatagramCount);
    }
    if index >= count {
        return Err(DecodeError::BadIndex { index, count });
    }
    if usize::from(points) > MAX_POINTS_PER_DATAGRAM {
        return Err(DecodeError::TooManyPoints { points });
    }
    // points <= 178 here, so this cannot overflow.
    let expected_len = HEADER_LEN + usize::from(points) * POINT_LEN;
    if len != expected_len {
        return Err(DecodeError::LengthMismatch {
            len,
            expected: expected_len,
        });
    }
    // All remaining arithmetic in u64: u16 * 178 and u32 + u16 cannot overflow it.
    let expected_first = u64::from(index) * PER_DGRAM_U64;
    if u64::from(h.first_point) != expected_first {
        return Err(DecodeError::BadFirstPoint {
            first_point: h.first_point,
            expected: expected_first,
        });
    }
    let end = u64::from(h.first_point) + u64::from(points);
    if end > u64::from(h.frame.points_in_frame) {
        return Err(DecodeError::PointsBeyondFrame {
            first_point: h.first_point,
            end,
            points_in_frame: h.frame.points_in_frame,
        });
    }
    let points_in_frame = u64::from(h.frame.points_in_frame);
    let expected_count = points_in_frame.div_ceil(PER_DGRAM_U64).max(1);
    if u64::from(count) != expected_count {
        return Err(DecodeError::BadDatagramCount {
            count,
            expected: expected_count,
        });
    }
    let expected_points = if index + 1 < count {
        PER_DGRAM_U64
    } else {
        // Last datagram: the remainder. `expected_first <= points_in_frame`
        // was established above.
        points_in_frame.saturating_sub(expected_first)
    };
    if u64::from(points) != expected_points {
        return Err(DecodeError::BadPointCount {
            points,
            expected: expected_points,
        });
    }
    Ok(())
}

/// Why a frame could not be encoded.
#[derive(Debug, Error)]
pub enum EncodeError<E> {
    #[error("frame of {points} points exceeds the protocol maximum of {MAX_POINTS_PER_FRAME}")]
    FrameTooLarge { points: usize },
    #[error("header says points_in_frame = {header} but {points} points were given")]
    PointCountMismatch { header: u32, points: usize },
    #[error("emitting a datagram failed: {0}")]
    Emit(#[source] E),
}

/// Lets a publisher using `std::io` propagate encoder errors with `?`.
impl From<EncodeError<std::io::Error>> for std::io::Error {
    fn from(e: EncodeError<std::io::Error>) -> Self {
        match e {
            EncodeError::Emit(io) => io,
            other => std::io::Error::new(std::io::ErrorKind::InvalidInput, other.to_string()),
        }
    }
}

/// Splits frames into datagrams in one reusable buffer: no heap allocation
/// per frame or per datagram in version 1; version 2 keeps the frame's
/// datagrams in buffers that grow to the largest frame and are reused.
#[derive(Debug)]
pub struct FrameEncoder {
    buf: [u8; MAX_DATAGRAM_LEN],
    /// Version 2's state; `None` for version 1.
    compact: Option<Box<CompactEncoder>>,
}

impl Default for FrameEncoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameEncoder {
    /// A version-1 encoder.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_DATAGRAM_LEN],
            compact: None,
        }
    }

    /// A version-2 (compact) encoder for one field, tagging datagrams if
    /// given a key.
    pub fn v2(options: V2Options) -> Self {
        Self {
            buf: [0; MAX_DATAGRAM_LEN],
            compact: Some(Box::new(CompactEncoder::new(options))),
        }
    }

    /// The version this encoder writes.
    pub fn version(&self) -> u8 {
        match self.compact {
            None => PROTOCOL_VERSION,
            Some(_) => PROTOCOL_VERSION_2,
        }
    }

    /// Version 2's options, `None` for a version-1 encoder.
    pub fn v2_options(&self) -> Option<&V2Options> {
        self.compact.as_deref().map(CompactEncoder::options)
    }

    /// Encodes one frame and calls `emit` once per datagram, in index order,
    /// with a slice valid only for that call (version 2 with parity: each group's
    /// parity datagram after the group). Returns the number of datagrams sent.
    ///
    /// `header.points_in_frame` must equal `points.len()`. Reserved colour
    /// bits are written as 0. If `emit` fails, encoding stops there.
    pub fn encode<E>(
        &mut self,
        header: &FrameHeader,
        points: &[WirePoint],
        mut emit: impl FnMut(&[u8]) -> Result<(), E>,
    ) -> Result<usize, EncodeError<E>> {
        if let Some(compact) = &mut self.compact {
            return compact.encode(header, points, emit);
        }
        let points_in_frame = u32::try_from(points.len())
            .ok()
            .filter(|&n| n <= MAX_POINTS_PER_FRAME)
            .ok_or(EncodeError::FrameTooLarge {
                points: points.len(),
            })?;
        if header.points_in_frame != points_in_frame {
            return Err(EncodeError::PointCountMismatch {
                header: header.points_in_frame,
                points: points.len(),
            });
        }
        let count = datagram_count_for(points_in_frame);
        self.write_frame_fields(header, count);

        // A 0-point frame still sends one (empty) datagram; chunks() yields
        // nothing for an empty slice, hence the explicit empty chunk.
        let empty: &[WirePoint] = &[];
        let chunks = points
            .chunks(MAX_POINTS_PER_DATAGRAM)
            .chain(points.is_empty().then_some(empty));
        let mut sent = 0usize;
        for (index, chunk) in (0..count).zip(chunks) {
            let len = self.write_datagram(index, chunk);
            let datagram = self.buf.get(..len).unwrap_or(&[]);
            emit(datagram).map_err(EncodeError::Emit)?;
            sent += 1;
        }
        Ok(sent)
    }

    fn write_frame_fields(&mut self, f: &FrameHeader, count: u16) {
        let b = &mut self.buf;
        b[..4].copy_from_slice(&MAGIC);
        b[off::VERSION] = PROTOCOL_VERSION;
        b[off::FLAGS] = 0;
        b[off::CAMERA_ID..off::CAMERA_ID + 2].copy_from_slice(&f.camera_id.to_le_bytes());
        b[off::CAPTURE_TIME_NS..off::CAPTURE_TIME_NS + 8]
            .copy_from_slice(&f.capture_time_ns.to_le_bytes());
        b[off::SENT_TIME_NS..off::SENT_TIME_NS + 8].copy_from_slice(&f.sent_time_ns.to_le_bytes());
        b[off::FRAME_SEQ..off::FRAME_SEQ + 4].copy_from_slice(&f.frame_seq.to_le_bytes());
        b[off::POINTS_IN_FRAME..off::POINTS_IN_FRAME + 4]
            .copy_from_slice(&f.points_in_frame.to_le_bytes());
        b[off::DATAGRAM_COUNT..off::DATAGRAM_COUNT + 2].copy_from_slice(&count.to_le_bytes());
        b[off::RESERVED..off::RESERVED + 2].copy_from_slice(&[0, 0]);
    }

    /// Writes the per-datagram fields and points; returns the datagram length.
    fn write_datagram(&mut self, index: u16, chunk: &[WirePoint]) -> usize {
        let b = &mut self.buf;
        // The caller guarantees index < count <= u16::MAX and
        // chunk.len() <= 178, so neither value can overflow its field.
        let first_point = u32::from(index) * MAX_POINTS_PER_DATAGRAM as u32;
        let n = chunk.len().min(MAX_POINTS_PER_DATAGRAM);
        b[off::FIRST_POINT..off::FIRST_POINT + 4].copy_from_slice(&first_point.to_le_bytes());
        b[off::DATAGRAM_INDEX..off::DATAGRAM_INDEX + 2].copy_from_slice(&index.to_le_bytes());
        b[off::POINTS_IN_DATAGRAM..off::POINTS_IN_DATAGRAM + 2]
            .copy_from_slice(&(n as u16).to_le_bytes());
        for (dst, p) in b[HEADER_LEN..].chunks_exact_mut(POINT_LEN).zip(chunk) {
            dst.copy_from_slice(&p.to_le_bytes());
        }
        HEADER_LEN + n * POINT_LEN
    }
}

/// [`FrameEncoder::encode`] with a buffer on the stack, for callers that do
/// not keep an encoder around. Still allocation-free.
pub fn encode_frame<E>(
    header: &FrameHeader,
    points: &[WirePoint],
    emit: impl FnMut(&[u8]) -> Result<(), E>,
) -> Result<usize, EncodeError<E>> {
    FrameEncoder::new().encode(header, points, emit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::point::pack_rgb555;
    use std::convert::Infallible;

    pub(crate) fn sample_points(n: usize, salt: u16) -> Vec<WirePoint> {
        (0..n)
            .map(|i| {
                let i16v = (i % 30000) as i16;
                WirePoint::new(
                    i16v,
                    i16v.wrapping_mul(3).wrapping_sub(salt as i16),
                    -(i16v / 2),
                    ((i as u16).wrapping_mul(31) ^ salt) & 0x7fff,
                )
            })
            .collect()
    }

    fn header(points: usize) -> FrameHeader {
        FrameHeader {
            camera_id: 3,
            frame_seq: 0xdead_beef,
            capture_time_ns: 1_700_000_000_000_000_000,
            sent_time_ns: 1_700_000_000_002_000_000,
            points_in_frame: points as u32,
        }
    }

    fn encode_all(h: &FrameHeader, pts: &[WirePoint]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let n = encode_frame(h, pts, |d| {
            out.push(d.to_vec());
            Ok::<(), Infallible>(())
        })
        .unwrap();
        assert_eq!(n, out.len());
        out
    }

    #[test]
    fn constants() {
        assert_eq!(HEADER_LEN, 44);
        assert_eq!(POINT_LEN, 8);
        assert_eq!(MAX_DATAGRAM_LEN, 1472);
        assert_eq!(MAX_POINTS_PER_DATAGRAM, 178);
        assert_eq!(datagram_count_for(0), 1);
        assert_eq!(datagram_count_for(1), 1);
        assert_eq!(datagram_count_for(178), 1);
        assert_eq!(datagram_count_for(179), 2);
        assert_eq!(datagram_count_for(MAX_POINTS_PER_FRAME), u16::MAX);
        assert_eq!(datagram_count_for(u32::MAX), u16::MAX);
    }

    #[test]
    fn roundtrip_sizes() {
        for n in [0usize, 1, 177, 178, 179, 356, 357, 10_000] {
            let h = header(n);
            let pts = sample_points(n, 7);
            let dgrams = encode_all(&h, &pts);
            assert_eq!(
                dgrams.len(),
                usize::from(datagram_count_for(n as u32)),
                "n={n}"
            );
            let mut decoded = Vec::new();
            for (i, d) in dgrams.iter().enumerate() {
                assert!(d.len() <= MAX_DATAGRAM_LEN);
                let dg = decode(d).unwrap();
                let dh = dg.header();
                assert_eq!(dh.frame, h);
                assert_eq!(usize::from(dh.datagram_index), i);
                assert_eq!(dh.datagram_count as usize, dgrams.len());
                assert_eq!(dh.first_point as usize, i * MAX_POINTS_PER_DATAGRAM);
                if i + 1 < dgrams.len() {
                    assert_eq!(dg.len(), MAX_POINTS_PER_DATAGRAM);
                    assert_eq!(d.len(), MAX_DATAGRAM_LEN - 4, "full datagrams: 44 + 178*8");
                }
                assert_eq!(dg.points().len(), dg.len());
                for (j, p) in dg.points().enumerate() {
                    assert_eq!(dg.point(j), Some(p));
                }
                assert_eq!(dg.point(dg.len()), None);
                decoded.extend(dg.points());
            }
            assert_eq!(decoded, pts, "n={n}");
        }
    }

    #[test]
    fn zero_point_frame_is_one_empty_datagram() {
        let dgrams = encode_all(&header(0), &[]);
        assert_eq!(dgrams.len(), 1);
        assert_eq!(dgrams[0].len(), HEADER_LEN);
        let dg = decode(&dgrams[0]).unwrap();
        assert!(dg.is_empty());
        assert_eq!(dg.header().datagram_count, 1);
    }

    #[test]
    fn encoder_rejects_mismatched_count_and_stops_on_emit_error() {
        let pts = sample_points(400, 0);
        let err = encode_frame(&header(399), &pts, |_| Ok::<(), Infallible>(())).unwrap_err();
        assert!(matches!(
            err,
            EncodeError::PointCountMismatch {
                header: 399,
                points: 400
            }
        ));
        let mut calls = 0;
        let err = encode_frame(&header(400), &pts, |_| {
            calls += 1;
            if calls == 2 { Err("boom") } else { Ok(()) }
        })
        .unwrap_err();
        assert!(matches!(err, EncodeError::Emit("boom")));
        assert_eq!(calls, 2);
        let io: std::io::Error = EncodeError::<std::io::Error>::FrameTooLarge { points: 1 }.into();
        assert_eq!(io.kind(), std::io::ErrorKind::InvalidInput);
    }

    #[test]
    fn encoder_reuse_leaves_no_stale_bytes() {
        let mut enc = FrameEncoder::new();
        let big = sample_points(178, 1);
        enc.encode(&header(178), &big, |_| Ok::<(), Infallible>(()))
            .unwrap();
        let small = sample_points(2, 2);
        let mut got = Vec::new();
        enc.encode(&header(2), &small, |d| {
            got = d.to_vec();
            Ok::<(), Infallible>(())
        })
        .unwrap();
        assert_eq!(got.len(), HEADER_LEN + 16);
        assert_eq!(decode(&got).unwrap().points().collect::<Vec<_>>(), small);
    }

    /// The worked example in docs/PROTOCOL.md, byte for byte.
    #[test]
    fn worked_example_matches_protocol_doc() {
        let h = FrameHeader {
            camera_id: 1,
            frame_seq: 42,
            capture_time_ns: 1_700_000_000_000_000_000,
            sent_time_ns: 1_700_000_000_005_000_000,
            points_in_frame: 2,
        };
        let pts = [
            WirePoint::new(1500, -750, 120, pack_rgb555(255, 128, 0)),
            WirePoint::new(-4500, 3000, 0, pack_rgb555(0, 0, 255)),
        ];
        let dgrams = encode_all(&h, &pts);
        assert_eq!(dgrams.len(), 1);
        let expected_hex = "\
            50435344 01 00 0100 \
            00002a36fe9c9717 \
            404b7636fe9c9717 \
            2a000000 02000000 00000000 \
            0000 0100 0200 0000 \
            dc05 12fd 7800 007e \
            6cee b80b 0000 1f00";
        let expected: Vec<u8> = expected_hex
            .split_whitespace()
            .collect::<String>()
            .as_bytes()
            .chunks(2)
            .map(|c| u8::from_str_radix(std::str::from_utf8(c).unwrap(), 16).unwrap())
            .collect();
        assert_eq!(dgrams[0], expected);
        let dg = decode(&expected).unwrap();
        assert_eq!(dg.header().frame, h);
        assert_eq!(dg.points().collect::<Vec<_>>(), pts);
        assert_eq!(pts[0].rgb(), [255, 132, 0]);
    }

    // ---- one crafted bad datagram per validation rule ----

    /// A valid 3-datagram frame of 400 points (178 + 178 + 44); returns the
    /// datagram with the given index.
    fn valid(index: usize) -> Vec<u8> {
        let h = header(400);
        encode_all(&h, &sample_points(400, 9)).swap_remove(index)
    }

    fn set_u16(d: &mut [u8], at: usize, v: u16) {
        d[at..at + 2].copy_from_slice(&v.to_le_bytes());
    }

    fn set_u32(d: &mut [u8], at: usize, v: u32) {
        d[at..at + 4].copy_from_slice(&v.to_le_bytes());
    }

    fn err(d: &[u8]) -> DecodeError {
        decode(d).unwrap_err()
    }

    #[test]
    fn rule_too_short() {
        assert_eq!(err(&[]), DecodeError::TooShort { len: 0 });
        assert_eq!(err(b"PCSD"), DecodeError::TooShort { len: 4 });
        let d = valid(0);
        assert_eq!(err(&d[..43]), DecodeError::TooShort { len: 43 });
    }

    #[test]
    fn rule_magic() {
        let mut d = valid(0);
        d[0] = b'X';
        assert_eq!(err(&d), DecodeError::BadMagic);
        assert_eq!(err(b"XXXXX"), DecodeError::BadMagic);
    }

    #[test]
    fn rule_version() {
        let mut d = valid(0);
        d[4] = 3;
        assert_eq!(err(&d), DecodeError::UnsupportedVersion(3));
        // Reported as a version problem even if the header is short.
        assert_eq!(err(b"PCSD\x00"), DecodeError::UnsupportedVersion(0));
    }

    #[test]
    fn flags_and_reserved_are_ignored() {
        let mut d = valid(1);
        d[5] = 0xff;
        d[42] = 0xaa;
        d[43] = 0x55;
        let dg = decode(&d).unwrap();
        assert_eq!(dg.flags(), 0xff);
        assert_eq!(dg.len(), 178);
    }

    #[test]
    fn rule_zero_count() {
        let mut d = valid(0);
        set_u16(&mut d, off::DATAGRAM_COUNT, 0);
        assert_eq!(err(&d), DecodeError::ZeroDatagramCount);
    }

    #[test]
    fn rule_index_below_count() {
        let mut d = valid(2);
        set_u16(&mut d, off::DATAGRAM_INDEX, 3);
        assert_eq!(err(&d), DecodeError::BadIndex { index: 3, count: 3 });
    }

    #[test]
    fn rule_max_points_per_datagram() {
        let mut d = valid(0);
        set_u16(&mut d, off::POINTS_IN_DATAGRAM, 179);
        d.extend_from_slice(&[0; 8]);
        assert_eq!(err(&d), DecodeError::TooManyPoints { points: 179 });
    }

    #[test]
    fn rule_exact_length() {
        let d = valid(0);
        assert_eq!(
            err(&d[..d.len() - 1]),
            DecodeError::LengthMismatch {
                len: d.len() - 1,
                expected: d.len()
            }
        );
        let mut longer = d.clone();
        longer.push(0);
        assert!(matches!(err(&longer), DecodeError::LengthMismatch { .. }));
    }

    #[test]
    fn rule_first_point() {
        let mut d = valid(1);
        set_u32(&mut d, off::FIRST_POINT, 177);
        assert_eq!(
            err(&d),
            DecodeError::BadFirstPoint {
                first_point: 177,
                expected: 178
            }
        );
    }

    #[test]
    fn rule_points_within_frame() {
        // Single-datagram frame claiming 100 points but carrying 150.
        let mut d = encode_all(&header(150), &sample_points(150, 0)).remove(0);
        set_u32(&mut d, off::POINTS_IN_FRAME, 100);
        assert!(matches!(
            err(&d),
            DecodeError::PointsBeyondFrame { end: 150, .. }
        ));
    }

    #[test]
    fn rule_datagram_count_matches_points_in_frame() {
        let mut d = valid(0);
        set_u16(&mut d, off::DATAGRAM_COUNT, 4);
        assert_eq!(
            err(&d),
            DecodeError::BadDatagramCount {
                count: 4,
                expected: 3
            }
        );
        // 0-point frame sent as 2 datagrams.
        let mut d = encode_all(&header(0), &[]).remove(0);
        set_u16(&mut d, off::DATAGRAM_COUNT, 2);
        assert!(matches!(
            err(&d),
            DecodeError::BadDatagramCount { expected: 1, .. }
        ));
    }

    #[test]
    fn rule_points_in_datagram_matches_index() {
        // Last datagram (index 2) must carry 400 - 356 = 44 points.
        let mut d = valid(2);
        set_u16(&mut d, off::POINTS_IN_DATAGRAM, 43);
        d.truncate(d.len() - 8);
        assert_eq!(
            err(&d),
            DecodeError::BadPointCount {
                points: 43,
                expected: 44
            }
        );
        // A non-last datagram must be full.
        let mut d = valid(0);
        set_u16(&mut d, off::POINTS_IN_DATAGRAM, 100);
        d.truncate(HEADER_LEN + 800);
        assert!(matches!(
            err(&d),
            DecodeError::BadPointCount { expected: 178, .. }
        ));
    }

    #[test]
    fn every_kind_has_a_name() {
        let mut names: Vec<_> = DecodeErrorKind::ALL.iter().map(|k| k.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), DecodeErrorKind::ALL.len());
    }
}
