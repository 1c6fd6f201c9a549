//! Primitives (box, capped cylinder, sphere, thin rectangle) and the ray
//! casting of one primitive over a screen rectangle.
//!
//! Set-up is nalgebra in f64; the per-pixel loops use f32 on vectors
//! precomputed per primitive (the camera position and rotation in the
//! primitive's own frame), so a ray costs one 3×3 product and a few
//! compares.

use nalgebra::{Isometry3, Matrix3, Point3, Vector2, Vector3};
use pcs_geometry::{Intrinsics, Rgb8};

use super::noise::Shading;

/// A primitive in its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Shape {
    /// Centred on the origin, axis-aligned.
    Box {
        half_mm: Vector3<f64>,
    },
    /// Axis along z, centred on the origin.
    Cylinder {
        radius_mm: f64,
        half_height_mm: f64,
    },
    Sphere {
        radius_mm: f64,
    },
    /// In the z = 0 plane, centred on the origin; seen from both sides.
    Rect {
        half_mm: Vector2<f64>,
    },
}

/// A square (or rectangle) painted on a box's +x face, in that face's
/// (y, z) coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Mark {
    pub centre_mm: [f64; 2],
    pub half_mm: [f64; 2],
    pub colour: Rgb8,
}

/// Colours of a primitive: boxes use `top` (+z), `front` (+x, with the
/// optional mark) and `side` (the rest); cylinders `top` on their +z cap
/// and `side` elsewhere; spheres and rectangles `side`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Paint {
    pub side: Rgb8,
    pub top: Rgb8,
    pub front: Rgb8,
    pub mark: Option<Mark>,
}

impl Paint {
    pub const fn plain(colour: Rgb8) -> Paint {
        Paint {
            side: colour,
            top: colour,
            front: colour,
            mark: None,
        }
    }
}

/// One primitive placed in the field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Part {
    pub shape: Shape,
    pub field_from_part: Isometry3<f64>,
    pub paint: Paint,
    /// IR-absorbing (dark paint): more noise, random dropout. The mark is
    /// never dark.
    pub dark: bool,
    /// The part's surface id in the per-pixel buffers (0 = nothing,
    /// 1 = floor); set by the renderer.
    pub surface: u8,
}

impl Part {
    pub fn new(shape: Shape, field_from_part: Isometry3<f64>, paint: Paint, dark: bool) -> Part {
        Part {
            shape,
            field_from_part,
            paint,
            dark,
            surface: 0,
        }
    }

    /// Corners of the part's bounding box, in field coordinates.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let h = match self.shape {
            Shape::Box { half_mm } => half_mm,
            Shape::Cylinder {
                radius_mm,
                half_height_mm,
            } => Vector3::new(radius_mm, radius_mm, half_height_mm),
            Shape::Sphere { radius_mm } => Vector3::repeat(radius_mm),
            Shape::Rect { half_mm } => Vector3::new(half_mm.x, half_mm.y, 0.0),
        };
        std::array::from_fn(|k| {
            let sign = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            self.field_from_part * Point3::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z)
        })
    }
}

/// Pixels `u0..=u1` × `v0..=v1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Rect {
    pub u0: usize,
    pub u1: usize,
    pub v0: usize,
    pub v1: usize,
}

impl Rect {
    pub fn union(self, other: Rect) -> Rect {
        Rect {
            u0: self.u0.min(other.u0),
            u1: self.u1.max(other.u1),
            v0: self.v0.min(other.v0),
            v1: self.v1.max(other.v1),
        }
    }

    pub fn contains(&self, u: usize, v: usize) -> bool {
        (self.u0..=self.u1).contains(&u) && (self.v0..=self.v1).contains(&v)
    }

    /// The row-major index ranges of the rectangle's rows.
    pub fn rows(self, width: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
        (self.v0..=self.v1).map(move |v| v * width + self.u0..v * width + self.u1 + 1)
    }
}

