//! The static background of one camera: what each pixel sees when the
//! field is empty (goals, walls, field furniture), learned from frames of
//! the empty field, and the rule that drops a point when it is that
//! background within its noise.
//!
//! Why: a third of a match's points above the floor are goals and
//! furniture that never move; they are sent 30 times a second and every
//! client must find and drop them again.
//!
//! The model is per pixel of the transform's organized cloud: the range
//! from the camera beyond which a point is background, the nearest
//! reading the pixel gave in the learning frames less 10 mm. A point of
//! pixel `i` at that range or further is background; anything in front of
//! it (a robot standing still before a goal) is kept. The nearest reading,
//! not the mean, because a pixel on a goal's edge sees the goal in some
//! frames and the floor far behind it in others: its background starts at
//! the goal. A pixel that had a reading in fewer than 80 % of the frames,
//! or whose background is the floor (mean height below 10 mm: the crop
//! drops the floor, and as background it would take the soles of robots
//! and the bottom of the ball, within its noise) has none.
//!
//! The file records the calibration it was learned with (intrinsics and
//! pose): ranges are from the calibrated camera position, and the points
//! are field points, so a background is only valid for the calibration
//! that made them ([`Background::check_calibration`]). Its format
//! ([`Background::to_bytes`]) is little-endian: the ASCII magic
//! `PCSBKGD1`; u16 width and height; u32 frames learned; f64 fx, fy, cx,
//! cy; f64 × 9 rotation (row-major) and f64 × 3 translation (mm) of
//! field_from_camera; then per pixel (row-major) a u16 range in mm (0: no
//! background); then the CRC-32 (IEEE) of everything before it.
//!
//! What it is not: no moving-object tracking; an object that stood still
//! through the learning frames is background.

use pcs_frame::FieldCloud;
use pcs_geometry::{CameraPose, Intrinsics};

const MAGIC: &[u8; 8] = b"PCSBKGD1";
const HEADER_LEN: usize = 8 + 2 + 2 + 4 + 8 * 4 + 8 * 12;
const PIXEL_LEN: usize = 2;
/// Readings in at least this share of the learning frames, or no background.
const MIN_SEEN: f64 = 0.8;
/// Pixels whose background is lower than this have none (the floor).
const MIN_HEIGHT_MM: f64 = 10.0;
/// The background starts this much nearer than the nearest reading.
const MARGIN_MM: f64 = 10.0;

/// One camera's learned background.
#[derive(Clone, Debug, PartialEq)]
pub struct Background {
    pub width: u16,
    pub height: u16,
    pub frames: u32,
    pub intrinsics: Intrinsics,
    pub pose: CameraPose,
    /// Per pixel, the range from the camera (mm) at and beyond which a
    /// point is background; 0 = no background.
    pub range_mm: Vec<u16>,
    /// The camera's position, from `pose`.
    camera_mm: [f32; 3],
}

/// Why a background file cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BackgroundError {
    #[error("not a pcs background file (no PCSBKGD1 magic)")]
    BadMagic,
    #[error("{len} bytes: too short for the {HEADER_LEN}-byte header")]
    TooShort { len: usize },
    #[error("{width}×{height} pixels: not a camera image of at most 640×480")]
    BadSize { width: u16, height: u16 },
    #[error("{len} bytes, but a {width}×{height} background is {expected}")]
    LengthMismatch {
        len: usize,
        width: u16,
        height: u16,
        expected: usize,
    },
    #[error(
        "checksum mismatch (stored {stored:08x}, computed {computed:08x}): the file is damaged"
    )]
    Checksum { stored: u32, computed: u32 },
    #[error("{what} = {value} is not a finite number")]
    NotFinite { what: &'static str, value: f64 },
    #[error(
        "learned with another calibration ({what}); re-learn it: `pcs background --camera ID --calibration CAL --out FILE` on the empty field"
    )]
    OtherCalibration { what: String },
}

impl Background {
    /// Pixels.
    pub fn pixels(&self) -> usize {
        usize::from(self.width) * usize::from(self.height)
    }

    /// Whether the point `(x, y, z_half)` seen at pixel `i` is background.
    #[inline]
    pub fn is_background(&self, i: usize, x_mm: i16, y_mm: i16, z_half_mm: i16) -> bool {
        let r = f32::from(self.range_mm[i]);
        if r == 0.0 {
            return false;
        }
        let [cx, cy, cz] = self.camera_mm;
        let dx = f32::from(x_mm) - cx;
        let dy = f32::from(y_mm) - cy;
        let dz = 0.5 * f32::from(z_half_mm) - cz;
        dx * dx + dy * dy + dz * dz >= r * r
    }

