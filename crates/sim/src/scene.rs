//! What the simulated cameras look at, as pure functions of scene time
//! (`t = (frame_index + shutter phase) / 30` s).
//!
//! Field coordinates throughout: mm, origin at the field centre on the
//! floor, z up, x along the goal-to-goal line.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use pcs_geometry::Rgb8;
use pcs_geometry::field::{FieldDimensions, FloorPaint};
use serde::{Deserialize, Serialize};

use super::geometry::{Mark, Paint, Part, Shape};

mod humanoid;

pub use humanoid::HUMANOID_BALL_RADIUS_MM;
#[cfg(test)]
pub(crate) use humanoid::exclusion_radius_mm as humanoid_exclusion_radius_mm;

/// The field the simulator renders in the paper's scenes (match and
/// calibration); [`SceneKind::field`] gives each scene's.
pub const FIELD: FieldDimensions = FieldDimensions::DEFAULT;
/// Radius of the ball, mm.
pub const BALL_RADIUS_MM: f64 = 30.0;
/// The calibration board standing in the field xz plane (y = 0): its
/// length from the origin (along +x as documented) × height, mm.
pub const BOARD_XZ_MM: [f64; 2] = [1100.0, 600.0];
/// The calibration board standing in the field yz plane (x = 0): its
/// length from the origin (along +y as documented) × height, mm.
pub const BOARD_YZ_MM: [f64; 2] = [1000.0, 600.0];

/// The colours the simulator paints.
pub mod palette {
    use pcs_geometry::Rgb8;

    pub const CARPET: Rgb8 = Rgb8::new(40, 130, 50);
    pub const CARPET_OUTSIDE: Rgb8 = Rgb8::new(35, 110, 45);
    pub const LINE: Rgb8 = Rgb8::new(235, 235, 235);
    pub const GOAL: Rgb8 = Rgb8::new(235, 235, 235);
    /// Legs and torso: dark, IR-absorbing paint.
    pub const ROBOT_BODY: Rgb8 = Rgb8::new(45, 45, 50);
    pub const ROBOT_ARM: Rgb8 = Rgb8::new(150, 150, 160);
    pub const ROBOT_HEAD: Rgb8 = Rgb8::new(200, 200, 205);
    /// The square on the front of the torso: the side the robot heads to.
    pub const CHEST_MARK: Rgb8 = Rgb8::new(230, 40, 200);
    /// Top of the head, yellow team.
    pub const YELLOW_TOP: Rgb8 = Rgb8::new(230, 210, 30);
    /// Top of the head, blue team.
    pub const BLUE_TOP: Rgb8 = Rgb8::new(30, 80, 220);
    pub const BALL: Rgb8 = Rgb8::new(255, 120, 0);
    /// The humanoid match's referee: dark trousers, grey shirt.
    pub const REFEREE_LEGS: Rgb8 = Rgb8::new(25, 25, 30);
    pub const REFEREE_SHIRT: Rgb8 = Rgb8::new(110, 110, 115);
    pub const BOARD: Rgb8 = Rgb8::new(225, 225, 215);
    pub const WALL: Rgb8 = Rgb8::new(190, 185, 175);
    pub const CLUTTER_BOX: Rgb8 = Rgb8::new(160, 110, 60);
    /// Pixels whose ray hits nothing (above the horizon).
    pub const NO_SURFACE: Rgb8 = Rgb8::new(0, 0, 0);
}

/// Per-pixel labels of [`SimulatedKinect::render_labelled`](super::SimulatedKinect::render_labelled):
/// what the pixel's ray hits first.
pub mod label {
    /// The ray hits nothing.
    pub const NONE: u8 = 0;
    pub const FLOOR: u8 = 1;
    pub const GOAL: u8 = 2;
    /// The calibration board in the field xz plane (y = 0).
    pub const BOARD_XZ: u8 = 3;
    /// The calibration board in the field yz plane (x = 0).
    pub const BOARD_YZ: u8 = 4;
    pub const WALL: u8 = 5;
    /// Object `k` of [`GroundTruth::objects`](super::GroundTruth) is
    /// `FIRST_OBJECT + k`.
    pub const FIRST_OBJECT: u8 = 16;
    /// Or-ed into a label whose reading is a mixed ("flying") pixel: a
    /// depth between this surface and a neighbouring one.
    pub const MIXED: u8 = 0x80;

