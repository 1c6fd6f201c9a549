//! The decoder: four passes over the frame, each a row kernel compiled for
//! AVX2 and SSE4.1 as well as the baseline, the best picked at run time
//! ([`Kernels`] picks another).
//!
//! 1. [`measure_rows`]: unpack the nine sub-images, and per frequency the
//!    complex measurement (a, b) and its amplitude; the IR image.
//! 2. [`bilateral_rows`]: the joint bilateral filter of (a, b) per
//!    frequency, and the test that drops pixels whose neighbourhood
//!    disagrees.
//! 3. [`unwrap_rows`]: phase per frequency, unwrapping, phase → mm.
//! 4. [`edge_aware_rows`]: flying pixels at depth edges and the depth
//!    range.
//!
//! Every decision is libfreenect2's (`cpu_depth_packet_processor.cpp`), and
//! the arithmetic its formulas in f32, except where a cheaper formulation
//! of the same quantity rounds differently by a few ulp:
//! [`crate::fastmath`]'s `atan2`, `exp2` and `ln` for glibc's; the
//! measurement's rotation ([`measure_rows`]); f32 where C++ promotes to
//! double, and one division where it has two ([`unwrap_rows`]); the
//! bilateral filter's one division per pixel; the edge-aware filter's IR
//! test squared ([`edge_aware_rows`]). A pixel's result differs from
//! libfreenect2's only if a decision sits on a tie to within that; the
//! equivalence tests check every pixel of three frames (depth within 1 mm,
//! the same pixels without a reading, IR within 1). No fused multiply-add:
//! the compiler never fuses unasked.
//!
//! Cost, one frame on this project's development machine (AMD EPYC, one
//! core of two): about 56 million instructions (callgrind; 75 million
//! before the rework that brought the wall-clock figures here, 59 when
//! they were measured). `pcs bench
//! --kinect2-decode --cores 1` with one other build running (load 1.5 on
//! the two cores): p50 9.4–10.7 ms, where the version before the rework
//! took 14.2–16.3 ms in the same conditions (0.59–0.68 of it) and
//! libfreenect2's CPU processor about 115 ms; scaled to a quiet core,
//! where that version took 12.1 ms, about 7–8 ms. Of the instructions
//! the bilateral filter takes 44 %, the measurement (bound partly by the
//! 7 MB of tables and packet a frame streams in) 30 %, the unwrapping 18 %,
//! the edge-aware filter 8 %. The SSE4.1 build takes 111 million (4 lanes
//! where AVX2 has 8: each filter and the unwrapping 2.2–2.3 times AVX2's,
//! the measurement 1.4, its unpacking scalar in both), the baseline (SSE2,
//! which has no vector floor: the unwrapping calls compiler-builtins'
//! `floorf`) 136 million; they took 336 and 378 million while their loops
//! stayed scalar for want of masked loads ([`crate::fastmath::pick`] says
//! why). `passes 30 sse4.1` (load 5.6 on
//! the two cores): p50 22 ms, where the scalar version took 62 ms.

use std::ops::Range;

use crate::fastmath::{atan2, cmax, cmin, exp2, ln, pick};
use crate::{
    Config, DecodeError, DeviceTables, HEIGHT, LUT_SIZE, PACKET_BYTES, PIXELS, SUB_IMAGE_BYTES,
    WIDTH,
};

type Row = [f32; WIDTH];

/// Which compiled version of the row kernels a [`Decoder`] runs. Every
/// kernel is compiled three times from one source; the versions differ
/// only in the instructions the compiler may use, and give the same
/// results (the equivalence tests run each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Kernels {
    /// The best the CPU has, detected at run time: AVX2, else SSE4.1, else
    /// the baseline.
    #[default]
    Best,
    /// SSE4.1 if the CPU has it, else the baseline: what a CPU without
    /// AVX2 (many Celerons) runs.
    Sse41,
    /// The target's baseline (SSE2 on x86-64): no run-time dispatch.
    Baseline,
}

/// `kernel!(name, body, (args))` defines `name(kernels, args)`, which runs
/// `body(args)` compiled as [`Kernels`] asks: two multiversioned copies
/// (AVX2 / SSE4.1 / baseline picked at run time, and SSE4.1 / baseline)
/// and the body as compiled for the target.
macro_rules! kernel {
    ($name:ident, $body:ident, ($($arg:ident: $ty:ty),* $(,)?)) => {
        #[allow(clippy::too_many_arguments)]
        fn $name(kernels: Kernels, $($arg: $ty),*) {
            #[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
            #[allow(clippy::too_many_arguments)]
            fn best($($arg: $ty),*) {
                $body($($arg),*)
            }
            #[multiversion::multiversion(targets("x86_64+sse4.1"))]
            #[allow(clippy::too_many_arguments)]
            fn sse41($($arg: $ty),*) {
                $body($($arg),*)
            }
            match kernels {
                Kernels::Best => best($($arg),*),
                Kernels::Sse41 => sse41($($arg),*),
                Kernels::Baseline => $body($($arg),*),
            }
        }
    };
}

/// libfreenect2's `DepthPacketProcessor::Parameters` (defaults; pcs
/// changes none), and the literals of its computation.
mod param {
    pub const AB_MULTIPLIER: f32 = 0.666_666_7;
    pub const AB_MULTIPLIER_PER_FRQ: [f32; 3] = [1.322_581, 1.0, 1.612_903];
    pub const AB_OUTPUT_MULTIPLIER: f32 = 16.0;
    /// The phase offsets θⱼ, folded into `THETA_COS`/`THETA_SIN`.
    #[cfg(test)]
    pub const PHASE_IN_RAD: [f32; 3] = [0.0, 2.094_395, 4.188_79];
    pub const JOINT_BILATERAL_AB_THRESHOLD: f32 = 3.0;
    pub const JOINT_BILATERAL_MAX_EDGE: f32 = 2.5;
    pub const JOINT_BILATERAL_EXP: f32 = 5.0;
    pub const GAUSSIAN_KERNEL: [f32; 9] = [
        0.106_997_3,
        0.113_109_8,
        0.106_997_3,
        0.113_109_8,
        0.119_571_6,
        0.113_109_8,
        0.106_997_3,
        0.113_109_8,
        0.106_997_3,
    ];
    pub const UNAMBIGUOUS_DIST: f32 = 2083.333;
    pub const INDIVIDUAL_AB_THRESHOLD: f32 = 3.0;
    pub const AB_THRESHOLD: f32 = 10.0;
    pub const AB_CONFIDENCE_SLOPE: f32 = -0.533_057_8;
    pub const AB_CONFIDENCE_OFFSET: f32 = 0.769_489_4;
    pub const MIN_DEALIAS_CONFIDENCE: f32 = 0.349_065_9;
    pub const MAX_DEALIAS_CONFIDENCE: f32 = 0.610_865_3;
    pub const EDGE_AB_AVG_MIN_VALUE: f32 = 50.0;
    pub const EDGE_AB_STD_DEV_THRESHOLD: f32 = 0.05;
    pub const EDGE_CLOSE_DELTA_THRESHOLD: f32 = 50.0;
    pub const EDGE_FAR_DELTA_THRESHOLD: f32 = 30.0;
    pub const EDGE_MAX_DELTA_THRESHOLD: f32 = 100.0;
    pub const EDGE_AVG_DELTA_THRESHOLD: f32 = 0.0;
    // libfreenect2's literals, which only approximate log₂e, log₁₀2 and
    // log₂10: the exact constants would round differently.
    #[allow(clippy::approx_constant)]
    pub const LOG2_E_APPROX: f32 = 1.442_695;
    #[allow(clippy::approx_constant)]
    pub const LOG10_2_APPROX: f32 = 0.301_03;
    #[allow(clippy::approx_constant)]
    pub const LOG2_10_APPROX: f32 = 3.321_928;
}
use param::*;

