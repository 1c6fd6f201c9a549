//! Version 2's point block: the points of one datagram as deltas from the
//! previous point, each coded with an order-k exponential-Golomb code whose
//! k is chosen per datagram and per channel, the colour behind a one-bit
//! "changed" flag (docs/PROTOCOL.md, "Version 2").
//!
//! Points leave transform in pixel order, so a point is usually a few
//! millimetres from the one before it and has the same or a close colour;
//! the deltas are small and their codes short. Nothing refers to another
//! datagram: a lost datagram loses only its own points.

use crate::point::WirePoint;

/// The six channels, in the order their codes follow each other per point.
pub(crate) const CHANNELS: usize = 6;
/// First point (8 bytes, as in version 1) and six 4-bit parameters.
pub(crate) const BLOCK_PREFIX_LEN: usize = 8 + 3;
/// Largest parameter the encoder picks for each channel (a decoder accepts
/// any 4-bit value: the code stays well defined).
const MAX_K: [u32; CHANNELS] = [15, 15, 15, 4, 4, 4];
/// Longest run of leading zeros a valid code can have: 17 significant bits.
const MAX_ZEROS: u32 = 16;

/// Why a point block is not valid; mapped to [`crate::DecodeError`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum BlockError {
    /// The bits ran out before the last point.
    Truncated,
    /// A code's value exceeds its channel's range (or its zero run is too long).
    BadCode,
    /// Whole bytes left after the last point's codes.
    TrailingBytes,
    /// The unused bits of the last byte are not zero.
    BadPadding,
}

#[inline]
fn zigzag16(d: i16) -> u32 {
    u32::from(((d << 1) ^ (d >> 15)) as u16)
}

#[inline]
fn unzigzag16(v: u32) -> i16 {
    let v = v as u16;
    ((v >> 1) as i16) ^ -((v & 1) as i16)
}

/// Difference of two 5-bit channels, wrapped to -16..=15 and zigzag mapped
/// to 0..=31.
#[inline]
fn colour_delta(c: u16, prev: u16, shift: u32) -> u32 {
    let d = ((c >> shift).wrapping_sub(prev >> shift) & 31) as i16;
    let d = if d >= 16 { d - 32 } else { d };
    zigzag16(d)
}

#[inline]
fn apply_colour_delta(prev: u16, shift: u32, v: u32) -> u16 {
    let d = unzigzag16(v);
    ((prev >> shift).wrapping_add(d as u16) & 31) << shift
}

/// The six code values of `p` following `prev`.
#[inline]
pub(crate) fn residuals(p: &WirePoint, prev: &WirePoint) -> [u32; CHANNELS] {
    let (c, pc) = (p.rgb555 & 0x7fff, prev.rgb555 & 0x7fff);
    [
        zigzag16(p.x_mm.wrapping_sub(prev.x_mm)),
        zigzag16(p.y_mm.wrapping_sub(prev.y_mm)),
        zigzag16(p.z_mm.wrapping_sub(prev.z_mm)),
        colour_delta(c, pc, 10),
        colour_delta(c, pc, 5),
        colour_delta(c, pc, 0),
    ]
}

/// The colour differs from the previous point's: the flag is 1 and the
/// colour deltas follow.
#[inline]
pub(crate) fn colour_changed(r: &[u32; CHANNELS]) -> bool {
    r[3] | r[4] | r[5] != 0
}

/// Bits of the order-`k` exponential-Golomb code of `v`.
#[cfg(test)]
pub(crate) fn code_len(v: u32, k: u32) -> u32 {
    let w = v + (1 << k);
    let significant = 32 - w.leading_zeros();
    2 * significant - k - 1
}

