//! The sensor model: valid range, the incidence cut-off, depth noise,
//! dropouts and mixed pixels, and the counter-based hash every random
//! decision comes from.
//!
//! All randomness is a pure function of (stream key, frame index, pixel):
//! the stream key folds the seed and the camera together, the frame key
//! folds in the frame index (SplitMix64 mixing), and each pixel's bits are a
//! 32-bit hash (`lowbias32`) of the pixel index under that key. Nothing is advanced from
//! frame to frame, so any frame renders to the same bytes in any order.
//! `docs/SIMULATOR.md` gives the model and its parameters.

use std::f64::consts::FRAC_PI_2;

use serde::{Deserialize, Serialize};

/// Nearest reading the sensor gives, mm; nearer surfaces read 0.
pub const MIN_DEPTH_MM: u16 = 500;
/// Farthest reading the sensor gives, mm; farther surfaces read 0.
pub const MAX_DEPTH_MM: u16 = 8000;

/// What the simulated sensor does to the true depth of the surface a
/// pixel sees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorModel {
    /// Readings (after noise) below this are 0, mm.
    pub min_depth_mm: u16,
    /// Readings (after noise) above this are 0, mm.
    pub max_depth_mm: u16,
    /// A surface seen at a larger angle between the ray and its normal
    /// gives no reading (applies with and without noise: it is geometry).
    pub max_incidence_deg: f64,
    pub noise: NoiseModel,
}

impl SensorModel {
    /// Kinect v2: 0.5–8 m, no reading beyond 80° incidence, the
    /// [`KinectNoise::KINECT_V2`] noise.
    pub const KINECT_V2: SensorModel = SensorModel {
        min_depth_mm: MIN_DEPTH_MM,
        max_depth_mm: MAX_DEPTH_MM,
        max_incidence_deg: 80.0,
        noise: NoiseModel::Kinect(KinectNoise::KINECT_V2),
    };

    /// The same range and incidence cut-off, without noise, dropouts or
    /// mixed pixels: every reading is the true depth rounded to 1 mm.
    pub const EXACT: SensorModel = SensorModel {
        noise: NoiseModel::None,
        ..SensorModel::KINECT_V2
    };

    pub fn is_noisy(&self) -> bool {
        matches!(self.noise, NoiseModel::Kinect(_))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseModel {
    /// Exact geometry.
    None,
    Kinect(KinectNoise),
}

/// Parameters of the time-of-flight noise model (see `docs/SIMULATOR.md`).
///
/// Axial (camera-z) noise, Gaussian-like, with
/// `σ(z, θ) = base + quadratic · (z − 0.5 m)² + angle · z^1.5 · θ² / (π/2 − θ)²`
/// (z in m, σ in mm, θ the incidence angle), ×`dark_sigma_factor` on dark
/// surfaces.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KinectNoise {
    pub sigma_base_mm: f64,
    pub sigma_quadratic_mm_per_m2: f64,
    pub sigma_angle_mm: f64,
    /// Random dropout starts at this incidence angle …
    pub grazing_dropout_start_deg: f64,
    /// … and rises quadratically to this probability at the cut-off.
    pub grazing_dropout_max: f64,
    /// Probability that a pixel on a dark (IR-absorbing) surface reads 0.
    pub dark_dropout: f64,
    pub dark_sigma_factor: f64,
    /// Probability that a pixel at a depth edge reads a mixed depth.
    pub mixed_pixel_probability: f64,
    /// A depth step between neighbouring pixels of different surfaces
    /// larger than this is an edge.
    pub mixed_pixel_min_step_mm: f64,
}

impl KinectNoise {
    pub const KINECT_V2: KinectNoise = KinectNoise {
        sigma_base_mm: 1.2,
        sigma_quadratic_mm_per_m2: 0.3,
        sigma_angle_mm: 0.012,
        grazing_dropout_start_deg: 65.0,
        grazing_dropout_max: 0.6,
        dark_dropout: 0.2,
        dark_sigma_factor: 1.5,
        mixed_pixel_probability: 0.5,
        mixed_pixel_min_step_mm: 30.0,
    };

    /// Standard deviation of the depth reading of a bright surface at
    /// camera depth `z_mm` seen at `incidence_rad`, mm.
    pub fn sigma_mm(&self, z_mm: f64, incidence_rad: f64) -> f64 {
        let z_m = z_mm / 1000.0;
        let theta = incidence_rad.clamp(0.0, FRAC_PI_2 - 1e-3);
        let angle = theta * theta / ((FRAC_PI_2 - theta) * (FRAC_PI_2 - theta));
        self.sigma_base_mm
            + self.sigma_quadratic_mm_per_m2 * (z_m - 0.5) * (z_m - 0.5)
            + self.sigma_angle_mm * z_m.powf(1.5) * angle
    }