/// 2π (C++'s `2.0f * M_PI` is a double; f32 here, see [`phase_amplitude`]).
const TAU: f32 = std::f32::consts::TAU;
/// cos θⱼ and sin θⱼ of libfreenect2's phase offsets (f32 values), which
/// [`measure_rows`] folds into the measurements.
const THETA_COS: [f32; 3] = [1.0, -0.499_999_85, -0.500_000_3];
const THETA_SIN: [f32; 3] = [0.0, 0.866_025_5, -0.866_025_2];
/// The code of a saturated measurement's lookup-table value.
const SATURATED: f32 = 32767.0;

/// Depth and IR of one frame, 512 × 424 row-major in libfreenect2's row
/// order (its `Depth` and `Ir` frames).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthIrFrame {
    /// Depth in mm, 0 where there is no reading.
    pub depth_mm: Vec<f32>,
    /// IR amplitude, 0 to 65535.
    pub ir: Vec<f32>,
}

impl Default for DepthIrFrame {
    fn default() -> Self {
        Self {
            depth_mm: vec![0.0; PIXELS],
            ir: vec![0.0; PIXELS],
        }
    }
}

/// Rows a band of the decoder's passes holds: each pass runs a band behind
/// the one before it, so a band's planes are still in cache.
const BAND_ROWS: usize = 8;

/// Rows of the scratch planes, a ring: a band and the rows around it
/// (power of two, so `y % RING` is a mask).
const RING: usize = 16;
const _: () = assert!(BAND_ROWS + 3 <= RING);

/// A plane of one value per pixel in decoding order, all rows (tables)
/// or the last [`RING`] (scratch: row y at `y % RING`).
type Plane = Vec<Row>;

fn plane() -> Plane {
    vec![[0.0; WIDTH]; HEIGHT]
}

fn ring() -> Plane {
    vec![[0.0; WIDTH]; RING]
}

/// Per-pixel constants of one table set, and scratch planes for a frame.
pub struct Decoder {
    config: Config,
    kernels: Kernels,
    tables: Tables,
    scratch: Scratch,
    /// The second thread's scratch, when the frame is split in two
    /// ([`Decoder::split_over_two_threads`]).
    second: Option<Box<Scratch>>,
}

/// A camera's per-pixel constants, which the kernels read.
struct Tables {
    lut: [f32; LUT_SIZE],
    /// ab_k·cos p0 and ab_k·sin p0 of frequency k (p0 its phase offset,
    /// ab_k its multiplier): with the θⱼ folded into the measurements
    /// ([`measure_rows`]), the two values a pixel needs instead of six.
    cos: [Plane; 3],
    sin: [Plane; 3],
    x: Plane,
    z: Plane,
}

/// Intermediate planes, kept between frames to spare the allocations.
struct Scratch {
    /// Measurement (a, b) and its squared norm per frequency
    /// ([`MeasuredRow`]), and its unit vector for the bilateral filter.
    measured: [Vec<MeasuredRow>; 3],
    unit_a: [Plane; 3],
    unit_b: [Plane; 3],
    /// The bilateral filter's distances d of pixel pairs and their
    /// exponentials ([`pair_weights`]), per frequency.
    pairs: [Vec<PairRows>; 3],
    /// The bilateral filter's output.
    filtered_a: [Plane; 3],
    filtered_b: [Plane; 3],
    /// 1 where the bilateral filter's neighbourhood test passed, else 0.
    edge_ok: Plane,
    /// Depth before the edge-aware filter; the same where `edge_ok`, else
    /// 0; the sum of the three amplitudes.
    raw: Plane,
    raw_ok: Plane,
    ir_sum: Plane,
}

impl Decoder {
    /// A decoder for the camera of `tables` (precomputes its per-pixel
    /// trigonometry, 650 000 libm sin/cos: a few ms, once per camera).
    pub fn new(tables: &DeviceTables, config: Config) -> Self {
        Self::with_kernels(tables, config, Kernels::Best)
    }

    /// [`Decoder::new`] running the given version of the kernels (to
    /// test or time the others than the CPU's best).
    pub fn with_kernels(tables: &DeviceTables, config: Config, kernels: Kernels) -> Self {
        let mut lut = [0.0; LUT_SIZE];
        for (l, &v) in lut.iter_mut().zip(&tables.lut) {
            *l = f32::from(v);
        }
        let mut cos: [Plane; 3] = Default::default();
        let mut sin: [Plane; 3] = Default::default();
        for k in 0..3 {
            cos[k] = plane();
            sin[k] = plane();
            let ab = f64::from(AB_MULTIPLIER_PER_FRQ[k]);
            for i in 0..PIXELS {
                // C++: -(float)p0 * 0.000031 * M_PI in double, kept as f32.
                let p0 = (f64::from(-f32::from(tables.p0[k][i])) * 0.000031 * std::f64::consts::PI)
                    as f32;
                let (sin_p0, cos_p0) = f64::from(p0).sin_cos();
                cos[k][i / WIDTH][i % WIDTH] = (ab * cos_p0) as f32;
                sin[k][i / WIDTH][i % WIDTH] = (ab * sin_p0) as f32;
            }
        }
        let to_plane = |table: &[f32]| -> Plane {
            table
                .chunks_exact(WIDTH)
                .map(|r| r.try_into().expect("rows of WIDTH"))
                .collect()
        };
        Self {
            config,
            kernels,
            tables: Tables {
                lut,
                cos,
                sin,
                x: to_plane(&tables.x),
                z: to_plane(&tables.z),
            },
            scratch: Scratch::new(),
            second: None,
        }
    }