    pub const fn object(index: usize) -> u8 {
        FIRST_OBJECT + index as u8
    }

    /// The object index of a label (mixed flag ignored), if it is one.
    pub const fn object_index(label: u8) -> Option<usize> {
        let l = label & !MIXED;
        if l >= FIRST_OBJECT {
            Some((l - FIRST_OBJECT) as usize)
        } else {
            None
        }
    }
}

/// Which scene a simulated camera looks at.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneKind {
    /// Six walking (and sometimes falling) humanoids and a rolling ball.
    #[default]
    Match,
    /// The floor and two perpendicular boards meeting at the origin, for
    /// calibration; `clutter` adds boxes, two standing robots and a wall.
    Calibration { clutter: bool },
    /// A 3 v 3 SSL Humanoid match on the 4505 × 3005 mm field: robots of
    /// seeded shapes on seeded paths, contact, a fall, a ball kicked into
    /// the air and passing under a robot, a referee beside the field.
    HumanoidMatch,
}

impl SceneKind {
    /// The painted field and goals of the scene.
    pub fn field(self) -> FieldDimensions {
        match self {
            SceneKind::Match | SceneKind::Calibration { .. } => FIELD,
            SceneKind::HumanoidMatch => FieldDimensions::SSL_HUMANOID,
        }
    }
}

/// Which way the calibration scene's boards extend from the origin.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoardLayout {
    /// As `docs/CALIBRATION.md` lays them out, wherever the camera stands:
    /// the xz board along +x, the yz board along +y.
    #[default]
    Documented,
    /// Toward the camera's quadrant: the xz board along the sign of the
    /// camera's x, the yz board along the sign of its y (+ on an axis), as
    /// an operator lays them in front of a camera and gives `--quadrant`.
    TowardCamera,
}

/// A robot's team, shown by the colour of the top of its head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    Robot {
        team: Team,
    },
    Ball,
    /// A box standing on the floor (calibration clutter).
    Box,
    /// A person walking beside the field (the humanoid match's referee).
    Person,
}

/// A robot's posture; balls and boxes are always `Standing`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Posture {
    Standing,
    /// Tipping over (under a second).
    Falling,
    /// Lying on the floor, body rotated 90° about its side axis.
    Fallen,
    GettingUp,
}

/// An object of the scene at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneObject {
    /// Its per-pixel label (`label::object(k)` for object `k`).
    pub label: u8,
    pub kind: ObjectKind,
    /// Robots: the floor point between the feet when standing (a fallen
    /// robot lies beside it); ball and boxes: the floor point below the
    /// centre.
    pub position_mm: Point3<f64>,
    /// Robots: centre of the torso; ball: its centre; boxes: their centre.
    pub centre_mm: Point3<f64>,
    /// Robots: the direction the chest faces (and walks), anticlockwise
    /// from field +x about field +z; ball: direction of rolling.
    pub heading_rad: f64,
    /// In the object's own frame (x along the heading, z up): robots
    /// depth (front to back) × span (across the shoulders) × height, as it
    /// stands; the ball its diameter three times; boxes their extents.
    pub size_mm: Vector3<f64>,
    pub posture: Posture,
    /// Rotation of a robot about its side (y) axis: 0 standing, +90° lying
    /// face down (fell forward), −90° lying face up (fell backward).
    pub tilt_rad: f64,
    /// Gait: −1..1, legs (and arms the other way) swung forward/back.
    swing: f64,
}

