//! A cheap, deterministic simulated Kinect v2 looking at an SSL Humanoid
//! field.
//!
//! The scene, in field coordinates (mm, origin at the field centre, z up, x
//! along the goal-to-goal line):
//! - the floor `z = 0`, extending without end: green carpet with white
//!   50 mm lines (the 4050 × 3025 playing-area border, the centre line and
//!   the 500 mm centre circle), a darker green outside the border;
//! - two white goals just outside the goal lines (40 mm posts 600 mm high,
//!   1200 mm apart inside, and a crossbar);
//! - six robot-sized boxes walking on fixed ellipses (three yellow, three
//!   blue; three of 260 × 140 × 170 and three of 350 × 160 × 190 mm), dark
//!   bodies with a lighter front face and a team-coloured top;
//! - a 60 mm orange ball rolling on a 1500 × 1000 mm ellipse round the centre.
//!
//! Everything moving is a function of the frame index alone (scene time =
//! index / 30 s), so any frame can be rendered in any order with the same
//! bytes as a result. There is no noise: a depth pixel deprojected with the
//! pinhole model of [`Intrinsics`] lands on the surface to within the
//! millimetre rounding of the reading.
//!
//! Cost: [`SimulatedKinect::new`] precomputes every pixel's ray in field
//! coordinates and the static background (floor and goals); a
//! [`SimulatedKinect::render`] copies the background and ray-casts only the
//! pixels inside each moving object's projected bounding rectangle. It does
//! not allocate.

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use pcs_frame::{CameraPose, Intrinsics, MAX_PIXELS, Rgb8};

/// Length of the playing area along x (goal line to goal line), mm.
pub const FIELD_LENGTH_MM: f64 = 4050.0;
/// Width of the playing area along y (touch line to touch line), mm.
pub const FIELD_WIDTH_MM: f64 = 3025.0;
/// Width of every painted line, mm (lines lie inside the area they bound).
pub const LINE_WIDTH_MM: f64 = 50.0;
/// Radius of the centre circle (to the middle of its line), mm.
pub const CENTRE_CIRCLE_RADIUS_MM: f64 = 500.0;
/// Radius of the ball, mm.
pub const BALL_RADIUS_MM: f64 = 30.0;
/// Nearest reading the sensor gives, mm; a nearer first surface reads 0.
pub const MIN_DEPTH_MM: u16 = 500;
/// Farthest reading the sensor gives, mm; a farther first surface reads 0.
pub const MAX_DEPTH_MM: u16 = 8000;

/// The colours the simulator paints.
pub mod palette {
    use pcs_frame::Rgb8;

    pub const CARPET: Rgb8 = Rgb8::new(40, 130, 50);
    pub const CARPET_OUTSIDE: Rgb8 = Rgb8::new(35, 110, 45);
    pub const LINE: Rgb8 = Rgb8::new(235, 235, 235);
    pub const GOAL: Rgb8 = Rgb8::new(235, 235, 235);
    pub const ROBOT_BODY: Rgb8 = Rgb8::new(50, 50, 55);
    /// The face a robot heads toward, so its heading shows.
    pub const ROBOT_FRONT: Rgb8 = Rgb8::new(120, 120, 130);
    pub const YELLOW_TOP: Rgb8 = Rgb8::new(230, 210, 30);
    pub const BLUE_TOP: Rgb8 = Rgb8::new(30, 80, 220);
    pub const BALL: Rgb8 = Rgb8::new(255, 120, 0);
    /// Pixels whose ray hits nothing (above the horizon).
    pub const NO_SURFACE: Rgb8 = Rgb8::new(0, 0, 0);
}

/// A robot's team, shown by the colour of its top face.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Team {
    Yellow,
    Blue,
}

