//! Ground truth of a simulated frame, serialisable (serde) to write beside
//! recordings: the camera's true calibration and every object's state.

use pcs_geometry::calibration::PoseTable;
use pcs_geometry::{CalibrationFile, CameraPose, Intrinsics};
use serde::{Deserialize, Serialize};

use super::scene::{Board, ObjectKind, Posture, SceneKind, SceneObject, Team};

/// Everything true about one frame of one simulated camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    pub frame_index: u64,
    /// The scene time the frame shows: `(frame_index + shutter phase) / 30`.
    pub time_s: f64,
    pub scene: SceneKind,
    pub seed: u64,
    pub noise: bool,
    pub camera: TruthCamera,
    /// Object `k` has per-pixel label `label::object(k)`.
    pub objects: Vec<TruthObject>,
    /// The calibration boards (calibration scene only).
    pub boards: Vec<TruthBoard>,
}

/// The true calibration: what `pcs sim-calibration` writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthCamera {
    pub intrinsics: Intrinsics,
    /// `p_field_mm = rotation · p_camera_mm + translation_mm`.
    pub field_from_camera: PoseTable,
}

impl TruthCamera {
    pub fn new(intrinsics: Intrinsics, pose: &CameraPose) -> TruthCamera {
        TruthCamera {
            intrinsics,
            field_from_camera: CalibrationFile::new(intrinsics, pose).field_from_camera,
        }
    }
}

/// One object's state (field mm, rad).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthObject {
    /// Its per-pixel label.
    pub label: u8,
    pub kind: TruthKind,
    pub team: Option<Team>,
    /// Robots: floor point between the feet where it stands (or fell);
    /// others: floor point below the centre.
    pub position_mm: [f64; 3],
    /// Robots: torso centre; ball and boxes: their centre.
    pub centre_mm: [f64; 3],
    /// The way the chest faces (robots) or the ball rolls, anticlockwise
    /// from +x.
    pub heading_rad: f64,
    /// Own-frame extents (x along the heading): robots depth × span ×
    /// height as standing.
    pub size_mm: [f64; 3],
    pub posture: Posture,
    /// Rotation about the robot's side axis: +π/2 face down, −π/2 face up.
    pub tilt_rad: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TruthKind {
    Robot,
    Ball,
    Box,
    /// Someone beside the field (the humanoid match's referee).
    Person,
}

impl From<&SceneObject> for TruthObject {
    fn from(o: &SceneObject) -> TruthObject {
        let (kind, team) = match o.kind {
            ObjectKind::Robot { team } => (TruthKind::Robot, Some(team)),
            ObjectKind::Ball => (TruthKind::Ball, None),
            ObjectKind::Box => (TruthKind::Box, None),
            ObjectKind::Person => (TruthKind::Person, None),
        };
        TruthObject {
            label: o.label,
            kind,
            team,
            position_mm: o.position_mm.coords.into(),
            centre_mm: o.centre_mm.coords.into(),
            heading_rad: o.heading_rad,
            size_mm: o.size_mm.into(),
            posture: o.posture,
            tilt_rad: o.tilt_rad,
        }
    }
}

/// A calibration board: a zero-thickness rectangle standing on the floor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthBoard {
    pub label: u8,
    /// `xz` (in the plane y = 0) or `yz` (in the plane x = 0).
    pub name: String,
    /// `a x + b y + c z + d = 0` with a unit normal, field mm.
    pub plane: [f64; 4],
    /// Bottom-near, bottom-far, top-far, top-near (from the origin).
    pub corners_mm: [[f64; 3]; 4],
    /// Length along the floor × height.
    pub size_mm: [f64; 2],
}

impl From<&Board> for TruthBoard {
    fn from(b: &Board) -> TruthBoard {
        let n = b.normal;
        TruthBoard {
            label: b.label,
            name: if n.y.abs() > 0.5 { "xz" } else { "yz" }.into(),
            plane: [n.x, n.y, n.z, -n.dot(&b.centre_mm.coords)],
            corners_mm: b.corners().map(|c| c.coords.into()),
            size_mm: b.size_mm,
        }
    }
}
