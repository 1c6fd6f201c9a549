//! The SSL Humanoid field as the viewer draws it, in field millimetres:
//! one source for the page (served as `/field.json`) and the snapshot.

use serde::Serialize;

/// Goal line to goal line, along x.
pub const LENGTH_MM: f64 = 4050.0;
/// Touch line to touch line, along y.
pub const WIDTH_MM: f64 = 3025.0;
/// Every line is this wide and lies inside the area it bounds.
pub const LINE_WIDTH_MM: f64 = 50.0;
/// To the middle of the circle's line.
pub const CENTRE_CIRCLE_RADIUS_MM: f64 = 500.0;
/// Between the posts' inner faces.
pub const GOAL_INNER_WIDTH_MM: f64 = 1200.0;
pub const GOAL_HEIGHT_MM: f64 = 600.0;
pub const GOAL_POST_MM: f64 = 40.0;
/// The publishers' default crop box (5000 × 3600 mm, centred).
pub const CROP_LENGTH_MM: f64 = 5000.0;
pub const CROP_WIDTH_MM: f64 = 3600.0;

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
    let hx = LENGTH_MM / 2.0 - LINE_WIDTH_MM / 2.0;
    let hy = WIDTH_MM / 2.0 - LINE_WIDTH_MM / 2.0;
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
        let r = CENTRE_CIRCLE_RADIUS_MM;
        floor.push([r * a0.cos(), r * a0.sin(), r * a1.cos(), r * a1.sin()]);
    }
    let mut goals = Vec::new();
    let post_x = LENGTH_MM / 2.0 + GOAL_POST_MM / 2.0;
    let post_y = GOAL_INNER_WIDTH_MM / 2.0 + GOAL_POST_MM / 2.0;
    for sx in [-1.0, 1.0] {
        let x = sx * post_x;
        goals.push([x, -post_y, 0.0, x, -post_y, GOAL_HEIGHT_MM]);
        goals.push([x, post_y, 0.0, x, post_y, GOAL_HEIGHT_MM]);
        goals.push([x, -post_y, GOAL_HEIGHT_MM, x, post_y, GOAL_HEIGHT_MM]);
    }
    FieldDrawing {
        length_mm: LENGTH_MM,
        width_mm: WIDTH_MM,
        line_width_mm: LINE_WIDTH_MM,
        crop_length_mm: CROP_LENGTH_MM,
        crop_width_mm: CROP_WIDTH_MM,
        floor_segments_mm: floor,
        goal_segments_mm: goals,
    }
}

/// What is painted on the floor at a field position, to scale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FloorPaint {
    Outside,
    Carpet,
    Line,
}

pub fn floor_paint(x_mm: f64, y_mm: f64) -> FloorPaint {
    let (half_length, half_width) = (LENGTH_MM / 2.0, WIDTH_MM / 2.0);
    let (ax, ay) = (x_mm.abs(), y_mm.abs());
    if ax > half_length || ay > half_width {
        return FloorPaint::Outside;
    }
    let border = ax >= half_length - LINE_WIDTH_MM || ay >= half_width - LINE_WIDTH_MM;
    let centre_line = ax <= LINE_WIDTH_MM / 2.0;
    let circle = (x_mm.hypot(y_mm) - CENTRE_CIRCLE_RADIUS_MM).abs() <= LINE_WIDTH_MM / 2.0;
    if border || centre_line || circle {
        FloorPaint::Line
    } else {
        FloorPaint::Carpet
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_lie_inside_the_area_they_bound() {
        assert_eq!(floor_paint(2024.0, 0.0), FloorPaint::Line);
        assert_eq!(floor_paint(1974.0, 300.0), FloorPaint::Carpet);
        assert_eq!(floor_paint(2026.0, 0.0), FloorPaint::Outside);
        assert_eq!(floor_paint(0.0, 1000.0), FloorPaint::Line);
        assert_eq!(floor_paint(500.0 * 0.6, 500.0 * 0.8), FloorPaint::Line);
        assert_eq!(floor_paint(300.0, 300.0), FloorPaint::Carpet);
        let d = drawing();
        // The border runs through the middle of the painted border line.
        assert_eq!(d.floor_segments_mm[0], [-2000.0, -1487.5, 2000.0, -1487.5]);
        assert_eq!(d.goal_segments_mm.len(), 6);
        assert!(
            d.floor_segments_mm
                .iter()
                .all(|s| floor_paint(s[0], s[1]) == FloorPaint::Line)
        );
    }
}