    /// This decoder decoding the top and bottom halves of each frame on
    /// two threads (`true`; a second scratch, 2 MB), or on the calling
    /// thread only (`false`, the default: on one core a second thread only
    /// adds its start and the halves' overlap). The results are the same
    /// bit for bit: each half recomputes the few rows around the split
    /// its filters read.
    pub fn split_over_two_threads(mut self, split: bool) -> Self {
        self.second = split.then(|| Box::new(Scratch::new()));
        self
    }

    /// The options this decoder applies.
    pub fn config(&self) -> Config {
        self.config
    }

    /// The version of the kernels this decoder runs.
    pub fn kernels(&self) -> Kernels {
        self.kernels
    }

    /// Decodes one raw depth packet into `out` (every pixel written).
    pub fn decode(&mut self, packet: &[u8], out: &mut DepthIrFrame) -> Result<(), DecodeError> {
        if packet.len() < PACKET_BYTES {
            return Err(DecodeError::PacketLength { len: packet.len() });
        }
        out.depth_mm.resize(PIXELS, 0.0);
        out.ir.resize(PIXELS, 0.0);
        let (config, kernels, tables) = (self.config, self.kernels, &self.tables);
        let ir = OutRows::whole(&mut out.ir);
        let depth = OutRows::whole(&mut out.depth_mm);
        match &mut self.second {
            None => decode_rows(
                kernels,
                config,
                tables,
                &mut self.scratch,
                packet,
                ir,
                depth,
            ),
            Some(second) => {
                // Decoding rows 0..212 here, 212..424 on the second thread.
                let (ir_first, ir_second) = ir.split(HEIGHT / 2);
                let (depth_first, depth_second) = depth.split(HEIGHT / 2);
                let first = &mut self.scratch;
                std::thread::scope(|threads| {
                    threads.spawn(|| {
                        decode_rows(
                            kernels,
                            config,
                            tables,
                            second,
                            packet,
                            ir_second,
                            depth_second,
                        )
                    });
                    decode_rows(
                        kernels,
                        config,
                        tables,
                        first,
                        packet,
                        ir_first,
                        depth_first,
                    );
                });
            }
        }
        Ok(())
    }
}

impl Scratch {
    fn new() -> Self {
        let planes3 = || [ring(), ring(), ring()];
        Self {
            measured: std::array::from_fn(|_| vec![[[0.0; WIDTH]; 3]; RING]),
            unit_a: planes3(),
            unit_b: planes3(),
            pairs: std::array::from_fn(|_| vec![[[0.0; WIDTH]; 8]; RING]),
            filtered_a: planes3(),
            filtered_b: planes3(),
            edge_ok: ring(),
            raw: ring(),
            raw_ok: ring(),
            ir_sum: ring(),
        }
    }
}

/// Some consecutive rows of an output image, by decoding row: libfreenect2
/// writes decoding row y to image row `HEIGHT − 1 − y`.
struct OutRows<'a> {
    image_rows: &'a mut [f32],
    /// The decoding rows held.
    rows: Range<usize>,
}

impl<'a> OutRows<'a> {
    fn whole(image: &'a mut [f32]) -> Self {
        Self {
            image_rows: image,
            rows: 0..HEIGHT,
        }
    }

    /// The rows below decoding row `y` and those from it on.
    fn split(self, y: usize) -> (Self, Self) {
        let (top, bottom) = self.image_rows.split_at_mut((self.rows.end - y) * WIDTH);
        (
            Self {
                image_rows: bottom,
                rows: self.rows.start..y,
            },
            Self {
                image_rows: top,
                rows: y..self.rows.end,
            },
        )
    }

    /// Decoding row `y`, which must be one held.
    fn row(&mut self, y: usize) -> &mut Row {
        (&mut self.image_rows[(self.rows.end - 1 - y) * WIDTH..][..WIDTH])
            .try_into()
            .expect("a row")
    }
}

/// [`Decoder::decode`] of the output rows `depth` and `ir` hold (the same
/// rows): band by band, each pass a few rows behind the one before (a
/// pass needs the rows above and below), so the planes of a band stay in
/// cache between passes instead of each pass streaming whole planes
/// through memory. Rows beyond the output's that its filters read are
/// computed too: two rows of measurement and one of filtering each side.
fn decode_rows(
    kernels: Kernels,
    config: Config,
    tables: &Tables,
    s: &mut Scratch,
    packet: &[u8],
    mut ir: OutRows,
    mut depth: OutRows,
) {
    let out = depth.rows.clone();
    let measure_end = (out.end + 2).min(HEIGHT);
    let filter_end = (out.end + 1).min(HEIGHT);
    let mut measured = out.start.saturating_sub(2);
    let mut filtered = out.start.saturating_sub(1);
    let mut edged = out.start;
    // The bilateral filter of a row reads the pair values of the row
    // above: the first band computes those too.
    let mut pairs_from = filtered.saturating_sub(1);
    while edged < out.end {
        let next = (measured + BAND_ROWS).min(measure_end);
        measure(
            kernels,
            packet,
            &tables.lut,
            &tables.cos,
            &tables.sin,
            &tables.z,
            s,
            &mut ir,
            measured..next,
        );
        measured = next;
        let next = one_behind(measured).min(filter_end);
        if config.bilateral_filter {
            for k in 0..3 {
                bilateral(
                    kernels,
                    &s.measured[k],
                    &s.unit_a[k],
                    &s.unit_b[k],
                    &mut s.pairs[k],
                    &mut s.filtered_a[k],
                    &mut s.filtered_b[k],
                    &mut s.edge_ok,
                    k == 0,
                    pairs_from,
                    filtered..next,
                );
            }
            pairs_from = next;
        } else {
            // libfreenect2 reads its edge test uninitialised then; here
            // every pixel passes it. The unwrapping reads the measurement
            // unfiltered.
            for y in filtered..next {
                let r = y % RING;
                s.edge_ok[r].fill(1.0);
                for k in 0..3 {
                    let [a, b, _] = &s.measured[k][r];
                    s.filtered_a[k][r] = *a;
                    s.filtered_b[k][r] = *b;
                }
            }
        }
        unwrap(
            kernels,
            &s.filtered_a,
            &s.filtered_b,
            &tables.x,
            &tables.z,
            &s.edge_ok,
            &mut s.raw,
            &mut s.raw_ok,
            &mut s.ir_sum,
            filtered..next,
        );
        filtered = filtered.max(next);
        let next = one_behind(filtered).min(out.end);
        if config.edge_aware_filter {
            edge_aware(
                kernels,
                &s.raw,
                &s.raw_ok,
                &s.ir_sum,
                &s.edge_ok,
                config.min_depth_mm,
                config.max_depth_mm,
                &mut depth,
                edged..next,
            );
        } else {
            // No range check either then, as in libfreenect2.
            for y in edged..next {
                depth.row(y).copy_from_slice(&s.raw[y % RING]);
            }
        }
        edged = edged.max(next);
    }
}