impl SceneObject {
    /// The object's own frame in field coordinates. Robots: origin at
    /// `position_mm`, x along the heading, z up, rotated by `tilt_rad`
    /// about the front (or back) edge of the feet; ball and boxes: origin at
    /// the centre.
    pub fn field_from_object(&self) -> Isometry3<f64> {
        let heading = Isometry3::new(Vector3::zeros(), Vector3::z() * self.heading_rad);
        match self.kind {
            ObjectKind::Robot { .. } | ObjectKind::Person => {
                let ground = Translation3::from(self.position_mm.coords);
                // Tip about the edge of the feet the robot falls over.
                let pivot_x = self.tilt_rad.signum() * self.size_mm.x / 2.0;
                let pivot = Translation3::new(pivot_x, 0.0, 0.0);
                let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.tilt_rad);
                Isometry3::from_parts(ground, UnitQuaternion::identity())
                    * heading
                    * Isometry3::from_parts(pivot, UnitQuaternion::identity())
                    * Isometry3::from_parts(Translation3::identity(), tilt)
                    * Isometry3::from_parts(pivot.inverse(), UnitQuaternion::identity())
            }
            ObjectKind::Ball | ObjectKind::Box => {
                Isometry3::from_parts(Translation3::from(self.centre_mm.coords), heading.rotation)
            }
        }
    }

    /// The unit vector of the heading on the floor.
    pub fn heading(&self) -> Vector3<f64> {
        Vector3::new(self.heading_rad.cos(), self.heading_rad.sin(), 0.0)
    }

    /// A radius about `position_mm` (on the floor) that holds the object in
    /// every posture; robots may lie up to their height beyond the feet.
    pub fn footprint_radius_mm(&self) -> f64 {
        let s = self.size_mm;
        match self.kind {
            ObjectKind::Robot { .. } => (s.x / 2.0 + s.z).hypot(s.y / 2.0),
            ObjectKind::Ball => s.x / 2.0,
            ObjectKind::Box | ObjectKind::Person => (s.x / 2.0).hypot(s.y / 2.0),
        }
    }
}

/// Standing robot sizes: depth (front to back) × span × height, mm. The
/// paper's 260 × 140 × 170 and 350 × 160 × 190 with the long side across
/// the shoulders (robots are wider than deep from above).
pub const SMALL_ROBOT_MM: [f64; 3] = [140.0, 260.0, 170.0];
pub const LARGE_ROBOT_MM: [f64; 3] = [160.0, 350.0, 190.0];

/// Where a humanoid's parts are, as fractions of its size (depth D along
/// x, span S along y, height H along z, origin between the feet).
const LEG_RADIUS_S: f64 = 0.11;
const LEG_Y_S: f64 = 0.17;
const LEG_TOP_H: f64 = 0.42;
const TORSO_Y_S: f64 = 0.6;
const TORSO_TOP_H: f64 = 0.80;
const ARM_D: f64 = 0.45;
const ARM_Y_S: f64 = 0.2;
const ARM_BOTTOM_H: f64 = 0.38;
const ARM_TOP_H: f64 = 0.78;
const HEAD_D: f64 = 0.6;
const HEAD_Y_S: f64 = 0.32;
/// Gait: legs swing ±12 % of the depth, arms ±15 %, so every part stays
/// within the depth (a fall never pushes a part through the floor).
const LEG_SWING_D: f64 = 0.12;
const ARM_SWING_D: f64 = 0.15;
const STEP_HZ: f64 = 1.6;
/// Number of primitives of each kind of object.
pub(crate) const ROBOT_PARTS: usize = 6;

/// Height of the torso's centre above the feet, as a fraction of H.
const TORSO_CENTRE_H: f64 = (LEG_TOP_H + TORSO_TOP_H) / 2.0;

pub(crate) fn parts_of(kind: ObjectKind) -> usize {
    match kind {
        ObjectKind::Robot { .. } => ROBOT_PARTS,
        ObjectKind::Ball | ObjectKind::Box => 1,
        ObjectKind::Person => humanoid::PERSON_PARTS,
    }
}

