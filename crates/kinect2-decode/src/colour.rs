//! Decoding the Kinect v2's colour JPEG (1920 × 1080, baseline, 4:2:2)
//! to the pixels registration takes.
//!
//! The device sends one JPEG per frame; libfreenect2 decodes all of it
//! with TurboJPEG to 1920 × 1080 BGRX and its registration then reads
//! 217 088 of those 2 073 600 pixels. [`ColourDecoder`] does the part that
//! cannot be skipped, the Huffman decoding and inverse DCT of every block
//! (`jpeg`, `idct`, plain Rust), into Y, Cb and Cr planes, and converts a
//! pixel to BGR only when it is asked for ([`ColourImage::bgrx`]), with
//! TurboJPEG's arithmetic: libjpeg's accurate integer IDCT, its "fancy"
//! upsampling of the 4:2:2 chroma and its fixed-point YCbCr → RGB. So a
//! pixel is the one TurboJPEG (as libfreenect2 calls it, flags 0) gives:
//! every pixel of the reference rows of the test JPEG is identical
//! (`tests/colour.rs`; the inputs where the two could part are corrupt
//! ones, where libjpeg wraps values its SIMD code saturates).
//!
//! Scale ([`ColourScale`]): registration samples 512 × 424 depth pixels
//! across the colour image, about one per 3 colour columns, so by
//! default ([`ColourScale::Half`]) the JPEG is decoded at 960 × 540 (JPEG
//! DCT scaling: each block transformed from its lowest 4×4 coefficients
//! into 4×4 samples, chroma likewise, the "fancy" upsampling then on the
//! half-size chroma) and a colour pixel (x, y) is read at (x / 2, y / 2).
//! [`ColourScale::Quarter`] (2×2 per block) and [`ColourScale::Full`]
//! (TurboJPEG-exact, below) are the other choices. Accuracy on the test
//! JPEG, per channel B, G, R, against the full decode (`tests/colour.rs`):
//! at half size, mean abs 3.3, 3.1, 3.3 over all pixels as read (max 146,
//! 124, 150, at sharp edges, which a half-size image cannot hold), and
//! mean 1.2, 1.1, 1.2 (max 39, 29, 47) against the full decode's mean
//! over each 2×2 group; at quarter size 4.4, 3.9, 4.4 (max 175, 142, 178)
//! and 1.1, 0.8, 1.0 against its 4×4 means. Half rather than quarter:
//! quarter is coarser than registration's sampling and saves nothing
//! measurable (3.0–3.1 ms against 2.85–2.96 ms at half in one run), the
//! Huffman decoding (which every coefficient still needs) being most of
//! the time.
//!
//! Why not `zune-jpeg` (the workspace's JPEG decoder): on the test JPEG it
//! takes 1.7 × this decoder's time to full-size BGRA in the same run
//! (`benches/colour.rs`; this decoder is about as fast as TurboJPEG), its
//! Huffman decoding and its scalar BGRA conversion of all 2 073 600 pixels
//! being most of it.
//!
//! Cost per frame: the Huffman decoding (an 11-bit table gives one or two
//! AC coefficients with their extra bits per lookup, the bit reader's
//! state in registers) and the IDCT (AVX2, chosen at run time; at half
//! size two blocks per 8-lane transform; blocks with only a DC term filled
//! directly) of 64 800 blocks; no colour conversion until registration
//! samples. The scan's instructions per frame (callgrind,
//! `examples/colour_profile`): 56.3 M at full size, 36.3 M at half,
//! 35.5 M at quarter (37.1 M for the whole half-size decode, 43.4 M
//! before the two-coefficient lookups). Best of 100 frames (2026-12-25,
//! AMD EPYC with AVX-512, load about 1): 2.96–3.29 ms at half size,
//! 4.56–4.67 ms before. `pcs bench --kinect2-decode` (five runs, one
//! core): colour 3.0–4.4 ms p50 at half size beside libfreenect2's
//! TurboJPEG at 7.3–8.8 ms (full size) in the same runs; with
//! registration (1.5–2.1 ms p50) that is 4.5–6.4 ms a frame, not yet the
//! 4 ms the Kinect v2 budget asks for. Huffman decoding is about 70 % of
//! the colour time (perf), bound by the bits → table → shift chain (about
//! 7 lookups a block, two coefficients each) and a mispredicted branch at
//! each block's end; luma blocks cost about 3 times chroma ones.
//!
//! What it is not: a general JPEG reader. Baseline Huffman JPEGs only
//! (SOF0/SOF1, 8 bits, one interleaved YCbCr scan, 4:4:4 or 4:2:2,
//! restart markers and omitted Huffman tables as in Motion JPEG allowed);
//! anything else is an error naming it, and images must be 1920 × 1080.
//! It does not flip, and scales only by 1/2 and 1/4.

