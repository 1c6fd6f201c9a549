//! The per-camera calibration file: intrinsics and the camera's pose on the
//! field. Format and meaning are documented in `docs/CALIBRATION.md`.
//!
//! `p_field_mm = rotation · p_camera_mm + translation_mm`, so
//! `translation_mm` is the camera's position on the field.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::{Invalid, MAX_HEIGHT, MAX_WIDTH};

/// Pinhole intrinsics of the depth image (the model of PCL and Open3D:
/// column u, row v from 0, x = (u − cx)·z/fx, y = (v − cy)·z/fy).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// The Kinect v2 depth camera as the simulator models it.
    pub const KINECT_V2: Intrinsics = Intrinsics {
        width: 512,
        height: 424,
        fx: 365.456,
        fy: 365.456,
        cx: 254.878,
        cy: 205.395,
    };

    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Checks the values a stage relies on; the error names the key.
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.width == 0 || self.width as usize > MAX_WIDTH {
            return Err(Invalid::new(
                "intrinsics.width",
                format!(
                    "intrinsics.width = {} is out of range 1..={MAX_WIDTH}",
                    self.width
                ),
            ));
        }
        if self.height == 0 || self.height as usize > MAX_HEIGHT {
            return Err(Invalid::new(
                "intrinsics.height",
                format!(
                    "intrinsics.height = {} is out of range 1..={MAX_HEIGHT}",
                    self.height
                ),
            ));
        }
        for (key, v) in [("intrinsics.fx", self.fx), ("intrinsics.fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Invalid::new(
                    key,
                    format!("{key} = {v} must be a positive focal length in pixels"),
                ));
            }
        }
        for (key, v, limit) in [
            ("intrinsics.cx", self.cx, self.width as f64),
            ("intrinsics.cy", self.cy, self.height as f64),
        ] {
            if !(v.is_finite() && (0.0..=limit).contains(&v)) {
                return Err(Invalid::new(
                    key,
                    format!("{key} = {v} must lie inside the image (0..={limit} pixels)"),
                ));
            }
        }
        Ok(())
    }
}

/// Where a camera stands on the field and where it looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    pub field_from_camera: Isometry3<f64>,
}

impl CameraPose {
    /// A camera at `position_mm` looking at `target_mm`, its image rows
    /// horizontal (camera x right, y down, z forward; field z up).
    pub fn looking_at(position_mm: Point3<f64>, target_mm: Point3<f64>) -> CameraPose {
        let forward = (target_mm - position_mm).normalize();
        let right = forward.cross(&Vector3::z()).normalize();
        let down = forward.cross(&right);
        let rotation =
            Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
        CameraPose {
            field_from_camera: Isometry3::from_parts(
                Translation3::from(position_mm.coords),
                UnitQuaternion::from_rotation_matrix(&rotation),
            ),
        }
    }

    pub fn position_mm(&self) -> Point3<f64> {
        Point3::from(self.field_from_camera.translation.vector)
    }

    pub fn rotation(&self) -> Rotation3<f64> {
        self.field_from_camera.rotation.to_rotation_matrix()
    }
}

/// The `[field_from_camera]` table as written in the file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseTable {
    /// 3×3, row-major: three rows of three.
    pub rotation: [[f64; 3]; 3],
    pub translation_mm: [f64; 3],
}

/// One camera's calibration file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    pub intrinsics: Intrinsics,
    pub field_from_camera: PoseTable,
    /// Quality figures written by the calibration tool; not read by stages.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<toml::Table>,
}

/// A calibration text that could not be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParseError {
    /// Not TOML of the calibration's shape (the message names the key).
    #[error("{0}")]
    Syntax(String),
    /// Well-formed, but a value cannot be used.
    #[error(transparent)]
    Invalid(#[from] Invalid),
}

/// A calibration file that could not be used; says which file and which key.
#[derive(Debug, thiserror::Error)]
#[error("calibration {}: {problem}", path.display())]
pub struct CalibrationError {
    pub path: PathBuf,
    pub problem: CalibrationProblem,
}

/// What is wrong with a calibration file.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationProblem {
    #[error("cannot read: {0}")]
    Read(std::io::Error),
    #[error(transparent)]
    Parse(#[from] ParseError),
}

/// How far from orthonormal a written rotation may be (files carry rounded
/// decimals); anything worse is a mistake, not rounding.
const ORTHONORMAL_TOLERANCE: f64 = 1e-4;

/// Translations this close to the origin are almost certainly metres
/// written where millimetres belong: no camera stands inside the floor at
/// the centre spot.
const SUSPICIOUSLY_SMALL_TRANSLATION_MM: f64 = 50.0;