/// Appends the primitives of `object` (surface ids `surface_base..`).
pub(crate) fn push_parts(object: &SceneObject, surface_base: u8, out: &mut Vec<Part>) {
    let first = out.len();
    match object.kind {
        ObjectKind::Robot { team } => push_humanoid(object, team, out),
        ObjectKind::Ball => out.push(Part::new(
            Shape::Sphere {
                radius_mm: object.size_mm.x / 2.0,
            },
            object.field_from_object(),
            Paint::plain(palette::BALL),
            false,
        )),
        ObjectKind::Box => out.push(Part::new(
            Shape::Box {
                half_mm: object.size_mm / 2.0,
            },
            object.field_from_object(),
            Paint::plain(palette::CLUTTER_BOX),
            false,
        )),
        ObjectKind::Person => humanoid::push_person(object, out),
    }
    for (j, part) in out[first..].iter_mut().enumerate() {
        part.surface = surface_base + j as u8;
    }
}

/// Two legs (cylinders), torso, two arms and head (boxes).
fn push_humanoid(object: &SceneObject, team: Team, out: &mut Vec<Part>) {
    let [d, s, h] = [object.size_mm.x, object.size_mm.y, object.size_mm.z];
    let body = object.field_from_object();
    let at = |x: f64, y: f64, z: f64| body * Isometry3::translation(x, y, z);
    let box_of = |size: [f64; 3]| Shape::Box {
        half_mm: Vector3::from(size) / 2.0,
    };
    let dark = Paint::plain(palette::ROBOT_BODY);
    let leg = Shape::Cylinder {
        radius_mm: LEG_RADIUS_S * s,
        half_height_mm: LEG_TOP_H * h / 2.0,
    };
    let leg_x = LEG_SWING_D * d * object.swing;
    for side in [1.0, -1.0] {
        let x = side * leg_x;
        out.push(Part::new(
            leg,
            at(x, side * LEG_Y_S * s, LEG_TOP_H * h / 2.0),
            dark,
            true,
        ));
    }
    let torso_size = [d, TORSO_Y_S * s, (TORSO_TOP_H - LEG_TOP_H) * h];
    let mark_side = (torso_size[1] * 0.5).min(torso_size[2] * 0.6);
    let torso_paint = Paint {
        mark: Some(Mark {
            centre_mm: [0.0, 0.0],
            half_mm: [mark_side / 2.0; 2],
            colour: palette::CHEST_MARK,
        }),
        ..dark
    };
    out.push(Part::new(
        box_of(torso_size),
        at(0.0, 0.0, TORSO_CENTRE_H * h),
        torso_paint,
        true,
    ));
    let arm_size = [ARM_D * d, ARM_Y_S * s, (ARM_TOP_H - ARM_BOTTOM_H) * h];
    let arm_y = (TORSO_Y_S + ARM_Y_S) / 2.0 * s;
    let arm_z = (ARM_TOP_H + ARM_BOTTOM_H) / 2.0 * h;
    for side in [1.0, -1.0] {
        let x = -side * ARM_SWING_D * d * object.swing;
        out.push(Part::new(
            box_of(arm_size),
            at(x, side * arm_y, arm_z),
            Paint::plain(palette::ROBOT_ARM),
            false,
        ));
    }
    let head_size = [HEAD_D * d, HEAD_Y_S * s, (1.0 - TORSO_TOP_H) * h];
    out.push(Part::new(
        box_of(head_size),
        at(0.0, 0.0, (1.0 + TORSO_TOP_H) / 2.0 * h),
        Paint {
            top: team.top_colour(),
            ..Paint::plain(palette::ROBOT_HEAD)
        },
        false,
    ));
}

/// A smooth closed path: `centre + (rx·cos φ, ry·sin φ)`, `φ = phase + ω·τ`.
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

/// When a robot falls: at `first_s`, then every `period_s`.
struct FallSchedule {
    first_s: f64,
    period_s: f64,
}

/// Tipping over, lying, getting up, s.
const FALL_S: f64 = 0.6;
const LIE_S: f64 = 3.5;
const GET_UP_S: f64 = 1.4;
const DOWN_S: f64 = FALL_S + LIE_S + GET_UP_S;