mod idct;
mod jpeg;

use jpeg::{JpegDecoder, Planes};

/// Width of the colour image (pixels).
pub const COLOUR_WIDTH: usize = 1920;
/// Height of the colour image (pixels).
pub const COLOUR_HEIGHT: usize = 1080;
/// Pixels of the colour image.
pub const COLOUR_PIXELS: usize = COLOUR_WIDTH * COLOUR_HEIGHT;

/// A colour JPEG that cannot be decoded, naming what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ColourError {
    /// The JPEG decoder's own error (truncated data, bad markers, …).
    #[error("colour JPEG ({len} bytes): {message}")]
    Jpeg { len: usize, message: String },
    /// A JPEG of another size than the Kinect v2's.
    #[error("colour JPEG: {width} × {height} pixels, need 1920 × 1080")]
    Size { width: usize, height: usize },
    /// Pixels for [`ColourImage::from_bgrx`] of the wrong count.
    #[error("colour image: {len} pixels, need {COLOUR_PIXELS} (1920 × 1080)")]
    Pixels { len: usize },
}

/// One decoded colour frame, 1920 × 1080 (read at full-size coordinates
/// whatever the scale it was decoded at), in the JPEG's own orientation
/// (the one libfreenect2's colour frames have).
///
/// A decoded JPEG is kept as its Y, Cb and Cr planes; a pixel is converted
/// to BGR only when asked for ([`ColourImage::bgrx`]), with TurboJPEG's
/// arithmetic: its "fancy" (triangle) upsampling of 4:2:2 chroma and
/// libjpeg's fixed-point YCbCr → RGB. Registration asks for 217 088 of the
/// 2 073 600 pixels, so converting all of them would be 90 % waste.
#[derive(Debug, Clone)]
pub struct ColourImage {
    pixels: Pixels,
}

#[derive(Debug, Clone)]
enum Pixels {
    /// B, G, R, X per pixel, row-major.
    Bgrx(Vec<[u8; 4]>),
    Planes(Planes),
}

impl Default for ColourImage {
    /// A black image.
    fn default() -> Self {
        Self {
            pixels: Pixels::Bgrx(vec![[0, 0, 0, 255]; COLOUR_PIXELS]),
        }
    }
}

impl ColourImage {
    /// An image from 1920 × 1080 B, G, R, X pixels (row-major).
    pub fn from_bgrx(bgrx: Vec<[u8; 4]>) -> Result<Self, ColourError> {
        if bgrx.len() != COLOUR_PIXELS {
            return Err(ColourError::Pixels { len: bgrx.len() });
        }
        Ok(Self {
            pixels: Pixels::Bgrx(bgrx),
        })
    }

    /// Pixel (x, y) as B, G, R, 255 (x < 1920, y < 1080).
    pub fn bgrx(&self, x: usize, y: usize) -> [u8; 4] {
        self.row(y).bgrx(x)
    }

    /// Row `y` (< 1080), to sample pixels of.
    #[inline]
    pub(crate) fn row(&self, y: usize) -> ColourRow<'_> {
        match &self.pixels {
            Pixels::Bgrx(p) => ColourRow::Bgrx(&p[y * COLOUR_WIDTH..(y + 1) * COLOUR_WIDTH]),
            Pixels::Planes(p) => {
                let y = y >> p.shift;
                let width = p.width.div_ceil(1 << p.shift);
                let chroma = y * p.c_stride..(y + 1) * p.c_stride;
                ColourRow::Planes {
                    y: &p.y[y * p.y_stride..y * p.y_stride + width],
                    cb: &p.cb[chroma.clone()],
                    cr: &p.cr[chroma],
                    half: p.chroma_h == 2,
                    last: width.div_ceil(p.chroma_h) - 1,
                    shift: p.shift,
                }
            }
        }
    }
}

