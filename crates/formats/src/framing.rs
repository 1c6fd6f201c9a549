//! What pcs's two recording formats ([`crate::recording`] and
//! [`crate::kinect2_raw`]) share in reading a frame back: a frame is a
//! fixed header (4 bytes of magic, then the frame number as a u64 LE at
//! offset 4, then the format's own fields), a body whose length that
//! header gives, and a CRC-32 (IEEE, u32 LE) of everything before it.
//!
//! One reader of that framing, so that a truncation, a bad CRC or a frame
//! out of order is caught the same way in both formats; each format maps a
//! [`FrameFault`] into its own problem type, which names the frame and its
//! offset in the file.

use std::io::Read;

/// Length of a frame's CRC (after its body).
pub(crate) const FRAME_CRC_LEN: usize = 4;

/// Reads until `buf` is full or the input ends; how much was read (less
/// than `buf.len()` only at the end of the input).
pub(crate) fn read_full(input: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while let Some(rest) = buf.get_mut(filled..).filter(|r| !r.is_empty()) {
        match input.read(rest) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

/// `N` bytes of `b` at `at`, zeros where `b` is shorter (the callers have
/// checked the length, or report the short read themselves).
pub(crate) fn le<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut a = [0u8; N];
    if let Some(s) = b.get(at..at + N) {
        a.copy_from_slice(s);
    }
    a
}

pub(crate) fn le_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes(le(b, at))
}

pub(crate) fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(le(b, at))
}

pub(crate) fn le_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(le(b, at))
}

pub(crate) fn le_f32(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(le(b, at))
}

/// What is wrong with a frame's framing.
#[derive(Debug)]
pub(crate) enum FrameFault {
    /// The input could not be read.
    Io(std::io::Error),
    /// The input ends inside the frame: it needs `needed` bytes, `found`
    /// are there.
    Truncated { needed: usize, found: usize },
    /// The stored CRC is not that of the frame's bytes.
    Crc { stored: u32, computed: u32 },
    /// The frame's number is not its place in the file.
    FrameNumber { found: u64 },
    /// The frame does not start with the format's frame magic.
    Magic { found: [u8; 4] },
}

/// The `$problem` (a format's problem enum, whose `Io`, `Truncated`,
/// `Crc`, `FrameNumber` and `FrameMagic` variants name the frame and its
/// offset, as both formats' do) of a [`FrameFault`] of frame `$frame` at `$offset`.
macro_rules! frame_problem {
    ($problem:ident, $fault:expr, $frame:expr, $offset:expr) => {{
        let (frame, offset) = ($frame, $offset);
        match $fault {
            $crate::framing::FrameFault::Io(source) => $problem::Io {
                action: "read a frame",
                offset,
                source,
            },
            $crate::framing::FrameFault::Truncated { needed, found } => $problem::Truncated {
                frame,
                offset,
                needed,
                found,
            },
            $crate::framing::FrameFault::Crc { stored, computed } => $problem::Crc {
                frame,
                offset,
                stored,
                computed,
            },
            $crate::framing::FrameFault::FrameNumber { found } => $problem::FrameNumber {
                frame,
                offset,
                found,
            },
            $crate::framing::FrameFault::Magic { found } => $problem::FrameMagic {
                frame,
                offset,
                found,
            },
        }
    }};
}
pub(crate) use frame_problem;

/// Reads a frame's header of `header_len` bytes into `buffer` (resized to
/// it): how many bytes the input held, at most `header_len` (0: the input
/// ended before the frame, the end of the recording). The bytes it held
/// must start with `magic`; a shorter header is left for
/// [`read_rest_of_frame`] to report as a truncation.
pub(crate) fn read_frame_header(
    input: &mut impl Read,
    buffer: &mut Vec<u8>,
    header_len: usize,
    magic: &[u8; 4],
) -> Result<usize, FrameFault> {
    buffer.clear();
    buffer.resize(header_len, 0);
    let got = read_full(input, buffer).map_err(FrameFault::Io)?;
    if got >= 4 && buffer.get(..4) != Some(&magic[..]) {
        return Err(FrameFault::Magic {
            found: le(buffer, 0),
        });
    }
    Ok(got)
}