struct Motion {
    /// Walking time: scene time less the time spent down.
    walk_s: f64,
    posture: Posture,
    tilt_rad: f64,
}

impl FallSchedule {
    fn motion(&self, t_s: f64) -> Motion {
        let standing = |walk_s| Motion {
            walk_s,
            posture: Posture::Standing,
            tilt_rad: 0.0,
        };
        let since = t_s - self.first_s;
        if since < 0.0 {
            return standing(t_s);
        }
        let n = (since / self.period_s).floor();
        let w = since - n * self.period_s;
        if w >= DOWN_S {
            return standing(t_s - (n + 1.0) * DOWN_S);
        }
        // Forward (face down) on even falls, backward on odd ones.
        let direction = if (n as u64).is_multiple_of(2) {
            1.0
        } else {
            -1.0
        };
        let (posture, fraction) = if w < FALL_S {
            // Accelerating, as a body tipping over does.
            (Posture::Falling, (w / FALL_S).powi(2))
        } else if w < FALL_S + LIE_S {
            (Posture::Fallen, 1.0)
        } else {
            let u = (w - FALL_S - LIE_S) / GET_UP_S;
            (Posture::GettingUp, 1.0 - u * u * (3.0 - 2.0 * u))
        };
        Motion {
            walk_s: t_s - n * DOWN_S - w,
            posture,
            tilt_rad: direction * FRAC_PI_2 * fraction,
        }
    }
}

struct RobotSpec {
    team: Team,
    size_mm: [f64; 3],
    path: EllipsePath,
    falls: Option<FallSchedule>,
}

/// Two rows of three robots at y = ±950, each on its own ellipse; paths are
/// apart by more than the robots' footprint radii (lying included), clear
/// of the ball's path and inside the field (the
/// `objects_never_overlap_and_stay_on_the_field` test checks it).
const ROBOTS: [RobotSpec; 6] = [
    RobotSpec {
        team: Team::Yellow,
        size_mm: SMALL_ROBOT_MM,
        path: EllipsePath {
            centre: [-1350.0, 950.0],
            radii: [320.0, 180.0],
            omega_rad_s: 0.9,
            phase_rad: 0.0,
        },
        falls: Some(FallSchedule {
            first_s: 2.0,
            period_s: 30.0,
        }),
    },
    RobotSpec {
        team: Team::Yellow,
        size_mm: SMALL_ROBOT_MM,
        path: EllipsePath {
            centre: [0.0, -950.0],
            radii: [320.0, 180.0],
            omega_rad_s: -0.75,
            phase_rad: 1.3,
        },
        falls: None,
    },
    RobotSpec {
        team: Team::Yellow,
        size_mm: LARGE_ROBOT_MM,
        path: EllipsePath {
            centre: [1350.0, 950.0],
            radii: [320.0, 180.0],
            omega_rad_s: 0.65,
            phase_rad: 2.6,
        },
        falls: None,
    },
    RobotSpec {
        team: Team::Blue,
        size_mm: LARGE_ROBOT_MM,
        path: EllipsePath {
            centre: [-1350.0, -950.0],
            radii: [320.0, 180.0],
            omega_rad_s: -0.8,
            phase_rad: 4.0,
        },
        falls: Some(FallSchedule {
            first_s: 9.0,
            period_s: 37.0,
        }),
    },
    RobotSpec {
        team: Team::Blue,
        size_mm: LARGE_ROBOT_MM,
        path: EllipsePath {
            centre: [0.0, 950.0],
            radii: [320.0, 180.0],
            omega_rad_s: 0.7,
            phase_rad: 5.1,
        },
        falls: None,
    },
    RobotSpec {
        team: Team::Blue,
        size_mm: SMALL_ROBOT_MM,
        path: EllipsePath {
            centre: [1350.0, -950.0],
            radii: [320.0, 180.0],
            omega_rad_s: 1.0,
            phase_rad: 0.7,
        },
        falls: Some(FallSchedule {
            first_s: 17.0,
            period_s: 41.0,
        }),
    },
];

