//! The decoder: four passes over the frame, each a row kernel compiled for
//! AVX2 and SSE4.1 as well as the baseline, the best picked at run time.
//!
//! 1. [`measure`]: unpack the nine sub-images, and per frequency the
//!    complex measurement (a, b) and its amplitude; the IR image.
//! 2. [`bilateral`]: the joint bilateral filter of (a, b) per frequency,
//!    and the test that drops pixels whose neighbourhood disagrees.
//! 3. [`unwrap`]: phase per frequency, unwrapping, phase → mm.
//! 4. [`edge_aware`]: flying pixels at depth edges and the depth range.
//!
//! Every arithmetic step is libfreenect2's (`cpu_depth_packet_processor.cpp`)
//! in the same order and precision (f32, with f64 exactly where C++
//! promotes to double), so results are bit-identical except where
//! [`crate::fastmath`] approximates glibc's `atan2f`, `expf` and `logf`.
//! No fused multiply-add: the compiler never fuses unasked.

use crate::fastmath::{atan2, cmax, cmin, exp, ln, pick};
use crate::{
    Config, DecodeError, DeviceTables, HEIGHT, LUT_SIZE, PACKET_BYTES, PIXELS, SUB_IMAGE_BYTES,
    WIDTH,
};

type Row = [f32; WIDTH];

/// libfreenect2's `DepthPacketProcessor::Parameters` (defaults; pcs
/// changes none).
mod param {
    pub const AB_MULTIPLIER: f32 = 0.666_666_7;
    pub const AB_MULTIPLIER_PER_FRQ: [f32; 3] = [1.322_581, 1.0, 1.612_903];
    pub const AB_OUTPUT_MULTIPLIER: f32 = 16.0;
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
}
use param::*;

/// C++'s `2.0f * M_PI`, a double.
const TWO_PI_F64: f64 = 2.0 * std::f64::consts::PI;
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

/// A plane of one value per pixel, in decoding order.
type Plane = Vec<Row>;

fn plane() -> Plane {
    vec![[0.0; WIDTH]; HEIGHT]
}

/// Per-pixel constants of one table set, and scratch planes for a frame.
pub struct Decoder {
    config: Config,
    lut: [f32; LUT_SIZE],
    /// cos(p0 + θⱼ) and sin(−(p0 + θⱼ)) of frequency k at `[k][j]`.
    cos: [[Plane; 3]; 3],
    sin: [[Plane; 3]; 3],
    x: Plane,
    z: Plane,
    scratch: Scratch,
}

/// Intermediate planes, kept between frames to spare the allocations.
struct Scratch {
    /// Measurement (a, b) per frequency, and its unit vector and squared
    /// norm for the bilateral filter.
    a: [Plane; 3],
    b: [Plane; 3],
    unit_a: [Plane; 3],
    unit_b: [Plane; 3],
    norm2: [Plane; 3],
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
    /// trigonometry: about 50 ms, once per camera).
    pub fn new(tables: &DeviceTables, config: Config) -> Self {
        let mut lut = [0.0; LUT_SIZE];
        for (l, &v) in lut.iter_mut().zip(&tables.lut) {
            *l = f32::from(v);
        }
        let mut cos: [[Plane; 3]; 3] = Default::default();
        let mut sin: [[Plane; 3]; 3] = Default::default();
        for k in 0..3 {
            for j in 0..3 {
                cos[k][j] = plane();
                sin[k][j] = plane();
            }
            for i in 0..PIXELS {
                // C++: -(float)p0 * 0.000031 * M_PI in double, kept as f32.
                let p0 = (f64::from(-f32::from(tables.p0[k][i])) * 0.000031 * std::f64::consts::PI)
                    as f32;
                for j in 0..3 {
                    let t = p0 + PHASE_IN_RAD[j];
                    cos[k][j][i / WIDTH][i % WIDTH] = t.cos();
                    sin[k][j][i / WIDTH][i % WIDTH] = (-t).sin();
                }
            }
        }
        let to_plane = |table: &[f32]| -> Plane {
            table
                .chunks_exact(WIDTH)
                .map(|r| r.try_into().expect("rows of WIDTH"))
                .collect()
        };
        let planes3 = || [plane(), plane(), plane()];
        Self {
            config,
            lut,
            cos,
            sin,
            x: to_plane(&tables.x),
            z: to_plane(&tables.z),
            scratch: Scratch {
                a: planes3(),
                b: planes3(),
                unit_a: planes3(),
                unit_b: planes3(),
                norm2: planes3(),
                filtered_a: planes3(),
                filtered_b: planes3(),
                edge_ok: plane(),
                raw: plane(),
                raw_ok: plane(),
                ir_sum: plane(),
            },
        }
    }