/// One row of a [`ColourImage`].
pub(crate) enum ColourRow<'a> {
    Bgrx(&'a [[u8; 4]]),
    Planes {
        y: &'a [u8],
        cb: &'a [u8],
        cr: &'a [u8],
        /// Chroma subsampled 2:1 horizontally (4:2:2).
        half: bool,
        /// Last chroma column.
        last: usize,
        /// The planes are the image over 2^`shift`.
        shift: u32,
    },
}

impl ColourRow<'_> {
    /// Pixel `x` as B, G, R, 255.
    #[inline(always)]
    pub(crate) fn bgrx(&self, x: usize) -> [u8; 4] {
        match *self {
            ColourRow::Bgrx(row) => row[x],
            ColourRow::Planes {
                y,
                cb,
                cr,
                half,
                last,
                shift,
            } => {
                let x = x >> shift;
                let (cb, cr) = if half {
                    // libjpeg's "fancy" upsampling: ¾ of the nearer sample
                    // and ¼ of the farther (left for even x, right for
                    // odd), rounding down for even x and up for odd; the
                    // clamp makes the outer columns copies, as libjpeg's.
                    let c = x / 2;
                    let odd = x % 2;
                    let far = (c + 2 * odd).saturating_sub(1).min(last);
                    let bias = 1 + odd as u32;
                    let up =
                        |p: &[u8]| ((3 * u32::from(p[c]) + u32::from(p[far]) + bias) >> 2) as u8;
                    (up(cb), up(cr))
                } else {
                    (cb[x], cr[x])
                };
                ycbcr_to_bgrx(y[x], cb, cr)
            }
        }
    }
}

impl ColourRow<'_> {
    /// [`ColourRow::bgrx_columns_within`] the span of `columns` itself.
    #[cfg(test)]
    pub(crate) fn bgrx_columns(&self, columns: &[u32], s: &mut Samples, out: &mut [[u8; 4]]) {
        let lowest = columns.iter().copied().min().unwrap_or(0);
        let highest = columns.iter().copied().max().unwrap_or(0);
        self.bgrx_columns_within(columns, (lowest, highest), s, out);
    }

    /// Pixels `columns` (each < 1920, within `span`, inclusive) as B, G,
    /// R, 255 into `out` (as long), the same as [`ColourRow::bgrx`] of
    /// each: the row's Y and (4:2:2: upsampled) chroma are packed, one
    /// `u32` per column, over `span` (vectorised; a registered row reads
    /// about 180 of its 960 or 1920 columns, but per pixel the upsampling
    /// costs more than per column; a 4:2:2 plane row that the previous
    /// call packed, as the two colour rows of a plane row at half scale
    /// are, has only the columns it lacks packed), then the samples are
    /// gathered and converted in one loop the compiler vectorises. A
    /// caller sampling a new image first calls [`Samples::new_image`].
    pub(crate) fn bgrx_columns_within(
        &self,
        columns: &[u32],
        span: (u32, u32),
        s: &mut Samples,
        out: &mut [[u8; 4]],
    ) {
        match *self {
            ColourRow::Bgrx(row) => {
                for (o, &x) in out.iter_mut().zip(columns) {
                    *o = row[x as usize];
                }
            }
            ColourRow::Planes {
                y,
                cb,
                cr,
                half,
                last,
                shift,
            } => {
                let (lowest, highest) = (span.0 as usize >> shift, span.1 as usize >> shift);
                if half {
                    let chroma = (lowest / 2, highest / 2);
                    s.pack_upsampling(y, &cb[..=last], &cr[..=last], chroma);
                } else {
                    s.packed = None;
                    pack_row(y, cb, cr, &mut s.row);
                }
                let row = s.row[..PACKED_ROW_LEN].try_into().expect("a packed row");
                convert_columns(row, columns, shift, out);
            }
        }
    }
}

/// Y, Cb and Cr of a sample in one `u32` (Y in the low byte, then Cb, Cr).
#[inline(always)]
fn pack(y: u8, cb: u8, cr: u8) -> u32 {
    u32::from(y) | u32::from(cb) << 8 | u32::from(cr) << 16
}

/// One row of 4:4:4 samples, packed ([`pack`]) into `out` (its first
/// `y.len()`).
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn pack_row(y: &[u8], cb: &[u8], cr: &[u8], out: &mut Vec<u32>) {
    if out.len() < PACKED_ROW_LEN {
        out.resize(PACKED_ROW_LEN, 0);
    }
    for (o, ((&y, &cb), &cr)) in out.iter_mut().zip(y.iter().zip(cb).zip(cr)) {
        *o = pack(y, cb, cr);
    }
}