/// How far a pass that reads the rows around each of its rows can go
/// when the pass before it has done rows `..done`: one row behind, the
/// last row once that pass has finished.
fn one_behind(done: usize) -> usize {
    if done == HEIGHT { HEIGHT } else { done - 1 }
}

/// Sub-image `sub`'s codes of decoding row `y` through the lookup table,
/// in column order. Columns 0 and 511 read as code 0, as libfreenect2's.
#[inline(always)]
fn unpack_row(packet: &[u8], lut: &[f32; LUT_SIZE], sub: usize, y: usize, out: &mut Row) {
    let row = if y < HEIGHT / 2 {
        y + HEIGHT / 2
    } else {
        HEIGHT - 1 - y
    };
    let bytes = &packet[sub * SUB_IMAGE_BYTES + row * 704..][..704];
    // Position p = 128·q + i of the packed row holds column 4·i + q: for
    // each q, 16 groups of eight codes (11 bytes) fill every fourth
    // column of 16 blocks of 32.
    for q in 0..4 {
        let packed = &bytes[176 * q..176 * (q + 1)];
        for (chunk, block) in packed.chunks_exact(11).zip(out.chunks_exact_mut(32)) {
            // Codes 0–4 in the first eight bytes, 5–7 in the last eight
            // (bits 24..88).
            let low = u64::from_le_bytes(chunk[..8].try_into().expect("8 bytes"));
            let high = u64::from_le_bytes(chunk[3..].try_into().expect("8 bytes"));
            let codes = [
                low,
                low >> 11,
                low >> 22,
                low >> 33,
                low >> 44,
                high >> 31,
                high >> 42,
                high >> 53,
            ];
            for (k, code) in codes.into_iter().enumerate() {
                block[4 * k + q] = lut[(code & 0x7ff) as usize];
            }
        }
    }
    out[0] = lut[0];
    out[WIDTH - 1] = lut[0];
}

kernel!(measure, measure_rows, (packet: &[u8], lut: &[f32; LUT_SIZE], cos: &[Plane; 3], sin: &[Plane; 3], z: &Plane, s: &mut Scratch, ir: &mut OutRows, rows: Range<usize>));

/// Pass 1: per frequency k the complex measurement of the three phase
/// images, (a, b) = ((Σⱼ cos(p0 + θⱼ)·mⱼ), Σⱼ sin(−p0 − θⱼ)·mⱼ) · ab_k
/// (US patent 8,587,771), computed as the rotation by −p0 of
/// (A, B) = Σⱼ (cos θⱼ, sin θⱼ)·mⱼ (θ₀ = 0, θⱼ the same for every
/// pixel), 0 where the z table is 0 or a measurement
/// saturated; the IR image as the mean amplitude; and for the bilateral
/// filter each measurement's unit vector and squared norm, which the
/// filter would otherwise recompute eight times (from the one square
/// root that gives the amplitude).
///
/// Why this way: the codes are unpacked one row at a time into a small
/// buffer (scalar: a table look-up per code), and everything after is
/// straight-line f32 over rows of 512 that vectorises. The rotation reads
/// two f32 of trigonometry per pixel and frequency where libfreenect2's
/// formula reads six (5.2 MB a frame instead of 15.6: that table streamed
/// through memory was this pass's cost); it rounds differently, by an
/// ulp or two of the measurement. Cost: 9 look-ups, ~60 flops, 3 square
/// roots and 3 divisions per pixel.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn measure_rows(
    packet: &[u8],
    lut: &[f32; LUT_SIZE],
    cos: &[Plane; 3],
    sin: &[Plane; 3],
    z: &Plane,
    s: &mut Scratch,
    ir: &mut OutRows,
    rows: Range<usize>,
) {
    let mut m = [[0.0f32; WIDTH]; 9];
    let mut amplitude = [[0.0f32; WIDTH]; 3];
    for y in rows {
        for (sub, row) in m.iter_mut().enumerate() {
            unpack_row(packet, lut, sub, y, row);
        }
        let (z, r) = (&z[y], y % RING);
        for k in 0..3 {
            let [m0, m1, m2] = [&m[3 * k], &m[3 * k + 1], &m[3 * k + 2]];
            let (c, sn) = (&cos[k][y], &sin[k][y]);
            let [a, b, n2] = &mut s.measured[k][r];
            let amp = &mut amplitude[k];
            let (ua, ub) = (&mut s.unit_a[k][r], &mut s.unit_b[k][r]);
            for x in 0..WIDTH {
                let valid = 0.0 < z[x];
                let saturated = (m0[x] == SATURATED) | (m1[x] == SATURATED) | (m2[x] == SATURATED);
                let rot_a = m0[x] + THETA_COS[1] * m1[x] + THETA_COS[2] * m2[x];
                let rot_b = THETA_SIN[1] * m1[x] + THETA_SIN[2] * m2[x];
                let va = c[x] * rot_a - sn[x] * rot_b;
                let vb = -(sn[x] * rot_a + c[x] * rot_b);
                let norm2 = va * va + vb * vb;
                let norm = norm2.sqrt();
                let good = valid & !saturated;
                a[x] = pick(good, va, 0.0);
                b[x] = pick(good, vb, 0.0);
                amp[x] = pick(valid, pick(saturated, 65535.0, norm * AB_MULTIPLIER), 0.0);
                // For the bilateral filter (unused without): a² + b² and
                // the unit vector of the (a, b) kept, those of (va, vb) or
                // of (0, 0): 0 · 1/√0 = 0 · ∞, NaN, as libfreenect2's.
                let inv = 1.0 / norm;
                n2[x] = pick(good, norm2, 0.0);
                ua[x] = pick(good, va * inv, f32::NAN);
                ub[x] = pick(good, vb * inv, f32::NAN);
            }
        }
        // The rows measured around the output's are for the filters only.
        if !ir.rows.contains(&y) {
            continue;
        }
        let ir = ir.row(y);
        for x in 0..WIDTH {
            let mean = (amplitude[0][x] + amplitude[1][x] + amplitude[2][x]) * 0.333_333_3;
            ir[x] = cmin(mean * AB_OUTPUT_MULTIPLIER, 65535.0);
        }
    }
}

