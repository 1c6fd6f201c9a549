//! Seeded synthetic device tables and raw depth packets, for tests and
//! benchmarks without a Kinect v2.
//!
//! The same generator is written in C++ in `harness/harness.cpp`, which
//! feeds its output to libfreenect2's CPU depth processor to make the
//! committed fixtures; both sides must build bit-identical inputs from a
//! seed, so every step below uses only integer arithmetic, IEEE double
//! arithmetic in a fixed order, and glibc's `cos`/`sqrt` (which Rust's
//! `f64::cos` calls too). Change both files together, then regenerate the
//! fixtures (`harness/make-fixtures.sh`).
//!
//! # The generator
//!
//! Random numbers: splitmix64 ([`SplitMix64`]); `uniform()` is the top 53
//! bits over 2⁵³, `below(n)` is `next() % n`.
//!
//! Tables ([`synthetic_tables`], one stream seeded with `seed`):
//! 1. P0 tables, in the device's order (as the P0 command response holds
//!    them), table t = 0, 1, 2, pixel i = 0..512·424:
//!    `BASE[t] + below(4096) − 2048` (wrapping u16), BASE = 0x2c9a, 0x08ec,
//!    0x42e8 (the values real tables have in their first row).
//! 2. x and z tables, pixel i (x = i mod 512, y = i div 512), in that
//!    order per pixel: `xu = (x + 0.5 − 257)/365.5 · (1 + 0.02·(uniform() −
//!    0.5))`, `yu = (y + 0.5 − 205)/365.5`, x table `8192·xu`, z table
//!    `(6250/3)/sqrt(xu² + yu² + 1)` (libfreenect2's own formulas for a
//!    camera with fx = fy = 365.5, c = (257, 205), the distortion replaced
//!    by noise), then `below(100) == 0` makes the z table 0 (an invalid
//!    pixel). Both rounded to f32.
//! 3. The lookup table: libfreenect2's companding curve (not random):
//!    codes 0..1023 rise by 1, 1, 2, 4, … 64 per step in blocks of 128,
//!    code 1024 + c is the negative of code c, code 1024 is 32767
//!    (saturated).
//!
//! Packet ([`synthetic_packet`], a stream seeded with `seed ^
//! 0x05EE_D0FD_E974_DA7A`): for each pixel in decoding order (row y from
//! 0, column x from 0; row y of a sub-image is stored at packed row `y +
//! 212` for y < 212, else `423 − y`), `kind = below(1000)`:
//! - `< 5`: zero, all nine codes 0;
//! - `< 30`: noise, nine `below(2048)` codes;
//! - otherwise a scene reading (with `kind < 10` saturated: one of its
//!   nine codes, `below(9)`, becomes 1024 after they are made): depth `d`
//!   from [`scene_depth_mm`] plus `2·(uniform() − 0.5)` mm; amplitude `A`
//!   from [`scene_amplitude`] times `1 + 0.01·(uniform() − 0.5)`, or `2 +
//!   10·uniform()` when `below(20) == 0` (too weak to unwrap); offset `B =
//!   100 + 200·uniform()`. The three frequencies see `s = d/9375` as 5s,
//!   s and 7.5s cycles (80, 16 and 120 MHz), phase `φ = 2π·frac(cycles)`;
//!   measurement j of frequency k is `B + A·cos(p0 + θⱼ + φ)` with `p0 =
//!   −P0ₖ(x, y)·0.000031·π` (P0 read from the vertically flipped table, as
//!   the processor reads it) and θ = 0, 2.094395, 4.18879 (f32 values
//!   widened), rounded half up, then coded as the nearest lookup-table
//!   value (lower code on a tie).
//! - Sub-image 9 (not used for depth) gets `below(2048)` per pixel after
//!   the other nine.
//!
//! Codes are packed 11 bits each, LSB first, the 512 of a packed row in
//! the order columns 0, 4, 8, …, 508, 1, 5, … (column x at position
//! `x/4 + 128·(x mod 4)`).

use crate::{
    HEIGHT, LUT_SIZE, P0_TABLE_OFFSETS, P0_TABLES_BYTES, PACKET_BYTES, PIXELS, SUB_IMAGE_BYTES,
    WIDTH,
};

/// splitmix64 (Steele, Lea, Flood 2014): tiny, fast, and the same in C++.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A stream seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1), 53 bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in 0..n (with the modulo's tiny bias, as in C++).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }
}

/// The device tables as libfreenect2's `DumpPacketPipeline` hands them out.
#[derive(Debug, Clone)]
pub struct RawTables {
    /// The P0 tables command response (`getDepthP0Tables`).
    pub p0_response: Vec<u8>,
    /// `getDepthXTable`, 512·424 values.
    pub x_table: Vec<f32>,
    /// `getDepthZTable`, 512·424 values.
    pub z_table: Vec<f32>,
    /// `getDepthLookupTable`, 2048 values.
    pub lut: Vec<i16>,
}