/// 1500 × 700 mm round the centre at 0.44–0.94 m/s.
const BALL_PATH: EllipsePath = EllipsePath {
    centre: [0.0, 0.0],
    radii: [750.0, 350.0],
    omega_rad_s: 1.25,
    phase_rad: 0.3,
};

/// Objects moving in the match scene: six robots, then the ball.
pub(crate) const MATCH_OBJECTS: usize = ROBOTS.len() + 1;
/// Most objects moving in any scene (the humanoid match's six robots, ball
/// and referee); labels and surface ids have room for them.
pub(crate) const MAX_MOVING_OBJECTS: usize = 8;

/// Fills the unused slots of [`MovingObjects`].
const UNUSED_OBJECT: SceneObject = SceneObject {
    label: label::NONE,
    kind: ObjectKind::Box,
    position_mm: Point3::new(0.0, 0.0, 0.0),
    centre_mm: Point3::new(0.0, 0.0, 0.0),
    heading_rad: 0.0,
    size_mm: Vector3::new(0.0, 0.0, 0.0),
    posture: Posture::Standing,
    tilt_rad: 0.0,
    swing: 0.0,
};

/// The moving objects of a scene at one frame, without allocating.
pub(crate) struct MovingObjects {
    objects: [SceneObject; MAX_MOVING_OBJECTS],
    len: usize,
}

impl Default for MovingObjects {
    /// None.
    fn default() -> MovingObjects {
        MovingObjects {
            objects: [UNUSED_OBJECT; MAX_MOVING_OBJECTS],
            len: 0,
        }
    }
}

impl MovingObjects {
    pub fn as_slice(&self) -> &[SceneObject] {
        &self.objects[..self.len]
    }
}

/// The moving objects of `scene` (seeded by `seed`) at a frame; none in
/// the calibration scene.
pub(crate) fn moving_objects_at(scene: SceneKind, seed: u64, frame_index: u64) -> MovingObjects {
    moving_objects_at_s(
        scene,
        seed,
        frame_index as f64 / super::SimulatedKinect::FPS,
    )
}

/// The moving objects at scene time `t_s`.
pub(crate) fn moving_objects_at_s(scene: SceneKind, seed: u64, t_s: f64) -> MovingObjects {
    let mut moving = MovingObjects {
        objects: [UNUSED_OBJECT; MAX_MOVING_OBJECTS],
        len: 0,
    };
    match scene {
        SceneKind::Match => {
            let objects = match_objects_at_s(t_s);
            moving.objects[..objects.len()].copy_from_slice(&objects);
            moving.len = objects.len();
        }
        SceneKind::HumanoidMatch => {
            let objects = humanoid::objects_at_s(seed, t_s);
            moving.objects[..objects.len()].copy_from_slice(&objects);
            moving.len = objects.len();
        }
        SceneKind::Calibration { .. } => {}
    }
    moving
}

fn robot_at(k: usize, spec: &RobotSpec, t_s: f64) -> SceneObject {
    let motion = match &spec.falls {
        Some(falls) => falls.motion(t_s),
        None => Motion {
            walk_s: t_s,
            posture: Posture::Standing,
            tilt_rad: 0.0,
        },
    };
    let ([x, y], heading_rad) = spec.path.at(motion.walk_s);
    let swing = (TAU * STEP_HZ * motion.walk_s + k as f64).sin();
    let mut robot = SceneObject {
        label: label::object(k),
        kind: ObjectKind::Robot { team: spec.team },
        position_mm: Point3::new(x, y, 0.0),
        centre_mm: Point3::origin(),
        heading_rad,
        size_mm: Vector3::from(spec.size_mm),
        posture: motion.posture,
        tilt_rad: motion.tilt_rad,
        swing,
    };
    robot.centre_mm =
        robot.field_from_object() * Point3::new(0.0, 0.0, TORSO_CENTRE_H * spec.size_mm[2]);
    robot
}