/// Pixels of a row that have all eight neighbours (x = 1..511).
const INNER: usize = WIDTH - 2;

/// The 3 × 3 neighbourhoods of row `y`'s inner pixels (in a ring): element i of
/// slice j = 3·dy + dx is neighbour (dx − 1, dy − 1) of pixel x = 1 + i.
/// Fixed-length arrays, so the kernels index them without bounds checks.
#[inline(always)]
fn neighbours(p: &Plane, y: usize) -> [&[f32; INNER]; 9] {
    std::array::from_fn(|j| {
        (&p[(y + j / 3 - 1) % RING][j % 3..j % 3 + INNER])
            .try_into()
            .expect("INNER long")
    })
}

/// The inner pixels of a row.
#[inline(always)]
fn inner(row: &Row) -> &[f32; INNER] {
    (&row[1..WIDTH - 1]).try_into().expect("INNER long")
}

/// The inner pixels of a row, to write.
#[inline(always)]
fn inner_mut(row: &mut Row) -> &mut [f32; INNER] {
    (&mut row[1..WIDTH - 1]).try_into().expect("INNER long")
}

/// One row's pair values of the bilateral filter ([`pair_weights`]): d
/// of the pixel's pair with its right neighbour (`[0]`, at the left
/// pixel's column), and with the row below: down-left (`[1]`), down
/// (`[2]`), down-right (`[3]`), at this row's column; then the four pairs'
/// exponentials (`[4..8]`). One array, so the filter reads a row's eight
/// through one pointer (a plane each kept more pointers live than there
/// are registers).
type PairRows = [Row; 8];

/// One row of a frequency's measurement: a, b and a² + b², in one array
/// for the same reason as [`PairRows`].
type MeasuredRow = [Row; 3];

/// Row y's pair values ([`PairRows`]): d = (1 − cos of the angle between
/// the two measurements)/2 and exp(−5·log₂e·d). d is the same both ways
/// round (bit for bit: the products commute, the sum's order is fixed),
/// so each exponential serves both pixels of a pair: half of the filter's
/// exponentials.
#[inline(always)]
fn pair_weights(unit_a: &Plane, unit_b: &Plane, pairs: &mut PairRows, y: usize) {
    let d = |(ua, ub): (f32, f32), (oa, ob): (f32, f32)| (-(oa * ua + ob * ub) + 1.0) * 0.5;
    let (ua, ub) = (&unit_a[y % RING], &unit_b[y % RING]);
    let [
        d_right,
        d_down_left,
        d_down,
        d_down_right,
        right,
        down_left,
        down,
        down_right,
    ] = pairs;
    for x in 0..WIDTH - 1 {
        d_right[x] = d((ua[x], ub[x]), (ua[x + 1], ub[x + 1]));
        right[x] = weight(d_right[x]);
    }
    if y + 1 == HEIGHT {
        return;
    }
    let (da, db) = (&unit_a[(y + 1) % RING], &unit_b[(y + 1) % RING]);
    for x in 1..WIDTH {
        d_down_left[x] = d((ua[x], ub[x]), (da[x - 1], db[x - 1]));
        down_left[x] = weight(d_down_left[x]);
    }
    for x in 0..WIDTH {
        d_down[x] = d((ua[x], ub[x]), (da[x], db[x]));
        down[x] = weight(d_down[x]);
    }
    for x in 0..WIDTH - 1 {
        d_down_right[x] = d((ua[x], ub[x]), (da[x + 1], db[x + 1]));
        down_right[x] = weight(d_down_right[x]);
    }
}

kernel!(bilateral, bilateral_rows, (measured: &[MeasuredRow], unit_a: &Plane, unit_b: &Plane, pairs: &mut [PairRows], filtered_a: &mut Plane, filtered_b: &mut Plane, edge_ok: &mut Plane, first: bool, pairs_from: usize, rows: Range<usize>));

/// The bilateral filter's exp(−5·log₂e·d) (libfreenect2's `expf`) as
/// 2^(−5·log₂e·log₂e·d): the two constants in one, and the cheaper
/// [`exp2`].
#[inline(always)]
fn weight(d: f32) -> f32 {
    const K: f32 =
        (-(LOG2_E_APPROX as f64) * JOINT_BILATERAL_EXP as f64 * std::f64::consts::LOG2_E) as f32;
    exp2(K * d)
}

/// Elements `dx..dx + INNER` of a row.
#[inline(always)]
fn cut(row: &Row, dx: usize) -> &[f32; INNER] {
    (&row[dx..dx + INNER]).try_into().expect("INNER long")
}

/// Elements `column..column + INNER` of pair value `which` of a row.
#[inline(always)]
fn pair_row(pairs: &PairRows, which: usize, column: usize) -> &[f32; INNER] {
    (&pairs[which][column..column + INNER])
        .try_into()
        .expect("INNER long")
}

