//! How far a fresh view's floor and boards are from where a calibration
//! says they are.

use nalgebra::Point3;
use pcs_geometry::CameraPose;
use serde::Serialize;

use crate::CalibrateError;
use crate::corner::{CalibrateOptions, rms_along};

/// Beyond these the calibration no longer describes the camera.
pub const OFFSET_WARNING_MM: f64 = 5.0;
pub const TILT_WARNING_DEG: f64 = 0.2;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlaneCheck {
    pub role: &'static str,
    pub inliers: usize,
    /// Mean field coordinate of the plane's points along its axis (z for
    /// the floor, y for the xz board, x for the yz board): 0 when the
    /// calibration is right.
    pub offset_mm: f64,
    pub rms_mm: f64,
    /// Angle between the plane as seen and as the calibration puts it.
    pub tilt_deg: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckReport {
    pub planes: Vec<PlaneCheck>,
    pub warnings: Vec<String>,
}

impl CheckReport {
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        for p in &self.planes {
            s.push_str(&format!(
                "  {:<9} {:+7.2} mm from where the calibration puts it, tilted {:.3}°, RMS {:.2} mm ({} points)\n",
                p.role, p.offset_mm, p.tilt_deg, p.rms_mm, p.inliers
            ));
        }
        for w in &self.warnings {
            s.push_str(&format!("  WARNING: {w}\n"));
        }
        s
    }
}

/// Finds the floor and boards of the view by their geometry, as a
/// calibration does (not where the calibration under test puts them), and
/// measures them through `pose`.
pub fn check(
    points: &[Point3<f64>],
    pose: &CameraPose,
    options: &CalibrateOptions,
) -> Result<CheckReport, CalibrateError> {
    let solution = crate::corner::solve(points, options)?;
    let rotation = pose.field_from_camera.rotation;
    let mut report = CheckReport {
        planes: Vec::new(),
        warnings: Vec::new(),
    };
    for found in &solution.planes {
        let role = found.role;
        let axis = role.axis();
        let n = found.inliers.len() as f64;
        let offset_mm = found
            .inliers
            .iter()
            .map(|&i| (pose.field_from_camera * points[i])[axis])
            .sum::<f64>()
            / n;
        let rms_mm = rms_along(points, &found.inliers, &pose.field_from_camera, axis);
        // The least-squares plane turns with the points: its normal through
        // the calibration is the plane's normal in field coordinates.
        let normal = rotation * found.plane.normal.into_inner();
        let tilt_deg = normal[axis].abs().min(1.0).acos().to_degrees();
        if offset_mm.abs() > OFFSET_WARNING_MM || tilt_deg > TILT_WARNING_DEG {
            report.warnings.push(format!(
                "the {} is {offset_mm:+.1} mm and {tilt_deg:.2}° from where the calibration puts it \
                 (more than {OFFSET_WARNING_MM} mm or {TILT_WARNING_DEG}°): recalibrate",
                role.name()
            ));
        }
        report.planes.push(PlaneCheck {
            role: role.name(),
            inliers: found.inliers.len(),
            offset_mm,
            rms_mm,
            tilt_deg,
        });
    }
    Ok(report)
}