/// The match scene's objects at a frame: robots (yellow, yellow, yellow,
/// blue, blue, blue), then the ball.
pub(crate) fn match_objects_at(frame_index: u64) -> [SceneObject; MATCH_OBJECTS] {
    match_objects_at_s(frame_index as f64 / super::SimulatedKinect::FPS)
}

pub(crate) fn match_objects_at_s(t_s: f64) -> [SceneObject; MATCH_OBJECTS] {
    let ([x, y], heading_rad) = BALL_PATH.at(t_s);
    let ball = SceneObject {
        label: label::object(ROBOTS.len()),
        kind: ObjectKind::Ball,
        position_mm: Point3::new(x, y, 0.0),
        centre_mm: Point3::new(x, y, BALL_RADIUS_MM),
        heading_rad,
        size_mm: Vector3::repeat(2.0 * BALL_RADIUS_MM),
        posture: Posture::Standing,
        tilt_rad: 0.0,
        swing: 0.0,
    };
    let mut objects = [ball; MATCH_OBJECTS];
    for (k, (object, spec)) in objects.iter_mut().zip(&ROBOTS).enumerate() {
        *object = robot_at(k, spec, t_s);
    }
    objects
}

/// Clutter of the calibration scene: boxes and two robots standing still,
/// away from every paper camera's view of the boards.
pub(crate) fn clutter_objects() -> Vec<SceneObject> {
    let still_robot = |k: usize, team, size: [f64; 3], x: f64, y: f64, heading_rad: f64| {
        let mut robot = SceneObject {
            label: label::object(k),
            kind: ObjectKind::Robot { team },
            position_mm: Point3::new(x, y, 0.0),
            centre_mm: Point3::origin(),
            heading_rad,
            size_mm: Vector3::from(size),
            posture: Posture::Standing,
            tilt_rad: 0.0,
            swing: 0.0,
        };
        robot.centre_mm =
            robot.field_from_object() * Point3::new(0.0, 0.0, TORSO_CENTRE_H * size[2]);
        robot
    };
    let a_box = |k: usize, size: [f64; 3], x: f64, y: f64, heading_rad: f64| SceneObject {
        label: label::object(k),
        kind: ObjectKind::Box,
        position_mm: Point3::new(x, y, 0.0),
        centre_mm: Point3::new(x, y, size[2] / 2.0),
        heading_rad,
        size_mm: Vector3::from(size),
        posture: Posture::Standing,
        tilt_rad: 0.0,
        swing: 0.0,
    };
    vec![
        a_box(0, [400.0, 300.0, 250.0], 0.0, -1300.0, 0.5),
        a_box(1, [300.0, 300.0, 450.0], 1700.0, 300.0, -0.3),
        a_box(2, [250.0, 200.0, 200.0], -1500.0, 150.0, 1.0),
        still_robot(3, Team::Yellow, SMALL_ROBOT_MM, -700.0, -1000.0, 0.8),
        still_robot(4, Team::Blue, LARGE_ROBOT_MM, 1400.0, -700.0, PI),
    ]
}

/// The calibration scene's wall (with clutter): the plane y = −2700 mm,
/// 9 m long and 2.5 m high, behind cameras 3 and 4 and facing 1 and 2.
pub const WALL_Y_MM: f64 = -2700.0;
const WALL_HALF_MM: [f64; 2] = [4500.0, 1250.0];

/// One of the two calibration boards.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Board {
    pub label: u8,
    /// Its centre, horizontal in-plane axis and unit normal (toward +y for
    /// the xz board, +x for the yz board).
    pub centre_mm: Point3<f64>,
    pub along: Vector3<f64>,
    pub normal: Vector3<f64>,
    pub size_mm: [f64; 2],
}

impl Board {
    pub fn part(&self) -> Part {
        Part::new(
            Shape::Rect {
                half_mm: Vector2::new(self.size_mm[0], self.size_mm[1]) / 2.0,
            },
            plane_frame(self.centre_mm, self.along),
            Paint::plain(palette::BOARD),
            false,
        )
    }