/// Pass 2, one frequency: the joint bilateral filter of (a, b) over 3 × 3
/// pixels, each neighbour weighted by the Gaussian kernel times
/// exp(−5·log₂e·d), d = (1 − cos of the angle between the two
/// measurements)/2, neighbours weaker than the threshold left out (and
/// with a weak centre, every neighbour in at its plain kernel weight). The
/// sum of d over the neighbourhood must stay below 2.5 in every frequency
/// for the pixel to keep its depth (`edge_ok`, and-ed over the three calls;
/// `first` starts it). Border pixels pass through.
///
/// Why this way: libfreenect2's weights and order of summation, on
/// precomputed unit vectors and pair values ([`pair_weights`]: each
/// exponential serves two pixels); the exponential is [`exp2`] (no libm
/// call), so the 8 neighbours of 8 pixels (4 with SSE) go at once; the
/// inputs read through five row pointers ([`MeasuredRow`],
/// [`PairRows`]), which the registers hold. Cost: 4 exponentials and ~120
/// flops per pixel per frequency, 44 % of the decoder's instructions.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bilateral_rows(
    measured: &[MeasuredRow],
    unit_a: &Plane,
    unit_b: &Plane,
    pairs: &mut [PairRows],
    filtered_a: &mut Plane,
    filtered_b: &mut Plane,
    edge_ok: &mut Plane,
    first: bool,
    pairs_from: usize,
    rows: Range<usize>,
) {
    let base_threshold = (JOINT_BILATERAL_AB_THRESHOLD * JOINT_BILATERAL_AB_THRESHOLD)
        / (AB_MULTIPLIER * AB_MULTIPLIER);
    for y in pairs_from..rows.end {
        pair_weights(unit_a, unit_b, &mut pairs[y % RING], y);
    }
    for y in rows {
        let r = y % RING;
        let (fa, fb, ok) = (&mut filtered_a[r], &mut filtered_b[r], &mut edge_ok[r]);
        if y == 0 || y == HEIGHT - 1 {
            fa.copy_from_slice(&measured[r][0]);
            fb.copy_from_slice(&measured[r][1]);
            if first {
                ok.fill(1.0);
            }
            continue;
        }
        // The nine neighbours of inner pixels x = 1..511 as slices that
        // start at x − 1 + dx: neighbour j of pixel 1 + i is element i.
        let rows = [
            &measured[(y - 1) % RING],
            &measured[r],
            &measured[(y + 1) % RING],
        ];
        let [na, nb, nn] = [0, 1, 2].map(|value| -> [&[f32; INNER]; 9] {
            std::array::from_fn(|j| cut(&rows[j / 3][value], j % 3))
        });
        let (fa_inner, fb_inner, ok_inner) = (inner_mut(fa), inner_mut(fb), inner_mut(ok));
        // Each neighbour's exponential, from its pair's (`pair_weights`):
        // neighbour j of pixel x = 1 + i is element i of e[j].
        let (above, here) = (&pairs[(y - 1) % RING], &pairs[r]);
        let [pd, e] = [0usize, 4].map(|first_plane| {
            let at = |which, row, column| {
                pair_row(
                    if row == 0 { above } else { here },
                    first_plane + which,
                    column,
                )
            };
            [
                at(3, 0, 0),
                at(2, 0, 1),
                at(1, 0, 2),
                at(0, 1, 0),
                at(0, 1, 0),
                at(0, 1, 1),
                at(1, 1, 1),
                at(2, 1, 1),
                at(3, 1, 1),
            ]
        });
        // Results into local arrays first: the compiler can prove those
        // alias none of the ~50 rows read, and vectorises.
        let mut out_a = [0.0f32; INNER];
        let mut out_b = [0.0f32; INNER];
        let mut out_ok = *ok_inner;
        for i in 0..INNER {
            let weak = nn[4][i] < base_threshold;
            let threshold = pick(weak, 0.0, base_threshold);
            // A weak centre weighs by exp(−0·d): 1, or NaN when d is (and
            // then the pair's exponential): max(e, 1) in C++'s sense,
            // where max(e, 0) is e (one instruction either way).
            let e_floor = pick(weak, 1.0, 0.0);
            let (mut w_acc, mut a_acc, mut b_acc, mut dist_acc) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
            // Written out neighbour by neighbour, in libfreenect2's order
            // (a loop over them is not unrolled, and the pixel loop then
            // not vectorised).
            macro_rules! neighbour {
                ($j:literal) => {{
                    let dist = pd[$j][i];
                    let counted = nn[$j][i] >= threshold;
                    let e = cmax(e[$j][i], e_floor);
                    let w = pick(counted, GAUSSIAN_KERNEL[$j] * e, 0.0);
                    dist_acc += pick(counted, dist, 0.0);
                    a_acc += w * na[$j][i];
                    b_acc += w * nb[$j][i];
                    w_acc += w;
                }};
            }
            neighbour!(0);
            neighbour!(1);
            neighbour!(2);
            neighbour!(3);
            let g = GAUSSIAN_KERNEL[4];
            w_acc += g;
            a_acc += g * na[4][i];
            b_acc += g * nb[4][i];
            neighbour!(5);
            neighbour!(6);
            neighbour!(7);
            neighbour!(8);
            let has = 0.0 < w_acc;
            // One division, not two: the quotients round differently by
            // an ulp at most.
            let inv = 1.0 / w_acc;
            out_a[i] = pick(has, a_acc * inv, 0.0);
            out_b[i] = pick(has, b_acc * inv, 0.0);
            let pass = dist_acc < JOINT_BILATERAL_MAX_EDGE;
            out_ok[i] = pick(pass & (first | (out_ok[i] == 1.0)), 1.0, 0.0);
        }
        *fa_inner = out_a;
        *fb_inner = out_b;
        *ok_inner = out_ok;
        for x in [0, WIDTH - 1] {
            fa[x] = measured[r][0][x];
            fb[x] = measured[r][1][x];
            if first {
                ok[x] = 1.0;
            }
        }
    }
}

kernel!(unwrap, unwrap_rows, (a: &[Plane; 3], b: &[Plane; 3], x_table: &Plane, z_table: &Plane, edge_ok: &Plane, raw: &mut Plane, raw_ok: &mut Plane, ir_sum: &mut Plane, rows: Range<usize>));

/// Pass 3: per pixel the phase and amplitude of each frequency, the
/// unwrapped phase (the three wrapped phases of 80, 16 and 120 MHz agree
/// on one distance within 18.75 m), rejected when any amplitude is below
/// 3, their sum below 10, or the three disagree by more than the
/// amplitude-dependent confidence; then mm through the z table and the
/// x table's non-linear correction. Writes the depth, the depth where the
/// bilateral test passed (0 elsewhere), and the amplitude sum the
/// edge-aware filter uses.
///
/// Why this way: libfreenect2's unwrapping (from the device's own
/// shader) step for step, branch-free: both sides of every choice are
/// computed and selected, so 8 pixels (4 with SSE) go at once; all in
/// f32 (C++ computes some steps in double, which would halve the lanes).
/// Cost: 3 atan2 (a division each), 3 square roots, 1 log, 1 exp2, 4
/// floors, a division and ~150 flops per pixel.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn unwrap_rows(
    a: &[Plane; 3],
    b: &[Plane; 3],
    x_table: &Plane,
    z_table: &Plane,
    edge_ok: &Plane,
    raw: &mut Plane,
    raw_ok: &mut Plane,
    ir_sum: &mut Plane,
    rows: Range<usize>,
) {
    for y in rows {
        let r = y % RING;
        let [a0, a1, a2] = [&a[0][r], &a[1][r], &a[2][r]];
        let [b0, b1, b2] = [&b[0][r], &b[1][r], &b[2][r]];
        let (xt, zt, ok) = (&x_table[y], &z_table[y], &edge_ok[r]);
        let (raw, raw_ok, ir_sum) = (&mut raw[r], &mut raw_ok[r], &mut ir_sum[r]);
        for x in 0..WIDTH {
            let (t0, i0) = phase_amplitude(a0[x], b0[x], 3.0);
            let (t1, i1) = phase_amplitude(a1[x], b1[x], 15.0);
            let (t2, i2) = phase_amplitude(a2[x], b2[x], 2.0);
            let sum = i0 + i1 + i2;
            let phase = unwrapped_phase(t0, t1, t2, i0, i1, i2, sum);
            let depth = depth_mm(phase, zt[x], xt[x]);
            raw[x] = depth;
            raw_ok[x] = pick(ok[x] == 1.0, depth, 0.0);
            ir_sum[x] = sum;
        }
    }
}