    fn new(
        width: u16,
        height: u16,
        frames: u32,
        intrinsics: Intrinsics,
        pose: CameraPose,
        range_mm: Vec<u16>,
    ) -> Background {
        let c = pose.field_from_camera.translation.vector;
        Background {
            width,
            height,
            frames,
            intrinsics,
            pose,
            range_mm,
            camera_mm: [c.x as f32, c.y as f32, c.z as f32],
        }
    }

    /// Keeps, in place and in order, the points of `cloud` whose pixel
    /// (`pixels[k]` for point `k`) does not see them as background;
    /// returns how many are kept, their pixels first in `pixels`.
    ///
    /// # Panics
    /// If `pixels` is shorter than `cloud.len`, or a pixel is beyond the
    /// background's image.
    pub fn drop_background(&self, pixels: &mut [u32], cloud: &mut FieldCloud) -> usize {
        crate::retain(cloud, pixels, |i, [x, y, z]| {
            !self.is_background(i, x, y, z)
        })
    }

    /// An error when `intrinsics` and `pose` (a camera's calibration) are
    /// not the ones this background was learned with: other intrinsics, or
    /// the camera more than 5 mm or 0.1° away.
    pub fn check_calibration(
        &self,
        intrinsics: &Intrinsics,
        pose: &CameraPose,
    ) -> Result<(), BackgroundError> {
        let other = |what: String| Err(BackgroundError::OtherCalibration { what });
        let (a, b) = (&self.intrinsics, intrinsics);
        if (a.width, a.height) != (b.width, b.height) {
            return other(format!(
                "image {}×{} here, {}×{} in the calibration",
                a.width, a.height, b.width, b.height
            ));
        }
        for (name, x, y) in [
            ("fx", a.fx, b.fx),
            ("fy", a.fy, b.fy),
            ("cx", a.cx, b.cx),
            ("cy", a.cy, b.cy),
        ] {
            if (x - y).abs() > 1e-3 {
                return other(format!("{name} {x} here, {y} in the calibration"));
            }
        }
        let moved_mm = (self.pose.field_from_camera.translation.vector
            - pose.field_from_camera.translation.vector)
            .norm();
        let turned_deg = self
            .pose
            .field_from_camera
            .rotation
            .angle_to(&pose.field_from_camera.rotation)
            .to_degrees();
        if moved_mm > 5.0 || turned_deg > 0.1 {
            return other(format!(
                "the calibration's camera is {moved_mm:.1} mm and {turned_deg:.2}° from this one's"
            ));
        }
        Ok(())
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER_LEN + PIXEL_LEN * self.pixels() + 4);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&self.width.to_le_bytes());
        b.extend_from_slice(&self.height.to_le_bytes());
        b.extend_from_slice(&self.frames.to_le_bytes());
        let i = &self.intrinsics;
        for v in [i.fx, i.fy, i.cx, i.cy] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let r = self.pose.field_from_camera.rotation.to_rotation_matrix();
        for row in 0..3 {
            for col in 0..3 {
                b.extend_from_slice(&r[(row, col)].to_le_bytes());
            }
        }
        for v in self.pose.field_from_camera.translation.vector.iter() {
            b.extend_from_slice(&v.to_le_bytes());
        }
        for r in &self.range_mm {
            b.extend_from_slice(&r.to_le_bytes());
        }
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        b
    }

    /// Reads [`Background::to_bytes`]'s format, checking every part.
    pub fn from_bytes(bytes: &[u8]) -> Result<Background, BackgroundError> {
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(BackgroundError::BadMagic);
        }
        if bytes.len() < HEADER_LEN {
            return Err(BackgroundError::TooShort { len: bytes.len() });
        }
        let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]);
        let f64_at = |o: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[o..o + 8]);
            f64::from_le_bytes(a)
        };
        let (width, height) = (u16_at(8), u16_at(10));
        let pixels = usize::from(width) * usize::from(height);
        if pixels == 0
            || usize::from(width) > pcs_frame::MAX_WIDTH
            || usize::from(height) > pcs_frame::MAX_HEIGHT
        {
            return Err(BackgroundError::BadSize { width, height });
        }
        let expected = HEADER_LEN + PIXEL_LEN * pixels + 4;
        if bytes.len() != expected {
            return Err(BackgroundError::LengthMismatch {
                len: bytes.len(),
                width,
                height,
                expected,
            });
        }
        let body = &bytes[..expected - 4];
        let stored = u32::from_le_bytes([
            bytes[expected - 4],
            bytes[expected - 3],
            bytes[expected - 2],
            bytes[expected - 1],
        ]);
        let computed = crc32fast::hash(body);
        if stored != computed {
            return Err(BackgroundError::Checksum { stored, computed });
        }
        let frames = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]);
        let mut numbers = [0f64; 16];
        for (k, n) in numbers.iter_mut().enumerate() {
            *n = f64_at(16 + 8 * k);
            if !n.is_finite() {
                return Err(BackgroundError::NotFinite {
                    what: "a calibration number",
                    value: *n,
                });
            }
        }
        let intrinsics = Intrinsics {
            width: u32::from(width),
            height: u32::from(height),
            fx: numbers[0],
            fy: numbers[1],
            cx: numbers[2],
            cy: numbers[3],
        };
        let r = nalgebra::Matrix3::from_row_slice(&numbers[4..13]);
        let rotation = nalgebra::UnitQuaternion::from_matrix(&r);
        let translation = nalgebra::Translation3::new(numbers[13], numbers[14], numbers[15]);
        let pose = CameraPose {
            field_from_camera: nalgebra::Isometry3::from_parts(translation, rotation),
        };
        let range_mm = bytes[HEADER_LEN..expected - 4]
            .chunks_exact(PIXEL_LEN)
            .map(|p| u16::from_le_bytes([p[0], p[1]]))
            .collect();
        Ok(Background::new(
            width, height, frames, intrinsics, pose, range_mm,
        ))
    }
}