impl Team {
    pub fn top_colour(self) -> Rgb8 {
        match self {
            Team::Yellow => palette::YELLOW_TOP,
            Team::Blue => palette::BLUE_TOP,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObjectKind {
    Robot { team: Team },
    Ball,
}

/// A moving object of the scene at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneObject {
    pub kind: ObjectKind,
    /// Centre of the box (robots: half the height above the floor) or of the
    /// sphere (the ball: 30 mm above the floor).
    pub centre_mm: Point3<f64>,
    /// Direction of travel, anticlockwise from field +x about field +z. A
    /// robot's length (its box x axis) points this way.
    pub heading_rad: f64,
    /// Length (along the heading) × width × height; the ball's is its
    /// diameter three times.
    pub size_mm: Vector3<f64>,
}

impl SceneObject {
    /// The object's own frame (x along the heading, z up, origin at the
    /// centre) in field coordinates.
    pub fn field_from_object(&self) -> Isometry3<f64> {
        Isometry3::new(self.centre_mm.coords, Vector3::z() * self.heading_rad)
    }
}

/// A smooth closed path: `centre + (rx·cos φ, ry·sin φ)`, `φ = phase + ω·t`.
struct EllipsePath {
    centre: [f64; 2],
    radii: [f64; 2],
    omega_rad_s: f64,
    phase_rad: f64,
}

impl EllipsePath {
    /// Position on the floor and heading (along the velocity) at `t_s`.
    fn at(&self, t_s: f64) -> ([f64; 2], f64) {
        let phi = self.phase_rad + self.omega_rad_s * t_s;
        let (s, c) = phi.sin_cos();
        let [rx, ry] = self.radii;
        let position = [self.centre[0] + rx * c, self.centre[1] + ry * s];
        let velocity = [-rx * s * self.omega_rad_s, ry * c * self.omega_rad_s];
        (position, velocity[1].atan2(velocity[0]))
    }
}

struct RobotSpec {
    team: Team,
    size_mm: [f64; 3],
    path: EllipsePath,
}

const SMALL_ROBOT_MM: [f64; 3] = [260.0, 140.0, 170.0];
const LARGE_ROBOT_MM: [f64; 3] = [350.0, 160.0, 190.0];

/// Two rows of three robots at y = ±1000, each on its own ellipse; the paths
/// keep clear of each other, of the ball's path and of the field border
/// (the `objects_never_overlap_and_stay_on_the_field` test checks it).
const ROBOTS: [RobotSpec; 6] = [
    RobotSpec {
        team: Team::Yellow,
        size_mm: SMALL_ROBOT_MM,
        path: EllipsePath {
            centre: [-1350.0, 1000.0],
            radii: [400.0, 250.0],
            omega_rad_s: 0.9,
            phase_rad: 0.0,
        },
    },
    RobotSpec {
        team: Team::Yellow,
        size_mm: SMALL_ROBOT_MM,
        path: EllipsePath {
            centre: [0.0, -1000.0],
            radii: [380.0, 230.0],
            omega_rad_s: -0.75,
            phase_rad: 1.3,
        },
    },
    RobotSpec {
        team: Team::Yellow,
        size_mm: LARGE_ROBOT_MM,
        path: EllipsePath {
            centre: [1350.0, 1000.0],
            radii: [400.0, 250.0],
            omega_rad_s: 0.65,
            phase_rad: 2.6,
        },
    },
    RobotSpec {
        team: Team::Blue,
        size_mm: LARGE_ROBOT_MM,
        path: EllipsePath {
            centre: [-1350.0, -1000.0],
            radii: [400.0, 250.0],
            omega_rad_s: -0.8,
            phase_rad: 4.0,
        },
    },
    RobotSpec {
        team: Team::Blue,
        size_mm: LARGE_ROBOT_MM,
        path: EllipsePath {
            centre: [0.0, 1000.0],
            radii: [380.0, 240.0],
            omega_rad_s: 0.7,
            phase_rad: 5.1,
        },
    },
    RobotSpec {
        team: Team::Blue,
        size_mm: SMALL_ROBOT_MM,
        path: EllipsePath {
            centre: [1350.0, -1000.0],
            radii: [400.0, 250.0],
            omega_rad_s: 1.0,
            phase_rad: 0.7,
        },
    },
];

/// 1500 × 1000 mm round the centre at about 0.8 m/s.
const BALL_PATH: EllipsePath = EllipsePath {
    centre: [0.0, 0.0],
    radii: [750.0, 500.0],
    omega_rad_s: 1.25,
    phase_rad: 0.3,
};

const OBJECT_COUNT: usize = ROBOTS.len() + 1;

/// The moving objects at a frame: the six robots in a fixed order, then the
/// ball.
fn scene_at(frame_index: u64) -> [SceneObject; OBJECT_COUNT] {
    let t_s = frame_index as f64 / SimulatedKinect::FPS;
    let ball = {
        let ([x, y], heading_rad) = BALL_PATH.at(t_s);
        SceneObject {
            kind: ObjectKind::Ball,
            centre_mm: Point3::new(x, y, BALL_RADIUS_MM),
            heading_rad,
            size_mm: Vector3::repeat(2.0 * BALL_RADIUS_MM),
        }
    };
    let mut objects = [ball; OBJECT_COUNT];
    for (object, robot) in objects.iter_mut().zip(&ROBOTS) {
        let ([x, y], heading_rad) = robot.path.at(t_s);
        let size_mm = Vector3::from(robot.size_mm);
        *object = SceneObject {
            kind: ObjectKind::Robot { team: robot.team },
            centre_mm: Point3::new(x, y, size_mm.z / 2.0),
            heading_rad,
            size_mm,
        };
    }
    objects
}

/// An oriented box and its paint.
struct BoxShape {
    field_from_box: Isometry3<f64>,
    half_mm: Vector3<f64>,
    top: Rgb8,
    side: Rgb8,
    /// The +x face.
    front: Rgb8,
}

impl BoxShape {
    fn robot(object: &SceneObject, team: Team) -> BoxShape {
        BoxShape {
            field_from_box: object.field_from_object(),
            half_mm: object.size_mm / 2.0,
            top: team.top_colour(),
            side: palette::ROBOT_BODY,
            front: palette::ROBOT_FRONT,
        }
    }

    fn goal_part(centre_mm: Vector3<f64>, size_mm: Vector3<f64>) -> BoxShape {
        BoxShape {
            field_from_box: Isometry3::translation(centre_mm.x, centre_mm.y, centre_mm.z),
            half_mm: size_mm / 2.0,
            top: palette::GOAL,
            side: palette::GOAL,
            front: palette::GOAL,
        }
    }

    fn corners(&self) -> [Point3<f64>; 8] {
        let h = self.half_mm;
        std::array::from_fn(|k| {
            let sign = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            self.field_from_box * Point3::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z)
        })
    }
}

const GOAL_POST_MM: f64 = 40.0;
const GOAL_HEIGHT_MM: f64 = 600.0;
const GOAL_INNER_WIDTH_MM: f64 = 1200.0;

/// Two posts and a crossbar at each end, their field-side faces on the goal
/// line's outer edge.
fn goal_boxes() -> [BoxShape; 6] {
    let x = FIELD_LENGTH_MM / 2.0 + GOAL_POST_MM / 2.0;
    let post_y = (GOAL_INNER_WIDTH_MM + GOAL_POST_MM) / 2.0;
    let post_height = GOAL_HEIGHT_MM - GOAL_POST_MM;
    let post = Vector3::new(GOAL_POST_MM, GOAL_POST_MM, post_height);
    let bar = Vector3::new(
        GOAL_POST_MM,
        GOAL_INNER_WIDTH_MM + 2.0 * GOAL_POST_MM,
        GOAL_POST_MM,
    );
    let bar_z = GOAL_HEIGHT_MM - GOAL_POST_MM / 2.0;
    std::array::from_fn(|k| {
        let side = if k < 3 { 1.0 } else { -1.0 };
        match k % 3 {
            0 => BoxShape::goal_part(Vector3::new(side * x, post_y, post_height / 2.0), post),
            1 => BoxShape::goal_part(Vector3::new(side * x, -post_y, post_height / 2.0), post),
            _ => BoxShape::goal_part(Vector3::new(side * x, 0.0, bar_z), bar),
        }
    })
}

/// The paint on the floor at a field position.
fn floor_colour(x_mm: f64, y_mm: f64) -> Rgb8 {
    let half_length = FIELD_LENGTH_MM / 2.0;
    let half_width = FIELD_WIDTH_MM / 2.0;
    let (ax, ay) = (x_mm.abs(), y_mm.abs());
    if ax > half_length || ay > half_width {
        return palette::CARPET_OUTSIDE;
    }
    let border = ax >= half_length - LINE_WIDTH_MM || ay >= half_width - LINE_WIDTH_MM;
    let centre_line = ax <= LINE_WIDTH_MM / 2.0;
    let circle = (x_mm.hypot(y_mm) - CENTRE_CIRCLE_RADIUS_MM).abs() <= LINE_WIDTH_MM / 2.0;
    if border || centre_line || circle {
        palette::LINE
    } else {
        palette::CARPET
    }
}

/// The sensor's reading of a first surface at camera depth `z_mm`.
fn reading(z_mm: f64) -> u16 {
    let z = z_mm.round();
    if (f64::from(MIN_DEPTH_MM)..=f64::from(MAX_DEPTH_MM)).contains(&z) {
        z as u16
    } else {
        0
    }
}

/// Pixels `u0..=u1` × `v0..=v1`.
#[derive(Clone, Copy, Debug)]
struct Rect {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
}

/// What the casting functions read: the camera and its per-pixel rays.
struct View<'a> {
    width: usize,
    height: usize,
    intrinsics: Intrinsics,
    position_mm: Point3<f64>,
    camera_from_field: Isometry3<f64>,
    /// Per pixel, `R · ((u − cx)/fx, (v − cy)/fy, 1)`: a point `position +
    /// t · ray` is at camera depth `t`.
    rays: &'a [Vector3<f32>],
}