/// Phase in cycles times `scale` (libfreenect2's phase in [0, 2π) divided
/// by 2π, times `scale`) and amplitude of a measurement.
///
/// In f32 where C++ computes the phase's shift by 2π and the division by
/// 2π in double: a scale folded into one constant (`scale`/2π) instead of
/// a division, rounding differently by an ulp.
#[inline(always)]
fn phase_amplitude(a: f32, b: f32, scale: f32) -> (f32, f32) {
    let p = atan2(b, a);
    let cycles = p * (scale / TAU);
    let cycles = pick(p < 0.0, cycles + scale, cycles);
    (cycles, (a * a + b * b).sqrt() * AB_MULTIPLIER)
}

/// libfreenect2's phase unwrapping (see [`unwrap_rows`]) of the phases
/// in cycles times 3, 15 and 2 ([`phase_amplitude`]): a third of the sum
/// of the three frequencies' unwrapped cycle counts, which the z table
/// turns into mm; 0 when rejected.
#[inline(always)]
fn unwrapped_phase(t0: f32, t1: f32, t2: f32, i0: f32, i1: f32, i2: f32, sum: f32) -> f32 {
    let ir_min = cmin(cmin(i0, i1), i2);
    let ir_max = cmax(cmax(i0, i1), i2);
    let rejected = (ir_min < INDIVIDUAL_AB_THRESHOLD) | (sum < AB_THRESHOLD);

    let t5 = ((t1 - t0) * 0.333_333 + 0.5).floor() * 3.0 + t0;
    let mut t3 = -t2 + t5;
    let t4 = t3 * 2.0;
    let positive = t4 >= -t4;
    let f1 = pick(positive, 2.0, -2.0);
    let f2 = pick(positive, 0.5, -0.5);
    t3 *= f2;
    t3 = (t3 - t3.floor()) * f1;
    let c2 = (0.5 < t3.abs()) & (t3.abs() < 1.5);
    let mut t6 = pick(c2, t5 + 15.0, t5);
    let mut t7 = pick(c2, t1 + 15.0, t1);
    let mut t8 = (((-t2 + t6) * 0.5 + 0.5).floor() * 2.0 + t2) * 0.5;
    t6 *= 0.333_333;
    t7 *= 0.066_667;
    let t9 = t8 + t6 + t7;
    let mut t10 = t9 * 0.333_333;
    // C++ multiplies by 2π in double.
    t6 *= TAU;
    t7 *= TAU;
    t8 *= TAU;
    // How far the three unwrapped phases are from one distance.
    let d8 = t7 * 0.826_977 - t8 * 0.110_264;
    let d6 = t8 * 0.551_318 - t6 * 0.826_977;
    let d7 = t6 * 0.110_264 - t7 * 0.551_318;
    let norm = d8 * d8 + d6 * d6 + d7 * d7;
    t10 *= pick(t9 >= 0.0, 1.0, 0.0);
    // The agreement required grows with the weakest (here, as the slope
    // is negative: the strongest) amplitude.
    let ir_x = if AB_CONFIDENCE_SLOPE > 0.0 {
        ir_min
    } else {
        ir_max
    };
    // libfreenect2: expf((logf(ir_x)·slope·log₁₀2 + offset)·log₂10), here
    // the exponential as 2^(…·log₂10·log₂e), the two constants in one.
    const TO_EXP2: f32 = (LOG2_10_APPROX as f64 * std::f64::consts::LOG2_E) as f32;
    let ir_x =
        exp2((ln(ir_x) * AB_CONFIDENCE_SLOPE * LOG10_2_APPROX + AB_CONFIDENCE_OFFSET) * TO_EXP2);
    let ir_x = cmin(MAX_DEALIAS_CONFIDENCE, cmax(MIN_DEALIAS_CONFIDENCE, ir_x));
    let ir_x = ir_x * ir_x;
    let phase = t10 * pick(ir_x >= norm, 1.0, 0.0);
    pick(rejected, 0.0, phase)
}

/// Unwrapped phase → mm: z table times phase, with libfreenect2's
/// non-linear correction from the x table,
/// depth / (1 − depth·x·90 / (max_depth²·8192)), as one division of f32
/// (C++: two, one in double).
#[inline(always)]
fn depth_mm(phase: f32, z: f32, x: f32) -> f32 {
    // phase_offset is 0: `phase + 0` is `phase`.
    let depth_linear = z * phase;
    let max_depth = phase * UNAMBIGUOUS_DIST * 2.0;
    let fit = (0.0 < depth_linear) & (0.0 < max_depth);
    let d = max_depth * max_depth * 8192.0;
    let depth_fit = depth_linear * d / (d - depth_linear * (x * 90.0));
    let depth_fit = pick(depth_fit < 0.0, 0.0, depth_fit);
    pick(fit, depth_fit, depth_linear)
}

kernel!(edge_aware, edge_aware_rows, (raw: &Plane, raw_ok: &Plane, ir_sum: &Plane, edge_ok: &Plane, min_depth_mm: f32, max_depth_mm: f32, depth: &mut OutRows, rows: Range<usize>));