/// Per-pixel state of the nearest surface: what the depth pass reads.
#[derive(Clone, Debug)]
pub(crate) struct Surfaces {
    /// Camera depth of the nearest surface, `f32::INFINITY` for none.
    pub z_mm: Vec<f32>,
    /// Noise σ of that reading, mm.
    pub sigma_mm: Vec<f32>,
    /// Keep threshold (0 = never reads, 256 = always).
    pub keep: Vec<u16>,
    /// Surface id (0 = nothing).
    pub surface: Vec<u8>,
}

impl Surfaces {
    pub fn empty(pixels: usize) -> Surfaces {
        Surfaces {
            z_mm: vec![f32::INFINITY; pixels],
            sigma_mm: vec![0.0; pixels],
            keep: vec![0; pixels],
            surface: vec![0; pixels],
        }
    }

    /// Copies `rect` of `from` into `self`.
    pub fn copy_rect(&mut self, from: &Surfaces, rect: Rect, width: usize) {
        for row in rect.rows(width) {
            self.z_mm[row.clone()].copy_from_slice(&from.z_mm[row.clone()]);
            self.sigma_mm[row.clone()].copy_from_slice(&from.sigma_mm[row.clone()]);
            self.keep[row.clone()].copy_from_slice(&from.keep[row.clone()]);
            self.surface[row.clone()].copy_from_slice(&from.surface[row]);
        }
    }
}

/// Where casting writes: the nearest-surface state and the colour image.
pub(crate) struct Targets<'a> {
    pub surfaces: &'a mut Surfaces,
    pub colour: &'a mut [Rgb8],
    pub shading: &'a Shading,
}

impl Targets<'_> {
    #[inline]
    pub fn write(&mut self, i: usize, z_mm: f32, colour: Rgb8, hit: Hit) {
        let (sigma, keep) = self.shading.shade(z_mm, hit.cos_incidence, hit.dark);
        self.surfaces.z_mm[i] = z_mm;
        self.surfaces.sigma_mm[i] = sigma;
        self.surfaces.keep[i] = keep;
        self.surfaces.surface[i] = hit.surface;
        self.colour[i] = colour;
    }
}

#[derive(Clone, Copy)]
pub(crate) struct Hit {
    pub cos_incidence: f32,
    pub dark: bool,
    pub surface: u8,
}

/// What the casting functions read: the camera and its per-pixel rays.
pub(crate) struct View<'a> {
    pub width: usize,
    pub height: usize,
    pub intrinsics: Intrinsics,
    pub position_mm: Point3<f64>,
    pub camera_from_field: Isometry3<f64>,
    /// Per pixel, `R · ((u − cx)/fx, (v − cy)/fy, 1)`: a point
    /// `position + t · ray` is at camera depth `t`.
    pub rays: &'a [Vector3<f32>],
    /// Per pixel, `1 / |ray|`.
    pub inverse_ray_norm: &'a [f32],
}

