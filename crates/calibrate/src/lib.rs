//! Camera → field calibration from the floor and two boards.
//!
//! What it is for: finding a camera's pose on the field (the
//! `[field_from_camera]` of its calibration file) from one view, or an
//! average of views, of the calibration corner: the floor and two
//! perpendicular boards standing on the field origin, the xz board
//! extending along +x and the yz board along +y, or any way when the
//! camera's quadrant is given (`docs/CALIBRATION.md`).
//! The method starts as the paper's: RANSAC planes (PCL's `SACMODEL_PLANE` +
//! `SAC_RANSAC`, [`ransac`]) extracted largest first, normals made
//! orthogonal against the floor, the origin where the three planes meet.
//! It then chooses the three planes by the geometry they must have (not by
//! size order: walls, boxes and goals are planes too), tells the boards
//! apart from how they extend from the corner (or, given the camera's
//! quadrant, by the paper's sign rule whatever way they extend),
//! and refines the pose jointly on all three planes' points by least
//! squares in narrowing bands ([`corner::solve`]). [`report`] says whether
//! to trust the result, [`check`] how far a fresh view is from a
//! calibration, and [`agreement`] how well several calibrated cameras agree.
//!
//! What it is not: no file or stream reading (the `pcs calibrate` command
//! does that), no intrinsic calibration (focal lengths come from the
//! device or the user), no lens distortion.

pub mod agreement;
pub mod check;
pub mod corner;
pub mod depth;
pub mod plane;
pub mod ransac;
pub mod report;

pub use corner::{
    CalibrateOptions, FoundPlane, Quadrant, QuadrantSource, Role, Solution, paper_pose, solve,
};
pub use plane::Plane;
pub use ransac::{PlaneModel, RansacOptions, extract_planes, ransac_plane};
pub use report::CalibrationReport;

/// Why no calibration came out; each names what was measured.
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error("no points to calibrate from (the view has {0} valid points)")]
    Empty(usize),
    #[error("{0}")]
    MissingPlanes(String),
    #[error("no floor and two boards meeting in a corner: {0}")]
    NoCorner(String),
    #[error("{0}")]
    Quadrant(String),
    #[error(
        "the {role} lost its points in refinement ({inliers} left): the view does not show it clearly"
    )]
    PlaneLost { role: &'static str, inliers: usize },
}
