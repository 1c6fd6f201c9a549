//! LZF (Marc Lehmann's liblzf format), as used inside PCD
//! `binary_compressed` data.
//!
//! Written here rather than taken from the `lzf` crate: that crate is
//! deprecated and uses `unsafe`, and the format is tiny. A stream is a
//! sequence of runs, each starting with a control byte `c`:
//!
//! - `c < 32`: a literal run; the next `c + 1` bytes are copied as they are.
//! - otherwise a back-reference: `len = c >> 5` (if 7, add the next byte),
//!   then one more byte `lo`; copy `len + 2` bytes starting
//!   `((c & 0x1f) << 8) + lo + 1` bytes back in the output (the source may
//!   overlap the bytes being written, which repeats a pattern).
//!
//! [`decompress`] checks every run against the input and the declared output
//! size, so a corrupt stream is an error, never a panic or an over-read.

/// The longest literal run one control byte can announce.
const MAX_LITERAL: usize = 32;
/// The farthest a back-reference can reach (13 bits of offset, plus one).
const MAX_DISTANCE: usize = 1 << 13;
/// The longest back-reference: 7 + 255 from the length fields, plus 2.
const MAX_MATCH: usize = 264;
/// Hash table size (2^14 entries): liblzf's default quality/speed trade-off.
const HASH_BITS: u32 = 14;

/// A corrupt or truncated LZF stream. Offsets are into the compressed bytes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LzfError {
    #[error("LZF stream ends inside the {what} that starts at compressed byte {offset}")]
    Truncated { offset: usize, what: &'static str },
    #[error(
        "LZF back-reference at compressed byte {offset} reaches {distance} bytes back, but only {available} bytes have been produced"
    )]
    BadReference {
        offset: usize,
        distance: usize,
        available: usize,
    },
    #[error(
        "LZF run at compressed byte {offset} would produce more than the declared {expected} bytes"
    )]
    TooLong { offset: usize, expected: usize },
    #[error("LZF stream produced {produced} bytes but {expected} were declared")]
    TooShort { produced: usize, expected: usize },
}

/// Decompresses one LZF block that must expand to exactly `expected_len`
/// bytes (PCD stores that size beside the block).
pub fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, LzfError> {
    // One input byte can yield at most 88 output bytes (3 bytes → 264), so a
    // lying size field cannot make us reserve more than the data justifies.
    let mut out = Vec::with_capacity(expected_len.min(input.len().saturating_mul(88)));
    let mut i = 0;
    while let Some(&ctrl) = input.get(i) {
        let start = i;
        i += 1;
        if usize::from(ctrl) < MAX_LITERAL {
            let len = usize::from(ctrl) + 1;
            let literal = input.get(i..i + len).ok_or(LzfError::Truncated {
                offset: start,
                what: "literal run",
            })?;
            if out.len() + len > expected_len {
                return Err(LzfError::TooLong {
                    offset: start,
                    expected: expected_len,
                });
            }
            out.extend_from_slice(literal);
            i += len;
        } else {
            let truncated = LzfError::Truncated {
                offset: start,
                what: "back-reference",
            };
            let mut len = usize::from(ctrl >> 5);
            if len == 7 {
                len += usize::from(*input.get(i).ok_or(truncated.clone())?);
                i += 1;
            }
            let lo = *input.get(i).ok_or(truncated)?;
            i += 1;
            let len = len + 2;
            let distance = (usize::from(ctrl & 0x1f) << 8) + usize::from(lo) + 1;
            if distance > out.len() {
                return Err(LzfError::BadReference {
                    offset: start,
                    distance,
                    available: out.len(),
                });
            }
            if out.len() + len > expected_len {
                return Err(LzfError::TooLong {
                    offset: start,
                    expected: expected_len,
                });
            }
            // Copy in chunks of at most `distance`: each chunk's source is
            // already written, and an overlapping reference repeats the
            // pattern exactly as a byte-by-byte copy would.
            let mut remaining = len;
            while remaining > 0 {
                let from = out.len() - distance;
                let n = remaining.min(distance);
                out.extend_from_within(from..from + n);
                remaining -= n;
            }
        }
    }
    if out.len() != expected_len {
        return Err(LzfError::TooShort {
            produced: out.len(),
            expected: expected_len,
        });
    }
    Ok(out)
}