/// One row of 4:2:2 samples, packed ([`pack`]) into `out` (of its first
/// `y.len()`, only the columns of chroma columns `chroma_columns`, inclusive), the chroma `cb`, `cr` upsampled as [`ColourRow::bgrx`] does it
/// per pixel (libjpeg's "fancy" upsampling): ¾ of the nearer sample and
/// ¼ of the farther (left for even columns, right for odd), rounding down
/// for even and up for odd; the outer columns use their own sample as
/// the farther one.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn pack_row_upsampling(
    y: &[u8],
    cb: &[u8],
    cr: &[u8],
    chroma_columns: (usize, usize),
    out: &mut Vec<u32>,
) {
    if out.len() < PACKED_ROW_LEN {
        out.resize(PACKED_ROW_LEN, 0);
    }
    let up =
        |near: u8, far: u8, bias: u16| ((3 * u16::from(near) + u16::from(far) + bias) >> 2) as u8;
    let last = cb.len() - 1;
    let (first, end) = (chroma_columns.0, chroma_columns.1.min(last) + 1);
    // The interior, chroma c in 1..last: both neighbours exist; as
    // equally long slices and pairs of columns, for the vectoriser.
    let start = first.max(1);
    let n = end.min(last).min(y.len() / 2).saturating_sub(start);
    let (y_pairs, _) = y[2 * start..].as_chunks::<2>();
    let (out_pairs, _) = out[2 * start..].as_chunks_mut::<2>();
    let (y_pairs, out_pairs) = (&y_pairs[..n], &mut out_pairs[..n]);
    let [cb_left, cb_c, cb_right] = [0, 1, 2].map(|k| &cb[start - 1 + k..start - 1 + k + n]);
    let [cr_left, cr_c, cr_right] = [0, 1, 2].map(|k| &cr[start - 1 + k..start - 1 + k + n]);
    for i in 0..n {
        out_pairs[i] = [
            pack(
                y_pairs[i][0],
                up(cb_c[i], cb_left[i], 1),
                up(cr_c[i], cr_left[i], 1),
            ),
            pack(
                y_pairs[i][1],
                up(cb_c[i], cb_right[i], 2),
                up(cr_c[i], cr_right[i], 2),
            ),
        ];
    }
    // The outer chroma columns (and an odd width's last Y column).
    for c in [0, last].into_iter().filter(|c| (first..end).contains(c)) {
        let (left, right) = (c.saturating_sub(1), (c + 1).min(last));
        for (x, far, bias) in [(2 * c, left, 1), (2 * c + 1, right, 2)] {
            if let (Some(o), Some(&y)) = (out.get_mut(x), y.get(x)) {
                *o = pack(y, up(cb[c], cb[far], bias), up(cr[c], cr[far], bias));
            }
        }
    }
}

/// The packed samples ([`pack`]) of `row` at `columns` (over
/// 2^`shift`), converted from YCbCr to BGR into `out` (as long): one loop,
/// without bounds checks (the row is a power of two long), that the
/// compiler vectorises, the loads gathers.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
fn convert_columns(row: &[u32; PACKED_ROW_LEN], columns: &[u32], shift: u32, out: &mut [[u8; 4]]) {
    for (o, &x) in out.iter_mut().zip(columns) {
        let [y, cb, cr, _] = row[(x >> shift) as usize % PACKED_ROW_LEN].to_le_bytes();
        *o = ycbcr_to_bgrx(y, cb, cr);
    }
}

/// The length of a packed row: at least the widest plane row (1920), a
/// power of two.
const PACKED_ROW_LEN: usize = 2048;

/// The packed samples of a row for [`ColourRow::bgrx_columns_within`], reused
/// between rows ([`PACKED_ROW_LEN`] long once used).
#[derive(Debug, Default)]
pub(crate) struct Samples {
    row: Vec<u32>,
    /// Which 4:2:2 plane row `row` holds and the chroma columns packed
    /// (inclusive): at half scale two colour rows read one plane row, and
    /// the second packs only what the first did not.
    packed: Option<PackedRow>,
}

/// A plane row, by the address and length of its Y samples (the planes of
/// one image do not change while it is sampled), and its chroma columns
/// packed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PackedRow {
    y_address: usize,
    y_len: usize,
    chroma_columns: (usize, usize),
}

