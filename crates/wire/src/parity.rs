//! Parity datagrams of version 2 (docs/PROTOCOL.md section 25): one XOR
//! parity datagram per group of consecutive data datagrams of a frame, from
//! which a receiver rebuilds the group's one lost datagram, byte for byte.
//!
//! The parity datagram has its own version byte ([`PARITY_VERSION_2`]), so a
//! receiver that does not know parity drops it as an unknown version (a
//! flag would not do: receivers ignore unknown flags, and would read the
//! parity's bytes as points).

use crate::auth::AuthKey;
use crate::datagram::{DecodeError, FrameHeader, MAGIC};
use crate::v2::{HEADER_LEN_V2, frame_header_at, off, put, signed_part, u16_at, u32_at};

/// The version byte of a parity datagram over version-2 data datagrams:
/// the high bit marks parity, the low bits name the data's version.
pub const PARITY_VERSION_2: u8 = 0x80 | crate::v2::PROTOCOL_VERSION_2;
/// Header length of a parity datagram, in bytes.
pub const PARITY_HEADER_LEN: usize = 48;
/// Most data datagrams one parity datagram may cover (`--parity K`).
pub const MAX_PARITY_GROUP: u16 = 32;
/// Bytes a data datagram leaves free when its frame carries parity, so the
/// parity datagram (4 more header bytes, and its own tag when tagged, added
/// by the caller) still fits in [`MAX_DATAGRAM_LEN`].
pub(crate) const PARITY_EXTRA: usize = PARITY_HEADER_LEN - HEADER_LEN_V2;

/// Header fields a parity datagram has in place of, or beyond, a data
/// datagram's (the other fields are at a data datagram's offsets).
pub(crate) mod poff {
    pub const GROUP_FIRST: usize = 10;
    pub const GROUP_LEN: usize = 14;
    pub const FIRST_POINT_XOR: usize = 40;
    pub const POINTS_XOR: usize = 44;
    pub const LENGTH_XOR: usize = 46;
}

/// A validated parity datagram borrowing the receive buffer.
#[derive(Clone, Copy, Debug)]
pub struct ParityDatagram<'a> {
    /// The per-frame fields of the frame it protects.
    pub frame: FrameHeader,
    pub field_id: u16,
    /// The flags byte of the covered data datagrams.
    pub flags: u8,
    /// Data datagrams in the frame.
    pub datagram_count: u16,
    /// Index of the first data datagram covered.
    pub group_first: u16,
    /// Data datagrams covered: `group_first .. group_first + group_len`.
    pub group_len: u16,
    /// XOR of the covered datagrams' `first_point`.
    pub first_point_xor: u32,
    /// XOR of their `points_in_datagram`.
    pub points_xor: u16,
    /// XOR of their lengths in bytes.
    pub length_xor: u16,
    /// XOR of their bytes from offset 44 to their end (tag included), each
    /// padded with zeros to the longest.
    pub block: &'a [u8],
    /// Its own tag was checked under the receiver's key.
    pub authenticated: bool,
}

/// Whether `buf` says it is a parity datagram (magic and version byte); it
/// is then for [`decode_parity`], not the data decoders.
pub fn is_parity(buf: &[u8]) -> bool {
    buf.first_chunk::<4>() == Some(&MAGIC) && buf.get(4) == Some(&PARITY_VERSION_2)
}

/// Validates a parity datagram by the rules of docs/PROTOCOL.md section 25,
/// in their order; with a key, its own tag must be right. Never panics.
pub fn decode_parity<'a>(
    buf: &'a [u8],
    key: Option<&AuthKey>,
) -> Result<ParityDatagram<'a>, DecodeError> {
    let (Some(magic), Some(&version)) = (buf.first_chunk::<4>(), buf.get(4)) else {
        return Err(DecodeError::TooShort { len: buf.len() });
    };
    if *magic != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    if version != PARITY_VERSION_2 {
        return Err(DecodeError::UnsupportedVersion(version));
    }
    let flags = buf.get(off::FLAGS).copied().unwrap_or(0);
    let (signed, authenticated) = signed_part(buf, flags, PARITY_HEADER_LEN, key)?;
    let p = ParityDatagram {
        frame: frame_header_at(buf),
        field_id: u16_at(buf, off::FIELD_ID),
        flags,
        datagram_count: u16_at(buf, off::DATAGRAM_COUNT),
        group_first: u16_at(buf, poff::GROUP_FIRST),
        group_len: u16_at(buf, poff::GROUP_LEN),
        first_point_xor: u32_at(buf, poff::FIRST_POINT_XOR),
        points_xor: u16_at(buf, poff::POINTS_XOR),
        length_xor: u16_at(buf, poff::LENGTH_XOR),
        block: signed.get(PARITY_HEADER_LEN..).unwrap_or(&[]),
        authenticated,
    };
    let count = p.datagram_count;
    if count == 0 {
        return Err(DecodeError::ZeroDatagramCount);
    }
    // Every data datagram of a frame with points carries one.
    if u32::from(count) > p.frame.points_in_frame.max(1) {
        return Err(DecodeError::TooManyDatagrams { count });
    }
    let end = u32::from(p.group_first) + u32::from(p.group_len);
    if p.group_len == 0 || p.group_len > MAX_PARITY_GROUP || end > u32::from(count) {
        return Err(DecodeError::BadGroup {
            first: p.group_first,
            len: p.group_len,
            count,
        });
    }
    Ok(p)
}