    /// The options this decoder applies.
    pub fn config(&self) -> Config {
        self.config
    }

    /// Decodes one raw depth packet into `out` (every pixel written).
    pub fn decode(&mut self, packet: &[u8], out: &mut DepthIrFrame) -> Result<(), DecodeError> {
        if packet.len() < PACKET_BYTES {
            return Err(DecodeError::PacketLength { len: packet.len() });
        }
        out.depth_mm.resize(PIXELS, 0.0);
        out.ir.resize(PIXELS, 0.0);
        let s = &mut self.scratch;
        let bilateral_on = self.config.bilateral_filter;
        measure(
            packet,
            &self.lut,
            &self.cos,
            &self.sin,
            &self.z,
            s,
            bilateral_on,
            &mut out.ir,
        );
        if bilateral_on {
            for k in 0..3 {
                bilateral(
                    &s.a[k],
                    &s.b[k],
                    &s.unit_a[k],
                    &s.unit_b[k],
                    &s.norm2[k],
                    &mut s.filtered_a[k],
                    &mut s.filtered_b[k],
                    &mut s.edge_ok,
                    k == 0,
                );
            }
        } else {
            // libfreenect2 reads its edge test uninitialised then; here
            // every pixel passes it.
            s.edge_ok.iter_mut().for_each(|r| r.fill(1.0));
        }
        let (a, b) = if bilateral_on {
            (&s.filtered_a, &s.filtered_b)
        } else {
            (&s.a, &s.b)
        };
        unwrap(
            a,
            b,
            &self.x,
            &self.z,
            &s.edge_ok,
            &mut s.raw,
            &mut s.raw_ok,
            &mut s.ir_sum,
        );
        if self.config.edge_aware_filter {
            edge_aware(
                &s.raw,
                &s.raw_ok,
                &s.ir_sum,
                &s.edge_ok,
                self.config.min_depth_mm,
                self.config.max_depth_mm,
                &mut out.depth_mm,
            );
        } else {
            // No range check either then, as in libfreenect2.
            for (y, r) in s.raw.iter().enumerate() {
                out_row(&mut out.depth_mm, y).copy_from_slice(r);
            }
        }
        Ok(())
    }
}

/// Row `HEIGHT − 1 − y` of an output image: libfreenect2 writes decoding
/// row y there.
fn out_row(image: &mut [f32], y: usize) -> &mut Row {
    (&mut image[(HEIGHT - 1 - y) * WIDTH..][..WIDTH])
        .try_into()
        .expect("a row")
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
    for (group, chunk) in bytes.chunks_exact(11).enumerate() {
        // Eight 11-bit codes in 11 bytes: positions 8g..8g+8.
        let mut buf = [0u8; 16];
        buf[..11].copy_from_slice(chunk);
        let bits = u128::from_le_bytes(buf);
        for i in 0..8 {
            let code = ((bits >> (11 * i)) & 0x7ff) as usize;
            let position = 8 * group + i;
            out[4 * (position & 127) + (position >> 7)] = lut[code];
        }
    }
    out[0] = lut[0];
    out[WIDTH - 1] = lut[0];
}