/// Chooses each channel's parameter for the residuals of a window of points:
/// the k with the fewest bits in all. Costs are counted from a histogram of
/// the values' bit lengths, not the values: for `bitlen(v) = b` the code
/// has `k + 1 + 2·max(0, b − k)` bits, or two fewer when `b > k` and
/// `v + 2^k` does not carry into bit `b`; counting the longer is close
/// enough to choose k, and 18 buckets are cheaper than every value.
pub(crate) fn choose_parameters(window: &[[u32; CHANNELS]]) -> [u32; CHANNELS] {
    let mut hist = [[0u32; 18]; CHANNELS];
    for r in window {
        // Colour deltas are coded only where the colour changed.
        let channels = if colour_changed(r) { CHANNELS } else { 3 };
        for (h, &v) in hist.iter_mut().zip(r).take(channels) {
            let b = (32 - v.leading_zeros()) as usize;
            if let Some(slot) = h.get_mut(b) {
                *slot += 1;
            }
        }
    }
    let mut ks = [0u32; CHANNELS];
    for ((k_out, h), &max_k) in ks.iter_mut().zip(&hist).zip(&MAX_K) {
        let mut best = (u64::MAX, 0);
        for k in 0..=max_k {
            let cost: u64 = h
                .iter()
                .enumerate()
                .map(|(b, &n)| {
                    let b = b as u32;
                    u64::from(n) * u64::from(k + 1 + 2 * b.saturating_sub(k))
                })
                .sum();
            if cost < best.0 {
                best = (cost, k);
            }
        }
        *k_out = best.1;
    }
    ks
}

/// Writes bits least significant first into a byte slice, four bytes at a
/// time.
pub(crate) struct BitWriter<'a> {
    out: &'a mut [u8],
    /// Bytes completely written.
    pos: usize,
    /// Bits not yet written, fewer than 32 between calls.
    acc: u64,
    bits: u32,
}

impl<'a> BitWriter<'a> {
    pub(crate) fn new(out: &'a mut [u8]) -> Self {
        Self {
            out,
            pos: 0,
            acc: 0,
            bits: 0,
        }
    }

    /// Bits written so far.
    pub(crate) fn bit_len(&self) -> usize {
        self.pos * 8 + self.bits as usize
    }

    /// Appends the low `n` bits of `v` (`n <= 33`, nothing above them set).
    /// Writes past the end of the slice are dropped: the caller checks the
    /// room first.
    #[inline]
    pub(crate) fn put(&mut self, v: u64, n: u32) {
        // bits < 32 and n <= 33: the sum fits the accumulator.
        self.acc |= v << self.bits;
        self.bits += n;
        if self.bits >= 32 {
            if let Some(dst) = self.out.get_mut(self.pos..self.pos + 4) {
                dst.copy_from_slice(&(self.acc as u32).to_le_bytes());
            }
            self.pos += 4;
            self.acc >>= 32;
            self.bits -= 32;
        }
    }

    /// The order-`k` exponential-Golomb code of `v`: as many zeros as
    /// `v + 2^k` has significant bits beyond `k + 1`, a one, then the low
    /// bits of `v + 2^k` below its top bit.
    #[cfg(test)]
    pub(crate) fn code(&mut self, v: u32, k: u32) {
        let (bits, len) = code_bits(v, k);
        self.put(bits, len);
    }

    /// Pads the last byte with zeros; returns the bytes written.
    pub(crate) fn finish(mut self) -> usize {
        while self.bits > 0 {
            if let Some(b) = self.out.get_mut(self.pos) {
                *b = self.acc as u8;
            }
            self.pos += 1;
            self.acc >>= 8;
            self.bits = self.bits.saturating_sub(8);
        }
        self.pos
    }
}

/// The code of `v` with parameter `k` as the bits to write (first bit
/// lowest) and their number.
#[inline]
fn code_bits(v: u32, k: u32) -> (u64, u32) {
    let w = u64::from(v) + (1 << k);
    let top = 63 - w.leading_zeros();
    let zeros = top - k;
    // `zeros` zeros, a one, then w below its top bit.
    let low = w & ((1u64 << top) - 1);
    ((1u64 << zeros) | (low << (zeros + 1)), zeros + 1 + top)
}

/// Reads what [`BitWriter`] wrote.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BitReader<'a> {
    bytes: &'a [u8],
    /// Next byte to load into `acc`.
    pos: usize,
    acc: u64,
    bits: u32,
}