impl CalibrationFile {
    pub fn new(intrinsics: Intrinsics, pose: &CameraPose) -> CalibrationFile {
        let r = pose.rotation().into_inner();
        let t = pose.field_from_camera.translation.vector;
        CalibrationFile {
            intrinsics,
            field_from_camera: PoseTable {
                rotation: [
                    [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                    [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                    [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
                ],
                translation_mm: [t.x, t.y, t.z],
            },
            quality: None,
        }
    }

    pub fn load(path: &Path) -> Result<CalibrationFile, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibrationError {
            path: path.to_owned(),
            problem: CalibrationProblem::Read(e),
        })?;
        Self::parse(&text).map_err(|e| CalibrationError {
            path: path.to_owned(),
            problem: e.into(),
        })
    }

    /// Parses and validates; the error names the key and value at fault.
    pub fn parse(text: &str) -> Result<CalibrationFile, ParseError> {
        let file: CalibrationFile = toml::from_str(text).map_err(|e| {
            let mut msg = e.to_string();
            if msg.contains("unknown field `translation") {
                msg.push_str("\n(the translation key is `translation_mm`, in millimetres)");
            }
            ParseError::Syntax(msg)
        })?;
        file.intrinsics.validate()?;
        file.pose()?;
        Ok(file)
    }

    /// The validated pose: the rotation must be orthonormal and right-handed.
    pub fn pose(&self) -> Result<CameraPose, Invalid> {
        const ROTATION: &str = "field_from_camera.rotation";
        const TRANSLATION: &str = "field_from_camera.translation_mm";
        let rows = &self.field_from_camera.rotation;
        if rows.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Invalid::new(
                ROTATION,
                "field_from_camera.rotation contains a non-finite value",
            ));
        }
        let m = Matrix3::from_row_slice(&rows.concat());
        let error = (m.transpose() * m - Matrix3::identity()).abs().max();
        if error > ORTHONORMAL_TOLERANCE {
            return Err(Invalid::new(
                ROTATION,
                format!(
                    "field_from_camera.rotation is not orthonormal (|RᵀR − I| = {error:.2e}, \
                     tolerance {ORTHONORMAL_TOLERANCE:.0e}): {rows:?}"
                ),
            ));
        }
        let det = m.determinant();
        if det < 0.0 {
            return Err(Invalid::new(
                ROTATION,
                format!(
                    "field_from_camera.rotation has determinant {det:.4}: a reflection, not a rotation"
                ),
            ));
        }
        let t = Vector3::from(self.field_from_camera.translation_mm);
        if t.iter().any(|v| !v.is_finite()) {
            return Err(Invalid::new(
                TRANSLATION,
                "field_from_camera.translation_mm contains a non-finite value",
            ));
        }
        if t.norm() < SUSPICIOUSLY_SMALL_TRANSLATION_MM {
            return Err(Invalid::new(
                TRANSLATION,
                format!(
                    "field_from_camera.translation_mm = {:?} is within {SUSPICIOUSLY_SMALL_TRANSLATION_MM} mm \
                     of the field origin: these look like metres, the key is in millimetres",
                    self.field_from_camera.translation_mm
                ),
            ));
        }
        let rotation = Rotation3::from_matrix_eps(&m, 1e-12, 100, Rotation3::identity());
        Ok(CameraPose {
            field_from_camera: Isometry3::from_parts(
                Translation3::from(t),
                UnitQuaternion::from_rotation_matrix(&rotation),
            ),
        })
    }

    /// The file's text, with a comment saying what the numbers mean.
    pub fn to_toml(&self) -> String {
        format!(
            "# pcs camera calibration (docs/CALIBRATION.md).\n\
             # p_field_mm = rotation · p_camera_mm + translation_mm; rotation is row-major,\n\
             # translation_mm is the camera's position on the field.\n\n{}",
            toml::to_string(self).expect("a calibration always serialises")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> String {
        let pose = CameraPose::looking_at(
            Point3::new(2800.0, 2000.0, 1000.0),
            Point3::new(0.0, 0.0, 0.0),
        );
        CalibrationFile::new(Intrinsics::KINECT_V2, &pose).to_toml()
    }

    #[test]
    fn roundtrip_keeps_the_pose() {
        let text = sample();
        let file = CalibrationFile::parse(&text).unwrap();
        let pose = file.pose().unwrap();
        assert!((pose.position_mm() - Point3::new(2800.0, 2000.0, 1000.0)).norm() < 1e-9);
        // The optical axis points at the origin.
        let axis = pose.rotation() * Vector3::z();
        let to_origin = (Point3::origin() - pose.position_mm()).normalize();
        assert!((axis - to_origin).norm() < 1e-9);
    }

    #[test]
    fn looking_at_keeps_image_rows_horizontal() {
        let pose = CameraPose::looking_at(Point3::new(-2900.0, 1700.0, 1100.0), Point3::origin());
        let right = pose.rotation() * Vector3::x();
        assert!(right.z.abs() < 1e-12);
        let down = pose.rotation() * Vector3::y();
        assert!(down.z < 0.0, "image y must point down on the field");
    }

    #[test]
    fn errors_name_the_key() {
        let text = sample();
        let missing = text.replace("fx = ", "#fx = ");
        let e = CalibrationFile::parse(&missing).unwrap_err().to_string();
        assert!(e.contains("fx"), "{e}");

        let metres = text.replace(
            "translation_mm = [",
            "translation_mm = [0.0028, 0.002, 0.001] #[",
        );
        let e = CalibrationFile::parse(&metres).unwrap_err().to_string();
        assert!(e.contains("translation_mm") && e.contains("metres"), "{e}");

        let renamed = text.replace("translation_mm", "translation_m");
        let e = CalibrationFile::parse(&renamed).unwrap_err().to_string();
        assert!(
            e.contains("translation_m") && e.contains("millimetres"),
            "{e}"
        );

        let mut file = CalibrationFile::parse(&text).unwrap();
        file.field_from_camera.rotation[0][0] *= 1.1;
        let e = file.pose().unwrap_err();
        assert_eq!(e.key, "field_from_camera.rotation");
        assert!(e.message.contains("orthonormal"), "{e}");

        let mut file = CalibrationFile::parse(&text).unwrap();
        file.field_from_camera.rotation[2] = file.field_from_camera.rotation[2].map(|v| -v);
        let e = file.pose().unwrap_err();
        assert!(e.message.contains("reflection"), "{e}");

        let wide = text.replace("width = 512", "width = 4096");
        let e = CalibrationFile::parse(&wide).unwrap_err();
        assert!(
            matches!(&e, ParseError::Invalid(i) if i.key == "intrinsics.width"),
            "{e:?}"
        );
        assert!(e.to_string().contains("intrinsics.width = 4096"), "{e}");
    }
}
