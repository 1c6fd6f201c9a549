//! The in-memory cloud every reader produces and every writer takes.

/// One point: coordinates in the file's unit (metres for PCL and Open3D
/// files and for [`crate::depth_to_cloud`]) and an optional colour.
///
/// A missing point of an organized cloud has NaN coordinates (PCL's
/// convention), and keeps whatever colour the file had for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    /// `[r, g, b]`; `None` when the file has no colour.
    pub rgb: Option<[u8; 3]>,
}

impl Point {
    /// A point without colour.
    pub const fn new(x: f32, y: f32, z: f32) -> Self {
        Point { x, y, z, rgb: None }
    }

    /// A point with colour.
    pub const fn with_rgb(x: f32, y: f32, z: f32, rgb: [u8; 3]) -> Self {
        Point {
            x,
            y,
            z,
            rgb: Some(rgb),
        }
    }

    /// A missing point of an organized cloud: NaN coordinates.
    pub const fn missing(rgb: Option<[u8; 3]>) -> Self {
        Point {
            x: f32::NAN,
            y: f32::NAN,
            z: f32::NAN,
            rgb,
        }
    }

    /// True when all three coordinates are finite (PCL's `isFinite`).
    pub fn is_valid(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }

    /// Equality that treats NaN as equal to NaN and compares bit patterns
    /// otherwise; what a round trip through a file must preserve.
    pub fn bits_eq(&self, other: &Point) -> bool {
        fn same(a: f32, b: f32) -> bool {
            (a.is_nan() && b.is_nan()) || a.to_bits() == b.to_bits()
        }
        same(self.x, other.x)
            && same(self.y, other.y)
            && same(self.z, other.z)
            && self.rgb == other.rgb
    }
}

/// A point cloud, organized (an image of points, `height > 1`, row-major,
/// row `v` then column `u`) or unorganized (`height == 1`).
///
/// Invariant kept by every reader: `points.len() == width * height`.
/// Writers check it ([`PointCloud::check_shape`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    pub width: u32,
    pub height: u32,
    pub points: Vec<Point>,
}

/// A cloud whose `points` do not fill `width × height`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cloud has {points} points but width × height = {width} × {height}")]
pub struct CloudShapeError {
    pub points: usize,
    pub width: u32,
    pub height: u32,
}

impl PointCloud {
    /// An unorganized cloud (`height == 1`) of these points.
    ///
    /// More than `u32::MAX` points cannot be described by PCD's `WIDTH`;
    /// such a cloud gets `width == u32::MAX` and fails [`Self::check_shape`].
    pub fn unorganized(points: Vec<Point>) -> Self {
        PointCloud {
            width: u32::try_from(points.len()).unwrap_or(u32::MAX),
            height: 1,
            points,
        }
    }

    /// True for an image-like cloud (`height > 1`), as PCL's `isOrganized`.
    pub fn is_organized(&self) -> bool {
        self.height > 1
    }

    /// True when any point has a colour.
    pub fn has_colour(&self) -> bool {
        self.points.iter().any(|p| p.rgb.is_some())
    }

    /// The point at column `u`, row `v` of an organized cloud (row 0 of an
    /// unorganized one); `None` outside the cloud.
    pub fn at(&self, u: u32, v: u32) -> Option<&Point> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let index = (v as usize)
            .checked_mul(self.width as usize)?
            .checked_add(u as usize)?;
        self.points.get(index)
    }

    /// The points with finite coordinates.
    pub fn valid_points(&self) -> impl Iterator<Item = &Point> {
        self.points.iter().filter(|p| p.is_valid())
    }

    /// Checks `points.len() == width * height`.
    pub fn check_shape(&self) -> Result<(), CloudShapeError> {
        let expected = u64::from(self.width) * u64::from(self.height);
        if self.points.len() as u64 == expected {
            Ok(())
        } else {
            Err(CloudShapeError {
                points: self.points.len(),
                width: self.width,
                height: self.height,
            })
        }
    }
}