/// Seed of the packet stream, apart from the tables' stream.
const PACKET_SEED_MIX: u64 = 0x05EE_D0FD_E974_DA7A;

/// Where the three P0 tables start in the command response, their first
/// row values.
const P0_BASE: [u16; 3] = [0x2c9a, 0x08ec, 0x42e8];

/// Phase offsets of the three measurements of a frequency (libfreenect2's
/// `phase_in_rad`, f32).
const THETA: [f32; 3] = [0.0, 2.094395, 4.18879];

/// libfreenect2's 11-bit → i16 companding curve.
pub fn lookup_table() -> Vec<i16> {
    let mut lut = vec![0i16; LUT_SIZE];
    let mut y: i16 = 0;
    for x in 0..1024usize {
        let inc = 1i16 << (x / 128 - usize::from(x >= 128));
        lut[x] = y;
        lut[1024 + x] = -y;
        y += inc;
    }
    lut[1024] = 32767;
    lut
}

/// Tables of a synthetic camera from `seed` (module docs, "Tables").
pub fn synthetic_tables(seed: u64) -> RawTables {
    let mut rng = SplitMix64::new(seed);
    let mut p0_response = vec![0u8; P0_TABLES_BYTES];
    for (t, &offset) in P0_TABLE_OFFSETS.iter().enumerate() {
        for i in 0..PIXELS {
            let v = P0_BASE[t].wrapping_add((rng.below(4096) as u16).wrapping_sub(2048));
            p0_response[offset + 2 * i..offset + 2 * i + 2].copy_from_slice(&v.to_le_bytes());
        }
    }
    let mut x_table = vec![0f32; PIXELS];
    let mut z_table = vec![0f32; PIXELS];
    for i in 0..PIXELS {
        let (x, y) = ((i % WIDTH) as f64, (i / WIDTH) as f64);
        let xu = (x + 0.5 - 257.0) / 365.5 * (1.0 + 0.02 * (rng.uniform() - 0.5));
        let yu = (y + 0.5 - 205.0) / 365.5;
        x_table[i] = (8192.0 * xu) as f32;
        z_table[i] = ((6250.0 / 3.0) / (xu * xu + yu * yu + 1.0).sqrt()) as f32;
        if rng.below(100) == 0 {
            z_table[i] = 0.0;
        }
    }
    RawTables {
        p0_response,
        x_table,
        z_table,
        lut: lookup_table(),
    }
}

/// The scene the synthetic packets show, depth in mm at decoding pixel
/// (x, y), along the ray (the z table makes it the distance along the
/// optical axis): a slope from 1 m (top) to 7.9 m (bottom), a band across
/// the 0.5 m near limit (x < 32, 0.3 to 0.8 m), one from 7 to 11 m across
/// the 8 m far limit (x ≥ 448), and two boxes in front (1.5 m and 3 m),
/// whose edges the edge-aware filter sees.
pub fn scene_depth_mm(x: usize, y: usize) -> f64 {
    let (xf, yf) = (x as f64, y as f64);
    if x < 32 {
        300.0 + 500.0 * yf / 424.0
    } else if x >= 448 {
        7000.0 + 4000.0 * yf / 424.0
    } else if (100..180).contains(&x) && (150..260).contains(&y) {
        1500.0
    } else if (260..360).contains(&x) && (60..140).contains(&y) {
        3000.0 + xf
    } else {
        1000.0 + 6900.0 * yf / 424.0
    }
}

/// The scene's amplitude at decoding pixel (x, y): brighter to the right,
/// one box bright and one dark, so the IR changes at their edges.
pub fn scene_amplitude(x: usize, y: usize) -> f64 {
    if (100..180).contains(&x) && (150..260).contains(&y) {
        1200.0
    } else if (260..360).contains(&x) && (60..140).contains(&y) {
        250.0
    } else {
        400.0 + 600.0 * x as f64 / 512.0
    }
}

