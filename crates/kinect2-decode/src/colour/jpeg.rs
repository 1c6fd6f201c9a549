//! Baseline JPEG to Y, Cb and Cr planes: markers, Huffman decoding and the
//! integer IDCT, with no colour conversion and no chroma upsampling (the
//! caller converts only the pixels it samples).
//!
//! Only what the Kinect v2 sends, and TurboJPEG-compatible where it
//! matters: 8-bit baseline (SOF0/SOF1) Huffman JPEG, one interleaved scan
//! of three components, luma sampled 1×1 or 2×1 and chroma 1×1 (4:4:4,
//! 4:2:2), restart markers, Huffman tables omitted as in Motion JPEG (the
//! standard's tables then, as libjpeg does). Each block's samples are the
//! ones libjpeg's accurate integer IDCT (TurboJPEG's default) gives.
//!
//! Cost: one pass to remove the byte stuffing (`memchr` finding the 0xff
//! bytes), then per block a Huffman decode and an IDCT (skipped for
//! blocks with only a DC term). The Huffman decoding is a chain of
//! dependent steps, bits → table index → entry → shift by the entry's
//! length, so the AC coefficients go two per step: an 11-bit table gives
//! one or two whole symbols with their extra bits, runs and values in the
//! entry ([`Pair`]; on the test JPEG about 7 lookups for a block's 11.4
//! symbols), longer codes, extra bits crossing the 11 bits and pairs
//! crossing the block's end going one symbol at a time. The bit buffer is
//! refilled without a branch, once per four lookups; the DC code and its
//! extra bits go in one shift, and no sign (EXTEND) takes a branch (the
//! DC's mispredicted). Decoding at 1/2 or 1/4 scale still Huffman-decodes
//! every coefficient but zeroes and transforms only the lowest 4×4 (or
//! 2×2) of each block, into planes of that fraction of the size.
//!
//! On the test JPEG at half size (`examples/colour_profile`, callgrind):
//! 37.3 M instructions per frame for the colour decode, 26.1 M of them the
//! Huffman decoding, against 43.4 M (27.0 M) with one coefficient per
//! lookup, a branch per refill and per sign; best of 100 frames, run back
//! to back with that version (load 3.9, 2 cores shared): 2.85–2.96 ms
//! against 4.44–4.70 ms (full size 4.8–5.2 ms against 6.4–6.6, quarter
//! 3.0–3.1 against 4.6–4.7). The Huffman decoding is still about 60 % of
//! the time (perf): the chain (about 7 cycles a lookup) and a mispredicted
//! branch at each block's end. Counting the MCU's column, row and restart
//! interval instead of dividing them out per MCU: 37.1 M instructions
//! (2.84–2.91 ms against 2.85–2.91, within the noise). More instructions
//! per frame, from the block loop's register allocation, each: a 2-byte
//! error type for the block's result (+1.7 M), the one-symbol path out of
//! line (+1.8 M), the pair table's address hoisted (+0.3 M), a second loop
//! without stores past the lowest 4×4's zigzag positions (+0.4 M, and
//! slower), the block's end tested on an EOB bit of the entry rather than
//! on the position, to resolve that branch sooner (+0.35 M, the same
//! time); a load clamped to the data's end instead of the refill's bounds
//! test, +0.7 M.

use super::idct::{idct_2x2, idct_4x4, idct_4x4_pair, idct_block, idct_dc, idct_dc_n};

/// What went wrong, in words (the caller adds the JPEG's length).
pub(super) type JpegResult<T> = Result<T, String>;

/// Zigzag position → natural (row-major) index in the 8×8 block.
const NATURAL_ORDER: [u8; 64] = [
    0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27, 20,
    13, 6, 7, 14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29, 22, 15, 23, 30, 37, 44, 51, 58, 59,
    52, 45, 38, 31, 39, 46, 53, 60, 61, 54, 47, 55, 62, 63,
];

/// Bits of the Huffman lookup tables: 11 (the pair table 16 kB of u64
/// entries per AC table, both in L1 with the code lookups). 12 took 0.5 M
/// fewer instructions per frame (more pairs fitting) but no less time,
/// its tables twice the size.
const LOOKUP_BITS: u32 = 11;
/// Zero bytes after each entropy-coded segment, so the bit reader can load
/// 8 bytes anywhere a block may reach (a block is at most 64 · 27 bits).
const PADDING: usize = 512;

