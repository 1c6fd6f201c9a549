//! Depth image → point cloud in the camera frame, pinhole model as PCL and
//! Open3D use it: column `u` and row `v` count from 0 at the top-left pixel
//! centre, `z = depth / scale` metres, `x = (u − cx)·z/fx`, `y = (v − cy)·z/fy`
//! (x right, y down, z forward).
//!
//! The arithmetic is PCL's (`OpenNIGrabber::convertToXYZRGBPointCloud`): in
//! `f32`, `z = depth · (1/scale)`, `x = (u − cx) · z · (1/fx)`, with `1/scale`
//! and `1/fx` rounded to `f32` first. Done this way a cloud equals the one
//! PCL's grabber produced from the same depth image bit for bit (checked on
//! PCL's own grabber test frame), not just to within a rounding error.

use crate::{Point, PointCloud};

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Inputs that do not describe a depth image.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeprojectError {
    #[error("depth has {len} pixels but width × height = {width} × {height}")]
    DepthLength { len: usize, width: u32, height: u32 },
    #[error("colour has {len} pixels but width × height = {width} × {height}")]
    ColourLength { len: usize, width: u32, height: u32 },
    #[error("depth scale {value} units per metre is not a positive finite number")]
    BadScale { value: f64 },
    #[error(
        "intrinsics fx {fx} fy {fy} cx {cx} cy {cy}: focal lengths must be positive and all finite"
    )]
    BadIntrinsics { fx: f64, fy: f64, cx: f64, cy: f64 },
}

/// Deprojects a depth image (`depth_scale_per_m` units per metre: 1000 for
/// millimetres, 5000 for TUM) with optional registered colour.
///
/// `organized`: a `width × height` cloud with NaN coordinates where depth is
/// 0 (PCL's convention; the pixel's colour is kept). Otherwise only pixels
/// with a reading, in row-major order, as an unorganized cloud.
pub fn depth_to_cloud(
    depth: &[u16],
    width: u32,
    height: u32,
    intrinsics: Intrinsics,
    depth_scale_per_m: f64,
    colour: Option<&[[u8; 3]]>,
    organized: bool,
) -> Result<PointCloud, DeprojectError> {
    let n = (width as usize).saturating_mul(height as usize);
    if depth.len() != n {
        return Err(DeprojectError::DepthLength {
            len: depth.len(),
            width,
            height,
        });
    }
    if let Some(c) = colour
        && c.len() != n
    {
        return Err(DeprojectError::ColourLength {
            len: c.len(),
            width,
            height,
        });
    }
    if !(depth_scale_per_m.is_finite() && depth_scale_per_m > 0.0) {
        return Err(DeprojectError::BadScale {
            value: depth_scale_per_m,
        });
    }
    let Intrinsics { fx, fy, cx, cy } = intrinsics;
    if !(fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite())
        || fx <= 0.0
        || fy <= 0.0
    {
        return Err(DeprojectError::BadIntrinsics { fx, fy, cx, cy });
    }

    // PCL's constants, in f32 as PCL computes them.
    let metres_per_unit = (1.0 / depth_scale_per_m) as f32;
    let (inv_fx, inv_fy) = (1.0 / fx as f32, 1.0 / fy as f32);
    let (cx, cy) = (cx as f32, cy as f32);

    let mut points = Vec::with_capacity(if organized { n } else { n / 2 });
    let rows = depth.chunks(width.max(1) as usize).take(height as usize);
    for (v, row) in rows.enumerate() {
        let dy = v as f32 - cy;
        for (u, &d) in row.iter().enumerate() {
            let rgb = colour.and_then(|c| c.get(v * width as usize + u).copied());
            if d == 0 {
                if organized {
                    points.push(Point::missing(rgb));
                }
                continue;
            }
            let z = f32::from(d) * metres_per_unit;
            points.push(Point {
                x: (u as f32 - cx) * z * inv_fx,
                y: dy * z * inv_fy,
                z,
                rgb,
            });
        }
    }
    Ok(if organized {
        PointCloud {
            width,
            height,
            points,
        }
    } else {
        PointCloud::unorganized(points)
    })
}