/// Pass 1: per frequency k the complex measurement of the three phase
/// images, (a, b) = ((Σⱼ cos(p0 + θⱼ)·mⱼ), Σⱼ sin(−p0 − θⱼ)·mⱼ) · ab_k
/// (US patent 8,587,771), 0 where the z table is 0 or a measurement
/// saturated; the IR image as the mean amplitude; and with the bilateral
/// filter on, each measurement's unit vector and squared norm, which the
/// filter would otherwise recompute eight times.
///
/// Why this way: the codes are unpacked one row at a time into a small
/// buffer (scalar: a table look-up per code), and everything after is
/// straight-line f32 over rows of 512 that vectorises. Cost: 9 look-ups,
/// ~60 flops and 3 square roots per pixel, and reading 18 f32 of
/// trigonometry per pixel (the precomputed cos/sin, 15.6 MB a frame: this
/// pass is bound by memory).
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
#[allow(clippy::too_many_arguments)]
fn measure(
    packet: &[u8],
    lut: &[f32; LUT_SIZE],
    cos: &[[Plane; 3]; 3],
    sin: &[[Plane; 3]; 3],
    z: &Plane,
    s: &mut Scratch,
    bilateral_on: bool,
    ir: &mut [f32],
) {
    let mut m = [[0.0f32; WIDTH]; 9];
    let mut amplitude = [[0.0f32; WIDTH]; 3];
    for y in 0..HEIGHT {
        for (sub, row) in m.iter_mut().enumerate() {
            unpack_row(packet, lut, sub, y, row);
        }
        let z = &z[y];
        for k in 0..3 {
            let [m0, m1, m2] = [&m[3 * k], &m[3 * k + 1], &m[3 * k + 2]];
            let [c0, c1, c2] = [&cos[k][0][y], &cos[k][1][y], &cos[k][2][y]];
            let [s0, s1, s2] = [&sin[k][0][y], &sin[k][1][y], &sin[k][2][y]];
            let (a, b) = (&mut s.a[k][y], &mut s.b[k][y]);
            let amp = &mut amplitude[k];
            let ab = AB_MULTIPLIER_PER_FRQ[k];
            for x in 0..WIDTH {
                let valid = 0.0 < z[x];
                let saturated = m0[x] == SATURATED || m1[x] == SATURATED || m2[x] == SATURATED;
                let va = (c0[x] * m0[x] + c1[x] * m1[x] + c2[x] * m2[x]) * ab;
                let vb = (s0[x] * m0[x] + s1[x] * m1[x] + s2[x] * m2[x]) * ab;
                let va_amp = (va * va + vb * vb).sqrt() * AB_MULTIPLIER;
                let good = valid && !saturated;
                a[x] = pick(good, va, 0.0);
                b[x] = pick(good, vb, 0.0);
                amp[x] = pick(valid, pick(saturated, 65535.0, va_amp), 0.0);
            }
            if bilateral_on {
                let (ua, ub, n2) = (&mut s.unit_a[k][y], &mut s.unit_b[k][y], &mut s.norm2[k][y]);
                for x in 0..WIDTH {
                    let norm2 = a[x] * a[x] + b[x] * b[x];
                    let inv = 1.0 / norm2.sqrt();
                    let inv = pick(inv.is_nan(), f32::INFINITY, inv);
                    n2[x] = norm2;
                    ua[x] = a[x] * inv;
                    ub[x] = b[x] * inv;
                }
            }
        }
        let ir = out_row(ir, y);
        for x in 0..WIDTH {
            let mean = (amplitude[0][x] + amplitude[1][x] + amplitude[2][x]) * 0.333_333_3;
            ir[x] = cmin(mean * AB_OUTPUT_MULTIPLIER, 65535.0);
        }
    }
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
/// precomputed unit vectors; the exponential is [`exp`] (no libm call),
/// so the 8 neighbours of 8 pixels go at once. Cost: 8 exponentials and
/// ~100 flops per pixel per frequency, the bulk of the decoder.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
#[allow(clippy::too_many_arguments)]
fn bilateral(
    a: &Plane,
    b: &Plane,
    unit_a: &Plane,
    unit_b: &Plane,
    norm2: &Plane,
    filtered_a: &mut Plane,
    filtered_b: &mut Plane,
    edge_ok: &mut Plane,
    first: bool,
) {
    let base_threshold = (JOINT_BILATERAL_AB_THRESHOLD * JOINT_BILATERAL_AB_THRESHOLD)
        / (AB_MULTIPLIER * AB_MULTIPLIER);
    for y in 0..HEIGHT {
        let (fa, fb, ok) = (&mut filtered_a[y], &mut filtered_b[y], &mut edge_ok[y]);
        if y == 0 || y == HEIGHT - 1 {
            fa.copy_from_slice(&a[y]);
            fb.copy_from_slice(&b[y]);
            if first {
                ok.fill(1.0);
            }
            continue;
        }
        let rows = [y - 1, y, y + 1];
        let (ra, rb) = (rows.map(|r| &a[r]), rows.map(|r| &b[r]));
        let (rua, rub, rn) = (
            rows.map(|r| &unit_a[r]),
            rows.map(|r| &unit_b[r]),
            rows.map(|r| &norm2[r]),
        );
        for x in 1..WIDTH - 1 {
            let (ca, cb, cua, cub, cn) = (ra[1][x], rb[1][x], rua[1][x], rub[1][x], rn[1][x]);
            let weak = cn < base_threshold;
            let threshold = pick(weak, 0.0, base_threshold);
            let c = -1.442_695 * pick(weak, 0.0, JOINT_BILATERAL_EXP);
            let (mut w_acc, mut a_acc, mut b_acc, mut dist_acc) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
            for j in 0..9 {
                let (dy, dx) = (j / 3, x + j % 3 - 1);
                let g = GAUSSIAN_KERNEL[j];
                if j == 4 {
                    w_acc += g;
                    a_acc += g * ca;
                    b_acc += g * cb;
                    continue;
                }
                let dist = (-(rua[dy][dx] * cua + rub[dy][dx] * cub) + 1.0) * 0.5;
                let counted = rn[dy][dx] >= threshold;
                let w = pick(counted, g * exp(c * dist), 0.0);
                dist_acc += pick(counted, dist, 0.0);
                a_acc += w * ra[dy][dx];
                b_acc += w * rb[dy][dx];
                w_acc += w;
            }
            let has = 0.0 < w_acc;
            fa[x] = pick(has, a_acc / w_acc, 0.0);
            fb[x] = pick(has, b_acc / w_acc, 0.0);
            let pass = dist_acc < JOINT_BILATERAL_MAX_EDGE;
            ok[x] = pick(pass && (first || ok[x] == 1.0), 1.0, 0.0);
        }
        for x in [0, WIDTH - 1] {
            fa[x] = a[y][x];
            fb[x] = b[y][x];
            if first {
                ok[x] = 1.0;
            }
        }
    }
}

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
/// computed and selected, so 8 pixels go at once. Cost: 3 atan2, 1 log,
/// 1 exp, 4 floors and ~150 flops per pixel, some in f64 where
/// libfreenect2 computes in double.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
#[allow(clippy::too_many_arguments)]
fn unwrap(
    a: &[Plane; 3],
    b: &[Plane; 3],
    x_table: &Plane,
    z_table: &Plane,
    edge_ok: &Plane,
    raw: &mut Plane,
    raw_ok: &mut Plane,
    ir_sum: &mut Plane,
) {
    for y in 0..HEIGHT {
        let [a0, a1, a2] = [&a[0][y], &a[1][y], &a[2][y]];
        let [b0, b1, b2] = [&b[0][y], &b[1][y], &b[2][y]];
        let (xt, zt, ok) = (&x_table[y], &z_table[y], &edge_ok[y]);
        let (raw, raw_ok, ir_sum) = (&mut raw[y], &mut raw_ok[y], &mut ir_sum[y]);
        for x in 0..WIDTH {
            let (p0, i0) = phase_amplitude(a0[x], b0[x]);
            let (p1, i1) = phase_amplitude(a1[x], b1[x]);
            let (p2, i2) = phase_amplitude(a2[x], b2[x]);
            let sum = i0 + i1 + i2;
            let phase = unwrapped_phase(p0, p1, p2, i0, i1, i2, sum);
            let depth = depth_mm(phase, zt[x], xt[x]);
            raw[x] = depth;
            raw_ok[x] = pick(ok[x] == 1.0, depth, 0.0);
            ir_sum[x] = sum;
        }
    }
}

/// Phase in [0, 2π) and amplitude of a measurement.
#[inline(always)]
fn phase_amplitude(a: f32, b: f32) -> (f32, f32) {
    let p = atan2(b, a);
    // C++ adds M_PI * 2.0f in double.
    let p = pick(p < 0.0, (f64::from(p) + TWO_PI_F64) as f32, p);
    (p, (a * a + b * b).sqrt() * AB_MULTIPLIER)
}

/// `v / (2π) * scale` in double, as C++ evaluates `v / (2.0f * M_PI) * s`.
#[inline(always)]
fn cycles(v: f32, scale: f64) -> f32 {
    (f64::from(v) / TWO_PI_F64 * scale) as f32
}

/// libfreenect2's phase unwrapping (module docs of [`unwrap`]): the phase
/// in units of the 80 MHz wavelength … averaged, 0 when rejected.
#[inline(always)]
fn unwrapped_phase(p0: f32, p1: f32, p2: f32, i0: f32, i1: f32, i2: f32, sum: f32) -> f32 {
    let ir_min = cmin(cmin(i0, i1), i2);
    let ir_max = cmax(cmax(i0, i1), i2);
    let rejected = ir_min < INDIVIDUAL_AB_THRESHOLD || sum < AB_THRESHOLD;

    let t0 = cycles(p0, 3.0);
    let t1 = cycles(p1, 15.0);
    let t2 = cycles(p2, 2.0);
    let t5 = ((t1 - t0) * 0.333_333 + 0.5).floor() * 3.0 + t0;
    let mut t3 = -t2 + t5;
    let t4 = t3 * 2.0;
    let positive = t4 >= -t4;
    let f1 = pick(positive, 2.0, -2.0);
    let f2 = pick(positive, 0.5, -0.5);
    t3 *= f2;
    t3 = (t3 - t3.floor()) * f1;
    let c2 = 0.5 < t3.abs() && t3.abs() < 1.5;
    let mut t6 = pick(c2, t5 + 15.0, t5);
    let mut t7 = pick(c2, t1 + 15.0, t1);
    let mut t8 = (((-t2 + t6) * 0.5 + 0.5).floor() * 2.0 + t2) * 0.5;
    t6 *= 0.333_333;
    t7 *= 0.066_667;
    let t9 = t8 + t6 + t7;
    let mut t10 = t9 * 0.333_333;
    t6 = (f64::from(t6) * TWO_PI_F64) as f32;
    t7 = (f64::from(t7) * TWO_PI_F64) as f32;
    t8 = (f64::from(t8) * TWO_PI_F64) as f32;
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
    let ir_x = exp((ln(ir_x) * AB_CONFIDENCE_SLOPE * 0.301_03 + AB_CONFIDENCE_OFFSET) * 3.321_928);
    let ir_x = cmin(MAX_DEALIAS_CONFIDENCE, cmax(MIN_DEALIAS_CONFIDENCE, ir_x));
    let ir_x = ir_x * ir_x;
    let phase = t10 * pick(ir_x >= norm, 1.0, 0.0);
    pick(rejected, 0.0, phase)
}

/// Unwrapped phase → mm: z table times phase, with libfreenect2's
/// non-linear correction from the x table.
#[inline(always)]
fn depth_mm(phase: f32, z: f32, x: f32) -> f32 {
    // phase_offset is 0: `phase + 0` is `phase`.
    let depth_linear = z * phase;
    let max_depth = phase * UNAMBIGUOUS_DIST * 2.0;
    let fit = 0.0 < depth_linear && 0.0 < max_depth;
    let xm = (f64::from(x * 90.0) / (f64::from(max_depth * max_depth) * 8192.0)) as f32;
    let depth_fit = depth_linear / (-depth_linear * xm + 1.0);
    let depth_fit = pick(depth_fit < 0.0, 0.0, depth_fit);
    pick(fit, depth_fit, depth_linear)
}

/// Pass 4: the edge-aware filter and the depth range. A reading outside
/// [min, max] becomes 0; an inner pixel becomes 0 when the IR around it
/// varies (relative standard deviation ≥ 0.05) and its depth is far from
/// both the nearest and the farthest neighbour that passed the bilateral
/// test (a flying pixel between two surfaces), or when it failed that
/// test itself. Writes the output depth image (rows flipped, as
/// libfreenect2).
///
/// Why this way: one pass over rows, neighbours at fixed offsets, all
/// selects; libfreenect2's order of summation. Cost: ~60 flops and a
/// square root per pixel.
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
#[allow(clippy::too_many_arguments)]
fn edge_aware(
    raw: &Plane,
    raw_ok: &Plane,
    ir_sum: &Plane,
    edge_ok: &Plane,
    min_depth_mm: f32,
    max_depth_mm: f32,
    depth: &mut [f32],
) {
    for y in 0..HEIGHT {
        let out = out_row(depth, y);
        let r = &raw[y];
        if y == 0 || y == HEIGHT - 1 {
            for x in 0..WIDTH {
                let in_range = r[x] >= min_depth_mm && r[x] <= max_depth_mm;
                out[x] = pick(in_range, r[x], 0.0);
            }
            continue;
        }
        let rows = [y - 1, y, y + 1];
        let (ok_rows, sum_rows) = (rows.map(|i| &raw_ok[i]), rows.map(|i| &ir_sum[i]));
        let ok = &edge_ok[y];
        for x in 1..WIDTH - 1 {
            let d = r[x];
            let centre_sum = sum_rows[1][x];
            let (mut acc, mut sq) = (centre_sum, centre_sum * centre_sum);
            let (mut lo, mut hi) = (d, d);
            for j in 0..9 {
                if j == 4 {
                    continue;
                }
                let (dy, dx) = (j / 3, x + j % 3 - 1);
                let s = sum_rows[dy][dx];
                acc += s;
                sq += s * s;
                let o = ok_rows[dy][dx];
                let has = 0.0 < o;
                lo = pick(has, cmin(lo, o), lo);
                hi = pick(has, cmax(hi, o), hi);
            }
            let spread = (sq * 9.0 - acc * acc).sqrt() / 9.0;
            let spread = spread / cmax(acc / 9.0, EDGE_AB_AVG_MIN_VALUE);
            let to_lo = (d - lo).abs();
            let to_hi = (d - hi).abs();
            let avg = (to_lo + to_hi) * 0.5;
            let most = cmax(to_lo, to_hi);
            let flying = 0.0 < d
                && spread >= EDGE_AB_STD_DEV_THRESHOLD
                && EDGE_CLOSE_DELTA_THRESHOLD < to_lo
                && EDGE_FAR_DELTA_THRESHOLD < to_hi
                && EDGE_MAX_DELTA_THRESHOLD < most
                && EDGE_AVG_DELTA_THRESHOLD < avg;
            let in_range = d >= min_depth_mm && d <= max_depth_mm;
            out[x] = pick(in_range && !flying && ok[x] == 1.0, d, 0.0);
        }
        for x in [0, WIDTH - 1] {
            let in_range = r[x] >= min_depth_mm && r[x] <= max_depth_mm;
            out[x] = pick(in_range, r[x], 0.0);
        }
    }
}
