//! How far a fresh view's floor and boards are from where a calibration
//! says they are.

use nalgebra::{Point3, Vector3};
use pcs_frame::CameraPose;
use serde::Serialize;

use crate::CalibrateError;
use crate::corner::{CalibrateOptions, Role};
use crate::plane::Plane;
use crate::ransac::extract_planes;

/// A plane counts as the floor or a board when its normal is within this of
/// the field axis and its points lie within [`NEAR_MM`] of the plane.
const MAX_TILT_DEG: f64 = 10.0;
const NEAR_MM: f64 = 200.0;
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
    pub missing: Vec<&'static str>,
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
        for m in &self.missing {
            s.push_str(&format!("  {m:<9} not found in this view\n"));
        }
        for w in &self.warnings {
            s.push_str(&format!("  WARNING: {w}\n"));
        }
        s
    }
}

/// Finds the floor and boards of the view near where `pose` puts them and
/// measures how far off they are.
pub fn check(
    points: &[Point3<f64>],
    pose: &CameraPose,
    options: &CalibrateOptions,
) -> Result<CheckReport, CalibrateError> {
    if points.len() < 3 {
        return Err(CalibrateError::Empty(points.len()));
    }
    let field: Vec<Point3<f64>> = points.iter().map(|p| pose.field_from_camera * p).collect();
    let candidates = extract_planes(
        &field,
        &options.ransac,
        options.max_planes,
        options.min_inliers,
    );
    let mut report = CheckReport {
        planes: Vec::new(),
        missing: Vec::new(),
        warnings: Vec::new(),
    };
    for role in Role::ALL {
        let axis = role.axis();
        let e = Vector3::ith(axis, 1.0);
        let best = candidates
            .iter()
            .filter(|c| c.plane.normal.dot(&e).abs() >= MAX_TILT_DEG.to_radians().cos())
            .filter(|c| {
                let mean = c.inliers.iter().map(|&i| field[i][axis]).sum::<f64>()
                    / c.inliers.len().max(1) as f64;
                mean.abs() <= NEAR_MM
            })
            .max_by_key(|c| c.inliers.len());
        let Some(best) = best else {
            report.missing.push(role.name());
            report.warnings.push(format!(
                "the {} is not in this view where the calibration puts it",
                role.name()
            ));
            continue;
        };
        // Tighten the band around the fitted plane to drop the edges.
        let mut inliers = best.inliers.clone();
        let mut plane = best.plane;
        for _ in 0..3 {
            if let Some(p) = Plane::least_squares(inliers.iter().map(|&i| &field[i]), Some(&e)) {
                plane = p;
            }
            let rms = crate::plane::rms_distance(&plane, inliers.iter().map(|&i| &field[i]));
            let band = (3.0 * rms).max(options.min_band_mm);
            let next: Vec<usize> = best
                .inliers
                .iter()
                .copied()
                .filter(|&i| plane.signed_distance(&field[i]).abs() <= band)
                .collect();
            if next.len() < 3 {
                break;
            }
            inliers = next;
        }
        let n = inliers.len() as f64;
        let offset_mm = inliers.iter().map(|&i| field[i][axis]).sum::<f64>() / n;
        let rms_mm = (inliers.iter().map(|&i| field[i][axis].powi(2)).sum::<f64>() / n).sqrt();
        let tilt_deg = plane.normal.dot(&e).abs().min(1.0).acos().to_degrees();
        if offset_mm.abs() > OFFSET_WARNING_MM || tilt_deg > TILT_WARNING_DEG {
            report.warnings.push(format!(
                "the {} is {offset_mm:+.1} mm and {tilt_deg:.2}° from where the calibration puts it \
                 (more than {OFFSET_WARNING_MM} mm or {TILT_WARNING_DEG}°): recalibrate",
                role.name()
            ));
        }
        report.planes.push(PlaneCheck {
            role: role.name(),
            inliers: inliers.len(),
            offset_mm,
            rms_mm,
            tilt_deg,
        });
    }
    Ok(report)
}