/// Compresses `input` into one LZF block that liblzf (and so PCL) reads.
///
/// Greedy matching with a hash of the next three bytes, like liblzf; the
/// output is never more than `input.len() + input.len() / 32 + 1` bytes.
pub fn compress(input: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(input.len() / 2 + 16);
    let mut table = vec![usize::MAX; 1 << HASH_BITS];
    // Index in `out` of the pending literal run's control byte, and its length.
    let mut lit_ctrl = out.len();
    out.push(0);
    let mut lit_len = 0usize;

    let mut i = 0;
    while i < input.len() {
        let found = match input.get(i..i + 3) {
            Some(&[a, b, c]) => {
                let key = u32::from_le_bytes([a, b, c, 0]);
                let slot = (key.wrapping_mul(2_654_435_761) >> (32 - HASH_BITS)) as usize;
                let candidate = table.get(slot).copied().unwrap_or(usize::MAX);
                if let Some(entry) = table.get_mut(slot) {
                    *entry = i;
                }
                (candidate < i && i - candidate <= MAX_DISTANCE)
                    .then(|| match_len(input, candidate, i))
                    .filter(|&len| len >= 3)
                    .map(|len| (candidate, len))
            }
            _ => None,
        };
        match found {
            Some((candidate, len)) => {
                close_literal(&mut out, lit_ctrl, lit_len);
                let offset = i - candidate - 1;
                let code = len - 2;
                let hi = ((offset >> 8) & 0x1f) as u8;
                if code < 7 {
                    out.push(((code as u8) << 5) | hi);
                } else {
                    out.push((7 << 5) | hi);
                    out.push((code - 7) as u8);
                }
                out.push((offset & 0xff) as u8);
                i += len;
                lit_ctrl = out.len();
                out.push(0);
                lit_len = 0;
            }
            None => {
                if let Some(&byte) = input.get(i) {
                    out.push(byte);
                }
                lit_len += 1;
                i += 1;
                if lit_len == MAX_LITERAL {
                    close_literal(&mut out, lit_ctrl, lit_len);
                    lit_ctrl = out.len();
                    out.push(0);
                    lit_len = 0;
                }
            }
        }
    }
    close_literal(&mut out, lit_ctrl, lit_len);
    out
}

/// Length of the common run at `earlier` and `here`, at most [`MAX_MATCH`]
/// and never past the end of the input.
fn match_len(input: &[u8], earlier: usize, here: usize) -> usize {
    let (Some(a), Some(b)) = (input.get(earlier..), input.get(here..)) else {
        return 0;
    };
    a.iter()
        .zip(b)
        .take(MAX_MATCH)
        .take_while(|(x, y)| x == y)
        .count()
}

/// Writes the pending literal run's control byte, or removes the placeholder
/// when the run is empty (it is always the last byte then).
fn close_literal(out: &mut Vec<u8>, ctrl_at: usize, len: usize) {
    if len == 0 {
        out.truncate(ctrl_at);
    } else if let Some(ctrl) = out.get_mut(ctrl_at) {
        *ctrl = (len - 1) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_vector_decodes() {
        // Hand-assembled per the format: literal "abc", then a reference 3
        // back of length 7 + 2 + 0 = 9 (overlapping: "abcabcabc"), then a
        // literal "Z".
        let stream = [0x02, b'a', b'b', b'c', 0xE0, 0x00, 0x02, 0x00, b'Z'];
        assert_eq!(decompress(&stream, 13).unwrap(), b"abcabcabcabcZ");
    }

    #[test]
    fn known_vectors_from_liblzf() {
        // Output of liblzf (through python-lzf's `lzf.compress`).
        let hello = [
            6, 104, 101, 108, 108, 111, 32, 104, 224, 8, 5, 4, 119, 111, 114, 108, 100,
        ];
        assert_eq!(
            decompress(&hello, 29).unwrap(),
            b"hello hello hello hello world"
        );
        // Two long references, the second with a 13-bit distance (270).
        let counting = [
            10, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 0, 224, 255, 9, 225, 14, 13, 1, 8, 9,
        ];
        let expected: Vec<u8> = (0..300).map(|i| (i % 10) as u8).collect();
        assert_eq!(decompress(&counting, 300).unwrap(), expected);
    }

    #[test]
    fn round_trips() {
        let mut data = Vec::new();
        for i in 0..20_000u32 {
            data.extend_from_slice(&(i / 7).to_le_bytes());
            data.push((i % 251) as u8);
        }
        for input in [
            &b""[..],
            b"a",
            b"aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa",
            &data,
            &vec![0u8; 100_000],
        ] {
            let packed = compress(input);
            assert!(packed.len() <= input.len() + input.len() / 32 + 1);
            assert_eq!(decompress(&packed, input.len()).unwrap(), input);
        }
        let noise: Vec<u8> = (0..5000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        assert_eq!(decompress(&compress(&noise), noise.len()).unwrap(), noise);
    }

    #[test]
    fn corrupt_streams_are_errors() {
        assert_eq!(
            decompress(&[0x03, b'a'], 4),
            Err(LzfError::Truncated {
                offset: 0,
                what: "literal run"
            })
        );
        assert_eq!(
            decompress(&[0x00, b'a', 0x20], 4),
            Err(LzfError::Truncated {
                offset: 2,
                what: "back-reference"
            })
        );
        assert_eq!(
            decompress(&[0x00, b'a', 0x20, 0x05], 4),
            Err(LzfError::BadReference {
                offset: 2,
                distance: 6,
                available: 1
            })
        );
        assert_eq!(
            decompress(&[0x01, b'a', b'b'], 1),
            Err(LzfError::TooLong {
                offset: 0,
                expected: 1
            })
        );
        assert_eq!(
            decompress(&[0x01, b'a', b'b'], 3),
            Err(LzfError::TooShort {
                produced: 2,
                expected: 3
            })
        );
    }
}