/// The standard's Huffman tables (JPEG Annex K.3), for JPEGs that omit
/// them: counts per code length 1–16, then the symbols.
const STD_DC_LUMA: ([u8; 16], &[u8]) = (
    [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
    &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
);
const STD_DC_CHROMA: ([u8; 16], &[u8]) = (
    [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0],
    &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
);
const STD_AC_LUMA: ([u8; 16], &[u8]) = (
    [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7d],
    &[
        0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61,
        0x07, 0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xA1, 0x08, 0x23, 0x42, 0xB1, 0xC1, 0x15, 0x52,
        0xD1, 0xF0, 0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0A, 0x16, 0x17, 0x18, 0x19, 0x1A, 0x25,
        0x26, 0x27, 0x28, 0x29, 0x2A, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45,
        0x46, 0x47, 0x48, 0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64,
        0x65, 0x66, 0x67, 0x68, 0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x83,
        0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99,
        0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6,
        0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3,
        0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE1, 0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8,
        0xE9, 0xEA, 0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8, 0xF9, 0xFA,
    ],
);
const STD_AC_CHROMA: ([u8; 16], &[u8]) = (
    [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77],
    &[
        0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61,
        0x71, 0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xA1, 0xB1, 0xC1, 0x09, 0x23, 0x33,
        0x52, 0xF0, 0x15, 0x62, 0x72, 0xD1, 0x0A, 0x16, 0x24, 0x34, 0xE1, 0x25, 0xF1, 0x17, 0x18,
        0x19, 0x1A, 0x26, 0x27, 0x28, 0x29, 0x2A, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44,
        0x45, 0x46, 0x47, 0x48, 0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63,
        0x64, 0x65, 0x66, 0x67, 0x68, 0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A,
        0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97,
        0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4,
        0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA,
        0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7,
        0xE8, 0xE9, 0xEA, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8, 0xF9, 0xFA,
    ],
);

/// One Huffman table, canonical codes.
#[derive(Debug, Clone)]
struct Huffman {
    /// By the next [`LOOKUP_BITS`] bits: `length << 8 | symbol` of a code
    /// of at most that many bits, 0 for a longer code.
    lookup: Box<[u16; 1 << LOOKUP_BITS]>,
    /// Largest code of each length (−1: none), for longer codes.
    max_code: [i32; 17],
    /// Symbol index minus code, per length.
    delta: [i32; 17],
    symbols: Vec<u8>,
}

impl Huffman {
    fn new(counts: &[u8; 16], symbols: &[u8]) -> JpegResult<Self> {
        let total: usize = counts.iter().map(|&c| usize::from(c)).sum();
        if total > 256 || total != symbols.len() {
            return Err(format!(
                "Huffman table with {total} codes for {} symbols",
                symbols.len()
            ));
        }
        let mut lookup = Box::new([0u16; 1 << LOOKUP_BITS]);
        let mut max_code = [-1i32; 17];
        let mut delta = [0i32; 17];
        let (mut code, mut index) = (0u32, 0usize);
        for length in 1..=16u32 {
            let n = usize::from(counts[length as usize - 1]);
            if n > 0 {
                delta[length as usize] = index as i32 - code as i32;
                for _ in 0..n {
                    if code >= 1 << length {
                        return Err(format!("Huffman table: codes of {length} bits overflow"));
                    }
                    if length <= LOOKUP_BITS {
                        let shift = LOOKUP_BITS - length;
                        let entry = (length << 8) as u16 | u16::from(symbols[index]);
                        let first = (code << shift) as usize;
                        lookup[first..first + (1 << shift)].fill(entry);
                    }
                    code += 1;
                    index += 1;
                }
                max_code[length as usize] = code as i32 - 1;
            }
            code <<= 1;
        }
        Ok(Self {
            lookup,
            max_code,
            delta,
            symbols: symbols.to_vec(),
        })
    }

    /// The next symbol (at most 16 bits: the caller has refilled).
    #[inline(always)]
    fn symbol(&self, bits: &mut BitReader) -> JpegResult<u32> {
        let entry = u32::from(self.lookup[(bits.peek() >> (64 - LOOKUP_BITS)) as usize]);
        if entry != 0 {
            bits.consume(entry >> 8);
            return Ok(entry & 0xff);
        }
        let (length, symbol) = self.long_symbol(bits.peek())?;
        bits.consume(length);
        Ok(symbol)
    }

    /// The length and symbol of the code longer than [`LOOKUP_BITS`] at
    /// the top of `peek` (rare: kept out of the block loop, and given the
    /// bits rather than the reader so that the reader stays in registers).
    #[cold]
    #[inline(never)]
    fn long_symbol(&self, peek: u64) -> JpegResult<(u32, u32)> {
        for length in LOOKUP_BITS + 1..=16 {
            let code = (peek >> (64 - length)) as i32;
            if code <= self.max_code[length as usize] {
                let index = (code + self.delta[length as usize]) as usize;
                return self
                    .symbols
                    .get(index)
                    .map(|&s| (length, u32::from(s)))
                    .ok_or_else(|| "bad Huffman code".to_string());
            }
        }
        Err("bad Huffman code".to_string())
    }
}

/// An AC table: its codes, and a lookup giving up to two coefficients at
/// once.
#[derive(Debug, Clone)]
struct AcTable {
    codes: Huffman,
    /// By the next [`LOOKUP_BITS`] bits: a [`Pair`] entry.
    pairs: Box<[u64; 1 << LOOKUP_BITS]>,
}

/// Fields of an [`AcTable::pairs`] entry, which says what the next
/// [`LOOKUP_BITS`] bits hold when they hold one or two whole AC symbols
/// with their extra bits: bits consumed in its low byte; from zigzag
/// position `k`, the first coefficient goes at `p1 = k + RUN1`, the
/// second at `p2 = p1 + STEP2`, and the next symbol is at `p2 + NEXT`;
/// the values, as i16, in the top two quarters. A ZRL is a coefficient of
/// run 15 and value 0. One symbol: `STEP2` 0 and the second value 0 (that
/// zero is written at `p1` first, then the coefficient). End of block:
/// the next position is 64 more than the EOB's (so past 63, the block's
/// end, one test for both); after a coefficient, `STEP2` 1 (a zero
/// written at the EOB's position), so that a coefficient at 63, whose
/// block needs no EOB, fails the `p2 ≤ 63` test rather than take the next
/// block's bits for one. Anything else (a code and extra bits longer than
/// the lookup, a run with size 0 other than ZRL): `STEP2` 255. Where
/// `p2` is past 63 (those, and pairs crossing the block's end) the
/// symbols go one at a time.
struct Pair;

impl Pair {
    const RUN1: u32 = 8;
    const STEP2: u32 = 16;
    const NEXT: u32 = 24;
    const VALUE1: u32 = 32;
    const VALUE2: u32 = 48;
    const SLOW: u64 = 0xff << Self::STEP2;
}

impl AcTable {
    fn new(counts: &[u8; 16], symbols: &[u8]) -> JpegResult<Self> {
        let codes = Huffman::new(counts, symbols)?;
        let mut pairs = Box::new([Pair::SLOW; 1 << LOOKUP_BITS]);
        // The symbol at the top of `bits` (LOOKUP_BITS wide) if its code
        // and extra bits fit in the top `width` of them: `Some(Some(bits
        // consumed, run, value))` for a coefficient or ZRL, `Some(None)`
        // for end of block, `None` otherwise.
        let coefficient = |bits: u32, width: u32| -> Option<Option<(u32, u32, i32)>> {
            let entry = u32::from(codes.lookup[bits as usize]);
            let (length, symbol) = (entry >> 8, entry & 0xff);
            let (run, size) = (symbol >> 4, symbol & 15);
            match (run, size) {
                _ if entry == 0 || length + size > width => None,
                (0, 0) => Some(None),
                (15, 0) => Some(Some((length, 15, 0))),
                (_, 0) => None,
                _ => {
                    let extra = (bits >> (LOOKUP_BITS - length - size)) & ((1 << size) - 1);
                    Some(Some((length + size, run, extend(extra, size))))
                }
            }
        };
        let mask = (1u32 << LOOKUP_BITS) - 1;
        for (bits, slot) in pairs.iter_mut().enumerate() {
            let bits = bits as u32;
            *slot = match coefficient(bits, LOOKUP_BITS) {
                None => Pair::SLOW,
                Some(None) => u64::from(codes.lookup[bits as usize] >> 8) | 64 << Pair::NEXT,
                Some(Some((used, run, value))) => {
                    let first =
                        u64::from(run) << Pair::RUN1 | u64::from(value as u16) << Pair::VALUE1;
                    let rest = (bits << used) & mask;
                    match coefficient(rest, LOOKUP_BITS - used) {
                        None => first | u64::from(used) | 1 << Pair::NEXT,
                        Some(None) => {
                            let eob = u32::from(codes.lookup[rest as usize] >> 8);
                            first | u64::from(used + eob) | 1 << Pair::STEP2 | 64 << Pair::NEXT
                        }
                        Some(Some((used2, run2, value2))) => {
                            first
                                | u64::from(used + used2)
                                | u64::from(run2 + 1) << Pair::STEP2
                                | 1 << Pair::NEXT
                                | u64::from(value2 as u16) << Pair::VALUE2
                        }
                    }
                }
            };
        }
        Ok(Self { codes, pairs })
    }
}

/// The signed value of `size` (≤ 16) extra bits `v` (the JPEG's EXTEND),
/// without a branch (the sign is as random as the data).
#[inline(always)]
fn extend(v: u32, size: u32) -> i32 {
    let negative = v < (1 << size) >> 1;
    v as i32 - (i32::from(negative) << size) + i32::from(negative)
}

/// Reads bits MSB first from unstuffed entropy-coded data with
/// [`PADDING`] zero bytes after it, through a 64-bit buffer (the next bits
/// at its top) topped up by 8-byte loads, so one refill covers four pair
/// lookups, or a code and its extra bits, DC or AC.
#[derive(Clone, Copy)]
struct BitReader<'a> {
    data: &'a [u8],
    /// Next byte of `data` to load into `buffer`.
    next: usize,
    buffer: u64,
    /// Valid bits at the top of `buffer`.
    count: u32,
}

