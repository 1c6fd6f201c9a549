//! The field the cameras look at, in field millimetres: origin at the
//! centre spot on the floor, x along the goal-to-goal line, z up. One
//! definition for the simulator that renders it and the viewer that draws
//! it.

/// The painted field and its goals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldDimensions {
    /// Goal line to goal line, along x.
    pub length_mm: f64,
    /// Touch line to touch line, along y.
    pub width_mm: f64,
    /// Every line is this wide and lies inside the area it bounds.
    pub line_width_mm: f64,
    /// To the middle of the circle's line.
    pub centre_circle_radius_mm: f64,
    /// Between the posts' inner faces.
    pub goal_inner_width_mm: f64,
    pub goal_height_mm: f64,
    /// Posts and crossbar are square bars this thick.
    pub goal_post_mm: f64,
}

/// What is painted on the floor at a field position.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FloorPaint {
    Outside,
    Carpet,
    Line,
}

impl FieldDimensions {
    /// The field pcs was designed on (and the simulator renders).
    pub const DEFAULT: FieldDimensions = FieldDimensions {
        length_mm: 4050.0,
        width_mm: 3025.0,
        line_width_mm: 50.0,
        centre_circle_radius_mm: 500.0,
        goal_inner_width_mm: 1200.0,
        goal_height_mm: 600.0,
        goal_post_mm: 40.0,
    };

    /// The RoboCup SSL Humanoid field (the simulator's `humanoid_match`
    /// scene).
    pub const SSL_HUMANOID: FieldDimensions = FieldDimensions {
        length_mm: 4505.0,
        width_mm: 3005.0,
        line_width_mm: 50.0,
        centre_circle_radius_mm: 500.0,
        goal_inner_width_mm: 1200.0,
        goal_height_mm: 600.0,
        goal_post_mm: 40.0,
    };

    /// The paint at a field position: the border lines, the centre line
    /// and the centre circle, to scale.
    pub fn floor_paint(&self, x_mm: f64, y_mm: f64) -> FloorPaint {
        let (half_length, half_width) = (self.length_mm / 2.0, self.width_mm / 2.0);
        let (ax, ay) = (x_mm.abs(), y_mm.abs());
        if ax > half_length || ay > half_width {
            return FloorPaint::Outside;
        }
        let line = self.line_width_mm;
        let border = ax >= half_length - line || ay >= half_width - line;
        let centre_line = ax <= line / 2.0;
        let circle = (x_mm.hypot(y_mm) - self.centre_circle_radius_mm).abs() <= line / 2.0;
        if border || centre_line || circle {
            FloorPaint::Line
        } else {
            FloorPaint::Carpet
        }
    }

    /// x of the goal posts' centres (their field-side faces on the goal
    /// line's outer edge).
    pub fn goal_post_x_mm(&self) -> f64 {
        self.length_mm / 2.0 + self.goal_post_mm / 2.0
    }

    /// |y| of the goal posts' centres.
    pub fn goal_post_y_mm(&self) -> f64 {
        (self.goal_inner_width_mm + self.goal_post_mm) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_lie_inside_the_area_they_bound() {
        let f = FieldDimensions::DEFAULT;
        assert_eq!(f.floor_paint(2024.0, 0.0), FloorPaint::Line);
        assert_eq!(f.floor_paint(1974.0, 300.0), FloorPaint::Carpet);
        assert_eq!(f.floor_paint(2026.0, 0.0), FloorPaint::Outside);
        assert_eq!(f.floor_paint(0.0, 1000.0), FloorPaint::Line);
        assert_eq!(f.floor_paint(500.0 * 0.6, 500.0 * 0.8), FloorPaint::Line);
        assert_eq!(f.floor_paint(300.0, 300.0), FloorPaint::Carpet);
        assert_eq!(f.goal_post_x_mm(), 2045.0);
        assert_eq!(f.goal_post_y_mm(), 620.0);
    }
}
