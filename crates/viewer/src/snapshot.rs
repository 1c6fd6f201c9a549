//! A top-down picture of a cloud over the field, painted to scale: for
//! reports and tests, and the viewer's `/snapshot.png`.

use pcs_wire::WirePoint;

use crate::field::{self, FloorPaint};

const BACKGROUND: [u8; 3] = [24, 26, 30];
const CARPET: [u8; 3] = [32, 78, 44];
const LINE: [u8; 3] = [225, 225, 225];

/// What to draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnapshotOptions {
    /// Image width in pixels; the height follows from the crop box's shape.
    pub width_px: u32,
    /// Side of the square drawn per point, pixels.
    pub point_px: u32,
}

impl Default for SnapshotOptions {
    fn default() -> Self {
        Self {
            width_px: 1200,
            point_px: 3,
        }
    }
}

/// An RGB image, row-major, top row first.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        let p = self.rgb.get(i..i + 3)?;
        Some([p[0], p[1], p[2]])
    }

    pub fn to_png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&self.rgb)?;
        writer.finish()?;
        Ok(out)
    }
}

/// The view: the crop box and a margin, x to the right, y up.
struct View {
    x_min_mm: f64,
    y_max_mm: f64,
    mm_per_px: f64,
}

impl View {
    fn new(width_px: u32) -> (View, u32) {
        let margin_mm = 200.0;
        let length = f64::from(pcs_geometry::CropBox::DEFAULT_LENGTH_MM) + 2.0 * margin_mm;
        let width = f64::from(pcs_geometry::CropBox::DEFAULT_WIDTH_MM) + 2.0 * margin_mm;
        let mm_per_px = length / f64::from(width_px);
        let height_px = (width / mm_per_px).round().max(1.0) as u32;
        (
            View {
                x_min_mm: -length / 2.0,
                y_max_mm: width / 2.0,
                mm_per_px,
            },
            height_px,
        )
    }

    fn field_of_pixel_centre(&self, px: u32, py: u32) -> (f64, f64) {
        (
            self.x_min_mm + (f64::from(px) + 0.5) * self.mm_per_px,
            self.y_max_mm - (f64::from(py) + 0.5) * self.mm_per_px,
        )
    }

    fn pixel_of_field(&self, x_mm: f64, y_mm: f64) -> (i64, i64) {
        (
            ((x_mm - self.x_min_mm) / self.mm_per_px).floor() as i64,
            ((self.y_max_mm - y_mm) / self.mm_per_px).floor() as i64,
        )
    }
}

/// Paints the field, then the points by their real colour, lowest first so
/// what stands higher stays visible from above.
pub fn render_top_down<'a>(
    points: impl IntoIterator<Item = &'a WirePoint>,
    options: &SnapshotOptions,
) -> Image {
    let width = options.width_px.clamp(16, 8192);
    let (view, height) = View::new(width);
    let mut rgb = Vec::with_capacity(width as usize * height as usize * 3);
    for py in 0..height {
        for px in 0..width {
            let (x, y) = view.field_of_pixel_centre(px, py);
            rgb.extend_from_slice(&match field::FIELD.floor_paint(x, y) {
                FloorPaint::Outside => BACKGROUND,
                FloorPaint::Carpet => CARPET,
                FloorPaint::Line => LINE,
            });
        }
    }
    let mut image = Image { width, height, rgb };

    let mut sorted: Vec<&WirePoint> = points.into_iter().collect();
    sorted.sort_by_key(|p| p.z_mm);
    let side = i64::from(options.point_px.clamp(1, 32));
    for p in sorted {
        let (cx, cy) = view.pixel_of_field(f64::from(p.x_mm), f64::from(p.y_mm));
        let colour = p.rgb();
        for py in cy - side / 2..cy - side / 2 + side {
            for px in cx - side / 2..cx - side / 2 + side {
                put(&mut image, px, py, colour);
            }
        }
    }
    image
}

fn put(image: &mut Image, x: i64, y: i64, colour: [u8; 3]) {
    if x < 0 || y < 0 || x >= i64::from(image.width) || y >= i64::from(image.height) {
        return;
    }
    let i = (y as usize * image.width as usize + x as usize) * 3;
    if let Some(p) = image.rgb.get_mut(i..i + 3) {
        p.copy_from_slice(&colour);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_and_points_land_where_they_belong() {
        let red = WirePoint::from_mm_f32(1000.0, 500.0, 300.0, [255, 0, 0]);
        let blue_below = WirePoint::from_mm_f32(1000.0, 500.0, 100.0, [0, 0, 255]);
        let image = render_top_down(
            [&red, &blue_below],
            &SnapshotOptions {
                width_px: 540,
                point_px: 3,
            },
        );
        // 5400 mm over 540 px: 10 mm a pixel; 4000 mm tall.
        assert_eq!((image.width, image.height), (540, 400));
        // x = 1000, y = 500 → column 370, row 150; the higher point wins.
        assert_eq!(image.pixel(370, 150), Some([255, 0, 0]));
        // Centre line (x = 0 → column 270) near y = −1000 (row 300).
        assert_eq!(image.pixel(270, 300), Some(LINE));
        assert_eq!(image.pixel(100, 300), Some(CARPET));
        assert_eq!(image.pixel(2, 2), Some(BACKGROUND));
        let png = image.to_png().unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
