//! Names of the shared-memory hops of one camera's pipeline.
//!
//! `acquire → <prefix>camera/<id>/depth → transform → …/field → filter →
//! …/filtered → publish`. Each hop is a publish-subscribe service carrying
//! one frame type plus an event service of the same name that wakes the
//! receiving stage.

use crate::frames::Stage;

/// The hop a stage publishes on (none for `publish`, whose output is UDP).
pub fn output_of(stage: Stage, camera_id: u16) -> Option<String> {
    let hop = match stage {
        Stage::Acquire => "depth",
        Stage::Transform => "field",
        Stage::Filter => "filtered",
        Stage::Publish => return None,
    };
    Some(format!("pcs/camera/{camera_id}/{hop}"))
}

/// The hop a stage receives from (none for `acquire`, which reads a source).
pub fn input_of(stage: Stage, camera_id: u16) -> Option<String> {
    let previous = match stage {
        Stage::Acquire => return None,
        Stage::Transform => Stage::Acquire,
        Stage::Filter => Stage::Transform,
        Stage::Publish => Stage::Filter,
    };
    output_of(previous, camera_id)
}

/// Where `publish` reports each frame it sent (a [`crate::PublishedRecord`]).
pub fn published_of(camera_id: u16) -> String {
    format!("pcs/camera/{camera_id}/published")
}

/// Where `acquire` sends the ground truth of each frame, for sources that
/// know it (a [`crate::TruthRecord`]).
pub fn truth_of(camera_id: u16) -> String {
    format!("pcs/camera/{camera_id}/truth")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hops_chain_stage_to_stage() {
        for w in Stage::ALL.windows(2) {
            assert_eq!(output_of(w[0], 3), input_of(w[1], 3));
        }
        assert_ne!(output_of(Stage::Acquire, 1), output_of(Stage::Acquire, 2));
    }
}