    /// Probability that a pixel gives no reading, for a surface inside the
    /// incidence cut-off `max_incidence_rad`.
    pub fn dropout(&self, incidence_rad: f64, max_incidence_rad: f64, dark: bool) -> f64 {
        let start = self.grazing_dropout_start_deg.to_radians();
        let grazing = if incidence_rad > start && max_incidence_rad > start {
            let s = ((incidence_rad - start) / (max_incidence_rad - start)).min(1.0);
            self.grazing_dropout_max * s * s
        } else {
            0.0
        };
        let dark = if dark { self.dark_dropout } else { 0.0 };
        // Independent causes.
        1.0 - (1.0 - grazing) * (1.0 - dark)
    }
}

/// Keep thresholds are out of this: a pixel reads when its 8-bit dropout
/// draw is below the threshold.
pub(crate) const KEEP_ALWAYS: u16 = 256;

/// Per-surface-hit noise parameters, computed where the hit is found
/// (static background once, moving parts per frame) so the per-pixel pass
/// is a multiply-add. Cheap: f32, and the terms depending on the incidence
/// angle come from a table over its cosine.
#[derive(Clone, Debug)]
pub(crate) struct Shading {
    cos_max_incidence: f32,
    noise: Option<ShadingNoise>,
}

#[derive(Clone, Debug)]
struct ShadingNoise {
    base_mm: f32,
    quadratic_mm_per_m2: f32,
    angle_mm: f32,
    dark_sigma_factor: f32,
    dark_keep: f32,
    /// Per cos(θ) step: θ²/(π/2 − θ)² and the keep probability of grazing
    /// dropout.
    angle_term: Vec<f32>,
    grazing_keep: Vec<f32>,
}

/// Steps of the cos(θ) tables: 1/4096 is under 0.1° at the 80° cut-off.
const COS_STEPS: usize = 4096;

impl Shading {
    pub fn new(sensor: &SensorModel) -> Shading {
        let max_incidence_rad = sensor.max_incidence_deg.to_radians();
        let noise = match sensor.noise {
            NoiseModel::None => None,
            NoiseModel::Kinect(k) => {
                let theta = |step: usize| (step as f64 / COS_STEPS as f64).acos();
                let angle_term = (0..=COS_STEPS)
                    .map(|s| {
                        let t = theta(s).min(FRAC_PI_2 - 1e-3);
                        (t * t / ((FRAC_PI_2 - t) * (FRAC_PI_2 - t))) as f32
                    })
                    .collect();
                let grazing_keep = (0..=COS_STEPS)
                    .map(|s| (1.0 - k.dropout(theta(s), max_incidence_rad, false)) as f32)
                    .collect();
                Some(ShadingNoise {
                    base_mm: k.sigma_base_mm as f32,
                    quadratic_mm_per_m2: k.sigma_quadratic_mm_per_m2 as f32,
                    angle_mm: k.sigma_angle_mm as f32,
                    dark_sigma_factor: k.dark_sigma_factor as f32,
                    dark_keep: (1.0 - k.dark_dropout) as f32,
                    angle_term,
                    grazing_keep,
                })
            }
        };
        Shading {
            cos_max_incidence: max_incidence_rad.cos() as f32,
            noise,
        }
    }