impl<'a> BitReader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            pos: 0,
            acc: 0,
            bits: 0,
        }
    }

    /// Tops `acc` up to at least 57 bits while bytes remain.
    #[inline]
    fn refill(&mut self) {
        if let Some(chunk) = self
            .bytes
            .get(self.pos..)
            .and_then(|rest| rest.first_chunk::<8>())
            .filter(|_| self.bits <= 56)
        {
            // Fast path: load 8 bytes, keep the whole bytes that fit.
            let take = (63 - self.bits) / 8;
            self.acc |= u64::from_le_bytes(*chunk) << self.bits;
            // Bits above bits + 8·take belong to bytes not yet consumed.
            let kept = self.bits + 8 * take;
            self.acc &= if kept >= 64 {
                u64::MAX
            } else {
                (1u64 << kept) - 1
            };
            self.pos += take as usize;
            self.bits = kept;
            return;
        }
        while self.bits <= 56 {
            let Some(&b) = self.bytes.get(self.pos) else {
                return;
            };
            self.acc |= u64::from(b) << self.bits;
            self.pos += 1;
            self.bits += 8;
        }
    }

    /// One bit.
    #[inline]
    pub(crate) fn bit(&mut self) -> Result<u32, BlockError> {
        if self.bits == 0 {
            self.refill();
            if self.bits == 0 {
                return Err(BlockError::Truncated);
            }
        }
        let b = (self.acc & 1) as u32;
        self.acc >>= 1;
        self.bits -= 1;
        Ok(b)
    }

    /// One order-`k` code whose value must not exceed `max`.
    #[inline]
    pub(crate) fn code(&mut self, k: u32, max: u32) -> Result<u32, BlockError> {
        // The longest code read whole: 16 zeros, the one, 16 + 15 bits (a
        // value out of range, so bad_code, not truncated, when the bytes
        // hold it; found by fuzzing).
        if self.bits < 48 {
            self.refill();
        }
        // 64 when no one is loaded.
        let zeros = self.acc.trailing_zeros();
        if zeros > MAX_ZEROS {
            // A run longer than any valid code, unless the bytes ran out
            // first (refill loaded all that was left, or at least 48 bits).
            return Err(if self.bits > MAX_ZEROS {
                BlockError::BadCode
            } else {
                BlockError::Truncated
            });
        }
        let top = zeros + k;
        let needed = zeros + 1 + top;
        if needed > self.bits {
            return Err(BlockError::Truncated);
        }
        let low = (self.acc >> (zeros + 1)) & ((1u64 << top) - 1);
        self.acc >>= needed;
        self.bits -= needed;
        let v = ((1u64 << top) | low) - (1u64 << k);
        if v > u64::from(max) {
            return Err(BlockError::BadCode);
        }
        Ok(v as u32)
    }

    /// The block ends here: no whole byte left, and the unused bits of the
    /// last byte are zero.
    pub(crate) fn finish(self) -> Result<(), BlockError> {
        let unread_bytes = self.bytes.len() - self.pos.min(self.bytes.len());
        if self.bits >= 8 || unread_bytes > 0 {
            return Err(BlockError::TrailingBytes);
        }
        if self.acc != 0 {
            return Err(BlockError::BadPadding);
        }
        Ok(())
    }
}

/// The first point and the parameters of a block.
pub(crate) fn read_prefix(block: &[u8]) -> Option<(WirePoint, [u32; CHANNELS], &[u8])> {
    let (first, rest) = block.split_first_chunk::<8>()?;
    let (params, stream) = rest.split_first_chunk::<3>()?;
    let p = WirePoint::from_le_bytes(*first);
    let [a, b, c] = *params;
    let ks = [
        u32::from(a & 15),
        u32::from(a >> 4),
        u32::from(b & 15),
        u32::from(b >> 4),
        u32::from(c & 15),
        u32::from(c >> 4),
    ];
    Some((p, ks, stream))
}

/// The points of a block, decoded one at a time.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BlockPoints<'a> {
    first: Option<WirePoint>,
    prev: WirePoint,
    ks: [u32; CHANNELS],
    reader: BitReader<'a>,
    /// Points still to decode after `first`.
    remaining: usize,
}