/// What the casting functions write: the nearest surface so far per pixel
/// (`f32::INFINITY` for none) and the sensor's output.
struct Targets<'a> {
    z_mm: &'a mut [f32],
    depth_mm: &'a mut [u16],
    colour: &'a mut [Rgb8],
}

impl Targets<'_> {
    #[inline]
    fn write(&mut self, i: usize, z_mm: f32, colour: Rgb8) {
        self.z_mm[i] = z_mm;
        self.depth_mm[i] = reading(f64::from(z_mm));
        self.colour[i] = colour;
    }
}

impl View<'_> {
    /// The pixels a convex body with these corners can cover; `None` if it is
    /// wholly behind the camera or outside the image.
    fn screen_rect(&self, corners: &[Point3<f64>; 8]) -> Option<Rect> {
        let k = &self.intrinsics;
        let full = Rect {
            u0: 0,
            u1: self.width - 1,
            v0: 0,
            v1: self.height - 1,
        };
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
                return Some(full);
            }
            let u = k.fx * p.x / p.z + k.cx;
            let v = k.fy * p.y / p.z + k.cy;
            u_min = u_min.min(u);
            u_max = u_max.max(u);
            v_min = v_min.min(v);
            v_max = v_max.max(v);
        }
        match behind {
            8 => return None,
            0 => {}
            _ => return Some(full),
        }
        // A pixel's ray passes through its integer (u, v); one pixel of margin.
        let (w, h) = (self.width as f64, self.height as f64);
        if u_max < -1.0 || v_max < -1.0 || u_min > w || v_min > h {
            return None;
        }
        let clamp = |x: f64, limit: usize| (x.max(0.0) as usize).min(limit);
        Some(Rect {
            u0: clamp(u_min.floor() - 1.0, full.u1),
            u1: clamp(u_max.ceil() + 1.0, full.u1),
            v0: clamp(v_min.floor() - 1.0, full.v1),
            v1: clamp(v_max.ceil() + 1.0, full.v1),
        })
    }

    /// Ray–oriented-box slab test over `rect`, in the box's frame.
    fn cast_box(&self, shape: &BoxShape, rect: Rect, out: &mut Targets) {
        let box_from_field = shape.field_from_box.inverse();
        let origin: Vector3<f32> = (box_from_field * self.position_mm).coords.cast();
        let rotation: Matrix3<f32> = box_from_field
            .rotation
            .to_rotation_matrix()
            .into_inner()
            .cast();
        let half: Vector3<f32> = shape.half_mm.cast();
        let low = -half - origin;
        let high = half - origin;
        for v in rect.v0..=rect.v1 {
            let row = v * self.width;
            for i in row + rect.u0..=row + rect.u1 {
                let d = rotation * self.rays[i];
                let inverse = d.map(|c| 1.0 / c);
                let t_low = low.component_mul(&inverse);
                let t_high = high.component_mul(&inverse);
                let (axis, t_near) = t_low.inf(&t_high).argmax();
                let t_far = t_low.sup(&t_high).min();
                if t_near > t_far || t_near <= 0.0 || t_near >= out.z_mm[i] {
                    continue;
                }
                let colour = match axis {
                    2 if d.z < 0.0 => shape.top,
                    0 if d.x < 0.0 => shape.front,
                    _ => shape.side,
                };
                out.write(i, t_near, colour);
            }
        }
    }

    /// Ray–sphere test over `rect`.
    fn cast_sphere(
        &self,
        centre_mm: Point3<f64>,
        radius_mm: f64,
        colour: Rgb8,
        rect: Rect,
        out: &mut Targets,
    ) {
        let origin = self.position_mm - centre_mm;
        let c = origin.norm_squared() - radius_mm * radius_mm;
        for v in rect.v0..=rect.v1 {
            let row = v * self.width;
            for i in row + rect.u0..=row + rect.u1 {
                let d: Vector3<f64> = self.rays[i].cast();
                let a = d.norm_squared();
                let b = origin.dot(&d);
                let discriminant = b * b - a * c;
                if discriminant < 0.0 {
                    continue;
                }
                let t = ((-b - discriminant.sqrt()) / a) as f32;
                if t <= 0.0 || t >= out.z_mm[i] {
                    continue;
                }
                out.write(i, t, colour);
            }
        }
    }
}

