//! The figures that tell an operator whether to trust a calibration, and
//! the warnings where one is poor.

use nalgebra::{Point3, Vector3};
use serde::Serialize;

use crate::corner::{Quadrant, QuadrantSource, Solution};

/// Fewer inliers than this on a plane is a warning: the pose rests on a
/// small patch.
pub const FEW_INLIERS: usize = 500;
/// Independently fitted planes further than this from 90° apart.
pub const ANGLE_WARNING_DEG: f64 = 1.0;
/// RMS residual above this (mm) means noise or a plane that is not flat.
pub const HIGH_RMS_MM: f64 = 10.0;

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlaneFigures {
    pub role: &'static str,
    pub inliers: usize,
    pub ransac_inliers: usize,
    pub rms_mm: f64,
    /// `[a, b, c, d]` in the camera frame, d in mm, normal along the field
    /// axis.
    pub camera_coefficients: [f64; 4],
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Angles {
    pub floor_xz_board: f64,
    pub floor_yz_board: f64,
    pub xz_board_yz_board: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationReport {
    pub points: usize,
    pub frames_averaged: usize,
    pub method: &'static str,
    pub refinement_iterations: usize,
    pub planes: Vec<PlaneFigures>,
    /// Between the planes fitted independently (before they are made
    /// perpendicular): a measure of the boards and of the fit.
    pub angles_deg: Angles,
    pub camera_position_mm: [f64; 3],
    /// The optical axis in field coordinates.
    pub view_direction: [f64; 3],
    /// How far the optical axis points below the horizon.
    pub looks_down_deg: f64,
    pub quadrant: Option<u8>,
    pub quadrant_from: QuadrantSource,
    pub planes_extracted: usize,
    pub elapsed_ms: f64,
    pub warnings: Vec<String>,
}

impl CalibrationReport {
    pub fn new(
        solution: &Solution,
        points: usize,
        frames_averaged: usize,
        refined: bool,
        elapsed_ms: f64,
    ) -> CalibrationReport {
        let [floor, xz, yz] = &solution.planes;
        let angles_deg = Angles {
            floor_xz_board: floor.plane.angle_deg(&xz.plane),
            floor_yz_board: floor.plane.angle_deg(&yz.plane),
            xz_board_yz_board: xz.plane.angle_deg(&yz.plane),
        };
        let pose = &solution.pose;
        let position = pose.position_mm();
        let view = pose.rotation() * Vector3::z();
        let mut warnings = Vec::new();
        for p in &solution.planes {
            if p.inliers.len() < FEW_INLIERS {
                warnings.push(format!(
                    "few inliers on the {} ({}, fewer than {FEW_INLIERS}): the pose rests on a \
                     small patch of it",
                    p.role.name(),
                    p.inliers.len()
                ));
            }
            if p.rms_mm > HIGH_RMS_MM {
                warnings.push(format!(
                    "high residual on the {}: RMS {:.1} mm (more than {HIGH_RMS_MM} mm): noisy, \
                     warped or not the plane it should be",
                    p.role.name(),
                    p.rms_mm
                ));
            }
        }
        for (name, a) in [
            ("floor–xz board", angles_deg.floor_xz_board),
            ("floor–yz board", angles_deg.floor_yz_board),
            ("xz board–yz board", angles_deg.xz_board_yz_board),
        ] {
            if (90.0 - a).abs() > ANGLE_WARNING_DEG {
                warnings.push(format!(
                    "the {name} angle is {a:.2}°, more than {ANGLE_WARNING_DEG}° from 90°: a \
                     board leans or is not square to the other"
                ));
            }
        }
        CalibrationReport {
            points,
            frames_averaged,
            method: if refined {
                "joint least-squares refinement on the three planes"
            } else {
                "the paper's orthogonalisation (equations 8-10)"
            },
            refinement_iterations: solution.refinement_iterations,
            planes: solution
                .planes
                .iter()
                .map(|p| PlaneFigures {
                    role: p.role.name(),
                    inliers: p.inliers.len(),
                    ransac_inliers: p.ransac_inliers,
                    rms_mm: p.rms_mm,
                    camera_coefficients: p.plane.coefficients(),
                })
                .collect(),
            angles_deg,
            camera_position_mm: [position.x, position.y, position.z],
            view_direction: [view.x, view.y, view.z],
            looks_down_deg: (-view.z).asin().to_degrees(),
            quadrant: Quadrant::of(&Point3::from(position.coords)).map(|q| q.0),
            quadrant_from: solution.quadrant_source,
            planes_extracted: solution.planes_extracted,
            elapsed_ms,
            warnings,
        }
    }

    /// The `[quality]` table of the calibration file.
    pub fn quality_table(&self) -> toml::Table {
        toml::Table::try_from(self).unwrap_or_default()
    }

    /// The report as an operator reads it.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let p = self.camera_position_mm;
        let v = self.view_direction;
        s.push_str(&format!(
            "camera at ({:.1}, {:.1}, {:.1}) mm, quadrant {}, looking ({:.3}, {:.3}, {:.3}), {:.1}° down\n",
            p[0],
            p[1],
            p[2],
            self.quadrant.map_or("none".to_string(), |q| q.to_string()),
            v[0],
            v[1],
            v[2],
            self.looks_down_deg
        ));
        for plane in &self.planes {
            s.push_str(&format!(
                "  {:<9} {:>7} inliers (RANSAC {:>7}), RMS {:.2} mm\n",
                plane.role, plane.inliers, plane.ransac_inliers, plane.rms_mm
            ));
        }
        let a = &self.angles_deg;
        s.push_str(&format!(
            "  angles: floor–xz {:.3}°, floor–yz {:.3}°, xz–yz {:.3}°\n",
            a.floor_xz_board, a.floor_yz_board, a.xz_board_yz_board
        ));
        s.push_str(&format!(
            "  {} points from {} frame(s), {} planes extracted, {}, {:.0} ms\n",
            self.points, self.frames_averaged, self.planes_extracted, self.method, self.elapsed_ms
        ));
        for w in &self.warnings {
            s.push_str(&format!("  WARNING: {w}\n"));
        }
        s
    }
}
