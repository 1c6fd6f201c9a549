//! How well calibrated cameras agree where their views overlap: for points
//! of one camera, the distance to the local surface of the other's points
//! (point-to-plane, so it does not depend on how densely each samples).
//! Horizontal surfaces (the floor) show height and tilt errors; vertical
//! ones (boards, robots, goals) show the yaw and position errors that
//! double the field lines.

use std::collections::HashMap;

use nalgebra::Point3;
use serde::Serialize;

use crate::plane::Plane;

/// Neighbourhood radius for the local surface, mm.
pub const RADIUS_MM: f64 = 40.0;
/// Points of a camera compared, at most (spread evenly).
const MAX_PROBES: usize = 20_000;
const MIN_NEIGHBOURS: usize = 6;

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SurfaceAgreement {
    /// Probe points with a local surface of the other camera nearby.
    pub points: usize,
    pub rms_mm: f64,
    pub median_mm: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairAgreement {
    pub cameras: [u16; 2],
    pub all: SurfaceAgreement,
    /// Local surface within 25° of horizontal.
    pub horizontal: SurfaceAgreement,
    /// Local surface within 25° of vertical.
    pub vertical: SurfaceAgreement,
}

/// A hash grid of points with cells of [`RADIUS_MM`].
struct Grid<'a> {
    points: &'a [Point3<f64>],
    cells: HashMap<(i32, i32, i32), Vec<u32>>,
}

fn cell(p: &Point3<f64>) -> (i32, i32, i32) {
    let c = |v: f64| (v / RADIUS_MM).floor() as i32;
    (c(p.x), c(p.y), c(p.z))
}

impl<'a> Grid<'a> {
    fn new(points: &'a [Point3<f64>]) -> Grid<'a> {
        let mut cells: HashMap<_, Vec<u32>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            cells.entry(cell(p)).or_default().push(i as u32);
        }
        Grid { points, cells }
    }

    fn within(&self, p: &Point3<f64>) -> Vec<&'a Point3<f64>> {
        let (cx, cy, cz) = cell(p);
        let mut out = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(ids) = self.cells.get(&(cx + dx, cy + dy, cz + dz)) {
                        out.extend(
                            ids.iter()
                                .map(|&i| &self.points[i as usize])
                                .filter(|q| (*q - p).norm() <= RADIUS_MM),
                        );
                    }
                }
            }
        }
        out
    }
}

fn summarise(mut d: Vec<f64>) -> SurfaceAgreement {
    if d.is_empty() {
        return SurfaceAgreement::default();
    }
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
    d.sort_by(f64::total_cmp);
    SurfaceAgreement {
        points: d.len(),
        rms_mm: rms,
        median_mm: d[d.len() / 2],
    }
}

/// Distances from `probe`'s points to `surface`'s local planes:
/// (distance, |normal z|).
fn distances(probe: &[Point3<f64>], surface: &Grid) -> Vec<(f64, f64)> {
    let step = probe.len().div_ceil(MAX_PROBES).max(1);
    probe
        .iter()
        .step_by(step)
        .filter_map(|p| {
            let near = surface.within(p);
            if near.len() < MIN_NEIGHBOURS {
                return None;
            }
            let plane = Plane::least_squares(near.iter().copied(), None)?;
            // A neighbourhood that is not a surface (an edge, a corner, a
            // leg) says nothing about alignment.
            let spread = crate::plane::rms_distance(&plane, near.iter().copied());
            if spread > RADIUS_MM / 8.0 {
                return None;
            }
            Some((plane.signed_distance(p).abs(), plane.normal.z.abs()))
        })
        .collect()
}

/// Agreement of every pair of cameras, from their points in field
/// coordinates (mm).
pub fn agreement(views: &[(u16, Vec<Point3<f64>>)]) -> Vec<PairAgreement> {
    let grids: Vec<Grid> = views.iter().map(|(_, p)| Grid::new(p)).collect();
    let mut pairs = Vec::new();
    for a in 0..views.len() {
        for b in a + 1..views.len() {
            let mut d = distances(&views[a].1, &grids[b]);
            d.extend(distances(&views[b].1, &grids[a]));
            let horizontal_cos = 25f64.to_radians().cos();
            let vertical_cos = 65f64.to_radians().cos();
            pairs.push(PairAgreement {
                cameras: [views[a].0, views[b].0],
                all: summarise(d.iter().map(|x| x.0).collect()),
                horizontal: summarise(
                    d.iter()
                        .filter(|x| x.1 >= horizontal_cos)
                        .map(|x| x.0)
                        .collect(),
                ),
                vertical: summarise(
                    d.iter()
                        .filter(|x| x.1 <= vertical_cos)
                        .map(|x| x.0)
                        .collect(),
                ),
            });
        }
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    /// Floor and a wall sampled on a grid.
    fn corner_points(step: f64) -> Vec<Point3<f64>> {
        let mut pts = Vec::new();
        let n = (1000.0 / step) as i32;
        for i in 0..n {
            for j in 0..n {
                let (u, v) = (i as f64 * step, j as f64 * step);
                pts.push(Point3::new(u, v, 0.0));
                pts.push(Point3::new(u, 0.0, v));
            }
        }
        pts
    }

    #[test]
    fn a_shifted_camera_shows_on_vertical_surfaces_only() {
        let a = corner_points(10.0);
        // Shifted 7 mm along y: the wall (y = 0) moves, the floor does not.
        let shift = Isometry3::translation(0.0, 7.0, 0.0);
        let b: Vec<_> = corner_points(13.0).iter().map(|p| shift * p).collect();
        let pairs = agreement(&[(1, a.clone()), (2, b)]);
        let p = &pairs[0];
        assert_eq!(p.cameras, [1, 2]);
        assert!(
            p.horizontal.points > 1000 && p.vertical.points > 1000,
            "{p:?}"
        );
        assert!(p.horizontal.rms_mm < 0.5, "{p:?}");
        assert!((p.vertical.rms_mm - 7.0).abs() < 0.5, "{p:?}");
        // Identical views agree, but for neighbourhoods that straddle the
        // fold between floor and wall.
        let same = agreement(&[(1, a.clone()), (3, a)]);
        assert!(same[0].all.median_mm < 1e-9, "{:?}", same[0]);
        assert!(same[0].all.rms_mm < 1.0, "{:?}", same[0]);
    }
}