/// The code whose lookup-table value is nearest `v` (the lower code on a
/// tie), never the saturation code 1024.
fn encode(lut: &[i16], v: i64) -> u16 {
    // Codes 0..1023 hold 0, 1, 2, … rising; 1025..2047 their negatives.
    let target = v.unsigned_abs().min(32766) as i64;
    let positive = &lut[..1024];
    let mut lo = 0usize;
    let mut hi = 1024usize;
    while lo < hi {
        let mid = (lo + hi) / 2;
        if i64::from(positive[mid]) < target {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    let mut code = lo.min(1023);
    if code > 0
        && (target - i64::from(positive[code - 1])) <= (i64::from(positive[code]) - target).abs()
    {
        code -= 1;
    }
    if v < 0 && code > 0 {
        (1024 + code) as u16
    } else {
        code as u16
    }
}

/// A raw depth packet of the scene for the camera of `tables`, from
/// `seed` (module docs, "Packet").
pub fn synthetic_packet(tables: &RawTables, seed: u64) -> Vec<u8> {
    synthetic_packet_of(tables, seed, scene_depth_mm, scene_amplitude)
}

/// A raw depth packet as [`synthetic_packet`] makes it, of another scene:
/// depth in mm and amplitude at decoding pixel (x, y) from `depth_mm`
/// and `amplitude` (the C++ harness knows only the default scene).
pub fn synthetic_packet_of(
    tables: &RawTables,
    seed: u64,
    depth_mm: impl Fn(usize, usize) -> f64,
    amplitude: impl Fn(usize, usize) -> f64,
) -> Vec<u8> {
    let (scene_depth_mm, scene_amplitude) = (depth_mm, amplitude);
    let mut rng = SplitMix64::new(seed ^ PACKET_SEED_MIX);
    let lut = &tables.lut;
    let mut packet = vec![0u8; PACKET_BYTES];
    let mut codes = [0u16; 10];
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            let kind = rng.below(1000);
            if kind < 5 {
                codes[..9].fill(0);
            } else if kind < 30 {
                for c in &mut codes[..9] {
                    *c = rng.below(2048) as u16;
                }
            } else {
                let d = scene_depth_mm(x, y) + 2.0 * (rng.uniform() - 0.5);
                let amplitude = if rng.below(20) == 0 {
                    2.0 + 10.0 * rng.uniform()
                } else {
                    scene_amplitude(x, y) * (1.0 + 0.01 * (rng.uniform() - 0.5))
                };
                let offset = 100.0 + 200.0 * rng.uniform();
                let s = d / 9375.0;
                let flipped = (HEIGHT - 1 - y) * WIDTH + x;
                for (k, cycles) in [5.0 * s, s, 7.5 * s].into_iter().enumerate() {
                    let phase = 2.0 * std::f64::consts::PI * (cycles - cycles.floor());
                    let at = P0_TABLE_OFFSETS[k] + 2 * flipped;
                    let p0_raw =
                        u16::from_le_bytes([tables.p0_response[at], tables.p0_response[at + 1]]);
                    let p0 = -f64::from(p0_raw) * 0.000031 * std::f64::consts::PI;
                    for j in 0..3 {
                        let m = offset + amplitude * (p0 + f64::from(THETA[j]) + phase).cos();
                        codes[3 * k + j] = encode(lut, (m + 0.5).floor() as i64);
                    }
                }
                if kind < 10 {
                    codes[rng.below(9) as usize] = 1024;
                }
            }
            codes[9] = rng.below(2048) as u16;
            let row = if y < HEIGHT / 2 {
                y + 212
            } else {
                HEIGHT - 1 - y
            };
            let position = x / 4 + 128 * (x % 4);
            for (sub, &code) in codes.iter().enumerate() {
                let bit = (sub * SUB_IMAGE_BYTES + row * 704) * 8 + 11 * position;
                let word = u32::from(code) << (bit % 8);
                let bytes = (bit % 8 + 11).div_ceil(8);
                for (b, byte) in packet[bit / 8..bit / 8 + bytes].iter_mut().enumerate() {
                    *byte |= (word >> (8 * b)) as u8;
                }
            }
        }
    }
    packet
}

/// Kinect v2 camera parameters as one device reported them
/// (`getIrCameraParams`, `getColorCameraParams`), the base that
/// [`synthetic_camera_params`] perturbs: IR fx, fy, cx, cy, k1, k2, k3, p1,
/// p2.
const IR_BASE: [f64; 9] = [
    365.456, 365.456, 254.878, 205.395, 0.0905474, -0.26819, 0.0950862, 0.0, 0.0,
];

/// Colour fx, fy, cx, cy, shift_d, shift_m, then mx_x3y0 … mx_x0y0 and
/// my_x3y0 … my_x0y0 in the struct's order.
const COLOUR_BASE: [f64; 26] = [
    1081.37,
    1081.37,
    959.5,
    539.5,
    863.0,
    52.0, //
    0.000449294,
    1.91656e-05,
    4.82909e-05,
    0.000353673,
    -2.44043e-05,
    -1.19426e-05,
    0.000988431,
    0.642474,
    0.00500649,
    0.142021, //
    4.42793e-06,
    0.000724863,
    0.000398557,
    4.90383e-05,
    0.000136024,
    0.00107291,
    -1.75543e-05,
    -0.00500407,
    0.644175,
    0.0166977,
];

/// Seed of the registration inputs' stream, apart from the depth ones.
const REGISTRATION_SEED_MIX: u64 = 0x7E61_57E5_C01D_0B1E;