impl Samples {
    /// Forgets the packed row: the next image's planes may be where this
    /// one's were.
    pub(crate) fn new_image(&mut self) {
        self.packed = None;
    }

    /// [`pack_row_upsampling`] of `chroma_columns`, of those not packed
    /// already for the same plane row (the packed columns stay one range:
    /// a gap between the old and new columns is packed too).
    fn pack_upsampling(&mut self, y: &[u8], cb: &[u8], cr: &[u8], chroma_columns: (usize, usize)) {
        let (y_address, y_len) = (y.as_ptr() as usize, y.len());
        let (first, last) = chroma_columns;
        let (first, last) = match self.packed {
            Some(p) if p.y_address == y_address && p.y_len == y_len => {
                let (packed_first, packed_last) = p.chroma_columns;
                if first < packed_first {
                    pack_row_upsampling(y, cb, cr, (first, packed_first - 1), &mut self.row);
                }
                if last > packed_last {
                    let from = packed_last + 1;
                    pack_row_upsampling(y, cb, cr, (from, last), &mut self.row);
                }
                (first.min(packed_first), last.max(packed_last))
            }
            _ => {
                pack_row_upsampling(y, cb, cr, chroma_columns, &mut self.row);
                chroma_columns
            }
        };
        self.packed = Some(PackedRow {
            y_address,
            y_len,
            chroma_columns: (first, last),
        });
    }
}

/// libjpeg's YCbCr → RGB: 16-bit fixed point, FIX(x) = round(x · 2¹⁶).
const FIX_1_402: i32 = 91881;
const FIX_1_772: i32 = 116130;
const FIX_0_71414: i32 = 46802;
const FIX_0_34414: i32 = 22554;
const ONE_HALF: i32 = 1 << 15;

#[inline(always)]
fn ycbcr_to_bgrx(y: u8, cb: u8, cr: u8) -> [u8; 4] {
    let (y, cb, cr) = (i32::from(y), i32::from(cb) - 128, i32::from(cr) - 128);
    let r = y + ((FIX_1_402 * cr + ONE_HALF) >> 16);
    let g = y + ((-FIX_0_34414 * cb + ONE_HALF - FIX_0_71414 * cr) >> 16);
    let b = y + ((FIX_1_772 * cb + ONE_HALF) >> 16);
    let clamp = |v: i32| v.clamp(0, 255) as u8;
    [clamp(b), clamp(g), clamp(r), 255]
}

/// The size colour JPEGs are decoded at, as a fraction of 1920 × 1080
/// (JPEG DCT scaling: each 8×8 block transformed from its lowest
/// coefficients only, into 4×4 or 2×2 samples).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColourScale {
    /// 1920 × 1080, TurboJPEG's pixels exactly.
    Full,
    /// 960 × 540: still finer than registration's sampling (a depth pixel
    /// spans about 3 colour pixels), so no detail registration could use
    /// is lost.
    #[default]
    Half,
    /// 480 × 270: coarser than registration's sampling.
    Quarter,
}

impl ColourScale {
    /// log2 of the size's divisor.
    fn shift(self) -> u32 {
        match self {
            ColourScale::Full => 0,
            ColourScale::Half => 1,
            ColourScale::Quarter => 2,
        }
    }
}

/// Decodes colour JPEGs into one reused image.
#[derive(Debug, Default)]
pub struct ColourDecoder {
    jpeg: JpegDecoder,
    image: Option<ColourImage>,
    scale: ColourScale,
}

impl ColourDecoder {
    /// A decoder at the default scale, [`ColourScale::Half`] (its planes
    /// are allocated on first use).
    pub fn new() -> Self {
        Self::default()
    }

    /// A decoder at `scale`.
    pub fn with_scale(scale: ColourScale) -> Self {
        Self {
            scale,
            ..Self::default()
        }
    }

    /// The scale it decodes at.
    pub fn scale(&self) -> ColourScale {
        self.scale
    }

    /// Decodes one JPEG; the image stays valid until the next call.
    pub fn decode(&mut self, jpeg: &[u8]) -> Result<&ColourImage, ColourError> {
        let mut planes = match self.image.take() {
            Some(ColourImage {
                pixels: Pixels::Planes(p),
            }) => p,
            _ => Planes::default(),
        };
        self.jpeg
            .decode_scaled(jpeg, self.scale.shift(), &mut planes)
            .map_err(|message| ColourError::Jpeg {
                len: jpeg.len(),
                message,
            })?;
        if (planes.width, planes.height) != (COLOUR_WIDTH, COLOUR_HEIGHT) {
            return Err(ColourError::Size {
                width: planes.width,
                height: planes.height,
            });
        }
        Ok(self.image.insert(ColourImage {
            pixels: Pixels::Planes(planes),
        }))
    }