/// Accumulates organized clouds of the empty field into a [`Background`].
#[derive(Debug)]
pub struct BackgroundLearner {
    intrinsics: Intrinsics,
    pose: CameraPose,
    frames: u32,
    seen: Vec<u32>,
    /// Per pixel the nearest range (mm) and the sum of heights (mm).
    nearest_mm: Vec<f32>,
    height_sum_mm: Vec<f64>,
}

impl BackgroundLearner {
    /// For clouds made with this calibration (the transform stage's).
    pub fn new(intrinsics: Intrinsics, pose: CameraPose) -> BackgroundLearner {
        let n = intrinsics.pixels();
        BackgroundLearner {
            intrinsics,
            pose,
            frames: 0,
            seen: vec![0; n],
            nearest_mm: vec![f32::INFINITY; n],
            height_sum_mm: vec![0.0; n],
        }
    }

    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Adds one organized cloud of this image size (every pixel a point,
    /// missing where there was no reading).
    ///
    /// # Panics
    /// If the cloud has fewer points than the image has pixels.
    pub fn add(&mut self, cloud: &FieldCloud) {
        let n = self.seen.len();
        assert!(cloud.len() >= n, "an organized cloud of {n} pixels");
        self.frames += 1;
        let c = self.pose.field_from_camera.translation.vector.cast::<f32>();
        for i in 0..n {
            if cloud.x_mm[i] == FieldCloud::MISSING {
                continue;
            }
            let z_mm = 0.5 * f32::from(cloud.z_half_mm[i]);
            let d = [
                f32::from(cloud.x_mm[i]) - c.x,
                f32::from(cloud.y_mm[i]) - c.y,
                z_mm - c.z,
            ];
            let range = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            self.seen[i] += 1;
            self.nearest_mm[i] = self.nearest_mm[i].min(range);
            self.height_sum_mm[i] += f64::from(z_mm);
        }
    }

    /// The background so far.
    pub fn background(&self) -> Background {
        let range_mm = (0..self.seen.len())
            .map(|i| {
                let seen = f64::from(self.seen[i]);
                let floor = self.height_sum_mm[i] / seen.max(1.0) < MIN_HEIGHT_MM;
                if self.frames == 0 || seen < MIN_SEEN * f64::from(self.frames) || floor {
                    return 0;
                }
                (f64::from(self.nearest_mm[i]) - MARGIN_MM).clamp(1.0, f64::from(u16::MAX)) as u16
            })
            .collect();
        let (w, h) = (self.intrinsics.width as u16, self.intrinsics.height as u16);
        Background::new(w, h, self.frames, self.intrinsics, self.pose, range_mm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud_of(points: &[(i16, i16, i16)]) -> Box<FieldCloud> {
        let mut c = FieldCloud::boxed_zeroed();
        for (i, &(x, y, z)) in points.iter().enumerate() {
            c.x_mm[i] = x;
            c.y_mm[i] = y;
            c.z_half_mm[i] = z;
            c.rgb555[i] = i as u16;
        }
        c.len = points.len() as u32;
        c
    }

    /// A 2 × 2 image from a camera 500 mm above the field origin looking
    /// along x: a goal post 2 m away at pixel 0 (noisy by ±4 mm), pixel 1
    /// a goal's edge (the post, or the floor 3 m away), pixel 2 seen in
    /// one frame of five, pixel 3 the floor.
    fn learned() -> Background {
        let mut learner = BackgroundLearner::new(tiny(), pose());
        let m = FieldCloud::MISSING;
        for k in 0..5i16 {
            let wobble = if k % 2 == 0 { 4 } else { -4 };
            let p1 = if k < 2 {
                (2000, 0, 1000)
            } else {
                (3000, 0, 160)
            };
            let p2 = if k == 0 { (0, 1000, 1200) } else { (m, m, m) };
            learner.add(&cloud_of(&[
                (2000 + wobble, 0, 1000),
                p1,
                p2,
                (2000, 1000, 0),
            ]));
        }
        learner.background()
    }

    fn pose() -> CameraPose {
        CameraPose::looking_at(
            nalgebra::Point3::new(0.0, 0.0, 500.0),
            nalgebra::Point3::new(1.0, 0.0, 500.0),
        )
    }

    fn tiny() -> Intrinsics {
        Intrinsics {
            width: 2,
            height: 2,
            ..Intrinsics::KINECT_V2
        }
    }

    #[test]
    fn the_background_starts_at_the_nearest_reading() {
        let bg = learned();
        assert_eq!(bg.frames, 5);
        // The post's nearest reading (1996 mm) less 10 mm.
        assert_eq!(bg.range_mm[0], 1986);
        // The edge: the post, not the floor behind it.
        assert_eq!(bg.range_mm[1], 1990);
        // Seen in 1 of 5 frames; the floor: none.
        assert_eq!(bg.range_mm[2], 0);
        assert_eq!(bg.range_mm[3], 0);
    }

    #[test]
    fn the_background_is_dropped_and_what_stands_in_front_of_it_kept() {
        let bg = learned();
        // Pixel 0: the post again, a robot 150 mm in front of it, and
        // something behind it; pixel 2: whatever is there (no background).
        let mut cloud = cloud_of(&[
            (2004, 0, 1000),
            (1850, 0, 1000),
            (2600, 0, 1000),
            (0, 1000, 1200),
        ]);
        let mut pixels = vec![0u32, 0, 0, 2];
        let kept = bg.drop_background(&mut pixels, &mut cloud);
        assert_eq!(kept, 2);
        assert_eq!(&cloud.rgb555[..2], &[1, 3]);
        assert_eq!(&pixels[..2], &[0, 2]);
    }

    #[test]
    fn a_file_reads_back_and_damage_is_named() {
        let bg = learned();
        let bytes = bg.to_bytes();
        assert_eq!(bytes.len(), HEADER_LEN + 4 * PIXEL_LEN + 4);
        let read = Background::from_bytes(&bytes).unwrap();
        let same_pose = read.pose.field_from_camera.translation.vector
            == bg.pose.field_from_camera.translation.vector
            && read
                .pose
                .field_from_camera
                .rotation
                .angle_to(&bg.pose.field_from_camera.rotation)
                < 1e-9;
        assert!(same_pose, "{:?} read as {:?}", bg.pose, read.pose);
        assert_eq!(
            Background {
                pose: bg.pose,
                ..read
            },
            bg
        );
        assert_eq!(
            Background::from_bytes(b"hello, not a background"),
            Err(BackgroundError::BadMagic)
        );
        let short = &bytes[..bytes.len() - 3];
        assert!(matches!(
            Background::from_bytes(short),
            Err(BackgroundError::LengthMismatch { .. })
        ));
        let mut flipped = bytes.clone();
        flipped[HEADER_LEN + 1] ^= 0x40;
        assert!(matches!(
            Background::from_bytes(&flipped),
            Err(BackgroundError::Checksum { .. })
        ));
        let mut huge = bytes[..HEADER_LEN].to_vec();
        huge[8..10].copy_from_slice(&4096u16.to_le_bytes());
        assert_eq!(
            Background::from_bytes(&huge),
            Err(BackgroundError::BadSize {
                width: 4096,
                height: 2
            })
        );
    }

    #[test]
    fn another_calibration_is_refused_naming_what_differs() {
        let bg = learned();
        assert_eq!(bg.check_calibration(&tiny(), &pose()), Ok(()));
        let mut moved = pose();
        moved.field_from_camera.translation.vector.y += 20.0;
        let e = bg
            .check_calibration(&tiny(), &moved)
            .unwrap_err()
            .to_string();
        assert!(e.contains("20.0 mm") && e.contains("re-learn"), "{e}");
        let other = Intrinsics {
            fx: 300.0,
            ..tiny()
        };
        let e = bg
            .check_calibration(&other, &pose())
            .unwrap_err()
            .to_string();
        assert!(e.contains("fx"), "{e}");
    }
}