impl<'a> BitReader<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self {
            data,
            next: 0,
            buffer: 0,
            count: 0,
        }
    }

    /// Bits consumed since the start.
    fn position(&self) -> usize {
        8 * self.next - self.count as usize
    }

    /// At least 56 valid bits, from one 8-byte load, without a branch
    /// (whether the buffer needed it was as unpredictable as the data):
    /// the whole bytes that fit go in, and the bits of the next, partly
    /// taken byte, which the next refill ORs in again, the same. Past the
    /// data (a truncated segment) the bits are zeros; the caller notices
    /// from [`BitReader::position`].
    #[inline(always)]
    fn refill(&mut self) {
        let word = match self.data.get(self.next..self.next.wrapping_add(8)) {
            Some(b) => u64::from_be_bytes(b.try_into().unwrap_or([0; 8])),
            None => 0,
        };
        self.buffer |= word >> self.count;
        self.next += ((63 - self.count) >> 3) as usize;
        self.count |= 56;
    }

    /// The next bits, the first in the top bit (at least 56 valid after
    /// [`BitReader::refill`]).
    #[inline(always)]
    fn peek(&self) -> u64 {
        self.buffer
    }

    #[inline(always)]
    fn consume(&mut self, n: u32) {
        self.buffer <<= n;
        self.count -= n;
    }

    /// The signed value of the next `size` (≤ 16) bits (the caller has
    /// refilled).
    #[inline(always)]
    fn receive(&mut self, size: u32) -> i32 {
        let v = (self.buffer >> 1 >> (63 - size)) as u32;
        self.consume(size);
        extend(v, size)
    }
}

/// One component of the frame and its place in the scan.
#[derive(Debug, Clone, Copy, Default)]
struct Component {
    id: u8,
    h: usize,
    v: usize,
    quant: usize,
    dc_table: usize,
    ac_table: usize,
}

/// The decoded planes: Y at the image's size over 2^`shift`, Cb and Cr at
/// `1 / chroma_h` of Y's width, each covering whole MCUs (the image is
/// their top left), row-major.
#[derive(Debug, Clone, Default)]
pub(super) struct Planes {
    /// The image's size (pixels), not the planes'.
    pub width: usize,
    pub height: usize,
    /// The planes are the image scaled by 1 / 2^`shift` (0, 1 or 2).
    pub shift: u32,
    /// Luma's horizontal sampling factor over chroma's (1 or 2).
    pub chroma_h: usize,
    pub y_stride: usize,
    pub c_stride: usize,
    pub y: Vec<u8>,
    pub cb: Vec<u8>,
    pub cr: Vec<u8>,
}

/// Tables and buffers reused from frame to frame.
#[derive(Debug)]
pub(super) struct JpegDecoder {
    quant: [[i32; 64]; 4],
    dc: [Option<Huffman>; 4],
    ac: [Option<AcTable>; 4],
    /// The entropy-coded data without byte stuffing, each segment (between
    /// restart markers) followed by [`PADDING`] zeros.
    unstuffed: Vec<u8>,
    /// Start of each segment in `unstuffed`.
    segments: Vec<usize>,
}

impl Default for JpegDecoder {
    fn default() -> Self {
        Self {
            quant: [[1; 64]; 4],
            dc: Default::default(),
            ac: Default::default(),
            unstuffed: Vec::new(),
            segments: Vec::new(),
        }
    }
}

fn be16(data: &[u8], at: usize) -> JpegResult<usize> {
    data.get(at..at + 2)
        .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
        .ok_or_else(|| format!("truncated at byte {at}"))
}