/// A simulated Kinect v2 at a fixed pose, rendering the moving scene.
pub struct SimulatedKinect {
    intrinsics: Intrinsics,
    pose: CameraPose,
    camera_from_field: Isometry3<f64>,
    width: usize,
    height: usize,
    rays: Vec<Vector3<f32>>,
    background_z_mm: Vec<f32>,
    background_depth_mm: Vec<u16>,
    background_colour: Vec<Rgb8>,
    /// Scratch z-buffer, valid only inside the current frame's object
    /// rectangles.
    z_mm: Vec<f32>,
}

impl SimulatedKinect {
    pub const FPS: f64 = 30.0;

    /// The paper's four camera positions (mm): 1 = (2800, 2000, 1000),
    /// 2 = (−2900, 1700, 1100), 3 = (−2800, −2100, 1000),
    /// 4 = (2800, −2000, 1100), each looking at the field origin, with Kinect
    /// v2 intrinsics. `None` for other ids.
    pub fn paper_camera(camera_id: u16) -> Option<SimulatedKinect> {
        let position = match camera_id {
            1 => Point3::new(2800.0, 2000.0, 1000.0),
            2 => Point3::new(-2900.0, 1700.0, 1100.0),
            3 => Point3::new(-2800.0, -2100.0, 1000.0),
            4 => Point3::new(2800.0, -2000.0, 1100.0),
            _ => return None,
        };
        let pose = CameraPose::looking_at(position, Point3::origin());
        Some(SimulatedKinect::new(Intrinsics::KINECT_V2, pose))
    }

    /// A camera of any pose and intrinsics.
    ///
    /// # Panics
    /// If the image is empty or larger than `MAX_PIXELS` (640 × 480), or a
    /// focal length is not positive and finite.
    pub fn new(intrinsics: Intrinsics, pose: CameraPose) -> SimulatedKinect {
        let (width, height) = (intrinsics.width as usize, intrinsics.height as usize);
        let pixels = width * height;
        assert!(
            pixels > 0 && pixels <= MAX_PIXELS,
            "simulated image {width}×{height} must have 1..={MAX_PIXELS} pixels"
        );
        assert!(
            [intrinsics.fx, intrinsics.fy]
                .iter()
                .all(|f| f.is_finite() && *f > 0.0),
            "focal lengths must be positive: {intrinsics:?}"
        );
        let rotation = pose.rotation();
        let position = pose.position_mm();

        let mut rays = Vec::with_capacity(pixels);
        let mut background_z_mm = vec![f32::INFINITY; pixels];
        let mut background_depth_mm = vec![0; pixels];
        let mut background_colour = vec![palette::NO_SURFACE; pixels];
        for v in 0..height {
            for u in 0..width {
                let ray_camera = Vector3::new(
                    (u as f64 - intrinsics.cx) / intrinsics.fx,
                    (v as f64 - intrinsics.cy) / intrinsics.fy,
                    1.0,
                );
                let ray = rotation * ray_camera;
                rays.push(ray.cast::<f32>());
                // The floor z = 0.
                let t = -position.z / ray.z;
                if t.is_finite() && t > 0.0 {
                    let hit = position + ray * t;
                    let i = v * width + u;
                    background_z_mm[i] = t as f32;
                    background_depth_mm[i] = reading(t);
                    background_colour[i] = floor_colour(hit.x, hit.y);
                }
            }
        }

        let mut camera = SimulatedKinect {
            intrinsics,
            pose,
            camera_from_field: pose.field_from_camera.inverse(),
            width,
            height,
            rays,
            background_z_mm,
            background_depth_mm,
            background_colour,
            z_mm: vec![f32::INFINITY; pixels],
        };
        let view = View {
            width,
            height,
            intrinsics,
            position_mm: position,
            camera_from_field: camera.camera_from_field,
            rays: &camera.rays,
        };
        let mut background = Targets {
            z_mm: &mut camera.background_z_mm,
            depth_mm: &mut camera.background_depth_mm,
            colour: &mut camera.background_colour,
        };
        for goal in &goal_boxes() {
            if let Some(rect) = view.screen_rect(&goal.corners()) {
                view.cast_box(goal, rect, &mut background);
            }
        }
        camera
    }

    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// The true calibration (the pose the images are rendered from).
    pub fn pose(&self) -> CameraPose {
        self.pose
    }