impl<'a> BlockPoints<'a> {
    /// The block of a datagram of `n` points; `n == 0` takes an empty block.
    pub(crate) fn new(block: &'a [u8], n: usize) -> Result<Self, BlockError> {
        if n == 0 {
            return if block.is_empty() {
                Ok(Self {
                    first: None,
                    prev: WirePoint::default(),
                    ks: [0; CHANNELS],
                    reader: BitReader::new(&[]),
                    remaining: 0,
                })
            } else {
                Err(BlockError::TrailingBytes)
            };
        }
        let (first, ks, stream) = read_prefix(block).ok_or(BlockError::Truncated)?;
        Ok(Self {
            first: Some(first),
            prev: first,
            ks,
            reader: BitReader::new(stream),
            remaining: n - 1,
        })
    }

    /// Points not yet returned.
    pub(crate) fn len(&self) -> usize {
        self.remaining + usize::from(self.first.is_some())
    }

    /// The next point, `Ok(None)` after the last.
    #[inline]
    pub(crate) fn next_point(&mut self) -> Result<Option<WirePoint>, BlockError> {
        if let Some(first) = self.first.take() {
            return Ok(Some(first));
        }
        if self.remaining == 0 {
            return Ok(None);
        }
        let p = point_after(&mut self.reader, &self.prev, &self.ks)?;
        self.prev = p;
        self.remaining -= 1;
        Ok(Some(p))
    }

    /// Decodes every point left into `out` (cleared first) and checks that
    /// the block ends after them: the receivers' one pass.
    pub(crate) fn decode_all(mut self, out: &mut Vec<WirePoint>) -> Result<(), BlockError> {
        out.clear();
        let Some(first) = self.first.take() else {
            return self.finish();
        };
        out.resize(self.remaining + 1, first);
        let mut prev = first;
        for slot in out.iter_mut().skip(1) {
            prev = point_after(&mut self.reader, &prev, &self.ks)?;
            *slot = prev;
        }
        self.remaining = 0;
        self.finish()
    }

    /// After the last point: the block must end here.
    pub(crate) fn finish(self) -> Result<(), BlockError> {
        self.reader.finish()
    }
}

/// The point after `prev`: three coordinate codes, the colour flag and, if
/// it is 1, three colour codes (docs/PROTOCOL.md section 19).
#[inline]
fn point_after(
    r: &mut BitReader<'_>,
    prev: &WirePoint,
    ks: &[u32; CHANNELS],
) -> Result<WirePoint, BlockError> {
    let [kx, ky, kz, kr, kg, kb] = *ks;
    // A coordinate delta is a zigzag-mapped i16, a colour delta a
    // zigzag-mapped 5-bit difference.
    let x = r.code(kx, 0xffff)?;
    let y = r.code(ky, 0xffff)?;
    let z = r.code(kz, 0xffff)?;
    let mut rgb555 = prev.rgb555;
    // The colour is kept unless the flag says it changed.
    if r.bit()? == 1 {
        let dr = r.code(kr, 31)?;
        let dg = r.code(kg, 31)?;
        let db = r.code(kb, 31)?;
        rgb555 = apply_colour_delta(prev.rgb555, 10, dr)
            | apply_colour_delta(prev.rgb555, 5, dg)
            | apply_colour_delta(prev.rgb555, 0, db);
    }
    Ok(WirePoint {
        x_mm: prev.x_mm.wrapping_add(unzigzag16(x)),
        y_mm: prev.y_mm.wrapping_add(unzigzag16(y)),
        z_mm: prev.z_mm.wrapping_add(unzigzag16(z)),
        rgb555,
    })
}