/// Writes into `out` (cleared first) the parity datagram of `group`:
/// consecutive data datagrams of one version-2 frame, as sent (tags
/// included), each at most `MAX_DATAGRAM_LEN − 4` bytes (`− 20` when
/// tagged). With a key the parity datagram is tagged too. An empty group
/// writes nothing.
pub fn encode_parity(group: &[&[u8]], key: Option<&AuthKey>, out: &mut Vec<u8>) {
    out.clear();
    let Some(first) = group.first() else {
        return;
    };
    let longest = group.iter().map(|d| d.len()).max().unwrap_or(0);
    let block_len = longest.saturating_sub(HEADER_LEN_V2);
    out.resize(PARITY_HEADER_LEN + block_len, 0);
    put(out, 0, first.get(..HEADER_LEN_V2).unwrap_or(&[]));
    put(out, 4, &[PARITY_VERSION_2]);
    put(out, poff::GROUP_LEN, &(group.len() as u16).to_le_bytes());
    let (mut first_xor, mut points_xor, mut length_xor) = (0u32, 0u16, 0u16);
    for d in group {
        first_xor ^= u32_at(d, off::FIRST_POINT);
        points_xor ^= u16_at(d, off::POINTS_IN_DATAGRAM);
        length_xor ^= d.len() as u16;
        let payload = d.get(HEADER_LEN_V2..).unwrap_or(&[]);
        let block = out.get_mut(PARITY_HEADER_LEN..).unwrap_or(&mut []);
        for (b, x) in block.iter_mut().zip(payload) {
            *b ^= x;
        }
    }
    put(out, poff::FIRST_POINT_XOR, &first_xor.to_le_bytes());
    put(out, poff::POINTS_XOR, &points_xor.to_le_bytes());
    put(out, poff::LENGTH_XOR, &length_xor.to_le_bytes());
    if let Some(key) = key {
        let tag = key.tag(out);
        out.extend_from_slice(&tag);
    }
}

/// Rebuilds into `out` the data datagram `missing` of `parity`'s group from
/// the group's `others` (every other datagram of it, as received). `false`
/// if they do not fit the parity (a datagram longer than its block, a
/// length out of range, or non-zero padding); the rebuilt bytes must still
/// pass the data decoder, tag included, as if received.
pub(crate) fn rebuild<'a>(
    parity: &ParityDatagram<'_>,
    missing: u16,
    others: impl Iterator<Item = &'a [u8]>,
    out: &mut Vec<u8>,
) -> bool {
    let (mut first, mut points, mut len) =
        (parity.first_point_xor, parity.points_xor, parity.length_xor);
    out.clear();
    out.resize(HEADER_LEN_V2, 0);
    out.extend_from_slice(parity.block);
    for d in others {
        first ^= u32_at(d, off::FIRST_POINT);
        points ^= u16_at(d, off::POINTS_IN_DATAGRAM);
        len ^= d.len() as u16;
        let payload = d.get(HEADER_LEN_V2..).unwrap_or(&[]);
        if payload.len() > parity.block.len() {
            return false;
        }
        for (b, x) in out.iter_mut().skip(HEADER_LEN_V2).zip(payload) {
            *b ^= x;
        }
    }
    let len = usize::from(len);
    if len < HEADER_LEN_V2 || len > out.len() {
        return false;
    }
    if out
        .get(len..)
        .is_some_and(|pad| pad.iter().any(|&b| b != 0))
    {
        return false;
    }
    out.truncate(len);
    let f = &parity.frame;
    put(out, 0, &MAGIC);
    put(out, 4, &[crate::v2::PROTOCOL_VERSION_2, parity.flags]);
    put(out, off::CAMERA_ID, &f.camera_id.to_le_bytes());
    put(out, off::FIELD_ID, &parity.field_id.to_le_bytes());
    put(out, off::DATAGRAM_INDEX, &missing.to_le_bytes());
    put(
        out,
        off::DATAGRAM_COUNT,
        &parity.datagram_count.to_le_bytes(),
    );
    put(out, off::POINTS_IN_DATAGRAM, &points.to_le_bytes());
    put(out, off::CAPTURE_TIME_NS, &f.capture_time_ns.to_le_bytes());
    put(out, off::SENT_TIME_NS, &f.sent_time_ns.to_le_bytes());
    put(out, off::FRAME_SEQ, &f.frame_seq.to_le_bytes());
    put(out, off::POINTS_IN_FRAME, &f.points_in_frame.to_le_bytes());
    put(out, off::FIRST_POINT, &first.to_le_bytes());
    true
}