    /// Renders frame `frame_index` (scene time `frame_index / FPS` s) into
    /// row-major buffers: `depth_mm[v·width + u]` is the camera-z in mm,
    /// rounded, of the first surface on the ray through pixel (u, v), or 0 if
    /// there is none or it lies outside 500..=8000 mm; `colour` is that
    /// surface's paint (black where the ray hits nothing).
    ///
    /// Deterministic: the same index gives the same bytes whatever was
    /// rendered before.
    ///
    /// # Panics
    /// If a buffer's length is not exactly `width · height`.
    pub fn render(&mut self, frame_index: u64, depth_mm: &mut [u16], colour: &mut [Rgb8]) {
        let pixels = self.width * self.height;
        assert_eq!(depth_mm.len(), pixels, "depth buffer length");
        assert_eq!(colour.len(), pixels, "colour buffer length");
        depth_mm.copy_from_slice(&self.background_depth_mm);
        colour.copy_from_slice(&self.background_colour);

        let view = View {
            width: self.width,
            height: self.height,
            intrinsics: self.intrinsics,
            position_mm: self.pose.position_mm(),
            camera_from_field: self.camera_from_field,
            rays: &self.rays,
        };
        let objects = scene_at(frame_index);
        let rects = objects.map(|object| {
            let corners = match object.kind {
                ObjectKind::Robot { team } => BoxShape::robot(&object, team).corners(),
                ObjectKind::Ball => {
                    let r = BALL_RADIUS_MM;
                    std::array::from_fn(|k| {
                        let sign = |bit: usize| if k & bit == 0 { -r } else { r };
                        object.centre_mm + Vector3::new(sign(1), sign(2), sign(4))
                    })
                }
            };
            view.screen_rect(&corners)
        });
        // Seed the z-buffer from the background wherever an object may land
        // (before any casting, so overlapping rectangles stay consistent).
        for rect in rects.iter().flatten() {
            for v in rect.v0..=rect.v1 {
                let row = v * self.width;
                let span = row + rect.u0..=row + rect.u1;
                self.z_mm[span.clone()].copy_from_slice(&self.background_z_mm[span]);
            }
        }
        let mut out = Targets {
            z_mm: &mut self.z_mm,
            depth_mm,
            colour,
        };
        for (object, rect) in objects.iter().zip(rects) {
            let Some(rect) = rect else { continue };
            match object.kind {
                ObjectKind::Robot { team } => {
                    view.cast_box(&BoxShape::robot(object, team), rect, &mut out)
                }
                ObjectKind::Ball => view.cast_sphere(
                    object.centre_mm,
                    BALL_RADIUS_MM,
                    palette::BALL,
                    rect,
                    &mut out,
                ),
            }
        }
    }