/// Reads the rest of the frame `index` of `len` bytes (header, body and
/// CRC) whose first `got` bytes, at most `header_len`, are in `buffer`,
/// and checks its CRC and its number. On success `buffer` holds the whole
/// frame.
///
/// The buffer grows by what the input holds, not by what the header
/// claims: a short file whose header claims a huge frame costs its own size.
pub(crate) fn read_rest_of_frame(
    input: &mut impl Read,
    buffer: &mut Vec<u8>,
    got: usize,
    header_len: usize,
    len: usize,
    index: u64,
) -> Result<(), FrameFault> {
    let truncated = |found| FrameFault::Truncated { needed: len, found };
    if got < header_len {
        return Err(truncated(got));
    }
    buffer.truncate(header_len);
    let rest = len.saturating_sub(header_len) as u64;
    let got = header_len
        + input
            .take(rest)
            .read_to_end(buffer)
            .map_err(FrameFault::Io)?;
    if got < len {
        return Err(truncated(got));
    }
    let crc_at = len - FRAME_CRC_LEN;
    let stored = le_u32(buffer, crc_at);
    let computed = crc32fast::hash(buffer.get(..crc_at).unwrap_or_default());
    if stored != computed {
        return Err(FrameFault::Crc { stored, computed });
    }
    let found = le_u64(buffer, 4);
    if found != index {
        return Err(FrameFault::FrameNumber { found });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER_LEN: usize = 16;

    /// A frame: magic, number, 4 bytes of the format's own, `body`, CRC.
    fn frame(index: u64, body: &[u8]) -> Vec<u8> {
        let mut b = b"TEST".to_vec();
        b.extend_from_slice(&index.to_le_bytes());
        b.extend_from_slice(&(body.len() as u32).to_le_bytes());
        b.extend_from_slice(body);
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// Reads frame `index` from `bytes` as a format reader does.
    fn read(bytes: &[u8], index: u64) -> Result<Vec<u8>, FrameFault> {
        let mut input = bytes;
        let mut buffer = Vec::new();
        let got = read_frame_header(&mut input, &mut buffer, HEADER_LEN, b"TEST")?;
        let len = HEADER_LEN + le_u32(&buffer, 12) as usize + FRAME_CRC_LEN;
        read_rest_of_frame(&mut input, &mut buffer, got, HEADER_LEN, len, index)?;
        Ok(buffer)
    }

    #[test]
    fn a_whole_frame_reads_back_whole() {
        let bytes = frame(3, b"payload");
        assert_eq!(read(&bytes, 3).expect("a whole frame"), bytes);
    }

    #[test]
    fn a_cut_in_the_header_or_the_body_is_a_truncation_of_the_whole_frame() {
        let bytes = frame(0, b"payload");
        for cut in [5, HEADER_LEN + 2, bytes.len() - 1] {
            match read(&bytes[..cut], 0) {
                Err(FrameFault::Truncated { needed, found }) => {
                    // A cut header cannot say the frame's length: the
                    // format reader supplies the length it expects.
                    if cut >= HEADER_LEN {
                        assert_eq!(needed, bytes.len());
                    }
                    assert_eq!(found, cut);
                }
                other => panic!("cut at {cut}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_flipped_body_byte_is_a_crc_mismatch() {
        let mut bytes = frame(0, b"payload");
        bytes[HEADER_LEN + 1] ^= 0x10;
        assert!(matches!(read(&bytes, 0), Err(FrameFault::Crc { .. })));
    }

    #[test]
    fn a_frame_out_of_place_names_the_number_it_holds() {
        let bytes = frame(7, b"payload");
        assert!(matches!(
            read(&bytes, 6),
            Err(FrameFault::FrameNumber { found: 7 })
        ));
    }

    #[test]
    fn a_frame_without_the_magic_names_what_it_starts_with() {
        let mut bytes = frame(0, b"payload");
        bytes[..4].copy_from_slice(b"JUNK");
        assert!(matches!(
            read(&bytes, 0),
            Err(FrameFault::Magic { found }) if &found == b"JUNK"
        ));
    }

    #[test]
    fn short_slices_read_as_zeros() {
        assert_eq!(le_u32(&[1, 2], 0), 0);
        assert_eq!(le_u16(&[1, 2, 3], 1), 0x0302);
        assert_eq!(le_f32(&1.5f32.to_le_bytes(), 0), 1.5);
    }
}