    /// The image of the last [`decode`](Self::decode), if it succeeded.
    pub fn last_image(&self) -> Option<&ColourImage> {
        self.image.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The batched conversion registration uses gives, at every scale,
    /// every column of rows at the top, middle and bottom, what the
    /// per-pixel one gives (the outer columns included, where the chroma
    /// upsampling clamps).
    #[test]
    fn batched_pixels_are_the_per_pixel_ones() {
        let jpeg = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/colour-scene.jpg"
        ))
        .expect("fixture");
        let columns: Vec<u32> = (0..COLOUR_WIDTH as u32).rev().collect();
        let mut samples = Samples::default();
        for scale in [ColourScale::Full, ColourScale::Half, ColourScale::Quarter] {
            let mut decoder = ColourDecoder::with_scale(scale);
            let image = decoder.decode(&jpeg).expect("decodes");
            for y in [0, 1, 540, 1079] {
                let row = image.row(y);
                let mut batched = vec![[0u8; 4]; columns.len()];
                row.bgrx_columns(&columns, &mut samples, &mut batched);
                let single: Vec<[u8; 4]> = columns.iter().map(|&x| row.bgrx(x as usize)).collect();
                assert!(batched == single, "{scale:?}, row {y}");
                assert!(
                    single.iter().any(|p| p[..3] != single[0][..3]),
                    "a real row"
                );
            }
        }
    }

    /// The same for a few columns in bands (only the band's columns are
    /// upsampled and packed): at either side, where the chroma's outer
    /// columns clamp, and in the middle, at even and odd ends; and after a
    /// wider band, so that nothing of it lingers.
    #[test]
    fn batched_pixels_in_bands_are_the_per_pixel_ones() {
        let jpeg = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/colour-scene.jpg"
        ))
        .expect("fixture");
        let mut samples = Samples::default();
        let bands: [&[u32]; 7] = [
            &[0, 1, 7],
            &[1919, 1912, 1918],
            &[0],
            &[1919],
            &[701, 705, 702],
            &[700, 6, 1900, 703],
            &[704, 707],
        ];
        for scale in [ColourScale::Full, ColourScale::Half, ColourScale::Quarter] {
            let mut decoder = ColourDecoder::with_scale(scale);
            let image = decoder.decode(&jpeg).expect("decodes");
            for y in [0, 539, 1079] {
                let row = image.row(y);
                for columns in bands {
                    let mut batched = vec![[0u8; 4]; columns.len()];
                    row.bgrx_columns(columns, &mut samples, &mut batched);
                    let single: Vec<[u8; 4]> =
                        columns.iter().map(|&x| row.bgrx(x as usize)).collect();
                    assert!(batched == single, "{scale:?}, row {y}, columns {columns:?}");
                }
            }
        }
    }

    /// A JPEG with restart markers (the test JPEG has none) decodes as
    /// TurboJPEG decodes it, every pixel.
    #[test]
    fn restart_markers_decode_as_turbojpeg_decodes_them() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/");
        let jpeg = std::fs::read(format!("{dir}restart-96x48.jpg")).expect("fixture");
        let bgr = std::fs::read(format!("{dir}restart-96x48.bgr")).expect("fixture");
        assert!(jpeg.windows(2).any(|w| w == [0xff, 0xdd]), "has a DRI");
        let mut planes = Planes::default();
        JpegDecoder::default()
            .decode(&jpeg, &mut planes)
            .expect("decodes");
        assert_eq!((planes.width, planes.height, planes.chroma_h), (96, 48, 2));
        let image = ColourImage {
            pixels: Pixels::Planes(planes),
        };
        let mut differ = 0;
        for y in 0..48 {
            for x in 0..96 {
                let p = image.row(y).bgrx(x);
                let want = &bgr[3 * (y * 96 + x)..3 * (y * 96 + x) + 3];
                differ += usize::from(p[..3] != *want);
            }
        }
        assert_eq!(differ, 0, "pixels differing from TurboJPEG");
    }
}