/// Pass 4: the edge-aware filter and the depth range. A reading outside
/// [min, max] becomes 0; an inner pixel becomes 0 when the IR around it
/// varies (relative standard deviation ≥ 0.05) and its depth is far from
/// both the nearest and the farthest neighbour that passed the bilateral
/// test (a flying pixel between two surfaces), or when it failed that
/// test itself. Writes the output depth image (rows flipped, as
/// libfreenect2).
///
/// Why this way: one pass over rows, neighbours at fixed offsets, all
/// selects; libfreenect2's order of summation; its IR test squared, so
/// without a square root or division. Cost: ~70 flops per pixel.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn edge_aware_rows(
    raw: &Plane,
    raw_ok: &Plane,
    ir_sum: &Plane,
    edge_ok: &Plane,
    min_depth_mm: f32,
    max_depth_mm: f32,
    depth: &mut OutRows,
    rows: Range<usize>,
) {
    for y in rows {
        let out = depth.row(y);
        let r = &raw[y % RING];
        if y == 0 || y == HEIGHT - 1 {
            for x in 0..WIDTH {
                let in_range = (r[x] >= min_depth_mm) & (r[x] <= max_depth_mm);
                out[x] = pick(in_range, r[x], 0.0);
            }
            continue;
        }
        let [ok_n, sum_n, raw_n] = [raw_ok, ir_sum, raw].map(|p| neighbours(p, y));
        let ok = inner(&edge_ok[y % RING]);
        let out_inner = inner_mut(out);
        // The IR test, sqrt(9·Σs² − (Σs)²)/9 / max(Σs/9, 50) ≥ 0.05, as
        // 9·Σs² − (Σs)² ≥ max(0.05·Σs, 0.45·50)²: no square root or
        // division (it rounds differently only on a tie).
        let spread_min_per_sum = EDGE_AB_STD_DEV_THRESHOLD;
        let spread_min_floor = EDGE_AB_STD_DEV_THRESHOLD * 9.0 * EDGE_AB_AVG_MIN_VALUE;
        for i in 0..INNER {
            let d = raw_n[4][i];
            let mut acc = sum_n[4][i];
            let mut sq = acc * acc;
            let (mut lo, mut hi) = (d, d);
            // Written out, in libfreenect2's order (a loop over the
            // neighbours keeps the pixel loop from vectorising).
            macro_rules! neighbour {
                ($j:literal) => {{
                    let (s, o) = (sum_n[$j][i], ok_n[$j][i]);
                    acc += s;
                    sq += s * s;
                    let has = 0.0 < o;
                    lo = pick(has, cmin(lo, o), lo);
                    hi = pick(has, cmax(hi, o), hi);
                }};
            }
            neighbour!(0);
            neighbour!(1);
            neighbour!(2);
            neighbour!(3);
            neighbour!(5);
            neighbour!(6);
            neighbour!(7);
            neighbour!(8);
            let limit = cmax(acc * spread_min_per_sum, spread_min_floor);
            let spread = sq * 9.0 - acc * acc >= limit * limit;
            let to_lo = (d - lo).abs();
            let to_hi = (d - hi).abs();
            let avg = (to_lo + to_hi) * 0.5;
            let most = cmax(to_lo, to_hi);
            let flying = (0.0 < d)
                & spread
                & (EDGE_CLOSE_DELTA_THRESHOLD < to_lo)
                & (EDGE_FAR_DELTA_THRESHOLD < to_hi)
                & (EDGE_MAX_DELTA_THRESHOLD < most)
                & (EDGE_AVG_DELTA_THRESHOLD < avg);
            let in_range = (d >= min_depth_mm) & (d <= max_depth_mm);
            out_inner[i] = pick(in_range & !flying & (ok[i] == 1.0), d, 0.0);
        }
        for x in [0, WIDTH - 1] {
            let in_range = (r[x] >= min_depth_mm) & (r[x] <= max_depth_mm);
            out[x] = pick(in_range, r[x], 0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Split over two threads, every pixel comes out the same, bit for
    /// bit, with the filters and without: on the default scene, and on
    /// one whose depth steps every 3 rows around the split (row 212), so
    /// that each filter's result there depends on the rows across it; the
    /// split decoder first decodes another frame, so that rows a half
    /// failed to recompute would hold that frame's values, not zeros.
    #[test]
    fn two_threads_decode_what_one_does() {
        use crate::synthetic::{scene_amplitude, scene_depth_mm, synthetic_packet_of};
        let raw = crate::synthetic::synthetic_tables(2);
        let steps = |x: usize, y: usize| {
            if (HEIGHT / 2 - 12..HEIGHT / 2 + 12).contains(&y) {
                1800.0 + 150.0 * (y / 3 % 4) as f64 + (x % 7) as f64 * 40.0
            } else {
                scene_depth_mm(x, y)
            }
        };
        let packets = [
            crate::synthetic::synthetic_packet(&raw, 2),
            synthetic_packet_of(&raw, 3, steps, scene_amplitude),
        ];
        let earlier = crate::synthetic::synthetic_packet(&raw, 9);
        let tables = DeviceTables::new(&raw.p0_response, &raw.x_table, &raw.z_table, &raw.lut)
            .expect("whole tables");
        let no_filters = Config {
            bilateral_filter: false,
            edge_aware_filter: false,
            ..Config::default()
        };
        for (config, packet) in [Config::default(), no_filters]
            .into_iter()
            .flat_map(|c| packets.iter().map(move |p| (c, p)))
        {
            let decode = |split: bool| {
                let mut decoder = Decoder::new(&tables, config).split_over_two_threads(split);
                let mut out = DepthIrFrame::default();
                decoder.decode(&earlier, &mut out).expect("a full packet");
                decoder.decode(packet, &mut out).expect("a full packet");
                out
            };
            let (one, two) = (decode(false), decode(true));
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            for (what, a, b) in [
                ("depth", &one.depth_mm, &two.depth_mm),
                ("IR", &one.ir, &two.ir),
            ] {
                let (a, b) = (bits(a), bits(b));
                let differ = (0..PIXELS).find(|&i| a[i] != b[i]);
                assert!(
                    differ.is_none(),
                    "{config:?}: {what} differs first at image row {}, column {}",
                    differ.map_or(0, |i| i / WIDTH),
                    differ.map_or(0, |i| i % WIDTH)
                );
            }
            let readings = one.depth_mm.iter().filter(|&&d| d > 0.0).count();
            assert!(readings > PIXELS / 3, "{config:?}: {readings} readings");
        }
        // The step scene's edges are real edges: the edge-aware filter
        // drops pixels along them near the split.
        let mut decoder = Decoder::new(&tables, Config::default());
        let mut out = DepthIrFrame::default();
        decoder
            .decode(&packets[1], &mut out)
            .expect("a full packet");
        let band = &out.depth_mm[(HEIGHT / 2 - 12) * WIDTH..(HEIGHT / 2 + 12) * WIDTH];
        let dropped = band.iter().filter(|&&d| d == 0.0).count();
        assert!(
            dropped > band.len() / 10,
            "{dropped} of {} dropped",
            band.len()
        );
    }

    #[test]
    fn the_folded_phase_offsets_are_those_of_libfreenect2() {
        for j in 0..3 {
            let theta = f64::from(PHASE_IN_RAD[j]);
            assert_eq!(THETA_COS[j], theta.cos() as f32, "cos θ{j}");
            assert_eq!(THETA_SIN[j], theta.sin() as f32, "sin θ{j}");
        }
    }
}