    /// The scene's moving objects at a frame index: the six robots (yellow,
    /// yellow, yellow, blue, blue, blue), then the ball.
    pub fn objects_at(frame_index: u64) -> Vec<SceneObject> {
        scene_at(frame_index).to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn render(camera: &mut SimulatedKinect, frame_index: u64) -> (Vec<u16>, Vec<Rgb8>) {
        let pixels = camera.intrinsics().pixels();
        let mut depth = vec![0xffff; pixels];
        let mut colour = vec![Rgb8::new(1, 2, 3); pixels];
        camera.render(frame_index, &mut depth, &mut colour);
        (depth, colour)
    }

    /// The pinhole model the transform stage inverts.
    fn deproject(camera: &SimulatedKinect, i: usize, depth_mm: u16) -> Point3<f64> {
        let k = camera.intrinsics();
        let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
        let z = f64::from(depth_mm);
        let p = Point3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
        camera.pose().field_from_camera * p
    }

    /// Signed distance from a point to an object's surface (negative inside).
    fn signed_distance(object: &SceneObject, p: &Point3<f64>) -> f64 {
        match object.kind {
            ObjectKind::Ball => (p - object.centre_mm).norm() - BALL_RADIUS_MM,
            ObjectKind::Robot { .. } => {
                let q = object.field_from_object().inverse() * p;
                let d = q.coords.abs() - object.size_mm / 2.0;
                d.map(|c| c.max(0.0)).norm() + d.max().min(0.0)
            }
        }
    }

    fn cameras() -> impl Iterator<Item = (u16, SimulatedKinect)> {
        (1..=4).map(|id| (id, SimulatedKinect::paper_camera(id).unwrap()))
    }

    fn is_robot_colour(c: Rgb8) -> bool {
        [
            palette::ROBOT_BODY,
            palette::ROBOT_FRONT,
            palette::YELLOW_TOP,
            palette::BLUE_TOP,
        ]
        .contains(&c)
    }

    #[test]
    fn paper_cameras_stand_where_the_paper_puts_them() {
        let expected = [
            (2800.0, 2000.0, 1000.0),
            (-2900.0, 1700.0, 1100.0),
            (-2800.0, -2100.0, 1000.0),
            (2800.0, -2000.0, 1100.0),
        ];
        for ((id, camera), (x, y, z)) in cameras().zip(expected) {
            assert_eq!(camera.intrinsics(), Intrinsics::KINECT_V2, "camera {id}");
            let pose = camera.pose();
            assert!((pose.position_mm() - Point3::new(x, y, z)).norm() < 1e-9);
            let axis = pose.rotation() * Vector3::z();
            let to_origin = (Point3::origin() - pose.position_mm()).normalize();
            assert!((axis - to_origin).norm() < 1e-9, "camera {id}");
        }
        assert!(SimulatedKinect::paper_camera(0).is_none());
        assert!(SimulatedKinect::paper_camera(5).is_none());
    }

    #[test]
    fn floor_pixels_deproject_onto_the_painted_floor() {
        for (id, mut camera) in cameras() {
            for frame in [0, 777] {
                let (depth, colour) = render(&mut camera, frame);
                let mut floor = 0;
                let (mut centre_line, mut carpet, mut outside) = (0, 0, 0);
                for (i, (&d, &c)) in depth.iter().zip(&colour).enumerate() {
                    if d == 0 {
                        continue;
                    }
                    let p = deproject(&camera, i, d);
                    let floor_paint = [palette::CARPET, palette::CARPET_OUTSIDE, palette::LINE];
                    let near_goal = p.x.abs() > 2000.0 && p.y.abs() < 700.0;
                    if !floor_paint.contains(&c) || (c == palette::LINE && near_goal) {
                        continue;
                    }
                    floor += 1;
                    assert!(p.z.abs() < 1.0, "camera {id} pixel {i}: {p} {c:?}");
                    // Paint, checked well away from the edges of the lines.
                    if p.x.abs() < 20.0 && p.y.abs() < 1400.0 {
                        assert_eq!(c, palette::LINE, "camera {id}: centre line at {p}");
                        centre_line += 1;
                    }
                    let r = p.coords.xy().norm();
                    if (30.0..1900.0).contains(&p.x.abs())
                        && p.y.abs() < 1400.0
                        && (r - CENTRE_CIRCLE_RADIUS_MM).abs() > 30.0
                    {
                        assert_eq!(c, palette::CARPET, "camera {id}: carpet at {p}");
                        carpet += 1;
                    }
                    if p.x.abs() > 2100.0 || p.y.abs() > 1600.0 {
                        assert_eq!(c, palette::CARPET_OUTSIDE, "camera {id}: outside at {p}");
                        outside += 1;
                    }
                }
                let pixels = depth.len();
                assert!(floor > pixels / 2, "camera {id}: {floor} floor pixels");
                assert!(centre_line > 100 && carpet > pixels / 8 && outside > 1000);
            }
        }
    }

    #[test]
    fn the_centre_pixel_hits_the_field_origin() {
        // Integer principal point, so a pixel's ray is the optical axis.
        let intrinsics = Intrinsics {
            width: 320,
            height: 240,
            fx: 200.0,
            fy: 200.0,
            cx: 160.0,
            cy: 120.0,
        };
        for (id, paper) in cameras() {
            let mut camera = SimulatedKinect::new(intrinsics, paper.pose());
            for frame in [0, 1000] {
                let (depth, colour) = render(&mut camera, frame);
                let i = 120 * 320 + 160;
                let p = deproject(&camera, i, depth[i]);
                assert!(p.coords.norm() < 1.0, "camera {id} frame {frame}: {p}");
                assert_eq!(colour[i], palette::LINE, "the centre line");
            }
        }
    }

    #[test]
    fn object_pixels_lie_on_their_objects() {
        for (id, mut camera) in cameras() {
            for frame in [0, 137, 2001] {
                let objects = SimulatedKinect::objects_at(frame);
                let (depth, colour) = render(&mut camera, frame);
                let mut counts = [0usize; OBJECT_COUNT];
                for (i, (&d, &c)) in depth.iter().zip(&colour).enumerate() {
                    if d == 0 || !(is_robot_colour(c) || c == palette::BALL) {
                        continue;
                    }
                    let p = deproject(&camera, i, d);
                    let (k, object) = objects
                        .iter()
                        .enumerate()
                        .min_by(|a, b| {
                            let da = signed_distance(a.1, &p).abs();
                            da.total_cmp(&signed_distance(b.1, &p).abs())
                        })
                        .unwrap();
                    let distance = signed_distance(object, &p);
                    assert!(
                        distance.abs() < 2.0,
                        "camera {id} frame {frame} pixel {i} {c:?}: {p} is {distance} mm from {object:?}"
                    );
                    let q = object.field_from_object().inverse() * p;
                    let half = object.size_mm / 2.0;
                    match object.kind {
                        ObjectKind::Ball => assert_eq!(c, palette::BALL),
                        ObjectKind::Robot { team } => {
                            assert!(is_robot_colour(c));
                            if c == team.top_colour() {
                                assert!((q.z - half.z).abs() < 2.0, "top face: {q}");
                            } else if c == palette::ROBOT_FRONT {
                                assert!((q.x - half.x).abs() < 2.0, "front face: {q}");
                            } else {
                                assert_eq!(c, palette::ROBOT_BODY, "{object:?} {q}");
                            }
                        }
                    }
                    counts[k] += 1;
                }
                assert!(counts.iter().sum::<usize>() > 1000, "{counts:?}");
            }
        }
    }

    /// An independent f64 ray caster over every pixel and every surface,
    /// with no bounding rectangles.
    fn reference_depth(camera: &SimulatedKinect, frame: u64) -> Vec<u16> {
        let k = camera.intrinsics();
        let pose = camera.pose().field_from_camera;
        let objects = scene_at(frame);
        let mut boxes: Vec<(Isometry3<f64>, Vector3<f64>)> = goal_boxes()
            .iter()
            .map(|b| (b.field_from_box.inverse(), b.half_mm))
            .collect();
        for o in &objects[..6] {
            boxes.push((o.field_from_object().inverse(), o.size_mm / 2.0));
        }
        let ball = objects[6].centre_mm;
        let mut depth = Vec::with_capacity(k.pixels());
        for v in 0..k.height {
            for u in 0..k.width {
                let ray = Vector3::new(
                    (f64::from(u) - k.cx) / k.fx,
                    (f64::from(v) - k.cy) / k.fy,
                    1.0,
                );
                let origin = pose * Point3::origin();
                let dir = pose * ray;
                let mut best = f64::INFINITY;
                if dir.z < 0.0 {
                    best = -origin.z / dir.z;
                }
                for (box_from_field, half) in &boxes {
                    let o = box_from_field * origin;
                    let d = box_from_field * dir;
                    let (mut near, mut far) = (f64::NEG_INFINITY, f64::INFINITY);
                    for a in 0..3 {
                        let t1 = (-half[a] - o[a]) / d[a];
                        let t2 = (half[a] - o[a]) / d[a];
                        near = near.max(t1.min(t2));
                        far = far.min(t1.max(t2));
                    }
                    if near <= far && near > 0.0 {
                        best = best.min(near);
                    }
                }
                // Nearest point of the ray to the ball's centre, then back.
                let t_closest = (ball - origin).dot(&dir) / dir.norm_squared();
                let miss = (origin + dir * t_closest - ball).norm();
                if miss <= BALL_RADIUS_MM {
                    let back = (BALL_RADIUS_MM.powi(2) - miss * miss).sqrt() / dir.norm();
                    best = best.min(t_closest - back);
                }
                depth.push(reading(best));
            }
        }
        depth
    }

    #[test]
    fn depth_matches_an_independent_brute_force_caster() {
        for (id, mut camera) in cameras() {
            for frame in [0, 137] {
                let (depth, _) = render(&mut camera, frame);
                let reference = reference_depth(&camera, frame);
                let mut off_by_one = 0;
                let mut wrong = Vec::new();
                for (i, (&a, &b)) in depth.iter().zip(&reference).enumerate() {
                    match a.abs_diff(b) {
                        0 => {}
                        1 if a != 0 && b != 0 => off_by_one += 1,
                        _ => wrong.push((i, a, b)),
                    }
                }
                // f32 against f64: rounding can tip at .5, and a ray grazing a
                // silhouette edge can go either way.
                assert!(off_by_one < 50, "camera {id} frame {frame}: {off_by_one}");
                assert!(
                    wrong.len() <= 2,
                    "camera {id} frame {frame}: {} pixels differ: {:?}",
                    wrong.len(),
                    &wrong[..wrong.len().min(20)]
                );
            }
        }
    }

    #[test]
    fn rendering_is_deterministic_in_any_order() {
        let mut camera = SimulatedKinect::paper_camera(2).unwrap();
        let first = render(&mut camera, 10);
        let again = render(&mut camera, 10);
        assert!(first == again);
        let _ = render(&mut camera, 500);
        let after_other = render(&mut camera, 10);
        assert!(first == after_other);
        let mut fresh = SimulatedKinect::paper_camera(2).unwrap();
        assert!(first == render(&mut fresh, 10));
        // And the scene does move.
        assert!(first != render(&mut fresh, 40));
    }

    /// Pixels per object (robots 0..6, ball 6) and valid pixels in a frame.
    fn object_pixels(camera: &mut SimulatedKinect, frame: u64) -> ([usize; OBJECT_COUNT], usize) {
        let objects = scene_at(frame);
        let (depth, colour) = render(camera, frame);
        let mut counts = [0; OBJECT_COUNT];
        let mut valid = 0;
        for (i, (&d, &c)) in depth.iter().zip(&colour).enumerate() {
            if d == 0 {
                continue;
            }
            valid += 1;
            if !(is_robot_colour(c) || c == palette::BALL) {
                continue;
            }
            let p = deproject(camera, i, d);
            if let Some(k) =
                (0..OBJECT_COUNT).find(|&k| signed_distance(&objects[k], &p).abs() < 2.0)
            {
                counts[k] += 1;
            }
        }
        (counts, valid)
    }

    #[test]
    fn every_paper_camera_sees_the_ball_and_robots() {
        for (id, mut camera) in cameras() {
            let (counts, valid) = object_pixels(&mut camera, 0);
            let pixels = camera.intrinsics().pixels();
            println!("camera {id}: valid {valid} of {pixels}, objects {counts:?}");
            assert!(valid > pixels * 6 / 10, "camera {id}: {valid} valid pixels");
            assert!(counts[6] >= 10, "camera {id}: ball {counts:?}");
            let robots_seen = counts[..6].iter().filter(|&&n| n >= 50).count();
            assert!(robots_seen >= 3, "camera {id}: robots {counts:?}");
        }
    }

    #[test]
    fn objects_never_overlap_and_stay_on_the_field() {
        let bounding_radius =
            |o: &SceneObject| (o.size_mm.x.powi(2) + o.size_mm.y.powi(2)).sqrt() / 2.0;
        let dt = 3.0 / SimulatedKinect::FPS;
        for frame in (0..30 * 600).step_by(3) {
            let now = scene_at(frame);
            let next = scene_at(frame + 3);
            for (k, (a, b)) in now.iter().zip(&next).enumerate() {
                let r = bounding_radius(a);
                assert!(a.centre_mm.x.abs() + r < FIELD_LENGTH_MM / 2.0, "{k} {a:?}");
                assert!(a.centre_mm.y.abs() + r < FIELD_WIDTH_MM / 2.0, "{k} {a:?}");
                assert_eq!(a.centre_mm.z, a.size_mm.z / 2.0, "stands on the floor");
                let velocity = (b.centre_mm - a.centre_mm) / dt;
                let speed = velocity.norm();
                let limits = match a.kind {
                    ObjectKind::Ball => 0.5e3..1.1e3,
                    ObjectKind::Robot { .. } => 0.1e3..0.5e3,
                };
                assert!(limits.contains(&speed), "{k}: {speed} mm/s");
                // Heading along the direction of travel.
                let heading = Vector3::new(a.heading_rad.cos(), a.heading_rad.sin(), 0.0);
                assert!(heading.dot(&velocity) / speed > 0.95, "{k} frame {frame}");
                for other in &now[k + 1..] {
                    let gap =
                        (a.centre_mm - other.centre_mm).xy().norm() - r - bounding_radius(other);
                    assert!(gap > 0.0, "frame {frame}: {a:?} touches {other:?}");
                }
            }
        }
        let objects = SimulatedKinect::objects_at(0);
        assert_eq!(objects.len(), 7);
        let yellow = objects
            .iter()
            .filter(|o| o.kind == ObjectKind::Robot { team: Team::Yellow })
            .count();
        assert_eq!(yellow, 3);
        assert_eq!(objects[6].kind, ObjectKind::Ball);
    }

    #[test]
    fn a_surface_too_near_reads_zero_and_hides_what_is_behind() {
        let robot = scene_at(0)[0];
        let side = robot.field_from_object() * Vector3::y();
        let eye = robot.centre_mm + side * 300.0;
        let pose = CameraPose::looking_at(eye, robot.centre_mm);
        let mut camera = SimulatedKinect::new(Intrinsics::KINECT_V2, pose);
        let (depth, colour) = render(&mut camera, 0);
        let (u, v) = (255, 205);
        let i = v * 512 + u;
        assert_eq!(depth[i], 0);
        assert_eq!(colour[i], palette::ROBOT_BODY);
        let blind = depth
            .iter()
            .zip(&colour)
            .filter(|(d, c)| **d == 0 && is_robot_colour(**c))
            .count();
        assert!(blind > 10_000, "{blind} pixels see the robot too near");
        // Far floor and sky read nothing either; every reading is in range.
        assert!(
            depth
                .iter()
                .all(|&d| d == 0 || (MIN_DEPTH_MM..=MAX_DEPTH_MM).contains(&d))
        );
    }

    #[test]
    fn far_floor_and_sky_read_zero() {
        let mut camera = SimulatedKinect::paper_camera(1).unwrap();
        let (depth, colour) = render(&mut camera, 0);
        // The top row looks above the horizon; just below it the floor is
        // beyond 8 m.
        assert!(depth[..512].iter().all(|&d| d == 0));
        assert!(colour[..512].iter().all(|&c| c == palette::NO_SURFACE));
        let far_floor = depth
            .iter()
            .zip(&colour)
            .filter(|(d, c)| **d == 0 && **c == palette::CARPET_OUTSIDE)
            .count();
        assert!(far_floor > 1000, "{far_floor}");
    }

    #[test]
    #[should_panic(expected = "depth buffer length")]
    fn a_wrong_buffer_size_panics() {
        let mut camera = SimulatedKinect::paper_camera(1).unwrap();
        let mut depth = vec![0; 100];
        let mut colour = vec![Rgb8::default(); 512 * 424];
        camera.render(0, &mut depth, &mut colour);
    }

    /// `cargo test --release -p pcs-acquire -- --ignored --nocapture render_timing`
    #[test]
    #[ignore = "timing report, not a check"]
    fn render_timing() {
        let mut depth = vec![0; 512 * 424];
        let mut colour = vec![Rgb8::default(); 512 * 424];
        for (id, mut camera) in cameras() {
            let start = std::time::Instant::now();
            for frame in 0..300 {
                camera.render(frame, &mut depth, &mut colour);
            }
            let per_frame = start.elapsed().as_secs_f64() * 1e3 / 300.0;
            println!("camera {id}: {per_frame:.3} ms per frame");
        }
        let start = std::time::Instant::now();
        let camera = SimulatedKinect::paper_camera(1).unwrap();
        let elapsed_ms = start.elapsed().as_secs_f64() * 1e3;
        println!("new(): {elapsed_ms:.1} ms for {} pixels", camera.rays.len());
    }
}