impl JpegDecoder {
    /// Decodes `jpeg` into `planes` (resized as needed) at full size.
    #[cfg(test)]
    pub fn decode(&mut self, jpeg: &[u8], planes: &mut Planes) -> JpegResult<()> {
        self.decode_scaled(jpeg, 0, planes)
    }

    /// Decodes `jpeg` into `planes` (resized as needed) at 1 / 2^`shift`
    /// (`shift` ≤ 2) of its size.
    pub fn decode_scaled(
        &mut self,
        jpeg: &[u8],
        shift: u32,
        planes: &mut Planes,
    ) -> JpegResult<()> {
        debug_assert!(shift <= 2);
        if jpeg.get(..2) != Some(&[0xff, 0xd8]) {
            return Err("no start-of-image marker".to_string());
        }
        // Tables persist only within a frame (Motion JPEG omits them; the
        // standard's then).
        self.dc = Default::default();
        self.ac = Default::default();
        let mut components: Vec<Component> = Vec::new();
        let (mut width, mut height) = (0usize, 0usize);
        let mut restart_interval = 0usize;
        let mut at = 2;
        loop {
            // Markers may be preceded by fill bytes 0xff.
            while jpeg.get(at) == Some(&0xff) && jpeg.get(at + 1) == Some(&0xff) {
                at += 1;
            }
            let marker = match jpeg.get(at..at + 2) {
                Some(&[0xff, m]) => m,
                Some(_) => return Err(format!("no marker at byte {at}")),
                None => return Err("ends before the scan".to_string()),
            };
            let length = be16(jpeg, at + 2)?;
            let body = jpeg
                .get(at + 4..at + 2 + length)
                .filter(|_| length >= 2)
                .ok_or_else(|| format!("marker 0x{marker:02x} at byte {at}: truncated"))?;
            match marker {
                0xdb => self.quant_tables(body)?,
                0xc4 => self.huffman_tables(body)?,
                0xdd => restart_interval = be16(body, 0)?,
                0xc0 | 0xc1 => {
                    (width, height, components) = frame_header(body)?;
                }
                0xc2 | 0xc3 | 0xc5..=0xc7 | 0xc9..=0xcb | 0xcd..=0xcf => {
                    return Err(format!(
                        "SOF 0x{marker:02x}: only baseline JPEG is supported"
                    ));
                }
                0xda => {
                    if components.is_empty() {
                        return Err("scan before the frame header".to_string());
                    }
                    scan_header(body, &mut components)?;
                    self.fill_missing_tables(&components)?;
                    let entropy_start = at + 2 + length;
                    self.unstuff(&jpeg[entropy_start..]);
                    planes.shift = shift;
                    return self.decode_scan(&components, width, height, restart_interval, planes);
                }
                0xd9 => return Err("end of image before the scan".to_string()),
                _ => {} // APPn, COM and others: skipped.
            }
            at += 2 + length;
        }
    }

    fn quant_tables(&mut self, mut body: &[u8]) -> JpegResult<()> {
        while let Some(&pq_tq) = body.first() {
            let (precision, id) = (pq_tq >> 4, usize::from(pq_tq & 15));
            let size = if precision == 0 { 64 } else { 128 };
            let values = body
                .get(1..1 + size)
                .ok_or_else(|| "quantisation table truncated".to_string())?;
            if id > 3 {
                return Err(format!("quantisation table {id}"));
            }
            for k in 0..64 {
                self.quant[id][k] = if precision == 0 {
                    i32::from(values[k])
                } else {
                    i32::from(u16::from_be_bytes([values[2 * k], values[2 * k + 1]]))
                };
            }
            body = &body[1 + size..];
        }
        Ok(())
    }

    fn huffman_tables(&mut self, mut body: &[u8]) -> JpegResult<()> {
        while let Some(&tc_th) = body.first() {
            let (class, id) = (tc_th >> 4, usize::from(tc_th & 15));
            let counts: [u8; 16] = body
                .get(1..17)
                .and_then(|c| c.try_into().ok())
                .ok_or_else(|| "Huffman table truncated".to_string())?;
            let n: usize = counts.iter().map(|&c| usize::from(c)).sum();
            let symbols = body
                .get(17..17 + n)
                .ok_or_else(|| "Huffman table truncated".to_string())?;
            if class > 1 || id > 3 {
                return Err(format!("Huffman table class {class} id {id}"));
            }
            if class == 0 {
                self.dc[id] = Some(Huffman::new(&counts, symbols)?);
            } else {
                self.ac[id] = Some(AcTable::new(&counts, symbols)?);
            }
            body = &body[17 + n..];
        }
        Ok(())
    }