    pub fn corners(&self) -> [Point3<f64>; 4] {
        let up = Vector3::z() * self.size_mm[1] / 2.0;
        let along = self.along * self.size_mm[0] / 2.0;
        [
            self.centre_mm - along - up,
            self.centre_mm + along - up,
            self.centre_mm + along + up,
            self.centre_mm - along + up,
        ]
    }
}

/// The boards: zero thickness, standing on the floor, meeting at the origin
/// and extending as `layout` says for a camera at `camera_mm`: into x ≥ 0
/// (the xz board) and y ≥ 0 (the yz board) as documented.
pub(crate) fn boards(layout: BoardLayout, camera_mm: &Point3<f64>) -> [Board; 2] {
    let [xz_length, xz_height] = BOARD_XZ_MM;
    let [yz_length, yz_height] = BOARD_YZ_MM;
    let (sx, sy) = match layout {
        BoardLayout::Documented => (1.0, 1.0),
        BoardLayout::TowardCamera => (
            if camera_mm.x < 0.0 { -1.0 } else { 1.0 },
            if camera_mm.y < 0.0 { -1.0 } else { 1.0 },
        ),
    };
    [
        Board {
            label: label::BOARD_XZ,
            centre_mm: Point3::new(sx * xz_length / 2.0, 0.0, xz_height / 2.0),
            along: sx * Vector3::x(),
            normal: Vector3::y(),
            size_mm: BOARD_XZ_MM,
        },
        Board {
            label: label::BOARD_YZ,
            centre_mm: Point3::new(0.0, sy * yz_length / 2.0, yz_height / 2.0),
            along: sy * Vector3::y(),
            normal: Vector3::x(),
            size_mm: BOARD_YZ_MM,
        },
    ]
}

/// A frame for a vertical rectangle: x along `along` (horizontal), y up
/// (field z), z normal to the rectangle.
fn plane_frame(centre_mm: Point3<f64>, along: Vector3<f64>) -> Isometry3<f64> {
    let up = Vector3::z();
    let normal = along.cross(&up);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[along, up, normal]));
    Isometry3::from_parts(
        Translation3::from(centre_mm.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

pub(crate) fn wall() -> Part {
    Part::new(
        Shape::Rect {
            half_mm: Vector2::from(WALL_HALF_MM),
        },
        plane_frame(Point3::new(0.0, WALL_Y_MM, WALL_HALF_MM[1]), Vector3::x()),
        Paint::plain(palette::WALL),
        false,
    )
}

/// Two posts and a crossbar at each end, their field-side faces on the goal
/// line's outer edge.
pub(crate) fn goal_parts(field: &FieldDimensions) -> [Part; 6] {
    let (x, post_y) = (field.goal_post_x_mm(), field.goal_post_y_mm());
    let (thick, height) = (field.goal_post_mm, field.goal_height_mm);
    let post_height = height - thick;
    let post = Vector3::new(thick, thick, post_height);
    let bar = Vector3::new(thick, field.goal_inner_width_mm + 2.0 * thick, thick);
    let bar_z = height - thick / 2.0;
    std::array::from_fn(|k| {
        let side = if k < 3 { 1.0 } else { -1.0 };
        let (centre, size) = match k % 3 {
            0 => (Vector3::new(side * x, post_y, post_height / 2.0), post),
            1 => (Vector3::new(side * x, -post_y, post_height / 2.0), post),
            _ => (Vector3::new(side * x, 0.0, bar_z), bar),
        };
        Part::new(
            Shape::Box {
                half_mm: size / 2.0,
            },
            Isometry3::translation(centre.x, centre.y, centre.z),
            Paint::plain(palette::GOAL),
            false,
        )
    })
}

/// The paint on the floor at a field position.
pub(crate) fn floor_colour(field: &FieldDimensions, x_mm: f64, y_mm: f64) -> Rgb8 {
    match field.floor_paint(x_mm, y_mm) {
        FloorPaint::Outside => palette::CARPET_OUTSIDE,
        FloorPaint::Line => palette::LINE,
        FloorPaint::Carpet => palette::CARPET,
    }
}