impl View<'_> {
    pub fn full(&self) -> Rect {
        Rect {
            u0: 0,
            u1: self.width - 1,
            v0: 0,
            v1: self.height - 1,
        }
    }

    /// The pixels a convex body with these corners can cover, with one
    /// pixel of margin (so every pixel outside it sees what is behind the
    /// body); `None` if it is wholly behind the camera or off the image.
    pub fn screen_rect(&self, corners: &[Point3<f64>]) -> Option<Rect> {
        let k = &self.intrinsics;
        let (mut u_min, mut u_max) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut v_min, mut v_max) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut behind = 0;
        for corner in corners {
            let p = self.camera_from_field * corner;
            if p.z <= 0.0 {
                behind += 1;
                continue;
            }
            if p.z < 1.0 {
                // Straddles the camera plane: its projection is unbounded.
                return Some(self.full());
            }
            let u = k.fx * p.x / p.z + k.cx;
            let v = k.fy * p.y / p.z + k.cy;
            u_min = u_min.min(u);
            u_max = u_max.max(u);
            v_min = v_min.min(v);
            v_max = v_max.max(v);
        }
        if behind == corners.len() {
            return None;
        }
        if behind > 0 {
            return Some(self.full());
        }
        let (w, h) = (self.width as f64, self.height as f64);
        if u_max < -1.0 || v_max < -1.0 || u_min > w || v_min > h {
            return None;
        }
        let full = self.full();
        let clamp = |x: f64, limit: usize| (x.max(0.0) as usize).min(limit);
        Some(Rect {
            u0: clamp(u_min.floor() - 1.0, full.u1),
            u1: clamp(u_max.ceil() + 1.0, full.u1),
            v0: clamp(v_min.floor() - 1.0, full.v1),
            v1: clamp(v_max.ceil() + 1.0, full.v1),
        })
    }

    /// Casts `part` over its screen rectangle; returns that rectangle.
    pub fn cast(&self, part: &Part, out: &mut Targets) -> Option<Rect> {
        let rect = self.screen_rect(&part.corners())?;
        let part_from_field = part.field_from_part.inverse();
        let local = Local {
            origin: (part_from_field * self.position_mm).coords.cast(),
            rotation: part_from_field
                .rotation
                .to_rotation_matrix()
                .into_inner()
                .cast(),
        };
        match part.shape {
            Shape::Box { half_mm } => self.cast_box(part, half_mm.cast(), &local, rect, out),
            Shape::Cylinder {
                radius_mm,
                half_height_mm,
            } => self.cast_cylinder(
                part,
                radius_mm as f32,
                half_height_mm as f32,
                &local,
                rect,
                out,
            ),
            Shape::Sphere { radius_mm } => {
                self.cast_sphere(part, radius_mm as f32, &local, rect, out)
            }
            Shape::Rect { half_mm } => self.cast_rect(part, half_mm.cast(), &local, rect, out),
        }
        Some(rect)
    }

    /// Ray–box slab test.
    fn cast_box(
        &self,
        part: &Part,
        half: Vector3<f32>,
        local: &Local,
        rect: Rect,
        out: &mut Targets,
    ) {
        let low = -half - local.origin;
        let high = half - local.origin;
        let paint = &part.paint;
        let mark = paint.mark.map(|m| {
            (
                [m.centre_mm[0] as f32, m.centre_mm[1] as f32],
                [m.half_mm[0] as f32, m.half_mm[1] as f32],
                m.colour,
            )
        });
        for row in rect.rows(self.width) {
            for i in row {
                let d = local.rotation * self.rays[i];
                let inverse = d.map(|c| 1.0 / c);
                let t_low = low.component_mul(&inverse);
                let t_high = high.component_mul(&inverse);
                let (axis, t_near) = t_low.inf(&t_high).argmax();
                let t_far = t_low.sup(&t_high).min();
                if t_near > t_far || t_near <= 0.0 || t_near >= out.surfaces.z_mm[i] {
                    continue;
                }
                let mut dark = part.dark;
                let colour = match axis {
                    2 if d.z < 0.0 => paint.top,
                    0 if d.x < 0.0 => match mark {
                        Some((centre, half, colour)) => {
                            let y = local.origin.y + t_near * d.y;
                            let z = local.origin.z + t_near * d.z;
                            if (y - centre[0]).abs() <= half[0] && (z - centre[1]).abs() <= half[1]
                            {
                                dark = false;
                                colour
                            } else {
                                paint.front
                            }
                        }
                        None => paint.front,
                    },
                    _ => paint.side,
                };
                let hit = Hit {
                    cos_incidence: d[axis].abs() * self.inverse_ray_norm[i],
                    dark,
                    surface: part.surface,
                };
                out.write(i, t_near, colour, hit);
            }
        }
    }

    /// Ray–capped-cylinder test (the camera is never inside a part).
    fn cast_cylinder(
        &self,
        part: &Part,
        radius: f32,
        half_height: f32,
        local: &Local,
        rect: Rect,
        out: &mut Targets,
    ) {
        let o = local.origin;
        // Only the cap facing the camera can be hit first.
        let cap_z = if o.z > 0.0 { half_height } else { -half_height };
        let cap_colour = if o.z > 0.0 {
            part.paint.top
        } else {
            part.paint.side
        };
        for row in rect.rows(self.width) {
            for i in row {
                let d = local.rotation * self.rays[i];
                let mut best = out.surfaces.z_mm[i];
                let mut hit: Option<(Rgb8, f32)> = None;
                let a = d.x * d.x + d.y * d.y;
                if a > 0.0 {
                    // Solve about the ray's closest approach to the axis: in
                    // f32, b² − ac from the camera position would cancel.
                    let t_closest = -(o.x * d.x + o.y * d.y) / a;
                    let (mx, my) = (o.x + t_closest * d.x, o.y + t_closest * d.y);
                    let inside = radius * radius - (mx * mx + my * my);
                    let t = t_closest - (inside.max(0.0) / a).sqrt();
                    if inside >= 0.0 && t > 0.0 && t < best && (o.z + t * d.z).abs() <= half_height
                    {
                        let (x, y) = (o.x + t * d.x, o.y + t * d.y);
                        best = t;
                        hit = Some((part.paint.side, (x * d.x + y * d.y).abs() / radius));
                    }
                }
                if d.z != 0.0 {
                    let t = (cap_z - o.z) / d.z;
                    let (x, y) = (o.x + t * d.x, o.y + t * d.y);
                    if t > 0.0 && t < best && x * x + y * y <= radius * radius {
                        best = t;
                        hit = Some((cap_colour, d.z.abs()));
                    }
                }
                if let Some((colour, cos_times_norm)) = hit {
                    let hit = Hit {
                        cos_incidence: cos_times_norm * self.inverse_ray_norm[i],
                        dark: part.dark,
                        surface: part.surface,
                    };
                    out.write(i, best, colour, hit);
                }
            }
        }
    }

    fn cast_sphere(&self, part: &Part, radius: f32, local: &Local, rect: Rect, out: &mut Targets) {
        let o = local.origin;
        for row in rect.rows(self.width) {
            for i in row {
                let d = local.rotation * self.rays[i];
                let a = d.norm_squared();
                // About the closest approach, as for the cylinder.
                let t_closest = -o.dot(&d) / a;
                let inside = radius * radius - (o + d * t_closest).norm_squared();
                if inside < 0.0 {
                    continue;
                }
                let t = t_closest - (inside / a).sqrt();
                if t <= 0.0 || t >= out.surfaces.z_mm[i] {
                    continue;
                }
                let p = o + d * t;
                let hit = Hit {
                    cos_incidence: p.dot(&d).abs() / radius * self.inverse_ray_norm[i],
                    dark: part.dark,
                    surface: part.surface,
                };
                out.write(i, t, part.paint.side, hit);
            }
        }
    }

    fn cast_rect(
        &self,
        part: &Part,
        half: Vector2<f32>,
        local: &Local,
        rect: Rect,
        out: &mut Targets,
    ) {
        let o = local.origin;
        for row in rect.rows(self.width) {
            for i in row {
                let d = local.rotation * self.rays[i];
                if d.z == 0.0 {
                    continue;
                }
                let t = -o.z / d.z;
                if t <= 0.0 || t >= out.surfaces.z_mm[i] {
                    continue;
                }
                let (x, y) = (o.x + t * d.x, o.y + t * d.y);
                if x.abs() > half.x || y.abs() > half.y {
                    continue;
                }
                let hit = Hit {
                    cos_incidence: d.z.abs() * self.inverse_ray_norm[i],
                    dark: part.dark,
                    surface: part.surface,
                };
                out.write(i, t, part.paint.side, hit);
            }
        }
    }
}

/// The camera in a part's frame.
struct Local {
    origin: Vector3<f32>,
    rotation: Matrix3<f32>,
}