    /// σ (mm) and keep threshold (0..=256) of a hit at camera depth `z_mm`
    /// whose ray meets the surface normal at `cos_incidence`: the model of
    /// [`KinectNoise::sigma_mm`] and [`KinectNoise::dropout`].
    #[inline]
    pub fn shade(&self, z_mm: f32, cos_incidence: f32, dark: bool) -> (f32, u16) {
        if cos_incidence < self.cos_max_incidence {
            return (0.0, 0);
        }
        let Some(n) = &self.noise else {
            return (0.0, KEEP_ALWAYS);
        };
        let step = ((cos_incidence.min(1.0) * COS_STEPS as f32) + 0.5) as usize;
        let z_m = z_mm * 1e-3;
        let mut sigma = n.base_mm
            + n.quadratic_mm_per_m2 * (z_m - 0.5) * (z_m - 0.5)
            + n.angle_mm * z_m * z_m.sqrt() * n.angle_term[step];
        let mut keep = n.grazing_keep[step];
        if dark {
            sigma *= n.dark_sigma_factor;
            keep *= n.dark_keep;
        }
        let threshold = (keep * f32::from(KEEP_ALWAYS) + 0.5) as u16;
        (sigma, threshold.min(KEEP_ALWAYS))
    }
}

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;
/// Separates the mixed-pixel stream from the depth-noise stream.
const MIX_SALT: u64 = 0xA076_1D64_78BD_642F;

/// SplitMix64's output function: a bijective, well-mixing 64-bit hash.
#[inline]
pub(crate) fn mix64(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// The key of one seed and camera.
pub(crate) fn stream_key(seed: u64, camera_key: u64) -> u64 {
    mix64(mix64(seed) ^ camera_key.wrapping_mul(GOLDEN))
}

/// The key of one frame of a stream.
pub(crate) fn frame_key(stream_key: u64, frame_index: u64) -> u64 {
    mix64(stream_key ^ mix64(frame_index.wrapping_add(GOLDEN)))
}

/// A 32-bit integer hash with low bias (Chris Wellons' `lowbias32`): two
/// 32-bit multiplies, which vectorise, so the per-pixel pass runs in SIMD
/// lanes.
#[inline(always)]
fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^ (x >> 16)
}

/// Pixel `i`'s 32 random bits in the frame of `frame_key` (itself well
/// mixed): one hash round of the index keyed by the frame key.
#[inline(always)]
pub(crate) fn pixel_word(frame_key: u64, i: usize) -> u32 {
    hash32(i as u32 ^ frame_key as u32) ^ (frame_key >> 32) as u32
}

/// The noisy reading of every pixel (see [`noisy_reading`]). Compiled for
/// AVX2 and SSE4.1 too and chosen at run time; every version gives the same
/// bits (integer hashing, IEEE f32 add and multiply, no fused
/// multiply-add).
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
pub(crate) fn noisy_depth(
    frame_key: u64,
    (z_mm, sigma_mm, keep): (&[f32], &[f32], &[u16]),
    (min_mm, max_mm): (u32, u32),
    depth_mm: &mut [u16],
) {
    let pixels = depth_mm.iter_mut().zip(z_mm).zip(sigma_mm).zip(keep);
    for (i, (((d, &z), &sigma), &keep)) in pixels.enumerate() {
        *d = noisy_reading(z, sigma, keep, pixel_word(frame_key, i), min_mm, max_mm);
    }
}

/// Bits for the mixed-pixel decision of pixel `i`.
#[inline]
pub(crate) fn mix_bits(frame_key: u64, i: usize) -> u64 {
    mix64((frame_key ^ MIX_SALT).wrapping_add((i as u64).wrapping_add(1).wrapping_mul(GOLDEN)))
}

/// A unit normal deviate from a pixel word: the sum of three 8-bit uniforms
/// (Irwin–Hall, n = 3: mean 382.5, σ = 128.0 exactly), so tails end at ±3σ.
#[inline(always)]
pub(crate) fn gaussian(word: u32) -> f32 {
    let s = (word & 0xff) + ((word >> 8) & 0xff) + ((word >> 16) & 0xff);
    (s as f32 - 382.5) * (1.0 / 128.0)
}

/// The pixel word's 8-bit dropout draw, compared with a keep threshold.
#[inline(always)]
pub(crate) fn kept(word: u32, keep: u16) -> bool {
    (word >> 24) < u32::from(keep)
}

/// The noisy reading of a surface at `z_mm` with noise `sigma_mm` and keep
/// threshold `keep`, from the pixel's random word; 0 unless kept and inside
/// `min_mm..=max_mm`. Branch-free, so the per-pixel pass vectorises.
#[inline(always)]
pub(crate) fn noisy_reading(
    z_mm: f32,
    sigma_mm: f32,
    keep: u16,
    word: u32,
    min_mm: u32,
    max_mm: u32,
) -> u16 {
    let v = z_mm + sigma_mm * gaussian(word);
    // Adding 2²³ leaves the nearest integer (ties to even) in the mantissa:
    // an exact rounding in integer lanes, where `as` casts would not
    // vectorise. The clamp keeps it valid (infinite z becomes too far).
    let rounded = (v.clamp(0.0, 4_194_304.0) + 8_388_608.0)
        .to_bits()
        .wrapping_sub(0x4B00_0000);
    let ok = kept(word, keep) & (rounded >= min_mm) & (rounded <= max_mm);
    if ok { rounded as u16 } else { 0 }
}

/// The sensor's reading of depth `z_mm`: rounded to 1 mm (half up), 0
/// outside the range (`min_mm`, `max_mm` whole numbers).
#[inline]
pub(crate) fn reading(z_mm: f32, min_mm: f32, max_mm: f32) -> u16 {
    // Truncating z + 0.5 rounds a positive value like `f32::round`, which
    // is a libm call on baseline x86-64 and would dominate the frame.
    let r = z_mm + 0.5;
    if r >= min_mm && r < max_mm + 1.0 {
        r as u16
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_has_the_documented_shape() {
        let k = KinectNoise::KINECT_V2;
        let at = |z_m: f64| k.sigma_mm(z_m * 1000.0, 0.0);
        // Kinect v2: 1–2 mm at 1 m, several mm at 4 m, growing with distance.
        assert!((1.0..2.0).contains(&at(1.0)), "{}", at(1.0));
        assert!((3.5..6.0).contains(&at(4.0)), "{}", at(4.0));
        assert!(at(8.0) > at(4.0) && at(4.0) > at(2.0) && at(2.0) > at(1.0));
        // The angle term matters only toward grazing.
        assert!(k.sigma_mm(2000.0, 30f64.to_radians()) < at(2.0) * 1.05);
        assert!(k.sigma_mm(2000.0, 78f64.to_radians()) > at(2.0) * 1.5);
        let cut = 80f64.to_radians();
        assert_eq!(k.dropout(0.5, cut, false), 0.0);
        assert!((k.dropout(cut, cut, false) - 0.6).abs() < 1e-12);
        assert!((k.dropout(0.5, cut, true) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn the_deviate_is_unit_normal_like() {
        let key = frame_key(stream_key(1, 2), 3);
        let n = 200_000;
        let (mut sum, mut sum2, mut beyond_2) = (0.0f64, 0.0f64, 0);
        for i in 0..n {
            let g = f64::from(gaussian(pixel_word(key, i)));
            sum += g;
            sum2 += g * g;
            if g.abs() > 2.0 {
                beyond_2 += 1;
            }
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.02, "{var}");
        // A normal has 4.55 % beyond 2σ; Irwin–Hall n = 3 has 4.17 %.
        let frac = f64::from(beyond_2) / n as f64;
        assert!((0.03..0.05).contains(&frac), "{frac}");
    }

    #[test]
    fn reading_rounds_like_round_and_keeps_the_range() {
        for z in [
            499.49f32, 499.5, 500.0, 1234.49, 1234.5, 7999.9, 8000.49, 8000.5, -3.0,
        ] {
            let expected = if (500.0..=8000.0).contains(&z.round()) {
                z.round() as u16
            } else {
                0
            };
            assert_eq!(reading(z, 500.0, 8000.0), expected, "{z}");
        }
        assert_eq!(reading(f32::INFINITY, 500.0, 8000.0), 0);
        assert_eq!(reading(f32::NAN, 500.0, 8000.0), 0);
        // The noisy path with no noise: the same but for exact ties.
        let always = u32::MAX >> 8; // dropout draw 0, Gaussian bytes mid-scale
        for z in [
            499.4f32,
            499.6,
            500.0,
            1234.49,
            1234.51,
            7999.9,
            8000.49,
            8000.51,
            -3.0,
            f32::INFINITY,
        ] {
            assert_eq!(
                noisy_reading(z, 0.0, KEEP_ALWAYS, always, 500, 8000),
                reading(z, 500.0, 8000.0),
                "{z}"
            );
        }
        assert_eq!(
            noisy_reading(1000.0, 0.0, 0, always, 500, 8000),
            0,
            "dropped"
        );
    }

    #[test]
    fn draws_are_uncorrelated_between_neighbours_and_frames() {
        let stream = stream_key(2019, 7);
        let n = 100_000;
        let g = |frame: u64, i: usize| f64::from(gaussian(pixel_word(frame_key(stream, frame), i)));
        let correlation = |pairs: &dyn Fn(usize) -> (f64, f64)| {
            (0..n).map(pairs).map(|(a, b)| a * b).sum::<f64>() / n as f64
        };
        // Neighbours in a row, in a column (512 apart), and one pixel in
        // consecutive frames.
        for (name, r) in [
            ("row", correlation(&|i| (g(0, i), g(0, i + 1)))),
            ("column", correlation(&|i| (g(0, i), g(0, i + 512)))),
            ("frames", correlation(&|i| (g(0, i), g(1, i)))),
        ] {
            assert!(r.abs() < 0.015, "{name}: {r}");
        }
        // The dropout byte does not follow the Gaussian bytes.
        let dropout = |i: usize| f64::from(pixel_word(frame_key(stream, 0), i) >> 24) / 127.5 - 1.0;
        assert!(correlation(&|i| (g(0, i), dropout(i))).abs() < 0.015);
    }

    #[test]
    fn keys_separate_seeds_cameras_and_frames() {
        let a = frame_key(stream_key(1, 2), 3);
        for b in [
            frame_key(stream_key(2, 2), 3),
            frame_key(stream_key(1, 3), 3),
            frame_key(stream_key(1, 2), 4),
        ] {
            assert_ne!(a, b);
            assert_ne!(pixel_word(a, 0), pixel_word(b, 0));
        }
    }
}