/// Camera parameters from `seed`: each of `IR_BASE` then
/// `COLOUR_BASE`, in order, times `1 + 0.02·(uniform() − 0.5)` (f64,
/// then rounded to f32), from a stream seeded with `seed ^
/// 0x7E6157E5C01D0B1E`; p1 and p2 (0 in the base) become
/// `0.002·(uniform() − 0.5)` so the tangential terms are exercised.
pub fn synthetic_camera_params(
    seed: u64,
) -> (
    crate::registration::IrCameraParams,
    crate::registration::ColourCameraParams,
) {
    let mut rng = SplitMix64::new(seed ^ REGISTRATION_SEED_MIX);
    let mut next = |base: f64| {
        if base == 0.0 {
            (0.002 * (rng.uniform() - 0.5)) as f32
        } else {
            (base * (1.0 + 0.02 * (rng.uniform() - 0.5))) as f32
        }
    };
    let i: Vec<f32> = IR_BASE.iter().map(|&b| next(b)).collect();
    let c: Vec<f32> = COLOUR_BASE.iter().map(|&b| next(b)).collect();
    let ir = crate::registration::IrCameraParams {
        fx: i[0],
        fy: i[1],
        cx: i[2],
        cy: i[3],
        k1: i[4],
        k2: i[5],
        k3: i[6],
        p1: i[7],
        p2: i[8],
    };
    let colour = crate::registration::ColourCameraParams {
        fx: c[0],
        fy: c[1],
        cx: c[2],
        cy: c[3],
        shift_d: c[4],
        shift_m: c[5],
        mx_x3y0: c[6],
        mx_x0y3: c[7],
        mx_x2y1: c[8],
        mx_x1y2: c[9],
        mx_x2y0: c[10],
        mx_x0y2: c[11],
        mx_x1y1: c[12],
        mx_x1y0: c[13],
        mx_x0y1: c[14],
        mx_x0y0: c[15],
        my_x3y0: c[16],
        my_x0y3: c[17],
        my_x2y1: c[18],
        my_x1y2: c[19],
        my_x2y0: c[20],
        my_x0y2: c[21],
        my_x1y1: c[22],
        my_x1y0: c[23],
        my_x0y1: c[24],
        my_x0y0: c[25],
    };
    (ir, colour)
}

/// A depth image (mm, 512 × 424 row-major, the depth decoder's output
/// orientation) from `seed`, made to exercise registration: a wall
/// sloping from 1.2 m (left) to 6 m (right), a box at 0.6 m (x 150..230,
/// y 120..300) and one at 2 m (x 330..400, y 60..200) whose parallax
/// hides the wall behind them from the colour camera, plus per pixel (a
/// stream seeded with `seed ^ 0x7E6157E5C01D0B1E ^ 1`, one `below(1000)`
/// then one `uniform()` per pixel in order): 0 (no reading) when
/// `below(1000) < 30`, else the scene's depth plus `20·(uniform() −
/// 0.5)` mm, rounded down to a quarter mm (so the fixtures compress).
pub fn synthetic_depth_mm(seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed ^ REGISTRATION_SEED_MIX ^ 1);
    let mut depth = vec![0f32; PIXELS];
    for (i, d) in depth.iter_mut().enumerate() {
        let (x, y) = (i % WIDTH, i / WIDTH);
        let kind = rng.below(1000);
        let noise = 20.0 * (rng.uniform() - 0.5);
        let scene = if (150..230).contains(&x) && (120..300).contains(&y) {
            600.0
        } else if (330..400).contains(&x) && (60..200).contains(&y) {
            2000.0
        } else {
            1200.0 + 4800.0 * x as f64 / 512.0
        };
        *d = if kind < 30 {
            0.0
        } else {
            (((scene + noise) * 4.0).floor() / 4.0) as f32
        };
    }
    depth
}

/// A 1920 × 1080 BGRX colour image from `seed` in which every pixel has
/// its own colour, so a registered colour names the colour pixel it came
/// from: `B = (x mod 256) ^ k0`, `G = (y mod 256) ^ k1`, `R = (x div 256
/// + 8·(y div 256)) ^ k2`, X = 255, with k0, k1, k2 the low three bytes
/// of `seed ^ 0x7E6157E5C01D0B1E`'s first splitmix64 value.
pub fn synthetic_colour_bgrx(seed: u64) -> Vec<[u8; 4]> {
    let k = SplitMix64::new(seed ^ REGISTRATION_SEED_MIX).next_u64();
    let (k0, k1, k2) = (k as u8, (k >> 8) as u8, (k >> 16) as u8);
    let (w, h) = (crate::colour::COLOUR_WIDTH, crate::colour::COLOUR_HEIGHT);
    (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            [
                (x % 256) as u8 ^ k0,
                (y % 256) as u8 ^ k1,
                (x / 256 + 8 * (y / 256)) as u8 ^ k2,
                255,
            ]
        })
        .collect()
}
