//! What the transform and the filter keep, with the paper's defaults.

use serde::{Deserialize, Serialize};

use crate::Invalid;

/// Which depth readings the transform keeps (Kinect v2: 0.5–8 m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthRange {
    pub min_mm: u16,
    pub max_mm: u16,
}

impl Default for DepthRange {
    fn default() -> Self {
        DepthRange {
            min_mm: 500,
            max_mm: 8000,
        }
    }
}

impl DepthRange {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.min_mm == 0 || self.min_mm >= self.max_mm {
            return Err(Invalid::new(
                "depth_range",
                format!(
                    "depth range {}..={} mm: need 0 < min < max",
                    self.min_mm, self.max_mm
                ),
            ));
        }
        Ok(())
    }
}

/// The region of the field the filter keeps, in field millimetres:
/// `x_min ≤ x ≤ x_max`, `y_min ≤ y ≤ y_max`, `z > floor_mm` and, when set,
/// `z ≤ max_height_mm`. The filter applies the height limits at half a
/// millimetre, the field hop's resolution of z: exactly for limits that
/// are multiples of 0.5 mm (the default 5 mm), otherwise as if rounded
/// down to one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropBox {
    pub x_min_mm: f32,
    pub x_max_mm: f32,
    pub y_min_mm: f32,
    pub y_max_mm: f32,
    /// Points at or below this height are floor.
    pub floor_mm: f32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_height_mm: Option<f32>,
}

/// Field coordinates travel as i16 millimetres: a crop box must stay inside.
const WIRE_LIMIT_MM: f32 = i16::MAX as f32;
/// Heights travel between transform and filter as i16 half millimetres, so
/// this is the largest height a point can have.
pub const HEIGHT_LIMIT_MM: f32 = (i16::MAX / 2) as f32;

impl Default for CropBox {
    /// The paper's box, [`CropBox::DEFAULT_LENGTH_MM`] ×
    /// [`CropBox::DEFAULT_WIDTH_MM`], centred; floor removed at z ≤
    /// [`CropBox::DEFAULT_FLOOR_MM`].
    fn default() -> Self {
        CropBox::centred(
            CropBox::DEFAULT_LENGTH_MM,
            CropBox::DEFAULT_WIDTH_MM,
            CropBox::DEFAULT_FLOOR_MM,
            None,
        )
    }
}

impl CropBox {
    /// The paper's box along x: the field and a margin around it.
    pub const DEFAULT_LENGTH_MM: f32 = 5000.0;
    /// The paper's box along y.
    pub const DEFAULT_WIDTH_MM: f32 = 3600.0;
    /// The paper's floor threshold: points at or below it are floor.
    pub const DEFAULT_FLOOR_MM: f32 = 5.0;

    pub fn centred(
        length_x_mm: f32,
        width_y_mm: f32,
        floor_mm: f32,
        max_height_mm: Option<f32>,
    ) -> CropBox {
        CropBox {
            x_min_mm: -length_x_mm / 2.0,
            x_max_mm: length_x_mm / 2.0,
            y_min_mm: -width_y_mm / 2.0,
            y_max_mm: width_y_mm / 2.0,
            floor_mm,
            max_height_mm,
        }
    }

    /// The highest z kept (the field hop's limit when no maximum height is
    /// set).
    pub fn z_max_mm(&self) -> f32 {
        self.max_height_mm.unwrap_or(HEIGHT_LIMIT_MM)
    }

    pub fn contains(&self, x_mm: f32, y_mm: f32, z_mm: f32) -> bool {
        x_mm >= self.x_min_mm
            && x_mm <= self.x_max_mm
            && y_mm >= self.y_min_mm
            && y_mm <= self.y_max_mm
            && z_mm > self.floor_mm
            && z_mm <= self.z_max_mm()
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        let all = [
            ("x_min_mm", self.x_min_mm, WIRE_LIMIT_MM),
            ("x_max_mm", self.x_max_mm, WIRE_LIMIT_MM),
            ("y_min_mm", self.y_min_mm, WIRE_LIMIT_MM),
            ("y_max_mm", self.y_max_mm, WIRE_LIMIT_MM),
            ("floor_mm", self.floor_mm, HEIGHT_LIMIT_MM),
            ("max_height_mm", self.z_max_mm(), HEIGHT_LIMIT_MM),
        ];
        for (key, v, limit) in all {
            if !v.is_finite() || v.abs() > limit {
                return Err(Invalid::new(
                    key,
                    format!(
                        "crop box {key} = {v}: must be finite and within ±{limit} mm \
                         (points travel as 16-bit millimetres, heights as 16-bit half millimetres)"
                    ),
                ));
            }
        }
        if self.x_min_mm >= self.x_max_mm {
            return Err(Invalid::new(
                "x_min_mm",
                format!("crop box x: min {} ≥ max {}", self.x_min_mm, self.x_max_mm),
            ));
        }
        if self.y_min_mm >= self.y_max_mm {
            return Err(Invalid::new(
                "y_min_mm",
                format!("crop box y: min {} ≥ max {}", self.y_min_mm, self.y_max_mm),
            ));
        }
        if self.z_max_mm() <= self.floor_mm {
            return Err(Invalid::new(
                "max_height_mm",
                format!(
                    "crop box: max_height_mm {} is not above floor_mm {}",
                    self.z_max_mm(),
                    self.floor_mm
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_box_is_the_papers() {
        let b = CropBox::default();
        assert!(b.contains(2500.0, 1800.0, 5.1));
        assert!(!b.contains(2500.1, 0.0, 100.0));
        assert!(!b.contains(0.0, -1800.1, 100.0));
        assert!(!b.contains(0.0, 0.0, 5.0), "z = 5 mm is floor");
        assert!(b.validate().is_ok());
    }

    #[test]
    fn bad_boxes_are_rejected_by_name() {
        let b = CropBox {
            x_min_mm: 40000.0,
            ..CropBox::default()
        };
        let e = b.validate().unwrap_err();
        assert!(e.key == "x_min_mm" && e.message.contains("x_min_mm"), "{e}");
        let b = CropBox::centred(5000.0, 3600.0, 5.0, Some(2.0));
        let e = b.validate().unwrap_err();
        assert!(
            e.key == "max_height_mm" && e.message.contains("max_height_mm"),
            "{e}"
        );
    }
}