    /// The standard's tables for slots 0 (luma) and 1 (chroma) the scan uses
    /// but the JPEG did not define.
    fn fill_missing_tables(&mut self, components: &[Component]) -> JpegResult<()> {
        let standard = |id: usize, tables: [([u8; 16], &'static [u8]); 2]| {
            tables
                .get(id)
                .copied()
                .ok_or_else(|| format!("Huffman table {id} used but not defined"))
        };
        for c in components {
            if self.dc[c.dc_table].is_none() {
                let (counts, symbols) = standard(c.dc_table, [STD_DC_LUMA, STD_DC_CHROMA])?;
                self.dc[c.dc_table] = Some(Huffman::new(&counts, symbols)?);
            }
            if self.ac[c.ac_table].is_none() {
                let (counts, symbols) = standard(c.ac_table, [STD_AC_LUMA, STD_AC_CHROMA])?;
                self.ac[c.ac_table] = Some(AcTable::new(&counts, symbols)?);
            }
        }
        Ok(())
    }

    /// Copies the entropy-coded data without byte stuffing, splitting it
    /// at restart markers, up to the first other marker.
    fn unstuff(&mut self, data: &[u8]) {
        self.unstuffed.clear();
        self.segments.clear();
        self.segments.push(0);
        let mut rest = data;
        loop {
            match memchr::memchr(0xff, rest) {
                None => {
                    self.unstuffed.extend_from_slice(rest);
                    break;
                }
                Some(p) => {
                    self.unstuffed.extend_from_slice(&rest[..p]);
                    match rest.get(p + 1) {
                        Some(0x00) => {
                            self.unstuffed.push(0xff);
                            rest = &rest[p + 2..];
                        }
                        Some(0xff) => rest = &rest[p + 1..],
                        Some(0xd0..=0xd7) => {
                            self.unstuffed.resize(self.unstuffed.len() + PADDING, 0);
                            self.segments.push(self.unstuffed.len());
                            rest = &rest[p + 2..];
                        }
                        _ => break,
                    }
                }
            }
        }
        self.unstuffed.resize(self.unstuffed.len() + PADDING, 0);
        self.segments.push(self.unstuffed.len());
    }

    fn decode_scan(
        &self,
        components: &[Component],
        width: usize,
        height: usize,
        restart_interval: usize,
        planes: &mut Planes,
    ) -> JpegResult<()> {
        let [luma, cb, cr] = components else {
            return Err(format!("{} components, need 3 (YCbCr)", components.len()));
        };
        if !matches!((luma.h, luma.v), (1, 1) | (2, 1)) || [cb, cr].iter().any(|c| c.h * c.v != 1) {
            return Err(format!(
                "sampling {}x{}, {}x{}, {}x{}: only 4:4:4 and 4:2:2 are supported",
                luma.h, luma.v, cb.h, cb.v, cr.h, cr.v
            ));
        }
        let shift = planes.shift;
        // Samples per block side in the planes.
        let n = 8 >> shift;
        let mcu_width = 8 * luma.h;
        let (mcus_x, mcus_y) = (width.div_ceil(mcu_width), height.div_ceil(8));
        // Planes cover whole MCUs; the image is their top-left part.
        let (y_columns, c_columns) = (mcus_x * luma.h * n, mcus_x * n);
        let rows = mcus_y * n;
        planes.width = width;
        planes.height = height;
        planes.chroma_h = luma.h;
        planes.y_stride = y_columns;
        planes.c_stride = c_columns;
        for (plane, columns) in [
            (&mut planes.y, y_columns),
            (&mut planes.cb, c_columns),
            (&mut planes.cr, c_columns),
        ] {
            plane.resize(columns * rows, 0);
        }
        let tables = |c: &Component| -> JpegResult<(&Huffman, &AcTable, &[i32; 64])> {
            match (&self.dc[c.dc_table], &self.ac[c.ac_table]) {
                (Some(dc), Some(ac)) => Ok((dc, ac, &self.quant[c.quant])),
                _ => Err(format!("component {}: Huffman table missing", c.id)),
            }
        };
        let luma_t = tables(luma)?;
        let cb_t = tables(cb)?;
        let cr_t = tables(cr)?;
        let total = mcus_x * mcus_y;
        let interval = if restart_interval == 0 {
            total
        } else {
            restart_interval
        };
        let (mut coef, mut coef_b) = ([0i32; 64], [0i32; 64]);
        let mut segment = 0;
        let mut bits = BitReader::new(&[]);
        let mut pred = [0i32; 3];
        let mut segment_end = 0;
        // MCUs left in the restart interval, and the MCU's column and row,
        // counted rather than divided out of `mcu` (two divisions an MCU).
        let mut interval_left = 0;
        let (mut mx, mut my) = (0usize, 0usize);
        for mcu in 0..total {
            if mcu > 0 {
                mx += 1;
                if mx == mcus_x {
                    mx = 0;
                    my += 1;
                }
            }
            if interval_left == 0 {
                interval_left = interval;
                let (start, end) =
                    match (self.segments.get(segment), self.segments.get(segment + 1)) {
                        (Some(&s), Some(&e)) => (s, e - PADDING),
                        _ => return Err(format!("entropy data ends before MCU {mcu}")),
                    };
                bits = BitReader::new(&self.unstuffed[start..end + PADDING]);
                segment_end = end - start;
                segment += 1;
                pred = [0; 3];
            }
            if bits.position() > 8 * segment_end {
                return Err(format!("entropy data ends before MCU {mcu}"));
            }
            interval_left -= 1;
            if shift == 1 {
                // At half size, blocks two by two through the paired IDCT:
                // a 4:2:2 MCU's luma blocks (side by side in the plane),
                // then its Cb and Cr.
                let at = (my * y_columns + mx * luma.h) * n;
                if luma.h == 2 {
                    let a_ac = coefficients::<true>(&mut bits, luma_t, &mut pred[0], &mut coef)?;
                    let b_ac = coefficients::<true>(&mut bits, luma_t, &mut pred[0], &mut coef_b)?;
                    let rows = pair_4x4(&coef, a_ac, &coef_b, b_ac);
                    for (r, row) in rows.iter().enumerate() {
                        let line = at + r * y_columns;
                        planes.y[line..line + 8].copy_from_slice(row);
                    }
                } else {
                    block(
                        &mut bits,
                        luma_t,
                        &mut pred[0],
                        &mut coef,
                        &mut planes.y[at..],
                        y_columns,
                        shift,
                    )?;
                }
                let at = (my * c_columns + mx) * n;
                let a_ac = coefficients::<true>(&mut bits, cb_t, &mut pred[1], &mut coef)?;
                let b_ac = coefficients::<true>(&mut bits, cr_t, &mut pred[2], &mut coef_b)?;
                let rows = pair_4x4(&coef, a_ac, &coef_b, b_ac);
                for (r, row) in rows.iter().enumerate() {
                    let line = at + r * c_columns;
                    planes.cb[line..line + 4].copy_from_slice(&row[..4]);
                    planes.cr[line..line + 4].copy_from_slice(&row[4..]);
                }
                continue;
            }
            for h in 0..luma.h {
                let at = (my * y_columns + mx * luma.h + h) * n;
                block(
                    &mut bits,
                    luma_t,
                    &mut pred[0],
                    &mut coef,
                    &mut planes.y[at..],
                    y_columns,
                    shift,
                )?;
            }
            let at = (my * c_columns + mx) * n;
            block(
                &mut bits,
                cb_t,
                &mut pred[1],
                &mut coef,
                &mut planes.cb[at..],
                c_columns,
                shift,
            )?;
            block(
                &mut bits,
                cr_t,
                &mut pred[2],
                &mut coef,
                &mut planes.cr[at..],
                c_columns,
                shift,
            )?;
        }
        if bits.position() > 8 * segment_end {
            return Err("entropy data truncated".to_string());
        }
        Ok(())
    }
}

/// Decodes one block and writes its samples (8×8 over 2^`shift`) at
/// `out`, rows `stride` apart.
#[inline]
fn block(
    reader: &mut BitReader,
    tables: (&Huffman, &AcTable, &[i32; 64]),
    pred: &mut i32,
    coef: &mut [i32; 64],
    out: &mut [u8],
    stride: usize,
    shift: u32,
) -> JpegResult<()> {
    let has_ac = if shift == 0 {
        coefficients::<false>(reader, tables, pred, coef)?
    } else {
        coefficients::<true>(reader, tables, pred, coef)?
    };
    match (shift, has_ac) {
        (0, true) => idct_block(coef, out, stride),
        (0, false) => idct_dc(coef[0], out, stride),
        (1, true) => idct_4x4(coef, out, stride),
        (_, true) => idct_2x2(coef, out, stride),
        (_, false) => idct_dc_n(coef[0], out, stride, 8 >> shift),
    }
    Ok(())
}

/// Two blocks' 4×4 samples (1/2 scale) side by side, row `r` of the
/// result being row `r` of `a`'s then of `b`'s; `*_ac`: whether the
/// block has AC coefficients (if not, it is filled as [`idct_dc_n`] fills
/// it, as [`block`] would).
fn pair_4x4(a: &[i32; 64], a_ac: bool, b: &[i32; 64], b_ac: bool) -> [[u8; 8]; 4] {
    let mut rows = if a_ac || b_ac {
        idct_4x4_pair(a, b)
    } else {
        [[0; 8]; 4]
    };
    for (half, coef, ac) in [(0, a, a_ac), (4, b, b_ac)] {
        if !ac {
            let mut fill = [0u8; 1];
            idct_dc_n(coef[0], &mut fill, 1, 1);
            for row in &mut rows {
                row[half..half + 4].fill(fill[0]);
            }
        }
    }
    rows
}

/// Huffman-decodes one block's coefficients into `coef` (dequantised,
/// natural order; `LOWEST`: for the scaled IDCTs, which read only the
/// lowest 4×4, the others written when coded but not zeroed); whether it
/// has AC coefficients. Not inlined: in a function of its own the bit
/// reader's state stays in registers (inlined into the scan loop it was
/// spilled to the stack, each coefficient then waiting on a store and a
/// reload).
#[inline(never)]
fn coefficients<const LOWEST: bool>(
    reader: &mut BitReader,
    (dc, ac, quant): (&Huffman, &AcTable, &[i32; 64]),
    pred: &mut i32,
    coef: &mut [i32; 64],
) -> JpegResult<bool> {
    // A local copy, so that the buffer stays in registers.
    let mut local = *reader;
    let bits = &mut local;
    bits.refill();
    // The code and its extra bits taken off in one shift.
    let peek = bits.peek();
    let entry = u32::from(dc.lookup[(peek >> (64 - LOOKUP_BITS)) as usize]);
    let (length, size) = (entry >> 8, entry & 0xff);
    let difference = if entry != 0 && size <= 11 {
        bits.consume(length + size);
        extend((peek << length >> 1 >> (63 - size)) as u32, size)
    } else {
        let size = dc.symbol(bits)?;
        if size > 11 {
            return Err(format!("DC difference of {size} bits"));
        }
        bits.receive(size)
    };
    *pred = pred.wrapping_add(difference);
    let dc_value = pred.wrapping_mul(quant[0]);
    if LOWEST {
        for row in coef.chunks_exact_mut(8).take(4) {
            row[..4].fill(0);
        }
    } else {
        *coef = [0; 64];
    }
    // k: zigzag position of the next coefficient.
    let mut k = 1usize;
    // One lookup: one or two symbols, or (`continue`) one the slow way.
    macro_rules! symbols {
        () => {
            let entry = ac.pairs[(bits.peek() >> (64 - LOOKUP_BITS)) as usize];
            let p1 = k + ((entry >> Pair::RUN1) & 0xff) as usize;
            let p2 = p1 + ((entry >> Pair::STEP2) & 0xff) as usize;
            if p2 > 63 {
                bits.refill();
                let symbol = ac.codes.symbol(bits)?;
                let (run, size) = ((symbol >> 4) as usize, symbol & 15);
                if size == 0 && run != 15 {
                    break;
                }
                // ZRL (run 15, size 0) writes a zero 15 on.
                k += run;
                if k > 63 {
                    return Err("AC coefficients past the block's end".to_string());
                }
                coef[usize::from(NATURAL_ORDER[k]) & 63] =
                    bits.receive(size).wrapping_mul(quant[k]);
                k += 1;
                if k == 64 {
                    break;
                }
                continue;
            }
            bits.consume((entry & 0xff) as u32);
            // The second first: for one symbol p2 is p1, and its zero is
            // overwritten.
            let value2 = ((entry as i64) >> Pair::VALUE2) as i32;
            coef[usize::from(NATURAL_ORDER[p2])] = value2.wrapping_mul(quant[p2]);
            let value1 = i32::from((entry >> Pair::VALUE1) as i16);
            coef[usize::from(NATURAL_ORDER[p1 & 63]) & 63] = value1.wrapping_mul(quant[p1 & 63]);
            k = p2 + ((entry >> Pair::NEXT) & 0xff) as usize;
            if k > 63 {
                break;
            }
        };
    }
    loop {
        // At least 56 bits: four lookups (11 bits each; a slow symbol,
        // up to 31 bits, refills first). Two per refill took 1.8 M more
        // instructions per frame, three 1.1 M more, in about the same
        // time.
        bits.refill();
        symbols!();
        symbols!();
        symbols!();
        symbols!();
    }
    *reader = local;
    coef[0] = dc_value;
    // An EOB at position 1 (no AC coefficients) leaves k at 1 one symbol
    // at a time, at 65 from the pair lookup.
    Ok(k != 65 && k > 1)
}

/// Frame header: width, height and the components.
fn frame_header(body: &[u8]) -> JpegResult<(usize, usize, Vec<Component>)> {
    if body.first() != Some(&8) {
        return Err(format!("sample precision {:?}, need 8 bits", body.first()));
    }
    let height = be16(body, 1)?;
    let width = be16(body, 3)?;
    let n = usize::from(*body.get(5).ok_or("frame header truncated")?);
    let mut components = Vec::with_capacity(n);
    for i in 0..n {
        let c = body
            .get(6 + 3 * i..9 + 3 * i)
            .ok_or("frame header truncated")?;
        let (h, v, quant) = (
            usize::from(c[1] >> 4),
            usize::from(c[1] & 15),
            usize::from(c[2]),
        );
        if quant > 3 || h == 0 || v == 0 {
            return Err(format!(
                "component {}: sampling {h}x{v}, table {quant}",
                c[0]
            ));
        }
        components.push(Component {
            id: c[0],
            h,
            v,
            quant,
            ..Component::default()
        });
    }
    Ok((width, height, components))
}

/// Scan header: the Huffman tables of each component; one interleaved
/// baseline scan of all of them.
fn scan_header(body: &[u8], components: &mut [Component]) -> JpegResult<()> {
    let n = usize::from(*body.first().ok_or("scan header truncated")?);
    if n != components.len() {
        return Err(format!(
            "a scan of {n} of {} components: only interleaved scans are supported",
            components.len()
        ));
    }
    for i in 0..n {
        let s = body
            .get(1 + 2 * i..3 + 2 * i)
            .ok_or("scan header truncated")?;
        let c = components
            .iter_mut()
            .find(|c| c.id == s[0])
            .ok_or_else(|| format!("scan of unknown component {}", s[0]))?;
        let (dc, ac) = (usize::from(s[1] >> 4), usize::from(s[1] & 15));
        if dc > 3 || ac > 3 {
            return Err(format!("component {}: Huffman tables {dc}, {ac}", c.id));
        }
        c.dc_table = dc;
        c.ac_table = ac;
    }
    // Scan order is component order (frame header order) in a baseline
    // interleaved scan; a different order would need reordering.
    for (i, c) in components.iter().enumerate() {
        if body.get(1 + 2 * i) != Some(&c.id) {
            return Err("scan lists the components out of frame order".to_string());
        }
    }
    match body.get(1 + 2 * n..4 + 2 * n) {
        Some(&[0, 63, 0]) => Ok(()),
        other => Err(format!("spectral selection {other:?}: not a baseline scan")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Code and length of each symbol of a table (canonical, as
    /// [`Huffman::new`] assigns them).
    fn codes((counts, symbols): ([u8; 16], &[u8])) -> [(u32, u32); 256] {
        let mut out = [(0, 0); 256];
        let (mut code, mut index) = (0u32, 0usize);
        for length in 1..=16u32 {
            for _ in 0..counts[length as usize - 1] {
                out[usize::from(symbols[index])] = (code, length);
                code += 1;
                index += 1;
            }
            code <<= 1;
        }
        out
    }

    #[derive(Default)]
    struct BitWriter {
        bytes: Vec<u8>,
        acc: u64,
        count: u32,
    }

    impl BitWriter {
        fn put(&mut self, value: u32, n: u32) {
            for i in (0..n).rev() {
                self.acc = self.acc << 1 | u64::from(value >> i & 1);
                self.count += 1;
                if self.count == 8 {
                    self.bytes.push(self.acc as u8);
                    (self.acc, self.count) = (0, 0);
                }
            }
        }

        /// The symbol's code, then `value`'s `size` extra bits.
        fn symbol(&mut self, table: &[(u32, u32); 256], symbol: u32, value: i32) {
            let (code, length) = table[symbol as usize];
            assert!(length > 0, "symbol {symbol:#x} in the table");
            self.put(code, length);
            let size = symbol & 15;
            let extra = if value < 0 { value - 1 } else { value };
            self.put(extra as u32 & ((1 << size) - 1), size);
        }
    }

    /// Bits for `v` (the JPEG's SSSS).
    fn size_of(v: i32) -> u32 {
        32 - v.unsigned_abs().leading_zeros()
    }

    /// One block as coded: the DC difference, then (zero run, value) of
    /// each AC coefficient in zigzag order (a value 0 with run 15: a ZRL),
    /// with an end of block unless the last reaches position 63.
    struct Block {
        dc: i32,
        ac: Vec<(u32, i32)>,
    }

    impl Block {
        fn encode(&self, writer: &mut BitWriter, dc: &[(u32, u32); 256], ac: &[(u32, u32); 256]) {
            writer.symbol(dc, size_of(self.dc), self.dc);
            let mut k = 0;
            for &(run, value) in &self.ac {
                writer.symbol(ac, run << 4 | size_of(value), value);
                k += run + 1;
            }
            if k < 63 {
                writer.symbol(ac, 0, 0);
            }
        }

        /// The coefficients it decodes to (natural order, dequantised),
        /// and whether it has AC coefficients.
        fn coefficients(&self, quant: &[i32; 64]) -> ([i32; 64], bool) {
            let mut coef = [0; 64];
            coef[0] = self.dc * quant[0];
            let mut k = 0;
            for &(run, value) in &self.ac {
                k += run as usize + 1;
                coef[usize::from(NATURAL_ORDER[k])] = value * quant[k];
            }
            (coef, !self.ac.is_empty())
        }
    }

    /// Decodes `blocks`, coded with the standard luma tables, through
    /// [`coefficients`] (the pair lookup and its one-symbol fallback), and
    /// checks each block's coefficients (all, and the lowest 4×4 as the
    /// scaled decodes take them) and that all bits were used.
    fn check_round_trip(blocks: &[Block]) {
        let (dc_codes, ac_codes) = (codes(STD_DC_LUMA), codes(STD_AC_LUMA));
        let mut writer = BitWriter::default();
        for block in blocks {
            block.encode(&mut writer, &dc_codes, &ac_codes);
        }
        let bits_written = 8 * writer.bytes.len() + writer.count as usize;
        writer.put(0, (8 - writer.count) % 8);
        let mut data = writer.bytes;
        data.resize(data.len() + PADDING, 0);
        let dc = Huffman::new(&STD_DC_LUMA.0, STD_DC_LUMA.1).expect("table");
        let ac = AcTable::new(&STD_AC_LUMA.0, STD_AC_LUMA.1).expect("table");
        // Distinct steps, so that a coefficient dequantised at the wrong
        // position shows.
        let quant: [i32; 64] = std::array::from_fn(|k| k as i32 + 1);
        let (mut all, mut lowest) = (BitReader::new(&data), BitReader::new(&data));
        let (mut pred_all, mut pred_lowest, mut dc_sum) = (0, 0, 0);
        for (n, block) in blocks.iter().enumerate() {
            let tables = (&dc, &ac, &quant);
            let mut coef = [0; 64];
            let has_ac = coefficients::<false>(&mut all, tables, &mut pred_all, &mut coef)
                .unwrap_or_else(|e| panic!("block {n}: {e}"));
            let mut want = block.coefficients(&quant);
            // DC differences accumulate.
            dc_sum += block.dc;
            want.0[0] = dc_sum * quant[0];
            assert_eq!((coef, has_ac), want, "block {n}");
            // Only the lowest 4×4 zeroed: what was there before must not
            // show in them.
            let mut coef = [-1; 64];
            let has_ac = coefficients::<true>(&mut lowest, tables, &mut pred_lowest, &mut coef)
                .unwrap_or_else(|e| panic!("block {n}, lowest: {e}"));
            let lowest_4x4 =
                |c: &[i32; 64]| -> Vec<i32> { (0..16).map(|i| c[8 * (i / 4) + i % 4]).collect() };
            assert_eq!(
                (lowest_4x4(&coef), has_ac),
                (lowest_4x4(&want.0), want.1),
                "block {n}, lowest"
            );
        }
        assert_eq!(all.position(), bits_written, "bits consumed");
        assert_eq!(lowest.position(), bits_written, "bits consumed, lowest");
    }

    /// Hand-built blocks: runs, ZRLs (alone, in pairs, before an end of
    /// block), end of block first and after one coefficient, a block
    /// filled to position 63 with and without a final run, codes longer
    /// than the lookup (16 bits: size 10, or run 15 size 2) and a code
    /// whose extra bits cross the lookup's width.
    #[test]
    fn pair_lookup_decodes_what_one_symbol_at_a_time_would() {
        let all_ones: Vec<(u32, i32)> = (1..64)
            .map(|k| (0, if k % 2 == 0 { 1 } else { -1 }))
            .collect();
        let blocks = [
            Block { dc: 0, ac: vec![] },
            Block {
                dc: -5,
                ac: vec![(0, 1)],
            },
            Block {
                dc: 300,
                ac: vec![(0, -1), (0, 1), (2, 3), (1, -2)],
            },
            Block {
                dc: 1,
                ac: vec![(15, 0), (3, 7)],
            },
            Block {
                dc: 2,
                ac: vec![(15, 0), (15, 0), (15, 0), (4, -1)],
            },
            Block {
                dc: 2,
                ac: vec![(0, 5), (15, 0)],
            },
            Block {
                dc: -2047,
                ac: vec![(0, 1023), (0, -1023), (15, 3), (0, -600)],
            },
            // Code 7 bits (0x06) + 6 extra bits: crosses 11.
            Block {
                dc: 7,
                ac: vec![(0, 40), (0, -33), (1, 1), (0, 63)],
            },
            Block {
                dc: 0,
                ac: all_ones.clone(),
            },
            Block {
                dc: 0,
                ac: all_ones[..62].to_vec(),
            },
            Block {
                dc: 3,
                ac: vec![(61, 1), (0, -1)],
            },
            Block {
                dc: 3,
                ac: vec![(62, -9)],
            },
            Block {
                dc: 3,
                ac: vec![(31, 0), (14, 2)],
            },
            Block {
                dc: -3,
                ac: vec![(15, 0), (15, 0), (15, 0), (14, 5)],
            },
            Block {
                dc: 4,
                ac: vec![(60, 1), (0, 1), (0, 1)],
            },
        ];
        // ZRLs written as the encoder writes runs over 15.
        let blocks: Vec<Block> = blocks
            .into_iter()
            .map(|b| Block {
                dc: b.dc,
                ac: b
                    .ac
                    .into_iter()
                    .flat_map(|(run, value)| {
                        let zrls = if run > 15 { run / 16 } else { 0 };
                        std::iter::repeat_n((15, 0), zrls as usize)
                            .chain([(run - 16 * zrls, value)])
                    })
                    .collect(),
            })
            .collect();
        check_round_trip(&blocks);
    }

    /// Random blocks (runs, sizes 1–10, values of either sign, ends of
    /// block at any position), several thousand, back to back.
    #[test]
    fn random_blocks_decode_to_their_coefficients() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |n: u32| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 33) % u64::from(n)) as u32
        };
        let mut blocks = Vec::new();
        for _ in 0..5000 {
            let dc = next(2001) as i32 - 1000;
            let mut ac = Vec::new();
            let mut k = 0;
            let coefficients = next(40);
            for _ in 0..coefficients {
                let run = if next(4) == 0 { next(40) } else { next(3) };
                let size = if next(5) == 0 {
                    1 + next(10)
                } else {
                    1 + next(3)
                };
                if k + run + 1 > 63 {
                    break;
                }
                for _ in 0..run / 16 {
                    ac.push((15, 0));
                }
                let magnitude = (1 << (size - 1)) + next(1 << (size - 1)) as i32;
                ac.push((run % 16, if next(2) == 0 { magnitude } else { -magnitude }));
                k += run + 1;
            }
            blocks.push(Block { dc, ac });
        }
        check_round_trip(&blocks);
    }
}
