//! The SSL Humanoid field as the viewer draws it, in field millimetres:
//! one source for the page (served as `/field.json`) and the snapshot. The
//! dimensions and the crop box are `pcs-geometry`'s.

use pcs_geometry::CropBox;
pub use pcs_geometry::field::{FieldDimensions, FloorPaint};
use serde::Serialize;

/// The field the viewer draws.
pub const FIELD: FieldDimensions = FieldDimensions::DEFAULT;

const CIRCLE_SEGMENTS: usize = 72;

/// What `/field.json` holds: the dimensions, and the lines to draw as
/// segments through the middle of each painted line.
#[derive(Clone, Debug, Serialize)]
pub struct FieldDrawing {
    pub length_mm: f64,
    pub width_mm: f64,
    pub line_width_mm: f64,
    pub crop_length_mm: f64,
    pub crop_width_mm: f64,
    /// `[x0, y0, x1, y1]` on the floor.
    pub floor_segments_mm: Vec<[f64; 4]>,
    /// `[x0, y0, z0, x1, y1, z1]`: the goals' posts and crossbars (post centres).
    pub goal_segments_mm: Vec<[f64; 6]>,
}

pub fn drawing() -> FieldDrawing {
    let f = FIELD;
    let hx = f.length_mm / 2.0 - f.line_width_mm / 2.0;
    let hy = f.width_mm / 2.0 - f.line_width_mm / 2.0;
    let mut floor = vec![
        [-hx, -hy, hx, -hy],
        [hx, -hy, hx, hy],
        [hx, hy, -hx, hy],
        [-hx, hy, -hx, -hy],
        [0.0, -hy, 0.0, hy],
    ];
    let step = std::f64::consts::TAU / CIRCLE_SEGMENTS as f64;
    for k in 0..CIRCLE_SEGMENTS {
        let (a0, a1) = (k as f64 * step, (k + 1) as f64 * step);
        let r = f.centre_circle_radius_mm;
        floor.push([r * a0.cos(), r * a0.sin(), r * a1.cos(), r * a1.sin()]);
    }
    let mut goals = Vec::new();
    let (post_x, post_y, height) = (f.goal_post_x_mm(), f.goal_post_y_mm(), f.goal_height_mm);
    for sx in [-1.0, 1.0] {
        let x = sx * post_x;
        goals.push([x, -post_y, 0.0, x, -post_y, height]);
        goals.push([x, post_y, 0.0, x, post_y, height]);
        goals.push([x, -post_y, height, x, post_y, height]);
    }
    FieldDrawing {
        length_mm: f.length_mm,
        width_mm: f.width_mm,
        line_width_mm: f.line_width_mm,
        crop_length_mm: CropBox::DEFAULT_LENGTH_MM.into(),
        crop_width_mm: CropBox::DEFAULT_WIDTH_MM.into(),
        floor_segments_mm: floor,
        goal_segments_mm: goals,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_drawing_runs_through_the_middle_of_the_painted_lines() {
        let d = drawing();
        assert_eq!(d.floor_segments_mm[0], [-2000.0, -1487.5, 2000.0, -1487.5]);
        assert_eq!(d.goal_segments_mm.len(), 6);
        assert!(
            d.floor_segments_mm
                .iter()
                .all(|s| FIELD.floor_paint(s[0], s[1]) == FloorPaint::Line)
        );
        assert_eq!((d.crop_length_mm, d.crop_width_mm), (5000.0, 3600.0));
    }
}