/// Encodes as many of `points` as fit into `out` (at most `max_points`),
/// `residuals[i]` being the codes of `points[i]` after `points[i - 1]`
/// (`residuals[0]` is not used: the first point is written whole).
/// Returns (points encoded, bytes written). `out` must hold at least
/// [`BLOCK_PREFIX_LEN`] bytes; with nothing to encode nothing is written.
pub(crate) fn encode_block(
    points: &[WirePoint],
    residuals: &[[u32; CHANNELS]],
    max_points: usize,
    out: &mut [u8],
) -> (usize, usize) {
    let (Some(first), true) = (points.first(), out.len() >= BLOCK_PREFIX_LEN) else {
        return (0, 0);
    };
    let (prefix, stream) = out.split_at_mut(BLOCK_PREFIX_LEN);
    let capacity_bits = stream.len() * 8;
    // Parameters from the points likely to fit: a window a little larger
    // than a typical datagram's (~3 bytes a point).
    let window_end = points.len().min(max_points).min(1 + capacity_bits / 16);
    let ks = choose_parameters(residuals.get(1..window_end).unwrap_or(&[]));
    write_prefix(prefix, first, &ks);
    let mut w = BitWriter::new(stream);
    let mut n = 1;
    let limit = points.len().min(max_points).min(residuals.len());
    let [kx, ky, kz, kr, kg, kb] = ks;
    while n < limit {
        let Some(&[x, y, z, r, g, b]) = residuals.get(n) else {
            break;
        };
        let cx = code_bits(x, kx);
        let cy = code_bits(y, ky);
        let cz = code_bits(z, kz);
        let changed = r | g | b != 0;
        let colour = changed.then(|| [code_bits(r, kr), code_bits(g, kg), code_bits(b, kb)]);
        let bits =
            cx.1 + cy.1 + cz.1 + 1 + colour.map_or(0, |c| c.iter().map(|&(_, len)| len).sum());
        if w.bit_len() + bits as usize > capacity_bits {
            break;
        }
        w.put(cx.0, cx.1);
        w.put(cy.0, cy.1);
        w.put(cz.0, cz.1);
        w.put(u64::from(changed), 1);
        if let Some(c) = colour {
            for (code, len) in c {
                w.put(code, len);
            }
        }
        n += 1;
    }
    (n, BLOCK_PREFIX_LEN + w.finish())
}

fn write_prefix(prefix: &mut [u8], first: &WirePoint, ks: &[u32; CHANNELS]) {
    let nib = |i: usize| ks.get(i).copied().unwrap_or(0) as u8 & 15;
    let bytes = first.to_le_bytes();
    let params = [
        nib(0) | (nib(1) << 4),
        nib(2) | (nib(3) << 4),
        nib(4) | (nib(5) << 4),
    ];
    for (d, s) in prefix.iter_mut().zip(bytes.iter().chain(&params)) {
        *d = *s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zigzag_covers_i16() {
        for d in [0i16, -1, 1, -2, 2, i16::MIN, i16::MAX] {
            assert_eq!(unzigzag16(zigzag16(d)), d);
        }
        assert_eq!(zigzag16(0), 0);
        assert_eq!(zigzag16(-1), 1);
        assert_eq!(zigzag16(1), 2);
        assert_eq!(zigzag16(i16::MIN), 0xffff);
    }

    #[test]
    fn colour_deltas_wrap_in_five_bits() {
        for a in 0..32u16 {
            for b in 0..32u16 {
                let v = colour_delta(a, b, 0);
                assert!(v <= 31);
                assert_eq!(apply_colour_delta(b, 0, v), a);
            }
        }
    }

    #[test]
    fn codes_roundtrip_and_have_their_length() {
        let mut buf = [0u8; 64];
        let cases = [
            (0u32, 0u32),
            (1, 0),
            (2, 0),
            (0xffff, 0),
            (0xffff, 15),
            (7, 3),
            (31, 4),
        ];
        let mut w = BitWriter::new(&mut buf);
        let mut bits = 0;
        for &(v, k) in &cases {
            w.code(v, k);
            bits += code_len(v, k) as usize;
            assert_eq!(w.bit_len(), bits);
        }
        let len = w.finish();
        assert_eq!(len, bits.div_ceil(8));
        let mut r = BitReader::new(&buf[..len]);
        for &(v, k) in &cases {
            assert_eq!(r.code(k, 0xffff), Ok(v));
        }
        assert_eq!(r.finish(), Ok(()));
        // The code of 0 with k = 0 is a single one bit.
        assert_eq!(code_len(0, 0), 1);
        assert_eq!(code_len(1, 0), 3);
        assert_eq!(code_len(0xffff, 0), 33);
    }
}
