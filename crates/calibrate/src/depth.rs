//! Averaging depth frames of a still scene, and turning depth into points
//! of the camera frame.

use nalgebra::Point3;
use pcs_geometry::Intrinsics;

/// A frame of another size than the frames being averaged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("frame has {pixels} pixels, expected {width}×{height} = {}", width * height)]
pub struct FrameSizeMismatch {
    pub pixels: usize,
    pub width: usize,
    pub height: usize,
}

/// Per-pixel mean of the valid readings of several frames: averaging N
/// frames divides the sensor noise by about √N, which is what makes
/// millimetre calibration possible with a noisy sensor.
#[derive(Clone, Debug)]
pub struct DepthAverage {
    width: usize,
    height: usize,
    sum_mm: Vec<f64>,
    count: Vec<u32>,
    frames: usize,
}

impl DepthAverage {
    pub fn new(width: usize, height: usize) -> DepthAverage {
        DepthAverage {
            width,
            height,
            sum_mm: vec![0.0; width * height],
            count: vec![0; width * height],
            frames: 0,
        }
    }

    /// Adds one frame (mm, 0 = no reading).
    pub fn add(&mut self, depth_mm: &[u16]) -> Result<(), FrameSizeMismatch> {
        if depth_mm.len() != self.sum_mm.len() {
            return Err(FrameSizeMismatch {
                pixels: depth_mm.len(),
                width: self.width,
                height: self.height,
            });
        }
        for ((s, c), &d) in self.sum_mm.iter_mut().zip(&mut self.count).zip(depth_mm) {
            if d > 0 {
                *s += f64::from(d);
                *c += 1;
            }
        }
        self.frames += 1;
        Ok(())
    }

    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Mean depth per pixel in mm; 0 where fewer than half of the frames
    /// had a reading (dropouts and flickering edges).
    pub fn mean_mm(&self) -> Vec<f64> {
        let need = self.frames.div_ceil(2).max(1) as u32;
        self.sum_mm
            .iter()
            .zip(&self.count)
            .map(|(&s, &c)| if c >= need { s / f64::from(c) } else { 0.0 })
            .collect()
    }

    /// The averaged view as points in the camera frame (mm).
    pub fn points(&self, intrinsics: &Intrinsics) -> Vec<Point3<f64>> {
        deproject(&self.mean_mm(), self.width, intrinsics)
    }
}

/// Pinhole deprojection of a row-major depth image in mm (0 = none):
/// x = (u − cx)·z/fx, y = (v − cy)·z/fy.
pub fn deproject(depth_mm: &[f64], width: usize, k: &Intrinsics) -> Vec<Point3<f64>> {
    depth_mm
        .iter()
        .enumerate()
        .filter(|(_, z)| **z > 0.0 && z.is_finite())
        .map(|(i, &z)| {
            let (u, v) = ((i % width) as f64, (i / width) as f64);
            Point3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_valid_readings_and_drops_rare_ones() {
        let mut avg = DepthAverage::new(3, 1);
        avg.add(&[1000, 0, 2000]).unwrap();
        avg.add(&[1002, 0, 0]).unwrap();
        avg.add(&[1004, 500, 0]).unwrap();
        assert_eq!(avg.mean_mm(), vec![1002.0, 0.0, 0.0]);
        let e = avg.add(&[1, 2]).unwrap_err();
        assert_eq!((e.pixels, e.width, e.height), (2, 3, 1));
        assert!(e.to_string().contains("expected 3×1"), "{e}");
        let k = Intrinsics {
            width: 3,
            height: 1,
            fx: 500.0,
            fy: 500.0,
            cx: 1.0,
            cy: 0.0,
        };
        let pts = avg.points(&k);
        assert_eq!(pts.len(), 1);
        assert!((pts[0] - Point3::new(-2.004, 0.0, 1002.0)).norm() < 1e-9);
    }
}
